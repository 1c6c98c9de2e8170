"""The fit: validate -> warm start -> iterate -> covariance -> stability.

`identify` reads as those stages. The iteration drives
`optimistix.LevenbergMarquardt` one `step` at a time from a host loop
(`_iterate`): at each trial point the solver proposes, the loop evaluates the
real residuals and Jacobian by Newton shooting (`residuals_and_jacobian`) and
hands them to the solver's next step through an affine residual function with
exactly that value and Jacobian (`_AtPoint`), so the step, acceptance test,
damping update and termination test are the library's.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._attractors.shooting import ShootingError, detect_period
from .._checks import check_int, check_real
from .._params import Params
from .measurements import Measurements
from .residuals import (
    FIT_CONTACT,
    Problem,
    build_problem,
    dnatural_dtheta,
    natural_value,
    residuals_and_jacobian,
    to_unconstrained,
    validate_free,
    warm_start,
)

__all__ = ["IdentifyResult", "identify"]

#: trial points in a row whose shooting fails before the fit gives up
MAX_FAILED_IN_ROW = 8

#: the damping at which the fit gives up looking for a descent step
MAX_DAMPING = 1e12


# ---------------------------------------------------------------------------
# results


@dataclasses.dataclass(frozen=True)
class IdentifyResult:
    """Result of `identify`.

    Attributes:
        params: the fitted `Params` (all other fields as in `params0`).
        free: names of the fitted parameters.
        values: fitted values, shape (p,), in the order of `free`, each in its
            `Params` unit (see `Params`).
        stderr: Gauss-Newton standard errors of `values`, shape (p,), same units.
        covariance: covariance of `values`, shape (p, p).
        correlation: correlation matrix of `values`, shape (p, p).
        loss: final 0.5 * sum of squared weighted residuals (dimensionless:
            each measurement is weighted by 1 / its RMS per speed).
        sigma: estimated relative noise level sqrt(SSR / (n - p)), with n the
            number of measured numbers (`Measurements.size`).
        iterations: Levenberg-Marquardt steps after the initial point (accepted
            or not).
        evaluations: residual-and-Jacobian evaluations (iterations + 1 unless
            the fit stopped early).
        seconds: wall time of the fit (compile included), s.
        converged: the step and loss tolerances were met, every shooting solve
            converged, and every fitted orbit is stable (|multipliers| < 1).
        message: why the fit stopped.
        history: one dict per iteration (iteration, loss, values, lam, accepted,
            shooting_ok, seconds).
        max_multiplier: largest Floquet-multiplier modulus over speeds at the fit.
    """

    params: Params
    free: tuple[str, ...]
    values: np.ndarray
    stderr: np.ndarray
    covariance: np.ndarray
    correlation: np.ndarray
    loss: float
    sigma: float
    iterations: int
    evaluations: int
    seconds: float
    converged: bool
    message: str
    history: tuple
    max_multiplier: float

    @property
    def mu(self) -> float:
        """Friction coefficient mu of `params` (fitted or fixed), dimensionless."""
        return float(self.params.mu)

    @property
    def beta(self) -> float:
        """Stiffness ratio beta = K1/K2 of `params` (fitted or fixed), dimensionless."""
        return float(self.params.beta)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary: the fitted values by name, `mu`, `beta`, the
        uncertainties and the fit's diagnostics, as plain Python values."""
        out: dict[str, object] = {
            n: float(v) for n, v in zip(self.free, self.values, strict=True)
        }
        out.update(
            mu=self.mu,
            beta=self.beta,
            stderr={n: float(v) for n, v in zip(self.free, self.stderr, strict=True)},
            covariance=np.asarray(self.covariance).tolist(),
            correlation=np.asarray(self.correlation).tolist(),
            iterations=self.iterations,
            evaluations=self.evaluations,
            loss=self.loss,
            sigma=self.sigma,
            seconds=self.seconds,
            converged=self.converged,
            message=self.message,
            max_multiplier=self.max_multiplier,
        )
        return out


# ---------------------------------------------------------------------------
# the library solver, driven one step at a time


class _FirstRadius(optx.ClassicalTrustRegion):
    """optimistix's classical trust-region update, with a chosen first step size.

    optimistix's Levenberg-Marquardt damps with lambda = 1 / step_size and starts
    at step_size = 1; `step_size0 = 1 / lam0` sets the first damping instead.
    """

    step_size0: float = 1.0

    def init(self, y, f_info_struct):
        state = super().init(y, f_info_struct)
        return eqx.tree_at(lambda s: s.step_size, state, jnp.asarray(self.step_size0))


