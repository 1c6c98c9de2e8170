"""Settling: end a point early once its revolution-end states repeat.

A point whose state at the ends of revolutions repeats with a period k <=
`max_period` has nothing more to show: every later Poincaré sample is a
sample of the same cycle. `Settle` lets the lane engine end such a point
when it is found, and fill its remaining samples (and its final state) from
the cycle, at the phase each revolution would have had.

The test, at the end of revolution r of a point: the smallest k with
|u_r - u_{r-k}| <= tol * m and |u_{r-k} - u_{r-2k}| <= tol * m in every
state component, m the largest magnitude of that component among the three
states (the per-component amplitude that `rubjax.distinct_values` counts
against), but at least the lane's response scale (`model.error_scales(c)`):
a component that passes near zero at the sampling phase (the vertical
sample at the slowest speeds is picometres on a nanometre orbit) repeats only
to the orbit's rounding, not its own. Two repeats, not one, so that a
transient passing close to an earlier state does not end the run; only states
of the point's own run take part (r - 2k >= 1).

Which tolerance is safe: far below the integrator's own error, so that the
fill is as good as integrating on. With fixed steps the map from one
revolution's end to the next is the same every revolution, so a stable cycle
repeats to rounding and 1e-9 is met early (Figure 3's lateral sweep: 379 of
407 points, after 269 of 500 revolutions on average; the torsional twist is
lightly damped and settles later). The adaptive
engine's step sequence differs between revolutions, so its samples repeat
only to about its error (median 5e-5 of the amplitude over Figure 3): a
tight tolerance rarely ends a point there, unless its tries end at the
contact crossings (`AdaptiveStep(events=True)`): then each revolution's
tries cut the orbit at the same places, the samples repeat to ~1e-10, and
1e-8 ends most lateral points early (74 of 82 Figure 3 speeds, after 252 of
500 revolutions on average, the fill within 4.3e-8 of the amplitude of the
full run; `tests/test_settle.py`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._checks import check_int, check_real
from ._names import SETTLE_MAX_TOL  # the loosest: beyond it the fill could differ

# from the integrated samples by more than the counting rule's 1e-3
from ._shapes import LaneInt, LaneState

__all__ = ["SETTLE_MAX_TOL", "Settle", "make_settle"]


#: a lane's revolutions between two tests (every revolution is stored): the
#: test costs about as much as a fixed step, and a cycle found up to 3
#: revolutions late costs less than testing every one
CHECK_EVERY = 4


class Settle(eqx.Module):
    """The settling rule (see the module docstring).

    Attributes:
        tol: relative repeat tolerance (a traced leaf: one compiled program
            serves every value).
        max_period: the longest period looked for (static).
    """

    tol: Float[Array, ""]
    max_period: int = eqx.field(default=12, static=True)

    @property
    def ring_len(self) -> int:
        """Revolution-end states kept per lane: the last 2 max_period + 1."""
        return 2 * self.max_period + 1

    def ring(self, n_devices: int, n_state: int, lanes: int) -> np.ndarray:
        """The initial ring of states (host), `(n_devices, L, n_state, B)`."""
        return np.zeros((n_devices, self.ring_len, n_state, lanes))

    def update(self, ring, push, rev: LaneInt, at: LaneState, floor: LaneState):
        """Store `at` for the lanes `push` (their `rev`-th revolution ended)
        in slot rev mod L; return `(ring, period)`, period the detected k, 0
        where none. The test runs every `CHECK_EVERY` revolutions of a lane."""
        L, lanes = self.ring_len, jnp.arange(at.shape[1])
        slot = rev % L
        ring = ring.at[slot, :, lanes].set(
            jnp.where(push[:, None], at.T, ring[slot, :, lanes])
        )
        check = push & (rev % CHECK_EVERY == 0)
        period = jax.lax.cond(
            jnp.any(check),
            lambda: jnp.where(check, self._period(ring, rev, at, floor), 0),
            lambda: jnp.zeros_like(rev),
        )
        return ring, period

    def _period(self, ring, rev, at, floor):
        """The smallest k with two repeats at revolution `rev`, else 0."""
        L, lanes = self.ring_len, jnp.arange(at.shape[1])
        period = jnp.zeros_like(rev)
        for k in range(self.max_period, 0, -1):  # descending: the smallest wins
            b = ring[(rev - k) % L, :, lanes].T
            c = ring[(rev - 2 * k) % L, :, lanes].T
            big = jnp.maximum(jnp.maximum(jnp.abs(at), jnp.abs(b)), jnp.abs(c))
            tol = self.tol * jnp.maximum(big, floor)
            ok = jnp.all(jnp.abs(at - b) <= tol, axis=0)
            ok &= jnp.all(jnp.abs(b - c) <= tol, axis=0) & (rev - 2 * k >= 1)
            period = jnp.where(ok, k, period)
        return period


def cycle_states(ring, rev, period, R):
    """The states at revolutions `R` on the cycle detected at revolution `rev`.

    `ring` `(L, n, B)` (slot m mod L holds revolution m); `rev`, `period` per
    lane `(B,)`; `R` `(B, ...)`. Returns `(B, ..., n)`: revolution R has the
    phase of R' = rev - ((rev - R) mod period), one of the last `period`.
    """
    shape = period.shape + (1,) * (R.ndim - 1)
    k, r = jnp.maximum(period, 1).reshape(shape), rev.reshape(shape)
    src = (r - jnp.mod(r - R, k)) % ring.shape[0]
    lanes = jnp.broadcast_to(jnp.arange(ring.shape[-1]).reshape(shape), src.shape)
    return jnp.transpose(ring, (2, 0, 1))[lanes, src]  # (B, L, n) -> (B, ..., n)


def make_settle(tol, max_period: int = 12) -> Settle | None:
    """A `Settle` for a method's `settle=` setting (None: off), checked."""
    if tol is None:
        return None
    check_real("settle", tol, lo=0.0, hi=SETTLE_MAX_TOL, hi_inclusive=True)
    check_int("max_period", max_period, minimum=1, maximum=64)
    return Settle(jnp.asarray(tol, dtype=float), max_period)
