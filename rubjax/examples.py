"""Two small systems written to rubjax's model contract.

They show what a new model takes (one final class, see docs/architecture.md)
and give the solvers test cases whose answers are known independently of
rubjax:

* `Mathieu`: x'' + (a - 2 q cos 2t) x = 0, the textbook parametrically forced
  oscillator. Its period-pi map has Floquet multipliers on the unit circle
  inside the stable regions and real multipliers through +1 or -1 at the
  characteristic values a_n(q), b_n(q) (`scipy.special.mathieu_a`/`_b`).
* `Lorenz`: the Lorenz system, whose largest Lyapunov exponent at
  sigma = 10, rho = 28, beta = 8/3 is about 0.9056.

Both ignore the speed ratio `s` that the rotor models take: their parameters
are the module's own `eqx.Module`s.
"""

from __future__ import annotations

import math
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._checks import check_real
from ._vector_field import AbstractModel, failure_code

__all__ = ["Lorenz", "LorenzParams", "Mathieu", "MathieuParams"]


def _field(default: float):
    return eqx.field(default=default, converter=jnp.asarray)


class MathieuParams(eqx.Module):
    """Parameters a, q of the Mathieu equation (dimensionless).

    Attributes:
        a: the constant stiffness a of x'' + (a - 2 q cos 2t) x = 0
            (default 1.0); a float or an array (batched).
        q: the forcing amplitude q (default 0.0); a float or an array.
    """

    a: Float[Array, "..."] = _field(1.0)
    q: Float[Array, "..."] = _field(0.0)

    def __check_init__(self):
        check_real("a", self.a)
        check_real("q", self.q)

    def replace(self, **changes) -> MathieuParams:
        """A copy with some fields changed (not re-validated).

        Args:
            **changes: "a" and/or "q" -> new value (float or array).
        """
        return eqx.tree_at(
            lambda p: [getattr(p, k) for k in changes],
            self,
            [jnp.asarray(v) for v in changes.values()],
        )

    def to_dict(self) -> dict[str, object]:
        """`{"a": a, "q": q}` as floats (for metadata; scalar fields only)."""
        return {"a": float(self.a), "q": float(self.q)}


class Mathieu(AbstractModel):
    """The Mathieu equation as a model: state (x, v), forcing period pi.

    Dimensionless time and state: x and v = x'. It has no settings
    (construct it as `Mathieu()`) and takes `MathieuParams`; the speed ratio
    `s` the solvers pass is ignored. Runs whose |x| exceeds `divergence`
    report `Status.DIVERGED`.

    Attributes:
        name: "mathieu" (class variable).
        state_names: ("x", "v").
        params_type: `MathieuParams`.
        divergence: |x| beyond this (1e8) is reported as a blow-up.
    """

    name: ClassVar[str] = "mathieu"
    state_names: ClassVar[tuple[str, ...]] = ("x", "v")
    params_type: ClassVar[type] = MathieuParams

    #: |x| beyond this is reported as a blow-up
    divergence: ClassVar[float] = 1e8

    def coefficients(self, params: MathieuParams, s):
        del s  # the equation has no speed ratio
        return {"a": jnp.asarray(params.a, float), "q": jnp.asarray(params.q, float)}

    def __call__(self, t, u, c):
        x, v = u[0], u[1]
        return jnp.stack([v, -(c["a"] - 2.0 * c["q"] * jnp.cos(2.0 * t)) * x])

    def period(self, c):
        return jnp.full_like(c["a"], math.pi)

    def fastest_rate(self, c):
        return jnp.sqrt(jnp.abs(c["a"]) + 2.0 * jnp.abs(c["q"])) + 2.0

    def scales(self, c):
        one = jnp.ones_like(c["a"])
        return jnp.stack([one, one])

    def failure(self, u, c):
        return failure_code(u, jnp.abs(u[0]) > self.divergence)

    def to_dict(self) -> dict[str, object]:
        return {"name": self.name}


class LorenzParams(eqx.Module):
    """Lorenz parameters (dimensionless); `dt` is the sampling interval.

    Attributes:
        sigma: the Prandtl number sigma (default 10.0).
        rho: the Rayleigh number rho (default 28.0).
        beta: the geometric factor beta (default 8/3).
        dt: the sampling interval, in the system's time units (default 1.0,
            > 0): the solvers' "period", so samples are taken at t = m dt.
    """

    sigma: Float[Array, "..."] = _field(10.0)
    rho: Float[Array, "..."] = _field(28.0)
    beta: Float[Array, "..."] = _field(8.0 / 3.0)
    dt: Float[Array, "..."] = _field(1.0)

    def __check_init__(self):
        check_real("dt", self.dt, lo=0.0)

    def to_dict(self) -> dict[str, object]:
        """The four fields as floats (for metadata; scalar fields only)."""
        return {k: float(getattr(self, k)) for k in ("sigma", "rho", "beta", "dt")}


class Lorenz(AbstractModel):
    """The Lorenz system as a model: state (x, y, z), sampled every `dt`.

    Dimensionless time and state. It has no settings (construct it as
    `Lorenz()`) and takes `LorenzParams`; the speed ratio `s` the solvers
    pass is ignored. Runs with any |component| over 1e6 report
    `Status.DIVERGED`.

    Attributes:
        name: "lorenz" (class variable).
        state_names: ("x", "y", "z").
        params_type: `LorenzParams`.
    """

    name: ClassVar[str] = "lorenz"
    state_names: ClassVar[tuple[str, ...]] = ("x", "y", "z")
    params_type: ClassVar[type] = LorenzParams

    def coefficients(self, params: LorenzParams, s):
        del s
        return {
            k: jnp.asarray(getattr(params, k), float)
            for k in ("sigma", "rho", "beta", "dt")
        }

    def __call__(self, t, u, c):
        del t  # autonomous
        x, y, z = u[0], u[1], u[2]
        return jnp.stack(
            [c["sigma"] * (y - x), x * (c["rho"] - z) - y, x * y - c["beta"] * z]
        )

    def period(self, c):
        return c["dt"]

    def fastest_rate(self, c):
        # The attractor's fastest local time scale: about 1 / (sigma + rho)
        # in time units; 48 steps per 2 pi / rate gives dt ~ 3e-3.
        return c["sigma"] + c["rho"] + c["beta"]

    def scales(self, c):
        ten = 10.0 * jnp.ones_like(c["sigma"])
        return jnp.stack([ten, ten, ten])

    def failure(self, u, c):
        return failure_code(u, jnp.max(jnp.abs(u), axis=0) > 1e6)

    def to_dict(self) -> dict[str, object]:
        return {"name": self.name}
