"""Two-parameter continuation: curves of folds, period doublings,
Neimark-Sacker points and grazings, with the codimension-two points met.

A bifurcation located on a branch in the first parameter p1
(`rubjax.continuation`) is a point of a curve in the (p1, p2) plane. The
curve is followed in slices of the second parameter: at each new p2 the
branch is continued in p1 over a window around the curve's predicted
position (extrapolated from its last two points), and the same kind of
bifurcation is located there again, by the same test functions and the same
locator as on a branch, on the same compiled map (the parameters are traced,
so a new p2 compiles nothing). The window starts on the side of the
bifurcation that the branch came from, so a fold, where the orbit exists on
one side only, is found too: the window's branch turns there.

Slicing in p2 follows a curve as far as it is a graph over p2. Where it
stops being one, a codimension-two point is near, and the curve's end says
which (`curve_end`):

- "cusp": a fold curve's window held two folds that drew together and then
  none: the two fold curves meet (the cusp), at about the mean of their
  last positions;
- "grazing": the bifurcation was lost where the orbit's contact changed (a
  grazing in the window, or the crossings of the contact switch differing
  across it): a curve ending at a grazing;
- "pd-ns": a period-doubling curve where the complex pair of the other
  multipliers reaches the unit circle (the Neimark-Sacker test changes sign
  along the curve; a codimension-two point where the two curves meet, and
  the curve goes on), or a Neimark-Sacker curve whose pair turns real at -1;
- "range": the range of either parameter was left; "lost": none of these
  (the bifurcation not found again, the step in p2 halved `MAX_HALVINGS`
  times).

Codimension-two points met inside a curve are flagged as well ("pd-ns";
"grazing" where a bifurcation curve crosses a grazing curve: the orbit's
crossings change along it), each at the slice where the flag changed, p2
interpolated linearly in the test.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

from .. import _io
from .._checks import check_int, check_real
from .._methods import FixedStep
from .._results import check_shapes, load_result, save_result
from .._runtime import release_programs
from .._sweep import Progress
from .._vector_field import make_model, model_params
from .arclength import _first_point, _Problem
from .bifset_checkpoint import BifsetStore, Curve
from .bifurcations import _Bif, _critical, _ns_test
from .continuation import _settings, _trace, continuation
from .grazing import contact_profile
from .shooting import (
    PeriodicOrbit,
    ShootingError,
    check_param_name,
    map_and_jacobian,
    with_param,
)

__all__ = ["CODIM2_TYPES", "CURVE_TYPES", "BifSet", "bifset"]

#: the curves followed
CURVE_TYPES = ("fold", "period-doubling", "neimark-sacker", "grazing")

#: the codimension-two points flagged (module docstring)
CODIM2_TYPES = ("cusp", "grazing", "pd-ns")

#: how a curve's end is recorded
END_TYPES = ("range", "cusp", "grazing", "pd-ns", "lost")


@dataclasses.dataclass(frozen=True)
class BifSet:
    """Curves of bifurcations in two parameters, and the class map under them.

    Attributes:
        names: (p1, p2), the two parameters ("s", "mu", ...).
        curve_type: (C,) str, each curve's bifurcation ("fold", ...).
        curve_period: (C,) int, the period of the orbit that bifurcates, in
            forcing periods.
        curve_end: (C, 2) str, how each curve ended towards the lower and the
            upper end of the p2 range (`END_TYPES`).
        point_curve: (N,) int, the curve of each point.
        point_p1, point_p2: (N,) the bifurcation's parameters, each in its
            own unit.
        point_state: (N, n_state) the orbit there (SI).
        point_multiplier: (N,) complex, the critical multiplier there (for a
            grazing, the largest).
        point_crossings: (N, 2) int, the orbit's crossings of the contact
            switch per period just below and just above the point's p1 (they
            differ at a grazing).
        codim2_type: (M,) str, `CODIM2_TYPES`; codim2_curve (M,) int;
            codim2_p1, codim2_p2 (M,) float: where each was met.
        class_map: the brute-force map (`rubjax._attractors.classmap`), or
            None.
        meta: parameters, model, protocol (JSON-ready).
    """

    names: tuple[str, str]
    curve_type: np.ndarray
    curve_period: np.ndarray
    curve_end: np.ndarray
    point_curve: np.ndarray
    point_p1: np.ndarray
    point_p2: np.ndarray
    point_state: np.ndarray
    point_multiplier: np.ndarray
    point_crossings: np.ndarray
    codim2_type: np.ndarray
    codim2_curve: np.ndarray
    codim2_p1: np.ndarray
    codim2_p2: np.ndarray
    meta: dict
    class_map: object | None = None

    def curve(self, i: int) -> dict[str, np.ndarray]:
        """The points of curve `i` (ordered by p2): `p1`, `p2`, `state`,
        `multiplier`, `crossings`."""
        m = self.point_curve == i
        order = np.argsort(self.point_p2[m], kind="stable")
        return {
            "p1": self.point_p1[m][order],
            "p2": self.point_p2[m][order],
            "state": self.point_state[m][order],
            "multiplier": self.point_multiplier[m][order],
            "crossings": self.point_crossings[m][order],
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays `save` writes (complex split into `_re`/`_im`)."""
        out = {
            "names": np.asarray(self.names, dtype="U16"),
            "curve_type": np.asarray(self.curve_type, dtype="U16"),
            "curve_period": self.curve_period.astype(np.int64),
            "curve_end": np.asarray(self.curve_end, dtype="U16").reshape(-1, 2),
            "point_curve": self.point_curve.astype(np.int64),
            "point_p1": self.point_p1.astype(float),
            "point_p2": self.point_p2.astype(float),
            "point_state": self.point_state.astype(float),
            "point_multiplier_re": self.point_multiplier.real.copy(),
            "point_multiplier_im": self.point_multiplier.imag.copy(),
            "point_crossings": self.point_crossings.astype(np.int64).reshape(-1, 2),
            "codim2_type": np.asarray(self.codim2_type, dtype="U16"),
            "codim2_curve": self.codim2_curve.astype(np.int64),
            "codim2_p1": self.codim2_p1.astype(float),
            "codim2_p2": self.codim2_p2.astype(float),
        }
        if self.class_map is not None:
            out.update(self.class_map.arrays())
        return out

    def save(self, path):
        """Write `bifset.npz` (numbers and unicode strings, JSON `meta`),
        atomically; returns the path."""
        return save_result(path, self.meta, self.arrays(), kind="bifset", strings=True)

    @classmethod
    def load(cls, path) -> BifSet:
        """Read a file written by `save` (never unpickles; checks shapes)."""
        arrays, meta = load_result(path, _FILE_ARRAYS, kind="bifset")
        _check_file(str(path), arrays)
        cmap = None
        if "map_code" in arrays:
            from .classmap import ClassMap

            cmap = ClassMap.from_arrays(arrays, meta.get("class_map", {}))
        # every array field is stored under its own name, but the names
        # (a tuple) and the multiplier (split into real and imaginary parts)
        plain = {k: arrays[k] for k in _FILE_ARRAYS if k in _FIELDS}
        return cls(
            names=tuple(str(n) for n in arrays["names"]),
            point_multiplier=arrays["point_multiplier_re"]
            + 1j * arrays["point_multiplier_im"],
            meta=meta,
            class_map=cmap,
            **plain,
        )


