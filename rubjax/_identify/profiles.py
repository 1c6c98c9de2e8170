"""Profile likelihoods: the fit re-run with one parameter held on a grid.

For parameter j the profile is the least loss over the other free parameters
with j held at each grid value v, reported as
delta_chi2(v) = 2 (L(v) - L*) / sigma^2, with L* the fit's loss and sigma^2 =
SSR / (m - p) the same scale as the covariance's. Where the quadratic
(Gauss-Newton) picture holds, delta_chi2(v) = ((v - v*) / stderr)^2, so the
profile checks the covariance; where it fails (a bound, a second minimum, a
parameter the data do not fix) the profile shows it.

Each re-fit is the fit's own Levenberg-Marquardt loop (`lm.iterate`) on the
p - 1 other coordinates, with the same residual program (`FitProblem.evaluate`
at the full theta; the held coordinate's Jacobian column is dropped), so no
shooting program is traced again. The grid is walked outwards from the
optimum on each side, each point starting from its neighbour's orbits and
from the other parameters' linear regression on the held one (the
covariance's conditional mean), which is usually within a step or two of
the re-fit.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from jaxtyping import Bool, Float

from .groups import FitProblem, Point
from .lm import FitProgress, Settings, iterate
from .transforms import dnatural_dtheta, natural_value

__all__ = ["PROFILE_SPAN", "Profile", "profiles"]

#: a profile's half-width, in standard errors of the unconstrained coordinate
PROFILE_SPAN = 2.0


@dataclasses.dataclass(frozen=True)
class Profile:
    """The profile likelihood of one free parameter.

    Attributes:
        name: the parameter.
        values: the grid, (G,), in its `Params` unit.
        delta_chi2: 2 (L(v) - L*) / sigma^2 at each value, (G,).
        quadratic: the covariance's prediction ((v - v*) / stderr)^2, (G,)
            (0 where the standard error is unbounded).
        converged: whether each re-fit met its tolerances, (G,).
    """

    name: str
    values: Float[np.ndarray, " G"]
    delta_chi2: Float[np.ndarray, " G"]
    quadratic: Float[np.ndarray, " G"]
    converged: Bool[np.ndarray, " G"]

    def to_dict(self) -> dict[str, list]:
        """The profile as JSON-ready lists."""
        return dict(
            values=self.values.tolist(),
            delta_chi2=self.delta_chi2.tolist(),
            quadratic=self.quadratic.tolist(),
            converged=self.converged.tolist(),
        )


class _Held:
    """`evaluate` on the coordinates other than j, with theta_j held fixed."""

    def __init__(self, problem: FitProblem, j: int, theta_j: float):
        self.problem, self.j, self.theta_j = problem, j, theta_j

    def full(self, theta_rest) -> np.ndarray:
        return np.insert(np.asarray(theta_rest, dtype=float), self.j, self.theta_j)

    def __call__(self, theta_rest, u_guess) -> Point:
        point = self.problem.evaluate(self.full(theta_rest), u_guess)
        return dataclasses.replace(
            point,
            theta=np.asarray(theta_rest, dtype=float),
            jacobian=np.delete(point.jacobian, self.j, axis=1),
        )


def _theta_covariance(uncertainty, problem: FitProblem, theta) -> np.ndarray:
    """The covariance in the unconstrained coordinates, (p, p)."""
    slope = dnatural_dtheta(problem.transforms, theta)
    with np.errstate(invalid="ignore", divide="ignore"):
        return uncertainty.covariance / np.outer(slope, slope)


def _grid(theta_j: float, stderr_theta: float, n: int) -> np.ndarray:
    """The held coordinate's grid: +-PROFILE_SPAN standard errors, else +-1."""
    ok = np.isfinite(stderr_theta) and 0 < stderr_theta <= 0.5
    span = PROFILE_SPAN * stderr_theta if ok else 1.0
    return theta_j + span * np.linspace(-1.0, 1.0, n)


