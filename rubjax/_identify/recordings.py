"""Recordings of a test rig: the data type, its checks, and its files (npz, CSV).

What a rig records (docs/files.md, "Recordings"): two proximity probes, each
reading the displacement of the disk centre along its own axis, sampled at a
fixed rate that has nothing to do with the shaft speed; a keyphasor, one pulse
each time the drive angle Omega t passes a mark at an unknown angle; and which
dwell (steady speed) each sample belongs to. Everything is checked on
construction, in NumPy, so a bad recording raises `ValueError` naming the
field before anything is traced.

Files:

* `.npz`: the arrays `time_s`, `probe_a_m`, `probe_b_m`, `probe_angles_deg`,
  `keyphasor_s` and, optionally, `segment`;
* `.csv`: named columns `time_s`, `probe_a_m`, `probe_b_m`, `keyphasor`
  (the keyphasor's signal, any unit: a pulse is each rising crossing of the
  midpoint of its range, timed by linear interpolation between samples) and,
  optionally, `segment`; the probe angles on a first line
  `# probe_angles_deg: A, B`.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
from jaxtyping import Float, Int

from .._io import atomic_path, read_arrays

__all__ = [
    "MIN_PROBE_SEPARATION_DEG",
    "Recording",
    "keyphasor_pulses",
    "load_recording",
    "save_recording",
]

#: the smallest angle between the probe axes (mod 180 degrees): solving for
#: (x, y) divides by sin(angle), so closer probes amplify their noise by more
#: than 1 / sin(10 deg) = 5.8 (and equal or opposite ones see one axis only)
MIN_PROBE_SEPARATION_DEG = 10.0

#: the arrays of a recording file; the last is optional
FIELDS = (
    "time_s",
    "probe_a_m",
    "probe_b_m",
    "probe_angles_deg",
    "keyphasor_s",
    "segment",
)

#: the first line of a CSV recording, before its header
_ANGLES_TAG = "# probe_angles_deg:"
#: the header row of a CSV recording as `save_recording` writes it
_CSV_COLUMNS = ("time_s", "probe_a_m", "probe_b_m", "keyphasor", "segment")


@dataclasses.dataclass(frozen=True)
class Recording:
    """Two probes and a keyphasor, sampled over one or more dwells (SI units).

    Attributes:
        time_s: sample times, s, (N,), strictly increasing (one clock for the
            whole recording).
        probe_a_m, probe_b_m: each probe's reading, m, (N,): the displacement
            of the disk centre along the probe's axis from its position at
            rest (the probe's gap at rest subtracted).
        probe_angles_deg: each probe's measuring direction, degrees from the
            model's x axis, counter-clockwise towards y, (2,); at least
            `MIN_PROBE_SEPARATION_DEG` apart (mod 180).
        keyphasor_s: the keyphasor's pulse times, s, (K,), increasing: one
            each time the drive angle Omega t passes the mark's angle.
        segment: the dwell of each sample, (N,) int; None (default) is one
            dwell. Dwells are taken in increasing order of their number.
    """

    time_s: Float[np.ndarray, " N"]
    probe_a_m: Float[np.ndarray, " N"]
    probe_b_m: Float[np.ndarray, " N"]
    probe_angles_deg: Float[np.ndarray, " 2"]
    keyphasor_s: Float[np.ndarray, " K"]
    segment: Int[np.ndarray, " N"] | None = None

    def __post_init__(self):
        checked = _checked_arrays(
            {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        )
        for name, value in checked.items():
            object.__setattr__(self, name, value)

    @property
    def dwell_ids(self) -> tuple[int, ...]:
        """The dwell numbers, increasing."""
        return tuple(int(d) for d in np.unique(self.segment))

    @property
    def size(self) -> int:
        """The number of samples N."""
        return int(self.time_s.size)


def _vector(name: str, value, n: int | None = None) -> np.ndarray:
    """A finite 1-D float array (of length n, if given), else `ValueError`."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name!r} must be an array of numbers") from None
    if arr.ndim != 1:
        raise ValueError(f"{name!r} must be 1-D, got shape {arr.shape}")
    if n is not None and arr.size != n:
        raise ValueError(
            f"{name!r} has {arr.size} values but 'time_s' has {n}: every "
            "per-sample array must have one value per sample"
        )
    bad = ~np.isfinite(arr)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(f"{name!r} contains NaN or inf (first at index {i})")
    return arr


