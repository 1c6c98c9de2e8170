"""Two-parameter class maps: every point of a grid classified, brute force.

`class_map(params, over={"s": xs, "mu": ys})` runs the whole grid as ONE
sweep on the lane engine (`rubjax.sweep(..., lyapunov=True)`: one compiled
program for the samples, one for the exponents), each point from rest, and
classifies every point with `rubjax.classify` from its Poincaré samples and
its largest Lyapunov exponent. The result, a `ClassMap`, is the background
of a two-parameter bifurcation chart: the region each attractor class
occupies, over which continued bifurcation curves are drawn.

Class codes. `CLASS_NAMES[code]` is the name of a code, the same names as
`Classification.names`; the table is fixed (it does not depend on the
`max_period` of a run, which may be at most `MAX_PERIOD`):

| code | class | `classify`'s label |
| --- | --- | --- |
| 0 | "failed" | `FAILED` (a non-zero status, or non-finite samples) |
| k = 1 .. 12 | "period-k" | `PERIODIC` with period k (the code is the period) |
| 13 | "quasi-periodic" | `QUASI_PERIODIC` |
| 14 | "chaotic" | `CHAOTIC` |
| 15 | "unresolved" | `UNRESOLVED` (attracting, no repeat within `max_period`) |

Arrays. A map over `names = (x name, y name)` holds `x` (nx,) and `y` (ny,)
in each parameter's own unit (`s` dimensionless, `mu` dimensionless, `rts`
dimensionless, ...), and (ny, nx) arrays indexed `[j, i]` for the point
(x[i], y[j]): rows along y, as an image is drawn. (A `SweepResult` over the
same `over` holds (nx, ny) arrays: its first axis is the first name.)
`ClassMap.arrays()` gives them, for a results file, as `map_x`, `map_y`,
`map_code`, `map_period`, `map_lyapunov`, `map_names` (the two parameter
names, U16) and `map_class_names` (`CLASS_NAMES`, U24).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .._chaos.classify import (
    CHAOTIC,
    FAILED,
    PERIODIC,
    QUASI_PERIODIC,
    UNRESOLVED,
    Classification,
    classify,
)
from .._checks import check_grid, check_int, unknown_name_error
from .._status import Status
from .._sweep import Progress, sweep, sweepable
from .._vector_field import make_model, model_params, point_coefficients

__all__ = [
    "CHAOTIC_CODE",
    "CLASS_NAMES",
    "FAILED_CODE",
    "MAX_PERIOD",
    "QUASI_PERIODIC_CODE",
    "UNRESOLVED_CODE",
    "ClassMap",
    "class_codes",
    "class_map",
]

#: the longest period with a class of its own (and the largest `max_period`)
MAX_PERIOD = 12

#: the codes of the classes that are not periods (a period k has code k)
FAILED_CODE = 0
QUASI_PERIODIC_CODE = MAX_PERIOD + 1
CHAOTIC_CODE = MAX_PERIOD + 2
UNRESOLVED_CODE = MAX_PERIOD + 3

#: the name of each class code, `CLASS_NAMES[code]` (module docstring)
CLASS_NAMES: tuple[str, ...] = (
    "failed",
    *(f"period-{k}" for k in range(1, MAX_PERIOD + 1)),
    "quasi-periodic",
    "chaotic",
    "unresolved",
)

_FROM_LABEL = {
    FAILED: FAILED_CODE,
    QUASI_PERIODIC: QUASI_PERIODIC_CODE,
    CHAOTIC: CHAOTIC_CODE,
    UNRESOLVED: UNRESOLVED_CODE,
}

#: the arrays of a class map in a results file, in order
ARRAY_NAMES = (
    "map_x",
    "map_y",
    "map_code",
    "map_period",
    "map_lyapunov",
    "map_names",
    "map_class_names",
)


def class_codes(classes: Classification) -> np.ndarray:
    """The class code (`CLASS_NAMES` index) of each point of a `Classification`.

    Args:
        classes: what `rubjax.classify` returned, with periods <= `MAX_PERIOD`.

    Returns:
        (P,) int64 codes: k for period k, else `FAILED_CODE`,
        `QUASI_PERIODIC_CODE`, `CHAOTIC_CODE` or `UNRESOLVED_CODE`.

    Raises:
        ValueError: for a period above `MAX_PERIOD` or an unknown label.
    """
    labels = np.asarray(classes.labels)
    periods = np.asarray(classes.periods)
    periodic = labels == PERIODIC
    if np.any(periodic & ((periods < 1) | (periods > MAX_PERIOD))):
        raise ValueError(f"periods must lie in [1, {MAX_PERIOD}] to have a class code")
    codes = np.where(periodic, periods, -1).astype(np.int64)
    for label, code in _FROM_LABEL.items():
        codes[labels == label] = code
    if np.any(codes < 0):
        raise ValueError(f"unknown class labels {sorted(set(labels[codes < 0]))}")
    return codes


@dataclasses.dataclass(frozen=True)
class ClassMap:
    """The class of every point of a two-parameter grid (NumPy arrays).

    Attributes:
        names: the two parameter names, (x name, y name).
        x: (nx,) the first parameter's grid, in its own unit.
        y: (ny,) the second parameter's grid, in its own unit.
        code: (ny, nx) class codes (`CLASS_NAMES[code]` is the name); the
            point (x[i], y[j]) is `[j, i]`.
        period: (ny, nx) the period k of periodic points, 0 elsewhere.
        lyapunov: (ny, nx) largest Lyapunov exponent, 1/s (NaN where the
            point failed before it could be computed).
        meta: the sweep's metadata (params, model, method, protocol with
            n_rev and n_keep, `swept`) and `classification` (max_period,
            the class names); JSON-ready.
    """

    names: tuple[str, str]
    x: np.ndarray
    y: np.ndarray
    code: np.ndarray
    period: np.ndarray
    lyapunov: np.ndarray
    meta: dict

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx), the shape of `code`, `period` and `lyapunov`."""
        return (len(self.y), len(self.x))

    def counts(self) -> dict[str, int]:
        """Points per class present, by class name, in code order."""
        codes, n = np.unique(self.code, return_counts=True)
        return {CLASS_NAMES[int(c)]: int(k) for c, k in zip(codes, n, strict=True)}

    def arrays(self) -> dict[str, np.ndarray]:
        """The map as plain NumPy arrays (for a results file).

        Returns:
            `map_x` (nx,), `map_y` (ny,), `map_code` (ny, nx) int,
            `map_period` (ny, nx) int, `map_lyapunov` (ny, nx) 1/s,
            `map_names` (2,) U16, `map_class_names` (len(CLASS_NAMES),) U24.
        """
        return {
            "map_x": np.asarray(self.x, dtype=float),
            "map_y": np.asarray(self.y, dtype=float),
            "map_code": np.asarray(self.code, dtype=np.int64),
            "map_period": np.asarray(self.period, dtype=np.int64),
            "map_lyapunov": np.asarray(self.lyapunov, dtype=float),
            "map_names": np.asarray(self.names, dtype="U16"),
            "map_class_names": np.asarray(CLASS_NAMES, dtype="U24"),
        }

    @classmethod
    def from_arrays(cls, arrays: dict, meta: dict) -> ClassMap:
        """A map from the arrays `arrays()` gives (e.g. read from a file), checked.

        Args:
            arrays: a mapping holding at least the `map_*` arrays (others
                are ignored).
            meta: the map's metadata (copied).

        Raises:
            ValueError: naming the array, for a missing one, a wrong shape
                or dtype, codes outside `CLASS_NAMES`, periods that do not
                match the codes, or a class table other than `CLASS_NAMES`.
        """
        a = _checked_arrays(arrays)
        return cls(
            names=tuple(str(n) for n in a["map_names"]),
            x=a["map_x"],
            y=a["map_y"],
            code=a["map_code"],
            period=a["map_period"],
            lyapunov=a["map_lyapunov"],
            meta=dict(meta),
        )


