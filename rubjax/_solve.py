"""One operating point: integrate a model from rest and sample it once a revolution.

The unit of work is `simulate(params, s)`: integrate `n_rev` shaft revolutions
(T = 2 pi / Omega each) and return the state at t = mT for the last `n_keep`
revolutions (the Poincaré samples of the paper's bifurcation diagrams).

Two integration methods, both built on diffrax solvers:

* `FixedStep` (default): a whole number of steps per revolution, so the samples
  fall exactly on step boundaries and need no interpolation. The steps are
  driven by `solver.step` inside `lax.scan`/`fori_loop`: no step-size control
  to carry, which keeps each step cheap, makes every run of a batch do the
  same work per revolution, and makes reverse-mode `grad` a plain scan.
* `Adaptive`: `diffrax.diffeqsolve` with a PID controller, for reference
  solutions and convergence checks.
"""

from __future__ import annotations

import dataclasses

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._adaptive import AdaptiveStep, simulate_point
from ._checks import check_int, check_real, check_step_budget
from ._classic import Classic, classic_run
from ._params import Params
from ._status import Status, first_failure
from ._stepper.rk4 import RK4
from ._steps import DEFAULT_STEPS_PER_PERIOD, fixed_steps_array, is_traced
from ._vector_field import AbstractModel, make_model, model_params

__all__ = [
    "Adaptive",
    "FixedStep",
    "Solution",
    "fixed_step_revs",
    "resolve_steps",
    "revolution_status",
    "simulate",
]


class FixedStep(eqx.Module):
    """A diffrax solver with a fixed whole number of steps per revolution.

    The step count per revolution is `ceil(steps_per_period * T / T_fast)`,
    rounded up to a multiple of `STEP_MULTIPLE`, with T the revolution period
    and T_fast = 2 pi / max(Omega2, sqrt(Kt/J)) the period of the fastest
    natural mode (contact, or torsion for very stiff shafts). The default,
    classic RK4 at 48 steps per fast period, keeps the Poincaré samples within
    1e-3 of the response amplitude of a converged reference in periodic
    regimes (measured at most 3e-4 at s = 1.4, 2.85, 3.85; docs/model.md,
    tests/test_convergence.py). The stiffness jump of the switched law limits
    the convergence order, so finer steps help irregularly.
    """

    solver: diffrax.AbstractSolver = RK4()
    steps_per_period: int = eqx.field(default=DEFAULT_STEPS_PER_PERIOD, static=True)

    def __check_init__(self):
        check_int("steps_per_period", self.steps_per_period, minimum=4)

    def to_dict(self) -> dict[str, object]:
        """The method's settings as JSON-ready values (file metadata)."""
        return {
            "kind": "fixed_step",
            "solver": type(self.solver).__name__,
            "steps_per_period": self.steps_per_period,
        }


class Adaptive(eqx.Module):
    """`diffrax.diffeqsolve` with a PID step controller (reference solutions).

    `atol` is dimensionless: it multiplies natural scales of the state (1 µm
    for displacements, 1 µm * Omega2 for velocities, 1 µm / a for the twist,
    and that * Omega2 for its rate), since the components differ by orders of
    magnitude in SI units.
    """

    solver: diffrax.AbstractSolver = diffrax.Dopri8()
    rtol: float = eqx.field(default=1e-9, static=True)
    atol: float = eqx.field(default=1e-9, static=True)
    max_steps: int = eqx.field(default=10_000_000, static=True)

    def to_dict(self) -> dict[str, object]:
        """The method's settings as JSON-ready values (file metadata)."""
        return {
            "kind": "adaptive",
            "solver": type(self.solver).__name__,
            "rtol": self.rtol,
            "atol": self.atol,
            "max_steps": self.max_steps,
        }


class Solution(eqx.Module):
    """Result of `simulate` (SI units).

    Attributes:
        t: sample times m T of the kept revolutions, s, shape (n_keep,).
        state: state at those times, shape (n_keep, n_state); columns are
            `state_names` (x, y, vx, vy[, theta, omega]).
        status: a `Status` code, int scalar.
        orbit_t: times of the dense orbit over the kept revolutions, s, shape
            (n_keep * steps_per_rev,), or None unless `dense=True`.
        orbit: state along the orbit, shape (n_keep * steps_per_rev, n_state).
        lyapunov: the largest Lyapunov exponent, 1/s (or the spectrum,
            (n_state,)), or None unless `simulate(..., lyapunov=...)` asked.
    """

    t: Float[Array, " n_keep"]
    state: Float[Array, "n_keep n_state"]
    status: Int[Array, ""]
    orbit_t: Float[Array, " n_orbit"] | None = None
    orbit: Float[Array, "n_orbit n_state"] | None = None
    state_names: tuple[str, ...] = eqx.field(static=True, default=())
    lyapunov: Float[Array, "..."] | None = None

    @property
    def x(self):
        """Horizontal displacement at the samples, m."""
        return self.state[..., 0]

    @property
    def y(self):
        """Vertical displacement at the samples, m."""
        return self.state[..., 1]

    @property
    def theta(self):
        """Twist phi - Omega t at the samples, rad (torsional model only)."""
        if "theta" not in self.state_names:
            raise AttributeError("the lateral model has no twist theta")
        return self.state[..., 4]


