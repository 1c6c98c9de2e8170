"""Contacts that begin and end inside one step: found on the step's cubic.

A step whose two ends lie on the same side of the switching surface may
still cross it twice in between (a grazing orbit touching the stator for
less than a step). Its switching function g(t) along the step is, to the
step's accuracy, the cubic Hermite polynomial of its values and rates at the
two ends (in theta = (t - t0) / h, rates times h):

    p(theta) = (2 th^3 - 3 th^2 + 1) g0 + (th^3 - 2 th^2 + th) d0
               + (3 th^2 - 2 th^3) g1 + (th^3 - th^2) d1,

with d = h (grad g . f) from the first side's field at each end. The step
touches the other side where p has an interior extremum on the other side:
the roots of the quadratic p' in (0, 1) give the extremum in closed form (a
handful of flops per lane, no field evaluation beyond the rates, which for
the rotor are the velocities already in the state), and the first crossing
is the root of p between the start and the extremum. (The second is where
the other side's field brings the step back, which the first side's cubic
does not know: `Switching` locates it on the rest of the step.)

Roots: safeguarded Newton on the cubic (bisection where Newton leaves the
bracket), without derivatives, then one Newton step that is differentiated:
at a root p = 0, so forward AD through that step gives the implicit
derivative d theta = -dp / p' of the crossing time, from the tangents of
g0, g1, d0, d1.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

__all__ = ["Cubic", "crossing", "cubic", "entry", "surface_rate", "touch"]

#: safeguarded Newton iterations per root on the cubic (bisection halves the
#: bracket where Newton leaves it; from the secant guess a simple root is at
#: rounding after ~6)
ROOT_ITERS = 10


def surface_rate(model, field, c, t, u):
    """dg/dt at (t, u) on `field` (a callable `(t, u, c)`), per lane.

    For the rotor models g depends on the position (x, y) only, whose rates
    are the velocities (vx, vy) in the state: no field evaluation. (XLA does
    not prune the rest of a field evaluated for two of its rows; measured,
    the two evaluations cost 40 % of a fixed step's iteration.) Other models:
    along their field.
    """
    from .._vector_field import AbstractRotorModel

    if isinstance(model, AbstractRotorModel):
        rate = jnp.zeros_like(u).at[0].set(u[2]).at[1].set(u[3])
    else:
        rate = field(t, u, c)
    return jax.jvp(lambda v: model.surface(v, c), (u,), (rate,))[1]


class Cubic:
    """p(theta) = a3 th^3 + a2 th^2 + a1 th + a0 per lane (plain arrays)."""

    def __init__(self, a3, a2, a1, a0):
        self.a3, self.a2, self.a1, self.a0 = a3, a2, a1, a0

    def __call__(self, th):
        return ((self.a3 * th + self.a2) * th + self.a1) * th + self.a0

    def slope(self, th):
        return (3 * self.a3 * th + 2 * self.a2) * th + self.a1

    def scaled(self, sign):
        return Cubic(sign * self.a3, sign * self.a2, sign * self.a1, sign * self.a0)


def cubic(g0, g1, d0, d1) -> Cubic:
    """The Hermite cubic on [0, 1] with values g0, g1 and slopes d0, d1."""
    return Cubic(
        2 * g0 + d0 - 2 * g1 + d1,
        -3 * g0 - 2 * d0 + 3 * g1 - d1,
        d0,
        g0,
    )


def _interior_max(q: Cubic):
    """(theta, q(theta)) of the largest interior local maximum of q on (0, 1),
    or (0.5, -inf) where there is none."""
    a, b, c = 3 * q.a3, 2 * q.a2, q.a1
    disc = b * b - 4 * a * c
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    # The stable pair of roots of a th^2 + b th + c; a local maximum of q is
    # where q'' = 2 a th + b < 0.
    qq = -0.5 * (b + jnp.where(b >= 0, root, -root))
    safe_a = jnp.where(a != 0, a, 1.0)
    safe_qq = jnp.where(qq != 0, qq, 1.0)
    cands = (
        jnp.where(a != 0, qq / safe_a, jnp.inf),
        jnp.where(qq != 0, c / safe_qq, jnp.inf),
    )
    best_th = jnp.full_like(q.a0, 0.5)
    best = jnp.full_like(q.a0, -jnp.inf)
    for th in cands:
        ok = (disc >= 0) & (th > 0) & (th < 1) & (2 * a * th + b < 0)
        th = jnp.where(ok, th, 0.5)
        val = jnp.where(ok, q(th), -jnp.inf)
        better = val > best
        best_th = jnp.where(better, th, best_th)
        best = jnp.where(better, val, best)
    return best_th, best


def touch(
    g0: Float[Array, "..."],
    g1: Float[Array, "..."],
    d0: Float[Array, "..."],
    d1: Float[Array, "..."],
    side: Bool[Array, "..."],
) -> tuple[Bool[Array, "..."], Float[Array, "..."]]:
    """Whether a step that ends on its first side crosses the surface twice
    in between, and where its extremum is (theta in (0, 1)).

    Args:
        g0, g1: the switching function at the step's ends (positive on the
            touching side).
        d0, d1: its rates there times the step (per unit theta).
        side: the step's first side (True: touching).
    """
    sign = jnp.where(side, -1.0, 1.0)  # sign * g < 0 on the first side
    q = cubic(g0, g1, d0, d1).scaled(sign)
    th_max, q_max = _interior_max(q)
    hit = (sign * g0 <= 0) & (sign * g1 < 0) & (q_max > 0)
    return hit, th_max


def _root(q: Cubic, lo, hi):
    """The root of q between lo (q <= 0) and hi (q > 0), per lane: safeguarded
    Newton, then one differentiated Newton step."""
    qs = Cubic(*(jax.lax.stop_gradient(a) for a in (q.a3, q.a2, q.a1, q.a0)))
    lo, hi = jax.lax.stop_gradient(lo), jax.lax.stop_gradient(hi)
    q_lo, q_hi = qs(lo), qs(hi)
    den = jnp.where(q_hi != q_lo, q_hi - q_lo, 1.0)
    th = jnp.clip(lo - q_lo * (hi - lo) / den, jnp.minimum(lo, hi), jnp.maximum(lo, hi))

    # Written out, not a loop: elementwise on the lanes, the iterations fuse
    # into one kernel (a loop's trips are kernels each, on XLA:CPU ~1 us a
    # trip, which a branch taken on most iterations of a sweep pays).
    for _ in range(ROOT_ITERS):
        v, dv = qs(th), qs.slope(th)
        # Keep the bracket: lo where q <= 0, hi where q > 0.
        lo = jnp.where(v <= 0, th, lo)
        hi = jnp.where(v > 0, th, hi)
        step = th - v / jnp.where(dv != 0, dv, 1.0)
        inside = (dv != 0) & ((step - lo) * (step - hi) < 0)
        th = jnp.where(inside, step, 0.5 * (lo + hi))
    th = jax.lax.stop_gradient(th)
    slope = q.slope(th)
    return th - q(th) / jnp.where(slope != 0, slope, 1.0)


def crossing(g0, g1, d0, d1):
    """The crossing (theta in [0, 1]) of a step whose ends lie on opposite
    sides, on g's cubic, bracketed by the ends; differentiable in g0, g1, d0,
    d1. (Where the ends do not cross the result is not used.)"""
    sign = jnp.where(g0 > g1, -1.0, 1.0)  # sign * g rises through zero
    q = cubic(g0, g1, d0, d1).scaled(sign)
    return jnp.clip(_root(q, jnp.zeros_like(g0), jnp.ones_like(g0)), 0.0, 1.0)


def entry(g0, g1, d0, d1, side, th_max):
    """The first crossing (theta in [0, th_max]) of a touching step, the root
    of g's cubic between the start and its extremum `th_max` (`touch`);
    differentiable in g0, g1, d0, d1. (The second crossing is where the other
    side's field takes the step back, not where this cubic, the first side's,
    would: `Switching` locates it on the rest of the step.)"""
    sign = jnp.where(side, -1.0, 1.0)
    q = cubic(g0, g1, d0, d1).scaled(sign)
    return jnp.clip(_root(q, jnp.zeros_like(th_max), th_max), 0.0, 1.0)