def _refit(problem, j, theta_j, start: Point, settings, names, transforms):
    """The least loss with coordinate j at theta_j, from `start` (reduced)."""
    held = _Held(problem, j, theta_j)
    first = held(start.theta, start.states)
    if not np.all(first.ok) or start.theta.size == 0:
        return first, bool(np.all(first.ok))
    rest_names = [n for i, n in enumerate(names) if i != j]
    rest_kinds = [k for i, k in enumerate(transforms) if i != j]
    progress = FitProgress(rest_names, rest_kinds, None, False, time.perf_counter())
    it = iterate(held, problem.speeds_hz, first, settings, progress)
    return it.final, it.done


def _one_profile(
    problem, fit: Point, uncertainty, j, n, settings, log, tick
) -> Profile:
    names, transforms = problem.free, problem.transforms
    cov = _theta_covariance(uncertainty, problem, fit.theta)
    stderr_theta = float(np.sqrt(cov[j, j])) if np.isfinite(cov[j, j]) else np.inf
    grid = _grid(float(fit.theta[j]), stderr_theta, n)
    rest = [i for i in range(fit.theta.size) if i != j]
    regression = cov[rest, j] / cov[j, j] if np.isfinite(stderr_theta) else 0.0
    regression = np.where(np.isfinite(regression), regression, 0.0)
    losses, done = np.full(n, np.nan), np.zeros(n, bool)
    centre = np.argmin(np.abs(grid - fit.theta[j]))
    for side in (range(centre, -1, -1), range(centre + 1, n)):
        start = dataclasses.replace(fit, theta=fit.theta[rest])
        for g in side:
            offset = grid[g] - fit.theta[j]
            guess = fit.theta[rest] + regression * offset
            start = dataclasses.replace(start, theta=guess)
            point, ok = _refit(problem, j, grid[g], start, settings, names, transforms)
            losses[g], done[g] = point.loss, ok
            start = point
            tick()
    values = np.array([natural_value(transforms[j], t) for t in grid])
    sigma2 = max(uncertainty.sigma**2, np.finfo(float).tiny)
    delta = 2.0 * (losses - fit.loss) / sigma2
    stderr = uncertainty.stderr[j]
    quadratic = (
        ((values - uncertainty.values[j]) / stderr) ** 2
        if np.isfinite(stderr) and stderr > 0
        else np.zeros(n)
    )
    log(
        f"profile {names[j]}: "
        + " ".join(f"{v:.6g}:{d:.3g}" for v, d in zip(values, delta, strict=True))
        + " (value:delta_chi2)"
    )
    return Profile(names[j], values, delta, quadratic, done)


def profiles(
    problem: FitProblem,
    fit: Point,
    uncertainty,
    n_points: int,
    settings: Settings,
    log=lambda message: None,
    progress: bool = False,
) -> dict[str, Profile]:
    """The profile likelihood of every free parameter on `n_points` values.

    Args:
        problem: the fit's `FitProblem`; fit: its final `Point` (with the
            orbits that warm-start the re-fits); uncertainty: its
            `Uncertainty` (the grid's width and the quadratic prediction).
        n_points: grid values per parameter (>= 2; an odd count includes
            the optimum itself).
        settings: the re-fits' limits and tolerances.
        log: where one line per profile goes, after them all.
        progress: show the re-fits done, the time and the time left on
            stderr (the sweeps' `Progress` line).
    """
    from .._sweep import Progress

    total = n_points * len(problem.free)
    shown = Progress(total, label="identify: profiles", enabled=progress, unit="fits")
    shown.total_work = total
    count = [0]

    def tick() -> None:
        count[0] += 1
        shown.update(count[0], count[0], final=count[0] == total)

    lines: list[str] = []  # held back: the progress line is rewritten in place
    out = {
        name: _one_profile(
            problem, fit, uncertainty, j, n_points, settings, lines.append, tick
        )
        for j, name in enumerate(problem.free)
    }
    for line in lines:
        log(line)
    return out
