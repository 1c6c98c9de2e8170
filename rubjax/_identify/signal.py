"""From a recording to steady-state orbits: the signal processing, in NumPy/SciPy.

For each dwell (`process_recording`):

1. **Probe axes to (x, y).** Probe i reads p_i = x cos(a_i) + y sin(a_i); the
   2x2 system of the two probes is solved for (x, y) at every sample
   (`probe_xy`; probes at the same or opposite angles are refused by
   `Recording`).
2. **Speed from the keyphasor.** The pulses of the dwell fix its revolutions;
   the speed is the least-squares slope of pulse number against pulse time
   (Hz), and a dwell whose intervals differ from their mean by more than
   `MAX_SPEED_VARIATION` is refused (not a steady dwell).
3. **Order tracking** (`order_track`). Within each revolution the shaft angle
   is taken as linear in time between its two pulses, and x, y are resampled
   at the angles 2 pi (i + 1) / P, i = 0..P-1, after the pulse, by a cubic
   spline through the raw samples (`scipy.interpolate.CubicSpline`: its
   error, (omega h)^4 / 384 of a harmonic omega at sample interval h, is
   below 1e-4 of the signal up to a tenth of the sampling rate). No filter is
   applied: the model is compared with instantaneous values at those angles,
   so the data must be instantaneous values too, not a filtered version.
   The keyphasor marks the model's time origin: t = 0 at a pulse, so the
   fitted unbalance angle `alpha` is the unbalance's angle from the mark.
4. **Period and synchronous averaging** (`periodic_average`). The
   revolutions are grouped by their index modulo k and averaged over the
   R // k periods; the revolution-to-revolution scatter about that average
   estimates the noise: its 2x2 covariance of (x, y), divided by R // k, is
   the covariance of an averaged point, whose inverse weights (whitens) the
   dwell's residuals. The period is the smallest k <=
   `max_period` whose scatter is, within `PERIOD_SIGMAS` of its own sampling
   spread, the smallest of all k (`dwell_period`); the dwell is refused as
   not periodic when what is left after averaging is smooth in shaft angle
   (lag-one correlation above `MAX_RESIDUAL_CORRELATION`) rather than noise,
   which is what a quasi-periodic, chaotic or drifting response leaves.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from jaxtyping import Float
from scipy.interpolate import CubicSpline

from .._checks import check_int
from .recordings import Recording

__all__ = [
    "MAX_PERIOD",
    "POINTS_PER_REV",
    "Dwell",
    "dwell_period",
    "order_track",
    "periodic_average",
    "probe_xy",
    "process_recording",
]

#: default orbit points per revolution of the order tracking
POINTS_PER_REV = 32

#: default largest period looked for, revolutions (as `detect_period`)
MAX_PERIOD = 8

#: complete revolutions a dwell needs, so that its scatter is estimated from
#: at least 3 (P x 2) differences from the average
MIN_REVOLUTIONS = 4

#: the largest relative deviation of a keyphasor interval from the dwell's mean
MAX_SPEED_VARIATION = 0.01

#: a period's scatter may exceed the smallest by this many standard deviations
#: of a variance estimate, sqrt(2 / dof), before the period is rejected
PERIOD_SIGMAS = 5.0

#: lag-one correlation of the residuals after averaging above which they are
#: not noise (white noise gives about 0 at >= 2 raw samples per point)
MAX_RESIDUAL_CORRELATION = 0.5

#: a gap in a dwell's sampling longer than this many median intervals is refused
MAX_GAP = 1.5

#: scatter below this fraction of the signal's RMS is below what the order
#: tracking resolves (the spline's error, up to a tenth of the sampling rate),
#: not noise: the period and periodicity tests then hold trivially
RESOLUTION = 1e-6


@dataclasses.dataclass(frozen=True)
class Dwell:
    """One dwell's steady state, resampled to shaft angle and averaged (SI units).

    Attributes:
        segment: the dwell's number in the recording.
        speed_hz: the drive speed from the keyphasor, Hz.
        period: k, revolutions per period of the steady state.
        revolutions: the resampled revolutions, (R, P, 2), m: x, y at the
            shaft angles 2 pi (i + 1) / P after each keyphasor pulse.
        orbit: the synchronous average over the R // k periods, (k P, 2), m,
            at shaft angles 2 pi (i + 1) / P, i = 0..kP-1.
        scatter_m: revolution-to-revolution standard deviation of a point,
            (2,) (x, y), m.
        stderr_m: standard error of the average's points, (2,), m.
        covariance_m2: covariance of an averaged point's (x, y), (2, 2), m^2:
            the pooled scatter covariance / (R // k). Its off-diagonal is
            not small in general: each probe's noise enters both x and y.
        samples_per_rev: raw samples per revolution.
    """

    segment: int
    speed_hz: float
    period: int
    revolutions: Float[np.ndarray, "R P 2"]
    orbit: Float[np.ndarray, "kP 2"]
    scatter_m: Float[np.ndarray, " 2"]
    stderr_m: Float[np.ndarray, " 2"]
    covariance_m2: Float[np.ndarray, "2 2"]
    samples_per_rev: float

    @property
    def n_revolutions(self) -> int:
        """R, the complete revolutions resampled."""
        return int(self.revolutions.shape[0])

    @property
    def points_per_rev(self) -> int:
        """P, points per revolution."""
        return int(self.revolutions.shape[1])


def probe_xy(recording: Recording) -> Float[np.ndarray, "N 2"]:
    """(x, y) of every sample, m, from the two probes' readings (N, 2)."""
    a = np.deg2rad(recording.probe_angles_deg)
    axes = np.column_stack([np.cos(a), np.sin(a)])  # row i: probe i's direction
    readings = np.stack([recording.probe_a_m, recording.probe_b_m])
    return np.linalg.solve(axes, readings).T


def order_track(time_s, xy, pulses, points_per_rev: int) -> np.ndarray:
    """x, y resampled at P equally spaced shaft angles in every revolution.

    Args:
        time_s: sample times, s, (n,), increasing; xy: (x, y), m, (n, 2).
        pulses: the keyphasor pulses inside [time_s[0], time_s[-1]], s, (R + 1,).
        points_per_rev: P.

    Returns:
        (R, P, 2), m: point i of revolution j at t_j + (i + 1) / P (t_{j+1} - t_j).
    """
    frac = np.arange(1, points_per_rev + 1) / points_per_rev
    times = pulses[:-1, None] + frac[None, :] * np.diff(pulses)[:, None]
    return CubicSpline(time_s, xy, axis=0)(times)


def periodic_average(revolutions, k: int):
    """The synchronous average of the last (R // k) k revolutions with period k.

    Returns `(orbit, residuals, dof)`: the average (k, P, 2), the residuals of
    the revolutions about it (m k, P, 2) in time order, and the degrees of
    freedom of their sum of squares per axis, (m - 1) k P.
    """
    m = revolutions.shape[0] // k
    used = revolutions[revolutions.shape[0] - m * k :]
    classes = used.reshape(m, k, *used.shape[1:])
    orbit = classes.mean(axis=0)
    residuals = (classes - orbit[None]).reshape(used.shape)
    return orbit, residuals, (m - 1) * k * used.shape[1]


def _lag_one_correlation(residuals) -> float:
    """The residuals' correlation with their neighbour in shaft angle."""
    flat = residuals.reshape(-1, residuals.shape[-1])
    total = float(np.sum(flat**2))
    return float(np.sum(flat[1:] * flat[:-1]) / total) if total > 0 else 0.0


def dwell_period(revolutions, max_period: int, label: str) -> int:
    """The period k of a dwell's resampled revolutions (R, P, 2); see the module.

    Raises `ValueError` naming the dwell (`label`) when it is not periodic.
    """
    n_rev = revolutions.shape[0]
    floor = (RESOLUTION * float(np.sqrt(np.mean(revolutions**2)))) ** 2
    scatter = {}
    for k in range(1, min(max_period, n_rev // 2) + 1):
        _, residuals, dof = periodic_average(revolutions, k)
        scatter[k] = (float(np.sum(residuals**2)) / (2 * dof), 2 * dof)
    best, best_dof = min(scatter.values())

    def close_to_best(s2: float, dof: int) -> bool:
        spread = PERIOD_SIGMAS * math.sqrt(2.0 / dof + 2.0 / best_dof)
        return s2 <= best * (1.0 + spread) + floor

    k = next(k for k, (s2, dof) in scatter.items() if close_to_best(s2, dof))
    _, residuals, _ = periodic_average(revolutions, k)
    rho = _lag_one_correlation(residuals)
    if scatter[k][0] > floor and rho > MAX_RESIDUAL_CORRELATION:
        raise ValueError(
            f"{label} is not periodic: after synchronous averaging with its best "
            f"period k = {k} (of 1..{max(scatter)}), what is left is smooth in "
            f"shaft angle, not noise (lag-one correlation {rho:.2f} > "
            f"{MAX_RESIDUAL_CORRELATION:g}): a quasi-periodic, chaotic or drifting "
            "response is no steady state to fit; leave this dwell out"
        )
    return k


def _dwell_samples(recording: Recording, xy, segment: int):
    """The dwell's times, (x, y) and keyphasor pulses, checked."""
    chosen = recording.segment == segment
    t, xy = recording.time_s[chosen], xy[chosen]
    pulses = recording.keyphasor_s
    pulses = pulses[(pulses >= t[0]) & (pulses <= t[-1])]
    label = f"dwell {segment}"
    if pulses.size < 2:
        raise ValueError(
            f"{label} ({t[0]:g} s to {t[-1]:g} s) holds {pulses.size} keyphasor "
            "pulse(s): too short for one revolution (a revolution is the time "
            "between two pulses)"
        )
    if pulses.size - 1 < MIN_REVOLUTIONS:
        raise ValueError(
            f"{label} holds {pulses.size - 1} complete revolution(s): at least "
            f"{MIN_REVOLUTIONS} are needed to estimate the revolution-to-revolution "
            "scatter"
        )
    steps = np.diff(t)
    interval = float(np.median(steps))
    if steps.size and float(np.max(steps)) > MAX_GAP * interval:
        i = int(np.argmax(steps))
        raise ValueError(
            f"{label} has a gap of {steps[i]:.3g} s in 'time_s' at {t[i]:g} s "
            f"(sampling interval {interval:.3g} s): split it into two dwells"
        )
    return t, xy, pulses, interval


def _speed_hz(pulses, label: str) -> float:
    """The dwell's speed, Hz, from its pulses; refused if it is not steady."""
    intervals = np.diff(pulses)
    variation = float(np.max(np.abs(intervals / intervals.mean() - 1.0)))
    if variation > MAX_SPEED_VARIATION:
        raise ValueError(
            f"{label}: its keyphasor intervals differ from their mean by up to "
            f"{100 * variation:.3g} % (limit {100 * MAX_SPEED_VARIATION:g} %): not a "
            "steady dwell (a run-up, or missing or extra pulses)"
        )
    index = np.arange(pulses.size)
    slope = np.polyfit(index, pulses, 1)[0]  # s per revolution
    return float(1.0 / slope)


def _dwell(recording, xy, segment: int, points_per_rev: int, max_period: int):
    t, xy, pulses, interval = _dwell_samples(recording, xy, segment)
    label = f"dwell {segment}"
    speed = _speed_hz(pulses, label)
    label = f"{label} ({speed:.4g} Hz)"
    samples_per_rev = 1.0 / (speed * interval)
    if samples_per_rev < 2 * points_per_rev:
        raise ValueError(
            f"{label} has {samples_per_rev:.3g} samples per revolution; order "
            f"tracking at {points_per_rev} points per revolution needs at least "
            f"{2 * points_per_rev}: lower points_per_rev or sample faster"
        )
    revolutions = order_track(t, xy, pulses, points_per_rev)
    k = dwell_period(revolutions, max_period, label)
    orbit, residuals, dof = periodic_average(revolutions, k)
    flat = residuals.reshape(-1, 2)
    n_periods = revolutions.shape[0] // k
    covariance = flat.T @ flat / dof / n_periods
    scatter = np.sqrt(np.diag(covariance) * n_periods)
    return Dwell(
        segment=segment,
        speed_hz=speed,
        period=k,
        revolutions=revolutions,
        orbit=orbit.reshape(-1, 2),
        scatter_m=scatter,
        stderr_m=scatter / math.sqrt(n_periods),
        covariance_m2=covariance,
        samples_per_rev=samples_per_rev,
    )


def process_recording(
    recording: Recording,
    *,
    points_per_rev: int = POINTS_PER_REV,
    max_period: int = MAX_PERIOD,
) -> tuple[Dwell, ...]:
    """Every dwell of a recording, resampled to shaft angle and averaged.

    Args:
        recording: the `Recording`.
        points_per_rev: P, orbit points per revolution (default 32, >= 4).
        max_period: the largest period k looked for, revolutions (default 8).

    Returns:
        One `Dwell` per dwell, in increasing order of dwell number.

    Raises `ValueError`, naming the dwell, for a dwell with fewer than two
    keyphasor pulses or `MIN_REVOLUTIONS` revolutions, a gap in its sampling,
    too few samples per revolution (< 2 P), a speed that varies, or a
    response that is not periodic.
    """
    if not isinstance(recording, Recording):
        raise TypeError(f"expected a rubjax Recording, got {type(recording).__name__}")
    points_per_rev = check_int("points_per_rev", points_per_rev, minimum=4)
    max_period = check_int("max_period", max_period, minimum=1)
    xy = probe_xy(recording)
    return tuple(
        _dwell(recording, xy, segment, points_per_rev, max_period)
        for segment in recording.dwell_ids
    )
