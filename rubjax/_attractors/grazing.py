"""Where a periodic orbit meets the contact switch: crossings and grazing.

An orbit of the switched rotor crosses the switching surface g = r - R0 an
even number of times per period. Along a branch that number changes only at
a grazing: an extremum of g along the orbit passes through zero, so that the
orbit first touches the clearance circle tangentially (or leaves it). There
the shooting map is continuous with a continuous derivative (the field is
continuous across the surface, only its Jacobian jumps) but not twice
differentiable, and the multipliers change quickly though continuously:
stability can be lost or gained within a small range of the parameter, and
the branch can turn without a multiplier reaching +1 (a non-smooth fold).

`contact_profile` integrates one orbit on the same fixed-step map as the
shooting (its steps cut at the switch) and returns, per orbit:

- `crossings`: the sign changes of g between consecutive step ends over the
  k periods (one orbit period), counted cyclically;
- `graze`: the signed value of g at the orbit's extremum of g nearest zero,
  each extremum refined by the parabola through the step ends around it
  (the step ends are equally spaced in time, and g(t) is twice continuously
  differentiable at an extremum that does not sit on the surface). It
  changes sign where the crossings change, so a grazing is located as the
  zero of a scalar test function, as the smooth bifurcations are.

A touch shorter than a step shows in `graze` (positive) before it shows in
`crossings` (two step ends on the far side): the count lags the grazing by
at most the parameter change that moves the touch's width to one step.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from .._fixed_run import run_fixed_steps
from .lane_newton import STEPPER
from .shooting import with_param

__all__ = ["contact_profile", "surface_extrema"]


def surface_extrema(g):
    """The signed, parabola-refined extremum of the cyclic series `g` (N,)
    nearest zero (NaN if `g` has no interior extremum)."""
    gm, gp = jnp.roll(g, 1), jnp.roll(g, -1)
    d1, d2 = g - gm, gp - g
    curv = gp - 2.0 * g + gm
    is_ext = (d1 * d2 <= 0.0) & (curv != 0.0)
    safe = jnp.where(is_ext, curv, 1.0)
    vertex = g - (gp - gm) ** 2 / (8.0 * safe)
    # only the extrema compete for the one nearest zero
    vertex = jnp.where(is_ext, vertex, jnp.inf)
    i = jnp.argmin(jnp.abs(vertex))
    return jnp.where(jnp.any(is_ext), vertex[i], jnp.nan)


@eqx.filter_jit
def contact_profile(model, params, s, param: str, z, p, scale, n_steps: int, k: int):
    """`(crossings, graze)` of the orbit through `z` (scaled state) at `p`.

    Args: as `rubjax._attractors.shooting.map_and_jacobian`.

    Returns:
        crossings: int, sign changes of the switching function over k periods.
        graze: float, the switching function at the extremum nearest zero, in
            the model's unit of g (m for the rotor: r - R0).
    """
    prm, sv = with_param(params, s, param, p)
    c = model.coefficients(prm, sv)
    _, _, _, every = run_fixed_steps(model, STEPPER, c, z * scale, n_steps, k, True)
    g = model.surface(every[0].T, c)
    crossings = jnp.sum(jnp.sign(g) != jnp.sign(jnp.roll(g, 1)))
    return crossings, surface_extrema(g)
