"""What a basin map needs of each start, in bounded memory: how its samples
repeat, and its last few samples.

For every lag k = 1 .. K, the largest difference between kept samples k
revolutions apart (in chosen components, x and y for the rotor):
`d_k = max_m max_i |u_i(m) - u_i(m - k)|` over the kept revolutions, the
quantity a period test compares with its tolerance, kept as a running maximum
per lane; and a ring of the last K kept samples (the attractor's points and
the start of a Newton solve). Nothing per revolution is stored, so a map of
any size needs K + K n numbers per start.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .base import AbstractRecorder, Field, gather_points, put

__all__ = ["Periods"]


class Ring(eqx.Module):
    """Per lane: the last K kept samples (newest first), the running d_k and
    the running amplitude."""

    last: jnp.ndarray  # (K, n, B)
    d: jnp.ndarray  # (K, B)
    amp: jnp.ndarray  # (B,)


class Periods(AbstractRecorder):
    """Running lag differences `lag_diff (P, K)`, the last K samples `last (P,
    K, n)` (oldest first, so `last[:, -1]` is the final sample) and the
    largest |u_i| of the kept samples in the compared components,
    `amplitude (P,)`.

    Attributes:
        max_period: K, the largest lag.
        components: the components compared (default x and y).
    """

    max_period: int = eqx.field(default=12, static=True)
    components: tuple[int, ...] = eqx.field(default=(0, 1), static=True)

    def fields(self):
        K = self.max_period
        return (
            Field("lag_diff", (K,), "float64", "SI", "largest |u(m) - u(m-k)|"),
            Field("last", (K, "n_state"), "float64", "SI", "last K kept samples"),
            Field("amplitude", (), "float64", "SI", "largest |u_i| kept"),
        )

    def buffers(self, sizes):
        K, n = self.max_period, sizes.n_state
        shape = (sizes.n_devices, sizes.points)
        return {
            "lag_diff": np.full((*shape, K), np.nan),
            "last": np.full((*shape, K, n), np.nan),
            "amplitude": np.full(shape, np.nan),
        }

    def lane_state(self, sizes):
        K, n, B = self.max_period, sizes.n_state, sizes.lanes
        d = sizes.n_devices
        return Ring(
            np.full((d, K, n, B), np.nan), np.zeros((d, K, B)), np.zeros((d, B))
        )

    def start(self, state, need, model, c, y, step_state):
        del model, c, y
        return (
            Ring(
                jnp.where(need, jnp.nan, state.last),
                jnp.where(need, 0.0, state.d),
                jnp.where(need, 0.0, state.amp),
            ),
            step_state,
        )

    def record(self, state, bufs, m, step_state, model, c):
        del model, c
        comps = np.asarray(self.components)
        j = m.sample + 1  # kept samples so far, this one included
        diff = jnp.max(jnp.abs(m.at[comps][None] - state.last[:, comps]), axis=1)
        lags = jnp.arange(1, self.max_period + 1)[:, None]
        grow = m.kept & (j > lags)
        d = jnp.where(grow, jnp.maximum(state.d, diff), state.d)
        last = jnp.concatenate([m.at[None], state.last[:-1]])
        last = jnp.where(m.kept, last, state.last)
        size = jnp.max(jnp.abs(m.at[comps]), axis=0)
        amp = jnp.where(m.kept, jnp.maximum(state.amp, size), state.amp)
        oldest_first = jnp.moveaxis(last[::-1], -1, 0)
        new = {"lag_diff": d.T, "last": oldest_first, "amplitude": amp}
        return Ring(last, d, amp), put(bufs, m.done, m.pt, new), step_state

    def gather(self, bufs, layout):
        return {
            k: gather_points(bufs[k], layout, layout.n_points)
            for k in ("lag_diff", "last", "amplitude")
        }
