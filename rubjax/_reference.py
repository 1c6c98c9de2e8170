"""`Reference`: `diffrax.diffeqsolve` on one point, for reference solutions.

The one method that does not run on the lane engine (sweeps refuse it): a
converged solution of one operating point, by any diffrax solver (Dopri8 by
default) under a PID step controller, for the convergence checks of the
other methods (docs/model.md).
"""

from __future__ import annotations

from typing import ClassVar

import diffrax
import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ._methods import (
    AbstractTracedMethod,
    PointRun,
    revolution_status,
    unit_steps,
)
from ._status import Status
from ._step_policy import DEFAULT_STEPS_PER_PERIOD
from ._stepper.rk4 import RK4

__all__ = ["Reference"]


class Reference(AbstractTracedMethod):
    """`diffrax.diffeqsolve` with a PID step controller (reference solutions).

    `atol` is dimensionless: it multiplies natural scales of the state (1 µm
    for displacements, 1 µm * Omega2 for velocities, 1 µm / a for the twist,
    and that * Omega2 for its rate), since the components differ by orders of
    magnitude in SI units. It does not run on lanes (sweeps refuse it).
    """

    solver: diffrax.AbstractSolver = diffrax.Dopri8()
    rtol: float = eqx.field(default=1e-9, static=True)
    atol: float = eqx.field(default=1e-9, static=True)
    max_steps: int = eqx.field(default=10_000_000, static=True)

    runs_on_lanes: ClassVar[bool] = False
    records_dense: ClassVar[bool] = False
    steps_per_period: ClassVar[int] = DEFAULT_STEPS_PER_PERIOD

    @property
    def settles(self):
        return False

    @property
    def tangent_solver(self):
        return RK4()

    def to_dict(self) -> dict[str, object]:
        return {
            "kind": "adaptive",
            "solver": type(self.solver).__name__,
            "rtol": self.rtol,
            "atol": self.atol,
            "max_steps": self.max_steps,
        }

    def lane_parts(self, model) -> None:
        del model

    def steps_per_rev(self, model, coeffs):
        return unit_steps(coeffs)

    def estimate_cost(self, model, coeffs, n_steps, n_rev):
        del model, coeffs
        return np.asarray(n_rev) * np.asarray(n_steps)

    def run_point(self, model, c, y0, *, n_rev, n_keep, n_steps, dense):
        T = model.period(c)
        ts = jnp.arange(n_rev - n_keep + 1, n_rev + 1) * T
        orbit_t, ts_all = None, ts
        if dense:
            k = jnp.arange(1, n_keep * n_steps + 1)
            orbit_t = (n_rev - n_keep) * T + k * (T / n_steps)
            ts_all = jnp.concatenate([ts, orbit_t])
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(model),
            self.solver,
            t0=0.0,
            t1=n_rev * T,
            dt0=T / n_steps,
            y0=y0,
            args=c,
            saveat=diffrax.SaveAt(ts=ts_all),
            stepsize_controller=diffrax.PIDController(
                rtol=self.rtol, atol=self.atol * model.scales(c)
            ),
            max_steps=self.max_steps,
            throw=False,
        )
        ys = sol.ys
        status = jnp.where(
            sol.result == diffrax.RESULTS.successful,
            revolution_status(model, ys[:n_keep], c),
            Status.MAX_STEPS,
        )
        orbit = ys[n_keep:] if dense else None
        return PointRun(ts, ys[:n_keep], status, orbit_t, orbit)