def revolution_status(model: AbstractModel, ends, c) -> Int[Array, ""]:
    """Status of a run from its once-per-revolution states `ends` (n_rev, n_state).

    The code of the first failing revolution, as the sweep engine latches it,
    so that `simulate` and `sweep` report the same status for the same run.
    """
    return first_failure(model.failure(ends.T, c))


def resolve_steps(
    model: AbstractModel,
    params,
    s,
    steps_per_rev: int | None,
    steps_per_period: int = DEFAULT_STEPS_PER_PERIOD,
    *,
    multiple_of: int | None = None,
) -> int:
    """The fixed step count per revolution: the caller's, or the policy's.

    The policy's count (the max over `s`) is raised to a multiple of
    `multiple_of` when given, e.g. so that orbit points fall on steps.
    """
    if steps_per_rev is not None:
        return check_int("steps_per_rev", steps_per_rev, minimum=1)
    n = int(np.max(fixed_steps_array(model, params, s, steps_per_period)))
    if multiple_of:
        n = multiple_of * -(-n // multiple_of)
    return n


# ---------------------------------------------------------------------------
# the integrators


def fixed_step_revs(model, solver, c, y0, T, n_steps: int, n_revs: int, record: bool):
    """Integrate `n_revs` revolutions of `n_steps` fixed steps each.

    Args:
        model: the vector field; solver: a diffrax solver (RK4 by default).
        c: the model's coefficients; y0: initial state (n_state,).
        T: the period, s; n_steps: steps per period; n_revs: periods.
        record: also return the state after every step.

    Returns the final state, the states at each revolution end (n_revs, n), and
    if `record`, the states after every step (n_revs * n_steps, n).
    """
    term = diffrax.ODETerm(model)
    h = T / n_steps

    def step(k, y, st):
        # Time since the start of the revolution keeps the phase Omega t exact.
        t0 = k * h
        y1, _, _, st1, _ = solver.step(term, t0, t0 + h, y, c, st, made_jump=False)
        return y1, st1

    st0 = solver.init(term, 0.0, h, y0, c)

    if record:

        def one_rev(carry, _):
            def body(carry, k):
                y, st = step(k, *carry)
                return (y, st), y

            carry, ys = jax.lax.scan(body, carry, jnp.arange(n_steps))
            return carry, (carry[0], ys)

        (y, _), (ends, ys) = jax.lax.scan(one_rev, (y0, st0), None, length=n_revs)
        return y, ends, ys.reshape(-1, y0.shape[-1])

    def one_rev(carry, _):
        carry = jax.lax.fori_loop(0, n_steps, lambda k, ca: step(k, *ca), carry)
        return carry, carry[0]

    (y, _), ends = jax.lax.scan(one_rev, (y0, st0), None, length=n_revs)
    return y, ends, None


@eqx.filter_jit
def _simulate_core(
    model, method, params, s, y0, n_steps: int, n_rev: int, n_keep: int, dense: bool
):
    # The coefficients are computed inside the compiled program, as the sweep
    # does: eagerly, each of their operations would compile a program of its own.
    c = model.coefficients(params, s)
    T = model.period(c)
    m = jnp.arange(n_rev - n_keep + 1, n_rev + 1)
    if isinstance(method, FixedStep):
        n_trans = n_rev - n_keep
        y, ends0, _ = fixed_step_revs(
            model, method.solver, c, y0, T, n_steps, n_trans, False
        )
        _, ends1, ys = fixed_step_revs(
            model, method.solver, c, y, T, n_steps, n_keep, dense
        )
        ends = jnp.concatenate([ends0, ends1])
        status = revolution_status(model, ends, c)
        orbit_t = None
        if dense:
            k = jnp.arange(1, n_keep * n_steps + 1)
            orbit_t = (n_trans * n_steps + k) * (T / n_steps)
        return Solution(m * T, ends1, status, orbit_t, ys, model.state_names)

    # Adaptive reference: diffeqsolve in global time.
    scale = model.scales(c)
    ts = m * T
    if dense:
        k = jnp.arange(1, n_keep * n_steps + 1)
        orbit_t = (n_rev - n_keep) * T + k * (T / n_steps)
        ts_all = jnp.concatenate([ts, orbit_t])
    else:
        orbit_t, ts_all = None, ts
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(model),
        method.solver,
        t0=0.0,
        t1=n_rev * T,
        dt0=T / n_steps,
        y0=y0,
        args=c,
        saveat=diffrax.SaveAt(ts=ts_all),
        stepsize_controller=diffrax.PIDController(
            rtol=method.rtol, atol=method.atol * scale
        ),
        max_steps=method.max_steps,
        throw=False,
    )
    ys = sol.ys
    status = jnp.where(
        sol.result == diffrax.RESULTS.successful,
        revolution_status(model, ys[:n_keep], c),
        Status.MAX_STEPS,
    )
    orbit = ys[n_keep:] if dense else None
    return Solution(ts, ys[:n_keep], status, orbit_t, orbit, model.state_names)


