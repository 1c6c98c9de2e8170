"""One operating point: integrate a model from rest and sample it once a revolution.

The unit of work is `simulate(params, s)`: integrate `n_rev` shaft revolutions
(T = 2 pi / Omega each) and return the state at t = mT for the last `n_keep`
revolutions (the Poincaré samples of the paper's bifurcation diagrams). The
integration method (`rubjax._methods`) decides how:

* `FixedStep()` (default): a whole number of steps per revolution in
  `lax.scan`, so the samples fall exactly on step boundaries, every run of a
  batch does the same work per revolution, and `jit`, `vmap` and `grad` go
  through (`rubjax._fixed_run`);
* `AdaptiveStep()`, `Classic()`: the lane engine on two lanes, the same
  program and bits as a sweep's;
* `Reference()`: `diffrax.diffeqsolve`, for reference solutions.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._checks import check_int
from ._methods import AbstractMethod, FixedStep
from ._names import check_speed
from ._params import Params
from ._step_policy import is_traced, resolve_steps
from ._vector_field import make_model, model_params, point_coefficients

__all__ = ["Solution", "simulate"]


class Solution(eqx.Module):
    """Result of `simulate` (SI units).

    Attributes:
        t: sample times m T of the kept revolutions, s, shape (n_keep,).
        state: state at those times, shape (n_keep, n_state); columns are
            `state_names` (x, y, vx, vy[, theta, omega]).
        status: a `Status` code, int scalar.
        orbit_t: times of the dense orbit over the kept revolutions, s, shape
            (n_orbit,), or None unless `dense=True`.
        orbit: state along the orbit, shape (n_orbit, n_state).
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


@eqx.filter_jit
def _traced_run(model, method, params, s, y0, n_steps, n_rev, n_keep, dense):
    # The coefficients are computed inside the compiled program, as the sweep
    # does: eagerly, each of their operations would compile a program of its own.
    c = model.coefficients(params, s)
    return method.run_point(
        model, c, y0, n_rev=n_rev, n_keep=n_keep, n_steps=n_steps, dense=dense
    )


def _host_run(model, method, params, s, y0, n_rev, n_keep, dense):
    """A method that runs on the lane engine: concrete inputs only."""
    if is_traced(params, s, y0):
        raise ValueError(
            f"method={type(method).__name__}(...) runs outside jit/vmap/grad; use "
            "method=FixedStep() (with steps_per_rev=N) to differentiate or batch"
        )
    # The coefficients from the same compiled program as a sweep's.
    c = point_coefficients(model, params, np.atleast_1d(np.asarray(s, dtype=float)))
    c = jax.tree_util.tree_map(lambda a: a[0], c)
    return method.run_point(
        model, c, np.asarray(y0), n_rev=n_rev, n_keep=n_keep, n_steps=None, dense=dense
    )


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


def simulate(
    params: Params | None = None,
    s=1.0,
    *,
    model="torsional",
    contact="switched",
    equations: str = "printed",
    n_rev: int = 500,
    n_keep: int = 125,
    method: AbstractMethod | None = None,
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
            `Reference()` (diffrax, for reference solutions) or `Classic()`
            (an emulation of MATLAB's ode45).
        steps_per_rev: override the step count per revolution (required when s,
            beta or rts are traced by a surrounding jit/vmap/grad).
        dense: also return the whole orbit over the kept revolutions (every
            fixed step; 64 instants per revolution on the lane engine).
        y0: initial state (defaults to rest, all zeros), shape (n_state,).
        lyapunov: also the largest Lyapunov exponent (True) or the spectrum
            ("spectrum") in `Solution.lyapunov`, 1/s, from the tangent of the
            fixed-step RK4 map over the same protocol (`rubjax.lyapunov`).

    Returns:
        A `Solution`: `t` (n_keep,) s, `state` (n_keep, n_state) SI, `status`.

    `jit`, `vmap` and `grad` all pass through `simulate` with fixed steps;
    checks on concrete inputs happen here, before tracing.
    """
    check_speed(s)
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
    if not isinstance(method, AbstractMethod):
        raise TypeError(
            "'method' must be one of FixedStep(...), AdaptiveStep(...), "
            f"Reference(...), Classic(...); got {method!r}"
        )
    y0 = _initial_state(mdl, y0)
    if method.traceable:
        spp = method.steps_per_period
        n_steps = resolve_steps(mdl, params, s, steps_per_rev, spp)
        if not is_traced(s):
            method.check_budget(s, n_steps, n_rev, explicit=steps_per_rev is not None)
        s = jnp.asarray(s, dtype=float)
        run = _traced_run(mdl, method, params, s, y0, n_steps, n_rev, n_keep, dense)
    else:
        run = _host_run(mdl, method, params, s, y0, n_rev, n_keep, bool(dense))
    sol = Solution(
        jnp.asarray(run.t),
        jnp.asarray(run.state),
        jnp.asarray(run.status, dtype=jnp.int32),
        None if run.orbit_t is None else jnp.asarray(run.orbit_t),
        None if run.orbit is None else jnp.asarray(run.orbit),
        state_names=mdl.state_names,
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