_FILE_ARRAYS = (
    "names",
    "curve_type",
    "curve_period",
    "curve_end",
    "point_curve",
    "point_p1",
    "point_p2",
    "point_state",
    "point_multiplier_re",
    "point_multiplier_im",
    "point_crossings",
    "codim2_type",
    "codim2_curve",
    "codim2_p1",
    "codim2_p2",
)


_FIELDS = {f.name for f in dataclasses.fields(BifSet)} - {"names", "point_multiplier"}


def _check_file(where: str, arrays: dict) -> None:
    c, n, m = (arrays[k].shape[0] for k in ("curve_type", "point_p1", "codim2_type"))
    ns = arrays["point_state"].shape[-1] if arrays["point_state"].ndim == 2 else -1
    check_shapes(
        where,
        arrays,
        {
            "names": (2,),
            "curve_period": (c,),
            "curve_end": (c, 2),
            "point_curve": (n,),
            "point_p2": (n,),
            "point_state": (n, ns),
            "point_multiplier_re": (n,),
            "point_multiplier_im": (n,),
            "point_crossings": (n, 2),
            "codim2_curve": (m,),
            "codim2_p1": (m,),
            "codim2_p2": (m,),
        },
    )
    for key in ("curve_type", "curve_end", "codim2_type", "names"):
        if arrays[key].dtype.kind != "U":
            raise ValueError(f"{where!r}: {key!r} is not a string array")


