"""`BranchResult`: continued branches of periodic orbits, and its file format.

A branches file (`BranchResult.save`, `rubjax branches`) is an `.npz` of
numbers and unicode strings with a JSON `meta` (`rubjax._results.save_result`,
kind "branches"); `BranchResult.load` reads it back without unpickling and
checks every array's shape. Arrays added in later versions are optional: a
file without them loads with their defaults.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .._results import check_shapes, load_result, save_result
from .bifurcations import _is_crossing
from .shooting import STABLE

__all__ = ["BranchResult"]


@dataclasses.dataclass(frozen=True)
class BranchResult:
    """Continued branches of periodic orbits (NumPy arrays, SI units).

    Points of all branches are stacked; `branch` says which branch each is on
    (0 the primary, then each switched branch in the order found) and
    `period` its period in forcing periods.

    Attributes:
        param: the continued parameter's name ("s", "rts", "a", ...).
        values: (n,) the parameter at each point, in its own unit (`s`
            dimensionless; a `Params` field in its `Params` unit).
        state: (n, n_state) the orbit's state on the section, t = 0 mod kT,
            SI units (m, m/s, rad, rad/s for the rotor).
        points: (n, k_max, n_state) its Poincaré samples at t = T, ..., kT
            (the last is `state`), NaN beyond the point's own period.
        multipliers: (n, n_state) complex Floquet multipliers, largest first.
        stability: (n,) int: 1 stable, 0 neutral (within `UNIT_TOL` of the
            unit circle), -1 unstable.
        branch, period: (n,) int: the branch index of each point, and its
            period k in forcing periods.
        bif_param: (m,) float, the parameter at each located bifurcation.
        bif_type: (m,) str: "fold", "period-doubling" or "neimark-sacker".
        bif_branch: (m,) int, the branch each lies on.
        bif_state: (m, n_state) the orbit's state there.
        bif_multiplier: (m,) complex, the critical multiplier there.
        bif_smooth: (m,) bool: the critical multiplier is within
            `CRITICAL_TOL` of +1, -1 or the unit circle and converged: False
            for a grazing (not a multiplier crossing) and for a fold whose
            multiplier moves by more than `FOLD_CHECK_TOL` at twice the
            steps.
        crossings: (n,) int, crossings of the contact switch per period of
            each point's orbit (0 for a model that does not switch).
        bif_crossings: (m, 2) int, the crossings per period on either side of
            each bifurcation (before, after, in the order traced).
        bif_detail: (m,) str, what happens there: for a grazing, the
            crossings and the stability on either side ("0->2 crossings,
            stable->stable"; "the branch turns" when it is also a non-smooth
            fold); the stability change otherwise.
        bif_step_change: (m,) float, how much the critical multiplier moved
            when the orbit was re-solved at twice the steps (the step check).
        bif_param_shift: (m,) float, the parameter shift that change implies
            (the change over the multiplier's slope along the branch; NaN for
            a grazing, located from the orbit itself).
        state_names: names of the state components.
        meta: parameters, model, method, protocol (JSON-ready dict).
    """

    param: str
    values: np.ndarray
    state: np.ndarray
    points: np.ndarray
    multipliers: np.ndarray
    stability: np.ndarray
    branch: np.ndarray
    period: np.ndarray
    bif_param: np.ndarray
    bif_type: np.ndarray
    bif_branch: np.ndarray
    bif_state: np.ndarray
    bif_multiplier: np.ndarray
    state_names: tuple[str, ...]
    meta: dict
    bif_smooth: np.ndarray | None = None
    crossings: np.ndarray | None = None
    bif_crossings: np.ndarray | None = None
    bif_detail: np.ndarray | None = None
    bif_step_change: np.ndarray | None = None
    bif_param_shift: np.ndarray | None = None

    def __post_init__(self):
        m, n = len(self.bif_param), len(self.values)
        defaults = {
            "crossings": np.zeros(n, np.int64),
            "bif_crossings": np.zeros((m, 2), np.int64),
            "bif_detail": np.full(m, "", dtype="U96"),
            "bif_step_change": np.full(m, np.nan),
            "bif_param_shift": np.full(m, np.nan),
        }
        for name, value in defaults.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        if self.bif_smooth is None:
            smooth = np.array(
                [
                    _is_crossing(str(t), np.array([m]))
                    for t, m in zip(self.bif_type, self.bif_multiplier, strict=True)
                ],
                dtype=bool,
            )
            object.__setattr__(self, "bif_smooth", smooth)

    @property
    def stable(self) -> np.ndarray:
        """(n,) bool: every multiplier strictly inside the unit circle."""
        return self.stability == STABLE

    @property
    def moduli(self) -> np.ndarray:
        """(n, n_state) |multipliers|."""
        return np.abs(self.multipliers)

    @property
    def n_branches(self) -> int:
        """Number of branches (the primary plus the switched ones); 0 if empty."""
        return int(self.branch.max()) + 1 if self.branch.size else 0

    def select(self, branch: int) -> dict[str, np.ndarray]:
        """The points of one branch, as a dict of arrays.

        Args:
            branch: the branch index (0 the primary).

        Returns:
            `values`, `state`, `points`, `multipliers`, `stability` and
            `period`, `crossings` restricted to that branch's n_b points
            (leading axis n_b; other axes as in the attributes).
        """
        m = self.branch == branch
        return {
            "crossings": self.crossings[m],
            "values": self.values[m],
            "state": self.state[m],
            "points": self.points[m],
            "multipliers": self.multipliers[m],
            "stability": self.stability[m],
            "period": self.period[m],
        }

    def component(self, name: str) -> np.ndarray:
        """(n, k_max) Poincaré samples of one state component (NaN padded).

        Args:
            name: a name from `state_names` ("x", "y", ...); its SI unit.

        Raises:
            KeyError: if the model has no such component.
        """
        if name not in self.state_names:
            raise KeyError(f"no state component {name!r}; have {self.state_names}")
        return self.points[..., self.state_names.index(name)]

    def bifurcations(self) -> list[dict]:
        """The located bifurcations as JSON-ready dicts.

        Returns:
            One dict per bifurcation (m in all): `type`, `param` (the
            parameter value), `branch`, `multiplier` ([re, im]), `smooth`,
            `crossings` ([before, after]), `detail`, `step_change` and
            `param_shift` (NaN as None).
        """
        return [
            {
                "type": str(t),
                "param": float(p),
                "branch": int(b),
                "multiplier": [float(m.real), float(m.imag)],
                "smooth": bool(sm),
                "crossings": [int(x) for x in cr],
                "detail": str(d),
                "step_change": _finite_or_none(ch),
                "param_shift": _finite_or_none(sh),
            }
            for t, p, b, m, sm, cr, d, ch, sh in zip(
                self.bif_type,
                self.bif_param,
                self.bif_branch,
                self.bif_multiplier,
                self.bif_smooth,
                self.bif_crossings,
                self.bif_detail,
                self.bif_step_change,
                self.bif_param_shift,
                strict=True,
            )
        ]

    # -- files -----------------------------------------------------------------

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays written by `save`, by name.

        The attributes above, with the complex arrays split into `_re`/`_im`
        parts, `stable` added, and `values` also stored under the parameter's
        own name.
        """
        return {
            "values": self.values,
            self.param: self.values,
            "state": self.state,
            "points": self.points,
            "multipliers_re": self.multipliers.real.copy(),
            "multipliers_im": self.multipliers.imag.copy(),
            "stability": self.stability.astype(np.int8),
            "stable": self.stable,
            "branch": self.branch.astype(np.int64),
            "period": self.period.astype(np.int64),
            "bif_param": self.bif_param.astype(float),
            "bif_type": np.asarray(self.bif_type, dtype="U16"),
            "bif_branch": self.bif_branch.astype(np.int64),
            "bif_state": self.bif_state,
            "bif_multiplier_re": self.bif_multiplier.real.copy(),
            "bif_multiplier_im": self.bif_multiplier.imag.copy(),
            "bif_smooth": np.asarray(self.bif_smooth, dtype=bool),
            "crossings": self.crossings.astype(np.int64),
            "bif_crossings": self.bif_crossings.astype(np.int64).reshape(-1, 2),
            "bif_detail": np.asarray(self.bif_detail, dtype="U96"),
            "bif_step_change": self.bif_step_change.astype(float),
            "bif_param_shift": self.bif_param_shift.astype(float),
        }

    def save(self, path) -> Path:
        """Write an `.npz` (numbers, unicode strings) with JSON `meta`, atomically.

        Args:
            path: the file to write, under exactly this name (use `.npz`).

        Returns:
            The path written.
        """
        meta = {**self.meta, "param": self.param, "state_names": list(self.state_names)}
        return save_result(path, meta, self.arrays(), kind="branches", strings=True)

    @classmethod
    def load(cls, path) -> BranchResult:
        """Read a file written by `save` (never unpickles; checks the shapes).

        Args:
            path: an `.npz` written by `BranchResult.save`; anything else
                raises `ValueError`.
        """
        arrays, meta = load_result(path, _FILE_ARRAYS, kind="branches")
        names = tuple(meta.get("state_names", ()))
        _check_file_shapes(str(path), arrays, len(names))
        m = arrays["bif_param"].shape[0]
        return cls(
            param=str(meta.get("param", "s")),
            values=arrays["values"],
            state=arrays["state"],
            points=arrays["points"],
            multipliers=arrays["multipliers_re"] + 1j * arrays["multipliers_im"],
            stability=arrays["stability"].astype(np.int64),
            branch=arrays["branch"],
            period=arrays["period"],
            bif_param=arrays["bif_param"],
            bif_type=arrays["bif_type"],
            bif_branch=arrays["bif_branch"],
            bif_state=arrays["bif_state"].reshape(m, len(names)),
            bif_multiplier=arrays["bif_multiplier_re"]
            + 1j * arrays["bif_multiplier_im"],
            state_names=names,
            meta=meta,
            bif_smooth=arrays.get("bif_smooth"),
            **{name: arrays.get(name) for name in _OPTIONAL_ARRAYS},
        )