def _solver(xtol: float, lam0: float) -> optx.AbstractGaussNewton:
    """`optimistix.LevenbergMarquardt` (QR, max-norm) with its first damping lam0."""
    solver = optx.LevenbergMarquardt(rtol=xtol, atol=xtol)
    return eqx.tree_at(lambda s: s.search, solver, _FirstRadius(step_size0=1 / lam0))


class _AtPoint(eqx.Module):
    """The residual function handed to the solver: r(theta) = r0 + J0 (theta - theta0).

    Each `step` of an optimistix Gauss-Newton solver evaluates its residual
    function, with its Jacobian, at exactly one point: the trial point
    `state.y_eval` that the previous step proposed. The host loop evaluates the
    real residuals and Jacobian there (`residuals_and_jacobian`, with that
    loop's warm starts and failure checks) and passes them in `args = (theta0,
    r0, J0)`; this affine function has that value and Jacobian at theta0, so
    the solver's step, acceptance test, damping update and termination test
    are exactly those it would compute on the real residuals. Being one fixed
    function of its arguments, it compiles once for all steps.
    """

    def __call__(self, theta, args):
        theta0, r0, J0 = args
        return r0 + J0 @ (theta - theta0), None


@eqx.filter_jit
def _lm_init(solver, y, args):
    fn = _AtPoint()
    f_struct = jax.ShapeDtypeStruct(args[1].shape, args[1].dtype)
    return solver.init(fn, y, args, {}, f_struct, None, frozenset())


@eqx.filter_jit
def _lm_step(solver, y, args, state):
    fn = _AtPoint()
    y, state, _ = solver.step(fn, y, args, {}, state, frozenset())
    terminate, result = solver.terminate(fn, y, args, {}, state, frozenset())
    # The solver's state fields read by the host loop: the next trial point,
    # the count of accepted steps, and the trust-region step size (1 / lambda).
    info = (
        state.y_eval,
        state.num_accepted_steps,
        state.search_state.step_size,
        terminate,
        result == optx.RESULTS.successful,
    )
    return y, state, info


# ---------------------------------------------------------------------------
# evaluated points and progress


@dataclasses.dataclass(frozen=True)
class _Point:
    """Residuals, Jacobian and periodic states at one point theta.

    Attributes:
        theta: the unconstrained coordinates, (p,).
        residuals: weighted residuals, all speeds flattened, (m,).
        jacobian: d residuals / d theta, (m, p).
        states: each speed's periodic state, (n_speeds, n_state).
        ok: whether each speed's shooting solve converged, (n_speeds,).
        monodromy: each speed's scaled monodromy at its orbit, (n_speeds, n, n).
    """

    theta: np.ndarray
    residuals: np.ndarray
    jacobian: np.ndarray
    states: jax.Array
    ok: np.ndarray
    monodromy: np.ndarray

    @property
    def loss(self) -> float:
        return 0.5 * float(self.residuals @ self.residuals)

    def solver_args(self):
        """`(theta0, r0, J0)` for `_AtPoint`."""
        return (self.theta, self.residuals, self.jacobian)

    def rejected(self) -> _Point:
        """The point with infinite residuals: the solver rejects it."""
        return dataclasses.replace(
            self,
            residuals=np.full_like(self.residuals, np.inf),
            jacobian=np.zeros_like(self.jacobian),
        )


def _evaluate(problem: Problem, theta, u_guess) -> _Point:
    """Residuals and Jacobian at `theta`, Newton warm-started from `u_guess`."""
    r, jacobian, shots = residuals_and_jacobian(
        problem, np.asarray(theta, dtype=float), u_guess
    )
    return _Point(
        theta=np.asarray(theta),
        residuals=np.asarray(r).ravel(),
        jacobian=np.asarray(jacobian).reshape(-1, len(problem.free)),
        states=shots.states,
        ok=np.asarray(shots.ok),
        monodromy=np.asarray(shots.monodromy),
    )


@dataclasses.dataclass
class _Progress:
    """The fit's history, callback and progress lines (stderr, when verbose)."""

    problem: Problem
    callback: Callable[[dict], None] | None
    verbose: bool
    t_start: float
    history: list = dataclasses.field(default_factory=list)

    def log(self, message: str) -> None:
        if self.verbose:
            print(message, file=sys.stderr, flush=True)

    def record(self, iteration, loss, theta, lam, accepted, shooting_ok) -> None:
        natural = _natural_values(self.problem, theta)
        values = {n: float(v) for n, v in zip(self.problem.free, natural, strict=True)}
        entry = dict(
            iteration=iteration,
            loss=loss,
            values=values,
            lam=lam,
            accepted=accepted,
            shooting_ok=shooting_ok,
            seconds=time.perf_counter() - self.t_start,
        )
        self.history.append(entry)
        if self.callback is not None:
            self.callback(entry)
        if accepted:
            note = ""
        else:
            note = " (rejected)" if shooting_ok else " (shooting failed)"
        self.log(
            f"identify: iter {iteration:3d} loss {loss:.6e} "
            + " ".join(f"{n}={v:.6g}" for n, v in values.items())
            + f" lam={lam:.1e}{note} {entry['seconds']:.1f}s"
        )


