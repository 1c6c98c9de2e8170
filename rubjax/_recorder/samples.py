"""Poincaré samples at the kept revolutions' ends, and the tries per point."""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._settle import cycle_states
from .base import AbstractStatelessRecorder, Field, components, gather_points, put

__all__ = ["Samples", "StepCounts"]


class Samples(AbstractStatelessRecorder):
    """The state at t = m T for the kept revolutions, NaN where not reached.

    Attributes:
        components: the state components kept (None: all of them).
    """

    components: tuple[int, ...] | None = eqx.field(default=None, static=True)

    fills_settled: ClassVar[bool] = True

    def _width(self, n_state):
        return n_state if self.components is None else len(self.components)

    def fields(self):
        width = "n_state" if self.components is None else len(self.components)
        return (
            Field(
                "samples",
                ("n_keep", width),
                "float64",
                "SI",
                "the state at t = m T over the kept revolutions (NaN: not reached)",
            ),
        )

    def buffers(self, sizes):
        shape = (sizes.n_devices, sizes.points, sizes.max_keep)
        return {"samples": np.full((*shape, self._width(sizes.n_state)), np.nan)}

    def record(self, state, bufs, m, step_state, model, c):
        del model, c
        at = components(m.at, self.components).T
        bufs = put(bufs, m.kept, m.pt, {"samples": at}, m.sample)
        if m.period is not None:
            settled = m.done & (m.period > 0)
            bufs = jax.lax.cond(
                jnp.any(settled), lambda b: self._fill(b, m, settled), lambda b: b, bufs
            )
        return state, bufs, step_state

    def _fill(self, bufs, m, settled):
        """The kept samples after revolution `m.rev` of the settled lanes,
        from their cycle (each at its revolution's phase)."""
        j = jnp.arange(bufs["samples"].shape[1])[None]  # kept sample index
        after = j - m.sample[:, None]  # revolutions after the current one
        mask = settled[:, None] & (after > 0) & (j < m.n_keep[:, None])
        states = cycle_states(m.ring, m.rev, m.period, m.rev[:, None] + after)
        values = {
            "samples": jnp.moveaxis(
                components(jnp.moveaxis(states, -1, 0), self.components), 0, -1
            )
        }
        rows = jnp.broadcast_to(m.pt[:, None], mask.shape)
        return put(bufs, mask, rows, values, jnp.broadcast_to(j, mask.shape))

    def gather(self, bufs, layout):
        return {"samples": gather_points(bufs["samples"], layout, layout.n_points)}


class StepCounts(AbstractStatelessRecorder):
    """Accepted and rejected tries of each point (steps, for fixed steps)."""

    fills_settled: ClassVar[bool] = True

    def fields(self):
        # A run's diagnostics: in the record, not in checkpoints or results.
        return tuple(
            Field(k, (), "int64", "", f"tries {k} for the point", stored=False)
            for k in ("accepted", "rejected")
        )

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
