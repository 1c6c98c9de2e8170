"""Regime probability along speed: a fit's uncertainty carried to the regimes.

`regime_probability(fit, s=grid, samples=M)` draws M parameter sets from the
fit's Gaussian (`rubjax._identify.fit_file.FitSummary.samples`), runs every
(sample, speed) pair from rest as one batched run on the lane engine (the
sweep's chunks, `rubjax._sweep.run_chunk_task`, each point with its own
coefficients, computed for each draw as a sweep of that draw computes them,
so that a draw's runs are bit for bit those of `sweep`), classifies every
run (`rubjax._chaos.classify.classify`: the repeat test, then, with
`lyapunov=True`, the largest Lyapunov exponent, then the 0-1 test) and
counts, at each speed, how many of the M
samples fall in each regime: period k (1 .. `max_period`), quasi-periodic,
chaotic, unresolved, failed. Separately it says whether each run is in
contact (the switching function g = r - R0, about the stator's centre,
reaching 0 on the attractor).

The probabilities are Monte-Carlo estimates from M draws: each comes with a
Wilson score interval (`wilson_interval`, the binomial interval that stays
inside [0, 1] and is honest at 0 and 1) and the binomial standard error
sqrt(p (1 - p) / M). A regime that no draw reaches has probability 0 with an
upper bound of about z^2 / M (3.8 / M at 95 %), not "impossible".

Speeds. The grid is the speed ratio s (`s=`), as every rubjax instrument
takes it, or the drive frequency in Hz (`hz=`), as a rig knows it. The speed
ratio of a drive frequency depends on the parameters (s = 2 pi f / Omega_s1,
Omega_s1 = Omega2 * 2 / (1 + beta^-1/2)), so a grid in Hz is converted per
sample: a fixed drive frequency is a different s for each drawn beta, and a
fixed s a different drive frequency. `RiskResult.s` holds the speed ratio of
every run either way.

Contact. The Poincaré samples see the orbit once per revolution only, so a
touch between them would be missed: after the run each point is integrated
on for `contact_revs` more revolutions (default `max_period`, which covers
every periodic orbit the classification can name) from its final state with
the fixed-step map of the shooting (RK4, steps cut at the switch), keeping
the largest g over every step end, together with g at the kept samples. A
run is in contact where that largest g is >= 0. A failed run counts as not
in contact (its regime, "failed", says so).
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import _io
from .._attractors.lane_newton import COMPACT_STEPPER
from .._checks import check_int
from .._identify.fit_file import FitSummary
from .._methods import AdaptiveStep
from .._names import check_speed
from .._results import SavedInFolder, load_result
from .._step_policy import fixed_step_counts
from .._sweep import ChunkTask, Progress, run_chunk_task
from .._sweep import _chunks as sweep_chunks
from .._vector_field import make_model, model_params, point_coefficients
from .classify import CHAOTIC, FAILED, PERIODIC, QUASI_PERIODIC, UNRESOLVED, classify

__all__ = ["RiskResult", "regime_names", "regime_probability", "wilson_interval"]

#: the regimes that are not a period, after period-1 .. period-K, in this order
OTHER_REGIMES = ("quasi-periodic", "chaotic", "unresolved", "failed")

#: z of the two-sided 95 % interval, the default confidence of the intervals
Z95 = 1.959963984540054

#: the contact probe's steps: the shooting's (RK4, cut at the switch), a
#: cut step's two parts in one loop (the same steps to the last bits, in a
#: program that compiles in 9 s instead of 15)
PROBE_STEPPER = COMPACT_STEPPER


def regime_names(max_period: int) -> tuple[str, ...]:
    """The regimes counted: period-1 .. period-`max_period`, then
    `OTHER_REGIMES`; a regime's index in this tuple is its code in a
    `RiskResult`."""
    return (*(f"period-{k}" for k in range(1, max_period + 1)), *OTHER_REGIMES)


def _regime_codes(labels, periods, max_period: int) -> np.ndarray:
    """A classification's labels and periods as indices into `regime_names`."""
    labels, periods = np.asarray(labels), np.asarray(periods)
    other = {QUASI_PERIODIC: 0, CHAOTIC: 1, UNRESOLVED: 2, FAILED: 3}
    out = np.full(labels.shape, max_period + other[FAILED], dtype=np.int64)
    for lab, j in other.items():
        out[labels == lab] = max_period + j
    periodic = labels == PERIODIC
    out[periodic] = periods[periodic] - 1
    return out