# ---------------------------------------------------------------------------
# stages


@dataclasses.dataclass(frozen=True)
class _Settings:
    """The iteration's limits and tolerances (see `identify`)."""

    max_iter: int
    ftol: float
    xtol: float
    lam0: float


def _validate(data, free, max_iter, ftol, xtol, lam0) -> tuple[tuple, _Settings]:
    """The checked names of the free parameters and the iteration's settings."""
    if not isinstance(data, Measurements):
        raise TypeError(
            f"'data' must be rubjax Measurements, got {type(data).__name__}"
        )
    free = validate_free(free)
    settings = _Settings(
        max_iter=check_int("max_iter", max_iter, minimum=1),
        ftol=check_real("ftol", ftol, lo=0.0, lo_inclusive=True),
        xtol=check_real("xtol", xtol, lo=0.0),
        lam0=check_real("lam0", lam0, lo=0.0),
    )
    return free, settings


def _initial_theta(problem: Problem, data: Measurements) -> np.ndarray:
    """The unconstrained coordinates of `params0`, checked against the data size."""
    theta = np.array(
        [
            to_unconstrained(kind, float(getattr(problem.params0, name)))
            for name, kind in zip(problem.free, problem.transforms, strict=True)
        ]
    )
    if data.size <= theta.size:
        raise ValueError(
            f"{data.size} measured numbers cannot determine {theta.size} parameters"
        )
    return theta


def _period_note(problem: Problem, ends: np.ndarray) -> str | None:
    """A warning when the warm-up's periods at `params0` are not the data's."""
    periods0 = [detect_period(e) for e in ends]
    k = problem.period
    if all(period == k for period in periods0):
        return None
    return (
        f"periods at params0 {periods0} differ from the data's period {k}: "
        "Newton looks for a period-k orbit regardless; check the stability report"
    )


def _first_point(problem: Problem, theta, y_warm, n_warmup: int) -> _Point:
    """Iteration 0's point; a failed shooting solve there is a `ShootingError`."""
    point = _evaluate(problem, theta, y_warm)
    if not np.all(point.ok):
        hz = np.asarray(problem.speeds_hz)
        raise ShootingError(
            f"no period-{problem.period} steady state found at the initial "
            f"parameters at speeds {hz[~point.ok].tolist()} Hz "
            f"(after {n_warmup} warm-up revolutions)"
        )
    return point


@dataclasses.dataclass
class _Iteration:
    """Where the host loop stands.

    Attributes:
        y: the solver's current (last accepted) theta.
        state: the solver's state.
        trial: the point the solver evaluates in its next step.
        accepted: the last accepted point (its orbits are the warm starts).
        loss: the loss at `accepted`.
        n_accepted: the solver's count of accepted steps.
        evaluations: residual-and-Jacobian evaluations so far.
        failed_in_row: trial points in a row whose shooting failed.
        trial_ok: whether the trial's shooting solves converged.
        iteration: the current iteration.
        message: why the loop stopped.
        done: whether it stopped by meeting a tolerance.
        y_eval: the next trial point the solver proposed.
    """

    y: jax.Array
    state: object
    trial: _Point
    accepted: _Point
    loss: float
    n_accepted: int = 1
    evaluations: int = 1
    failed_in_row: int = 0
    trial_ok: bool = True
    iteration: int = 0
    message: str = ""
    done: bool = False
    y_eval: jax.Array | None = None


def _solver_step(solver, it: _Iteration, settings: _Settings, progress) -> bool:
    """One solver step on `it.trial`: record it; True when the loop must stop."""
    y, state, (y_eval, n_accepted, step_size, terminate, lib_ok) = _lm_step(
        solver, it.y, it.trial.solver_args(), it.state
    )
    it.y, it.state, it.y_eval = y, state, y_eval
    lam = 1.0 / float(step_size)
    accepted = it.iteration == 0 or int(n_accepted) > it.n_accepted
    it.n_accepted = int(n_accepted)
    if accepted:
        it.accepted = it.trial
        loss_new = it.accepted.loss
        small_gain = it.iteration > 0 and (it.loss - loss_new) < settings.ftol * it.loss
        it.loss = loss_new
        progress.record(it.iteration, it.loss, np.asarray(y), lam, True, True)
        if it.iteration > 0 and (bool(terminate) or small_gain):
            it.message = "converged: " + (
                "steps and residual changes below xtol"
                if bool(terminate)
                else "relative loss change below ftol"
            )
            it.done = True
            return True
    else:
        progress.record(it.iteration, it.loss, np.asarray(y), lam, False, it.trial_ok)
    return _stop_after_step(it, lam, bool(lib_ok), settings.max_iter)