# ---------------------------------------------------------------------------
# one curve


@dataclasses.dataclass
class _CurvePoint:
    p1: float
    p2: float
    bif: _Bif
    n_same: int  # bifurcations of this kind in the window (2 near a cusp)


@dataclasses.dataclass
class _Slicer:
    """What a curve's slices share: the names, the problems (one per period
    and value of p2, all on one compiled map) and the settings."""

    names: tuple[str, str]
    p1_range: tuple[float, float]
    problem: Callable  # (k, p2) -> _Problem
    window_min: float
    n_state: int
    max_window_points: int = 40

    def locate(self, kind, k, p2, guess, p1_from, p1_to, near):
        """Continue the period-k branch at p2 from `p1_from` (Newton from the
        state `guess`) towards `p1_to`; the located bifurcations of `kind`,
        those nearest `near` first, and the grazings met."""
        prob = self.problem(k, p2)
        X = np.append(
            np.asarray(guess) / np.asarray(prob.scale), p1_from / prob.p_scale
        )
        fixed = np.zeros_like(X)
        fixed[-1] = 1.0
        res = prob.correct(X, fixed, X, 0.0)
        if res is None:
            return [], [], "no orbit at the window's start"
        try:
            first = _first_point(prob, prob.state(res[0].X), p1_from, p1_to)
        except (ShootingError, np.linalg.LinAlgError):  # off the branch
            return [], [], "no orbit at the window's start"
        found: list[_Bif] = []
        ds = abs(p1_to - p1_from) / prob.p_scale / 3.0
        cfg = _settings(p1_from, p1_to, ds, 1e-4 * ds, 2.0 * ds, self.max_window_points)
        pts, _ = _trace(prob, first, cfg, found.append)
        same = [b for b in found if b.kind == kind]
        same.sort(key=lambda b: abs(prob.value(b.pt.X) - near))
        grazings = [b for b in found if b.kind == "grazing"]
        crossed = bool(pts) and pts[0].crossings != pts[-1].crossings
        return same, grazings, "crossings changed" if crossed else ""


def _window(curve: list[_CurvePoint], p2: float, w_min: float):
    """The predicted p1 at `p2` (linear through the curve's last two points)
    and the half-width of the window around it."""
    b = curve[-1]
    if len(curve) < 2 or curve[-2].p2 == b.p2:
        # no slope yet: a window wide enough for a curve that moves by a few
        # per cent of the p1 range over one slice
        return b.p1, 5.0 * w_min
    a = curve[-2]
    pred = b.p1 + (b.p1 - a.p1) * (p2 - b.p2) / (b.p2 - a.p2)
    return pred, max(2.0 * abs(pred - b.p1), w_min)


#: halvings of a slice's p2 step before a curve counts as lost
MAX_HALVINGS = 7


