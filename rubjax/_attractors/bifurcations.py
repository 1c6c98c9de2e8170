"""Bifurcations on a continued branch: test functions, detection, location,
classification and the step check.

The test functions of a point (`_tests`): det(F_z) = prod(m_i - 1) for a fold,
det(F_z + 2 I) = prod(m_i + 1) for a period doubling, |m| - 1 of the complex
pair nearest the unit circle for a Neimark-Sacker point, the switching
function at the orbit's extremum nearest zero for a grazing, and the tangent's
parameter component for a turning point. `_detect` finds their sign changes
between two points of a branch, `_locate` each zero (Illinois on the
arclength, every trial point corrected back onto the branch), and
`_is_crossing` tells a bifurcation from a jump of a test function (whose
critical multiplier is not at +1, -1 or the unit circle). `_bif_arrays`
re-solves every located point at twice the steps (`_step_check`) and gives
the `bif_*` arrays of a `BranchResult`.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from .._runtime import release_programs, trim_heap
from .arclength import _Point, _Problem
from .convergence import check_steps, refined_monodromy
from .grazing import contact_profile
from .shooting import UNIT_TOL, map_and_jacobian, stability_code, with_param

__all__ = ["BIFURCATION_TYPES", "CRITICAL_TOL", "FOLD_CHECK_TOL"]


BIFURCATION_TYPES = ("fold", "period-doubling", "neimark-sacker", "grazing")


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
