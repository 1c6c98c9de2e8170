"""Contact laws: the radial force the stator adds beyond the rotor's own stiffness.

A contact law maps the radial depth `r - R0` (m) to the extra radial force
`Fc >= 0` (N) that the stator exerts on the rotor, on top of the shaft force
`K1 r`. In the model's notation `Fr = K1 r + Fc` and the friction force is
`Ft = mu Fc` (eq. 7). The vector field in `_vector_field.py` only ever calls
`normal_force`, so a new law (Hertzian, with contact damping, ...) is a new
subclass here and nothing else changes.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._checks import check_real

__all__ = ["AbstractContact", "Smooth", "Switched"]


class AbstractContact(eqx.Module):
    """Base class of contact laws (abstract: subclass and implement `normal_force`)."""

    @abc.abstractmethod
    def normal_force(
        self, depth: Float[Array, ""], K1: Float[Array, ""], K2: Float[Array, ""]
    ) -> Float[Array, ""]:
        """Extra radial force Fc (N) at radial depth `depth = r - R0` (m).

        Must be zero for `depth <= 0` (no contact) so that the rotor at rest
        with `delta <= R0` is an equilibrium.
        """


class Switched(AbstractContact):
    """Ehrich's bilinear law as printed: Fc = (K2 - K1) max(0, r - R0).

    Exact, continuous in force, with a jump in stiffness at r = R0. Gradients
    through it exist almost everywhere but jump whenever the set of contact
    events changes; use `Smooth` for gradient-based fitting.
    """

    def normal_force(self, depth, K1, K2):
        return (K2 - K1) * jnp.maximum(depth, 0.0)


class Smooth(AbstractContact):
    """Bilinear law with the kink rounded over a width `width` (m).

    The penetration `max(0, z)` is replaced by the C1 function
    `0` (z <= 0), `z^2 / (2 w)` (0 < z < w), `z - w/2` (z >= w): the stiffness
    ramps linearly from K1 to K2 over `w` instead of jumping. It is exactly
    zero out of contact (so rest stays an equilibrium, unlike a softplus), it
    never differs from the switched penetration by more than `w/2`, and it
    recovers `Switched` as `w -> 0`. The default 5 nm is small against the
    micrometre responses of Table 1 (see docs/model.md for the measured
    difference).
    """

    width: Float[Array, ""] = eqx.field(default=5e-9, converter=jnp.asarray)

    def __check_init__(self):
        check_real("width", self.width, lo=0.0)

    def normal_force(self, depth, K1, K2):
        w = self.width
        z = jnp.maximum(depth, 0.0)
        ramp = 0.5 * jnp.minimum(z, w) ** 2 / w
        pen = ramp + jnp.maximum(z - w, 0.0)
        return (K2 - K1) * pen
