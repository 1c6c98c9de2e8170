"""What a stepper provides: one step of a model on the lane layout."""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
from jaxtyping import Array, Float, PyTree

__all__ = ["AbstractStepper"]


class AbstractStepper(eqx.Module):
    """One step of `model` from `(t, y)` to `t + h` (abstract; steppers are final).

    The state is component-major, `y` of shape `(n_state, *lanes)`, and `t`,
    `h` broadcast against the lanes (one time and step size per lane), so a
    stepper runs a whole batch of operating points in lockstep. Whatever a
    stepper carries from one step to the next (the first-same-as-last
    derivative of an embedded pair, a diffrax solver's state, tangent vectors)
    is its `state`, a pytree with the lanes last.
    """

    @abc.abstractmethod
    def init(self, model, c, t, h, y: Float[Array, "n ..."]) -> PyTree[Any]:
        """The state before the first step from `(t, y)` (a trial step `h`)."""

    @abc.abstractmethod
    def step(
        self, model, c, t, h, y: Float[Array, "n ..."], state
    ) -> tuple[Float[Array, "n ..."], Float[Array, "n ..."] | None, PyTree[Any]]:
        """`(y1, err, state1)`: the state at `t + h`, the local error estimate
        (same shape as `y`; None for a method without one) and the next state.

        A stepper never decides whether a step is kept: a controller does, and
        keeps `state` on a rejected try.
        """
