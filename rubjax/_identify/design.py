"""What to measure next: the D-optimal choice of dwell speeds.

A dwell at candidate speed c would give the synchronous average of its orbit,
k P points of (x, y), each with standard error se_c = noise / sqrt(R // k)
(R revolutions of period k, probe noise `noise_m` per resampled point). Its
Fisher information about the free parameters is F_c = J_c^T J_c / se_c^2,
with J_c the derivative of the model's orbit points in the parameters
(natural units): forward tangents through the periodic orbit by the implicit
function theorem, the fit's own Jacobian (`FitProblem.evaluate`). With a
fit already made, its information F_0 = covariance^-1 is where the new dwells
start from.

The design is the set of `n_dwells` distinct candidates that maximises
log det(F_0 + sum F_c) (D-optimality: the smallest volume of the joint
confidence ellipsoid), found greedily and then improved by exchanges
(Fedorov) until no swap of a chosen candidate for another raises it. The
determinant is taken in relative units (each parameter scaled by its value,
an angle by one radian), with a ridge of 1e-12 of the mean diagonal so that
the first greedy picks, before the information has full rank, are compared
too. Candidates whose steady state at the parameters is not periodic (no
period up to `max_period` after `n_warmup` revolutions), whose shooting
fails, or whose orbit is unstable are left out, with the reason.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import warnings
from collections.abc import Sequence

import numpy as np
from jaxtyping import Float, Int

from .._checks import check_int, check_real
from .._params import Params
from .._vector_field import make_model
from .engine import detect_period
from .groups import FitProblem
from .measurements import Measurements
from .residuals import (
    build_problem,
    forward_problem,
    warm_start,
)
from .signal import MAX_PERIOD, POINTS_PER_REV
from .transforms import transform_for, validate_free
from .waiting import waiting

__all__ = ["Design", "design"]

#: the ridge added to the scaled information, relative to its mean diagonal
RIDGE = 1e-12

#: default probe noise per resampled point, m, and revolutions per dwell
NOISE_M = 1e-7
REVOLUTIONS = 30


@dataclasses.dataclass(frozen=True)
class Design:
    """The chosen dwell speeds and the uncertainty they are expected to leave.

    Attributes:
        speeds_hz: the chosen speeds, Hz, (n_dwells,), increasing.
        free: the parameters designed for.
        stderr: predicted standard error by name with the chosen dwells (and
            the prior fit's information, if any), in each parameter's
            `Params` unit (as `IdentifyResult.stderr`).
        stderr_prior: the prior fit's standard error by name, or None.
        log_det: log det of the scaled information of the design.
        candidates_hz: the candidate speeds, Hz, (C,).
        periods: each candidate's period k at the parameters, (C,); 0 where
            it was left out.
        excluded: one line per candidate left out, with the reason.
        params: the parameters the design is made at.
        noise_m, revolutions: the assumed probe noise per resampled point, m,
            and revolutions per dwell.
        information: each candidate's Fisher information in relative units
            (`scale`), (C, p, p); zero for a candidate left out.
        prior_information: the prior fit's, (p, p) (zero without one).
        scale: each parameter's unit of the relative information: its value,
            or 1 rad (in degrees) for an angle, (p,).
        protocol: the settings of the candidates' steady states (model,
            contact, points per revolution, period limit, steps, warm-up).
        seconds: wall time, s.
    """

    speeds_hz: Float[np.ndarray, " K"]
    free: tuple[str, ...]
    stderr: dict[str, float]
    stderr_prior: dict[str, float] | None
    log_det: float
    candidates_hz: Float[np.ndarray, " C"]
    periods: Int[np.ndarray, " C"]
    excluded: tuple[str, ...]
    params: Params
    noise_m: float
    revolutions: int
    information: Float[np.ndarray, "C p p"]
    prior_information: Float[np.ndarray, "p p"]
    scale: Float[np.ndarray, " p"]
    protocol: dict
    seconds: float

    def log_det_of(self, speeds_hz) -> float:
        """log det of the relative information with dwells at `speeds_hz` (some
        of `candidates_hz`) and the prior's: the design's criterion."""
        chosen = [int(np.flatnonzero(self.candidates_hz == v)[0]) for v in speeds_hz]
        return _log_det(self.prior_information + self.information[chosen].sum(axis=0))

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary (values by parameter name in `Params` units)."""

        def by_name(values):
            if values is None:
                return None
            return {n: (v if np.isfinite(v) else None) for n, v in values.items()}

        return dict(
            speeds_hz=self.speeds_hz.tolist(),
            free=list(self.free),
            stderr=by_name(self.stderr),
            stderr_prior=by_name(self.stderr_prior),
            log_det=self.log_det,
            candidates_hz=self.candidates_hz.tolist(),
            periods=self.periods.tolist(),
            excluded=list(self.excluded),
            params=self.params.to_dict(),
            noise_m=self.noise_m,
            revolutions=self.revolutions,
            protocol=self.protocol,
            seconds=self.seconds,
        )