def _follow(slicer: _Slicer, seed: _CurvePoint, p2_values, k, side, report):
    """Slices of one curve from `seed` through the slices `p2_values` (moving
    away from it), each window starting on `side` (+1: above the predicted
    p1) of the curve. A slice where the bifurcation is not found is retried
    at half the step in p2 (`MAX_HALVINGS` times below the slices' spacing),
    and the step grows back by 1.5 after each success, the slices being
    points of the curve as well. (points, end, flags), flags [(type, p1, p2)].
    `report(point, n)` is told of each point found, with the number of
    `p2_values` reached so far.
    """
    kind = seed.bif.kind
    curve = [seed]
    flags: list[tuple[str, float, float]] = []
    targets = list(p2_values)[::-1]
    if not targets:
        return [], "range", flags
    full = abs(targets[-1] - seed.p2)
    step = full
    while targets:
        prev = curve[-1]
        to = targets[-1]
        p2 = (
            to
            if abs(to - prev.p2) <= step * (1 + 1e-9)
            else (prev.p2 + np.sign(to - prev.p2) * step)
        )
        new, grazings, note = _slice(slicer, curve, kind, k, p2, side)
        if new is None:
            if step < full / 2**MAX_HALVINGS:
                return curve[1:], _end_of(kind, prev, grazings, note), flags
            step /= 2
            continue
        if not slicer.p1_range[0] <= new.p1 <= slicer.p1_range[1]:
            return curve[1:], "range", flags  # left the first parameter's range
        if p2 == to:
            targets.pop()
        step = min(1.5 * step, full)
        report(new, len(p2_values) - len(targets))
        flags += _flags(kind, prev, new)
        curve.append(new)
    return curve[1:], "range", flags


def _slice(slicer: _Slicer, curve, kind, k, p2, side):
    """The curve's point at `p2` (None if not found), the grazings met and
    the window's note.

    The window starts on `side`; for all but a fold (whose orbit exists on
    one side only) it is tried from the other side too, before it is
    widened: a window that has to pass a grazing next to the bifurcation
    (where the corrector may stop) finds it from the other side.
    """
    pred, w = _window(curve, p2, slicer.window_min)
    prev = curve[-1]
    sides = (side,) if kind == "fold" else (side, -side)
    for widen, sd in ((x, y) for x in (1.0, 4.0) for y in sides):
        a, b = pred + sd * widen * w, pred - sd * widen * w
        same, grazings, note = slicer.locate(kind, k, p2, prob_state(prev), a, b, pred)
        if same:
            bif = same[0]
            return (
                _CurvePoint(bif.prob.value(bif.pt.X), float(p2), bif, len(same)),
                grazings,
                note,
            )
    return None, grazings, note


def prob_state(cp: _CurvePoint) -> np.ndarray:
    return cp.bif.prob.state(cp.bif.pt.X)


def _end_of(kind, prev: _CurvePoint, grazings, note) -> str:
    if kind == "fold" and prev.n_same >= 2:
        return "cusp"
    if grazings or note == "crossings changed":
        return "grazing"
    if kind == "neimark-sacker":
        m = _critical(kind, prev.bif.pt.mult)
        if abs(np.angle(m)) > 0.9 * math.pi:
            return "pd-ns"
    return "lost"


def _flags(kind, a: _CurvePoint, b: _CurvePoint):
    """Codimension-two points met between two consecutive points of a curve."""
    out = []
    if kind == "period-doubling":
        ta, tb = _ns_test(a.bif.pt.mult), _ns_test(b.bif.pt.mult)
        if np.isfinite(ta) and np.isfinite(tb) and np.sign(ta) != np.sign(tb):
            w = ta / (ta - tb)
            out.append(("pd-ns", a.p1 + w * (b.p1 - a.p1), a.p2 + w * (b.p2 - a.p2)))
    if kind != "grazing" and a.bif.pt.crossings != b.bif.pt.crossings:
        # the curve crossed a grazing curve between the two slices
        out.append(("grazing", 0.5 * (a.p1 + b.p1), 0.5 * (a.p2 + b.p2)))
    return out


# ---------------------------------------------------------------------------
# the public function


def _check_names_and_ranges(params, names, ranges):
    if len(names) != 2 or names[0] == names[1]:
        raise ValueError(f"'params' must name two different parameters, got {names!r}")
    for name in names:
        check_param_name(params, name)
        if name not in ranges:
            raise ValueError(f"no range given for {name!r}")
        lo, hi = ranges[name]
        check_real(f"{name} start", lo)
        check_real(f"{name} stop", hi)
        if not lo < hi:
            raise ValueError(f"the range of {name!r} must have start < stop")
        if name != "s":
            from .._params import PARAM_RANGES, Params, check_param_value

            # the rotor's ranges (another model's "a" is not a disk radius)
            if name in PARAM_RANGES and isinstance(params, Params):
                check_param_value(name, lo)
                check_param_value(name, hi)
        elif lo < 0:
            raise ValueError(f"the range of 's' must lie in [0, inf), got {lo} to {hi}")


