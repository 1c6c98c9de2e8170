"""A bifurcation's uncertainty from a fit: the delta method, checked by sampling.

A fit (`identify`) gives its free parameters as a Gaussian: estimates and a
covariance C (`FitSummary`). A bifurcation's location p(theta) then has, to
first order, the standard error sqrt(g^T C g), where g is p's sensitivity to
the free parameters (`bifurcation_sensitivity`): the delta method, one
matrix product. Whether first order is enough is checked by sampling: the
fit's Gaussian is drawn N times and the bifurcation located in each draw by
Newton on its augmented system (`locate_bifurcation`, all draws in one
batched program); the spread of the located values is the sampled standard
error, and their quantiles an interval that does not assume linearity.
A draw in which the bifurcation is not located is counted and reported,
never dropped silently (its share is itself a measure of how far the fit's
uncertainty reaches).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._identify.fit_file import FitSummary

__all__ = ["BifurcationUncertainty", "bifurcation_uncertainty"]

#: a branch whose free parameters differ from the fit's estimates by more than
#: this many of their standard errors is not where the fit is: the bifurcation
#: is re-located at the estimates first
OFFSET_WARN = 0.01


@dataclasses.dataclass(frozen=True)
class BifurcationUncertainty:
    """A bifurcation's location with the uncertainty a fit carries to it.

    Values are in the unit of the branch's parameter (`param`; s is
    dimensionless).

    Attributes:
        type, param: the bifurcation's type and the branch's parameter.
        value: its location at the fit's estimates (the branch's parameters
            with the fit's free ones).
        free: the fit's free parameters.
        gradient: name -> d value / d theta for each of `free` (per the
            parameter's `Params` unit; alpha in degrees).
        stderr: the delta method's standard error, sqrt(g^T C g).
        samples: (n,) the location in each draw of the fit's Gaussian, NaN
            where it was not located.
        located: (n,) bool, which draws located it.
        redrawn: draws that fell outside a parameter's range and were drawn
            again (`FitSummary.samples`).
        level: the interval's probability (0.95: the 2.5 % and 97.5 %
            quantiles).
        seed: the draws' random seed.
        offset: name -> (the branch's value, the fit's estimate) for the free
            parameters where the two differ by more than `OFFSET_WARN` of
            their standard errors: the bifurcation is then re-located at the
            fit's estimates (`sensitivity_at`), and `value`, `gradient` and
            the draws are about that point.
        branch_value: the location at the branch's own parameters.
    """

    type: str
    param: str
    value: float
    free: tuple[str, ...]
    gradient: dict[str, float]
    stderr: float
    samples: np.ndarray
    located: np.ndarray
    redrawn: int
    level: float = 0.95
    seed: int = 0
    offset: dict = dataclasses.field(default_factory=dict)
    branch_value: float = math.nan

    @property
    def n_samples(self) -> int:
        """How many draws were made."""
        return int(self.samples.size)

    @property
    def n_located(self) -> int:
        """In how many draws the bifurcation was located."""
        return int(np.count_nonzero(self.located))

    @property
    def n_failed(self) -> int:
        """In how many draws it was not (counted, never dropped silently)."""
        return self.n_samples - self.n_located

    @property
    def sampled_stderr(self) -> float:
        """The located draws' standard deviation (NaN with fewer than 2)."""
        v = self.samples[self.located]
        return float(np.std(v, ddof=1)) if v.size > 1 else math.nan

    @property
    def sampled_mean(self) -> float:
        """The located draws' mean (NaN with none)."""
        v = self.samples[self.located]
        return float(np.mean(v)) if v.size else math.nan

    @property
    def interval(self) -> tuple[float, float]:
        """The located draws' (1 - level)/2 and (1 + level)/2 quantiles."""
        v = self.samples[self.located]
        if not v.size:
            return (math.nan, math.nan)
        q = np.quantile(v, [(1 - self.level) / 2, (1 + self.level) / 2])
        return (float(q[0]), float(q[1]))

    @property
    def ratio(self) -> float:
        """sampled / delta-method standard error (1: first order suffices)."""
        return self.sampled_stderr / self.stderr if self.stderr > 0 else math.nan

    def to_dict(self) -> dict:
        """JSON-ready: `stderr` (the delta method's) and `interval` (sampled:
        `low`, `high`, `level`, `stderr`, `mean`, `samples`, `located`,
        `failed`, `redrawn`, `seed`), with `free`, `gradient`, `offset`,
        `value_at_fit` and `value_at_branch`."""
        lo, hi = self.interval
        return {
            "stderr": _finite(self.stderr),
            "free": list(self.free),
            "gradient": dict(self.gradient),
            "interval": {
                "low": _finite(lo),
                "high": _finite(hi),
                "level": self.level,
                "stderr": _finite(self.sampled_stderr),
                "mean": _finite(self.sampled_mean),
                "samples": self.n_samples,
                "located": self.n_located,
                "failed": self.n_failed,
                "redrawn": int(self.redrawn),
                "seed": int(self.seed),
            },
            "offset": {k: list(v) for k, v in self.offset.items()},
            "value_at_fit": self.value,
            "value_at_branch": self.branch_value,
        }


