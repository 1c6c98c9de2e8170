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

Contacts shorter than a step. By default one crossing per step is resolved:
a step that enters and leaves contact within itself (a grazing orbit
touching for less than a step) ends on its first side and is not cut; its
stages straddle the kink, and the contact's whole effect on the derivative
can be missed. With `touches=True` such a step is found from g's cubic
Hermite polynomial on the step (an interior extremum on the other side,
`rubjax._stepper.instep`: a few flops per lane, the rates of g from the
state for the rotor) and cut at both ends: up to the first crossing (the
cubic's root before the extremum) on the first side, then the rest of the
step on the other side, cut where it crosses back as a crossing step is, so
that the contact ends where the other side's field takes it. Both cuts share
the one branch, taken when some lane needs it. The touch's crossing times
carry no derivative (saltation I: the derivative is the parts' at fixed
times; differentiated, the parts' O(d^4) error in d(part)/d(length), d the
contact's length, would enter multiplied by 1 / (dg/dt), large at a graze).
On a trajectory touching for 0.081 s with steps of 0.52-0.20 s the flow's
derivative then converges at order 4 or better down to ~2e-4, where the one
step inside the contact dominates (uncut: errors 0.05-0.5 that do not fall;
`tests/test_switching.py`). The same option takes, where Newton from the
secant guess fails to locate a crossing (g flat near an end: the iterates
thrown against the ends, the step then not cut at all), the root bracketed
on g's cubic. With `stop=True` touches are not looked for: stopping a try at
a touch's first crossing leaves the next try starting on the surface and
crossing back within itself, and the secant guess from there finds the root
at its start (measured: tries of zero length, over and over); that needs the
crossing bracketed away from the start (between the cubic's extremum and the
end) first.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool

from .._shapes import where_lanes
from . import instep
from .base import AbstractStepper, Step
from .pair import PairState

__all__ = ["SwitchState", "Switching"]

#: a crossing located by Newton on the interpolant whose residual |g| is
#: above this, relative to |g| at the step's ends, did not converge (a
#: converged one is at rounding, ~1e-16)
FAILED = 1e-8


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
        touches: also find contacts that begin and end within one step
            (`rubjax._stepper.instep`) and cut such a step at both ends
            (not with `stop`, see the module's docstring); and
            where Newton fails to locate a crossing (a step that crosses
            while grazing), take the root bracketed on g's cubic. Off, the
            steps are bit for bit those without either.
    """

    stepper: AbstractStepper
    stop: bool = eqx.field(default=False, static=True)
    newton_iters: int = eqx.field(default=4, static=True)
    loop_parts: bool = eqx.field(default=False, static=True)
    touches: bool = eqx.field(default=False, static=True)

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
            # other side's state there. (Touches within a try are not
            # stopped at: the next try would start on the surface and cross
            # back within itself, and the secant guess from there finds the
            # root at its start, so it would not advance.)
            f0, f1 = _end_fields(first, c, t, h, y, y1, state, inner)
            theta, yc = self._locate(model, c, h, y, y1, g1, f0, f1)
            tau = theta * h
            other = model.on_side(~side)
            inner_c = self.stepper.init(other, c, t + tau, h - tau, yc)
            y1, inner = where_lanes(cross, (yc, inner_c), (y1, inner))
            taken = jnp.where(cross, theta, 1.0) * h
            return Step(
                y1, err, SwitchState(inner, jnp.where(cross, ~side, side)), taken
            )

        if not self.touches:

            def cut(_):
                return self._split(model, c, t, h, y, state, y1, g1, inner)

            y2, err2, inner2 = jax.lax.cond(
                jnp.any(cross), cut, lambda _: (y1, err, inner), None
            )
            y1, err, inner = where_lanes(cross, (y2, err2, inner2), (y1, err, inner))
            side = jnp.where(cross, model.surface(y1, c) > 0, side)
            return Step(y1, err, SwitchState(inner, side), s.h_taken)

        # Contacts within the step: the test on every lane from the rates of
        # g at the ends (for the rotor, from the velocities in the state,
        # `instep.surface_rate`); one branch for both kinds of cut, taken
        # when some lane needs one, so that an iteration with none pays one
        # test and one branch, as before.
        touch, th_max = self._touches(model, first, c, t, h, y, y1, g1, state, inner)
        touch = touch & ~cross

        def cut(_):
            y2, err2, inner2 = self._split(model, c, t, h, y, state, y1, g1, inner)
            y2, err2, inner2 = where_lanes(cross, (y2, err2, inner2), (y1, err, inner))

            def cut3(_):
                return self._split3(model, c, t, h, y, state, y1, g1, inner, th_max)

            y3, err3, inner3 = jax.lax.cond(
                jnp.any(touch), cut3, lambda _: (y2, err2, inner2), None
            )
            return where_lanes(touch, (y3, err3, inner3), (y2, err2, inner2))

        y1, err, inner = jax.lax.cond(
            jnp.any(cross | touch), cut, lambda _: (y1, err, inner), None
        )
        # The side where the step ended: the other one, unless the second part
        # crossed back (then the next step starts on its own side).
        side = jnp.where(cross | touch, model.surface(y1, c) > 0, side)
        # Cut or not, the step ends at t + h.
        return Step(y1, err, SwitchState(inner, side), s.h_taken)

    def _touches(self, model, first, c, t, h, y, y1, g1, state, inner1):
        """(whether the step touches the other side within itself, its
        extremum), per lane, from the values and rates of g at its ends
        (`instep.touch`); no derivatives."""
        y, y1, g1 = jax.lax.stop_gradient((y, y1, g1))
        if isinstance(inner1, PairState):  # the pair carries the fields
            f0, f1 = jax.lax.stop_gradient((state.inner.k0, inner1.k0))
            g0, d0, d1 = _rates(model, c, h, y, y1, f0, f1)
        else:  # the rates without a field evaluation where the model allows
            g0 = model.surface(y, c)
            d0 = h * instep.surface_rate(model, first, c, t, y)
            d1 = h * instep.surface_rate(model, first, c, t + h, y1)
        return instep.touch(g0, g1, d0, d1, state.side)

    def _split(self, model, c, t, h, y, state, y1, g1, inner1, fixed=False):
        """The step in two parts, at the located crossing.

        Each part is a step of the wrapped stepper (the interpolant only
        places the cut), so the state at the crossing has the stepper's own
        local error rather than the interpolant's. An embedded pair's error
        estimate is the larger of the two parts', component by component:
        a controller that saw only the second part's would accept a first
        part of any error (measured: spurious scatter at 6 of 407 Figure 3
        speeds before it did).

        `fixed`: the crossing time carries no derivative (the end of a touch
        within a step, `_split3`).
        """
        first = model.on_side(state.side)
        f0, f1 = _end_fields(first, c, t, h, y, y1, state, inner1)
        theta, _ = self._locate(model, c, h, y, y1, g1, f0, f1)
        tau = jax.lax.stop_gradient(theta * h) if fixed else theta * h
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

    def _split3(self, model, c, t, h, y, state, y1, g1, inner1, th_max):
        """A step that touches the other side within itself, cut at both ends
        of the touch: up to its first crossing on its first side, then the
        rest of the step on the other side, cut where it crosses back as a
        crossing step is (`_split`), so that the touch ends where the other
        side's field takes it, not where the first side's would.

        The first crossing is the root of g's cubic before its extremum
        `th_max` (`instep.entry`); the second is located on the rest's own
        interpolant; neither carries a derivative (see below)."""
        first = model.on_side(state.side)
        f0, f1 = _end_fields(first, c, t, h, y, y1, state, inner1)
        g0, d0, d1 = _rates(model, c, h, y, y1, f0, f1)
        th1 = instep.entry(g0, g1, d0, d1, state.side, th_max)
        # The touch's crossing times carry no derivative: the field is
        # continuous across the surface, so the flow's derivative is the
        # product of the parts' at fixed times (saltation I). Differentiated,
        # they would add d(part)/d(length) - f at the crossing, an O(d^4)
        # error of the part inside the contact (its length d, not the
        # step's, so it does not fall with the step), times the crossing
        # times' sensitivity 1 / (dg/dt), large at a graze (measured: 5e-3 in
        # a monodromy whose parts at fixed times are right to 7e-5).
        tau = jax.lax.stop_gradient(th1 * h)
        part1 = self.stepper.step(first, c, t, tau, y, state.inner)
        yc = part1.y1
        # The rest, from the first crossing on the other side: where it ends
        # back on the first side (the touch ends within the step), it is cut
        # there; else the step ends in contact.
        t2, h2 = t + tau, h - tau
        other = model.on_side(~state.side)
        rest = SwitchState(self.stepper.init(other, c, t2, h2, yc), ~state.side)
        probe = self.stepper.step(other, c, t2, h2, yc, rest.inner)
        g2 = model.surface(probe.y1, c)
        back = (g2 > 0) == state.side
        y3, err3, inner3 = self._split(
            model, c, t2, h2, yc, rest, probe.y1, g2, probe.state, fixed=True
        )
        y3, err3, inner3 = where_lanes(
            back, (y3, err3, inner3), (probe.y1, probe.err, probe.state)
        )
        return y3, _larger(part1.err, err3), inner3

    def _locate(self, model, c, h, y, y1, g1, f0, f1):
        """The crossing `(theta, state there)`, at t + theta h, of the step on
        the first side.

        On the step's cubic Hermite interpolant (from its ends and the first
        side's field there, `f0`, `f1`): a secant guess from the step's two
        ends, then Newton iterations on the cubic.
        """
        at = _hermite(h, y, y1, f0, f1)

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
        # Newton from the secant guess fails where g is flat near an end (a
        # step that crosses while grazing: the root far from the guess, the
        # iterates thrown against the ends). There the root bracketed on g's
        # cubic (`instep.crossing`), to the interpolant's accuracy; elsewhere
        # Newton's root, unchanged.
        if not self.touches:
            return theta, at(theta)
        gt = model.surface(at(theta), c)
        failed = (jnp.abs(gt) > FAILED * (jnp.abs(g0) + jnp.abs(g1))) & (
            (g0 > 0) != (g1 > 0)
        )

        def bracketed(theta):
            _, d0, d1 = _rates(model, c, h, y, y1, f0, f1)
            return jnp.where(failed, instep.crossing(g0, g1, d0, d1), theta)

        # In a branch of its own: rare, and a crossing step pays it otherwise.
        theta = jax.lax.cond(jnp.any(failed), bracketed, lambda v: v, theta)
        return theta, at(theta)


def _end_fields(first, c, t, h, y, y1, state, inner1):
    """The first side's field at the step's two ends (a first-same-as-last
    pair carries them)."""
    if isinstance(inner1, PairState):
        return state.inner.k0, inner1.k0
    return first(t, y, c), first(t + h, y1, c)


def _hermite(h, y, y1, f0, f1):
    """The step's cubic Hermite interpolant, a function of theta in [0, 1]."""

    def at(theta):
        t2, t3 = theta * theta, theta * theta * theta
        return (
            (2 * t3 - 3 * t2 + 1) * y
            + (t3 - 2 * t2 + theta) * (h * f0)
            + (3 * t2 - 2 * t3) * y1
            + (t3 - t2) * (h * f1)
        )

    return at


def _rates(model, c, h, y, y1, f0, f1):
    """(g at the start, h dg/dt at the start, h dg/dt at the end) on the
    first side's field."""

    def g(u):
        return model.surface(u, c)

    g0, r0 = jax.jvp(g, (y,), (f0,))
    _, r1 = jax.jvp(g, (y1,), (f1,))
    return g0, h * r0, h * r1


def _switches(model) -> bool:
    from .._vector_field import AbstractSwitchedModel

    return isinstance(model, AbstractSwitchedModel) and model.switches()


def _larger(err1, err2):
    """A cut step's error estimate: the larger of its two parts', component
    by component (None for a stepper without one)."""
    if err2 is None:
        return None
    return jnp.where(jnp.abs(err1) > jnp.abs(err2), err1, err2)