def _stop_after_step(it: _Iteration, lam: float, lib_ok: bool, max_iter: int) -> bool:
    if not lib_ok:
        it.message = "stopped: the Levenberg-Marquardt step failed (linear solve)"
        return True
    if lam > MAX_DAMPING:
        it.message = "stopped: no descent step found (lambda > 1e12)"
        return True
    return it.iteration == max_iter


def _next_trial(problem: Problem, it: _Iteration) -> bool:
    """Evaluate the solver's next trial point; True when shooting keeps failing.

    Newton is warm-started from the orbits of the last accepted point. A failed
    shooting solve gets infinite residuals, which make the solver reject the
    point and shrink its step, and the last good orbit is kept, so no step is
    ever taken on a wrong orbit.
    """
    trial = _evaluate(problem, np.asarray(it.y_eval), it.accepted.states)
    it.evaluations += 1
    it.trial_ok = bool(np.all(trial.ok))
    if it.trial_ok:
        it.failed_in_row = 0
        it.trial = trial
        return False
    it.failed_in_row += 1
    if it.failed_in_row >= MAX_FAILED_IN_ROW:
        hz = np.asarray(problem.speeds_hz)
        it.message = (
            f"stopped: shooting failed at speeds {hz[~trial.ok].tolist()} Hz "
            f"on {it.failed_in_row} trial points in a row"
        )
        return True
    it.trial = trial.rejected()
    return False


def _iterate(problem, first: _Point, settings: _Settings, progress) -> _Iteration:
    """Levenberg-Marquardt from `first` until a tolerance, a limit or a failure."""
    solver = _solver(settings.xtol, settings.lam0)
    y = np.asarray(first.theta, dtype=float)
    state = _lm_init(solver, y, first.solver_args())
    it = _Iteration(y=y, state=state, trial=first, accepted=first, loss=first.loss)
    it.message = f"reached max_iter={settings.max_iter}"
    # Iteration 0 steps from theta0, which the solver always accepts.
    for iteration in range(settings.max_iter + 1):
        it.iteration = iteration
        if _solver_step(solver, it, settings, progress):
            break
        if _next_trial(problem, it):
            break
    return it


@dataclasses.dataclass(frozen=True)
class _Uncertainty:
    values: np.ndarray
    covariance: np.ndarray
    stderr: np.ndarray
    correlation: np.ndarray
    sigma: float


def _covariance(problem: Problem, point: _Point) -> _Uncertainty:
    """Gauss-Newton covariance sigma^2 (J^T J)^-1 in the natural parameters."""
    theta = np.asarray(point.theta)
    values = _natural_values(problem, theta)
    jacobian_natural = point.jacobian / dnatural_dtheta(problem.transforms, theta)
    n_params = theta.size
    r = point.residuals
    sigma2 = float(r @ r) / max(r.size - n_params, 1)
    try:
        cov = sigma2 * np.linalg.inv(jacobian_natural.T @ jacobian_natural)
    except np.linalg.LinAlgError:
        cov = np.full((n_params, n_params), np.inf)
    stderr = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = cov / np.outer(stderr, stderr)
    return _Uncertainty(values, cov, stderr, correlation, math.sqrt(sigma2))


def _natural_values(problem: Problem, theta) -> np.ndarray:
    """The free parameters' natural values at `theta`, (p,) (host)."""
    return np.array(
        [
            natural_value(kind, float(t))
            for kind, t in zip(problem.transforms, theta, strict=True)
        ]
    )


def _fitted_params(problem: Problem, theta) -> Params:
    """`params0` with the free parameters at `theta` (checked by `Params`)."""
    values = _natural_values(problem, theta)
    return problem.params0.replace(
        **{name: float(v) for name, v in zip(problem.free, values, strict=True)}
    )


def _max_multiplier(point: _Point) -> float:
    """Largest Floquet-multiplier modulus of the point's orbits over all speeds.

    An unstable period-k orbit is not what a rig would show, so a fit onto one
    is reported as not converged. The monodromies come with the point's
    residuals (the same pass along each orbit).
    """
    moduli = np.abs(np.linalg.eigvals(point.monodromy))
    return float(np.max(moduli)) if moduli.size else 0.0