def bifset(
    params=None,
    names: tuple[str, str] = ("s", "mu"),
    ranges: dict | None = None,
    *,
    model="torsional",
    contact="switched",
    period: int = 2,
    s: float = 1.0,
    at: float | None = None,
    source: tuple[str, float] | None = None,
    kinds: tuple[str, ...] = CURVE_TYPES,
    n_slices: int = 13,
    max_switches: int = 1,
    steps_per_rev: int | None = None,
    n_warmup: int = 500,
    orbit=None,
    class_map: dict | None = None,
    progress: bool = True,
    checkpoint=None,
    resume: bool = False,
) -> BifSet:
    """Curves of bifurcations in two parameters over a brute-force class map.

    Args:
        params: base parameters (Table 1 by default).
        names: (p1, p2): the branch parameter and the second one, each "s"
            or a numeric field of `params` (default ("s", "mu")).
        ranges: {name: (start, stop)} for both, in each one's unit (default
            s 2.4-2.7, mu 0.3-0.7).
        model, contact: as in `continuation` (default the switched torsional
            model).
        period: the period of the branch continued in p1 (default 2).
        s: the speed ratio when neither name is "s".
        at: the p2 of the seed branch (default: the base parameters' value
            if inside its range, else the range's middle).
        source: (type, p1): follow only the bifurcation of that type nearest
            p1 on the seed branch (it must lie within 1e-3 of the p1 range's
            width); default: every located bifurcation of `kinds`.
        kinds: the bifurcation types followed (default all of `CURVE_TYPES`).
        n_slices: values of p2 over its range (default 13, >= 3).
        max_switches: period doublings switched at on the seed branch.
        steps_per_rev, n_warmup, orbit: as in `continuation`.
        class_map: options of the brute-force map (`nx`, `ny`, `n_rev`,
            `n_keep`), or {"skip": True} for none; default a 41 x 13 grid.
        progress: what runs, on stderr (default True): the seed branch as
            `continuation` shows it, then for each curve k of n its label and
            the slices reached (the last point found, the time left), then
            the class map's sweep and its Lyapunov exponents.
        checkpoint: optional folder; each finished piece (the seed branch,
            each curve, the class map's chunks) is saved there
            (`rubjax._attractors.bifset_checkpoint`), and with `resume=True`
            the finished pieces are loaded instead of recomputed: the result
            is the same, bit for bit, as an uninterrupted run's.
        resume: continue the run in `checkpoint` (default False); a folder
            that holds a run with other inputs is refused.

    Returns:
        A `BifSet`.
    """
    ranges = dict(ranges or {"s": (2.4, 2.7), "mu": (0.3, 0.7)})
    mdl = make_model(model, contact)
    params = model_params(mdl, params)
    names = tuple(names)
    _check_names_and_ranges(params, names, ranges)
    n_slices = check_int("n_slices", n_slices, minimum=3)
    if resume and checkpoint is None:
        raise ValueError("'resume=True' needs a checkpoint folder: pass checkpoint=...")
    p1n, p2n = names
    (lo1, hi1), (lo2, hi2) = (tuple(map(float, ranges[n])) for n in names)
    p2_0 = _seed_p2(params, s, p2n, lo2, hi2, at)
    settings = {
        "names": list(names),
        "ranges": {n: list(map(float, ranges[n])) for n in names},
        "seed_p2": p2_0,
        "period": int(period),
        "s": float(s),
        "source": None if source is None else [str(source[0]), float(source[1])],
        "kinds": [str(k) for k in kinds],
        "n_slices": int(n_slices),
        "max_switches": int(max_switches),
        "steps_per_rev": None if steps_per_rev is None else int(steps_per_rev),
        "n_warmup": int(n_warmup),
        # a method among the map's options is named by its repr
        "class_map": json.loads(json.dumps(class_map, default=repr, sort_keys=True)),
    }
    store = _store(checkpoint, params, mdl, settings, orbit, resume)
    shown = Progress(None, "bifset", enabled=progress)
    seed = None if store is None else store.seed()
    if seed is None:
        shown.note(
            f"the seed branch: period {period} in {p1n} from {lo1:g} to {hi1:g}, "
            f"at {p2n} = {p2_0:g}"
        )
        base, s_base = with_param(params, s, p2n, jnp.asarray(p2_0))
        seed = continuation(
            base,
            p1n,
            lo1,
            hi1,
            period=period,
            s=float(s_base) if p1n != "s" else 1.0,
            model=mdl,
            orbit=orbit,
            n_warmup=n_warmup,
            steps_per_rev=steps_per_rev,
            max_switches=max_switches,
            progress=Progress(None, "bifset seed", enabled=progress),
        )
        seeds = _seeds(seed, kinds, source, lo1, hi1)
        if store is not None:
            store.save_seed(seed, len(seeds))
    else:
        seeds = _seeds(seed, kinds, source, lo1, hi1)
        shown.note(f"the seed branch: from the checkpoint {store.folder}")
    slicer = _make_slicer(mdl, params, s, names, (lo1, hi1), seed)
    grid2 = np.linspace(lo2, hi2, n_slices)
    curves = []
    for i, (kind, k, p1) in enumerate(seeds):
        head = f"curve {i + 1}/{len(seeds)}: {kind} (period {k}) from {p1n} = {p1:.6g}"
        curve = None if store is None else store.curve(i)
        if curve is None:
            shown.note(head)
            label = f"bifset curve {i + 1}/{len(seeds)}"
            prog = Progress(None, label, enabled=progress, unit="slices")
            curve = _both_ways(slicer, seed, kind, k, p1, p2_0, grid2, prog)
            if store is not None:
                store.save_curve(i, curve)
        else:
            shown.note(f"{head}: from the checkpoint")
        curves.append(curve)
    # The curves' programs (a few hundred MB on XLA:CPU) are not run again:
    # the class map's is loaded without them.
    release_programs(map_and_jacobian, contact_profile)
    cmap = _class_map(params, s, mdl, names, ranges, class_map, progress, store)
    protocol = {
        "kind": "two-parameter continuation by slices",
        "names": list(names),
        "ranges": {n: list(map(float, ranges[n])) for n in names},
        "seed_p2": p2_0,
        "period": int(period),
        "n_slices": int(n_slices),
        "steps_per_rev": int(seed.meta["protocol"]["steps_per_rev"]),
        "seed_bifurcations": seed.bifurcations(),
    }
    return _assemble(mdl, params, names, curves, cmap, protocol)


