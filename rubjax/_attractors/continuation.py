"""Pseudo-arclength continuation of periodic orbits, with their bifurcations.

A period-k orbit is a fixed point of the k-period map, `Phi_k(u; p) = u`, for
a parameter `p` ("s", or any numeric field of the model's parameters: rts,
mu, beta, ..., or the Mathieu equation's "a"). `continuation` follows the
curve of such points in (u, p):

* unknowns X = (z, p / p_scale), with z = u / scale the state on the Poincaré
  section scaled by the model's `scales` (fixed at the start of the branch)
  and p_scale = |stop - start|, so that every component is O(1);
* the residual F(X) = Phi_k(z scale; p) / scale - z and its Jacobian
  [F_z, F_p] come from one compiled program, forward AD (`jax.jacfwd`)
  through the same fixed-step RK4 map that `simulate` integrates
  (`rubjax._attractors.shooting.map_and_jacobian`); F_z + I is the scaled monodromy,
  whose eigenvalues are the Floquet multipliers;
* predictor: a step `ds` along the unit tangent t (the null vector of
  [F_z, F_p], oriented by the previous tangent); corrector: Newton on
  F(X) = 0, t . (X - X_prev) = ds (a small dense system, solved by NumPy);
* step-size control: the step grows by 1.5 after a corrector that needed at
  most 4 iterations, shrinks after one that needed more than 7, and is halved
  and retried when the corrector fails or lands farther than the step from
  its prediction (a jump to another branch);
* test functions: det(F_z) = prod(m_i - 1) changes sign where a multiplier
  passes +1 (a fold, or a branch point), det(F_z + 2 I) = prod(m_i + 1)
  where one passes -1 (a period doubling); a change in the number of complex
  multipliers outside the unit circle marks a Neimark-Sacker point, whose
  test function is |m| - 1 of the complex pair nearest the circle; a
  change in the number of crossings of the contact switch per period marks a
  grazing, whose test function is the switching function at the orbit's
  extremum nearest zero (`rubjax._attractors.grazing`). A turning point of
  the branch (the tangent's parameter component changes sign) is a fold only
  if a multiplier sits at +1 there; one without (a non-smooth fold, where an
  orbit grazes) is reported with the grazing it belongs to. Each sign
  change is located by the Illinois (regula falsi) method on the arclength
  between the two points, every trial point corrected back onto the branch,
  to |delta p| < `locate_tol` (relative to p_scale);
* step check: at every located bifurcation the orbit is re-solved at twice
  the steps per revolution (`rubjax._attractors.convergence`); the change of
  the critical multiplier and the parameter shift it implies (that change
  over the multiplier's slope along the branch) are saved with the point;
* branch switching: at a period doubling the period-2k branch starts from the
  doubling point along the eigenvector of the multiplier -1 (a step
  `switch_step` in the scaled state), and is continued in turn.

The corrector and the locator use plain Newton iterations in Python around the
compiled Jacobian: each iteration is one forward-mode pass through k periods
(n + 1 tangents), and the dense (n + 1)-square solve costs nothing beside it.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .. import _io
from .._checks import check_int, check_real
from .._methods import FixedStep
from .._results import check_shapes, load_result, save_result
from .._runtime import release_programs, trim_heap
from .._steps import DEFAULT_STEPS_PER_PERIOD, resolve_steps
from .._vector_field import AbstractSwitchedModel, make_model, model_params
from .convergence import check_steps, refined_monodromy
from .grazing import contact_profile
from .lanes import shoot_lanes
from .shooting import (
    STABLE,
    UNIT_TOL,
    ShootingError,
    check_param_name,
    map_and_jacobian,
    periodic_orbit,
    sorted_eigvals,
    stability_code,
    warmup,
    with_param,
)

__all__ = ["BIFURCATION_TYPES", "BranchResult", "continuation"]

BIFURCATION_TYPES = ("fold", "period-doubling", "neimark-sacker", "grazing")

#: a branch ends where its scaled state exceeds this (10 mm for the rotor)
MAX_NORM = 1e4


# ---------------------------------------------------------------------------
# the results object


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


# ---------------------------------------------------------------------------
# one branch


@dataclasses.dataclass
class _Point:
    X: np.ndarray  # (n + 1,) scaled unknowns
    t: np.ndarray  # (n + 1,) unit tangent
    mono: np.ndarray  # (n, n) scaled monodromy
    ends: np.ndarray  # (k, n) SI
    mult: np.ndarray  # (n,) complex
    crossings: int = 0  # crossings of the contact switch per period
    graze: float = math.nan  # g at the orbit's extremum nearest zero, m


@dataclasses.dataclass
class _Bif:
    """A located bifurcation, between the branch points `before` and `after`."""

    kind: str
    branch: int
    prob: _Problem
    pt: _Point
    before: _Point
    after: _Point
    detail: str = ""


class _Problem:
    """The fixed-point problem of one period, with its compiled Jacobian."""

    def __init__(self, model, params, s, param, p_scale, scale, n_steps, k, tol, tol_p):
        self.model, self.params, self.param = model, params, param
        self.s = jnp.asarray(s, dtype=float)
        self.p_scale, self.scale, self.n_steps, self.k = p_scale, scale, n_steps, k
        self.n = int(scale.shape[0])
        self.tol, self.tol_p = tol, tol_p
        self.switches = isinstance(model, AbstractSwitchedModel) and model.switches()

    def _args(self, X):
        return (
            self.model,
            self.params,
            self.s,
            self.param,
            jnp.asarray(X[:-1]),
            jnp.asarray(X[-1] * self.p_scale),
            self.scale,
            self.n_steps,
            self.k,
        )

    def contact(self, X) -> tuple[int, float]:
        """(crossings per period, graze value) of the orbit at X."""
        if not self.switches:
            return 0, math.nan
        crossings, graze = contact_profile(*self._args(X))
        return int(crossings), float(graze)

    def eval(self, X):
        phi, jac, ends = map_and_jacobian(*self._args(X))
        jac = np.array(jac)
        jac[:, -1] *= self.p_scale
        F = np.asarray(phi) - X[:-1]
        mono = jac[:, :-1].copy()
        jac[:, :-1] -= np.eye(self.n)
        return F, jac, mono, np.asarray(ends)

    def correct(self, Xp, t_ref, X_ref, ds, max_iter=12):
        """Newton on F = 0, t_ref . (X - X_ref) = ds from Xp; (point, iters) or None."""
        X = np.array(Xp, dtype=float)
        for it in range(1, max_iter + 1):
            F, J, _, _ = self.eval(X)
            if not np.all(np.isfinite(F)) or not np.all(np.isfinite(J)):
                return None
            H = np.append(F, t_ref @ (X - X_ref) - ds)
            A = np.vstack([J, t_ref])
            try:
                dX = np.linalg.solve(A, -H)
            except np.linalg.LinAlgError:
                return None
            X = X + dX
            if np.max(np.abs(dX)) < self.tol * (1.0 + np.max(np.abs(X))):
                return self.point(X, t_ref), it
        return None

    def point(self, X, t_ref):
        F, J, mono, ends = self.eval(X)
        if np.max(np.abs(F)) > 1e-6:
            raise ShootingError("corrector ended off the branch")
        A = np.vstack([J, t_ref])
        t = np.linalg.solve(A, np.eye(self.n + 1)[-1])
        t /= np.linalg.norm(t)
        if t @ t_ref < 0:
            t = -t
        return _Point(X, t, mono, ends, sorted_eigvals(mono), *self.contact(X))

    def state(self, X):
        return np.asarray(X[:-1] * self.scale)

    def value(self, X):
        return float(X[-1] * self.p_scale)


def _complex(mult) -> np.ndarray:
    """Which multipliers are complex (imaginary part beyond round-off)."""
    return np.abs(mult.imag) > 1e-9 * np.maximum(1.0, np.abs(mult))


def _complex_outside(mult, tol=UNIT_TOL):
    """(complex multipliers outside the unit circle, complex multipliers)."""
    cplx = _complex(mult)
    return int(np.sum(cplx & (np.abs(mult) > 1.0 + tol))), int(np.sum(cplx))


def _tests(pt: _Point) -> dict[str, float]:
    n = pt.mono.shape[0]
    eye = np.eye(n)
    ns = _ns_test(pt.mult)
    return {
        "fold": float(np.linalg.det(pt.mono - eye)),
        "period-doubling": float(np.linalg.det(pt.mono + eye)),
        "neimark-sacker": ns,
        "grazing": pt.graze,
        "turn": float(pt.t[-1]),
    }


def _ns_test(mult) -> float:
    """|m| - 1 of the complex multiplier nearest the unit circle (NaN if none)."""
    cplx = _complex(mult)
    if not np.any(cplx):
        return math.nan
    mod = np.abs(mult[cplx])
    return float(mod[np.argmin(np.abs(mod - 1.0))] - 1.0)


def _changed(kind, a: _Point, b: _Point, ta, tb) -> bool:
    if kind == "grazing":
        return a.crossings != b.crossings and np.isfinite(ta) and np.isfinite(tb)
    if kind == "neimark-sacker":
        oa, ca = _complex_outside(a.mult)
        ob, cb = _complex_outside(b.mult)
        return ca == cb and ca > 0 and oa != ob and np.isfinite(ta) and np.isfinite(tb)
    # |det| below 1e-10 is round-off (a degenerate branch, as in a linear system)
    return np.sign(ta) != np.sign(tb) and min(abs(ta), abs(tb)) > 1e-10


def _critical(kind, mult):
    if kind == "grazing":
        return mult[0]  # the largest: whose stability the grazing may change
    if kind in ("fold", "turn"):
        return mult[np.argmin(np.abs(mult - 1.0))]
    if kind == "period-doubling":
        return mult[np.argmin(np.abs(mult + 1.0))]
    cplx = np.abs(mult.imag) > 1e-9
    cand = mult[cplx] if np.any(cplx) else mult
    return cand[np.argmin(np.abs(np.abs(cand) - 1.0))]


#: a located test-function zero counts as a bifurcation only if its critical
#: multiplier is this close to +1, -1 or the unit circle; otherwise the test
#: function jumped there (the switched law's Jacobian changes discontinuously
#: when an RK stage crosses the kink) and the point is counted as a jump
CRITICAL_TOL = 1e-3


def _target(kind: str, mult) -> complex:
    """Where the critical multiplier sits at a bifurcation of this kind."""
    if kind in ("fold", "turn"):
        return 1.0
    if kind == "period-doubling":
        return -1.0
    m = _critical(kind, mult)
    return m / abs(m) if m != 0 else 1.0


def _is_crossing(kind: str, mult) -> bool:
    m = _critical(kind, mult)
    if kind == "fold":
        return abs(m - 1.0) < CRITICAL_TOL
    if kind == "period-doubling":
        return abs(m + 1.0) < CRITICAL_TOL
    return abs(abs(m) - 1.0) < CRITICAL_TOL and abs(m.imag) > 1e-9


def _locate(prob: _Problem, kind: str, a: _Point, ds: float, fa: float, fb: float):
    """The zero of test `kind` between a (sigma = 0) and sigma = ds (Illinois)."""
    lo, hi, flo, fhi = 0.0, ds, fa, fb
    best = None
    side = 0
    for it in range(40):
        sig = hi - fhi * (hi - lo) / (fhi - flo) if fhi != flo else 0.5 * (lo + hi)
        if not (min(lo, hi) < sig < max(lo, hi)):
            sig = 0.5 * (lo + hi)
        res = prob.correct(a.X + sig * a.t, a.t, a.X, sig)
        if res is None:
            sig = 0.5 * (lo + hi)
            res = prob.correct(a.X + sig * a.t, a.t, a.X, sig)
            if res is None:
                return best
        pt = res[0]
        f = _tests(pt)[kind]
        best = pt
        far = abs(_critical(kind, pt.mult) - _target(kind, pt.mult)) > 0.05
        if kind not in ("turn", "grazing") and it >= 5 and far:
            return pt  # converging on a jump of the test function, not a zero
        if not np.isfinite(f) or f == 0.0:
            return pt
        if np.sign(f) == np.sign(fhi):
            hi, fhi = sig, f
            if side == 1:
                flo *= 0.5
            side = 1
        else:
            lo, flo = sig, f
            if side == -1:
                fhi *= 0.5
            side = -1
        if abs(hi - lo) < prob.tol_p:
            return pt
    return best


def _stability_change(a: _Point, b: _Point) -> str:
    names = {1: "stable", 0: "neutral", -1: "unstable"}
    sa, sb = stability_code(a.mult), stability_code(b.mult)
    return f"{names[sa]}->{names[sb]}"


def _grazing_detail(a: _Point, b: _Point, turns: bool) -> str:
    """Crossings and stability on either side; whether the branch turns."""
    ma, mb = a.mult[0], b.mult[0]
    text = f"{a.crossings}->{b.crossings} crossings, {_stability_change(a, b)}"
    if stability_code(a.mult) != stability_code(b.mult):
        text += f" (|m| {abs(ma):.3f}->{abs(mb):.3f})"
    return text + (", the branch turns" if turns else "")


def _detect(prob, cfg, prev, new, ds, tests_prev, tests_new, on_bif):
    """Locate and report every test-function sign change between two points.

    A turning point of the branch (the tangent's parameter component changes
    sign) is a fold only with a multiplier at +1 there; one without, where
    the orbit's contact changes, is a non-smooth fold and is reported with
    the grazing (its detail says "the branch turns"); elsewhere it counts as
    a jump of the test function.
    """
    fold_found, grazing, turns = False, None, False
    for kind in (*BIFURCATION_TYPES, "turn"):
        fa, fb = tests_prev[kind], tests_new[kind]
        if kind == "turn":
            if fold_found or not (np.sign(fa) != np.sign(fb) and fa * fb != 0.0):
                continue
        elif not _changed(kind, prev, new, fa, fb):
            continue
        if kind in ("neimark-sacker", "grazing"):
            fb = fb if np.sign(fb) != np.sign(fa) else -fa
        loc = _locate(prob, kind, prev, ds, fa, fb)
        if loc is None or not cfg.lo <= prob.value(loc.X) <= cfg.hi:
            continue
        if kind == "grazing":
            grazing = _Bif(kind, -1, prob, loc, prev, new)
        elif kind == "turn" and _is_crossing("fold", loc.mult):
            on_bif(_Bif("fold", -1, prob, loc, prev, new))
        elif kind == "turn" and grazing is not None:
            turns = True
        elif kind != "turn" and _is_crossing(kind, loc.mult):
            on_bif(_Bif(kind, -1, prob, loc, prev, new))
            fold_found |= kind == "fold"
        else:
            on_bif(_Bif("jump", -1, prob, loc, prev, new))
    if grazing is not None:
        grazing.detail = _grazing_detail(prev, new, turns)
        on_bif(grazing)


@dataclasses.dataclass
class _Settings:
    lo: float
    hi: float
    ds: float
    ds_min: float
    ds_max: float
    max_points: int


def _trace(prob: _Problem, first: _Point, cfg: _Settings, on_bif):
    """Continue from `first` until the parameter leaves [lo, hi] (or limits).

    Returns the points inside the range and why the branch ended: "left the
    range", "max_points", "state beyond MAX_NORM" or "corrector failed (step
    below ds_min)" (with the switched law, typically where the orbit starts or
    stops touching the stator: a grazing, border-collision point where the map
    is not differentiable).
    """
    pts = [first]
    ds = cfg.ds
    prev = first
    tests_prev = _tests(first)
    reason = "max_points"
    while len(pts) < cfg.max_points:
        res = prob.correct(prev.X + ds * prev.t, prev.t, prev.X, ds)
        ok = res is not None
        if ok:
            new, iters = res
            jump = np.linalg.norm(new.X - (prev.X + ds * prev.t))
            ok = jump < 0.5 * ds and new.t @ prev.t > 0.5
        if not ok:
            ds *= 0.5
            if ds < cfg.ds_min:
                reason = "corrector failed (step below ds_min)"
                break
            continue
        p_new = prob.value(new.X)
        tests_new = _tests(new)
        _detect(prob, cfg, prev, new, ds, tests_prev, tests_new, on_bif)
        pts.append(new)
        prev, tests_prev = new, tests_new
        if not cfg.lo <= p_new <= cfg.hi:
            reason = "left the range"
            break
        if np.max(np.abs(new.X[:-1])) > MAX_NORM:
            reason = "state beyond MAX_NORM"
            break
        if iters <= 4:
            ds = min(ds * 1.5, cfg.ds_max)
        elif iters > 7:
            ds = max(ds * 0.5, cfg.ds_min)
    inside = [p for p in pts if cfg.lo <= prob.value(p.X) <= cfg.hi]
    return inside, reason


# ---------------------------------------------------------------------------
# the public function


def _steps_over(mdl, params, s, param, start, stop, steps_per_rev, spp):
    """`steps_per_rev`, or the policy's step count: the larger at the range's ends."""
    if steps_per_rev is not None:
        return check_int("steps_per_rev", steps_per_rev, minimum=1)
    ns = []
    for v in (start, stop):
        prm, sv = with_param(params, s, param, jnp.asarray(v, dtype=float))
        ns.append(resolve_steps(mdl, prm, float(sv), None, spp))
    return max(ns)


def continuation(
    params=None,
    param: str = "s",
    start: float = 1.2,
    stop: float = 1.8,
    *,
    period: int = 1,
    s: float = 1.0,
    model="lateral",
    contact="switched",
    equations: str = "printed",
    orbit=None,
    n_warmup: int = 500,
    steps_per_rev: int | None = None,
    steps_per_period: int = DEFAULT_STEPS_PER_PERIOD,
    ds: float = 0.01,
    ds_min: float = 1e-6,
    ds_max: float = 0.05,
    max_points: int = 400,
    switch: bool = True,
    max_switches: int = 4,
    switch_step: float = 0.05,
    tol: float = 1e-10,
    locate_tol: float = 1e-10,
) -> BranchResult:
    """Pseudo-arclength continuation of a period-k branch, with its bifurcations.

    Args:
        params: the model's parameters; None (default) is the model's default
            (Table 1 `Params` for the rotor).
        param: the continued parameter (default "s"): "s" or a numeric field
            of `params` (rts, mu, beta, ... ; "a" or "q" for
            `rubjax.examples.Mathieu`).
        start, stop: the parameter range, in the parameter's unit (defaults
            1.2 and 1.8); the branch starts at `start` and heads towards
            `stop`, and ends where it leaves the range. They must differ.
        period: k, in forcing periods (revolutions for the rotor); default 1.
        s: the speed ratio when `param` is not "s" (default 1.0; ignored when
            `param` is "s").
        model, contact, equations: as in `simulate` (a model instance works);
            defaults "lateral", "switched", "printed".
        orbit: the starting orbit: a `PeriodicOrbit`, a state (n_state,) as
            Newton's guess, or a `Solution` (its last sample); None starts from
            the period-k orbit that a run of `n_warmup` periods from rest
            reaches at `start` (default None).
        n_warmup: periods run from rest to find the starting orbit when
            `orbit` is None (default 500).
        steps_per_rev: fixed RK4 steps per period; None (default) uses the
            policy's count, the largest over the two ends of the range, kept
            along the branch.
        steps_per_period: the policy's steps per period of the fastest
            natural mode (default 48); used only when `steps_per_rev` is None.
        ds, ds_min, ds_max: initial, smallest and largest arclength step, in
            the scaled unknowns (state / scale, parameter / |stop - start|);
            defaults 0.01, 1e-6 and 0.05.
            In RTS the torsional model's mean twist (scaled by 1 µm / a) moves
            by tens of units over the range: use ds_max ~ 1 there.
        max_points: the most points per branch (default 400, >= 2).
        switch: at each period doubling, continue the period-2k branch too
            (default True).
        max_switches: the most switched branches (a cascade stops there);
            default 4.
        switch_step: the first step onto a switched branch (scaled state);
            default 0.05.
        tol: Newton's step tolerance (scaled unknowns); default 1e-10.
        locate_tol: how closely a bifurcation is located, relative to
            |stop - start| (default 1e-10).

    Returns:
        A `BranchResult` (save it with `.save("branches.npz")`).
    """
    period, max_points = _checked(start, stop, period, max_points)
    mdl = make_model(model, contact, equations)
    params = model_params(mdl, params)
    check_param_name(params, param)
    s0 = float(start) if param == "s" else float(s)
    n_steps = _steps_over(
        mdl, params, s0, param, start, stop, steps_per_rev, steps_per_period
    )
    prm0, sv0 = with_param(params, s0, param, jnp.asarray(float(start)))
    po = _start_orbit(mdl, prm0, float(sv0), orbit, period, n_warmup, n_steps)
    c0 = mdl.coefficients(prm0, jnp.asarray(float(sv0)))
    scale = jnp.asarray(mdl.scales(c0), dtype=float)
    p_scale = abs(float(stop) - float(start))
    # one problem per period, its Jacobian compiled on first use
    problem = functools.cache(
        lambda k: _Problem(
            mdl, params, s0, param, p_scale, scale, n_steps, k, tol, locate_tol
        )
    )
    prob = problem(period)
    first = _first_point(prob, po.state, start, stop)
    cfg = _settings(start, stop, ds, ds_min, ds_max, max_points)
    run = _continue_branches(
        problem, prob, first, cfg, switch, max_switches, switch_step
    )
    protocol = {
        "kind": "pseudo-arclength continuation",
        "param": param,
        "start": float(start),
        "stop": float(stop),
        "s": s0,
        "period": int(period),
        "steps_per_rev": int(n_steps),
        "n_warmup": int(n_warmup),
        "ds": float(ds),
        "ds_max": float(ds_max),
        "tol": float(tol),
        "locate_tol": float(locate_tol),
        "unit_tol": UNIT_TOL,
        "critical_tol": CRITICAL_TOL,
        "test_function_jumps": int(run.jumps),
        "branch_ends": run.ends,
    }
    return _assemble(mdl, params, param, period, run.branches, run.bifs, protocol)


def _checked(start, stop, period, max_points) -> tuple[int, int]:
    """Check the range and the counts; returns `(period, max_points)` as ints."""
    check_real("start", start)
    check_real("stop", stop)
    if start == stop:
        raise ValueError("'start' and 'stop' must differ")
    period = check_int("period", period, minimum=1)
    return period, check_int("max_points", max_points, minimum=2)


def _settings(start, stop, ds, ds_min, ds_max, max_points) -> _Settings:
    """The parameter range (widened by round-off) and the arclength steps."""
    lo, hi = sorted((float(start), float(stop)))
    margin = 1e-9 * abs(float(stop) - float(start))
    return _Settings(lo - margin, hi + margin, ds, ds_min, ds_max, max_points)


def _first_point(prob: _Problem, state, start, stop) -> _Point:
    """The first point: the orbit `state` (SI) at `start`, heading to `stop`."""
    X0 = np.append(
        np.asarray(state) / np.asarray(prob.scale), float(start) / prob.p_scale
    )
    _, J, _, _ = prob.eval(X0)
    t0 = np.linalg.svd(J)[2][-1]  # the null vector of [F_z, F_p]
    direction = 1.0 if stop > start else -1.0
    if t0[-1] * direction < 0:
        t0 = -t0
    return prob.point(X0, t0)


@dataclasses.dataclass
class _Run:
    """What a continuation found, branch by branch, in the order traced."""

    #: (branch index, its problem, its points)
    branches: list[tuple[int, _Problem, list[_Point]]] = dataclasses.field(
        default_factory=list
    )
    #: each located bifurcation, in the order found
    bifs: list[_Bif] = dataclasses.field(default_factory=list)
    #: how each branch ended (the protocol's "branch_ends")
    ends: list[dict] = dataclasses.field(default_factory=list)
    #: test-function zeros that were jumps of the switched law, not bifurcations
    jumps: int = 0
    #: branches switched onto so far
    n_switched: int = 0


def _continue_branches(
    problem, prob: _Problem, first: _Point, cfg: _Settings, switch, max_switches, step
) -> _Run:
    """Trace the branch of `prob` from `first`, then every branch switched onto.

    `problem(k)` gives the period-k problem. At each period doubling (with
    `switch`, up to `max_switches` in all) the period-2k branch starts a
    `step` along the multiplier -1's eigenvector and is queued; branches are
    numbered in the order they are found.
    """
    run = _Run()
    queue = [(prob, first, 0)]
    while queue:
        prob, head, bid = queue.pop(0)
        for pt in _record_branch(run, prob, head, bid, cfg):
            if not switch or run.n_switched >= max_switches:
                break
            prob2 = problem(2 * prob.k)
            new = _switch(pt, prob, prob2, step)
            if new is not None:
                run.n_switched += 1
                queue.append((prob2, new, run.n_switched))
    return run


def _record_branch(run: _Run, prob: _Problem, first: _Point, bid: int, cfg):
    """Trace one branch into `run`; returns its period-doubling points, in order."""
    found: list[_Bif] = []
    pts, reason = _trace(prob, first, cfg, found.append)
    run.branches.append((bid, prob, pts))
    last = prob.value(pts[-1].X) if pts else None
    run.ends.append(
        {"branch": bid, "period": prob.k, "end": reason, "last_value": last}
    )
    run.jumps += sum(b.kind == "jump" for b in found)
    found = [dataclasses.replace(b, branch=bid) for b in found if b.kind != "jump"]
    run.bifs.extend(found)
    return [b.pt for b in found if b.kind == "period-doubling"]


def _start_orbit(mdl, params, s, orbit, period, n_warmup, n_steps):
    from .shooting import PeriodicOrbit

    if isinstance(orbit, PeriodicOrbit):
        if orbit.period != period:
            raise ValueError(
                f"the starting orbit has period {orbit.period}, not {period}"
            )
        guess = orbit.state
    else:
        guess = orbit
    po = periodic_orbit(
        params,
        s,
        model=mdl,
        period=period,
        y0=guess,
        n_warmup=n_warmup,
        steps_per_rev=n_steps,
        record=False,
    )
    # The branch runs on map_and_jacobian: the start's programs (a few
    # hundred MB each on XLA:CPU) are not run again.
    release_programs(warmup, shoot_lanes, refined_monodromy)
    return po


def _switch(pt: _Point, prob: _Problem, prob2: _Problem, step: float):
    """The first point of the period-2k branch from a period doubling at `pt`."""
    ev, vec = np.linalg.eig(pt.mono)
    i = int(np.argmin(np.abs(ev + 1.0)))
    v = np.real(vec[:, i])
    v /= np.linalg.norm(v)
    t = np.append(v, 0.0)
    for h in (step, step / 4, step / 16):
        res = prob2.correct(pt.X + h * t, t, pt.X, h)
        if res is None:
            continue
        new = res[0]
        # not the period-k orbit again: the two halves of a period-2k orbit differ
        half = new.ends[prob.k - 1] / np.asarray(prob.scale)
        if np.max(np.abs(half - new.X[:-1])) > 0.1 * h:
            return new
    return None


def _assemble(mdl, params, param, period, branches, bifs, protocol):
    ns = mdl.n_state
    rows = [(bid, prob, p) for bid, prob, pts in branches for p in pts]
    k_max = max([prob.k for _, prob, _ in rows] or [period])
    n = len(rows)
    values = np.array([prob.value(p.X) for _, prob, p in rows], dtype=float)
    state = np.array([prob.state(p.X) for _, prob, p in rows]).reshape(n, ns)
    points = np.full((n, k_max, ns), np.nan)
    for i, (_, prob, p) in enumerate(rows):
        points[i, : prob.k] = p.ends
    mult = np.array([p.mult for _, _, p in rows], dtype=complex).reshape(n, ns)
    stab = np.array([stability_code(p.mult) for _, _, p in rows], dtype=np.int64)
    branch = np.array([b for b, _, _ in rows], dtype=np.int64)
    per = np.array([prob.k for _, prob, _ in rows], dtype=np.int64)
    crossings = np.array([p.crossings for _, _, p in rows], dtype=np.int64)
    meta = _io.metadata(params, model=mdl, method=FixedStep(), protocol=protocol)
    return BranchResult(
        param=param,
        values=values,
        state=state,
        points=points,
        multipliers=mult,
        stability=stab,
        branch=branch,
        period=per,
        state_names=tuple(mdl.state_names),
        meta=meta,
        crossings=crossings,
        **_bif_arrays(mdl, bifs),
    )


def _bif_arrays(mdl, bifs: list[_Bif]) -> dict[str, np.ndarray]:
    """The `bif_*` fields of a `BranchResult`, each bifurcation step-checked."""
    # The branch is done: its programs (a few hundred MB each on XLA:CPU)
    # are released before the step checks load theirs.
    release_programs(map_and_jacobian, contact_profile)
    checks = [_step_check(mdl, b) for b in bifs]
    bifs, checks = _folds_at_grazings(bifs, checks)
    m, ns = len(bifs), mdl.n_state
    return {
        "bif_param": np.array([b.prob.value(b.pt.X) for b in bifs], dtype=float),
        "bif_type": np.array([b.kind for b in bifs], dtype="U16"),
        "bif_branch": np.array([b.branch for b in bifs], dtype=np.int64),
        "bif_state": np.array([b.prob.state(b.pt.X) for b in bifs]).reshape(m, ns),
        "bif_multiplier": np.array(
            [_critical(b.kind, b.pt.mult) for b in bifs], dtype=complex
        ).reshape(m),
        "bif_smooth": np.array(
            [
                b.kind != "grazing"
                and _is_crossing(b.kind, b.pt.mult)
                and not ch > FOLD_CHECK_TOL
                for b, (ch, _) in zip(bifs, checks, strict=True)
            ],
            dtype=bool,
        ),
        "bif_crossings": np.array(
            [(b.before.crossings, b.after.crossings) for b in bifs], dtype=np.int64
        ).reshape(m, 2),
        "bif_detail": np.array(
            [b.detail or _stability_change(b.before, b.after) for b in bifs],
            dtype="U96",
        ),
        "bif_step_change": np.array([c[0] for c in checks], dtype=float),
        "bif_param_shift": np.array([c[1] for c in checks], dtype=float),
    }


#: a located fold whose multiplier +1 moves by more than this at twice the
#: steps is not a converged fold of the flow: a turning point where the
#: orbit grazes (within a step, or at a located grazing next to it)
FOLD_CHECK_TOL = 1e-2


def _folds_at_grazings(bifs: list[_Bif], checks):
    """Folds that fail their step check next to a grazing on the same branch
    (within 1e-3 of the range) become that grazing's "the branch turns";
    ones with no grazing near say in their detail that they failed it."""
    keep, kept_checks = [], []
    for b, ch in zip(bifs, checks, strict=True):
        if b.kind == "fold" and ch[0] > FOLD_CHECK_TOL:
            near = [
                g
                for g in bifs
                if g.kind == "grazing"
                and g.branch == b.branch
                and abs(g.prob.value(g.pt.X) - b.prob.value(b.pt.X))
                <= 1e-3 * b.prob.p_scale
            ]
            if near:
                if not near[0].detail.endswith("the branch turns"):
                    near[0].detail += ", the branch turns"
                continue
            b.detail = (
                f"{_stability_change(b.before, b.after)}; not converged: the "
                f"multiplier moves by {ch[0]:.2g} at twice the steps"
            )
        keep.append(b)
        kept_checks.append(ch)
    return keep, kept_checks


def _measure(kind: str, m: complex) -> float:
    """What the test function watches of the critical multiplier."""
    return abs(m) if kind == "neimark-sacker" else m.real


def _step_check(mdl, b: _Bif) -> tuple[float, float]:
    """(change of the critical multiplier at twice the steps, the parameter
    shift it implies); NaNs for a grazing, whose place the orbit fixes."""
    if b.kind == "grazing":
        return math.nan, math.nan
    prob, value = b.prob, b.prob.value(b.pt.X)
    prm, sv = with_param(prob.params, prob.s, prob.param, jnp.asarray(value))
    c = mdl.coefficients(prm, sv)
    where = f"at the {b.kind} at {prob.param} = {value:.7g}"
    # The doubled map's program is loaded on a trimmed heap and released
    # after: one period's program is run once, and held by no one after.
    trim_heap()
    check = check_steps(
        mdl, c, prob.state(b.pt.X), prob.n_steps, prob.k, b.pt.mult, where=where
    )
    release_programs(refined_monodromy)
    crit = _critical(b.kind, b.pt.mult)
    doubled = check.doubled[np.argmin(np.abs(check.doubled - crit))]
    change = _measure(b.kind, doubled) - _measure(b.kind, crit)
    dp = prob.value(b.after.X) - prob.value(b.before.X)
    dm = _measure(b.kind, _critical(b.kind, b.after.mult)) - _measure(
        b.kind, _critical(b.kind, b.before.mult)
    )
    shift = -change * dp / dm if dm != 0 and dp != 0 else math.nan
    return float(abs(doubled - crit)), float(shift)
