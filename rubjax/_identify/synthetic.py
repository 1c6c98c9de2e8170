"""Synthetic measurements: the model's steady state at known parameters, with noise."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from .._checks import check_real
from .._params import Params
from .._vector_field import make_model
from .engine import ShootingError, detect_period
from .measurements import KINDS, Measurements
from .residuals import (
    Problem,
    forward_problem,
    residuals_and_jacobian,
    warm_start,
)

__all__ = ["synthesize"]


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
    model="torsional",
    contact="switched",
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
        model, contact: the simulator generating the data: "torsional" and
            "switched" (the defaults of every entry point), names or instances.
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
    problem = forward_problem(
        model,
        params,
        hz,
        kinds=kinds,
        steps_per_period=steps_per_period,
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
