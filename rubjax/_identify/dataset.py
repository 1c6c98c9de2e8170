"""From data to the fit's residual function: `Measurements` or a recording's dwells.

`fit_problem` builds the `FitProblem` of either kind of data:

* `Measurements` (Poincaré samples, orbits, spectra at known speeds; one
  period for all): one group, each measurement weighted by 1 / its RMS per
  speed, so that the covariance's sigma is the relative noise;
* a recording's `Dwell`s (`signal.process_recording`): the synchronous
  averages as orbits, one group per period, each dwell's residuals weighted
  by the inverse standard error of its average (from the
  revolution-to-revolution scatter: its 2x2 covariance whitens each
  point's (x, y)), so that sigma is about 1 when the scatter explains the
  misfit.

It also reads back, from a fit's residuals, the model's orbits of a
recording's dwells (`model_orbits`), the unbalance phase that best matches
the data's once-per-revolution component (`phase_shift_deg`: the start of
`alpha`), and whether any dwell reaches the clearance (`contact_note`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .._params import Params
from .groups import FitProblem, Point
from .measurements import Measurements
from .recordings import Recording
from .residuals import build_problem, unweigh
from .signal import Dwell, process_recording

__all__ = [
    "as_data",
    "contact_note",
    "fit_problem",
    "model_orbits",
    "phase_shift_deg",
]


def as_data(data, *, points_per_rev: int, max_period: int):
    """`Measurements`, or a recording's dwells (a `Recording` is processed here).

    Raises `TypeError` for anything else and `ValueError` for a recording
    that `process_recording` refuses.
    """
    if isinstance(data, Measurements):
        return data
    if isinstance(data, Recording):
        return process_recording(
            data, points_per_rev=points_per_rev, max_period=max_period
        )
    if isinstance(data, Sequence) and data and all(isinstance(d, Dwell) for d in data):
        return tuple(data)
    raise TypeError(
        "'data' must be rubjax Measurements, a Recording or its processed dwells, "
        f"got {type(data).__name__}"
    )


def fit_problem(
    data, params0: Params, free, *, model, contact, steps_per_period: int
) -> FitProblem:
    """The `FitProblem` of `data` (`Measurements` or dwells); see the module."""
    settings = dict(model=model, contact=contact, steps_per_period=steps_per_period)
    if isinstance(data, Measurements):
        group = build_problem(data, params0, free, **settings)
        return FitProblem((group,), (np.arange(data.speeds_hz.size),))
    periods = np.array([d.period for d in data])
    groups, dwells = [], []
    for k in np.unique(periods):
        chosen = np.flatnonzero(periods == k)
        members = [data[i] for i in chosen]
        measured = Measurements(
            speeds_hz=[d.speed_hz for d in members],
            period=int(k),
            orbits=np.stack([d.orbit for d in members]),
        )
        weights = {"orbits": np.stack([whitening(d.covariance_m2) for d in members])}
        groups.append(
            build_problem(measured, params0, free, weights=weights, **settings)
        )
        dwells.append(chosen)
    return FitProblem(tuple(groups), tuple(dwells))


def whitening(covariance) -> np.ndarray:
    """W with W^T W = covariance^-1, (2, 2): the inverse of its Cholesky factor."""
    return np.linalg.inv(np.linalg.cholesky(covariance))


def model_orbits(problem: FitProblem, point: Point) -> list[np.ndarray]:
    """The model's orbits at `point`, one (k P, 2) per dwell, in data order, m.

    Each is the data plus the dwell's residual unweighted (the residuals are
    W (model - data) per point), aligned with the data as the fit compares
    them.
    """
    residuals = problem.lane_rows(point.residuals)
    out: dict[int, np.ndarray] = {}
    lane = 0
    for group, dwells in zip(problem.groups, problem.dwells, strict=True):
        data, weights = group.data["orbits"], group.weights["orbits"]
        for i, dwell in enumerate(dwells):
            r = residuals[lane].reshape(data.shape[1:])
            out[int(dwell)] = np.asarray(data[i]) + unweigh(r, np.asarray(weights[i]))
            lane += 1
    return [out[i] for i in sorted(out)]


def phase_shift_deg(problem: FitProblem, point: Point) -> float:
    """The change of `alpha`, degrees, that best aligns the model's 1x with the data's.

    A change of the unbalance angle by a shifts the steady state in time by
    a / Omega (the equations depend on t and alpha only through Omega t -
    alpha), so it multiplies the once-per-revolution Fourier coefficient of
    x and of y by exp(-i a). The shift is the phase of the sum over dwells
    of (W model) . conj(W data), with W each dwell's whitening matrix.
    """
    total = 0.0 + 0.0j
    lane = 0
    modelled = model_orbits(problem, point)
    order = problem.lane_dwells
    for group in problem.groups:
        data, weights = group.data["orbits"], group.weights["orbits"]
        for i in range(data.shape[0]):
            k = group.period
            w = np.asarray(weights[i])
            measured = w @ np.fft.fft(np.asarray(data[i]), axis=0)[k]
            model = w @ np.fft.fft(modelled[order[lane]], axis=0)[k]
            total += np.sum(model * np.conj(measured))
            lane += 1
    return math.degrees(float(np.angle(total)))


def contact_note(dwells: Sequence[Dwell], params: Params, free) -> str | None:
    """A note when no dwell's averaged orbit reaches the clearance R0.

    Friction (mu) and the stator's stiffness (beta, beyond zeta_l's damping)
    act only in contact, so then the data cannot tell them.
    """
    if not {"mu", "beta"} & set(free):
        return None
    delta, r0 = float(params.delta), float(params.R0)
    reach = max(
        float(np.max(np.hypot(d.orbit[:, 0], d.orbit[:, 1] - delta))) for d in dwells
    )
    if reach >= r0:
        return None
    return (
        f"no dwell's averaged orbit reaches the clearance (largest r = {reach:.6g} m "
        f"< R0 = {r0:g} m): friction mu and the stator's stiffness act only in "
        "contact"
    )