def _store(checkpoint, params, mdl, settings, orbit, resume) -> BifsetStore | None:
    """The checkpoint of finished pieces (None without a folder); its
    fingerprint covers every input that determines the numbers."""
    if checkpoint is None:
        return None
    if orbit is None:
        inputs = {}
    elif isinstance(orbit, PeriodicOrbit):
        inputs = {"orbit_period": orbit.period, "orbit": np.asarray(orbit.state)}
    else:
        state = getattr(orbit, "state", orbit)  # a Solution, or a state
        inputs = {"orbit": np.asarray(state, dtype=float)}
    meta = _io.metadata(params, model=mdl, method=FixedStep(), protocol=settings)
    return BifsetStore(checkpoint, meta, inputs, resume=resume)


def _seed_p2(params, s, name, lo, hi, at) -> float:
    if at is not None:
        check_real(f"{name} (at)", at, lo=lo, hi=hi)
        return float(at)
    value = float(s) if name == "s" else float(getattr(params, name))
    return value if lo <= value <= hi else 0.5 * (lo + hi)


def _seeds(seed, kinds, source, lo1, hi1):
    """(kind, period, p1) of each bifurcation of the seed branch to follow."""
    for kind in kinds:
        if kind not in CURVE_TYPES:
            raise ValueError(
                f"unknown bifurcation type {kind!r}; expected {CURVE_TYPES}"
            )
    bifs = [
        (str(t), int(seed.period[seed.branch == b][0]), float(p))
        for t, b, p in zip(seed.bif_type, seed.bif_branch, seed.bif_param, strict=True)
        if str(t) in kinds
    ]
    if source is not None:
        kind, value = source
        near = [x for x in bifs if x[0] == kind]
        tol = 1e-3 * (hi1 - lo1)
        if not near or min(abs(x[2] - value) for x in near) > tol:
            found = ", ".join(f"{x[0]} at {x[2]:.6g}" for x in bifs) or "none"
            raise ValueError(
                f"no {kind} within {tol:.2g} of {value} on the seed branch "
                f"(found: {found})"
            )
        bifs = [min(near, key=lambda x: abs(x[2] - value))]
    return bifs


