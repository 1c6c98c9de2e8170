"""Measurements: the data type, its `.npz` file format, and synthetic data."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from .._attractors.shooting import ShootingError, detect_period
from .._checks import check_int, check_real
from .._io import atomic_path, read_arrays
from .._params import Params
from .._vector_field import make_model
from .residuals import (
    FIT_CONTACT,
    Problem,
    fit_steps_per_rev,
    residuals_and_jacobian,
    warm_start,
)

__all__ = [
    "KINDS",
    "Measurements",
    "load_measurements",
    "save_measurements",
    "synthesize",
]

#: the kinds of measurement, in the order of the residuals
KINDS = ("samples", "orbits", "spectra")


@dataclasses.dataclass(frozen=True)
class Measurements:
    """Steady-state measurements at several drive speeds (SI units).

    At least one of `samples`, `orbits`, `spectra` must be given; the last
    axis of each is (x, y). Arrays are converted to float and checked (shape,
    finiteness) on construction; bad input raises `ValueError`.

    Attributes:
        speeds_hz: drive speeds, Hz, shape (n_speeds,), finite and positive.
        period: k, revolutions per period of the steady state (same at all
            speeds); default 1.
        samples: Poincaré samples (n_speeds, k, 2), m, or None (default).
        orbits: orbit points (n_speeds, k * points_per_rev, 2), m, or None
            (default).
        spectra: harmonic amplitudes (n_speeds, n_harmonics, 2), m, with
            n_harmonics >= 2 (mean and 1x/k first), or None (default).
    """

    speeds_hz: np.ndarray
    period: int = 1
    samples: np.ndarray | None = None
    orbits: np.ndarray | None = None
    spectra: np.ndarray | None = None

    def __post_init__(self):
        speeds = _checked_speeds(self.speeds_hz)
        object.__setattr__(self, "speeds_hz", speeds)
        period = check_int("period", self.period, minimum=1)
        object.__setattr__(self, "period", period)
        present = [n for n in KINDS if getattr(self, n) is not None]
        if not present:
            raise ValueError(
                "measurements need at least one of 'samples', 'orbits', 'spectra'"
            )
        for name in present:
            values = _checked_kind(name, getattr(self, name), speeds.size, period)
            object.__setattr__(self, name, values)

    @property
    def kinds(self) -> tuple[str, ...]:
        """The kinds present, in the order "samples", "orbits", "spectra"."""
        return tuple(n for n in KINDS if getattr(self, n) is not None)

    @property
    def points_per_rev(self) -> int | None:
        """Orbit points per revolution (orbit length / period); None without orbits."""
        return None if self.orbits is None else self.orbits.shape[1] // self.period

    @property
    def n_harmonics(self) -> int | None:
        """Harmonic amplitudes per speed (`spectra.shape[1]`); None without spectra."""
        return None if self.spectra is None else self.spectra.shape[1]

    @property
    def size(self) -> int:
        """Total count of measured numbers over all kinds, speeds and x/y."""
        return sum(getattr(self, n).size for n in self.kinds)


def _checked_speeds(speeds_hz) -> np.ndarray:
    speeds = np.asarray(speeds_hz, dtype=float)
    if speeds.ndim != 1 or speeds.size == 0:
        raise ValueError(
            f"'speeds_hz' must be a non-empty 1-D array, got shape {speeds.shape}"
        )
    if not np.all(np.isfinite(speeds)) or np.any(speeds <= 0):
        raise ValueError("'speeds_hz' must be finite and positive")
    return speeds


def _checked_kind(name: str, values, n_speeds: int, period: int) -> np.ndarray:
    """One kind of measurement as a float array, its shape and values checked."""
    values = np.asarray(values, dtype=float)
    if values.ndim != 3 or values.shape[0] != n_speeds or values.shape[2] != 2:
        raise ValueError(
            f"{name!r} must have shape (n_speeds={n_speeds}, L, 2) "
            f"(last axis x, y in m), got {values.shape}"
        )
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{name!r} contains NaN or inf")
    length = values.shape[1]
    if name == "samples" and length != period:
        raise ValueError(
            f"'samples' must have period={period} rows per speed, got {length}"
        )
    if name == "orbits" and length % period:
        raise ValueError(
            f"'orbits' length {length} is not a multiple of period={period}"
        )
    if name == "spectra" and length < 2:
        raise ValueError("'spectra' needs at least 2 harmonics (mean and 1x/k)")
    return values


# ---------------------------------------------------------------------------
# files


def save_measurements(path, data: Measurements) -> None:
    """Write measurements to a plain `.npz` (the `--data` format), atomically.

    Args:
        path: the file to write (str or path-like), written under exactly this
            name (no suffix is added; use `.npz`); an existing file is replaced.
        data: the `Measurements`; its arrays `speeds_hz`, `period` and each
            kind present are stored under those names.
    """
    arrays = {"speeds_hz": data.speeds_hz, "period": np.int64(data.period)}
    for name in data.kinds:
        arrays[name] = getattr(data, name)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)


def load_measurements(path) -> Measurements:
    """Read measurements from an `.npz` (see docs/identification.md for the format).

    Args:
        path: the `.npz` file (str or path-like), e.g. one written by
            `save_measurements`. It must hold `speeds_hz` (Hz) and at least
            one of `samples`, `orbits`, `spectra` (m); `period` (integer
            scalar) defaults to 1 when absent.

    Returns:
        The `Measurements`.

    Raises `ValueError` (one line, naming the array) for a file that is not an
    `.npz` of plain arrays, missing arrays, wrong shapes, NaN/inf, and
    `FileNotFoundError` for a missing file.
    """
    arrays = read_arrays(path, holds="measurements")
    shown = repr(str(path))
    if "speeds_hz" not in arrays:
        raise ValueError(f"{shown} lacks the array 'speeds_hz' (drive speeds, Hz)")
    unknown = sorted(set(arrays) - {"speeds_hz", "period", *KINDS})
    if unknown:
        raise ValueError(f"{shown} has unknown arrays {unknown}")
    period = arrays.get("period", np.int64(1))
    if period.shape != () or not np.issubdtype(period.dtype, np.integer):
        raise ValueError(f"'period' must be an integer scalar, got {period!r}")
    try:
        return Measurements(
            speeds_hz=arrays["speeds_hz"],
            period=int(period),
            **{n: arrays[n] for n in KINDS if n in arrays},
        )
    except (TypeError, ValueError) as err:
        raise ValueError(f"{shown}: {err}") from None


# ---------------------------------------------------------------------------
# synthetic data


def _checked_kinds(kinds: Sequence[str]) -> tuple[str, ...]:
    for kind in kinds:
        if kind not in KINDS:
            raise ValueError(
                f"unknown measurement kind {kind!r} (valid: {', '.join(KINDS)})"
            )
    return tuple(kind for kind in KINDS if kind in kinds)


def _common_period(ends: np.ndarray, speeds_hz: np.ndarray) -> int:
    """The one period k of the warm-up tails at every speed."""
    periods = [detect_period(e) for e in ends]
    if any(k is None for k in periods) or len(set(periods)) != 1:
        raise ShootingError(
            f"periods at the speeds {speeds_hz.tolist()} Hz are {periods}: pick "
            "speeds with one common period (None: not periodic after the warm-up)"
        )
    return periods[0]


def _shapes(kinds, n_speeds: int, period: int, points_per_rev, n_harmonics):
    """kind -> shape of that measurement."""
    lengths = {
        "samples": period,
        "orbits": period * (points_per_rev or 1),
        "spectra": n_harmonics,
    }
    return {kind: (n_speeds, lengths[kind], 2) for kind in kinds}


def _with_noise(clean: dict, noise: float, seed: int) -> dict:
    """Gaussian noise of `noise` times each measurement's RMS per speed."""
    rng = np.random.default_rng(seed)
    out = {}
    for kind, values in clean.items():
        rms = np.sqrt(np.mean(values**2, axis=(1, 2), keepdims=True))
        out[kind] = values + noise * rms * rng.standard_normal(values.shape)
    return out


