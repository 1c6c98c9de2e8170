"""Fixed steps on one run (or a batch moving together): the differentiable loop.

`simulate` with fixed steps, shooting, continuation, run-ups and the fit's
orbits integrate a whole number of steps per revolution with a fixed trip
count, so `jit`, `vmap` and both modes of `grad` go through (reverse mode
through `lax.scan`). The batched engine (`rubjax._lanes`) takes the same
steps with the same arithmetic: t0 = k h, k the step's index in the
revolution, h = T / n, so that Omega t is exact at every step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["run_fixed_steps"]


def run_fixed_steps(
    model,
    stepper,
    c,
    y0,
    n_steps: int,
    n_revs: int,
    record=False,
    state=None,
    period=None,
):
    """Integrate `n_revs` revolutions of `n_steps` fixed steps each, from t = 0.

    Args:
        model: the vector field; stepper: a `rubjax._stepper` stepper.
        c: the model's coefficients; y0: the start, `(n_state, *lanes)`.
        n_steps: steps per revolution (static); n_revs: revolutions (static).
        record: also return the state (and the stepper's state) after every step.
        state: the stepper's state at the start (default `stepper.init`).
        period: the length of a "revolution", s (default `model.period(c)`).

    Returns:
        `(y, state, ends, steps)`: the final state and stepper state, the
        states at each revolution's end `(n_revs, *y0.shape)` and, if
        `record`, the pair `(states, stepper states)` after every step, with
        a leading axis of n_revs * n_steps (else None).
    """
    h = (model.period(c) if period is None else period) / n_steps
    if state is None:
        state = stepper.init(model, c, jnp.zeros_like(h), h, y0)

    def step(k, carry):
        y, st = carry
        # Time since the start of the revolution keeps the phase Omega t exact.
        s = stepper.step(model, c, k * h, h, y, st)
        return s.y1, s.state

    if record:

        def one_rev(carry, _):
            def body(carry, k):
                carry = step(k, carry)
                return carry, carry

            carry, every = jax.lax.scan(body, carry, jnp.arange(n_steps))
            return carry, (carry[0], every)

        (y, state), (ends, every) = jax.lax.scan(one_rev, (y0, state), None, n_revs)
        every = jax.tree_util.tree_map(lambda a: a.reshape(-1, *a.shape[2:]), every)
        return y, state, ends, every

    def one_rev(carry, _):
        carry = jax.lax.fori_loop(0, n_steps, step, carry)
        return carry, carry[0]

    (y, state), ends = jax.lax.scan(one_rev, (y0, state), None, n_revs)
    return y, state, ends, None
