"""Classification of operating points: period-k, quasi-periodic or chaotic.

Every point of a sweep is classified from its Poincaré samples (the states at
t = m T over the kept revolutions) and, when given, its largest Lyapunov
exponent (`rubjax.lyapunov`), in this order:

1. failed: a non-zero status, or non-finite samples;
2. period k: the samples repeat every k revolutions (k <= `max_period`) to
   `rtol` of the response amplitude, max |x|, |y| over the samples. The same
   1e-3 as the counting rule of docs/reproduction.md: the fixed-step solver
   keeps periodic samples within 1e-3 of a converged reference, and a
   chaotic cloud of 125 samples never repeats that closely;
3. not periodic, with an exponent: lambda T (per revolution) above `lam_tol`
   is chaotic; below -`lam_tol` the point attracts but has not repeated
   within `max_period` revolutions: "unresolved" (a longer period, or a
   transient that has not died away); within +-`lam_tol` the exponent cannot
   decide, and the 0-1 test for chaos does (K > `k_threshold` chaotic, else
   quasi-periodic);
4. not periodic, without an exponent: the 0-1 test alone.

Why `lam_tol` = 0.01 per revolution. The chaotic exponents of Table 1's rotor
are 6-80 1/s, 0.06-0.66 per revolution (docs/chaos.md: the smallest, 0.054
and 0.065, at s = 1.443); a quasi-periodic point's exponent is zero, and the
one found (s = 0.604) gives 0.004-0.007 per revolution over 125
revolutions. The lateral model's four exponents sum to -2 Cl/M (contact adds
stiffness, not damping), so at most periodic points all sit near
-Cl/(2M) = -19.3 1/s (-0.05 to -0.6 per revolution), but near a bifurcation
one of them approaches zero (-0.32 1/s, -0.001 per revolution, at s = 2.729):
such points are periodic and the repeat test, which comes first, classifies
them. The band +-0.01 per revolution thus separates the chaotic exponents
(five times above it) from the quasi-periodic one (inside it); only points
that are neither repeating nor clearly chaotic reach the 0-1 test. The
torsional model's slowest mode decays at zeta_t sqrt(Kt/J) = 3.7 1/s
(-0.009 per revolution at s = 4), inside the band: there too the repeat
test and the 0-1 test decide.

The 0-1 test (Gottwald & Melbourne, SIAM J. Appl. Dyn. Syst. 8, 2009, the
regularised form with the oscillatory term removed) drives a planar random
walk with the observable y_m; its mean-square displacement grows linearly
(K near 1) for chaos and stays bounded (K near 0) for regular motion. With
125 samples the walk is short (displacements up to n = N/10 = 12), so K is a
noisy indicator on its own; it is used only where the exponent is near zero.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .._status import Status

__all__ = [
    "CHAOTIC",
    "CLASS_NAMES",
    "FAILED",
    "PERIODIC",
    "QUASI_PERIODIC",
    "UNRESOLVED",
    "Classification",
    "classify",
    "distinct_values",
    "repeat_period",
    "zero_one_test",
]

PERIODIC, QUASI_PERIODIC, CHAOTIC, UNRESOLVED, FAILED = 0, 1, 2, 3, -1

#: class codes and their names
CLASS_NAMES = {
    PERIODIC: "periodic",
    QUASI_PERIODIC: "quasi-periodic",
    CHAOTIC: "chaotic",
    UNRESOLVED: "unresolved",
    FAILED: "failed",
}


def distinct_values(samples, rel: float = 1e-3):
    """Number of distinct values among Poincaré samples (the counting rule).

    The samples are sorted and neighbours closer than `rel` times the
    amplitude max(ptp, max |value|) are merged (chained): 1 for period 1, k
    for period k, close to the number of samples for a non-periodic response.

    Args:
        samples: (..., n) values, e.g. `res.y` of a sweep (the last axis is
            the revolutions).
        rel: merging tolerance relative to the amplitude (default 1e-3).

    Returns:
        An int for 1-D input, else an int array of shape `samples.shape[:-1]`;
        0 where any sample is non-finite.
    """
    v = np.sort(np.asarray(samples, dtype=float), axis=-1)
    finite = np.all(np.isfinite(v), axis=-1)
    vz = np.where(np.isfinite(v), v, 0.0)
    amp = np.maximum(np.ptp(vz, axis=-1), np.max(np.abs(vz), axis=-1))
    gaps = np.diff(vz, axis=-1) > rel * np.maximum(amp, 1e-300)[..., None]
    out = np.where(finite, 1 + np.sum(gaps, axis=-1), 0)
    return int(out) if out.ndim == 0 else out.astype(np.int64)


def _xy(samples) -> np.ndarray:
    """(P, n, c) from (n,), (P, n) or (P, n, n_state): x, y columns (or the one)."""
    a = np.asarray(samples, dtype=float)
    if a.ndim == 1:
        a = a[None, :, None]
    elif a.ndim == 2:
        a = a[:, :, None]
    elif a.ndim == 3:
        a = a[:, :, :2]
    else:
        raise ValueError(
            f"'samples' must be (n,), (P, n) or (P, n, n_state), got shape {a.shape}"
        )
    return a


def repeat_period(samples, *, rtol: float = 1e-3, max_period: int = 12):
    """Smallest k <= max_period with samples repeating every k revolutions, or 0.

    Args:
        samples: (n,), (P, n) or (P, n, n_state) Poincaré samples (only x and
            y are compared when the state is given).
        rtol: tolerance relative to the amplitude max |x|, |y| of each point.
        max_period: largest period looked for (needs n > 2 max_period).

    Returns:
        (P,) int array (an int for 1-D input): the period, 0 when none fits.
    """
    a = _xy(samples)
    P, n, _ = a.shape
    amp = np.max(np.abs(np.nan_to_num(a)), axis=(1, 2))
    out = np.zeros(P, dtype=np.int64)
    for k in range(max_period, 0, -1):  # descending: the smallest k wins
        if n <= 2 * k:
            continue
        err = np.max(np.abs(a[:, k:] - a[:, :-k]), axis=(1, 2))
        out = np.where(err < rtol * np.maximum(amp, 1e-300), k, out)
    out = np.where(np.all(np.isfinite(a), axis=(1, 2)), out, 0)
    return int(out[0]) if np.ndim(samples) == 1 else out


def zero_one_test(series, *, n_c: int = 100, seed: int = 0, rtol: float = 1e-6):
    """The 0-1 test for chaos: K near 1 chaotic, near 0 regular.

    Regularised form of Gottwald & Melbourne (2009): for frequencies c drawn
    uniformly from (pi/5, 4 pi/5), the walk p(n) + i q(n) = sum_j phi_j
    exp(i j c) has a mean-square displacement D_c(n) (oscillatory part
    removed) whose correlation with n, for n up to N/10, is K_c; K is the
    median over c.

    Args:
        series: (N,) or (P, N) observable, e.g. the y samples.
        n_c: number of frequencies c.
        seed: seed of the frequencies (the result is deterministic).
        rtol: a series whose spread (peak to peak) is below `rtol` times its
            largest |value| is constant to round-off, hence regular: K = 0
            (the test itself would read the round-off as a random walk).

    Returns:
        K, a float (or (P,) array); NaN for series shorter than 20 or
        non-finite ones.
    """
    phi = np.atleast_2d(np.asarray(series, dtype=float))
    P, N = phi.shape
    if N < 20:
        out = np.full(P, np.nan)
        return float(out[0]) if np.ndim(series) == 1 else out
    finite = np.all(np.isfinite(phi), axis=1)
    phi = np.where(finite[:, None], phi, 0.0)
    constant = np.ptp(phi, axis=1) <= rtol * np.max(np.abs(phi), axis=1)
    phi = phi - phi.mean(axis=1, keepdims=True)
    scale = np.maximum(np.std(phi, axis=1, keepdims=True), 1e-300)
    phi = phi / scale
    c = np.random.default_rng(seed).uniform(np.pi / 5, 4 * np.pi / 5, n_c)
    j = np.arange(1, N + 1)
    e = np.exp(1j * np.outer(c, j))  # (n_c, N)
    walk = np.cumsum(phi[:, None, :] * e[None], axis=-1)  # (P, n_c, N)
    n_cut = N // 10
    ns = np.arange(1, n_cut + 1)
    M = np.stack(
        [np.mean(np.abs(walk[..., n:] - walk[..., :-n]) ** 2, axis=-1) for n in ns],
        axis=-1,
    )  # (P, n_c, n_cut); the mean of phi is zero, so no oscillatory term
    x = ns - ns.mean()
    Mc = M - M.mean(axis=-1, keepdims=True)
    corr = np.sum(Mc * x, axis=-1) / np.maximum(
        np.sqrt(np.sum(Mc**2, axis=-1) * np.sum(x**2)), 1e-300
    )
    K = np.median(corr, axis=-1)
    K = np.where(constant, 0.0, K)
    K = np.where(finite, K, np.nan)
    return float(K[0]) if np.ndim(series) == 1 else K


@dataclasses.dataclass(frozen=True)
class Classification:
    """Classes of a set of points (NumPy arrays over the points).

    Attributes:
        labels: (P,) class codes (`PERIODIC`, `QUASI_PERIODIC`, `CHAOTIC`,
            `UNRESOLVED`, `FAILED`; names in `CLASS_NAMES`).
        periods: (P,) the period k of periodic points, 0 elsewhere.
        lyapunov_per_rev: (P,) lambda T (dimensionless: the exponent per
            forcing period), or NaN where not given.
        K: (P,) the 0-1 test's K where it was used, NaN elsewhere.
    """

    labels: np.ndarray
    periods: np.ndarray
    lyapunov_per_rev: np.ndarray
    K: np.ndarray

    @property
    def names(self) -> list[str]:
        """Class name of each point ("period-3", "chaotic", ...)."""
        return [
            f"period-{k}" if lab == PERIODIC else CLASS_NAMES[int(lab)]
            for lab, k in zip(self.labels, self.periods, strict=True)
        ]


def classify(
    samples,
    lyapunov=None,
    *,
    period=None,
    status=None,
    rtol: float = 1e-3,
    max_period: int = 12,
    lam_tol: float = 0.01,
    k_threshold: float = 0.5,
) -> Classification:
    """Classify each point as period-k, quasi-periodic, chaotic (module docstring).

    Args:
        samples: (P, n_keep, n_state) Poincaré samples (e.g. `res.samples`
            flattened over the grid), or (P, n_keep) samples of y.
        lyapunov: (P,) largest exponents, 1/s (with `period`) or per
            revolution (without); None (default) to use the samples alone.
        period: (P,) or scalar forcing period T, s, to turn 1/s into per
            revolution; None (default): `lyapunov` is per revolution already.
        status: (P,) status codes; non-zero points are `FAILED`. None
            (default): only non-finite samples fail.
        rtol: repeat tolerance relative to the amplitude (period detection);
            default 1e-3.
        max_period: longest period looked for, revolutions (default 12).
        lam_tol: |lambda T| below this is "near zero" (per revolution);
            default 0.01.
        k_threshold: the 0-1 test's K above this is chaotic (default 0.5).

    Returns:
        A `Classification`.
    """
    a = _xy(samples)
    P = a.shape[0]
    periods = repeat_period(a, rtol=rtol, max_period=max_period)
    finite = np.all(np.isfinite(a), axis=(1, 2))
    failed = ~finite
    if status is not None:
        failed |= np.broadcast_to(np.asarray(status), (P,)) != Status.OK
    lam = np.full(P, np.nan)
    if lyapunov is not None:
        lam = np.broadcast_to(np.asarray(lyapunov, dtype=float), (P,)).copy()
        if period is not None:
            lam = lam * np.broadcast_to(np.asarray(period, dtype=float), (P,))
    labels = np.full(P, QUASI_PERIODIC, dtype=np.int64)
    labels[periods > 0] = PERIODIC
    open_ = (periods == 0) & ~failed
    have = np.isfinite(lam)
    labels[open_ & have & (lam > lam_tol)] = CHAOTIC
    labels[open_ & have & (lam < -lam_tol)] = UNRESOLVED
    use_k = open_ & ~(have & (np.abs(lam) > lam_tol))
    K = np.full(P, np.nan)
    if np.any(use_k):
        # y, the paper's observable (the last compared column)
        K[use_k] = zero_one_test(a[use_k, :, -1])
        labels[use_k] = np.where(K[use_k] > k_threshold, CHAOTIC, QUASI_PERIODIC)
    labels[failed] = FAILED
    periods = np.where(labels == PERIODIC, periods, 0)
    return Classification(labels, periods, lam, K)
