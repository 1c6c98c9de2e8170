"""The fit: data -> problem -> warm start -> iterate -> uncertainty -> profiles.

`identify` reads as those stages. The data are `Measurements` or a
recording (`dataset.as_data`: a `Recording` is resampled and averaged first,
in NumPy, so a bad recording is refused before anything is traced); the
iteration is optimistix's Levenberg-Marquardt driven from the host
(`lm.iterate`) on the residuals of a `FitProblem`; `uncertainty` gives the
covariance and the identifiability warnings, and `profiles` the profile
likelihoods, on request.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Sequence

import numpy as np

from .._params import Params
from .dataset import as_data, contact_note, fit_problem, model_orbits, phase_shift_deg
from .diagnosis import (
    explain,
    misfit,
    sigma_limit,
    stop_kind,
    suggest_free,
    unexplained_note,
)
from .engine import ShootingError, detect_period
from .groups import FitProblem, Point
from .lm import FitProgress, Settings, iterate
from .measurements import Measurements
from .profiles import Profile, profiles
from .signal import MAX_PERIOD, POINTS_PER_REV, periodic_average
from .transforms import (
    natural_values,
    to_unconstrained,
    transform_for,
    validate_free,
)
from .uncertainty import Uncertainty, uncertainty
from .waiting import waiting

__all__ = ["IdentifyResult", "identify"]


# ---------------------------------------------------------------------------
# results


def _json_number(value: float) -> float | None:
    """A float for JSON: None for inf and NaN (which JSON cannot hold)."""
    value = float(value)
    return value if np.isfinite(value) else None


@dataclasses.dataclass(frozen=True)
class IdentifyResult:
    """Result of `identify`. Values are in their `Params` units (as `--set`).

    Attributes:
        params: the fitted `Params` (all other fields as in `params0`).
        free: names of the fitted parameters.
        values: fitted values, shape (p,), in the order of `free`.
        stderr: Gauss-Newton standard error by name, in each parameter's
            `Params` unit, as `estimates` (inf for a parameter the data do
            not constrain).
        covariance: covariance of `values`, shape (p, p), in the order of
            `free`.
        correlation: correlation matrix of `values`, shape (p, p).
        loss: final 0.5 * sum of squared weighted residuals (dimensionless).
        sigma: sqrt(SSR / (m - p)), with m the number of measured numbers:
            the relative noise for `Measurements` (weighted by 1 / RMS), about
            1 for a recording whose scatter explains the misfit.
        iterations: Levenberg-Marquardt steps after the initial point (accepted
            or not).
        evaluations: residual-and-Jacobian evaluations (iterations + 1 unless
            the fit stopped early).
        seconds: wall time of the fit (compile included), s.
        converged: the step and loss tolerances were met, every shooting solve
            converged, every fitted orbit is stable (|multipliers| < 1) and,
            for a recording, the residuals are within `diagnosis.MAX_SIGMA`
            of its noise estimate (sigma <= 3).
        message: why the fit stopped (and any notes); when not converged, the
            residual against the noise, the likely cause and what to free
            (`diagnosis.explain`).
        history: one dict per iteration (iteration, loss, values, lam, accepted,
            shooting_ok, seconds).
        max_multiplier: largest Floquet-multiplier modulus over speeds at the fit.
        speeds_hz: each dwell's drive speed, Hz, (n_dwells,).
        period: each dwell's period k, revolutions.
        identifiable: per parameter, whether the data determine it
            (`uncertainty.MAX_STDERR_THETA`), (p,).
        warnings: one line per parameter (or combination) the data leave
            undetermined, and notes on the data.
        profiles: name -> `Profile`, when asked for (else empty).
        model_orbits: for a recording, the model's orbit at the fit for each
            dwell, (k P, 2) m, aligned with the dwell's average; else None.
        protocol: how the data were processed and fitted (JSON-ready).
        suggested_free: when not converged with residuals far above a
            recording's noise, the parameters to free instead; else ().
        model_explains_noise: for a recording, whether sigma is within
            `sigma_limit`, the most its noise explains
            (`diagnosis.sigma_limit`: 3 standard deviations of the
            residuals' chi-square); when False, `warnings` says that the model
            does not explain the data to within their noise and that the
            standard errors are optimistic. None for `Measurements` (they
            carry no noise estimate).
        sigma_limit: that limit for a recording (dimensionless, as sigma),
            else None.
    """

    params: Params
    free: tuple[str, ...]
    values: np.ndarray
    stderr: dict[str, float]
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
    speeds_hz: np.ndarray
    period: tuple[int, ...]
    identifiable: np.ndarray
    warnings: tuple[str, ...] = ()
    profiles: dict[str, Profile] = dataclasses.field(default_factory=dict)
    model_orbits: tuple[np.ndarray, ...] | None = None
    protocol: dict = dataclasses.field(default_factory=dict)
    suggested_free: tuple[str, ...] = ()
    model_explains_noise: bool | None = None
    sigma_limit: float | None = None

    @property
    def mu(self) -> float:
        """Friction coefficient mu of `params` (fitted or fixed), dimensionless."""
        return float(self.params.mu)

    @property
    def beta(self) -> float:
        """Stiffness ratio beta = K1/K2 of `params` (fitted or fixed), dimensionless."""
        return float(self.params.beta)

    @property
    def estimates(self) -> dict[str, float]:
        """Fitted value by name, in its `Params` unit (as `stderr`)."""
        return {n: float(v) for n, v in zip(self.free, self.values, strict=True)}

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary: estimates, uncertainties, the data's speeds and
        periods, the fit's diagnostics and the parameters (no inf or NaN:
        an unbounded standard error is null)."""

        def matrix(m):
            return [[_json_number(v) for v in row] for row in np.asarray(m)]

        out: dict[str, object] = dict(self.estimates)
        out.update(
            mu=self.mu,
            beta=self.beta,
            estimates=self.estimates,
            stderr={n: _json_number(v) for n, v in self.stderr.items()},
            covariance=matrix(self.covariance),
            correlation=matrix(self.correlation),
            free=list(self.free),
            identifiable=dict(
                zip(self.free, map(bool, self.identifiable), strict=True)
            ),
            warnings=list(self.warnings),
            speeds_hz=np.asarray(self.speeds_hz).tolist(),
            period=list(self.period),
            iterations=self.iterations,
            evaluations=self.evaluations,
            loss=self.loss,
            sigma=self.sigma,
            seconds=self.seconds,
            converged=self.converged,
            message=self.message,
            max_multiplier=self.max_multiplier,
            params=self.params.to_dict(),
            protocol=self.protocol,
            suggested_free=list(self.suggested_free),
            model_explains_noise=self.model_explains_noise,
            sigma_limit=self.sigma_limit,
        )
        if self.profiles:
            out["profiles"] = {n: p.to_dict() for n, p in self.profiles.items()}
        return out


# ---------------------------------------------------------------------------
# stages


def _initial_theta(problem: FitProblem) -> np.ndarray:
    """The unconstrained coordinates of `params0`, checked against the data size."""
    theta = []
    for name, kind in zip(problem.free, problem.transforms, strict=True):
        try:
            theta.append(to_unconstrained(kind, float(getattr(problem.params0, name))))
        except ValueError as err:
            raise ValueError(f"free parameter {name!r}: {err}") from None
    theta = np.array(theta)
    if problem.size <= theta.size:
        raise ValueError(
            f"{problem.size} measured numbers cannot determine {theta.size} parameters"
        )
    return theta


def _period_note(problem: FitProblem, ends: np.ndarray) -> str | None:
    """A warning when the warm-up's periods at `params0` are not the data's."""
    periods0 = [detect_period(e) for e in ends]
    wanted = problem.lane_periods.tolist()
    if periods0 == wanted:
        return None
    return (
        f"periods at params0 {periods0} differ from the data's {wanted}: Newton "
        "looks for orbits of the data's periods regardless; check the stability "
        "report"
    )


def _first_point(problem: FitProblem, theta, n_warmup: int, log, stage=None):
    """Warm start and iteration 0's point; a failed shooting is a `ShootingError`.

    `stage(message)`, if given, is a context that shows each of the two long
    waits while it lasts (each compiles its program first). Returns the point
    and any note on the periods at `params0`.
    """
    stage = stage or (lambda message: contextlib.nullcontext())
    with stage(
        f"warm-up, {n_warmup} revolutions at {problem.speeds_hz.size} speeds "
        "(compiling first) ..."
    ):
        y_warm, ends = problem.warm_start(n_warmup)
    note = _period_note(problem, ends)
    if note is not None:
        log("identify: warning: " + note)
    with stage("Newton shooting and the Jacobian at the start (compiling first) ..."):
        point = problem.evaluate(theta, y_warm)
    if not np.all(point.ok):
        hz = problem.speeds_hz
        raise ShootingError(
            f"no periodic steady state of the data's periods found at the initial "
            f"parameters at speeds {hz[~point.ok].tolist()} Hz "
            f"(after {n_warmup} warm-up revolutions)"
        )
    return point, note


def _phase_start(problem: FitProblem, theta, n_warmup: int, log, stage):
    """Start `alpha` where the model's 1x best matches the data's (recordings).

    Returns the problem held at the new `alpha`, its theta, first point and note.
    """
    point, _ = _first_point(problem, theta, n_warmup, lambda message: None, stage)
    j = problem.free.index("alpha")
    alpha = float(natural_values(problem.transforms, theta)[j])
    alpha += phase_shift_deg(problem, point)
    alpha = (alpha + 180.0) % 360.0 - 180.0
    log(f"identify: unbalance angle from the keyphasor mark starts at {alpha:.4g} deg")
    problem = problem.with_params0(problem.params0.replace(alpha=alpha))
    theta = np.array(theta, dtype=float)
    theta[j] = to_unconstrained(problem.transforms[j], alpha)
    point, note = _first_point(problem, theta, n_warmup, log)
    return problem, theta, point, note


def _max_multiplier(point: Point) -> float:
    """Largest Floquet-multiplier modulus of the point's orbits over all lanes.

    An unstable periodic orbit is not what a rig would show, so a fit onto one
    is reported as not converged. The monodromies come with the point's
    residuals (the same pass along each orbit).
    """
    moduli = np.abs(np.linalg.eigvals(point.monodromy))
    return float(np.max(moduli)) if moduli.size else 0.0


def _final_message(it, max_multiplier: float, notes, explained: str | None) -> str:
    """Why the fit stopped, then (not converged) `explained`, then the notes."""
    message = it.message
    if it.done and max_multiplier >= 1.0:
        message += (
            f"; but a fitted orbit is unstable (|multiplier| {max_multiplier:.3f} >= 1)"
        )
    elif it.done and explained is not None:
        explained = "but " + explained
    return "; ".join([message, *([explained] if explained else []), *notes])


def _wrapped(free, values) -> np.ndarray:
    """The values with an unbalance angle wrapped into [-180, 180) degrees."""
    values = np.array(values, dtype=float)
    if "alpha" in free:
        j = free.index("alpha")
        values[j] = (values[j] + 180.0) % 360.0 - 180.0
    return values


def _in_dwell_order(problem: FitProblem, lane_values) -> list:
    order = np.argsort(problem.lane_dwells)
    return [lane_values[i] for i in order]


# ---------------------------------------------------------------------------
# the fit


@dataclasses.dataclass(frozen=True)
class _Fit:
    """What the stages hand on: the problem, the loop's end and its analysis."""

    problem: FitProblem
    it: object
    point: Point
    uncertainty: Uncertainty
    notes: tuple[str, ...]


@dataclasses.dataclass(frozen=True)
class _Options:
    """How a fit runs: the model and its settings (see `identify`)."""

    model: object
    contact: object
    steps_per_period: int
    n_warmup: int
    points_per_rev: int
    max_period: int
    free: tuple[str, ...]


def _run(data, params0, options: _Options, settings: Settings, progress) -> _Fit:
    """Problem, first point, iteration and uncertainty (see `identify`)."""
    free = options.free
    problem = fit_problem(
        data,
        params0,
        free,
        model=options.model,
        contact=options.contact,
        steps_per_period=options.steps_per_period,
    )
    theta = _initial_theta(problem)
    n_warmup = options.n_warmup

    def stage(message: str):
        return waiting(f"identify: {message}", progress.verbose, progress.t_start)

    periods = sorted({int(k) for k in problem.lane_periods})
    progress.log(
        f"identify: {problem.speeds_hz.size} dwells of period "
        f"{', '.join(map(str, periods))} revolution(s), {len(free)} free "
        f"parameters ({', '.join(free)})"
    )
    if isinstance(data, Measurements) or "alpha" not in free:
        first, note = _first_point(problem, theta, n_warmup, progress.log, stage)
    else:
        problem, theta, first, note = _phase_start(
            problem, theta, n_warmup, progress.log, stage
        )
    it = iterate(problem.evaluate, problem.speeds_hz, first, settings, progress)
    point = it.final
    analysis = uncertainty(problem.free, problem.transforms, point)
    notes = [] if note is None else [note]
    if not isinstance(data, Measurements):
        notes += [n for n in [contact_note(data, params0, free)] if n]
    for line in (*analysis.warnings, *notes):
        progress.log("identify: warning: " + line)
    return _Fit(problem, it, point, analysis, tuple(notes))


def _noise_check(dwells, p: int, sigma: float) -> tuple[bool, float, str | None]:
    """Whether a recording's noise explains sigma: (explains, limit, warning)."""
    limit = sigma_limit(
        [d.orbit.size for d in dwells],
        [periodic_average(d.revolutions, d.period)[2] for d in dwells],
        p,
    )
    explains = bool(sigma <= limit)
    return explains, limit, None if explains else unexplained_note(sigma, limit)


def _result(fit: _Fit, data, progress, protocol, profiled, t_start) -> IdentifyResult:
    problem, it, analysis = fit.problem, fit.it, fit.uncertainty
    values = _wrapped(problem.free, analysis.values)
    max_multiplier = _max_multiplier(fit.point)
    recording = not isinstance(data, Measurements)
    orbits = explains = limit = None
    flagged = []
    if recording:
        orbits = tuple(model_orbits(problem, fit.point))
        explains, limit, note = _noise_check(data, len(problem.free), analysis.sigma)
        if note is not None:
            flagged.append(note)
            progress.log("identify: warning: " + note)
    far = misfit(analysis.sigma, recording)
    converged = it.done and max_multiplier < 1.0 and not far
    explained = None
    if not converged:
        explained = explain(
            problem.free, analysis.sigma, recording, stop_kind(it.message)
        )
    return IdentifyResult(
        params=problem.params0.replace(
            **{n: float(v) for n, v in zip(problem.free, values, strict=True)}
        ),
        free=problem.free,
        values=values,
        stderr={
            n: float(v) for n, v in zip(problem.free, analysis.stderr, strict=True)
        },
        covariance=analysis.covariance,
        correlation=analysis.correlation,
        loss=it.loss,
        sigma=analysis.sigma,
        iterations=it.iteration,
        evaluations=it.evaluations,
        seconds=time.perf_counter() - t_start,
        converged=converged,
        message=_final_message(it, max_multiplier, fit.notes, explained),
        history=tuple(progress.history),
        max_multiplier=max_multiplier,
        speeds_hz=np.array(_in_dwell_order(problem, problem.speeds_hz)),
        period=tuple(int(k) for k in _in_dwell_order(problem, problem.lane_periods)),
        identifiable=analysis.identifiable,
        warnings=(*analysis.warnings, *fit.notes, *flagged),
        profiles=profiled,
        model_orbits=orbits,
        protocol=protocol,
        suggested_free=suggest_free(problem.free) if far else (),
        model_explains_noise=explains,
        sigma_limit=limit,
    )


def identify(
    data,
    params0: Params | None = None,
    free: Sequence[str] = ("mu", "beta"),
    *,
    phase: bool = True,
    points_per_rev: int = POINTS_PER_REV,
    max_period: int = MAX_PERIOD,
    profile_points: int = 0,
    model="torsional",
    contact="switched",
    steps_per_period: int = 96,
    n_warmup: int = 150,
    max_iter: int = 40,
    ftol: float = 1e-10,
    xtol: float = 1e-7,
    lam0: float = 1e-3,
    callback: Callable[[dict], None] | None = None,
    verbose: bool = False,
) -> IdentifyResult:
    """Fit parameters to steady-state data by Levenberg-Marquardt.

    The solver is `optimistix.LevenbergMarquardt`, driven one `step` at a time
    from a host loop that evaluates the residuals and Jacobian by Newton
    shooting at each trial point (`rubjax._identify.lm`).

    Args:
        data: `Measurements`; or a `Recording` of a rig (two probes and a
            keyphasor; resampled to shaft angle, averaged per dwell and its
            period detected by `process_recording`), or its processed dwells.
        params0: initial parameters; the `free` ones are fitted, the rest
            fixed. None (default) is `Params()` (Table 1).
        free: names of the fitted parameters (any of `Params.NUMERIC` except
            "Kt_ref"), a sequence or a comma-separated string; default
            ("mu", "beta").
        phase: for a recording, also fit `alpha`, the unbalance's angle from
            the keyphasor mark (degrees), starting where the model's
            once-per-revolution component best matches the data's (default
            True). Ignored for `Measurements`.
        points_per_rev: orbit points per revolution of a recording's order
            tracking (default 32).
        max_period: the largest period looked for in a recording's dwells
            (default 8).
        profile_points: grid values of each parameter's profile likelihood
            (`IdentifyResult.profiles`); 0 (default) computes none, else >= 2.
        model: "torsional" (default), "lateral" or a model instance.
        contact: contact law (name or instance); "switched" (default, the exact
            law: its cut steps give exact derivatives of the orbit on each side
            of the switch) or `FIT_CONTACT` (`Smooth(width=5e-8)`, m: a faster
            fit whose smoothing biases the estimates slightly).
        steps_per_period: RK4 steps per fastest natural period of `params0` at
            the slowest speed of each period group; 96 keeps >= 48 for any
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
        verbose: print progress lines to stderr (default False).

    Returns:
        An `IdentifyResult`. Raises `ValueError` (before anything is traced)
        for bad settings or a recording that cannot be used, and
        `ShootingError` if the steady state cannot be found at the initial
        parameters.
    """
    t_start = time.perf_counter()
    params0 = Params() if params0 is None else params0
    free = validate_free(free)
    settings = Settings(max_iter=max_iter, ftol=ftol, xtol=xtol, lam0=lam0)
    if profile_points and profile_points < 2:
        raise ValueError(f"'profile_points' must be 0 or >= 2, got {profile_points}")
    data = as_data(data, points_per_rev=points_per_rev, max_period=max_period)
    if not isinstance(data, Measurements) and phase and "alpha" not in free:
        free = (*free, "alpha")
    transforms = tuple(transform_for(n) for n in free)
    progress = FitProgress(free, transforms, callback, verbose, t_start)
    options = _Options(
        model, contact, steps_per_period, n_warmup, points_per_rev, max_period, free
    )
    fit = _run(data, params0, options, settings, progress)
    profiled = {}
    if profile_points:
        profiled = profiles(
            fit.problem,
            fit.point,
            fit.uncertainty,
            profile_points,
            settings,
            progress.log,
            progress=verbose,
        )
    result = _result(fit, data, progress, _protocol(data, options), profiled, t_start)
    # The first clause only: the advice of an unconverged fit is in `message`
    # (the command line prints it once, as its own error line).
    head = result.message.split("; ")[0]
    if not result.converged:
        head += " (not converged: see the message)"
    progress.log(
        f"identify: {head}; {result.evaluations} evaluations, {result.seconds:.1f} s"
    )
    return result


def _protocol(data, options: _Options) -> dict:
    """How the data were processed and fitted, JSON-ready."""
    contact = options.contact
    out = dict(
        data="measurements" if isinstance(data, Measurements) else "recording",
        model=options.model if isinstance(options.model, str) else "custom",
        contact=getattr(contact, "name", contact),
        contact_width_m=_json_number(getattr(contact, "width", np.nan)),
        steps_per_period=options.steps_per_period,
        n_warmup=options.n_warmup,
        free=list(options.free),
    )
    if not isinstance(data, Measurements):
        out.update(
            points_per_rev=options.points_per_rev,
            max_period=options.max_period,
            phase="alpha is the unbalance angle from the keyphasor mark, degrees",
            revolutions=[d.n_revolutions for d in data],
            scatter_m=[d.scatter_m.tolist() for d in data],
            stderr_m=[d.stderr_m.tolist() for d in data],
        )
    return out
