"""Shooting on lanes with forward tangents: many periodic orbits, their sensitivities.

The fit evaluates, at every trial point, the periodic orbit at each measured
speed and its derivative in the fitted parameters. Written as
`vmap(jacfwd(periodic_core))`, that program nests five transformations
(batching over speeds, forward AD in the parameters, the implicit-function
rule, Newton's own Jacobian, batching of the tangents) around two nested
loops, and JAX re-traces a loop body once per nesting level and per
fixed-point pass: about 4 s of Python tracing on every new process, which no
persistent cache serves. The implicit rule's linear solve also raises through
a host callback, and a program with a host callback is never written to the
persistent cache, so its 7-8 s XLA compilation was paid again by every process
(`benchmarks/RESULTS.md`, "First-call cost").

This module computes the same quantities with one level of transformation
around one flat loop:

* the speeds are lanes of the state, `u` of shape (n_state, lanes), which
  every model's vector field takes natively (the sweep engine's layout), so no
  `vmap` over speeds is traced;
* one `lax.scan` (or `fori_loop`) runs all k * n_steps RK4 steps, with the
  time since the start of the current revolution, (i mod n_steps) h, exactly
  the value the two-level loop of `_fixed_run.run_fixed_steps` passes;
* Newton runs per lane in a `lax.while_loop` whose one pass along the orbit
  carries n + p forward tangents, step by step (`jax.jvp` of one RK4 step,
  batched over the directions): the n state directions give Newton's
  Jacobian, and at the solution the monodromy M; the p parameter directions
  give the map's derivative B there. A lane stops at the first point whose
  Newton step and residual are below tolerance, and keeps that point's pass,
  so the recorded orbit and its tangents are those of the returned state;
* the implicit function theorem gives du*/dp = (I - M)^-1 B, solved per lane
  with `jnp.linalg.solve`; the orbit's derivative is its state tangents times
  du*/dp plus its parameter tangents.

Everything is returned as arrays; nothing here is meant to be differentiated
by JAX (the tangents are computed, not traced through), and the program
contains no callback, so XLA's persistent cache keeps it and `jax.export` can
serialize it (`rubjax._program_cache`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from .._fixed_run import run_fixed_steps
from .._shapes import where_lanes
from .._stepper import RK4, SolverStepper, Switching, Tangent, TangentState

__all__ = [
    "COMPACT_STEPPER",
    "NEWTON",
    "PLAIN_STEPPER",
    "STEPPER",
    "LaneOrbits",
    "NewtonSettings",
    "lane_steps",
    "lane_warmup",
    "shoot_lanes",
    "shooting_stepper",
]

#: the shooting's steps: RK4 (the same straight-line solver as `simulate`'s:
#: no stage loop, so forward mode for Newton's Jacobians and reverse mode for
#: `jax.grad` alike), its steps cut at the contact switch so that the
#: monodromy converges at RK4's order (`rubjax._stepper.switching`), as
#: `FixedStep(events=True)` runs do
STEPPER = Switching(SolverStepper(RK4()))

#: `STEPPER` with a cut step's two parts taken in one loop around one RK4 step,
#: and the crossing's Newton iterations in a loop (`Switching.loop_parts`): the
#: same steps in a compiled shooting program a quarter the size (~12 800 XLA
#: instructions instead of ~49 000; loading it from the compilation cache
#: peaks ~120 MB above the process instead of ~410 MB). XLA contracts
#: multiply-adds differently in it, so its results differ from `STEPPER`'s in
#: the last bits (measured: monodromy entries by up to 5e-14, multiplier
#: moduli by 2e-15). For callers that hold one shooting program at a time:
#: basins' Floquet multipliers.
COMPACT_STEPPER = Switching(SolverStepper(RK4()), loop_parts=True)

#: the plain fixed-step map of `FixedStep()`: steps straddle the switch
PLAIN_STEPPER = SolverStepper(RK4())


def shooting_stepper(events: bool):
    """`STEPPER` (steps cut at the switch) or `PLAIN_STEPPER`."""
    return STEPPER if events else PLAIN_STEPPER


def lane_steps(
    model,
    c,
    y0,
    n_steps: int,
    n_revs: int,
    record: bool,
    tangents=None,
    stepper=STEPPER,
):
    """`n_revs` revolutions of `n_steps` fixed RK4 steps, on lanes.

    Args:
        model: the vector field; c: its coefficients, leaves broadcasting
            against (lanes,); y0: the state, (n_state, lanes).
        n_steps: steps per revolution (static); n_revs: revolutions (static).
        record: also return the states after every step.
        tangents: None, or `(dy0, dc)`: D tangent directions of the start
            (D, n_state, lanes) and of the coefficients (the pytree of `c`
            with a leading axis D), carried along step by step
            (`rubjax._stepper.Tangent`: the forward derivative of each step,
            batched over the D directions, so JAX transforms one step rather
            than the loop).
        stepper: the steps (`STEPPER`, or `PLAIN_STEPPER`).

    Returns:
        `(y, dy, ys, dys)`: the final state (n_state, lanes) and its tangents
        (D, n_state, lanes); if `record`, the states after every step
        (n_revs * n_steps, n_state, lanes) and their tangents (.., D,
        n_state, lanes). Entries that were not asked for are None.
    """
    if tangents is None:
        y, _, _, every = run_fixed_steps(model, stepper, c, y0, n_steps, n_revs, record)
        return y, None, None if every is None else every[0], None
    dy0, dc = tangents
    h = model.period(c) / n_steps
    inner = stepper.init(model, c, jnp.zeros_like(h), h, y0)
    state = TangentState(inner, jnp.moveaxis(dy0, 0, 1), dc)
    y, state, _, every = run_fixed_steps(
        model, Tangent(stepper, spectrum=True), c, y0, n_steps, n_revs, record,
        state=state,
    )  # fmt: skip
    dy = jnp.moveaxis(state.V, 1, 0)
    if not record:
        return y, dy, None, None
    ys, states = every
    return y, dy, ys, jnp.moveaxis(states.V, 2, 1)


@eqx.filter_jit
def lane_warmup(model, c, y0, n_steps: int, n_warm: int, n_tail: int, stepper=STEPPER):
    """`n_warm` revolutions from `y0`, then `n_tail` more keeping their ends.

    Returns the final state (n_state, lanes) and the tail's revolution-end
    states (n_tail, n_state, lanes).
    """
    y, _, _, _ = run_fixed_steps(model, stepper, c, y0, n_steps, n_warm)
    y, _, ends, _ = run_fixed_steps(model, stepper, c, y, n_steps, n_tail)
    return y, ends


class NewtonSettings(eqx.Module):
    """Newton's settings on the scaled state z = u / scale (static).

    A lane stops when both its step and its residual are below
    atol + rtol |.| in the max-norm (optimistix's Cauchy termination), or
    after `max_steps` iterations. `atol` is in units of the model's scales:
    1e-10 means 1e-16 m for the rotor's displacements.
    """

    rtol: float = eqx.field(default=1e-10, static=True)
    atol: float = eqx.field(default=1e-10, static=True)
    max_steps: int = eqx.field(default=40, static=True)


#: the default settings: far below any measurement, far above round-off
NEWTON = NewtonSettings()


class LaneOrbits(eqx.Module):
    """Periodic orbits on lanes and their derivatives in p parameters (SI units).

    Attributes:
        state: the state at t = 0 (mod kT), (n_state, lanes).
        samples: states at t = T, ..., kT, (k, n_state, lanes).
        orbit: states after every step over k revolutions, (K, n_state, lanes),
            K = k * n_steps.
        d_samples, d_orbit: their derivatives along each parameter direction,
            (p, k, n_state, lanes) and (p, K, n_state, lanes).
        monodromy: the scaled monodromy dPhi_k/du at the orbit, (lanes, n, n).
        residual: max |Phi_k(u) - u| / scale, (lanes,).
        newton_steps: Newton iterations, (lanes,).
        ok: Newton converged, the residual check passed, all finite, (lanes,).
    """

    state: Float[Array, "n lanes"]
    samples: Float[Array, "k n lanes"]
    orbit: Float[Array, "K n lanes"]
    d_samples: Float[Array, "p k n lanes"]
    d_orbit: Float[Array, "p K n lanes"]
    monodromy: Float[Array, "lanes n n"]
    residual: Float[Array, " lanes"]
    newton_steps: Int[Array, " lanes"]
    ok: Bool[Array, " lanes"]


def _unit_tangents(n: int, shape):
    """The n unit state directions, each broadcast over the lanes: (n, n, lanes)."""
    return jnp.broadcast_to(jnp.eye(n)[:, :, None], (n, n, *shape[1:]))


def _newton(evaluate, z0, kept0, newton: NewtonSettings):
    """Per-lane Newton on phi(z) - z = 0, z (n, lanes); optimistix.Newton's test.

    `evaluate(z)` is one pass along the orbit from z: it returns `(f, df,
    record)`, the map phi(z) (n, lanes), its derivative along the n unit
    directions (n, n_out, lanes), and whatever else the pass computes
    (arrays with the lanes last; `kept0` gives their shapes). A lane stops
    when both its step and its residual are below atol + rtol |.| in the
    max-norm (optimistix's Cauchy termination), and then keeps the point it
    was evaluated at, that pass and its last Newton step dz, so the loop
    holds the only pass along the orbit (the caller moves the pass's record
    along dz to first order, with its tangents: the error is O(dz^2), as
    for the Newton step itself).

    Returns `(z, dz, record, steps, converged)` per lane.
    """
    eye = jnp.eye(z0.shape[0])

    rtol, atol = newton.rtol, newton.atol

    def cond(carry):
        _, i, done, _, _, _ = carry
        return (i < newton.max_steps) & ~jnp.all(done)

    def body(carry):
        z, i, done, converged, steps, kept = carry
        f, df, record = evaluate(z)
        r = f - z
        # df[j, :, l] is column j of lane l's Jacobian of phi.
        a = jnp.moveaxis(df, (0, 1), (2, 1)) - eye  # (lanes, n, n)
        dz = -jnp.linalg.solve(a, jnp.moveaxis(r, 0, -1)[..., None])[..., 0].T
        kept = where_lanes(done, kept, (z, dz, record))
        z_new = z + dz
        step_ok = jnp.max(jnp.abs(dz) / (atol + rtol * jnp.abs(z_new)), axis=0) < 1
        f_ok = jnp.max(jnp.abs(r) / (atol + rtol * jnp.abs(r)), axis=0) < 1
        converged = converged | (~done & step_ok & f_ok)
        stuck = ~jnp.all(jnp.isfinite(z_new), axis=0)
        steps = jnp.where(done, steps, steps + 1)
        done = done | converged | stuck
        return jnp.where(done, z, z_new), i + 1, done, converged, steps, kept

    lanes = z0.shape[1:]
    init = (
        z0,
        0,
        jnp.zeros(lanes, bool),
        jnp.zeros(lanes, bool),
        jnp.zeros(lanes, int),
        (z0, jnp.zeros_like(z0), kept0),
    )
    _, _, _, converged, steps, kept = jax.lax.while_loop(cond, body, init)
    z, dz, record = kept
    return z, dz, record, steps, converged


@eqx.filter_jit
def shoot_lanes(
    model,
    c,
    c_tangents,
    u_guess,
    n_steps: int,
    k: int,
    newton: NewtonSettings = NEWTON,
    stepper=STEPPER,
) -> LaneOrbits:
    """Period-k orbits on lanes by Newton shooting, with parameter sensitivities.

    Args:
        model: a model instance.
        c: its coefficients, leaves broadcasting against (lanes,).
        c_tangents: the derivative of `c` along each of p parameter
            directions, the same pytree with a leading axis p; None for none.
        u_guess: Newton's warm start, (n_state, lanes), SI.
        n_steps: fixed RK4 steps per revolution (static); k: revolutions.
        newton: Newton's settings on the scaled state (`NewtonSettings`).
        stepper: the steps (`STEPPER`: cut at the contact switch; or
            `PLAIN_STEPPER`).

    Returns:
        A `LaneOrbits`.
    """
    # The scales are (n_state,) when no coefficient varies across the lanes:
    # give them the lane axis explicitly, rather than broadcasting by position.
    scale = model.scales(c)
    scale = jnp.broadcast_to(
        jnp.reshape(scale, scale.shape + (1,) * (u_guess.ndim - scale.ndim)),
        u_guess.shape,
    )
    n = u_guess.shape[0]
    p = 0 if c_tangents is None else jax.tree_util.tree_leaves(c_tangents)[0].shape[0]
    dirs = _directions(c, c_tangents, scale, n, p)

    def evaluate(z):
        _, _, orbit, d_orbit = lane_steps(
            model, c, z * scale, n_steps, k, True, dirs, stepper
        )
        return orbit[-1] / scale, d_orbit[-1, :n] / scale, (orbit, d_orbit)

    n_total = k * n_steps
    shapes = (
        jnp.zeros((n_total, *u_guess.shape)),
        jnp.zeros((n_total, n + p, *u_guess.shape)),
    )
    z, dz_last, (orbit, d_orbit), steps, converged = _newton(
        evaluate, u_guess / scale, shapes, newton
    )
    return _orbits(z, dz_last, orbit, d_orbit, scale, n_steps, steps, converged)


def _directions(c, c_tangents, scale, n: int, p: int):
    """The n + p tangent directions each pass along the orbit carries.

    The state directions (in SI, one scale unit each) give Newton's Jacobian
    and at the solution the monodromy; the parameter directions give the
    map's derivative in the parameters. Newton's passes carry the parameter
    directions too, so that one loop body serves both (half the code to trace
    and compile for p extra tangents per step).
    """
    shape = scale.shape
    u_dirs = jnp.concatenate([_unit_tangents(n, shape) * scale, jnp.zeros((p, *shape))])
    if not p:
        return u_dirs, None
    c_dirs = jax.tree_util.tree_map(
        lambda x, tc: jnp.concatenate([jnp.zeros((n, *jnp.shape(x))), tc]),
        c,
        c_tangents,
    )
    return u_dirs, c_dirs


def _orbits(z, dz_last, orbit, d_orbit, scale, n_steps, steps, converged):
    """The orbits at Newton's answer, their monodromy and sensitivities."""
    n = z.shape[0]
    d_orbit = jnp.moveaxis(d_orbit, 1, 0)  # (n + p, K, n, lanes)
    # The pass was made at z; the answer is Newton's last step from it, and
    # the orbit moves with it to first order (its state tangents are per
    # scaled unit): an O(dz^2) error, below 1e-20 of the scale.
    residual = jnp.max(jnp.abs(orbit[-1] / scale - z), axis=0)
    u = (z + dz_last) * scale
    orbit = orbit + jnp.einsum("jKnl,jl->Knl", d_orbit[:n], dz_last)
    ends = d_orbit[:, n_steps - 1 :: n_steps]  # (n + p, k, n, lanes)
    # Scaled monodromy and parameter derivative of the k-revolution map.
    mono = jnp.moveaxis(ends[:n, -1] / scale, (0, 1), (2, 1))  # (lanes, n, n)
    if d_orbit.shape[0] > n:
        b = jnp.moveaxis(ends[n:, -1] / scale, (0, 1), (2, 1))  # (lanes, n, p)
        dz = jnp.linalg.solve(jnp.eye(n) - mono, b)  # (lanes, n, p): d(u*/scale)/dp
        # d orbit / dp_i = sum_j (d orbit / d z_j) dz_j/dp_i + d orbit / dp_i|_u
        d_orbit = jnp.einsum("jKnl,lji->iKnl", d_orbit[:n], dz) + d_orbit[n:]
    else:
        d_orbit = d_orbit[:0]
    # `residual` is that of the evaluated point z, from its own pass along the
    # orbit. 1e-6 of the scale: far below any measurement, far above the
    # Newton tolerance.
    ok = converged & (residual < 1e-6) & jnp.all(jnp.isfinite(u), axis=0)
    return LaneOrbits(
        state=u,
        samples=orbit[n_steps - 1 :: n_steps],
        orbit=orbit,
        d_samples=d_orbit[:, n_steps - 1 :: n_steps],
        d_orbit=d_orbit,
        monodromy=mono,
        residual=residual,
        newton_steps=steps,
        ok=ok,
    )