def wilson_interval(k, n, z: float = Z95) -> tuple[np.ndarray, np.ndarray]:
    """The Wilson score interval of a binomial proportion k / n.

    Args:
        k: successes (any shape); n: trials (>= 1, broadcasting with k).
        z: the normal quantile of the two-sided confidence (1.96: 95 %).

    Returns:
        `(lower, upper)`, arrays of k's shape, inside [0, 1]; at k = 0 the
        upper bound is z^2 / (n + z^2), not 0.
    """
    k, n = np.asarray(k, dtype=float), np.asarray(n, dtype=float)
    p = k / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    # exactly 0 and 1 at the ends (the formula reaches them up to round-off)
    lower = np.where(k == 0, 0.0, np.clip(centre - half, 0.0, 1.0))
    upper = np.where(k == n, 1.0, np.clip(centre + half, 0.0, 1.0))
    return lower, upper


# ---------------------------------------------------------------------------
# the result


@dataclasses.dataclass(frozen=True)
class RiskResult(SavedInFolder):
    """The regimes of M draws of a fit at N speeds, and their probabilities.

    Attributes:
        grid: (N,) the speeds as given, in `unit`.
        unit: "s" (the grid is the speed ratio) or "Hz" (the drive frequency).
        s: (M, N) the speed ratio each run used (the grid itself for "s";
            2 pi f / Omega_s1 of each draw for "Hz").
        regime: (M, N) each run's regime, an index into `regimes`.
        contact: (M, N) bool, the run is in contact (module docstring).
        status: (M, N) the runs' `Status` codes (0: ok).
        gap: (M, N) the largest switching function g = r - R0 seen on the
            attractor, m (NaN for a failed run).
        draws: (M, p) the free parameters' values of each draw, in their
            `Params` units (columns in the order of `free`).
        free: (p,) the names of the fit's free parameters.
        regimes: the regimes' names (`regime_names(max_period)`).
        meta: parameters (the fit's estimates), the fit's covariance, model,
            method and protocol (grid, samples, seed, n_rev, n_keep).
        z: the normal quantile of the intervals (default 1.96: 95 %).
        lyapunov: (M, N) each run's largest Lyapunov exponent, 1/s, where
            asked for (`regime_probability(..., lyapunov=True)`), else None.
    """

    grid: np.ndarray
    unit: str
    s: np.ndarray
    regime: np.ndarray
    contact: np.ndarray
    status: np.ndarray
    gap: np.ndarray
    draws: np.ndarray
    free: tuple[str, ...]
    regimes: tuple[str, ...]
    meta: dict
    z: float = Z95
    lyapunov: np.ndarray | None = None

    kind: ClassVar[str] = "risk"

    _ARRAYS: ClassVar[tuple[str, ...]] = (
        "grid", "s", "regime", "contact", "status", "gap", "draws",
    )  # fmt: skip

    @property
    def n_samples(self) -> int:
        """M, the draws of the fit's Gaussian."""
        return int(self.regime.shape[0])

    @property
    def counts(self) -> np.ndarray:
        """(N, R) how many of the M draws fall in each regime at each speed."""
        R = len(self.regimes)
        return np.stack([np.sum(self.regime == j, axis=0) for j in range(R)], axis=1)

    @property
    def probability(self) -> np.ndarray:
        """(N, R) the fraction of draws in each regime (rows sum to 1)."""
        return self.counts / self.n_samples

    @property
    def interval(self) -> np.ndarray:
        """(N, R, 2) the Wilson interval of each probability (confidence `z`)."""
        lo, hi = wilson_interval(self.counts, self.n_samples, self.z)
        return np.stack([lo, hi], axis=-1)

    @property
    def stderr(self) -> np.ndarray:
        """(N, R) the binomial standard error sqrt(p (1 - p) / M)."""
        p = self.probability
        return np.sqrt(p * (1 - p) / self.n_samples)

    @property
    def contact_probability(self) -> np.ndarray:
        """(N,) the fraction of draws in contact at each speed."""
        return np.mean(self.contact, axis=0)

    @property
    def contact_interval(self) -> np.ndarray:
        """(N, 2) the Wilson interval of `contact_probability`."""
        lo, hi = wilson_interval(np.sum(self.contact, axis=0), self.n_samples, self.z)
        return np.stack([lo, hi], axis=-1)

    @property
    def contact_stderr(self) -> np.ndarray:
        """(N,) the binomial standard error of `contact_probability`."""
        p = self.contact_probability
        return np.sqrt(p * (1 - p) / self.n_samples)

    def of(self, regime: str) -> np.ndarray:
        """(N,) the probability of one regime ("period-2", "chaotic", ...)."""
        if regime not in self.regimes:
            raise ValueError(
                f"unknown regime {regime!r}; the regimes are {', '.join(self.regimes)}"
            )
        return self.probability[:, self.regimes.index(regime)]

    def seen(self) -> tuple[str, ...]:
        """The regimes that at least one run fell in, in `regimes` order."""
        return tuple(
            r for r, n in zip(self.regimes, self.counts.sum(0), strict=True) if n
        )

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary: the grid and, per regime seen, the probability,
        its interval and standard error at each speed; the same for contact."""
        seen = self.seen()
        iv, se, p = self.interval, self.stderr, self.probability
        out = {}
        for r in seen:
            j = self.regimes.index(r)
            out[r] = {
                "probability": p[:, j].tolist(),
                "interval": iv[:, j].tolist(),
                "stderr": se[:, j].tolist(),
            }
        return {
            "grid": self.grid.tolist(),
            "unit": self.unit,
            "samples": self.n_samples,
            "confidence": _confidence(self.z),
            "regimes": out,
            "contact": {
                "probability": self.contact_probability.tolist(),
                "interval": self.contact_interval.tolist(),
                "stderr": self.contact_stderr.tolist(),
            },
            "failed": int(np.sum(self.regime == self.regimes.index("failed"))),
            "free": list(self.free),
            "protocol": self.meta.get("protocol", {}),
        }

    def file_meta(self) -> dict:
        """The file's metadata: the run's, and what the arrays mean."""
        return {
            **self.meta,
            "unit": self.unit,
            "free": list(self.free),
            "regimes": list(self.regimes),
            "z": self.z,
        }

    def file_arrays(self) -> dict[str, np.ndarray]:
        """The arrays the file stores, by name (with the probabilities and
        their intervals, for readers without rubjax)."""
        arrays = {k: np.asarray(getattr(self, k)) for k in self._ARRAYS}
        arrays["contact"] = arrays["contact"].astype(np.int8)
        if self.lyapunov is not None:
            arrays["lyapunov"] = np.asarray(self.lyapunov)
        iv = self.interval
        return {
            **arrays,
            "probability": self.probability,
            "lower": iv[..., 0],
            "upper": iv[..., 1],
            "contact_probability": self.contact_probability,
        }

    @classmethod
    def load(cls, path) -> RiskResult:
        """Read a file written by `save` (`<folder>/risk.npz`)."""
        arrays, meta = load_result(path, cls._ARRAYS, kind=cls.kind)
        return cls(
            **{k: arrays[k] for k in cls._ARRAYS if k != "contact"},
            contact=arrays["contact"].astype(bool),
            unit=str(meta["unit"]),
            free=tuple(meta["free"]),
            regimes=tuple(meta["regimes"]),
            z=float(meta.get("z", Z95)),
            lyapunov=arrays.get("lyapunov"),
            meta=meta,
        )


def _confidence(z: float) -> float:
    """The two-sided confidence of the normal quantile z (0.95 for 1.96)."""
    return float(math.erf(z / math.sqrt(2.0)))


# ---------------------------------------------------------------------------
# the runs


def _speeds(params, s, hz, n_samples: int) -> tuple[np.ndarray, str, np.ndarray]:
    """`(grid, unit, s (M, N))`: the grid and each draw's speed ratios."""
    if (s is None) == (hz is None):
        raise ValueError("give the speeds as s=... (speed ratio) or hz=..., not both")
    grid = np.atleast_1d(np.asarray(s if hz is None else hz, dtype=float))
    name = "s" if hz is None else "hz"
    if grid.ndim != 1 or grid.size < 1:
        raise ValueError(f"{name!r} must be a 1-D grid of speeds, got {grid.shape}")
    if not np.all(np.isfinite(grid)) or np.any(grid <= 0):
        raise ValueError(f"{name!r} must be finite and > 0, got {grid.tolist()}")
    if hz is None:
        return grid, "s", np.broadcast_to(grid, (n_samples, grid.size)).copy()
    omega_s1 = np.broadcast_to(
        np.asarray(params.derived_arrays()["Omega_s1"]), (n_samples,)
    )
    # Params.speed_ratio's arithmetic, per draw
    return grid, "Hz", 2.0 * np.pi * grid[None, :] / omega_s1[:, None]


