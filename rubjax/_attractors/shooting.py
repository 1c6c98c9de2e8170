"""Periodic steady states by shooting, differentiable by the implicit function theorem.

A period-k steady state is a fixed point of the k-revolution map
`Phi_k: u(0) -> u(kT)` (T = 2 pi / Omega). Instead of integrating hundreds of
revolutions until the transient dies away, and then back-propagating through all
of them (useless near chaos, where the sensitivities grow exponentially with the
length of the run), `periodic_core` solves `Phi_k(u) - u = 0` by Newton's method
(`optimistix.Newton`) from a warm start, and differentiates the root with
`optimistix.ImplicitAdjoint`: `du*/dp = -(dPhi_k/du - I)^-1 dPhi_k/dp`, which
costs one k-revolution tangent (or cotangent) pass and one small linear solve,
whatever the length of the transient was.

The k-revolution map is the same fixed-step RK4 integration that `simulate`
uses (`rubjax._fixed_run.run_fixed_steps`), so the steady state found here is the one a
long `simulate` run converges to, to the Newton tolerance.

The Newton iteration runs on the scaled state `z = u / scale` (1 µm for
displacements, 1 µm * Omega2 for velocities, the model's `scales`), so that its
absolute tolerance means "1e-10 µm" for every component instead of mixing metres
and metres per second.

Floquet multipliers (`floquet`) are the eigenvalues of the monodromy matrix
dPhi_k/du at the orbit, computed by forward AD (`jax.jacfwd`) of the same
fixed-step RK4 map, on the scaled state (the eigenvalues do not depend on the
scaling; the conditioning does). Nothing here assumes a rotor: the map, the
period, the scales and the coefficients all come from the model contract, so
the Mathieu and Lorenz examples work as well.

How the monodromy crosses the contact switch. The shooting map's fixed RK4
steps are cut where they cross r = R0 (`rubjax._stepper.Switching`), so that
each part is taken on one smooth piece of the switched law and forward AD
through the cut (the crossing time differentiated) gives the flow's
derivative at the method's order; the saltation matrix is the identity since
both sides' fields agree on the surface (tests/test_switching.py shows it).
Without the cut (`events=False`) the step that straddles the switch is
integrated with the stiffness of whichever side each stage lands on, and the
multipliers converge only at first order: at s = 2.60 on the torsional
period-2 orbit the largest is -1.36 at 56 steps a revolution against a
converged -1.1507 (-1.1507 with the cut). Every orbit's multipliers are
checked against a re-solve at twice the steps (`rubjax._attractors.
convergence`), and a change above `STEP_TOL` warns.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from .._checks import check_int, check_real
from .._fixed_run import run_fixed_steps
from .._params import Params
from .._solve import Solution
from .._step_policy import resolve_steps
from .._vector_field import make_model, model_params
from .convergence import StepCheck, sorted_eigvals
from .convergence import check_steps as _check
from .lane_newton import NEWTON, STEPPER, NewtonSettings, shoot_lanes, shooting_stepper

__all__ = [
    "UNIT_TOL",
    "PeriodicOrbit",
    "ShootingError",
    "classify_multipliers",
    "detect_period",
    "floquet",
    "monodromy",
    "periodic_core",
    "periodic_orbit",
    "warmup",
]


class ShootingError(RuntimeError):
    """The Newton solve for a periodic steady state failed (no silent wrong values)."""


#: multipliers within this of the unit circle count as on it ("neutral"): the
#: RK4 map of a conservative system (Mathieu) keeps them there to ~1e-9
UNIT_TOL = 1e-6

#: the int code of each stability, as results store it per orbit
STABLE, NEUTRAL, UNSTABLE = 1, 0, -1
STABILITY_CODES = {"stable": STABLE, "neutral": NEUTRAL, "unstable": UNSTABLE}


def classify_multipliers(mult, tol: float = UNIT_TOL) -> str:
    """'stable' (all |m| < 1 - tol), 'unstable' (some |m| > 1 + tol) or 'neutral'."""
    top = float(np.max(np.abs(np.asarray(mult)))) if np.size(mult) else 0.0
    if not np.isfinite(top):
        return "unstable"
    if top < 1.0 - tol:
        return "stable"
    if top > 1.0 + tol:
        return "unstable"
    return "neutral"


def stability_code(mult, tol: float = UNIT_TOL) -> int:
    """`classify_multipliers` as the int code results store (`STABILITY_CODES`)."""
    return STABILITY_CODES[classify_multipliers(mult, tol)]


class PeriodicOrbit(eqx.Module):
    """A periodic steady state (SI units: m, m/s, rad, rad/s for the rotor).

    Attributes:
        state: the state on the orbit at t = 0 (mod k T), shape (n_state,).
        samples: Poincaré samples at t = T, 2T, ..., kT, shape (k, n_state); the
            last one equals `state` to the Newton tolerance.
        orbit: the state after every fixed step over the k revolutions, shape
            (k * steps_per_rev, n_state); sample i is at t = (i + 1) T / steps_per_rev.
        residual: max-norm of (Phi_k(u) - u) / scale at the solution (scale: 1 µm
            for displacements, see module docstring), dimensionless.
        newton_steps: Newton iterations taken.
        converged: whether Newton met its tolerance and the residual check passed.
        period: k, the number of revolutions of the orbit.
        steps_per_rev: fixed RK4 steps per revolution.
        floquet: the Floquet multipliers (eigenvalues of the monodromy of the
            k-period map), complex (n_state,), largest modulus first; None when
            built without them.
        step_check: the multipliers again with twice the steps per
            revolution, and how much they moved (`StepCheck`; `.converged`
            when below `STEP_TOL`); None when not checked.
    """

    state: Float[Array, " n_state"]
    samples: Float[Array, "k n_state"]
    orbit: Float[Array, "n_orbit n_state"] | None
    residual: Float[Array, ""]
    newton_steps: Int[Array, ""]
    converged: Bool[Array, ""]
    period: int = eqx.field(static=True)
    steps_per_rev: int = eqx.field(static=True)
    floquet: np.ndarray | None = eqx.field(default=None, static=False)
    step_check: StepCheck | None = None

    def multipliers(
        self, params=None, s=None, *, model="torsional", contact="switched"
    ) -> np.ndarray:
        """Floquet multipliers (eigenvalues of dPhi_k/du at the orbit), complex (n,).

        Without arguments, the multipliers computed with the orbit (its own
        model, law and step count). With `params` and `s` they are recomputed
        for that model and contact law (the orbit's state is reused).

        Args:
            params: parameters to recompute the multipliers at; None (default)
                returns the stored ones (`ValueError` if there are none).
            s: speed ratio for the recomputation (None: 1.0).
            model, contact: the model and contact law of the recomputation
                (defaults "torsional" and "switched"; names or instances).

        The orbit is stable when all have modulus < 1; a multiplier leaving the
        unit circle at -1 is a period doubling, at +1 a fold, as a complex pair a
        Neimark-Sacker bifurcation.
        """
        if params is None:
            if self.floquet is None:
                raise ValueError(
                    "this orbit was built without multipliers; pass params and s"
                )
            return np.asarray(self.floquet)
        mdl = make_model(model, contact)
        c = mdl.coefficients(params, jnp.asarray(1.0 if s is None else s, dtype=float))
        return floquet(mdl, c, self.state, self.steps_per_rev, self.period)

    @property
    def moduli(self) -> np.ndarray:
        """|multipliers|, largest first."""
        return np.abs(self.multipliers())

    @property
    def stability(self) -> str:
        """'stable', 'unstable' or 'neutral' (within `UNIT_TOL` of the unit circle)."""
        return classify_multipliers(self.multipliers())

    @property
    def stable(self) -> bool:
        """Whether every multiplier lies inside the unit circle (by `UNIT_TOL`)."""
        return self.stability == "stable"


def _k_rev_map(model, c, u, n_steps: int, k: int, record: bool, stepper=STEPPER):
    y, _, ends, every = run_fixed_steps(model, stepper, c, u, n_steps, k, record)
    return y, ends, None if every is None else every[0]


@eqx.filter_jit
def monodromy(model, c, u, n_steps: int, k: int, events: bool = True):
    """Jacobian of the k-revolution map at `u` (n_state, n_state), by forward AD
    (steps cut at the contact switch unless `events` is False)."""
    stepper = shooting_stepper(events)
    return jax.jacfwd(lambda v: _k_rev_map(model, c, v, n_steps, k, False, stepper)[0])(
        u
    )


@eqx.filter_jit
def _scaled_monodromy(model, c, u, n_steps: int, k: int, events: bool):
    scale = model.scales(c)
    stepper = shooting_stepper(events)
    mono = jax.jacfwd(
        lambda z: _k_rev_map(model, c, z * scale, n_steps, k, False, stepper)[0] / scale
    )(u / scale)
    return mono


def floquet(model, c, u, n_steps: int, k: int, events: bool = True) -> np.ndarray:
    """Floquet multipliers of the k-period map at `u`, complex (n_state,).

    The eigenvalues of the monodromy dPhi_k/du (forward AD of the fixed-step
    RK4 map, its steps cut at the contact switch unless `events` is False, on
    the model's scaled state), sorted by decreasing modulus.
    """
    return sorted_eigvals(
        _scaled_monodromy(model, c, jnp.asarray(u, float), n_steps, k, events)
    )


def with_param(params, s, param: str, value):
    """`(params, s)` with the parameter `param` ("s" or a field name) set to `value`.

    Any field of any parameter class (an `equinox.Module`) can be set, traced
    or not: the value replaces the field's leaf (`equinox.tree_at`), so the
    class's own checks and converters are not re-run on tracers.
    """
    if param == "s":
        return params, value
    return eqx.tree_at(lambda q: getattr(q, param), params, value), s


def check_param_name(params, param: str) -> None:
    """Refuse a parameter name that is neither "s" nor a numeric field of `params`."""
    if param == "s":
        return
    names = [
        f.name
        for f in dataclasses.fields(params)
        if not f.metadata.get("static", False)
        and isinstance(getattr(params, f.name), jax.Array | np.ndarray | float)
    ]
    if param not in names:
        raise ValueError(
            f"cannot vary {param!r}: not 's' and not a numeric field of "
            f"{type(params).__name__} ({', '.join(names)})"
        )


@eqx.filter_jit
def map_and_jacobian(model, params, s, param: str, z, p, scale, n_steps: int, k: int):
    """The scaled k-period map and its Jacobian in the state and one parameter.

    Args:
        model: a model instance; params: its parameters; s: the speed ratio.
        param: the parameter `p` stands for ("s" or a field of `params`).
        z: the scaled state on the Poincaré section, u / scale (n,).
        p: the parameter's value (scalar).
        scale: the fixed state scale (n,), usually `model.scales(c)` at the start.
        n_steps, k: fixed RK4 steps per period, periods (static).

    Returns:
        `(phi, jac, ends)`: phi = Phi_k(z scale) / scale (n,); jac (n, n + 1),
        the derivative of phi in (z, p) by forward AD (`jac[:, :n]` is the
        scaled monodromy); ends (k, n), the states (SI) at the k period ends.
    """

    def G(v):
        prm, sv = with_param(params, s, param, v[-1])
        c = model.coefficients(prm, sv)
        uk, ends, _ = _k_rev_map(model, c, v[:-1] * scale, n_steps, k, False)
        phi = uk / scale
        return phi, (phi, ends)

    v = jnp.concatenate([z, jnp.reshape(p, (1,)).astype(z.dtype)])
    jac, (phi, ends) = jax.jacfwd(G, has_aux=True)(v)
    return phi, jac, ends


def newton_shoot(
    model,
    params,
    s,
    u_guess,
    n_steps: int,
    k: int,
    *,
    newton: NewtonSettings = NEWTON,
    stepper=STEPPER,
):
    """Concrete Newton shooting: one orbit on the lanes' Newton (`shoot_lanes`).

    The same Newton iteration and forward tangents as the fit's orbits
    (`rubjax._attractors.lane_newton`): full Newton on the scaled state with
    optimistix's Cauchy test, the monodromy from the state tangents of the
    last pass along the orbit (so the Floquet multipliers come at no extra
    cost).

    Returns:
        `(u, ends, mono, residual, steps, ok)`: the state (SI, n), the k
        period-end states (k, n), the scaled monodromy at `u` (n, n), the
        max-norm residual |Phi_k(u) - u| / scale, the Newton steps taken and
        whether the iteration converged to a finite point with residual < 1e-6.
    """
    c = model.coefficients(params, jnp.asarray(s, dtype=float))
    c = jax.tree_util.tree_map(lambda a: jnp.reshape(a, (1,)), c)
    u = jnp.asarray(u_guess, dtype=float)[:, None]
    shot = shoot_lanes(model, c, None, u, n_steps, k, newton, stepper)
    return (
        np.asarray(shot.state[:, 0]),
        np.asarray(shot.samples[..., 0]),
        np.asarray(shot.monodromy[0]),
        float(shot.residual[0]),
        int(shot.newton_steps[0]),
        bool(shot.ok[0]),
    )


def periodic_core(
    model,
    c,
    u_guess,
    n_steps: int,
    k: int,
    *,
    newton: NewtonSettings = NEWTON,
):
    """Traceable shooting solve, differentiable in `c` implicitly (both AD modes).

    Args:
        model: a rubjax model instance.
        c: coefficients of the equations (`Params.coefficients(s)`).
        u_guess: warm start, shape (n_state,), SI (not differentiated).
        n_steps: fixed RK4 steps per revolution (static).
        k: period in revolutions (static).
        newton: Newton's settings on the scaled state (`NewtonSettings`;
            optimistix.Newton's rtol, atol and iteration limit).

    Returns:
        `(state, samples, orbit, residual, newton_steps, success)`, as in
        `PeriodicOrbit`; `success` is a traced bool.
    """
    # The scale is a change of variables only: no gradient flows through it.
    scale = jax.lax.stop_gradient(model.scales(c))

    def F(z, c):
        u = z * scale
        uk, _, _ = _k_rev_map(model, c, u, n_steps, k, False)
        return (uk - u) / scale

    z0 = jax.lax.stop_gradient(u_guess) / scale
    sol = optx.root_find(
        F,
        optx.Newton(rtol=newton.rtol, atol=newton.atol),
        z0,
        args=c,
        max_steps=newton.max_steps,
        adjoint=optx.ImplicitAdjoint(),
        throw=False,
    )
    u = sol.value * scale
    # Independent check of the answer, not just of Newton's own bookkeeping:
    # one more k-revolution pass from the solution.
    _, samples, orbit = _k_rev_map(model, c, u, n_steps, k, True)
    residual = jnp.max(jnp.abs((samples[-1] - u) / scale))
    # 1e-6 µm: far below any measurement, far above the Newton tolerance.
    ok = (
        (sol.result == optx.RESULTS.successful)
        & (residual < 1e-6)
        & jnp.all(jnp.isfinite(u))
    )
    return u, samples, orbit, residual, sol.stats["num_steps"], ok


@eqx.filter_jit
def warmup(model, c, y0, n_steps: int, n_warm: int, n_tail: int, stepper=STEPPER):
    """Run `n_warm` periods from `y0`, then `n_tail` more, keeping their ends.

    Returns the final state (n_state,) and the tail's period-end states
    (n_tail, n_state): a transient before Newton, and samples to read a
    period from.
    """
    y, _, _, _ = run_fixed_steps(model, stepper, c, y0, n_steps, n_warm)
    y, _, ends, _ = run_fixed_steps(model, stepper, c, y, n_steps, n_tail)
    return y, ends


def detect_period(samples, *, rtol: float = 1e-3, max_period: int = 8) -> int | None:
    """Smallest k such that the Poincaré samples repeat every k revolutions.

    Args:
        samples: once-per-revolution states, shape (n, n_state) or (n, 2); only
            the first two columns (x, y) are used. Needs n >= 2 * max_period.
        rtol: tolerance relative to the largest |x|, |y| in `samples`
            (default 1e-3).
        max_period: largest period looked for (default 8).

    Returns:
        k, or None when no period up to `max_period` fits (quasi-periodic,
        chaotic, or still in its transient).
    """
    xy = np.asarray(samples)[:, :2]
    if not np.all(np.isfinite(xy)):
        return None
    amp = max(float(np.max(np.abs(xy))), 1e-300)
    for k in range(1, max_period + 1):
        if xy.shape[0] <= k:
            break
        if np.max(np.abs(xy[k:] - xy[:-k])) < rtol * amp:
            return k
    return None


def periodic_orbit(
    params=None,
    s=1.0,
    *,
    model="torsional",
    contact="switched",
    equations: str = "printed",
    period: int | None = None,
    y0=None,
    n_warmup: int = 150,
    steps_per_rev: int | None = None,
    steps_per_period: int = 48,
    rtol: float = 1e-10,
    atol: float = 1e-10,
    max_steps: int = 40,
    max_period: int = 8,
    multipliers: bool = True,
    record: bool = True,
    throw: bool = True,
    events: bool = True,
    check_steps: bool = True,
) -> PeriodicOrbit:
    """A period-k orbit by Newton shooting, with its Floquet multipliers.

    Works for any model written to the contract (`rubjax.AbstractModel`): the
    rotor models by name, or an instance such as `rubjax.examples.Mathieu()`.

    Args:
        params: the model's parameters (`model.params_type`); None (default)
            is the model's default (Table 1 `Params` for the rotor).
        s: speed ratio, dimensionless, >= 0 (default 1.0; models without one,
            like Mathieu, ignore it).
        model, contact, equations: as in `simulate` (defaults "torsional",
            "switched", "printed"). With the switched law the steps are cut
            at the switch (`events`); the smooth law's ramp (5 nm by default)
            is far shorter than a step, so its multipliers converge only at
            first order until the steps resolve it (`step_check` shows it).
        period: k in forcing periods; None detects it from the warm-up run (or
            from the samples of a `Solution` passed as `y0`). Default None.
        y0: the start: None (a run of `n_warmup` periods from rest), a state
            (n_state,) used as Newton's guess, or a `Solution` from `simulate`
            whose Poincaré samples give the period (when `period` is None) and
            whose last sample is the guess.
        n_warmup: periods of transient before Newton (when y0 is None);
            default 150.
        steps_per_rev: fixed RK4 steps per period; None (default) derives it
            from `steps_per_period`, as in `simulate`.
        steps_per_period: steps per period of the fastest natural mode
            (default 48).
        rtol, atol, max_steps: Newton settings (scaled state, see module doc);
            defaults 1e-10, 1e-10 and 40 iterations.
        max_period: the largest period detected (default 8).
        multipliers: keep the Floquet multipliers (`orbit.floquet`; they come
            with Newton's last Jacobian at no extra cost); default True.
        record: also integrate the dense orbit (`orbit.orbit`; else None);
            default True.
        throw: raise `ShootingError` if Newton fails (else check `converged`);
            default True.
        events: cut the steps where the orbit crosses the contact switch
            (default True), so that the multipliers converge at RK4's order;
            False gives the plain fixed-step map of `FixedStep()` (steps
            straddle the switch: first order).
        check_steps: also compute the multipliers with twice the steps per
            revolution (the orbit re-solved there) and report the change in
            `orbit.step_check`, warning (`StepConvergenceWarning`) when it
            exceeds `STEP_TOL` (default True; only with `multipliers`).

    Returns:
        A `PeriodicOrbit`; `.multipliers()`, `.moduli`, `.stability`, `.stable`
        give its Floquet analysis. Differentiate through `periodic_core`
        (traceable) rather than this function, which does concrete checks and
        warm-up.
    """
    check_real("s", s, lo=0.0)
    n_warmup = check_int("n_warmup", n_warmup, minimum=0)
    max_period = check_int("max_period", max_period, minimum=1)
    mdl = make_model(model, contact, equations)
    params = Params() if params is None and isinstance(model, str) else params
    params = model_params(mdl, params)
    n_steps = resolve_steps(mdl, params, s, steps_per_rev, steps_per_period)
    c = mdl.coefficients(params, jnp.asarray(s, dtype=float))
    where = f"s={float(s):g}"
    stepper = shooting_stepper(events)
    y0, k = _newton_start(
        mdl, c, y0, period, n_steps, n_warmup, max_period, where, stepper
    )
    newton = NewtonSettings(rtol=rtol, atol=atol, max_steps=max_steps)
    u, ends, mono, res, nst, ok = newton_shoot(
        mdl, params, s, y0, n_steps, k, newton=newton, stepper=stepper
    )
    if throw and not ok:
        raise ShootingError(
            f"Newton shooting for the period-{k} orbit at {where} did not "
            f"converge ({nst} steps, residual {res:.2e} of the state "
            "scale): use a longer warm-up or another period"
        )
    orbit = _record_jit(mdl, c, jnp.asarray(u), n_steps, k, stepper) if record else None
    mult = sorted_eigvals(mono) if multipliers else None
    checked = None
    if mult is not None and check_steps and ok:
        checked = _check(
            mdl, c, jnp.asarray(u), n_steps, k, mult,
            where=f"of the orbit at {where}", stepper=stepper,
        )  # fmt: skip
    return PeriodicOrbit(
        jnp.asarray(u),
        jnp.asarray(ends),
        orbit,
        jnp.asarray(res),
        jnp.asarray(nst),
        jnp.asarray(ok),
        k,
        n_steps,
        mult,
        checked,
    )


def _newton_start(mdl, c, y0, period, n_steps, n_warmup, max_period, where, stepper):
    """Newton's guess (n_state,) and the period k, from what `periodic_orbit` got.

    A `Solution` gives its last sample (and its samples' period when `period`
    is None); a state is the guess itself; None (or an unknown period) runs
    the warm-up, `n_warmup` periods from rest (none from a given state), and
    reads the period from the samples that follow.
    """
    if isinstance(y0, Solution):
        ends = np.asarray(y0.state)
        if ends.ndim != 2 or ends.shape[-1] != mdl.n_state:
            raise ValueError(
                f"the Solution's samples have shape {ends.shape}; expected "
                f"(n_keep, {mdl.n_state}) for the {mdl.name} model"
            )
        y0 = ends[-1]
        if period is None:
            period = _period_of(
                ends,
                max_period,
                f"the Solution's {ends.shape[0]} Poincaré samples at {where} "
                f"repeat with no period <= {max_period}; pass period=k",
            )
    elif y0 is None or period is None:
        start = jnp.zeros(mdl.n_state) if y0 is None else jnp.asarray(y0, dtype=float)
        warm = n_warmup if y0 is None else 0
        y0, ends = warmup(
            mdl, c, start, n_steps, warm, max(16, 2 * max_period), stepper
        )
        if period is None:
            period = _period_of(
                np.asarray(ends),
                max_period,
                f"no period <= {max_period} detected at {where} after "
                f"{warm} warm-up periods (quasi-periodic, chaotic or a slow "
                "transient); pass period=k or raise n_warmup",
            )
    k = check_int("period", period, minimum=1)
    y0 = jnp.asarray(y0, dtype=float)
    if y0.shape != (mdl.n_state,):
        raise ValueError(
            f"'y0' must have shape ({mdl.n_state},) for the {mdl.name} model, "
            f"got {y0.shape}"
        )
    return y0, k


def _period_of(samples, max_period: int, failure: str) -> int:
    """The samples' period (`detect_period`); `ShootingError(failure)` if none."""
    k = detect_period(samples, max_period=max_period)
    if k is None:
        raise ShootingError(failure)
    return k


@eqx.filter_jit
def _record_jit(model, c, u, n_steps: int, k: int, stepper=STEPPER):
    return _k_rev_map(model, c, u, n_steps, k, True, stepper)[2]