def _make_slicer(mdl, params, s, names, p1_range, seed) -> _Slicer:
    p1n, p2n = names
    n_steps = int(seed.meta["protocol"]["steps_per_rev"])
    p_scale = abs(p1_range[1] - p1_range[0])
    c0 = mdl.coefficients(*with_param(params, s, p1n, jnp.asarray(p1_range[0])))
    scale = jnp.asarray(mdl.scales(c0), dtype=float)

    @functools.cache
    def problem(k, p2):
        base, sv = with_param(params, s, p2n, jnp.asarray(float(p2)))
        s_fixed = float(sv) if p1n != "s" else 1.0
        return _Problem(
            mdl, base, s_fixed, p1n, p_scale, scale, n_steps, k, 1e-10, 1e-10
        )

    return _Slicer(names, p1_range, problem, 2e-3 * p_scale, mdl.n_state)


def _start_of(seed, kind, k, p1, w_min):
    """A point of the seed branch (period k) next to the bifurcation at p1,
    at least `w_min` away from it: (its p1, its state)."""
    on = np.flatnonzero(seed.period == k)
    d = np.abs(seed.values[on] - p1)
    ok = on[d >= w_min]
    j = ok[np.argmin(np.abs(seed.values[ok] - p1))] if ok.size else on[np.argmax(d)]
    return float(seed.values[j]), seed.state[j]


def _both_ways(
    slicer: _Slicer, seed, kind, k, p1, p2_0, grid2, prog: Progress
) -> Curve:
    """The curve through (p1, p2_0): located again at p2_0 from the seed
    branch's neighbouring point, then followed down and up the p2 range.

    `prog` counts the slices reached, of the p2 values on the way (p2_0 and
    those of `grid2` below and above it), with the last point found.
    """
    eps = 1e-12 * max(1.0, abs(p2_0))
    up = [float(v) for v in grid2 if v > p2_0 + eps]
    down = [float(v) for v in grid2[::-1] if v < p2_0 - eps]
    prog.total = 1 + len(down) + len(up)
    prog.total_work = float(prog.total)
    p1n, p2n = slicer.names
    reached = [0]  # the slices reached so far

    def reporter(base):
        def report(cp: _CurvePoint, n: int) -> None:
            reached[0] = base + n
            at = f"{p2n} = {cp.p2:.6g}, {p1n} = {cp.p1:.8g}"
            prog.update(base + n, base + n, detail=at)

        return report

    v0, state0 = _start_of(seed, kind, k, p1, slicer.window_min)
    side = 1.0 if v0 >= p1 else -1.0
    same, _, _ = slicer.locate(kind, k, p2_0, state0, v0, 2 * p1 - v0, p1)
    if not same:
        prog.update(0, prog.total_work, final=True, detail=f"not found at {p2n}")
        return _curve(kind, k, [], ("lost", "lost"), [], slicer.n_state)
    b = same[0]
    first = _CurvePoint(b.prob.value(b.pt.X), float(p2_0), b, len(same))
    reporter(0)(first, 1)
    pts_d, end_d, flags_d = _follow(slicer, first, down, k, side, reporter(1))
    report_up = reporter(1 + len(down))
    pts_u, end_u, flags_u = _follow(slicer, first, up, k, side, report_up)
    pts = [*pts_d[::-1], first, *pts_u]
    ends = f"{len(pts)} points, ends: {end_d} / {end_u}"
    prog.update(reached[0], prog.total_work, final=True, detail=ends)
    return _curve(kind, k, pts, (end_d, end_u), flags_d + flags_u, slicer.n_state)