def _bad(key: str, what: str) -> ValueError:
    return ValueError(f"class map array {key!r} {what}")


def _checked_axes(arrays) -> tuple[int, int]:
    for key in ARRAY_NAMES:
        if key not in arrays:
            raise _bad(key, "is missing")
    for key in ("map_x", "map_y"):
        a = np.asarray(arrays[key])
        if a.ndim != 1 or a.size < 2 or a.dtype.kind not in "iuf":
            raise _bad(key, f"must be 1-D numbers of >= 2 points, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise _bad(key, "contains NaN or inf")
    names = np.asarray(arrays["map_names"])
    if names.shape != (2,) or names.dtype.kind != "U":
        raise _bad("map_names", f"must be 2 strings, got {names.shape} {names.dtype}")
    table = np.asarray(arrays["map_class_names"])
    if table.dtype.kind != "U" or tuple(table.tolist()) != CLASS_NAMES:
        raise _bad("map_class_names", f"is not this rubjax's table {CLASS_NAMES}")
    return (np.asarray(arrays["map_y"]).size, np.asarray(arrays["map_x"]).size)


def _checked_arrays(arrays) -> dict[str, np.ndarray]:
    """The `map_*` arrays, their shapes, dtypes and codes checked."""
    shape = _checked_axes(arrays)
    out = {k: np.asarray(arrays[k]) for k in ARRAY_NAMES}
    for key, kinds in (("map_code", "iu"), ("map_period", "iu"), ("map_lyapunov", "f")):
        a = out[key]
        if a.shape != shape or a.dtype.kind not in kinds:
            raise _bad(
                key,
                f"has shape {a.shape} dtype {a.dtype}, expected {shape} "
                f"({'integers' if kinds == 'iu' else 'floats'})",
            )
    code, period = out["map_code"], out["map_period"]
    if np.any((code < 0) | (code >= len(CLASS_NAMES))):
        raise _bad("map_code", f"holds codes outside [0, {len(CLASS_NAMES) - 1}]")
    periodic = (code >= 1) & (code <= MAX_PERIOD)
    if np.any(period != np.where(periodic, code, 0)):
        raise _bad("map_period", "does not match the codes (k at period-k, else 0)")
    out["map_x"] = out["map_x"].astype(float)
    out["map_y"] = out["map_y"].astype(float)
    out["map_code"] = code.astype(np.int64)
    out["map_period"] = period.astype(np.int64)
    return out


def _checked_grid(name: str, values) -> np.ndarray:
    """A class map's axis: 1-D, finite, strictly monotonic, at least 2 points."""
    arr = check_grid(name, values)  # numbers, finite, no duplicates
    if np.ndim(values) != 1:
        raise ValueError(f"grid {name!r} must be 1-D, got shape {np.shape(values)}")
    if arr.size < 2:
        raise ValueError(f"grid {name!r} needs at least 2 points, got {arr.size}")
    steps = np.diff(arr)
    if not (np.all(steps > 0) or np.all(steps < 0)):
        raise ValueError(f"grid {name!r} must be increasing or decreasing")
    return arr


def _checked_over(over, valid: tuple[str, ...]):
    """The two names and their grids, checked (before anything is traced)."""
    if not isinstance(over, dict) or len(over) != 2:
        got = list(over) if isinstance(over, dict) else over
        raise ValueError(
            "'over' must map exactly two parameters (x axis, then y axis) to 1-D "
            f"grids, e.g. {{'s': np.linspace(2.4, 2.7, 61), 'mu': "
            f"np.linspace(0.3, 0.7, 21)}}; got {got!r}"
        )
    for name in over:
        if name not in valid:
            raise unknown_name_error("class-map parameter", name, valid)
    names = tuple(over)
    return names, tuple(_checked_grid(n, over[n]) for n in names)


def _checked_protocol(names, s, n_rev, n_keep, max_period):
    """n_rev, n_keep, max_period as ints; `s` given exactly when not swept."""
    n_rev = check_int("n_rev", n_rev, minimum=1)
    n_keep = check_int("n_keep", n_keep, minimum=1, maximum=n_rev)
    max_period = check_int("max_period", max_period, minimum=1, maximum=MAX_PERIOD)
    if n_keep <= 2 * max_period:
        raise ValueError(
            f"'n_keep' = {n_keep} samples cannot show a period of up to "
            f"'max_period' = {max_period}: it needs n_keep > 2 max_period"
        )
    if "s" in names and s is not None:
        raise ValueError("'s' is one of the mapped parameters: do not also pass s=...")
    if "s" not in names and s is None:
        raise ValueError(f"mapping {names} needs a fixed speed ratio: pass s=...")
    return n_rev, n_keep, max_period


def _periods(mdl, params, names, grids, s) -> np.ndarray:
    """The forcing period T, s, of every point, flattened as the sweep does."""
    mesh = np.meshgrid(*grids, indexing="ij")
    flat = {n: m.ravel() for n, m in zip(names, mesh, strict=True)}
    s_flat = flat.pop("s") if "s" in flat else np.full(mesh[0].size, float(s))
    point_params = dataclasses.replace(params, **flat) if flat else params
    c = point_coefficients(mdl, point_params, s_flat)
    return np.broadcast_to(np.asarray(mdl.period(c), dtype=float), s_flat.shape)


class _ThenExponents(Progress):
    """The sweep's progress, and a line as it ends: the Lyapunov exponents
    run after the sweep, and show no progress of their own."""

    def update(self, points, work_done, final=False, detail=""):
        super().update(points, work_done, final, detail)
        if final:
            self.note(f"the Lyapunov exponents of the {self.total} points")


def class_map(
    params=None,
    over: dict | None = None,
    *,
    s: float | None = None,
    model="torsional",
    contact="switched",
    n_rev: int = 300,
    n_keep: int = 100,
    max_period: int = 12,
    progress: bool | Progress = True,
    method=None,
    checkpoint=None,
    resume: bool = False,
) -> ClassMap:
    """Classify every point of a two-parameter grid (one sweep, each from rest).

    Args:
        params: base parameters (Table 1 by default); the mapped fields
            override.
        over: exactly two names from `sweepable(model)` (`s` and the numeric
            parameter fields), first the x axis, then the y axis, each mapped
            to a 1-D, finite, strictly monotonic grid of at least 2 points,
            e.g. `{"s": np.linspace(2.4, 2.7, 61), "mu": np.linspace(0.3,
            0.7, 21)}`.
        s: the speed ratio when `s` is not mapped (required then).
        model, contact: as in `rubjax.sweep`.
        n_rev, n_keep: revolutions integrated and kept (default 300 and 100).
        max_period: longest period looked for, at most `MAX_PERIOD`; needs
            `n_keep > 2 max_period` (default 12).
        progress: print the sweep's progress to stderr, then a line when
            the Lyapunov exponents start (default True); a `Progress` gives
            the lines' label.
        method: the sweep's method (default `AdaptiveStep()`); the exponents
            always come from the fixed-step RK4 tangent map.
        checkpoint, resume: the sweep's checkpoint folder, and whether to
            continue the sweep in it (as in `rubjax.sweep`).

    Returns:
        A `ClassMap`: (ny, nx) codes, periods and exponents.

    Raises:
        ValueError: naming the parameter, before anything is traced, unless
            `over` has exactly two known names with valid grids; also for
            `n_keep <= 2 max_period` and a missing or superfluous `s`.
    """
    mdl = make_model(model, contact)
    params = model_params(mdl, params)
    if over is None:
        raise ValueError("'over' is required, e.g. over={'s': [...], 'mu': [...]}")
    names, grids = _checked_over(over, sweepable(mdl))
    n_rev, n_keep, max_period = _checked_protocol(names, s, n_rev, n_keep, max_period)
    given = progress if isinstance(progress, Progress) else None
    shown = _ThenExponents(
        len(grids[0]) * len(grids[1]),
        label=f"{mdl.name} map" if given is None else given.label,
        stream=None if given is None else given.stream,
        enabled=bool(progress) if given is None else given.enabled,
    )
    res = sweep(
        params,
        over=dict(zip(names, grids, strict=True)),
        s=s,
        model=mdl,
        n_rev=n_rev,
        n_keep=n_keep,
        method=method,
        progress=shown,
        lyapunov=True,
        checkpoint=checkpoint,
        resume=resume,
    )
    return _classified(res, _periods(mdl, params, names, grids, s), max_period)


def _classified(res, period: np.ndarray, max_period: int) -> ClassMap:
    """The `ClassMap` of a two-parameter sweep with exponents; `period` (P,)
    the forcing period of each point, s, in the sweep's (C) order."""
    nx, ny = res.shape  # the sweep's grid: first name first
    P = nx * ny
    classes = classify(
        res.samples.reshape(P, *res.samples.shape[2:]),
        res.lyapunov.reshape(P),
        period=period,
        status=res.status.reshape(P),
        max_period=max_period,
    )

    def image(a):  # (P,) in the sweep's C order -> (ny, nx)
        return np.ascontiguousarray(np.asarray(a).reshape(nx, ny).T)

    meta = {
        **res.meta,
        "swept": list(res.names),
        "classification": {
            "max_period": max_period,
            "class_names": list(CLASS_NAMES),
            "failed_points": int(np.sum(res.status != Status.OK)),
        },
    }
    return ClassMap(
        names=tuple(res.names),
        x=np.asarray(res.axes[0], dtype=float),
        y=np.asarray(res.axes[1], dtype=float),
        code=image(class_codes(classes)),
        period=image(classes.periods.astype(np.int64)),
        lyapunov=image(np.asarray(res.lyapunov, dtype=float)),
        meta=meta,
    )
