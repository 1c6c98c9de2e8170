"""Error-controlled tries that end where they cross the contact circle.

`Switching(stop=True)` ends a try that crosses a model's switching surface at
the crossing, so that a controller's error estimate covers one smooth piece
and the next try starts on the other side. It locates the crossing on every
lane of every try: Newton iterations on g(u(theta)), g the model's surface
and u the try's cubic Hermite interpolant, differentiated by `jax.jvp`. On
the lane layout that work is not paid per crossing but per loop iteration:
XLA:CPU runs the located crossing as ~60 more loop kernels of the iteration
(`benchmarks/hlo_kernels.py`: 106 in the loop's body against 38 without
events), and a kernel over a device's 16 lanes costs about its launch, so
every lane's iteration took 3.2 times as long (lateral Figure 3 speeds, 100
revolutions, a quiet machine: 16.1 against 5.0 µs per iteration).

`StopAtSwitch` gives the same tries for less:

* the crossing only in the iterations where some lane crosses
  (`lax.cond`); a lane crosses about once in 25 tries, so with 16 lanes a
  device skips it in about half of its iterations;
* for the rotor models, whose surface is the circle r = R0 around the
  stator's centre (0, delta) in the first two state components, the root of
  q(theta) = |p(theta)|^2 - R0^2, p the cubic Hermite interpolant of those
  two components: q and q' are polynomials in theta from the try's ends and
  the first-same-as-last derivatives (no field evaluation, no square root),
  so the secant guess and four Newton iterations fuse into a few kernels (11
  in the branch, 45 in the body in all). The root is the one Switching's
  iterations converge to (r = R0 on the same interpolant), so the tries
  agree with `Switching(stop=True)`'s to the iterations' rounding.

Other switched models (or steppers without a first-same-as-last
derivative) take `Switching(stop=True)`'s step as it is. Contacts that begin
and end inside one try are not looked for here (see `Switching`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from .._shapes import where_lanes
from .base import AbstractStepper, Step
from .pair import PairState
from .switching import Switching, SwitchState, _hermite

__all__ = ["StopAtSwitch", "circle_root"]


def _on_circle(model) -> bool:
    """Whether `model`'s surface is r - R0, r = |(u[0], u[1] - delta)|."""
    from .._rotor.model import FERotor
    from .._vector_field import AbstractRotorModel

    return isinstance(model, AbstractRotorModel | FERotor) and model.switches()


def _cubic(a, b, fa, fb, h):
    """Power-basis coefficients of the cubic Hermite interpolant on [0, 1]
    from values `a`, `b` and derivatives (per unit time) `fa`, `fb`."""
    ma, mb = h * fa, h * fb
    return a, ma, 3 * (b - a) - 2 * ma - mb, 2 * (a - b) + ma + mb


def circle_root(y, y1, f0, f1, h, centre_y, radius, newton_iters: int = 4):
    """Where a try's interpolant crosses the circle |(u0, u1 - centre_y)| =
    `radius`, as a fraction theta of the try, per lane.

    Args:
        y, y1: the states at the try's ends `(n, B)`; f0, f1 the field there.
        h: the try's length, s `(B,)`; centre_y, radius: m `(B,)`.
        newton_iters: Newton iterations after the secant guess.

    Returns:
        theta `(B,)` in [0, 1] (meaningful on lanes whose ends lie on
        opposite sides of the circle).
    """
    ax = _cubic(y[0], y1[0], f0[0], f1[0], h)
    ay = _cubic(y[1] - centre_y, y1[1] - centre_y, f0[1], f1[1], h)
    r2 = radius * radius
    q0 = ax[0] * ax[0] + ay[0] * ay[0] - r2
    x1, yy1 = y1[0], y1[1] - centre_y
    q1 = x1 * x1 + yy1 * yy1 - r2
    theta = jnp.clip(q0 / jnp.where(q0 != q1, q0 - q1, 1.0), 0.0, 1.0)
    for _ in range(newton_iters):
        px = ((ax[3] * theta + ax[2]) * theta + ax[1]) * theta + ax[0]
        py = ((ay[3] * theta + ay[2]) * theta + ay[1]) * theta + ay[0]
        dx = (3 * ax[3] * theta + 2 * ax[2]) * theta + ax[1]
        dy = (3 * ay[3] * theta + 2 * ay[2]) * theta + ay[1]
        q = px * px + py * py - r2
        dq = 2 * (px * dx + py * dy)
        step = jnp.where(dq != 0, q / jnp.where(dq != 0, dq, 1.0), 0.0)
        theta = jnp.clip(theta - step, 0.0, 1.0)
    return theta


class StopAtSwitch(AbstractStepper):
    """`Switching(stepper, stop=True)`'s tries, with the crossing located
    cheaply (see the module docstring): what `AdaptiveStep(events=True)`
    runs.

    Attributes:
        stepper: the stepper wrapped (a first-same-as-last pair for the fast
            path).
        newton_iters: Newton iterations after the secant guess.
    """

    stepper: AbstractStepper
    newton_iters: int = eqx.field(default=4, static=True)

    @property
    def switching(self) -> Switching:
        """The general stepper this one stands for."""
        return Switching(self.stepper, stop=True, newton_iters=self.newton_iters)

    def init(self, model, c, t, h, y):
        return self.switching.init(model, c, t, h, y)

    def step(self, model, c, t, h, y, state):
        if not _on_circle(model) or not isinstance(state.inner, PairState):
            return self.switching.step(model, c, t, h, y, state)
        side = state.side
        s = self.stepper.step(model.on_side(side), c, t, h, y, state.inner)
        y1, inner = s.y1, s.state
        cross = (model.surface(y1, c) > 0) != side
        taken = jnp.broadcast_to(s.h_taken, cross.shape)

        def located(_):
            f0, f1 = state.inner.k0, inner.k0
            theta = circle_root(
                y, y1, f0, f1, h, c.delta, c.R0, newton_iters=self.newton_iters
            )
            yc = _hermite(h, y, y1, f0, f1)(theta)
            tau = theta * h
            inner_c = self.stepper.init(model.on_side(~side), c, t + tau, h - tau, yc)
            out = where_lanes(cross, (yc, inner_c), (y1, inner))
            return (*out, jnp.where(cross, theta, 1.0) * h)

        y1, inner, taken = jax.lax.cond(
            jnp.any(cross), located, lambda _: (y1, inner, taken), None
        )
        return Step(y1, s.err, SwitchState(inner, jnp.where(cross, ~side, side)), taken)
