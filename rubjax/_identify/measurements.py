"""Measurements: the data type and its `.npz` file format."""

from __future__ import annotations

import dataclasses

import numpy as np

from .._checks import check_int
from .._io import atomic_path, read_arrays

__all__ = [
    "KINDS",
    "Measurements",
    "load_measurements",
    "save_measurements",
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
