"""Poincaré samples at the kept revolutions' ends, and the tries per point."""

from __future__ import annotations

import equinox as eqx
import numpy as np

from .base import AbstractStatelessRecorder, components, gather_points, put

__all__ = ["Samples", "StepCounts"]


class Samples(AbstractStatelessRecorder):
    """The state at t = m T for the kept revolutions, NaN where not reached.

    Attributes:
        components: the state components kept (None: all of them).
    """

    components: tuple[int, ...] | None = eqx.field(default=None, static=True)

    def _width(self, n_state):
        return n_state if self.components is None else len(self.components)

    def buffers(self, sizes):
        shape = (sizes.n_devices, sizes.points, sizes.max_keep)
        return {"samples": np.full((*shape, self._width(sizes.n_state)), np.nan)}

    def record(self, state, bufs, m, step_state, model, c):
        del model, c
        at = components(m.at, self.components).T
        return state, put(bufs, m.kept, m.pt, {"samples": at}, m.sample), step_state

    def gather(self, bufs, layout):
        return {"samples": gather_points(bufs["samples"], layout, layout.n_points)}


class StepCounts(AbstractStatelessRecorder):
    """Accepted and rejected tries of each point (steps, for fixed steps)."""

    def buffers(self, sizes):
        shape = (sizes.n_devices, sizes.points)
        return {
            "accepted": np.zeros(shape, np.int32),
            "rejected": np.zeros(shape, np.int32),
        }

    def record(self, state, bufs, m, step_state, model, c):
        del model, c
        tries = {"accepted": m.accepted, "rejected": m.rejected}
        return state, put(bufs, m.done, m.pt, tries), step_state

    def gather(self, bufs, layout):
        return {
            k: gather_points(bufs[k], layout, layout.n_points).astype(np.int64)
            for k in ("accepted", "rejected")
        }
