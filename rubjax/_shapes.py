"""The array shapes the lane engine passes around, as jaxtyping aliases.

B is the lanes of one device, P the points of a batch (padded per device),
n the state's components. A lane engine's carry, events and outputs are
built from these, so that every module names a shape the same way.
"""

from __future__ import annotations

from jaxtyping import Array, Bool, Float, Int

__all__ = [
    "LaneBool",
    "LaneFloat",
    "LaneInt",
    "LaneState",
    "PointInt",
    "Scalar",
    "ScalarInt",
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