def _checked_candidates(candidates_hz, n_dwells: int) -> np.ndarray:
    hz = np.asarray(candidates_hz, dtype=float)
    if hz.ndim != 1 or hz.size == 0:
        raise ValueError(
            f"'candidates_hz' must be a non-empty 1-D array, got {hz.shape}"
        )
    check_real("candidates_hz", hz, lo=0.0, unit="Hz")
    if np.unique(hz).size != hz.size:
        raise ValueError("'candidates_hz' has duplicates")
    if n_dwells > hz.size:
        raise ValueError(
            f"'n_dwells' = {n_dwells} exceeds the {hz.size} candidate speeds"
        )
    return hz


def _candidate_periods(model, params, hz, options):
    """Each candidate's period after the warm-up (None: not periodic) and states."""
    probe = forward_problem(
        model,
        params,
        hz,
        kinds=("orbits",),
        steps_per_period=options["steps_per_period"],
        points_per_rev=options["points_per_rev"],
    )
    states, ends = warm_start(probe, options["n_warmup"])
    periods = [detect_period(e, max_period=options["max_period"]) for e in ends]
    return periods, states


def _candidate_problem(model, params, free, hz, periods, options) -> FitProblem:
    """The features' problem of the periodic candidates, one group per period."""
    P = options["points_per_rev"]
    groups, lanes = [], []
    for k in sorted({k for k in periods if k}):
        chosen = np.flatnonzero(np.array([p == k for p in periods]))
        zeros = Measurements(
            hz[chosen], period=k, orbits=np.zeros((chosen.size, k * P, 2))
        )
        group = build_problem(
            zeros,
            params,
            free,
            model=model,
            contact=None,
            steps_per_period=options["steps_per_period"],
            natural=True,
            weights={"orbits": np.ones((chosen.size, 1, 1))},
        )
        groups.append(group)
        lanes.append(chosen)
    return FitProblem(tuple(groups), tuple(lanes))


def _scale(free, params) -> np.ndarray:
    """Each parameter's unit of relative change: its value, or 1 rad for angles."""
    out = []
    for name in free:
        kind = transform_for(name)
        value = abs(float(getattr(params, name)))
        out.append(180.0 / math.pi if kind == "radians" else (value or 1.0))
    return np.array(out)


def _log_det(info) -> float:
    ridge = RIDGE * max(float(np.trace(info)) / info.shape[0], np.finfo(float).tiny)
    sign, value = np.linalg.slogdet(info + ridge * np.eye(info.shape[0]))
    return float(value) if sign > 0 else -math.inf


def _choose(prior, infos: list[np.ndarray], n_dwells: int) -> list[int]:
    """Greedy, then exchanges until no swap raises log det (indices into infos)."""
    chosen: list[int] = []
    for _ in range(n_dwells):
        rest = [c for c in range(len(infos)) if c not in chosen]
        base = prior + sum((infos[c] for c in chosen), np.zeros_like(prior))
        chosen.append(max(rest, key=lambda c: _log_det(base + infos[c])))
    improved = True
    while improved:
        improved = False
        current = _log_det(prior + sum(infos[c] for c in chosen))
        for i in range(len(chosen)):
            others = chosen[:i] + chosen[i + 1 :]
            base = prior + sum((infos[c] for c in others), np.zeros_like(prior))
            rest = [c for c in range(len(infos)) if c not in chosen]
            if not rest:
                break
            best = max(rest, key=lambda c: _log_det(base + infos[c]))
            if _log_det(base + infos[best]) > current + 1e-9 * abs(current):
                chosen[i], improved = best, True
                current = _log_det(prior + sum(infos[c] for c in chosen))
    return sorted(chosen)


def _prior_information(prior, free, scale) -> np.ndarray:
    """The prior fit's information in scaled units (0 where it is unbounded)."""
    p = len(free)
    if prior is None:
        return np.zeros((p, p))
    cov = np.asarray(prior.covariance) / np.outer(scale, scale)
    bounded = np.isfinite(np.diag(cov))
    info = np.zeros((p, p))
    block = cov[np.ix_(bounded, bounded)]
    info[np.ix_(bounded, bounded)] = np.linalg.pinv(block, hermitian=True)
    return info