def _checked_segment(segment, n: int) -> np.ndarray:
    if segment is None:
        return np.zeros(n, dtype=np.int64)
    values = _vector("segment", segment, n)
    if np.any(values != np.round(values)):
        raise ValueError("'segment' must hold integers (the dwell of each sample)")
    return values.astype(np.int64)


def _checked_angles(angles) -> np.ndarray:
    angles = _vector("probe_angles_deg", angles)
    if angles.size != 2:
        raise ValueError(
            f"'probe_angles_deg' must hold 2 angles (probe a, probe b), got "
            f"{angles.size}"
        )
    between = math.radians(angles[1] - angles[0])
    separation = abs(math.degrees(math.asin(math.sin(between))))
    if separation < MIN_PROBE_SEPARATION_DEG:
        raise ValueError(
            f"'probe_angles_deg' {angles[0]:g} and {angles[1]:g} are "
            f"{separation:.3g} deg apart (mod 180): the probes must be at least "
            f"{MIN_PROBE_SEPARATION_DEG:g} deg apart, not at the same or opposite "
            "angles, to give both x and y"
        )
    return angles


def _checked_arrays(fields: dict) -> dict:
    """The recording's arrays as float/int arrays, checked (see `Recording`)."""
    time = _vector("time_s", fields["time_s"])
    n = time.size
    if n < 2:
        raise ValueError(f"'time_s' must hold at least 2 samples, got {n}")
    steps = np.diff(time)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0))
        raise ValueError(
            f"'time_s' must increase strictly (one clock for the whole "
            f"recording); sample {i + 1} is at {time[i + 1]:g} s after "
            f"{time[i]:g} s"
        )
    pulses = _vector("keyphasor_s", fields["keyphasor_s"])
    if pulses.size == 0:
        raise ValueError(
            "'keyphasor_s' holds no pulses: the shaft angle and speed come from "
            "the keyphasor (one pulse per revolution)"
        )
    if np.any(np.diff(pulses) <= 0):
        raise ValueError("'keyphasor_s' must increase strictly (one pulse per rev)")
    return dict(
        time_s=time,
        probe_a_m=_vector("probe_a_m", fields["probe_a_m"], n),
        probe_b_m=_vector("probe_b_m", fields["probe_b_m"], n),
        probe_angles_deg=_checked_angles(fields["probe_angles_deg"]),
        keyphasor_s=pulses,
        segment=_checked_segment(fields.get("segment"), n),
    )


# ---------------------------------------------------------------------------
# the keyphasor's signal (CSV files)


def keyphasor_pulses(time_s, signal) -> np.ndarray:
    """Pulse times of a sampled keyphasor signal: its rising midpoint crossings.

    Args:
        time_s: sample times, s, (N,), increasing.
        signal: the keyphasor's signal at those times, any unit, (N,).

    Returns:
        The times, s, (K,), at which the signal rises through the midpoint of
        its range, each by linear interpolation between the two samples that
        bracket it (exact for an edge that is linear across them).
    """
    t = np.asarray(time_s, dtype=float)
    v = np.asarray(signal, dtype=float)
    lo, hi = float(np.min(v)), float(np.max(v))
    if not hi > lo:
        return np.zeros(0)
    level = 0.5 * (lo + hi)
    i = np.flatnonzero((v[:-1] < level) & (v[1:] >= level))
    frac = (level - v[i]) / (v[i + 1] - v[i])
    return t[i] + frac * (t[i + 1] - t[i])


def _keyphasor_signal(time_s, pulses, rise_s: float) -> np.ndarray:
    """A 0/1 pulse train whose rising midpoint crossings are at `pulses`.

    Each pulse rises linearly over `rise_s` centred on its time and stays high
    for a quarter of the interval to the next pulse (the last: of the one
    before), so `keyphasor_pulses` recovers the times exactly whenever
    `rise_s` spans at least two sample intervals.
    """
    t = np.asarray(time_s, dtype=float)
    out = np.zeros_like(t)
    gaps = np.diff(pulses)
    widths = 0.25 * np.append(gaps, gaps[-1] if gaps.size else 1.0)
    for tp, width in zip(pulses, widths, strict=True):
        up = np.clip((t - tp) / rise_s + 0.5, 0.0, 1.0)
        down = np.clip((tp + width - t) / rise_s + 0.5, 0.0, 1.0)
        out = np.maximum(out, np.minimum(up, down))
    return out