def _curve(kind, k, pts: list[_CurvePoint], end, flags, ns: int) -> Curve:
    """The finished curve as it is kept (and checkpointed): plain arrays."""
    return Curve(
        kind=kind,
        k=int(k),
        end=tuple(end),
        flags=tuple(flags),
        p1=np.array([cp.p1 for cp in pts], dtype=float),
        p2=np.array([cp.p2 for cp in pts], dtype=float),
        state=np.array([prob_state(cp) for cp in pts]).reshape(-1, ns),
        multiplier=np.array(
            [_critical(cp.bif.kind, cp.bif.pt.mult) for cp in pts], dtype=complex
        ),
        crossings=np.array([_sides(cp.bif) for cp in pts], dtype=np.int64).reshape(
            -1, 2
        ),
    )


def _sides(b: _Bif) -> tuple[int, int]:
    """The crossings (below, above) the bifurcation's p1."""
    lo, hi = b.before, b.after
    if b.prob.value(lo.X) > b.prob.value(hi.X):
        lo, hi = hi, lo
    return lo.crossings, hi.crossings


def _class_map(params, s, mdl, names, ranges, options, progress, store):
    options = dict(options or {})
    if options.pop("skip", False):
        return None
    from .classmap import class_map

    nx, ny = int(options.pop("nx", 41)), int(options.pop("ny", 13))
    over = {
        n: np.linspace(*map(float, ranges[n]), m)
        for n, m in zip(names, (nx, ny), strict=True)
    }
    if "s" not in names:
        options.setdefault("s", float(s))
    if store is not None:
        # the sweep's own checkpoint: resumed if it was begun (the bifset's
        # fingerprint has been checked already)
        options.update(checkpoint=store.class_map_folder, resume=True)
    Progress(None, "bifset", enabled=progress).note(
        f"class map {nx} x {ny}: {nx * ny} points from rest, then their "
        "Lyapunov exponents"
    )
    shown = Progress(nx * ny, "bifset class map", enabled=progress)
    return class_map(params, over, model=mdl, progress=shown, **options)


def _assemble(mdl, params, names, curves: list[Curve], cmap, protocol) -> BifSet:
    ns = mdl.n_state
    codim2 = [(t, i, p1, p2) for i, c in enumerate(curves) for t, p1, p2 in c.flags]
    for i, c in enumerate(curves):
        for end, j in zip(c.end, (0, -1), strict=True):
            if end in CODIM2_TYPES and c.p1.size:
                codim2.append((end, i, float(c.p1[j]), float(c.p2[j])))
    meta = _io.metadata(params, model=mdl, method=FixedStep(), protocol=protocol)
    if cmap is not None:
        meta["class_map"] = cmap.meta

    def stacked(key, dtype, width=()):  # the curves' points, one after another
        parts = [np.asarray(getattr(c, key), dtype).reshape(-1, *width) for c in curves]
        return np.concatenate([*parts, np.zeros((0, *width), dtype)])

    return BifSet(
        names=tuple(names),
        curve_type=np.array([c.kind for c in curves], dtype="U16"),
        curve_period=np.array([c.k for c in curves], dtype=np.int64),
        curve_end=np.array([c.end for c in curves], dtype="U16").reshape(-1, 2),
        point_curve=np.array(
            [i for i, c in enumerate(curves) for _ in range(c.p1.size)],
            dtype=np.int64,
        ),
        point_p1=stacked("p1", float),
        point_p2=stacked("p2", float),
        point_state=stacked("state", float, (ns,)),
        point_multiplier=stacked("multiplier", complex),
        point_crossings=stacked("crossings", np.int64, (2,)),
        codim2_type=np.array([x[0] for x in codim2], dtype="U16"),
        codim2_curve=np.array([x[1] for x in codim2], dtype=np.int64),
        codim2_p1=np.array([x[2] for x in codim2], dtype=float),
        codim2_p2=np.array([x[3] for x in codim2], dtype=float),
        meta=meta,
        class_map=cmap,
    )
