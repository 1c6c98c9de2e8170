"""A whole number of equal steps per revolution: the fixed-step policy's controller.

The step is h = T / n with n the policy's count for the point (a multiple of
`rubjax._step_policy.STEP_MULTIPLE`), taken from t0 = k h, k the step's index in the
revolution, exactly as `simulate`'s fixed-step run takes it, so a point gives
the same arithmetic wherever it runs.

An advance is a *block*: `block` iterations of `unroll` steps each, with only
the stepping inside; the engine's bookkeeping (status, samples, the queue)
runs once per block. A block is never longer than the shortest stretch
between two instants of any point (the scheduler sees to it), so a lane meets
at most one instant per block; the state there is kept (`Advance.at`) while the
lane steps on to the block's end. A lane that finishes its point mid-block
runs on to the block's end and its extra steps are thrown away.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._schedule import constant_block
from .._shapes import LaneFloat, LaneInt
from .._status import Status
from .._step_policy import STEP_MULTIPLE
from .base import AbstractController, Advance

__all__ = ["UNROLL", "ConstantState", "ConstantSteps"]

#: fixed steps per loop iteration, written out in the loop body. With the
#: bookkeeping once per block, unrolling more bought no measurable run time,
#: but compile time grows with it (0.8, 1.0, 1.6, 2.2 s for 1, 2, 4, 8;
#: benchmarks/results/designs.md).
UNROLL = 2
assert STEP_MULTIPLE % UNROLL == 0


class ConstantState(eqx.Module):
    """Per lane: the step's index in the revolution, steps per revolution, h."""

    k: LaneInt
    n: LaneInt
    h: LaneFloat


class ConstantSteps(AbstractController):
    """`n` equal steps per revolution, `block * unroll` steps per advance.

    Attributes:
        block: iterations per advance (static; set by the scheduler).
        unroll: steps written out per iteration (static; divides every
            stretch between instants; `UNROLL` where it can).
    """

    block: int = eqx.field(default=1, static=True)
    unroll: int = eqx.field(default=UNROLL, static=True)

    #: past ~32 lanes per device XLA:CPU's cost per lane-step stops falling
    #: while each iteration keeps getting longer (benchmarks/results/designs.md)
    max_lanes_per_device: ClassVar[int] = 32
    #: the fixed-step loop is as fast on 10 lanes as on 16, so rounding up
    #: only adds idle lanes (Figure 3's torsional sweep: 20 lanes where 32
    #: ran ~25% longer; benchmarks/results/engine.md)
    simd_lanes: ClassVar[bool] = False

    def max_tries(self):
        return jnp.int32(2**31 - 1)

    def tries_per_advance(self):
        return self.block * self.unroll

    def for_points(self, n_steps, nsub, recorders):
        n_steps, nsub = np.asarray(n_steps), np.asarray(nsub)
        if np.any(n_steps % nsub):
            raise ValueError(
                "with fixed steps, a recorded orbit's instants must fall on steps: "
                f"the instants per revolution must divide the steps per revolution "
                f"(got {nsub.max()} instants, {n_steps.min()} steps)"
            )
        aligned = any(r.needs_aligned_instants for r in recorders)
        block, unroll = constant_block(n_steps // nsub, UNROLL, aligned)
        return ConstantSteps(block=block, unroll=unroll)

    def init(self, stepper, model, c, T, y, n_steps, n_rev):
        del n_rev
        n = jnp.asarray(n_steps, jnp.int32)
        h = T / n
        state = ConstantState(jnp.zeros_like(n), n, h)
        return state, stepper.init(model, c, jnp.zeros_like(h), h, y)

    def advance(self, stepper, model, c, T, y, state, step_state, target):
        del T
        n, h = state.n, state.h
        # The target's step index: the revolution's end, or the (sub + 1)-th
        # of nsub equal parts (nsub divides n).
        k_target = jnp.where(target.last, n, (n // target.nsub) * (target.sub + 1))
        b = n.shape[0]

        def body(_, carry):
            y, k, st, at, reached = carry
            for j in range(self.unroll):
                # Time since the start of the revolution keeps Omega t exact.
                s = stepper.step(model, c, (k + j) * h, h, y, st)
                y, st = s.y1, s.state
            k = k + self.unroll
            hit = ~reached & (k >= k_target)
            at = jnp.where(hit, y, at)
            return y, jnp.where(k >= n, 0, k), st, at, reached | hit

        init = (y, state.k, step_state, y, jnp.zeros(b, bool))
        y, k, step_state, at, reached = jax.lax.fori_loop(0, self.block, body, init)
        zero = jnp.zeros(b, jnp.int32)
        event = Advance(
            reached=reached,
            at=at,
            check=reached & target.last,
            check_y=at,
            code=zero + Status.OK,
            accepted=zero + self.block * self.unroll,
            rejected=zero,
        )
        return y, ConstantState(k, n, h), step_state, event
