"""The lane layout: the array shapes the lane engine passes around, as
jaxtyping aliases, and the one per-lane select on them (`where_lanes`).

B is the lanes of one device, P the points of a batch (padded per device),
n the state's components. A lane engine's carry, events and outputs are
built from these, so that every module names a shape the same way. The
lanes are every array's last axis (or axes), so that the steppers, the
controllers, the engine and Newton shooting choose lane by lane alike.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int, PyTree

__all__ = [
    "LaneBool",
    "LaneFloat",
    "LaneInt",
    "LaneState",
    "PointInt",
    "Scalar",
    "ScalarInt",
    "where_lanes",
]

#: one flag per lane, (B,)
LaneBool = Bool[Array, " B"]
#: one number per lane, (B,)
LaneFloat = Float[Array, " B"]
#: one count or code per lane, (B,)
LaneInt = Int[Array, " B"]
#: a state per lane, component-major, (n, B)
LaneState = Float[Array, "n B"]
#: one count per point, (P,) on a device or (B,) once gathered onto the lanes
PointInt = Int[Array, "..."]
#: a float scalar (a setting, a time)
Scalar = Float[Array, ""]
#: an integer scalar (a count, a code)
ScalarInt = Int[Array, ""]


def where_lanes(mask: Bool[Array, "*lanes"], new: PyTree, old: PyTree) -> PyTree:
    """`new` where `mask`, else `old`, lane by lane over two pytrees of one
    structure.

    The lanes are the last axes of every leaf (`mask.shape`, usually (B,)),
    so the mask is lined up with each leaf's trailing axes; a leaf with fewer
    axes than the mask (a scalar) comes back with the mask's shape.
    """

    def pick(a, b):
        lead = (1,) * max(jnp.ndim(a) - mask.ndim, 0)
        return jnp.where(mask.reshape(lead + mask.shape), a, b)

    return jax.tree_util.tree_map(pick, new, old)