def _finite_or_none(x):
    return float(x) if np.isfinite(x) else None


#: arrays of newer files; a file without them loads with their defaults
_OPTIONAL_ARRAYS = (
    "crossings",
    "bif_crossings",
    "bif_detail",
    "bif_step_change",
    "bif_param_shift",
)


#: the arrays every branches file holds (`bif_smooth` and `_OPTIONAL_ARRAYS`
#: are optional)
_FILE_ARRAYS = (
    "values",
    "state",
    "points",
    "multipliers_re",
    "multipliers_im",
    "stability",
    "branch",
    "period",
    "bif_param",
    "bif_type",
    "bif_branch",
    "bif_state",
    "bif_multiplier_re",
    "bif_multiplier_im",
)


def _check_file_shapes(where: str, arrays: dict, ns: int) -> None:
    """Refuse a branches file whose arrays do not fit n points, m bifurcations."""
    n = arrays["values"].shape[0] if arrays["values"].ndim == 1 else -1
    per_point = {
        "values": (n,),
        "state": (n, ns),
        "multipliers_re": (n, ns),
        "multipliers_im": (n, ns),
        "stability": (n,),
        "branch": (n,),
        "period": (n,),
    }
    check_shapes(where, arrays, per_point)
    pts = arrays["points"]
    if pts.ndim != 3 or pts.shape[0] != n or pts.shape[2] != ns:
        raise ValueError(f"{where!r}: 'points' has shape {pts.shape}")
    if arrays["bif_type"].dtype.kind != "U":
        raise ValueError(f"{where!r}: 'bif_type' is not a string array")
    m = (arrays["bif_param"].shape[0],)
    keys = ("bif_type", "bif_branch", "bif_multiplier_re", "bif_multiplier_im")
    check_shapes(where, arrays, dict.fromkeys(keys, m))
    optional = {
        "crossings": (n,),
        "bif_crossings": (m[0], 2),
        "bif_detail": m,
        "bif_step_change": m,
        "bif_param_shift": m,
    }
    check_shapes(where, arrays, {k: v for k, v in optional.items() if k in arrays})
