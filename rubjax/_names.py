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

from ._checks import check_real

__all__ = [
    "CONTACT_NAMES",
    "EQUATIONS",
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
