"""Any diffrax solver as a stepper (the fixed-step engine's RK4 by default)."""

from __future__ import annotations

import diffrax

from .base import AbstractStepper, Step
from .rk4 import RK4

__all__ = ["SolverStepper"]


class SolverStepper(AbstractStepper):
    """A diffrax solver's `init`/`step` on the lane layout, its state threaded.

    The solver's state is carried from step to step (an FSAL solver's last
    derivative, for instance), and a new point starts from `solver.init`.
    `RK4()` has no state and no error estimate: it is the fixed-step policy's
    method. Its `t0`, `t1` may be arrays over the lanes.

    Attributes:
        solver: a diffrax solver (default `RK4()`).
    """

    solver: diffrax.AbstractSolver = RK4()

    def init(self, model, c, t, h, y):
        return self.solver.init(diffrax.ODETerm(model), t, t + h, y, c)

    def step(self, model, c, t, h, y, state):
        y1, err, _, state1, _ = self.solver.step(
            diffrax.ODETerm(model), t, t + h, y, c, state, made_jump=False
        )
        return Step(y1, err, state1, h)
