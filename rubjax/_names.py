"""The names and ranges the library accepts, in plain Python (no JAX).

The command line builds its parser and checks its arguments from these
before JAX is imported, so that a mistyped option is answered at once; the
library modules that define the things named here import the names from this
module, so each is written once:

* `PARAM_RANGES`, `KT_LENGTHS`, `check_param_value`: the physical parameters
  of `Params` (`_params.py`) and their allowed ranges;
* `MODEL_NAMES` (`_vector_field.MODELS`), `EQUATIONS`, `CONTACT_NAMES`
  (`_contact.CONTACTS`), `WIDTH_LAWS` and `SMOOTH_WIDTH` (the smooth law's
  width), `FIT_WIDTH` (`_identify.FIT_CONTACT`'s);
* `SWEEPABLE` (`_sweep.sweep`'s parameters), `STATE_FORMS` (`_classic`),
  `FLAVORS` (`_controller/ode45.py`), `SETTLE_MAX_TOL` (`_settle`);
* `check_speed`, `check_width`: the ranges of the speed ratio s and of a
  contact law's width.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ._checks import check_real, unknown_name_error

__all__ = [
    "CONTACT_NAMES",
    "EQUATIONS",
    "FITTABLE",
    "FIT_WIDTH",
    "FLAVORS",
    "KT_LENGTHS",
    "MODEL_NAMES",
    "PARAM_RANGES",
    "SETTLE_MAX_TOL",
    "SMOOTH_WIDTH",
    "STATE_FORMS",
    "SWEEPABLE",
    "WIDTH_LAWS",
    "check_param_value",
    "check_speed",
    "check_width",
    "validate_free",
]


# ---------------------------------------------------------------------------
# the physical parameters (`Params`)


def _positive(unit: str, meaning: str):
    """The range (0, inf) of a parameter, in `PARAM_RANGES`' layout."""
    return (0.0, False, math.inf, False, unit, meaning)


def _non_negative(unit: str, meaning: str):
    """The range [0, inf) of a parameter, in `PARAM_RANGES`' layout."""
    return (0.0, True, math.inf, False, unit, meaning)


# name: (lower bound, lower inclusive, upper bound, upper inclusive, unit, meaning)
# The bounds are physical: what the model needs to make sense, not what is typical.
PARAM_RANGES: dict[str, tuple[float, bool, float, bool, str, str]] = {
    "E": _positive("Pa", "Young's modulus of the shaft"),
    "G": _positive("Pa", "shear modulus of the shaft"),
    "L": _positive("m", "shaft length (simply supported)"),
    "R0": _positive("m", "radial clearance in the stator"),
    "d": _positive("m", "shaft diameter"),
    "a": _positive("m", "disk radius (friction lever arm)"),
    "h": _positive("m", "disk thickness"),
    "me": _non_negative("kg m", "unbalance magnitude m*e"),
    "alpha": (-math.inf, False, math.inf, False, "deg", "unbalance phase angle"),
    "beta": (0.0, False, 1.0, True, "-", "stiffness ratio K1/K2"),
    "delta": _non_negative("m", "vertical offset of the rotor at rest"),
    "rho": _positive("kg/m^3", "disk density"),
    "mu": _non_negative("-", "Coulomb friction coefficient"),
    "zeta_t": _non_negative("-", "torsional damping ratio"),
    "zeta_l": _non_negative("-", "lateral damping ratio (on K2)"),
    "rts": _positive("-", "relative torsional stiffness"),
    "Kt_ref": _positive("N m/rad", "torsional stiffness at RTS=1"),
}

#: parameters that can be fitted: every numeric field but the torsional
#: stiffness's reference value (a unit choice for rts, not a physical input)
FITTABLE = tuple(n for n in PARAM_RANGES if n != "Kt_ref")

#: characters typed for a look-alike, both ways: a one (or I) for an l, a zero
#: for an o, and an o for the zero of R0
_LOOK_ALIKES = (
    str.maketrans({"1": "l", "I": "l", "|": "l", "0": "o"}),
    str.maketrans({"o": "0", "O": "0"}),
)


def _unknown_free(name: str) -> ValueError:
    """The error for an unknown free parameter, suggesting the name meant.

    A name that becomes a fittable one when its look-alike characters are
    read as the letters they resemble (`zeta_1` for `zeta_l`) is suggested as
    that; difflib's closest match would pick `zeta_t`, one letter away.
    """
    for table in _LOOK_ALIKES:
        meant = name.translate(table)
        if meant != name and meant in FITTABLE:
            return ValueError(
                f"unknown parameter {name!r}; did you mean {meant!r}? "
                f"(valid: {', '.join(FITTABLE)})"
            )
    return unknown_name_error("parameter", name, list(FITTABLE))


def validate_free(free: Sequence[str]) -> tuple[str, ...]:
    """The names of the fitted parameters, checked: known, distinct, at least one."""
    if isinstance(free, str):
        free = tuple(n.strip() for n in free.split(",") if n.strip())
    free = tuple(free)
    if not free:
        raise ValueError("'free' must name at least one parameter")
    for name in free:
        if name not in FITTABLE:
            raise _unknown_free(name)
    if len(set(free)) != len(free):
        raise ValueError(f"'free' has duplicates: {free}")
    return free


#: which torsional length derives `Params.Kt_ref` ("shaft": L, "half": L/2)
KT_LENGTHS = ("shaft", "half")


def check_param_value(name: str, value) -> None:
    """Raise `ValueError` if a concrete value lies outside the range of `name`.

    Tracers (values inside `jit`/`vmap`/`grad`) are skipped: their values are not
    known here and are checked, where it matters, inside the computation.
    """
    lo, lo_inc, hi, hi_inc, unit, meaning = PARAM_RANGES[name]
    check_real(
        name,
        value,
        lo=lo,
        hi=hi,
        lo_inclusive=lo_inc,
        hi_inclusive=hi_inc,
        what=f"parameter {name!r} ({meaning})",
        unit=unit,
    )


def check_speed(s):
    """Return the speed ratio(s) `s` if finite and positive, else raise
    (the fixed-step policy's upper cap is the method's own check)."""
    return check_real("s", s, lo=0.0)


#: what `sweep` sweeps: the speed ratio and every numeric field of `Params`
SWEEPABLE = ("s", *PARAM_RANGES)


# ---------------------------------------------------------------------------
# the models and contact laws


#: the rotor models by name (`_vector_field.MODELS` maps them to their classes)
MODEL_NAMES = ("lateral", "torsional")

#: the equations of motion: as printed in the paper, or sign-corrected
EQUATIONS = ("printed", "consistent")

#: the contact laws by name, the default first (`_contact.CONTACTS`)
CONTACT_NAMES = ("switched", "smooth")

#: the contact laws that take a width
WIDTH_LAWS = ("smooth",)


def check_width(width):
    """Return a contact law's width (m) if finite and positive, else raise."""
    return check_real("width", width, lo=0.0)


#: default width of the smooth law, m (small against the µm responses of Table 1)
SMOOTH_WIDTH = 5e-9

#: the width of the fit's smooth law (`_identify.FIT_CONTACT`), m: wider than
#: elsewhere, so that the fit's gradients are smooth
FIT_WIDTH = 5e-8


# ---------------------------------------------------------------------------
# the integration methods' settings


#: `Classic`'s torsional state variables: rubjax's twist, or the paper's angle
STATE_FORMS = ("twist", "phi")

#: whose ode45 the classic integrator follows
FLAVORS = ("matlab", "octave")

#: the loosest `settle` tolerance (relative) a method accepts
SETTLE_MAX_TOL = 1e-4
