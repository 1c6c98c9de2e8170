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

Locating the crossing. On the first part's cubic Hermite interpolant (the
step's two ends and the first side's field at them): a secant guess from the
values of g at the ends, then Newton iterations on the cubic, all of them
differentiated, so that forward AD through the located cut gives the
derivative of the crossing time, dtau = -dg / (dg/dtau) at the root, to the
interpolant's accuracy (O(h^4), above the order of RK4's local error). The
interpolant only places the cut: with fixed steps the part up to the cut is
then a real step of the wrapped stepper, and the rest a second one from there
on the other side's field.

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

from .._shapes import where_lanes
from .base import AbstractStepper, Step
from .pair import PairState

__all__ = ["SwitchState", "Switching"]


class SwitchState(eqx.Module):
    """The wrapped stepper's state and the side of the surface per lane."""

    inner: Any
    side: Bool[Array, "..."]


class Switching(AbstractStepper):
    """A stepper whose steps are cut where they cross the model's switching
    surface (models that are not `AbstractSwitchedModel`s, or do not switch,
    step as the wrapped stepper does).

    Attributes:
        stepper: the stepper wrapped.
        stop: a crossing step stops there (its state there from the step's
            interpolant; the time advanced, `Step.h_taken`, is the part up
            to it), for controllers
            free to choose their steps; else (fixed steps) the step goes on
            from the crossing to its end on the other side.
        newton_iters: Newton iterations that locate a crossing on the step's
            interpolant after the secant guess.
        loop_parts: take a cut step's two parts in a loop of two trips around
            one step of the wrapped stepper, and the crossing's Newton
            iterations in a loop, rather than written out: the same
            operations in a quarter of the compiled program (a shooting
            program is mostly this branch: ~12 800 XLA instructions instead
            of ~49 000, loaded from the compilation cache with a peak of
            ~120 MB instead of ~410 MB), though XLA contracts multiply-adds
            differently in it, so results differ from the written-out steps'
            in the last bits.
    """

    stepper: AbstractStepper
    stop: bool = eqx.field(default=False, static=True)
    newton_iters: int = eqx.field(default=4, static=True)
    loop_parts: bool = eqx.field(default=False, static=True)

    def init(self, model, c, t, h, y):
        if not _switches(model):
            return self.stepper.init(model, c, t, h, y)
        side = model.surface(y, c) > 0
        inner = self.stepper.init(model.on_side(side), c, t, h, y)
        return SwitchState(inner, side)

    def step(self, model, c, t, h, y, state):
        if not _switches(model):
            return self.stepper.step(model, c, t, h, y, state)
        side = state.side
        first = model.on_side(side)
        s = self.stepper.step(first, c, t, h, y, state.inner)
        y1, err, inner = s.y1, s.err, s.state
        g1 = model.surface(y1, c)
        cross = (g1 > 0) != side
        if self.stop:
            # Cheap enough to compute on every lane (no branch to carry the
            # loop's state through): the crossing on the interpolant, and the
            # other side's state there.
            theta, yc = self._locate(model, first, c, t, h, y, y1, g1, state, inner)
            tau = theta * h
            other = model.on_side(~side)
            inner_c = self.stepper.init(other, c, t + tau, h - tau, yc)
            y1, inner = where_lanes(cross, (yc, inner_c), (y1, inner))
            taken = jnp.where(cross, theta, 1.0) * h
            return Step(
                y1, err, SwitchState(inner, jnp.where(cross, ~side, side)), taken
            )

        def cut(_):
            return self._split(model, c, t, h, y, state, y1, g1, inner)

        y2, err2, inner2 = jax.lax.cond(
            jnp.any(cross), cut, lambda _: (y1, err, inner), None
        )
        y1, err, inner = where_lanes(cross, (y2, err2, inner2), (y1, err, inner))
        # The side where the step ended: the other one, unless the second part
        # crossed back (then the next step starts on its own side).
        side = jnp.where(cross, model.surface(y1, c) > 0, side)
        # Cut or not, the step ends at t + h.
        return Step(y1, err, SwitchState(inner, side), s.h_taken)

    def _split(self, model, c, t, h, y, state, y1, g1, inner1):
        """The step in two parts, at the located crossing.

        Each part is a step of the wrapped stepper (the interpolant only
        places the cut), so the state at the crossing has the stepper's own
        local error rather than the interpolant's. An embedded pair's error
        estimate is the larger of the two parts', component by component:
        a controller that saw only the second part's would accept a first
        part of any error (measured: spurious scatter at 6 of 407 Figure 3
        speeds before it did).
        """
        first = model.on_side(state.side)
        theta, _ = self._locate(model, first, c, t, h, y, y1, g1, state, inner1)
        tau = theta * h
        if self.loop_parts:
            return self._parts_in_loop(model, c, t, h, tau, y, state)
        part1 = self.stepper.step(first, c, t, tau, y, state.inner)
        yc, err1 = part1.y1, part1.err
        other = model.on_side(~state.side)
        inner = self.stepper.init(other, c, t + tau, h - tau, yc)
        part2 = self.stepper.step(other, c, t + tau, h - tau, yc, inner)
        return part2.y1, _larger(err1, part2.err), part2.state

    def _parts_in_loop(self, model, c, t, h, tau, y, state):
        """`_split`'s two parts, as two trips of one `lax.scan`: the first
        from t for tau on the starting side, with the step's own stepper
        state, the second from t + tau for h - tau on the other side, from
        that side's fresh state."""
        parts = (
            jnp.arange(2),
            jnp.stack([state.side, ~state.side]),
            jnp.stack([jnp.broadcast_to(t, tau.shape), t + tau]),
            jnp.stack([tau, h - tau]),
        )

        def part(y0, xs):
            i, side, t0, h0 = xs
            on = model.on_side(side)
            fresh = self.stepper.init(on, c, t0, h0, y0)
            inner0 = jax.tree_util.tree_map(
                lambda a, b: jnp.where(i == 0, a, b), state.inner, fresh
            )
            s = self.stepper.step(on, c, t0, h0, y0, inner0)
            return s.y1, (s.err, s.state)

        y2, (errs, inners) = jax.lax.scan(part, y, parts)
        inner = jax.tree_util.tree_map(lambda a: a[1], inners)
        return y2, None if errs is None else _larger(errs[0], errs[1]), inner

    def _locate(self, model, first, c, t, h, y, y1, g1, state, inner1):
        """The crossing `(theta, state there)`, at t + theta h, of the step on
        the first side.

        On the step's cubic Hermite interpolant (from its ends and the first
        side's field there, which a first-same-as-last pair carries): a secant
        guess from the step's two ends, then Newton iterations on the cubic.
        """
        if isinstance(inner1, PairState):
            f0, f1 = state.inner.k0, inner1.k0
        else:
            f0, f1 = first(t, y, c), first(t + h, y1, c)

        def at(theta):
            t2, t3 = theta * theta, theta * theta * theta
            return (
                (2 * t3 - 3 * t2 + 1) * y
                + (t3 - 2 * t2 + theta) * (h * f0)
                + (3 * t2 - 2 * t3) * y1
                + (t3 - t2) * (h * f1)
            )

        def newton(theta):
            gt, dg = jax.jvp(
                lambda v: model.surface(at(v), c), (theta,), (jnp.ones_like(theta),)
            )
            safe = jnp.where(dg != 0, dg, 1.0)
            return jnp.clip(theta - jnp.where(dg != 0, gt / safe, 0.0), 0.0, 1.0)

        g0 = model.surface(y, c)
        # The secant guess (opposite signs on the lanes that cross; elsewhere
        # the result is not used).
        den = jnp.where(g0 != g1, g0 - g1, 1.0)
        theta = jnp.clip(g0 / den, 0.0, 1.0)
        if self.loop_parts:  # the same iterations, one of them in the program
            theta = jax.lax.fori_loop(
                0, self.newton_iters, lambda _, v: newton(v), theta
            )
        else:
            for _ in range(self.newton_iters):
                theta = newton(theta)
        return theta, at(theta)


def _switches(model) -> bool:
    from .._vector_field import AbstractSwitchedModel

    return isinstance(model, AbstractSwitchedModel) and model.switches()


def _larger(err1, err2):
    """A cut step's error estimate: the larger of its two parts', component
    by component (None for a stepper without one)."""
    if err2 is None:
        return None
    return jnp.where(jnp.abs(err1) > jnp.abs(err2), err1, err2)
