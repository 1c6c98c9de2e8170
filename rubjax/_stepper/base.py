"""What a stepper provides: one step of a model on the lane layout, and what
that step did (`Step`)."""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
from jaxtyping import Array, Float, PyTree

__all__ = ["AbstractStepper", "Step"]


class Step(eqx.Module):
    """What one step did (lanes last), as a stepper reports it.

    Attributes:
        y1: the state where the step ended, `(n, *lanes)`.
        err: the local error estimate, the shape of `y1` (None for a method
            without one).
        state: the stepper's state after the step.
        h_taken: the time the step advanced, s, broadcasting against the
            lanes: the step asked for, or less where the stepper stopped
            short (`Switching(stop=True)` at a crossing of the switching
            surface). A controller advances its clock by it and never looks
            inside a stepper's state.
    """

    y1: Float[Array, "n ..."]
    err: Float[Array, "n ..."] | None
    state: PyTree[Any]
    h_taken: Float[Array, "..."]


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
    def step(self, model, c, t, h, y: Float[Array, "n ..."], state) -> Step:
        """One step from `(t, y)` of (at most) `h`, with the stepper's `state`:
        where it ended, its error estimate, the next state and the time it
        advanced (`Step`).

        A stepper never decides whether a step is kept: a controller does, and
        keeps `state` on a rejected try.
        """