def _initial_state(model, y0):
    """Rest (zeros) or the caller's initial state, shape-checked."""
    if y0 is None:
        return jnp.zeros(model.n_state)
    y0 = jnp.asarray(y0, dtype=float)
    if y0.shape != (model.n_state,):
        raise ValueError(
            f"'y0' must have shape ({model.n_state},) for the {model.name} model "
            f"({', '.join(model.state_names)}), got {y0.shape}"
        )
    return y0


#: orbit points per revolution of `simulate(..., dense=True)` under `Classic`
#: (interpolated output, as MATLAB gives at a finer tspan)
CLASSIC_ORBIT_POINTS = 64


@eqx.filter_jit
def _simulate_classic(model, method, params, s, y0, n_rev: int, n_keep: int, ppr):
    c = model.coefficients(params, jnp.asarray(s, dtype=float))
    out = classic_run(model, c, y0, n_rev, n_keep, method, points_per_rev=ppr)
    if ppr == 1:
        return Solution(out.t, out.state, out.status, state_names=model.state_names)
    sol, orbit_t, orbit = out
    return Solution(
        sol.t, sol.state, sol.status, orbit_t, orbit, state_names=model.state_names
    )


def _simulate_adaptive(model, method, params, s, y0, n_rev, n_keep, dense):
    """One point on the sweep's adaptive engine: the same samples as in a sweep."""
    from ._sweep import DENSE_POINTS_PER_REV, point_coefficients

    if is_traced(params, s, y0):
        raise ValueError(
            "method=AdaptiveStep(...) runs outside jit/vmap/grad; use "
            "method=FixedStep() (with steps_per_rev=N) to differentiate or batch"
        )
    # The coefficients from the same compiled program as a sweep's.
    c = point_coefficients(model, params, np.atleast_1d(np.asarray(s, dtype=float)))
    c = jax.tree_util.tree_map(lambda a: a[0], c)
    out = simulate_point(
        model,
        method,
        c,
        n_rev=n_rev,
        n_keep=n_keep,
        y0=np.asarray(y0),
        dense=dense,
        n_sub=DENSE_POINTS_PER_REV,
    )
    T = float(np.asarray(model.period(c)))
    t = np.arange(n_rev - n_keep + 1, n_rev + 1) * T
    orbit_t = orbit = None
    if dense:
        k = np.arange(1, n_keep * DENSE_POINTS_PER_REV + 1)
        orbit_t = (n_rev - n_keep) * T + k * (T / DENSE_POINTS_PER_REV)
        orbit = jnp.asarray(out["orbit"])
    return Solution(
        jnp.asarray(t),
        jnp.asarray(out["samples"]),
        jnp.asarray(out["status"], dtype=jnp.int32),
        None if orbit_t is None else jnp.asarray(orbit_t),
        orbit,
        state_names=model.state_names,
    )


#: the integration methods `simulate` runs
METHODS = (FixedStep, AdaptiveStep, Adaptive, Classic)