def _clean_features(problem: Problem, y_warm) -> dict:
    """kind -> the model's features at `problem.params0`, (n_speeds, L, 2)."""
    # Zero data and unit weights: the residuals are the features themselves.
    r, _, shots = residuals_and_jacobian(problem, np.zeros(0), y_warm)
    ok = np.asarray(shots.ok)
    if not np.all(ok):
        hz = np.asarray(problem.speeds_hz)
        raise ShootingError(f"shooting failed at speeds {hz[~ok].tolist()} Hz")
    r = np.asarray(r)
    out, offset = {}, 0
    for kind in problem.kinds:
        shape = problem.data[kind].shape
        out[kind] = r[:, offset : offset + shape[1] * 2].reshape(shape)
        offset += shape[1] * 2
    return out


def synthesize(
    params: Params,
    speeds_hz: Sequence[float],
    *,
    kinds: Sequence[str] = ("samples", "spectra"),
    noise: float = 0.01,
    seed: int = 0,
    period: int | None = None,
    points_per_rev: int = 16,
    n_harmonics: int = 6,
    model="lateral",
    contact=FIT_CONTACT,
    steps_per_period: int = 48,
    n_warmup: int = 200,
) -> Measurements:
    """Synthetic measurements of the steady state of `params`, with noise.

    Args:
        params: the "true" parameters.
        speeds_hz: drive speeds, Hz, shape (n_speeds,).
        kinds: which measurements ("samples", "orbits", "spectra"); default
            ("samples", "spectra").
        noise: relative noise: Gaussian, standard deviation `noise` times the
            RMS of that measurement at that speed, independent per number
            (default 0.01, i.e. 1 %; >= 0).
        seed: random seed of the noise (default 0).
        period: k, revolutions per period; None (default) detects it (the same
            k must hold at every speed, else `ShootingError`).
        points_per_rev: orbit points per revolution (for "orbits"; default 16).
        n_harmonics: harmonic amplitudes kept (for "spectra"; default 6).
        model, contact: the simulator generating the data: "lateral" (default)
            and `Smooth(width=5e-8)` (m), names or instances.
        steps_per_period: RK4 steps per fastest natural period (default 48), the
            step policy of the data's own simulation (the fit uses its own
            step count, so the data are not the fit's discretisation).
        n_warmup: transient revolutions before the Newton solve (default 200).

    Returns:
        The `Measurements` (m; shapes as in its docstring).

    Raises:
        ShootingError: if no common period is found or shooting fails.
    """
    check_real("noise", noise, lo=0.0, lo_inclusive=True)
    hz = np.asarray(speeds_hz, dtype=float)
    model = make_model(model, contact)  # a name or an instance -> an instance
    kinds = _checked_kinds(kinds)
    orbit_points = points_per_rev if "orbits" in kinds else None
    spectrum_harmonics = n_harmonics if "spectra" in kinds else None
    problem = Problem(
        model=model,
        params0=params,
        speeds_hz=hz,
        data={},
        weights={},
        free=(),
        transforms=(),
        kinds=kinds,
        period=1,
        steps_per_rev=fit_steps_per_rev(
            model, params, hz, steps_per_period, orbit_points
        ),
        points_per_rev=orbit_points,
        n_harmonics=spectrum_harmonics,
    )
    y_warm, ends = warm_start(problem, n_warmup)
    if period is None:
        period = _common_period(ends, hz)
    shapes = _shapes(kinds, hz.size, period, points_per_rev, n_harmonics)
    problem = dataclasses.replace(
        problem,
        data={kind: np.zeros(shape) for kind, shape in shapes.items()},
        weights={kind: np.ones((hz.size, 1, 1)) for kind in kinds},
        period=period,
    )
    clean = _clean_features(problem, y_warm)
    return Measurements(hz, period, **_with_noise(clean, noise, seed))
