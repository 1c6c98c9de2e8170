"""What the data can tell: covariance, correlation and identifiability.

The Gauss-Newton covariance of the fitted coordinates is sigma^2 (J^T J)^-1,
with J the Jacobian of the weighted residuals and sigma^2 = SSR / (m - p). It
is computed from the singular value decomposition J = U S V^T, in the
unconstrained coordinates theta (`transforms`: one unit is an e-fold of a
positive parameter, a radian of an angle), where every parameter is measured
on the same relative scale:

* a direction V_k with S_k = 0 (to rounding) is one the data do not constrain
  at all, and every parameter with a share in it has an infinite standard
  error (mu when no dwell touches the stator; beta and zeta_l together when
  only their damping Cl ~ zeta_l / sqrt(beta) is seen);
* a parameter is called identifiable when its standard error in theta is at
  most `MAX_STDERR_THETA`; otherwise a warning names it, and the partners it
  is entangled with in the direction responsible.

The covariance in the parameters' own units is D cov_theta D, with D the
derivative of the natural values in theta.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from jaxtyping import Bool, Float

from .transforms import dnatural_dtheta, natural_values

__all__ = ["MAX_STDERR_THETA", "Uncertainty", "uncertainty"]

#: the largest standard error in the unconstrained coordinate for which a
#: parameter counts as identifiable: a factor exp(0.5) = 1.65 either way on a
#: log scale (about +-50 %), 0.5 rad (29 degrees) for an angle
MAX_STDERR_THETA = 0.5

#: singular values below this fraction of the largest are taken as zero: the
#: Jacobian's own rounding (float64, shooting tolerance 1e-10) is far smaller
RANK_RTOL = 1e-9

#: a parameter takes part in a direction when its share of it is at least this
SHARE = 0.2


@dataclasses.dataclass(frozen=True)
class Uncertainty:
    """The fitted values and what the data say about them (Params units).

    Attributes:
        values: the values, (p,).
        covariance: their covariance, (p, p); inf on the diagonal of a
            parameter the data do not constrain, NaN beside it.
        stderr: standard errors, (p,) (inf where unconstrained).
        correlation: correlation matrix, (p, p) (NaN where undefined).
        sigma: sqrt(SSR / (m - p)), the residuals' scale (about 1 when the
            weights are the measurement's standard errors).
        identifiable: per parameter, its standard error in the unconstrained
            coordinate is at most `MAX_STDERR_THETA`, (p,).
        warnings: one line per poorly determined direction.
    """

    values: Float[np.ndarray, " p"]
    covariance: Float[np.ndarray, "p p"]
    stderr: Float[np.ndarray, " p"]
    correlation: Float[np.ndarray, "p p"]
    sigma: float
    identifiable: Bool[np.ndarray, " p"]
    warnings: tuple[str, ...]


def _theta_covariance(jacobian, sigma2: float):
    """cov_theta (p, p), with inf for parameters in unconstrained directions.

    Returns (cov, unbounded): the covariance and which parameters have a
    share in a direction the data do not constrain at all.
    """
    # The fit has more residuals than parameters (m > p): vt is (p, p).
    _, s, vt = np.linalg.svd(jacobian, full_matrices=False)
    null = ~(s > RANK_RTOL * s[0])
    kept = vt[~null]
    cov = (kept.T * (sigma2 / s[~null] ** 2)) @ kept
    unbounded = np.any(np.abs(vt[null]) > 1e-6, axis=0)
    cov[unbounded, :] = np.nan
    cov[:, unbounded] = np.nan
    cov[unbounded, unbounded] = np.inf
    return cov, unbounded


def _describe(name: str, kind: str, value: float, stderr: float) -> str:
    """`name` with its standard error, relative for positive parameters."""
    if not math.isfinite(stderr):
        return f"{name} (standard error unbounded)"
    if kind in ("log", "logit") and value != 0.0:
        return f"{name} (standard error {stderr:.2g}, {100 * stderr / value:.3g} %)"
    unit = " deg" if kind == "radians" else ""
    return f"{name} (standard error {stderr:.2g}{unit})"


def _warnings(names, transforms, values, stderr, stderr_theta, jacobian, sigma):
    """One line per parameter, or group, that the data leave undetermined.

    A parameter whose own Jacobian column is too small to fix it even with
    every other parameter known (sigma / |J_j| > `MAX_STDERR_THETA`) is one
    the responses hardly depend on. The others that are not identifiable are
    entangled: the right singular vector of the remaining columns that adds
    most to their variance names the partners (its shares >= `SHARE`).
    """
    norms = np.linalg.norm(jacobian, axis=0)
    with np.errstate(divide="ignore"):
        alone = np.where(norms > 0, sigma / np.where(norms > 0, norms, 1.0), np.inf)
    weak = ~(stderr_theta <= MAX_STDERR_THETA)
    dead = weak & ~(alone <= MAX_STDERR_THETA)
    lines = [
        f"{_describe(names[j], transforms[j], values[j], stderr[j])} is not "
        "identifiable from these dwells: the responses hardly depend on it"
        for j in np.flatnonzero(dead)
    ]
    live = np.flatnonzero(~dead)
    if not np.any(weak[live]):
        return tuple(lines)
    _, s, vt = np.linalg.svd(jacobian[:, live], full_matrices=False)
    with np.errstate(divide="ignore"):
        spread = np.where(s > RANK_RTOL * s[0], sigma / np.maximum(s, 1e-300), np.inf)
    seen = set()
    for i in np.flatnonzero(weak[live]):
        contribution = np.where(np.abs(vt[:, i]) > 1e-6, np.abs(vt[:, i]) * spread, 0)
        k = int(np.argmax(contribution))
        if k in seen:
            continue
        seen.add(k)
        share = np.abs(vt[k])
        members = [live[m] for m in np.argsort(-share) if share[m] >= SHARE or m == i]
        together = ", ".join(names[j] for j in members)
        described = ", ".join(
            _describe(names[j], transforms[j], values[j], stderr[j]) for j in members
        )
        fixed = _combination(names, transforms, values, members, vt[k], live)
        lines.append(
            f"{together} are not separately identifiable from these dwells: "
            f"only a combination of them is determined{fixed}; {described}"
        )
    return tuple(lines)


def _combination(names, transforms, values, members, direction, live) -> str:
    """The product that a pair of positive parameters leaves determined.

    Along the undetermined direction n, taken in log v (a logit coordinate
    moves log v by 1 - v per unit), log v_b - (n_b / n_a) log v_a stays
    fixed: to first order the data fix v_b * v_a^(-n_b / n_a).
    """
    if len(members) != 2 or any(transforms[j] not in ("log", "logit") for j in members):
        return ""
    a, b = members  # a has the larger share: the exponent is at most 1
    n = {
        j: d * (1.0 - values[j] if transforms[j] == "logit" else 1.0)
        for j, d in zip(live, direction, strict=True)
    }
    return f" (the data fix {names[b]} * {names[a]}^{-n[b] / n[a]:.2g})"


def uncertainty(names: Sequence[str], transforms: Sequence[str], point) -> Uncertainty:
    """The covariance and identifiability of the fit at `point` (a `groups.Point`).

    Args:
        names, transforms: the free parameters and their transforms, (p,).
        point: the fit's final point: theta (p,), residuals (m,) and their
            Jacobian in theta (m, p).
    """
    theta = np.asarray(point.theta, dtype=float)
    r, jacobian = point.residuals, point.jacobian
    values = natural_values(transforms, theta)
    sigma2 = float(r @ r) / max(r.size - theta.size, 1)
    cov_theta, unbounded = _theta_covariance(jacobian, sigma2)
    stderr_theta = np.sqrt(np.abs(np.diag(cov_theta)))
    slope = dnatural_dtheta(transforms, theta)
    with np.errstate(invalid="ignore"):
        cov = cov_theta * np.outer(slope, slope)
    cov[unbounded, unbounded] = np.inf
    stderr = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = cov / np.outer(stderr, stderr)
    correlation[~np.isfinite(correlation)] = np.nan
    np.fill_diagonal(correlation, 1.0)
    sigma = math.sqrt(sigma2)
    warnings = _warnings(
        names, transforms, values, stderr, stderr_theta, jacobian, sigma
    )
    return Uncertainty(
        values=values,
        covariance=cov,
        stderr=stderr,
        correlation=correlation,
        sigma=sigma,
        identifiable=stderr_theta <= MAX_STDERR_THETA,
        warnings=warnings,
    )
