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

Where the parts are: this module runs the continuation (the public function,
the predictor-corrector loop with its step control, branch switching, the
result's assembly); `arclength.py` holds one branch's fixed-point problem and
its corrector, `bifurcations.py` the test functions and the detection,
location, classification and step check of bifurcations, `branch_result.py`
the `BranchResult` and its file format.
"""

from __future__ import annotations

import dataclasses
import functools

import jax.numpy as jnp
import numpy as np

from .. import _io
from .._checks import check_int, check_real
from .._methods import FixedStep
from .._runtime import release_programs
from .._step_policy import DEFAULT_STEPS_PER_PERIOD, resolve_steps
from .._sweep import Progress
from .._vector_field import make_model, model_params
from .arclength import _first_point, _Point, _Problem
from .bifurcations import (
    CRITICAL_TOL,
    _Bif,
    _bif_arrays,
    _detect,
    _tests,
)
from .branch_result import BranchResult
from .convergence import refined_monodromy
from .lane_newton import shoot_lanes
from .shooting import (
    UNIT_TOL,
    PeriodicOrbit,
    check_param_name,
    periodic_orbit,
    stability_code,
    warmup,
    with_param,
)

__all__ = ["continuation"]


#: a branch ends where its scaled state exceeds this (10 mm for the rotor)
MAX_NORM = 1e4


@dataclasses.dataclass
class _Settings:
    lo: float
    hi: float
    ds: float
    ds_min: float
    ds_max: float
    max_points: int


def _trace(prob: _Problem, first: _Point, cfg: _Settings, on_bif, on_point=None):
    """Continue from `first` until the parameter leaves [lo, hi] (or limits).

    `on_bif(bif)` gets each located bifurcation, `on_point(n, value)` (if
    given) the number of points so far and the parameter reached, after each.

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
        if on_point is not None:
            on_point(len(pts), p_new)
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
    model="torsional",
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
    progress: bool | Progress = False,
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
            defaults "torsional", "switched", "printed".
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
        progress: print what runs to stderr (default False): the starting
            orbit, then per branch the points so far, the parameter reached
            and an estimate of the time left (from the share of the range
            covered), and each bifurcation as it is located. A `Progress`
            passed here gives the lines' label ("continuation" otherwise)
            and where they go.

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
    shown = _Shown.of(progress, param)
    how = "a run from rest, then Newton" if orbit is None else "Newton from the guess"
    shown.note(f"the period-{period} orbit at {param} = {float(start):.6g} ({how})")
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
    shown.note(f"the branch's first point (compiling the period-{period} map)")
    first = _first_point(prob, po.state, start, stop)
    cfg = _settings(start, stop, ds, ds_min, ds_max, max_points)
    run = _continue_branches(
        problem, prob, first, cfg, switch, max_switches, switch_step, shown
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


@dataclasses.dataclass(frozen=True)
class _Shown:
    """Where a continuation's progress goes: the lines' label, the stream,
    whether they are printed at all, and the parameter's name."""

    label: str
    stream: object
    enabled: bool
    param: str

    @classmethod
    def of(cls, progress: bool | Progress, param: str) -> _Shown:
        if isinstance(progress, Progress):
            return cls(progress.label, progress.stream, progress.enabled, param)
        return cls("continuation", None, bool(progress), param)

    def note(self, text: str) -> None:
        Progress(None, self.label, stream=self.stream, enabled=self.enabled).note(text)

    def branch(self, bid: int, k: int) -> Progress:
        """The printer of branch `bid` (period k): points, not out of a total."""
        label = f"{self.label} branch {bid} (period {k})"
        return Progress(None, label, stream=self.stream, enabled=self.enabled)


def _continue_branches(
    problem,
    prob: _Problem,
    first: _Point,
    cfg: _Settings,
    switch,
    max_switches,
    step,
    shown: _Shown,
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
        for pt in _record_branch(run, prob, head, bid, cfg, shown):
            if not switch or run.n_switched >= max_switches:
                break
            prob2 = problem(2 * prob.k)
            new = _switch(pt, prob, prob2, step)
            if new is not None:
                run.n_switched += 1
                queue.append((prob2, new, run.n_switched))
    return run


def _record_branch(
    run: _Run, prob: _Problem, first: _Point, bid: int, cfg, shown: _Shown
):
    """Trace one branch into `run`; returns its period-doubling points, in order.

    Its progress: the points so far and the parameter reached (the time
    left estimated from the share of the range, from the branch's first
    value to the end it heads for), and a line per bifurcation located.
    """
    found: list[_Bif] = []
    prog = shown.branch(bid, prob.k)
    v0 = prob.value(first.X)
    toward = cfg.hi if first.t[-1] > 0 else cfg.lo
    span = max(abs(toward - v0), 1e-300)

    def on_point(n, value):
        prog.update(n, abs(value - v0) / span, detail=f"{shown.param} = {value:.6g}")

    def on_bif(bif):
        found.append(bif)
        if bif.kind != "jump":
            at = f"{shown.param} = {prob.value(bif.pt.X):.8g}"
            prog.note(f"{bif.kind} at {at}")

    pts, reason = _trace(prob, first, cfg, on_bif, on_point)
    run.branches.append((bid, prob, pts))
    last = prob.value(pts[-1].X) if pts else None
    reached = "" if last is None else f"{shown.param} = {last:.6g}, "
    prog.update(len(pts), 1.0, final=True, detail=f"{reached}{reason}")
    run.ends.append(
        {"branch": bid, "period": prob.k, "end": reason, "last_value": last}
    )
    run.jumps += sum(b.kind == "jump" for b in found)
    found = [dataclasses.replace(b, branch=bid) for b in found if b.kind != "jump"]
    run.bifs.extend(found)
    return [b.pt for b in found if b.kind == "period-doubling"]


def _start_orbit(mdl, params, s, orbit, period, n_warmup, n_steps):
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