def _draw(drawn, free, m: int):
    """Draw `m` of a batched `Params`, its free fields plain floats."""
    return drawn.replace(**{n: float(np.asarray(getattr(drawn, n))[m]) for n in free})


def _per_point(model, method, drawn, free, s_run):
    """`(coeffs, n_steps)` of every (draw, speed) point, C order, each draw's
    computed as a sweep of that draw computes them (its parameters plain
    numbers, broadcast against the speeds): batched parameter fields would
    compile other arithmetic (a power's last bit), and a lane's steps follow
    its coefficients' bits, so each point's run is that of `sweep`."""
    coeffs, n_steps = [], []
    for m in range(s_run.shape[0]):
        one = _draw(drawn, free, m)
        coeffs.append(point_coefficients(model, one, s_run[m]))
        steps = fixed_step_counts(model, one, s_run[m], method.steps_per_period)
        n_steps.append(np.broadcast_to(steps, s_run[m].shape))
    flat = jax.tree_util.tree_map(lambda *a: np.concatenate(a), *coeffs)
    return flat, np.concatenate(n_steps)


def _chunks(work: np.ndarray) -> list[np.ndarray]:
    """Consecutive points in the sweep's chunks (`rubjax._sweep._chunks`:
    about `CHUNK_WORK` point-steps each, the unit of memory and of
    progress), each as an array of point indices."""
    groups = [[p] for p in range(len(work))]
    return [np.concatenate(chunk) for chunk in sweep_chunks(groups, work, None)]


