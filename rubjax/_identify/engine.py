"""What identification takes from the simulation engine, imported in one place.

The shooting on lanes (`shoot_lanes`, `lane_warmup`, and the compact form
of their cut steps, `COMPACT_STEPPER`), the one-orbit shooting's
error and period test (`ShootingError`, `detect_period`) and the fixed-step
policy (`resolve_steps`) live in the simulation's modules; every module of
`rubjax._identify` (and the `identify` and `design` commands) imports them
from here, so that identification depends on the simulation through this
one module and a rename there is one line to change here.
"""

from .._attractors.lane_newton import COMPACT_STEPPER, lane_warmup, shoot_lanes
from .._attractors.shooting import ShootingError, detect_period
from .._step_policy import resolve_steps

__all__ = [
    "COMPACT_STEPPER",
    "ShootingError",
    "detect_period",
    "lane_warmup",
    "resolve_steps",
    "shoot_lanes",
]
