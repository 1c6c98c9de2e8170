"""Steps cut where they cross a switching surface: every part on one smooth piece.

The switched contact law is continuous in force with a jump in stiffness at
r = R0. A step that straddles the surface integrates across the kink, which
costs the method its order, and forward derivatives through it (monodromy,
Floquet multipliers, Lyapunov tangents, shooting sensitivities) converge only
at first order in the step. `Switching` wraps a stepper so that each step is
taken on the side of the surface where it starts, with that side's field
extended smoothly across the surface (`AbstractSwitchedModel.field`); when
the step ends on the other side, the crossing is located and the step is cut
there: from t to t + tau on the first side, from t + tau to t + h on the
other. A step still ends at t + h, so fixed steps keep their grid and samples
their instants.

Locating the crossing. tau solves g(step(y, tau)) = 0, with g the model's
switching function and `step` the wrapped stepper on the first side: the
crossing of the discrete map itself, not of an interpolant. A secant guess
from the step's ends, then Newton iterations (d/dtau by forward AD) with no
derivative carried, then one last Newton update with it, so that forward AD
through the located tau gives the implicit-function derivative
dtau = -dg / (dg/dtau) at the root: the derivative of the crossing time that
the flow's derivative through the surface needs.

Saltation. Across the surface the flow's derivative is multiplied by
S = I + (f+ - f-) grad g^T / (grad g . f-). For the rotor both sides' fields
agree on the surface (the contact force and the friction force, mu times it,
vanish there), so S = I (`tests/test_switching.py` checks the fields on the
surface), and the derivative of the cut step (each part on its own smooth
field, the crossing time differentiated) is the derivative of the flow.

One crossing per step is resolved. A step that enters and leaves contact
within itself (a grazing orbit touching for less than a step) ends on its
first side and is not cut; its stages straddle the kink as before.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool

from .base import AbstractStepper

__all__ = ["SwitchState", "Switching"]


class SwitchState(eqx.Module):
    """The wrapped stepper's state and the side of the surface per lane."""

    inner: Any
    side: Bool[Array, "..."]


def _where(mask, a, b):
    return jax.tree_util.tree_map(
        lambda x, y: (
            jnp.where(mask.reshape((1,) * (jnp.ndim(x) - 1) + (-1,)), x, y)
            if jnp.ndim(x)
            else jnp.where(mask, x, y)
        ),
        a,
        b,
    )


class Switching(AbstractStepper):
    """A stepper whose steps are cut where they cross the model's switching
    surface (models that are not `AbstractSwitchedModel`s, or do not switch,
    step as the wrapped stepper does).

    Attributes:
        stepper: the stepper wrapped.
        newton_iters: Newton iterations that locate a crossing after the
            secant guess (plus one more carrying the derivative).
    """

    stepper: AbstractStepper
    newton_iters: int = eqx.field(default=3, static=True)

    def init(self, model, c, t, h, y):
        if not _switches(model):
            return self.stepper.init(model, c, t, h, y)
        side = model.surface(y, c) > 0
        return SwitchState(self.stepper.init(model.on_side(side), c, t, h, y), side)

    def step(self, model, c, t, h, y, state):
        if not _switches(model):
            return self.stepper.step(model, c, t, h, y, state)
        side = state.side
        y1, err, inner = self.stepper.step(model.on_side(side), c, t, h, y, state.inner)
        g1 = model.surface(y1, c)
        cross = (g1 > 0) != side

        def cut(_):
            return self._cut(model, c, t, h, y, state, y1, g1)

        y2, err2, inner2 = jax.lax.cond(
            jnp.any(cross), cut, lambda _: (y1, err, inner), None
        )
        y1, err, inner = _where(cross, (y2, err2, inner2), (y1, err, inner))
        # The side where the step ended (after a cut, the other one, unless the
        # second part crossed back: then the next step starts on its own side).
        side = jnp.where(cross, model.surface(y1, c) > 0, side)
        return y1, err, SwitchState(inner, side)

    def _cut(self, model, c, t, h, y, state, y1, g1):
        """The step in two parts, at the located crossing."""
        first = model.on_side(state.side)
        tau = self._locate(model, first, c, t, h, y, state.inner, g1)
        yc, err_c, _ = self.stepper.step(first, c, t, tau, y, state.inner)
        other = model.on_side(~state.side)
        inner = self.stepper.init(other, c, t + tau, h - tau, yc)
        y2, err2, inner2 = self.stepper.step(other, c, t + tau, h - tau, yc, inner)
        err = None if err2 is None else err_c + err2
        return y2, err, inner2

    def _locate(self, model, first, c, t, h, y, inner, g1):
        """The crossing time tau in (0, h) of the step on the first side."""

        def g(tau):
            return model.surface(self.stepper.step(first, c, t, tau, y, inner)[0], c)

        def newton(tau):
            gt, dg = jax.jvp(g, (tau,), (jnp.ones_like(tau),))
            safe = jnp.where(dg != 0, dg, 1.0)
            return jnp.clip(tau - jnp.where(dg != 0, gt / safe, 0.0), 0.0, h)

        g0 = model.surface(y, c)
        # The secant guess from the step's two ends (opposite signs on the
        # lanes that cross; elsewhere tau is not used).
        den = jnp.where(g0 != g1, g0 - g1, 1.0)
        tau = jax.lax.stop_gradient(jnp.clip(h * g0 / den, 0.0, h))
        for _ in range(self.newton_iters):
            tau = jax.lax.stop_gradient(newton(tau))
        # The last update carries the derivative: at the root it is the
        # implicit function's, -dg / (dg/dtau).
        return newton(tau)


def _switches(model) -> bool:
    from .._vector_field import AbstractSwitchedModel

    return isinstance(model, AbstractSwitchedModel) and model.switches()