def run_points(model, method, coeffs, n_steps, *, n_rev, n_keep, progress):
    """Every point of `coeffs` (its own coefficients each) from rest on the
    lane engine, in the sweep's chunks: `(samples (P, n_keep, n_state),
    status (P,), final (P, n_state))`; `progress` a `Progress`."""
    work = n_rev * np.asarray(n_steps, dtype=float)
    progress.total_work = float(np.sum(work))
    out = {k: [] for k in ("samples", "status", "final")}
    for pts in _chunks(work):
        task = ChunkTask(
            model=model,
            method=method,
            coeffs=jax.tree_util.tree_map(
                lambda a, pts=pts: np.asarray(a)[pts], coeffs
            ),
            n_steps=np.asarray(n_steps)[pts],
            chains=None,
            n_rev=n_rev,
            n_keep=n_keep,
        )
        chunk_work = float(np.sum(work[pts]))

        def on_fraction(done, frac, chunk_work=chunk_work):
            progress.update(
                progress.base_points + done, progress.base_work + frac * chunk_work
            )

        record = run_chunk_task(task, on_fraction)
        for k in out:
            out[k].append(np.asarray(record[k]))
        progress.base_points += pts.size
        progress.base_work += chunk_work
        progress.update(progress.base_points, progress.base_work)
    progress.update(progress.base_points, progress.total_work, final=True)
    return tuple(np.concatenate(out[k]) for k in ("samples", "status", "final"))


