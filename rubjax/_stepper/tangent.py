"""Tangent vectors carried along a stepper's steps (forward-mode AD of a step).

Lyapunov exponents and shooting sensitivities need the derivative of the
discrete map that the engine iterates, not of the exact flow: each step is
differentiated where it is taken (`jax.jvp`; `jax.linearize` with a `vmap`
over several tangents), so the tangents are exactly those of the computed
trajectory.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp

from .base import AbstractStepper, Step

__all__ = ["Tangent", "TangentState"]


class TangentState(eqx.Module):
    """The wrapped stepper's state and the tangents: `V` is `(n, *lanes)` for
    one vector or `(n, m, *lanes)` for m; `dc`, the coefficients' derivative
    along each of the m directions (the pytree of `c` with a leading axis m),
    or None when the coefficients are held fixed."""

    inner: Any
    V: jnp.ndarray
    dc: Any = None


class Tangent(AbstractStepper):
    """`stepper` with tangent vectors riding along (the state's derivative).

    With coefficient directions (`TangentState.dc`) each tangent is the
    derivative along a direction in (state, coefficients): a parameter's
    sensitivity, carried step by step with the state's.

    Attributes:
        stepper: the stepper differentiated (its own state is not).
        spectrum: carry `(n, m, *lanes)` tangents (several directions) rather
            than one `(n, *lanes)` vector.
    """

    stepper: AbstractStepper
    spectrum: bool = eqx.field(default=False, static=True)

    def init(self, model, c, t, h, y):
        # The tangents themselves are set by whoever starts them (a recorder).
        shape = (y.shape[0], *y.shape) if self.spectrum else y.shape
        return TangentState(self.stepper.init(model, c, t, h, y), jnp.zeros(shape))

    def step(self, model, c, t, h, y, state):
        def f(u, cc):
            s = self.stepper.step(model, cc, t, h, u, state.inner)
            return s.y1, (s.err, s.state, s.h_taken)

        if state.dc is not None:
            # One forward pass per direction in (state, coefficients).
            def along(v, d):
                return jax.jvp(f, (y, c), (v, d), has_aux=True)

            y1, V1, (err, inner, taken) = jax.vmap(
                along, in_axes=(1, 0), out_axes=(None, 1, None)
            )(state.V, state.dc)
        elif self.spectrum:
            y1, lin, (err, inner, taken) = jax.linearize(
                lambda u: f(u, c), y, has_aux=True
            )
            V1 = jax.vmap(lin, in_axes=1, out_axes=1)(state.V)
        else:
            y1, V1, (err, inner, taken) = jax.jvp(
                lambda u: f(u, c), (y,), (state.V,), has_aux=True
            )
        return Step(y1, err, TangentState(inner, V1, state.dc), taken)