def _candidate_information(problem, point, options, scale):
    """Each periodic, converged and stable candidate's scaled information.

    Returns a dict candidate index -> (p, p) and the reasons others failed.
    """
    blocks = problem.lane_rows(point.jacobian)
    moduli = np.max(np.abs(np.linalg.eigvals(point.monodromy)), axis=-1)
    infos, excluded = {}, {}
    periods = problem.lane_periods
    for lane, c in enumerate(problem.lane_dwells):
        if not point.ok[lane]:
            excluded[int(c)] = "shooting failed"
            continue
        if moduli[lane] >= 1.0:
            excluded[int(c)] = f"unstable orbit (|multiplier| {moduli[lane]:.3f})"
            continue
        se = options["noise_m"] / math.sqrt(
            max(options["revolutions"] // periods[lane], 1)
        )
        jac = blocks[lane] * scale
        infos[int(c)] = jac.T @ jac / se**2
    return infos, excluded


@dataclasses.dataclass(frozen=True)
class _Setup:
    """What a design is made at: parameters, unknowns, their scales, settings."""

    params: Params
    free: tuple[str, ...]
    scale: np.ndarray
    options: dict


@dataclasses.dataclass(frozen=True)
class _Candidates:
    """The candidates' periods, information (index -> (p, p)) and exclusions."""

    hz: np.ndarray
    periods: list
    infos: dict
    excluded: dict


def _setup(prior, params, free, phase, noise_m, revolutions, options) -> _Setup:
    """The parameters, unknowns and options of a design (from the prior, if any)."""
    if prior is not None:
        if not prior.converged:
            # The command line refuses such a prior unless told to go on.
            warnings.warn(
                f"designing from a fit that did not converge (sigma "
                f"{prior.sigma:.3g}): its covariance need not be the data's, "
                "so the predicted standard errors may mislead",
                UserWarning,
                stacklevel=3,
            )
        params = prior.params if params is None else params
        free = prior.free  # the prior's information is about exactly these
        recorded = prior.protocol.get("scatter_m")
        if noise_m is None and recorded:
            noise_m = float(np.median(recorded))
        if revolutions is None and prior.protocol.get("revolutions"):
            revolutions = int(np.median(prior.protocol["revolutions"]))
    params = Params() if params is None else params
    free = validate_free(free)
    if prior is None and phase and "alpha" not in free:
        free = (*free, "alpha")
    noise_m = NOISE_M if noise_m is None else noise_m
    revolutions = REVOLUTIONS if revolutions is None else revolutions
    options = dict(
        options,
        noise_m=float(check_real("noise_m", noise_m, lo=0.0, unit="m")),
        revolutions=check_int("revolutions", revolutions, minimum=1),
    )
    return _Setup(params, free, _scale(free, params), options)


def _candidates(setup: _Setup, model, hz, wait) -> _Candidates:
    """Warm-up, periods, shooting and information at every candidate speed.

    `wait(message)` is a context that shows each long wait while it lasts.
    """
    options = setup.options
    with wait(
        f"design: warm-up, {options['n_warmup']} revolutions at {hz.size} "
        "candidate speeds (compiling first) ..."
    ):
        periods, states = _candidate_periods(model, setup.params, hz, options)
    excluded = {
        i: f"not periodic (no period <= {options['max_period']} after "
        f"{options['n_warmup']} revolutions)"
        for i, k in enumerate(periods)
        if k is None
    }
    infos = {}
    if len(excluded) < hz.size:
        problem = _candidate_problem(
            model, setup.params, setup.free, hz, periods, options
        )
        theta = np.array([float(getattr(setup.params, n)) for n in setup.free])
        with wait(
            f"design: Newton shooting and the Jacobians at the "
            f"{hz.size - len(excluded)} periodic candidates (compiling first) ..."
        ):
            point = problem.evaluate(theta, states[problem.lane_dwells])
        infos, failed = _candidate_information(problem, point, options, setup.scale)
        excluded.update(failed)
    return _Candidates(hz, periods, infos, excluded)


def design(
    candidates_hz: Sequence[float],
    n_dwells: int,
    params: Params | None = None,
    free: Sequence[str] = ("mu", "beta"),
    *,
    prior=None,
    phase: bool = True,
    noise_m: float | None = None,
    revolutions: int | None = None,
    points_per_rev: int = POINTS_PER_REV,
    max_period: int = MAX_PERIOD,
    model="torsional",
    contact="switched",
    steps_per_period: int = 96,
    n_warmup: int = 150,
    verbose: bool = False,
) -> Design:
    """Choose `n_dwells` of the candidate speeds that best determine `free`.

    Args:
        candidates_hz: candidate drive speeds, Hz, (C,).
        n_dwells: how many dwells to choose (1 <= n_dwells <= C).
        params: the parameters at which to design; None: the prior fit's
            `params`, else `Params()` (Table 1).
        free: the parameters to determine (names as `Params`); with a prior
            fit, its own `free`.
        prior: an `IdentifyResult` whose information the new dwells add to
            (and whose recording sets the default noise and revolutions), or
            None; one that did not converge gives a `UserWarning`.
        phase: without a prior, also count the unbalance angle from the
            keyphasor mark (`alpha`) among the unknowns, as a recording's fit
            does (default True).
        noise_m: probe noise per resampled point, m: the prior recording's
            median scatter, else 1e-7.
        revolutions: revolutions per dwell: the prior recording's median,
            else 30.
        points_per_rev, max_period, model, contact, steps_per_period, n_warmup:
            as for `identify`.
        verbose: progress lines on stderr.

    Returns:
        A `Design`. Raises `ValueError` for bad arguments, or when fewer
        than `n_dwells` candidates have a usable steady state.
    """
    t_start = time.perf_counter()
    n_dwells = check_int("n_dwells", n_dwells, minimum=1)
    hz = _checked_candidates(candidates_hz, n_dwells)
    options = dict(
        points_per_rev=check_int("points_per_rev", points_per_rev, minimum=4),
        max_period=check_int("max_period", max_period, minimum=1),
        steps_per_period=steps_per_period,
        n_warmup=n_warmup,
    )
    setup = _setup(prior, params, free, phase, noise_m, revolutions, options)

    def log(message: str) -> None:
        # each line with the time since the start, as the fit's progress lines
        if verbose:
            elapsed = time.perf_counter() - t_start
            print(f"{message} {elapsed:.1f}s", file=sys.stderr, flush=True)

    def wait(message: str):
        return waiting(message, verbose, t_start)

    mdl = make_model(model, contact)
    candidates = _candidates(setup, mdl, hz, wait)
    design_ = _chosen(setup, candidates, n_dwells, prior, log)
    protocol = dict(mdl.to_dict(), **options)
    return dataclasses.replace(
        design_, protocol=protocol, seconds=time.perf_counter() - t_start
    )


def _chosen(setup: _Setup, cands: _Candidates, n_dwells: int, prior, log) -> Design:
    """The `Design` from the candidates' information."""
    hz = cands.hz
    lines = tuple(f"{hz[i]:.6g} Hz: {why}" for i, why in sorted(cands.excluded.items()))
    usable = sorted(cands.infos)
    if len(usable) < n_dwells:
        raise ValueError(
            f"only {len(usable)} of {hz.size} candidate speeds have a usable steady "
            f"state, fewer than n_dwells = {n_dwells}: " + "; ".join(lines)
        )
    prior_info = _prior_information(prior, setup.free, setup.scale)
    picks = _choose(prior_info, [cands.infos[c] for c in usable], n_dwells)
    chosen = [usable[i] for i in picks]
    total = prior_info + sum(cands.infos[c] for c in chosen)
    cov = np.linalg.pinv(total, hermitian=True) * np.outer(setup.scale, setup.scale)
    log("design: chosen " + ", ".join(f"{hz[c]:.6g}" for c in chosen) + " Hz")
    periods = [
        0 if (i in cands.excluded or k is None) else k
        for i, k in enumerate(cands.periods)
    ]
    p = len(setup.free)
    information = np.zeros((hz.size, p, p))
    for c, info in cands.infos.items():
        information[c] = info
    return Design(
        speeds_hz=hz[chosen],
        free=setup.free,
        stderr={
            n: float(v)
            for n, v in zip(setup.free, np.sqrt(np.abs(np.diag(cov))), strict=True)
        },
        stderr_prior=None if prior is None else dict(prior.stderr),
        log_det=_log_det(total),
        candidates_hz=hz,
        periods=np.array(periods),
        excluded=lines,
        params=setup.params,
        noise_m=setup.options["noise_m"],
        revolutions=setup.options["revolutions"],
        information=information,
        prior_information=prior_info,
        scale=setup.scale,
        protocol={},
        seconds=0.0,
    )