@eqx.filter_jit
def _largest_gap(model, c, y0, samples, n_steps: int, n_revs: int):
    """The largest switching function g over `n_revs` revolutions of
    `n_steps` fixed steps from `y0` (n_state, B) and over the `samples`
    (n_keep, n_state, B; NaN ignored), per lane (B,)."""
    h = model.period(c) / n_steps
    state = PROBE_STEPPER.init(model, c, jnp.zeros_like(h), h, y0)
    g_samples = jnp.nanmax(
        jax.vmap(lambda u: model.surface(u, c))(samples), axis=0, initial=-jnp.inf
    )

    def step(k, carry):
        y, st, g = carry
        # time since the revolution's start: the phase Omega t stays exact
        out = PROBE_STEPPER.step(model, c, (k % n_steps) * h, h, y, st)
        return out.y1, out.state, jnp.maximum(g, model.surface(out.y1, c))

    g0 = jnp.maximum(g_samples, model.surface(y0, c))
    _, _, g = jax.lax.fori_loop(0, n_steps * n_revs, step, (y0, state, g0))
    return g


def _lane_bucket(n: int) -> int:
    """The probe's lane count for `n` points: a power of two (at least 16),
    so that runs of similar size share one compiled program."""
    return max(16, 1 << (int(n) - 1).bit_length())


def contact_gaps(model, coeffs, final, samples, n_steps, n_revs: int) -> np.ndarray:
    """(P,) the largest g = r - R0 (m) on each point's attractor: at its
    kept samples and every step end of `n_revs` revolutions from `final`
    (P, n_state), with `max(n_steps)` fixed steps per revolution (the
    policy's count of the costliest point, so no point takes fewer); NaN
    where the run failed."""
    P = final.shape[0]
    pad = _lane_bucket(P) - P

    def lanes_last(a):  # (P, ...) -> (..., B), padded with the last point
        a = np.asarray(a)
        a = np.concatenate([a, np.repeat(a[-1:], pad, axis=0)])
        return jnp.asarray(np.moveaxis(a, 0, -1))

    bad = ~np.all(np.isfinite(final), axis=1)
    gap = _largest_gap(
        model,
        jax.tree_util.tree_map(lanes_last, coeffs),
        lanes_last(np.where(bad[:, None], 0.0, final)),
        lanes_last(samples),
        int(np.max(n_steps)),
        int(n_revs),
    )
    return np.where(bad, np.nan, np.asarray(gap)[:P])