# ---------------------------------------------------------------------------
# files


def save_recording(path, recording: Recording) -> None:
    """Write a recording as `.npz` or `.csv` (by the suffix), atomically.

    The CSV form holds the keyphasor as a pulse signal whose rising edges
    (linear over 4 sample intervals) cross their midpoint at the pulse times.
    """
    path = Path(path)
    if path.suffix == ".npz":
        arrays = {name: getattr(recording, name) for name in FIELDS}
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, **arrays)
        return
    if path.suffix != ".csv":
        raise ValueError(f"a recording is written as .npz or .csv, got {str(path)!r}")
    t = recording.time_s
    rise = 4.0 * float(np.median(np.diff(t)))
    columns = np.column_stack(
        [
            t,
            recording.probe_a_m,
            recording.probe_b_m,
            _keyphasor_signal(t, recording.keyphasor_s, rise),
            recording.segment,
        ]
    )
    a, b = (float(v) for v in recording.probe_angles_deg)
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        # the column names as a plain header row (no "# "), which is what
        # pandas.read_csv(path, comment="#") and a spreadsheet take as names
        f.write(f"{_ANGLES_TAG} {a!r}, {b!r}\n{','.join(_CSV_COLUMNS)}\n")
        np.savetxt(
            f, columns, delimiter=",", fmt=["%.17g", "%.17g", "%.17g", "%.6g", "%d"]
        )


def load_recording(path) -> Recording:
    """Read a recording from `.npz` or `.csv` (see the module docstring).

    Raises `ValueError` (one line, naming the field or column) for a file of
    the wrong kind, missing or unknown fields, and any recording that
    `Recording` refuses; `FileNotFoundError` for a missing file.
    """
    path = Path(path)
    shown = repr(str(path))
    if path.suffix == ".csv":
        fields = _read_csv(path)
    else:
        fields = read_arrays(path, holds="recordings")
        missing = [n for n in FIELDS[:-1] if n not in fields]
        if missing:
            raise ValueError(f"{shown} lacks the array(s) {missing} of a recording")
        unknown = sorted(set(fields) - set(FIELDS))
        if unknown:
            raise ValueError(f"{shown} has unknown arrays {unknown}")
    try:
        return Recording(**fields)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{shown}: {err}") from None


def _read_csv(path: Path) -> dict:
    """The fields of a CSV recording (its keyphasor signal turned into pulses)."""
    shown = repr(str(path))
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {shown}")
    with open(path) as f:
        first, header = f.readline().strip(), f.readline().lstrip("# ").strip()
    if not first.startswith(_ANGLES_TAG):
        raise ValueError(
            f"{shown}: the first line must be '{_ANGLES_TAG} A, B' (the probes' "
            "measuring directions, degrees from x towards y)"
        )
    angles = [float(v) for v in first[len(_ANGLES_TAG) :].split(",") if v.strip()]
    names = [n.strip() for n in header.split(",")]
    required = ("time_s", "probe_a_m", "probe_b_m", "keyphasor")
    missing = [n for n in required if n not in names]
    if missing:
        raise ValueError(f"{shown} lacks the column(s) {missing} (header: {names})")
    try:
        # skiprows counts the angle line and the header, "# "-prefixed or not
        table = np.loadtxt(path, delimiter=",", comments="#", skiprows=2, ndmin=2)
    except ValueError as err:
        raise ValueError(f"{shown} is not a table of numbers ({err})") from None
    if table.shape[1] != len(names):
        raise ValueError(
            f"{shown} has {table.shape[1]} columns but its header names {len(names)}"
        )
    column = {n: table[:, i] for i, n in enumerate(names)}
    fields = {n: column[n] for n in required[:-1]}
    fields["probe_angles_deg"] = np.asarray(angles)
    fields["keyphasor_s"] = keyphasor_pulses(column["time_s"], column["keyphasor"])
    fields["segment"] = column.get("segment")
    return fields
