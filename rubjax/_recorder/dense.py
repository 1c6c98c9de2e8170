"""Whole orbits of flagged points at `nsub` equally spaced instants per kept
revolution (the steps end on them, or, for ode45, are interpolated there)."""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import numpy as np

from .base import AbstractStatelessRecorder, Field, components, put

__all__ = ["Dense"]


class Dense(AbstractStatelessRecorder):
    """The state at (n_rev - n_keep) T + k T / nsub, k = 1 .. n_keep nsub, of
    each flagged point (`dense_points` of the engine), NaN where not reached.

    Attributes:
        components: the state components kept (None: all of them).
    """

    components: tuple[int, ...] | None = eqx.field(default=None, static=True)

    #: a point with a dense orbit never settles early (the engine's rule)
    fills_settled: ClassVar[bool] = True

    def fields(self):
        width = "n_state" if self.components is None else len(self.components)
        doc = "{point: its state at the orbit's instants} for the flagged points"
        return (
            Field(
                "dense", ("n_orbit", width), "float64", "SI", doc,
                stored=False, per_point=False,
            ),
        )  # fmt: skip

    def buffers(self, sizes):
        width = sizes.n_state if self.components is None else len(self.components)
        shape = (sizes.n_devices, sizes.dense, sizes.max_keep * sizes.max_nsub, width)
        return {"dense": np.full(shape, np.nan)}

    def record(self, state, bufs, m, step_state, model, c):
        del model, c
        at = components(m.at, self.components).T
        return (
            state,
            put(bufs, m.dense, m.slot, {"dense": at}, m.dense_index),
            step_state,
        )

    def gather(self, bufs, layout):
        return {
            "dense": {
                p: np.asarray(bufs["dense"][d, f, : layout.dense_len[p]])
                for p, (d, f) in layout.dense_where.items()
            }
        }
