"""Physical parameters of the rotor/stator system and the constants derived from them.

`Params` holds the physical inputs of Table 1 of Edwards, Lees & Friswell (1999)
in SI units (angles in degrees, as in the table). It is an `equinox.Module`, so a
`Params` is a pytree: it can be passed through `jax.jit`, batched with
`jax.vmap` (give any field a leading batch axis) and differentiated with
`jax.grad`. Everything the equations of motion need is derived from it on demand,
as properties, so there is one source of truth for each number.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._checks import unknown_name_error

# the parameters' ranges are plain Python, for the command line's checks before
# JAX is imported; re-exported here, where they belong
from ._names import KT_LENGTHS, PARAM_RANGES, check_param_value

__all__ = ["KT_LENGTHS", "PARAM_RANGES", "Coefficients", "Params", "check_param_value"]

_PI = math.pi


def _as_float(value):
    if isinstance(value, jax.core.Tracer):
        return value
    if isinstance(value, bool) or isinstance(value, str):
        raise TypeError(f"expected a real number, got {type(value).__name__} {value!r}")
    return jnp.asarray(value, dtype=float)


#: a parameter's value: a float, or an array of them (a batch of systems)
Value = Float[Array, "..."]


def _field(default: float):
    return eqx.field(default=default, converter=_as_float)


class Coefficients(eqx.Module):
    """The constants that enter the equations of motion, for one speed (SI units).

    Built by `Params.coefficients(s)`; computing them once per run keeps the
    vector field down to the arithmetic of the equations themselves. Every
    field is a float array: 0-d for one run, or with the batch shape of the
    `Params` fields and `s` they came from (they broadcast together).

    Attributes:
        M: disk mass, kg.
        J: disk polar inertia, kg m^2.
        K1: rotor stiffness, N/m.
        K2: combined rotor + stator stiffness, N/m.
        Kt: torsional stiffness, N m/rad.
        Cl: lateral damping, N s/m.
        Ct: torsional damping, N m s/rad.
        me: unbalance m*e, kg m.
        alpha: unbalance phase, rad (`Params.alpha` is in degrees).
        R0: radial clearance, m.
        delta: vertical offset of the rotor at rest, m.
        a: disk radius (friction lever arm), m.
        mu: Coulomb friction coefficient, dimensionless.
        Omega: drive speed, rad/s.
    """

    M: Float[Array, ""]  # disk mass, kg
    J: Float[Array, ""]  # disk polar inertia, kg m^2
    K1: Float[Array, ""]  # rotor stiffness, N/m
    K2: Float[Array, ""]  # combined rotor + stator stiffness, N/m
    Kt: Float[Array, ""]  # torsional stiffness, N m/rad
    Cl: Float[Array, ""]  # lateral damping, N s/m
    Ct: Float[Array, ""]  # torsional damping, N m s/rad
    me: Float[Array, ""]  # unbalance, kg m
    alpha: Float[Array, ""]  # unbalance phase, rad
    R0: Float[Array, ""]  # clearance, m
    delta: Float[Array, ""]  # offset at rest, m
    a: Float[Array, ""]  # disk radius, m
    mu: Float[Array, ""]  # friction coefficient
    Omega: Float[Array, ""]  # drive speed, rad/s


class Params(eqx.Module):
    """Physical inputs of the rotor/stator model (Table 1 defaults, SI units).

    Every field is a float (or an array, for batches: the fields broadcast
    together). Invalid concrete values raise `ValueError` naming the parameter
    and its allowed range. Defaults (Table 1): E = 210e9, G = 79.6e9,
    L = 0.8, R0 = 1e-3, d = 0.04, a = 0.15, h = 0.03, me = 25e-6, alpha = 0,
    beta = 0.04, delta = 1e-3, rho = 7800, mu = 0.5, zeta_t = zeta_l = 0.01,
    rts = 1, Kt_ref = None, kt_length = "shaft".

    Attributes:
        E: Young's modulus of the shaft, Pa.
        G: shear modulus of the shaft, Pa.
        L: shaft length between the simple supports, m.
        R0: radial clearance between rotor and stator, m.
        d: shaft diameter, m.
        a: disk radius, m (the lever arm of the friction torque).
        h: disk thickness, m.
        me: unbalance magnitude m*e, kg m.
        alpha: unbalance phase angle, degrees.
        beta: stiffness ratio K1/K2, in (0, 1]; 1 is a linear rotor.
        delta: vertical offset of the rotor from the stator centre at rest, m.
        rho: density of the disk, kg/m^3.
        mu: Coulomb friction coefficient, >= 0.
        zeta_t: torsional damping ratio, Ct / (2 sqrt(Kt J)).
        zeta_l: lateral damping ratio, Cl / (2 sqrt(K2 M)) (on K2, as eq. 13).
        rts: relative torsional stiffness; Kt = rts * Kt_ref.
        Kt_ref: torsional stiffness at rts = 1, N m/rad. `None` (the default)
            derives it as G Ip / Lt, with Lt set by `kt_length`.
        kt_length: which torsional length Lt derives Kt_ref (the paper does not
            say): "shaft" -> Lt = L (default; 25 007 N m/rad for Table 1),
            "half" -> Lt = L/2 (drive at one bearing, disk at mid-span).
    """

    E: Value = _field(210.0e9)
    G: Value = _field(79.6e9)
    L: Value = _field(0.800)
    R0: Value = _field(1.0e-3)
    d: Value = _field(0.040)
    a: Value = _field(0.150)
    h: Value = _field(0.030)
    me: Value = _field(25.0e-6)
    alpha: Value = _field(0.0)
    beta: Value = _field(0.040)
    delta: Value = _field(1.0e-3)
    rho: Value = _field(7800.0)
    mu: Value = _field(0.50)
    zeta_t: Value = _field(0.01)
    zeta_l: Value = _field(0.01)
    rts: Value = _field(1.0)
    Kt_ref: Value | None = eqx.field(
        default=None, converter=lambda v: None if v is None else _as_float(v)
    )
    kt_length: str = eqx.field(default="shaft", static=True)

    #: names of the fields that are physical numbers (what `--set` accepts)
    NUMERIC: ClassVar[tuple[str, ...]] = tuple(PARAM_RANGES)

    def __check_init__(self):
        if self.kt_length not in KT_LENGTHS:
            raise ValueError(
                f"parameter 'kt_length' must be one of {KT_LENGTHS}, "
                f"got {self.kt_length!r}"
            )
        for name in self.NUMERIC:
            value = getattr(self, name)
            if value is not None:
                check_param_value(name, value)

    # -- construction helpers -------------------------------------------------

    def replace(self, **changes) -> Params:
        """A copy with some fields changed (validated like the constructor).

        Args:
            **changes: field name -> new value (units as in the class
                docstring).

        Raises:
            ValueError: for an unknown field name or an out-of-range value.
        """
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise unknown_name_error("parameter", sorted(unknown)[0], self.NUMERIC)
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, object]:
        """The inputs as plain Python values (for metadata files)."""
        out: dict[str, object] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = (
                v if (v is None or isinstance(v, str)) else np.asarray(v).tolist()
            )
        return out

    # -- derived quantities (SI units) -----------------------------------------

    @property
    def M(self):
        """Disk mass rho pi a^2 h, kg (the shaft's mass is neglected)."""
        return self.rho * _PI * self.a**2 * self.h

    @property
    def I(self):  # noqa: E743 - the paper's symbol for the second moment of area
        """Second moment of area of the shaft pi d^4/64, m^4."""
        return _PI * self.d**4 / 64.0

    @property
    def Ip(self):
        """Polar moment of area of the shaft pi d^4/32, m^4."""
        return _PI * self.d**4 / 32.0

    @property
    def K1(self):
        """Rotor stiffness 48 E I / L^3 (central disk, simple supports), N/m."""
        return 48.0 * self.E * self.I / self.L**3

    @property
    def K2(self):
        """Combined rotor + stator stiffness K1 / beta, N/m."""
        return self.K1 / self.beta

    @property
    def J(self):
        """Polar inertia of the disk M a^2 / 2, kg m^2."""
        return 0.5 * self.M * self.a**2

    @property
    def Lt(self):
        """Torsional length used for Kt_ref (see `kt_length`), m."""
        return self.L if self.kt_length == "shaft" else 0.5 * self.L

    @property
    def Kt(self):
        """Torsional stiffness rts * Kt_ref, N m/rad."""
        ref = self.G * self.Ip / self.Lt if self.Kt_ref is None else self.Kt_ref
        return self.rts * ref

    @property
    def Cl(self):
        """Lateral damping 2 zeta_l sqrt(K2 M), N s/m (eq. 13, on K2)."""
        return 2.0 * self.zeta_l * jnp.sqrt(self.K2 * self.M)

    @property
    def Ct(self):
        """Torsional damping 2 zeta_t sqrt(Kt J), N m s/rad (eq. 12)."""
        return 2.0 * self.zeta_t * jnp.sqrt(self.Kt * self.J)

    @property
    def Omega2(self):
        """Natural frequency in contact sqrt(K2/M), rad/s (eq. 14)."""
        return jnp.sqrt(self.K2 / self.M)

    @property
    def Omega_y(self):
        """Vertical natural frequency over Omega2: 2/(1+beta^-1/2) (eq. 15)."""
        return 2.0 / (1.0 + self.beta**-0.5)

    @property
    def Omega_s1(self):
        """Drive speed at s = 1, Omega2 * Omega_y, rad/s."""
        return self.Omega2 * self.Omega_y

    @property
    def omega_t(self):
        """Torsional natural frequency sqrt(Kt/J), rad/s."""
        return jnp.sqrt(self.Kt / self.J)

    def drive_speed(self, s):
        """Drive speed Omega = s Omega2 Omega_y for speed ratio `s`, rad/s (eq. 16).

        Args:
            s: speed ratio (dimensionless), scalar or array.
        """
        return s * self.Omega_s1

    def period(self, s):
        """Shaft revolution period T = 2 pi / Omega, s, at speed ratio `s`."""
        return 2.0 * _PI / self.drive_speed(s)

    def speed_ratio(self, hz):
        """Speed ratio s (dimensionless) of a drive speed `hz`, in Hz (rev/s)."""
        return 2.0 * _PI * hz / self.Omega_s1

    def derived_arrays(self) -> dict[str, np.ndarray]:
        """Every derived quantity as a NumPy array (SI units), from one program.

        Evaluated eagerly, the properties would compile one small XLA program
        per operation; this evaluates them all in one compiled call.
        """
        return jax.device_get(_derived_jit(self))

    def derived(self) -> dict[str, float]:
        """The derived quantities as plain floats (SI units), for metadata."""
        arrays = self.derived_arrays()
        out = {n: np.asarray(v).tolist() for n, v in arrays.items()}
        out["f_s1_Hz"] = (np.asarray(arrays["Omega_s1"]) / (2 * _PI)).tolist()
        return out

    def coefficients(self, s) -> Coefficients:
        """Constants of the equations of motion at speed ratio `s`.

        Args:
            s: speed ratio (dimensionless), scalar or array broadcasting
                against the fields.

        Returns:
            The `Coefficients` (SI units, `alpha` converted to radians).
        """
        return Coefficients(
            M=self.M,
            J=self.J,
            K1=self.K1,
            K2=self.K2,
            Kt=self.Kt,
            Cl=self.Cl,
            Ct=self.Ct,
            me=self.me,
            alpha=jnp.deg2rad(self.alpha),
            R0=self.R0,
            delta=self.delta,
            a=self.a,
            mu=self.mu,
            Omega=jnp.asarray(self.drive_speed(s), dtype=float),
        )


#: the derived quantities listed in metadata, in order
DERIVED = ("M", "I", "Ip", "K1", "K2", "J", "Lt", "Kt", "Cl", "Ct", "Omega2",
           "Omega_y", "Omega_s1", "omega_t")  # fmt: skip


@jax.jit
def _derived_jit(params: Params) -> dict:
    return {n: getattr(params, n) for n in DERIVED}
