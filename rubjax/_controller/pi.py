"""Per-lane error control: diffrax's PI rule, one try per lane per advance.

Each lane keeps its own step size and the controller's memory (the log of
the previous inverse error); accept or reject is a per-lane mask, so a lane
that rejects shrinks only its own step and holds back no other lane.

Steps are clipped to end exactly on the lane's next instant (t = T, where the
revolution's clock restarts at 0, or a dense instant), so the samples carry
no interpolation error. After a clipped step the unclipped proposal is kept.

Error norm: RMS over the components of
`err / (atol * model.error_scales(c) + rtol * max(|y0|, |y1|))` (each lane's
own response magnitude, `AbstractModel.error_scales`); the step factor is
`safety * e^-(p + i)/k * e_prev^(p/k)` (k = 5, the error order of the 5(4)
pairs), clipped to [1, factormax] after an accepted try and to
[factormin, safety] after a rejected one: diffrax `PIDController`'s rule.
"""

from __future__ import annotations

import math
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._shapes import LaneFloat, LaneState, where_lanes
from .._status import Status
from .base import AbstractTryController, tried

__all__ = ["ERROR_ORDER", "H_MIN_FRACTION", "PIController", "PIState"]

#: the error order of the 5(4) pairs (diffrax: min(5, 4) + 1)
ERROR_ORDER = 5.0

#: a point whose step collapses below this fraction of its period fails
H_MIN_FRACTION = 1e-13


class PIState(eqx.Module):
    """Per lane: time since the revolution's start, step size, the log of the
    previous inverse error, and the absolute tolerance per component."""

    t: LaneFloat
    h: LaneFloat
    lpe: LaneFloat
    tol: LaneState


def _leaf(v):
    return jnp.asarray(v, dtype=float)


class PIController(AbstractTryController):
    """diffrax's PI step-size rule per lane (the numbers are traced leaves).

    Build it with `PIController.from_settings`, which turns the PI
    coefficients into the exponents the rule uses.
    """

    rtol: Float[Array, ""]
    atol: Float[Array, ""]
    c1: Float[Array, ""]  # (pcoeff + icoeff) / k
    c2: Float[Array, ""]  # -pcoeff / k
    log_safety: Float[Array, ""]
    safety: Float[Array, ""]
    factormin: Float[Array, ""]
    factormax: Float[Array, ""]
    h0_fraction: Float[Array, ""]
    max_steps: Array

    max_lanes_per_device: ClassVar[int] = 64

    @classmethod
    def from_settings(
        cls, *, rtol, atol, pcoeff, icoeff, safety, factormin, factormax,
        h0_fraction, max_steps,
    ) -> PIController:  # fmt: skip
        """The controller of `AdaptiveStep`'s settings (see its docstring)."""
        return cls(
            rtol=_leaf(rtol),
            atol=_leaf(atol),
            c1=_leaf((pcoeff + icoeff) / ERROR_ORDER),
            c2=_leaf(-pcoeff / ERROR_ORDER),
            log_safety=_leaf(math.log(safety)),
            safety=_leaf(safety),
            factormin=_leaf(factormin),
            factormax=_leaf(factormax),
            h0_fraction=_leaf(h0_fraction),
            max_steps=jnp.asarray(max_steps, jnp.int32),
        )

    def init(self, stepper, model, c, T, y, n_steps, n_rev):
        del n_steps, n_rev
        h0 = self.h0_fraction * (2 * jnp.pi) / model.fastest_rate(c)
        h = jnp.minimum(h0, T)
        t = jnp.zeros_like(T)
        state = PIState(t, h, jnp.zeros_like(T), self.atol * model.error_scales(c))
        return state, stepper.init(model, c, t, h, y)

    def adapt(self, err, y0, y1, h, lpe, tol):
        """The rule: `(accept, factor, log inverse error)` of one try."""
        scale = tol + self.rtol * jnp.maximum(jnp.abs(y0), jnp.abs(y1))
        ratio = err / scale
        e2 = jnp.mean(ratio * ratio, axis=0)
        finite = jnp.isfinite(e2)
        accept = finite & (e2 < 1.0)
        # log factor = log safety + c1 log(1/e) + c2 log(1/e_prev)
        log_inv = -0.5 * jnp.log(jnp.where(finite, e2, 1.0))
        log_inv = jnp.minimum(log_inv, 50.0)  # e = 0: clipped by factormax anyway
        lf = self.log_safety + self.c1 * log_inv + self.c2 * lpe
        factor = jnp.exp(jnp.minimum(lf, 10.0))
        factor = jnp.where(
            accept,
            jnp.clip(factor, 1.0, self.factormax),
            jnp.clip(factor, self.factormin, self.safety),
        )
        return accept, jnp.where(finite, factor, self.factormin), log_inv, finite

    def advance(self, stepper, model, c, T, y, state, step_state, target):
        t, h = state.t, state.h
        last = target.last
        goal = jnp.where(last, T, (target.sub + 1) * (T / target.nsub))
        rem = goal - t
        hit = h * 1.0001 >= rem
        hu = jnp.where(hit, rem, h)
        s = stepper.step(model, c, t, hu, y, step_state)
        y1, st1, taken = s.y1, s.state, s.h_taken
        accept, factor, log_inv, finite = self.adapt(
            s.err, y, y1, hu, state.lpe, state.tol
        )
        h_new = hu * factor
        # A try that stopped short (at a switching surface, `Step.h_taken`)
        # did not reach its instant.
        hit = hit & (taken == hu)
        # After a step clipped onto an instant, keep the unclipped proposal.
        h_new = jnp.where(accept & hit, jnp.maximum(h_new, h), h_new)
        reached = accept & hit
        y = jnp.where(accept[None], y1, y)
        step_state = where_lanes(accept, st1, step_state)
        t = jnp.where(accept, jnp.where(hit, goal, t + taken), t)
        # A step that collapses (or turns NaN, e.g. from a NaN coefficient)
        # ends the point: NONFINITE if the try was not finite.
        collapsed = ~accept & ~(h_new >= H_MIN_FRACTION * T)
        all_finite = finite & jnp.all(jnp.isfinite(y1), axis=0) & jnp.isfinite(h_new)
        code = jnp.where(
            collapsed,
            jnp.where(all_finite, Status.MAX_STEPS, Status.NONFINITE),
            Status.OK,
        ).astype(jnp.int32)
        # At a revolution's end the clock restarts at 0; the FSAL derivative
        # f(T, y) stands for f(0, y) (the field is T-periodic; the phase
        # Omega T = 2 pi to rounding).
        state = PIState(
            jnp.where(reached & last, 0.0, t),
            h_new,
            jnp.where(accept, log_inv, state.lpe),
            state.tol,
        )
        return y, state, step_state, tried(reached, y, accept, ~accept, y, code)