def _final_message(it: _Iteration, max_multiplier: float, notes) -> str:
    message = it.message
    if it.done and max_multiplier >= 1.0:
        message += (
            f"; but a fitted orbit is unstable (|multiplier| {max_multiplier:.3f} >= 1)"
        )
    return "; ".join([message, *notes])


# ---------------------------------------------------------------------------
# the fit


def identify(
    data: Measurements,
    params0: Params | None = None,
    free: Sequence[str] = ("mu", "beta"),
    *,
    model="lateral",
    contact=FIT_CONTACT,
    steps_per_period: int = 96,
    n_warmup: int = 150,
    max_iter: int = 40,
    ftol: float = 1e-10,
    xtol: float = 1e-7,
    lam0: float = 1e-3,
    callback: Callable[[dict], None] | None = None,
    verbose: bool = False,
) -> IdentifyResult:
    """Fit parameters to steady-state measurements by Levenberg-Marquardt.

    The solver is `optimistix.LevenbergMarquardt`, driven one `step` at a time
    from a host loop that evaluates the residuals and Jacobian by Newton
    shooting at each trial point (see the module docstring).

    Args:
        data: the `Measurements`.
        params0: initial parameters; the `free` ones are fitted, the rest fixed.
            None (default) is `Params()` (Table 1).
        free: names of the fitted parameters (any of `Params.NUMERIC` except
            "Kt_ref"); default ("mu", "beta").
        model: "lateral" (default) or "torsional".
        contact: contact law (name or instance); `Smooth(width=5e-8)` (m) is
            the default because
            the switched law's kink makes the residuals non-differentiable.
        steps_per_period: RK4 steps per fastest natural period of `params0` at
            the slowest speed, one count for all speeds; 96 keeps >= 48 for any
            beta down to beta0 / 4.
        n_warmup: transient revolutions before the first Newton solve
            (default 150).
        max_iter: iteration limit (trial points after the initial one);
            default 40.
        ftol: stop when an accepted step lowers the loss by less than ftol * loss
            (default 1e-10).
        xtol: the solver's rtol and atol: it stops when an accepted step changes
            every unconstrained coordinate theta by less than xtol (1 + |theta|)
            and every weighted residual r by less than xtol (1 + |r|)
            (default 1e-7).
        lam0: initial damping lambda of the Levenberg-Marquardt step
            (J^T J + lambda I) d = -J^T r, in the unconstrained coordinates
            (default 1e-3).
        callback: called after every iteration with a dict (iteration, loss,
            values, lam, accepted, shooting_ok, seconds); None (default) for
            none.
        verbose: print one progress line per iteration to stderr (default False).

    Returns:
        An `IdentifyResult`. Raises `ShootingError` if the steady state cannot
        be found at the initial parameters.
    """
    t_start = time.perf_counter()
    params0 = Params() if params0 is None else params0
    free, settings = _validate(data, free, max_iter, ftol, xtol, lam0)
    problem = build_problem(
        data,
        params0,
        free,
        model=model,
        contact=contact,
        steps_per_period=steps_per_period,
    )
    theta0 = _initial_theta(problem, data)
    progress = _Progress(problem, callback, verbose, t_start)
    # Warm start: a moderate transient from rest at params0, then Newton.
    y_warm, ends = warm_start(problem, n_warmup)
    note = _period_note(problem, ends)
    notes = [] if note is None else [note]
    for note in notes:
        progress.log("identify: warning: " + note)
    first = _first_point(problem, theta0, y_warm, n_warmup)
    it = _iterate(problem, first, settings, progress)
    fit = dataclasses.replace(it.accepted, theta=np.asarray(it.y))
    uncertainty = _covariance(problem, fit)
    fitted = _fitted_params(problem, fit.theta)
    max_multiplier = _max_multiplier(fit)
    message = _final_message(it, max_multiplier, notes)
    seconds = time.perf_counter() - t_start
    progress.log(f"identify: {message}; {it.evaluations} evaluations, {seconds:.1f} s")
    return IdentifyResult(
        params=fitted,
        free=free,
        values=uncertainty.values,
        stderr=uncertainty.stderr,
        covariance=uncertainty.covariance,
        correlation=uncertainty.correlation,
        loss=it.loss,
        sigma=uncertainty.sigma,
        iterations=it.iteration,
        evaluations=it.evaluations,
        seconds=seconds,
        converged=it.done and max_multiplier < 1.0,
        message=message,
        history=tuple(progress.history),
        max_multiplier=max_multiplier,
    )
