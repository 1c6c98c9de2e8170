"""What a controller provides: how a lane advances towards its next instant.

The lane engine (`rubjax._lanes`) asks every lane, once per loop iteration,
to advance towards its next *instant*: the end of the current revolution
(t = m T, a Poincaré sample) or, for a point whose orbit is recorded, the next
of `nsub` equally spaced instants in the revolution. A controller decides how
(how many steps, of what size, which tries to keep) and reports what happened
in an `Advance`; the engine does the rest (status, revolutions, samples, the
queue). A stepper (`rubjax._stepper`) takes the steps.
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Int, PyTree

from .._shapes import LaneBool, LaneInt, LaneState
from .._stepper.base import AbstractStepper

__all__ = [
    "AbstractController",
    "AbstractTryController",
    "Advance",
    "Target",
    "tried",
]


class Target(eqx.Module):
    """The instant each lane is heading for (lanes last).

    The instant is the (sub + 1)-th of `nsub` equally spaced instants of
    revolution `rev` (0-based, counted from the point's start); the last of
    them is the revolution's end.
    """

    rev: LaneInt
    sub: LaneInt
    nsub: LaneInt

    @property
    def last(self) -> LaneBool:
        """Whether the instant is the end of the revolution."""
        return self.sub + 1 >= self.nsub


class Advance(eqx.Module):
    """What one advance of the lanes did (lanes last).

    Attributes:
        reached: the lane reached its target instant.
        at: the state at that instant, `(n, B)` (valid where `reached`).
        check: test `check_y` with the model's failure test.
        check_y: the state to test, `(n, B)`.
        code: the controller's own verdict (`Status`: a step that collapsed,
            a step-size underflow); `Status.OK` otherwise.
        accepted, rejected: tries kept and thrown away.
    """

    reached: LaneBool
    at: LaneState
    check: LaneBool
    check_y: LaneState
    code: LaneInt
    accepted: LaneInt
    rejected: LaneInt


def tried(reached, at, accepted, rejected, y1, code) -> Advance:
    """The event of one try per lane: the failure test runs on the accepted
    states `y1`; `accepted`, `rejected` are per-lane masks of the tries."""
    return Advance(
        reached, at, accepted, y1, code, accepted.astype(jnp.int32),
        rejected.astype(jnp.int32),
    )  # fmt: skip


class AbstractController(eqx.Module):
    """How lanes step towards their instants (abstract; controllers are final).

    A controller's settings are pytree leaves (arrays) where they are numbers,
    so one compiled program serves every tolerance; what changes the program
    (a flavour, a block length) is static.

    Attributes (class variables):
        max_lanes_per_device: most lanes per device worth running side by side.
        simd_lanes: whether lane counts are rounded up to the SIMD width
            (`rubjax._schedule.lane_count`).
        required_stepper: the one stepper the controller drives, or None
            (default) for any: a controller steps only through
            `AbstractStepper`'s `init` and `step` (the time a step advanced
            is `Step.h_taken`), unless its rules need one stepper's insides
            (`Ode45` weighs the stages of ode45's pair, `ODE45_PAIR`).
    """

    max_lanes_per_device: eqx.AbstractClassVar[int]
    simd_lanes: ClassVar[bool] = True
    required_stepper: ClassVar[AbstractStepper | None] = None

    @abc.abstractmethod
    def init(
        self, stepper, model, c, T, y, n_steps, n_rev
    ) -> tuple[PyTree[Any], PyTree[Any]]:
        """`(controller state, stepper state)` of lanes starting a point at
        t = 0 from `y`; `T` the period, `n_steps` the fixed-step policy's
        count per revolution and `n_rev` the revolutions of the point (B,)."""

    @abc.abstractmethod
    def advance(
        self, stepper, model, c, T, y, state, step_state, target: Target
    ) -> tuple[LaneState, PyTree[Any], PyTree[Any], Advance]:
        """Advance every lane towards `target`; `(y, state, step_state, event)`.

        A lane that reaches its target at the end of a revolution restarts
        its clock there (the field is T-periodic; controllers that keep a
        global clock, as ode45 does, count on).
        """

    @abc.abstractmethod
    def max_tries(self) -> Int[Array, ""]:
        """The most tries per point (traced; beyond it `MAX_STEPS`)."""

    @abc.abstractmethod
    def tries_per_advance(self) -> int:
        """Steps tried per lane in one advance (host int: segments, progress)."""

    @abc.abstractmethod
    def for_points(self, n_steps, nsub, recorders) -> AbstractController:
        """The controller configured for a batch (host side, before compiling):
        `n_steps` the policy's steps per revolution and `nsub` the instants
        per kept revolution of each point (P,), and the recorders in use."""

    def check_stepper(self, stepper) -> None:
        """Refuse, with a TypeError, a stepper other than `required_stepper`
        (host side; the lane engine asks before it compiles)."""
        want = self.required_stepper
        if want is not None and stepper != want:
            raise TypeError(
                f"{type(self).__name__} drives only the stepper {want!r} (its "
                f"required_stepper), got {stepper!r}"
            )


class AbstractTryController(AbstractController):
    """A controller that tries one step per lane per advance, with a budget of
    tries per point (abstract; `PIController`, `Ode45`)."""

    max_steps: eqx.AbstractVar[Int[Array, ""]]

    def max_tries(self):
        return self.max_steps

    def tries_per_advance(self):
        return 1

    def for_points(self, n_steps, nsub, recorders):
        del n_steps, nsub, recorders
        return self