def simulate(
    params: Params | None = None,
    s=1.0,
    *,
    model="torsional",
    contact="switched",
    equations: str = "printed",
    n_rev: int = 500,
    n_keep: int = 125,
    method: FixedStep | AdaptiveStep | Adaptive | Classic | None = None,
    steps_per_rev: int | None = None,
    dense: bool = False,
    y0=None,
    lyapunov: bool | str = False,
) -> Solution:
    """Simulate one operating point from rest and return its Poincaré samples.

    Args:
        params: physical parameters (`Params()`, Table 1, by default).
        s: speed ratio; the drive speed is Omega = s Omega2 Omega_y.
        model: "torsional" (eqs 1-3), "lateral" (eqs 1-2, phi = Omega t) or a
            model instance.
        contact: "switched" (exact bilinear), "smooth" (rounded over 5 nm) or a
            contact-law instance such as `Smooth(width=1e-8)`.
        equations: "printed" (as in the paper) or "consistent" (sign-corrected).
        n_rev: revolutions to integrate.
        n_keep: revolutions kept at the end (one sample each).
        method: `FixedStep()` (default: differentiable, and what `jit`,
            `vmap` and `grad` go through), `AdaptiveStep()` (the sweep's
            default engine on one point: the same samples as in a sweep),
            `Adaptive()` (diffrax, for reference solutions) or `Classic()`
            (an emulation of MATLAB's ode45).
        steps_per_rev: override the step count per revolution (required when s,
            beta or rts are traced by a surrounding jit/vmap/grad).
        dense: also return the whole orbit over the kept revolutions.
        y0: initial state (defaults to rest, all zeros), shape (n_state,).
        lyapunov: also the largest Lyapunov exponent (True) or the spectrum
            ("spectrum") in `Solution.lyapunov`, 1/s, from the tangent of the
            fixed-step RK4 map over the same protocol (`rubjax.lyapunov`).

    Returns:
        A `Solution`: `t` (n_keep,) s, `state` (n_keep, n_state) SI, `status`.

    `jit`, `vmap` and `grad` all pass through `simulate`; checks on concrete
    inputs happen here, before tracing.
    """
    check_real("s", s, lo=0.0)
    if not is_traced(s) and np.ndim(s) != 0:
        raise ValueError(
            f"'s' must be a scalar (one operating point), got shape {np.shape(s)}; "
            "use rubjax.sweep or jax.vmap for many speeds"
        )
    n_rev = check_int("n_rev", n_rev, minimum=1)
    n_keep = check_int("n_keep", n_keep, minimum=1, maximum=n_rev)
    mdl = make_model(model, contact, equations)
    params = model_params(mdl, params)
    method = FixedStep() if method is None else method
    if not isinstance(method, METHODS):
        names = ", ".join(f"{m.__name__}(...)" for m in METHODS)
        raise TypeError(f"'method' must be one of {names}; got {method!r}")
    if isinstance(method, AdaptiveStep):
        y0 = _initial_state(mdl, y0)
        sol = _simulate_adaptive(mdl, method, params, s, y0, n_rev, n_keep, dense)
        return _with_exponents(sol, lyapunov, mdl, params, s, y0, n_rev, n_keep)
    if isinstance(method, Classic):
        y0 = _initial_state(mdl, y0)
        ppr = CLASSIC_ORBIT_POINTS if dense else 1
        sol = _simulate_classic(mdl, method, params, s, y0, n_rev, n_keep, ppr)
        return _with_exponents(sol, lyapunov, mdl, params, s, y0, n_rev, n_keep)
    spp = (
        method.steps_per_period
        if isinstance(method, FixedStep)
        else DEFAULT_STEPS_PER_PERIOD
    )
    n_steps = resolve_steps(mdl, params, s, steps_per_rev, spp)
    if not is_traced(s):
        check_step_budget(s, n_steps, n_rev, explicit=steps_per_rev is not None)
    y0 = _initial_state(mdl, y0)
    sol = _simulate_core(
        mdl,
        method,
        params,
        jnp.asarray(s, dtype=float),
        y0,
        n_steps,
        n_rev,
        n_keep,
        bool(dense),
    )
    return _with_exponents(sol, lyapunov, mdl, params, s, y0, n_rev, n_keep)


def _with_exponents(sol, lyapunov, model, params, s, y0, n_rev, n_keep):
    """`sol` with its Lyapunov exponents attached when asked for."""
    if lyapunov is False:
        return sol
    if lyapunov not in (True, "spectrum"):
        raise ValueError(
            f"'lyapunov' must be True, False or 'spectrum', got {lyapunov!r}"
        )
    from ._chaos.lyapunov import lyapunov as exponents_at

    exps = exponents_at(
        params,
        s,
        model=model,
        n_rev=n_rev,
        n_keep=n_keep,
        spectrum=lyapunov == "spectrum",
        y0=y0,
    )
    return dataclasses.replace(sol, lyapunov=jnp.asarray(exps))
