"""Levenberg-Marquardt from optimistix, driven one step at a time from the host.

`iterate` drives `optimistix.LevenbergMarquardt` one `step` at a time: at each
trial point the solver proposes, the host loop evaluates the real residuals
and Jacobian by Newton shooting (`evaluate(theta, u_guess) -> Point`) and
hands them to the solver's next step through an affine residual function with
exactly that value and Jacobian (`_AtPoint`), so the step, acceptance test,
damping update and termination test are the library's. Between steps the
loop carries each lane's periodic state to the next Newton solve as its warm
start, turns a trial point where a shooting solve fails into an infinite loss
(the solver rejects it and shrinks its step, so no step is ever taken on a
wrong orbit), and reports progress. The fit (`fit.identify`) and the profile
likelihoods (`profiles`) both run this loop, on all free parameters or on all
but one.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .._checks import check_int, check_real
from .groups import Point
from .transforms import natural_values

__all__ = ["FitProgress", "Settings", "iterate"]

#: trial points in a row whose shooting fails before the fit gives up
MAX_FAILED_IN_ROW = 8

#: the damping at which the fit gives up looking for a descent step
MAX_DAMPING = 1e12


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
    real residuals and Jacobian there (with that loop's warm starts and
    failure checks) and passes them in `args = (theta0, r0, J0)`; this affine
    function has that value and Jacobian at theta0, so the solver's step,
    acceptance test, damping update and termination test are exactly those it
    would compute on the real residuals. Being one fixed function of its
    arguments, it compiles once for all steps.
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
# settings and progress


@dataclasses.dataclass(frozen=True)
class Settings:
    """The iteration's limits and tolerances (see `identify`), checked."""

    max_iter: int
    ftol: float
    xtol: float
    lam0: float

    def __post_init__(self):
        check_int("max_iter", self.max_iter, minimum=1)
        check_real("ftol", self.ftol, lo=0.0, lo_inclusive=True)
        check_real("xtol", self.xtol, lo=0.0)
        check_real("lam0", self.lam0, lo=0.0)


@dataclasses.dataclass
class FitProgress:
    """The loop's history, callback and progress lines (stderr, when verbose).

    Attributes:
        names, transforms: the coordinates iterated on, for the reports.
        callback: called with each history entry, or None.
        verbose: print one line per iteration to stderr.
        t_start: `time.perf_counter()` at the start, s.
        label: the prefix of the progress lines.
    """

    names: Sequence[str]
    transforms: Sequence[str]
    callback: Callable[[dict], None] | None
    verbose: bool
    t_start: float
    label: str = "identify"
    history: list = dataclasses.field(default_factory=list)

    def log(self, message: str) -> None:
        if self.verbose:
            print(message, file=sys.stderr, flush=True)

    def record(self, iteration, loss, theta, lam, accepted, shooting_ok) -> None:
        natural = natural_values(self.transforms, theta)
        values = {n: float(v) for n, v in zip(self.names, natural, strict=True)}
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
            f"{self.label}: iter {iteration:3d} loss {loss:.6e} "
            + " ".join(f"{n}={v:.6g}" for n, v in values.items())
            + f" lam={lam:.1e}{note} {entry['seconds']:.1f}s"
        )


# ---------------------------------------------------------------------------
# the loop


@dataclasses.dataclass
class Iteration:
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
    trial: Point
    accepted: Point
    loss: float
    n_accepted: int = 1
    evaluations: int = 1
    failed_in_row: int = 0
    trial_ok: bool = True
    iteration: int = 0
    message: str = ""
    done: bool = False
    y_eval: jax.Array | None = None

    @property
    def final(self) -> Point:
        """The last accepted point, at the solver's final theta."""
        return dataclasses.replace(self.accepted, theta=np.asarray(self.y))


def _solver_step(solver, it: Iteration, settings: Settings, progress) -> bool:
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
        if it.iteration > 1 and it.trial_ok and _at_noise_floor(it, settings.ftol):
            it.message = "converged: relative loss change below ftol"
            it.done = True
            return True
    return _stop_after_step(it, lam, bool(lib_ok), settings.max_iter)


def _at_noise_floor(it: Iteration, ftol: float) -> bool:
    """Whether a rejected trial changed the loss by less than ftol of it.

    The ftol test of MINPACK's lmder counts the actual change of the loss
    whether or not the step is kept. At the optimum of a switched-law fit the
    loss is flat to its own rounding (the crossings' Newton solves, the
    shooting's tolerance): a step there can raise it by a few rounding
    errors, is rejected, and the damping grows until a step lowers it by as
    little; on the blind rig (tests/blind_rig.py) that was 11 of 17
    evaluations, all at the same loss to 7 digits. Such a step says what an
    accepted one with a gain below ftol says.
    """
    return abs(it.trial.loss - it.loss) < ftol * it.loss


def _stop_after_step(it: Iteration, lam: float, lib_ok: bool, max_iter: int) -> bool:
    if not lib_ok:
        it.message = "stopped: the Levenberg-Marquardt step failed (linear solve)"
        return True
    if lam > MAX_DAMPING:
        it.message = "stopped: no descent step found (lambda > 1e12)"
        return True
    return it.iteration == max_iter


def _next_trial(evaluate, speeds_hz, it: Iteration) -> bool:
    """Evaluate the solver's next trial point; True when shooting keeps failing.

    Newton is warm-started from the orbits of the last accepted point. A failed
    shooting solve gets infinite residuals, which make the solver reject the
    point and shrink its step, and the last good orbit is kept, so no step is
    ever taken on a wrong orbit.
    """
    trial = evaluate(np.asarray(it.y_eval), it.accepted.states)
    it.evaluations += 1
    it.trial_ok = bool(np.all(trial.ok))
    if it.trial_ok:
        it.failed_in_row = 0
        it.trial = trial
        return False
    it.failed_in_row += 1
    if it.failed_in_row >= MAX_FAILED_IN_ROW:
        hz = np.asarray(speeds_hz)
        it.message = (
            f"stopped: shooting failed at speeds {hz[~trial.ok].tolist()} Hz "
            f"on {it.failed_in_row} trial points in a row"
        )
        return True
    it.trial = trial.rejected()
    return False


def iterate(
    evaluate: Callable[[np.ndarray, np.ndarray], Point],
    speeds_hz,
    first: Point,
    settings: Settings,
    progress: FitProgress,
) -> Iteration:
    """Levenberg-Marquardt from `first` until a tolerance, a limit or a failure.

    Args:
        evaluate: `evaluate(theta, u_guess) -> Point`, the residuals and
            Jacobian at theta (p,), Newton warm-started from u_guess
            (n_lanes, n_state).
        speeds_hz: each lane's speed, Hz (for the messages).
        first: the evaluated starting point.
        settings: limits and tolerances; progress: the reports.
    """
    solver = _solver(settings.xtol, settings.lam0)
    y = np.asarray(first.theta, dtype=float)
    state = _lm_init(solver, y, first.solver_args())
    it = Iteration(y=y, state=state, trial=first, accepted=first, loss=first.loss)
    it.message = f"reached max_iter={settings.max_iter}"
    # Iteration 0 steps from theta0, which the solver always accepts.
    for iteration in range(settings.max_iter + 1):
        it.iteration = iteration
        if _solver_step(solver, it, settings, progress):
            break
        if _next_trial(evaluate, speeds_hz, it):
            break
    return it