def _finite(x: float):
    return float(x) if math.isfinite(x) else None


def bifurcation_uncertainty(
    sens,
    fit,
    *,
    samples: int = 200,
    seed: int = 0,
    level: float = 0.95,
    progress=None,
) -> BifurcationUncertainty:
    """The standard error of a bifurcation's location from a fit's covariance.

    Args:
        sens: the bifurcation's `BifurcationSensitivity` (its sensitivities
            must include every free parameter of the fit).
        fit: the fit: an `IdentifyResult`, the JSON of `rubjax identify
            --json` (a dict or a file's path) or a `FitSummary`.
        samples: draws of the fit's Gaussian located (default 200; >= 2), in
            one batched program. 0 skips the sampling (the delta method
            alone).
        seed: their random seed (default 0).
        level: the sampled interval's probability (default 0.95).
        progress: a `rubjax._sweep.Progress` whose `note` names the steps, or
            None (silent).

    Returns:
        A `BifurcationUncertainty`.

    Raises:
        ValueError: if a free parameter of the fit has no sensitivity, or
            `samples` is 1 or negative.
    """
    summary = FitSummary.of(fit)
    samples = int(samples)
    if samples < 0 or samples == 1:
        raise ValueError(f"'samples' must be 0 (none) or >= 2, got {samples}")
    if not 0 < float(level) < 1:
        raise ValueError(f"'level' must lie in (0, 1), got {level}")
    missing = [n for n in summary.free if n not in sens.sensitivity]
    if missing:
        raise ValueError(
            f"the fit's free parameters {', '.join(missing)} have no sensitivity: "
            f"compute the sensitivities with them (have {', '.join(sens.sensitivity)})"
        )
    offset = _offset(sens.params, summary)
    branch_value = float(sens.value)
    if offset:
        # The fit says the parameters are elsewhere: the bifurcation is moved
        # there (Newton on its augmented system from the branch's point), and
        # both the delta method and the draws are taken about that point.
        from .sensitivity import sensitivity_at

        if progress is not None:
            shown = ", ".join(f"{k} {a:.6g} -> {b:.6g}" for k, (a, b) in offset.items())
            progress.note(
                f"re-locating the {sens.type} at the fit's estimates ({shown})"
            )
        at_fit = sens.params.replace(**{k: b for k, (_, b) in offset.items()})
        sens = sensitivity_at(sens, at_fit)
    gradient = {n: float(sens.sensitivity[n]) for n in summary.free}
    stderr = summary.delta_stderr(gradient)
    values = np.full(samples, np.nan)
    located = np.zeros(samples, dtype=bool)
    redrawn = 0
    if samples:
        from .sensitivity import locate_bifurcation

        draws, redrawn = summary.samples(samples, seed)
        changes = {n: np.asarray(getattr(draws, n)) for n in summary.free}
        if progress is not None:
            progress.note(
                f"locating the {sens.type} in {samples} draws of the fit's "
                "Gaussian (one batched Newton program)"
            )
        # the free fields (samples,), the rest scalars: `locate_bifurcation`
        # broadcasts them onto its batch axis
        v, _, ok = locate_bifurcation(sens, sens.params.replace(**changes))
        v, ok = np.asarray(v, dtype=float), np.asarray(ok, dtype=bool)
        located = ok & np.isfinite(v)
        values = np.where(located, v, np.nan)
    return BifurcationUncertainty(
        type=str(sens.type),
        param=str(sens.param),
        value=float(sens.value),
        free=summary.free,
        gradient=gradient,
        stderr=stderr,
        samples=values,
        located=located,
        redrawn=int(redrawn),
        level=float(level),
        seed=int(seed),
        offset=offset,
        branch_value=branch_value,
    )


def _offset(params, summary: FitSummary) -> dict[str, tuple[float, float]]:
    """name -> (branch, fit) where the branch's free parameter is more than
    `OFFSET_WARN` standard errors from the fit's estimate."""
    out = {}
    for name, est in zip(summary.free, summary.values, strict=True):
        here = float(np.asarray(getattr(params, name)))
        if abs(here - est) > OFFSET_WARN * summary.stderr[name]:
            out[name] = (here, float(est))
    return out