def regime_probability(
    fit,
    s=None,
    *,
    hz=None,
    samples: int = 100,
    seed: int = 0,
    model=None,
    contact="switched",
    equations: str = "printed",
    method=None,
    n_rev: int = 500,
    n_keep: int = 125,
    max_period: int = 12,
    rtol: float = 1e-3,
    contact_revs: int | None = None,
    lyapunov: bool = False,
    z: float = Z95,
    progress: bool | Progress = True,
) -> RiskResult:
    """The probability of each regime, and of contact, along speed, for a fit.

    Args:
        fit: the fit: an `IdentifyResult`, the JSON of `rubjax identify
            --json` (a dict or a file's path) or a `FitSummary`.
        s: (N,) the speeds as speed ratios; or
        hz: (N,) the speeds as drive frequencies, Hz (converted per draw:
            module docstring). Exactly one of the two.
        samples: M, the draws of the fit's Gaussian (>= 1).
        seed: the draws' seed (the result is reproducible).
        model: the model; None (default) the fit's own ("torsional" when
            the fit does not say).
        contact, equations: as in `sweep`; the switched law by default
            (the exact one), whatever law the fit used.
        method: a method on the lane engine (`sweep`'s default
            `AdaptiveStep()`).
        n_rev, n_keep: revolutions from rest and kept, as in `sweep`.
        max_period, rtol: the classification's repeat test (`classify`);
            needs n_keep > 2 max_period.
        contact_revs: revolutions of the contact probe after each run
            (default `max_period`).
        lyapunov: also compute each point's largest Lyapunov exponent, as
            `sweep(..., lyapunov=True)` does (a tangent run of every point
            from rest, about 1.9x the CPU time of a fixed-step run and many
            times the adaptive one's: 530 s against 29 s for the figure of
            docs/attractors.md), so that
            the classification tells chaotic from quasi-periodic motion by
            the exponent, and not by the 0-1 test alone.
        z: the normal quantile of the intervals (1.96: 95 %).
        progress: progress lines on stderr (or a `Progress`).

    Returns:
        A `RiskResult`: every run's regime and contact, the draws, and the
        probabilities with their intervals.
    """
    summary = FitSummary.of(fit)
    samples = check_int("samples", samples, minimum=1)
    n_rev = check_int("n_rev", n_rev, minimum=1)
    n_keep = check_int("n_keep", n_keep, minimum=1, maximum=n_rev)
    max_period = check_int("max_period", max_period, minimum=1)
    if n_keep <= 2 * max_period:
        raise ValueError(
            f"'n_keep' must exceed 2 max_period = {2 * max_period} for the "
            f"repeat test to see period {max_period}, got {n_keep}"
        )
    contact_revs = check_int(
        "contact_revs", max_period if contact_revs is None else contact_revs
    )
    name = model if model is not None else (summary.model or "torsional")
    mdl = make_model(name, contact, equations)
    method = AdaptiveStep() if method is None else method
    drawn, redrawn = summary.samples(samples, seed)
    drawn = model_params(mdl, drawn)
    grid, unit, s_run = _speeds(drawn, s, hz, samples)
    check_speed(s_run)
    N = grid.size
    s_flat = s_run.reshape(-1)
    coeffs, n_steps = _per_point(mdl, method, drawn, summary.free, s_run)
    method.check_budget(s_flat, n_steps, n_rev)
    prog = (
        progress
        if isinstance(progress, Progress)
        else Progress(
            s_flat.size,
            label=f"{mdl.name} risk ({samples} samples x {N} speeds)",
            enabled=bool(progress),
        )
    )
    kept, status, final = run_points(
        mdl, method, coeffs, n_steps, n_rev=n_rev, n_keep=n_keep, progress=prog
    )
    exponents = period = None
    if lyapunov:
        from .lyapunov import lyapunov_points

        prog.note("Lyapunov exponents: a tangent run of every point")
        exponents = np.asarray(
            lyapunov_points(
                mdl, coeffs, n_steps, n_rev=n_rev, n_keep=n_keep,
                solver=method.tangent_solver,
            ).exponents
        )  # fmt: skip
        period = np.asarray(mdl.period(coeffs))
    cls = classify(
        kept, exponents, period=period, status=status, rtol=rtol, max_period=max_period
    )
    prog.note(f"contact: {contact_revs} more revolutions of each run")
    gap = contact_gaps(mdl, coeffs, final, kept, n_steps, contact_revs)
    draws = np.zeros((samples, len(summary.free)))
    for j, n in enumerate(summary.free):
        draws[:, j] = np.broadcast_to(np.asarray(getattr(drawn, n)), (samples,))
    meta = _io.metadata(
        summary.params,
        model=mdl,
        method=method,
        protocol=dict(
            unit=unit,
            grid=grid.tolist(),
            samples=samples,
            seed=int(seed),
            redrawn=int(redrawn),
            n_rev=n_rev,
            n_keep=n_keep,
            start="rest",
            max_period=max_period,
            rtol=rtol,
            contact_revs=contact_revs,
            lyapunov=bool(lyapunov),
            classification="repeat test, then "
            + ("the largest Lyapunov exponent and " if lyapunov else "")
            + "the 0-1 test (rubjax.classify)",
            contact="max of g = r - R0 over the kept samples and every step end "
            "of contact_revs revolutions after the run (fixed-step RK4, cut "
            "at the switch) >= 0",
        ),
        fit=dict(
            source=summary.source,
            free=list(summary.free),
            estimates=dict(zip(summary.free, summary.values.tolist(), strict=True)),
            covariance=summary.covariance.tolist(),
            stderr=summary.stderr,
            sigma=None if math.isnan(summary.sigma) else summary.sigma,
            converged=summary.converged,
            model=summary.model,
            contact=summary.contact,
        ),
    )
    shape = (samples, N)
    return RiskResult(
        grid=grid,
        unit=unit,
        s=s_run,
        regime=_regime_codes(cls.labels, cls.periods, max_period).reshape(shape),
        contact=(np.nan_to_num(gap, nan=-np.inf) >= 0.0).reshape(shape),
        status=np.asarray(status, dtype=np.int64).reshape(shape),
        gap=gap.reshape(shape),
        draws=draws,
        free=tuple(summary.free),
        regimes=regime_names(max_period),
        meta=meta,
        z=float(z),
        lyapunov=None if exponents is None else exponents.reshape(shape),
    )
