"""Spectra of the steady response and the waterfall (cascade) of a speed sweep.

For every speed of a sweep, the model is run from rest as in `simulate`
(`n_rev` revolutions, the last `n_keep` kept) and the dense orbit x(t), y(t)
is recorded at every fixed step over the kept revolutions: a fixed number of
points per revolution for each speed (the step count of the fixed-step
policy, at least 48 per contact period, so the sampling rate is at least
24 Omega2 / pi, about 15 kHz, and nothing physical aliases). Each record is
`n_keep` whole revolutions long, so the orders k Omega / n_keep fall on FFT
bins; it has its mean removed, a Hann window applied, is zero-padded
`pad`-fold, and its single-sided amplitude spectrum (metres: a sinusoid
a cos(2 pi f t) gives a peak of height a at f) is put on a common frequency
grid by taking the largest amplitude in each grid cell (so peaks keep their
height) and interpolating where the FFT bins are coarser than the grid.

The runs are on the lane engine (`rubjax._lanes`), in two passes with the
same fixed-step arithmetic as one run: the transient (a plain fixed-step
sweep), then the kept revolutions from where it ended, recording x and y at
every step (`rubjax._recorder.Dense`). The speeds are sorted by their step
counts and run in chunks of `lanes` points, which bounds the memory the
recorded orbits take.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from typing import Any, ClassVar, NamedTuple

import jax
import numpy as np

from .. import _io
from .._checks import check_int, check_real
from .._methods import FixedStep, run_method
from .._recorder.dense import Dense
from .._results import SavedInFolder, check_shapes, load_result
from .._status import Status
from .._step_policy import DEFAULT_STEPS_PER_PERIOD, fixed_step_counts
from .._vector_field import AbstractModel, make_model, point_coefficients

__all__ = ["WaterfallResult", "amplitude_spectrum", "waterfall"]


def amplitude_spectrum(signal, dt: float, *, pad: int = 4):
    """Single-sided amplitude spectrum of a uniformly sampled signal (Hann window).

    Args:
        signal: (n,) samples.
        dt: sampling interval, s.
        pad: zero-padding factor (finer bins, no new resolution).

    Returns:
        `(frequencies_hz, amplitude)`: a component a cos(2 pi f t + p) at a
        bin frequency f gives amplitude a there (in the signal's units); the
        0 Hz entry is |mean|.
    """
    x = np.asarray(signal, dtype=float)
    n = x.size
    mean = float(np.mean(x))
    w = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n) / n)  # periodic Hann
    X = np.fft.rfft((x - mean) * w, n=pad * n)
    amp = 2.0 * np.abs(X) / np.sum(w)
    amp[0] = abs(mean)
    return np.fft.rfftfreq(pad * n, dt), amp


def _onto_grid(f, a, grid):
    """Amplitudes `a` at frequencies `f` onto a uniform `grid` (peak-preserving)."""
    df = grid[1] - grid[0]
    out = np.interp(grid, f, a, right=np.nan)
    idx = np.rint((f - grid[0]) / df).astype(np.int64)
    keep = (idx >= 0) & (idx < grid.size)
    cell = np.full(grid.size, -np.inf)
    np.maximum.at(cell, idx[keep], a[keep])
    has = np.isfinite(cell)
    out[has] = cell[has]
    return out


def _orbits(model, coeffs, n_steps, n_rev: int, n_keep: int):
    """x, y at every step of the kept revolutions of each point, and a status.

    Returns `(status (P,), {point: (n_keep * n_steps[point], 2)})`.
    """
    method = FixedStep()
    status = np.full(len(n_steps), Status.OK, np.int32)
    y = np.zeros((len(n_steps), model.n_state))
    if n_rev > n_keep:
        first = run_method(
            model,
            method,
            coeffs,
            n_steps=n_steps,
            n_rev=n_rev - n_keep,
            n_keep=1,
            recorders=(),
        )
        status, y = first["status"], first["final"]
    ok = status == Status.OK
    kept = run_method(
        model,
        method,
        coeffs,
        n_steps=n_steps,
        n_rev=n_keep,
        n_keep=n_keep,
        recorders=(Dense(components=(0, 1)),),
        y0=np.where(ok[:, None], y, np.nan),
        dense_points=range(len(n_steps)),
        n_sub=n_steps,
    )
    status = np.where(ok, kept["status"], status)
    return status, kept["dense"]


@dataclasses.dataclass(frozen=True)
class WaterfallResult(SavedInFolder):
    """Amplitude spectra of x and y over a speed sweep (NumPy arrays, SI units).

    Attributes:
        speeds_s: (N,) speed ratios (dimensionless).
        rotation_hz: (N,) drive speed Omega / 2 pi at each, Hz.
        frequencies_hz: (F,) the common frequency grid, Hz.
        amplitude_x, amplitude_y: (N, F) single-sided amplitudes, m (NaN above
            a point's Nyquist frequency, and at failed points).
        status: (N,) `Status` codes.
        natural_hz: the natural frequencies marked on the plot, Hz:
            "in_contact" Omega2 / 2 pi = sqrt(K2/M) / 2 pi and "out_of_contact"
            sqrt(K1/M) / 2 pi.
        meta: parameters, model, protocol (JSON-ready).
    """

    speeds_s: np.ndarray
    rotation_hz: np.ndarray
    frequencies_hz: np.ndarray
    amplitude_x: np.ndarray
    amplitude_y: np.ndarray
    status: np.ndarray
    natural_hz: dict
    meta: dict

    kind: ClassVar[str] = "waterfall"

    def file_meta(self) -> dict:
        """The file's metadata: the run's, and the natural frequencies."""
        return {**self.meta, "natural_hz": self.natural_hz}

    def file_arrays(self) -> dict[str, np.ndarray]:
        """The arrays the file stores, by name."""
        return {k: getattr(self, k) for k in _FILE_ARRAYS}

    @classmethod
    def load(cls, path) -> WaterfallResult:
        """Read a file written by `save` (never unpickles).

        Args:
            path: the `.npz` file (e.g. `<folder>/waterfall.npz`).
        """
        arrays, meta = load_result(path, _FILE_ARRAYS)
        N, F = arrays["speeds_s"].size, arrays["frequencies_hz"].size
        shape = (N, F)
        check_shapes(
            str(path), arrays, dict.fromkeys(("amplitude_x", "amplitude_y"), shape)
        )
        return cls(
            **{k: arrays[k] for k in _FILE_ARRAYS},
            natural_hz=dict(meta.get("natural_hz", {})),
            meta=meta,
        )


#: the arrays of a waterfall file, in the order written
_FILE_ARRAYS = (
    "speeds_s",
    "rotation_hz",
    "frequencies_hz",
    "amplitude_x",
    "amplitude_y",
    "status",
)


def waterfall(
    params=None,
    speeds_s=None,
    *,
    model="torsional",
    contact="switched",
    equations: str = "printed",
    n_rev: int = 500,
    n_keep: int = 125,
    f_max_hz: float | None = None,
    n_freq: int = 1024,
    pad: int = 4,
    steps_per_period: int = DEFAULT_STEPS_PER_PERIOD,
    lanes: int = 32,
    progress: bool = False,
) -> WaterfallResult:
    """Spectra of x and y at every speed of a sweep (the waterfall's data).

    Args:
        params: parameters; None (default) is `Params()` (Table 1).
        speeds_s: (N,) speed ratios (dimensionless, >= 0); required (the
            default None raises `ValueError`).
        model, contact, equations: as in `simulate`; defaults "torsional",
            "switched", "printed".
        n_rev, n_keep: the protocol of each run (from rest); the spectra are
            taken over the kept revolutions (defaults 500 and 125;
            4 <= n_keep <= n_rev).
        f_max_hz: top of the frequency grid, Hz; None (default) is 2.5 x the
            larger of the fastest drive speed and Omega2 / 2 pi.
        n_freq: points of the frequency grid, 0 .. f_max_hz (default 1024).
        pad: zero-padding factor of each FFT (default 4).
        steps_per_period: the fixed-step policy: RK4 steps per fastest
            natural period (default 48).
        lanes: points per chunk, run side by side (default 32); the recorded
            orbits of a chunk are held at once.
        progress: print one line per chunk to stderr (default False).

    Returns:
        A `WaterfallResult`.
    """
    from .._params import Params

    mdl = make_model(model, contact, equations)
    params = Params() if params is None else params
    s, n_rev, n_keep, n_freq, lanes = _checked(speeds_s, n_rev, n_keep, n_freq, lanes)
    n_steps = np.broadcast_to(
        fixed_step_counts(mdl, params, s, steps_per_period), s.shape
    ).astype(np.int64)
    coeffs = point_coefficients(mdl, params, s)
    T = np.asarray(params.period(s), dtype=float)
    rot_hz = 1.0 / T
    nat = {
        "in_contact": float(np.sqrt(params.K2 / params.M) / (2 * np.pi)),
        "out_of_contact": float(np.sqrt(params.K1 / params.M) / (2 * np.pi)),
    }
    if f_max_hz is None:
        f_max_hz = 2.5 * max(float(np.max(rot_hz)), nat["in_contact"])
    f_max_hz = float(check_real("f_max_hz", f_max_hz, lo=0.0))
    grid = np.linspace(0.0, f_max_hz, n_freq)
    runs = _Runs(mdl, coeffs, n_steps, T, n_rev, n_keep)
    amp_x, amp_y, status = _spectra(runs, grid, pad, lanes, progress)
    meta = _io.metadata(
        params,
        model=mdl,
        method=FixedStep(steps_per_period=steps_per_period),
        protocol=dict(
            n_rev=n_rev,
            n_keep=n_keep,
            start="rest",
            record="every fixed step of the kept revolutions",
            window="hann",
            pad=pad,
            spectrum="single-sided amplitude, m; grid cell maximum",
        ),
        units={"frequencies_hz": "Hz", "amplitude": "m", "speeds_s": "-", "t": "s"},
    )
    return WaterfallResult(s, rot_hz, grid, amp_x, amp_y, status, nat, meta)


def _checked(speeds_s, n_rev, n_keep, n_freq, lanes):
    """Check `waterfall`'s inputs; returns the speeds (N,) and the counts as ints."""
    if speeds_s is None:
        raise ValueError("'speeds_s' is required, e.g. np.linspace(0.5, 4, 100)")
    s = np.atleast_1d(np.asarray(check_real("speeds_s", speeds_s, lo=0.0), float))
    n_rev = check_int("n_rev", n_rev, minimum=1)
    n_keep = check_int("n_keep", n_keep, minimum=4, maximum=n_rev)
    n_freq = check_int("n_freq", n_freq, minimum=2)
    lanes = min(check_int("lanes", lanes, minimum=1), s.size)
    return s, n_rev, n_keep, n_freq, lanes


class _Runs(NamedTuple):
    """What a waterfall runs: the model, its coefficients at the N speeds
    (leaves (N,)), the fixed steps per revolution (N,), the periods T (N,), s,
    and the revolutions run and kept."""

    model: AbstractModel
    coeffs: Any
    n_steps: np.ndarray
    T: np.ndarray
    n_rev: int
    n_keep: int


def _spectra(runs: _Runs, grid, pad: int, lanes: int, progress: bool):
    """The amplitude spectra of x and y on `grid` (N, F) each, m, and the status.

    The speeds run `lanes` at a time, those with the most steps first.
    """
    N = runs.n_steps.size
    amp_x = np.full((N, grid.size), np.nan)
    amp_y = np.full((N, grid.size), np.nan)
    status = np.full(N, Status.OK, dtype=np.int32)
    order = np.argsort(-runs.n_steps, kind="stable")
    t0 = time.perf_counter()
    for start in range(0, N, lanes):
        idx = order[start : start + lanes]
        c = jax.tree_util.tree_map(lambda a, i=idx: np.asarray(a)[i], runs.coeffs)
        st, orbits = _orbits(runs.model, c, runs.n_steps[idx], runs.n_rev, runs.n_keep)
        status[idx] = st
        for j, p in enumerate(idx):
            if st[j] != Status.OK:
                continue
            dt = runs.T[p] / runs.n_steps[p]
            for comp, out in ((0, amp_x), (1, amp_y)):
                f, a = amplitude_spectrum(orbits[j][:, comp], dt, pad=pad)
                out[p] = _onto_grid(f, a, grid)
        if progress:
            print(
                f"waterfall: {min(start + lanes, N)}/{N} speeds, "
                f"{time.perf_counter() - t0:.1f} s",
                file=sys.stderr,
                flush=True,
            )
    return amp_x, amp_y, status
