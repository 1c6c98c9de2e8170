"""The lane engine: the one loop behind every batched run in rubjax.

Sweeps, maps, Lyapunov exponents, basins, waterfalls and the ode45
emulation's batches all run here: many operating points side by side on
*lanes* (the state is component-major, `(n_state, B)`, which every model's
vector field takes as it is and XLA:CPU fuses best), in one
`lax.while_loop` per device. The loop owns what all of them share:

* the queue (`rubjax._schedule`): each device has its chains, costliest
  first; a lane that finishes a point takes the next point of its chain
  (starting from where the last one ended, unless that one failed) or the
  next chain of its device;
* the instants: every lane heads for the end of its current revolution
  (t = m T), or for the next of `nsub` equal instants in a kept revolution of
  a point whose orbit is recorded; revolutions are counted here;
* status: the model's failure test on the states the controller marks, and
  the controller's own verdicts, latched through `rubjax._status` (the first
  failure ends the point; its remaining samples stay NaN); `MAX_STEPS` when a
  point's tries run out;
* segments: the loop runs a bounded number of iterations per compiled
  call, for progress and checkpoints between calls;
* devices: the lanes and queues are split over JAX devices with `shard_map`,
  each device running its own loop with no communication.

What varies is plugged in (`Program`): a *stepper* (`rubjax._stepper`) takes
steps, a *controller* (`rubjax._controller`) decides how a lane advances
towards its instant and reports an `Advance`, and *recorders*
(`rubjax._recorder`) keep what is wanted of each point. The engine's own
outputs (`rubjax._record.ENGINE_FIELDS`) and the recorders' are declared
alike (`rubjax._recorder.Field`), and `run_lanes` returns them by name in a
`rubjax._record.Record`.

The loop is entered through one door, `rubjax._methods.run_method`: a method
(`AbstractMethod`) names the plug-ins, the recorders and the protocol's step
counts, and `rubjax._schedule.devices_and_lanes` chooses the devices and
lanes of every batched run. A point's arithmetic
does not depend on the lane or device it runs on, so results do not depend on
the lane count or the chunking (with at least two lanes per device: XLA
compiles a lone lane differently), nor on the device count for the default
methods (`FixedStep`, `AdaptiveStep`, settling); steps cut at the contact
switch, ode45's MATLAB rules and the Lyapunov tangents move in the last bits
between one device and two (`tests/test_lane_contract.py`, `DEVICE_DEPENDENT`).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from jaxtyping import Array, Float, Int, PyTree

from ._checks import check_real
from ._controller.base import AbstractController, Target
from ._record import ENGINE_FIELDS, Record, record_fields
from ._recorder.base import AbstractRecorder, Moment, Sizes, gather_points, put
from ._recorder.samples import Samples
from ._schedule import (
    Layout,
    devices_and_lanes,
    make_layout,
    predicted_iterations,
)
from ._settle import Settle, cycle_states
from ._shapes import LaneBool, LaneFloat, LaneInt, LaneState, PointInt, where_lanes
from ._status import Status, first_of
from ._stepper.base import AbstractStepper

__all__ = ["Program", "chain_start", "run_lanes"]


class Program(eqx.Module):
    """What the loop runs: a model and its plug-ins (numbers are traced
    leaves, so one compiled program serves every tolerance; the structure is
    static), and the settling rule, or None to run every revolution."""

    model: eqx.Module
    stepper: AbstractStepper
    controller: AbstractController
    recorders: tuple[AbstractRecorder, ...]
    settle: Settle | None = None

    def __check_init__(self):
        self.controller.check_stepper(self.stepper)


class PointData(eqx.Module):
    """A point's protocol, per point (Pd,) on a device or per lane (B,).

    Attributes:
        n_steps: the fixed-step policy's steps per revolution.
        n_rev, n_trans: revolutions integrated, and before the kept ones.
        nsub: instants per kept revolution (1: only its end).
        slot: the dense-orbit slot, -1 when the orbit is not recorded.
    """

    n_steps: PointInt
    n_rev: PointInt
    n_trans: PointInt
    nsub: PointInt
    slot: PointInt


class LaneData(eqx.Module):
    """One device's read-only inputs: its points and queue (Pd points, Qd chains)."""

    coeffs: PyTree[Float[Array, " Pd"]]
    y0: Float[Array, "Pd n"]
    points: PointData
    next: Int[Array, " Pd"]
    queue: Int[Array, " Qd"]
    qlen: Int[Array, ""]


class Counts(eqx.Module):
    """Per lane, for its current point: revolutions done, instants done in
    this revolution, this iteration's status, tries accepted and rejected."""

    rev: LaneInt
    sub: LaneInt
    code: LaneInt
    acc: LaneInt
    rej: LaneInt


class Lanes(eqx.Module):
    """The loop's carry per lane (B lanes, lanes last), as diffrax's `State`.

    Attributes:
        pt: the lane's point (local index), -1 when idle; need: it wants one.
        head: the next chain of the device's queue.
        c, T: the point's coefficients and period; point: its protocol.
        y: the state; y_end: the state at the end of the lane's last point.
        count: revolutions, instants, status and tries of the point.
        ctrl, step, rec: the controller's, stepper's and recorders' states.
        ring: the last revolution-end states `(L, n, B)` (`Settle`), or None.
    """

    pt: LaneInt
    need: LaneBool
    head: Int[Array, ""]
    c: PyTree[LaneFloat]
    T: LaneFloat
    point: PointData
    y: LaneState
    y_end: LaneState
    count: Counts
    ctrl: PyTree
    step: PyTree
    rec: tuple
    ring: Float[Array, "L n B"] | None = None


def _like(new, old):
    """`new` cast leaf by leaf to the dtypes of `old` (loop carries keep types)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.asarray(a).astype(b.dtype), new, old)


def chain_start(continues, prev_status, prev_end, own):
    """Where a point starts: where the point before it in its chain ended,
    unless that one failed (or there is none: `continues` False); then from
    its own initial state. States are lanes last, `(n, B)` (host or traced).
    """
    go_on = continues & (prev_status == Status.OK)
    return jnp.where(go_on[None], prev_end, own)


def _next_points(data: LaneData, lanes: Lanes):
    """The point each lane in need takes, its start, and the queue's head.

    The next point of the lane's chain, else the next chain of the device's
    queue (several lanes in need take distinct chains); -1 when none is left.
    A chain goes on from the previous point's end, unless that point failed.
    """
    need = lanes.need
    n_q = data.queue.shape[0]
    nxt = jnp.where(lanes.pt >= 0, data.next[jnp.maximum(lanes.pt, 0)], -1)
    from_chain = need & (lanes.pt >= 0) & (nxt >= 0)
    take = need & ~from_chain
    idx = lanes.head + jnp.cumsum(take) - 1
    queued = jnp.where(
        take & (idx < data.qlen), data.queue[jnp.minimum(idx, n_q - 1)], -1
    )
    pt = jnp.where(need, jnp.where(from_chain, nxt, queued), lanes.pt)
    own = data.y0[jnp.maximum(pt, 0)].T
    y_start = chain_start(from_chain, lanes.count.code, lanes.y_end, own)
    return pt, y_start, lanes.head + jnp.sum(take)


def _assign(prog: Program, data: LaneData, lanes: Lanes) -> Lanes:
    """Lanes whose point ended take their next one and start it."""
    need = lanes.need
    pt, y_start, head = _next_points(data, lanes)
    gather = functools.partial(jax.tree_util.tree_map, lambda a: a[jnp.maximum(pt, 0)])
    c, point = gather(data.coeffs), gather(data.points)
    T = prog.model.period(c)
    ctrl, step = prog.controller.init(
        prog.stepper, prog.model, c, T, y_start, point.n_steps, point.n_rev
    )
    rec = []
    for r, s in zip(prog.recorders, lanes.rec, strict=True):
        s, step = r.start(s, need, prog.model, c, y_start, step)
        rec.append(s)
    fresh = (c, T, point, y_start, ctrl, step, tuple(rec))
    kept = (lanes.c, lanes.T, lanes.point, lanes.y, lanes.ctrl, lanes.step, lanes.rec)
    c, T, point, y, ctrl, step, rec = where_lanes(need, fresh, kept)
    zero = jax.tree_util.tree_map(jnp.zeros_like, lanes.count)
    out = Lanes(
        pt=pt,
        need=jnp.zeros_like(need),
        head=head,
        c=c,
        T=T,
        point=point,
        y=y,
        y_end=lanes.y_end,
        count=where_lanes(need, zero, lanes.count),  # Status.OK is 0
        ctrl=ctrl,
        step=step,
        rec=rec,
        ring=lanes.ring,
    )
    return _like(out, lanes)


def _moment(lanes: Lanes, ev, target, count: Counts, y, ring, period) -> Moment:
    """The iteration's news for the recorders, from the controller's event;
    `period` > 0 where a point settled on a cycle (`Settle`) this iteration."""
    active = lanes.pt >= 0
    pd, old = lanes.point, lanes.count
    failed = active & (count.code != Status.OK)
    instant = active & ev.reached & ~failed
    rev_end = instant & target.last
    at = jnp.where(ev.reached[None], ev.at, y)
    end, settled = at, False
    if ring is None:
        period = None
    else:
        # Points whose orbits are recorded run to the end (their orbit is not
        # filled); the others end on the cycle, at revolution n_rev's phase.
        period = jnp.where(rev_end & (count.rev < pd.n_rev) & (pd.slot < 0), period, 0)
        settled = period > 0

        def on_cycle():
            cyc = cycle_states(ring, count.rev, period, pd.n_rev[:, None])[:, 0].T
            return jnp.where(settled[None], cyc, at)

        # The gather only in the iterations where some point settled.
        end = jax.lax.cond(jnp.any(settled), on_cycle, lambda: at)
    return Moment(
        pt=lanes.pt,
        slot=pd.slot,
        at=at,
        instant=instant,
        rev_end=rev_end,
        kept=rev_end & (count.rev > pd.n_trans),
        sample=count.rev - pd.n_trans - 1,
        dense=instant & (pd.slot >= 0) & (old.rev >= pd.n_trans),
        dense_index=(old.rev - pd.n_trans) * pd.nsub + old.sub,
        done=active & (failed | (rev_end & (count.rev >= pd.n_rev)) | settled),
        code=count.code,
        T=lanes.T,
        n_keep=pd.n_rev - pd.n_trans,
        accepted=count.acc,
        rejected=count.rej,
        rev=count.rev,
        end=end,
        period=period,
        ring=ring,
    )


def _counts(lanes: Lanes, ev, target, model, controller) -> Counts:
    """Status (the first failure of the iteration, by precedence), tries and
    revolutions after the controller's event."""
    active = lanes.pt >= 0
    old = lanes.count
    acc = old.acc + jnp.where(active, ev.accepted, 0)
    rej = old.rej + jnp.where(active, ev.rejected, 0)
    code = first_of(
        jnp.where(ev.check, model.failure(ev.check_y, lanes.c), Status.OK),
        ev.code,
        jnp.where(acc + rej >= controller.max_tries(), Status.MAX_STEPS, Status.OK),
    )
    rev_end = active & ev.reached & (code == Status.OK) & target.last
    return Counts(old.rev + rev_end, old.sub, code, acc, rej)


def _record(prog: Program, lanes: Lanes, m: Moment, bufs: dict, rec, step):
    """The loop's own buffers (status, final state) and the recorders'."""
    own = {"status": m.code, "final": m.end.T, "revolutions": m.rev}
    out = put(bufs, m.done, lanes.pt, own)
    new = []
    for r, s in zip(prog.recorders, rec, strict=True):
        s, out, step = r.record(s, out, m, step, prog.model, lanes.c)
        new.append(s)
    return _like(out, bufs), tuple(new), step


def _iterate(prog: Program, lanes: Lanes, bufs: dict) -> tuple[Lanes, dict]:
    """One advance of every lane, then the bookkeeping."""
    pd, old = lanes.point, lanes.count
    nsub = jnp.where(old.rev >= pd.n_trans, pd.nsub, 1)
    target = Target(old.rev, old.sub, nsub)
    y, ctrl, step, ev = prog.controller.advance(
        prog.stepper, prog.model, lanes.c, lanes.T, lanes.y, lanes.ctrl, lanes.step,
        target,
    )  # fmt: skip
    count = _counts(lanes, ev, target, prog.model, prog.controller)
    ring, period = _settle(prog, lanes, ev, count)
    m = _moment(lanes, ev, target, count, y, ring, period)
    # The scatters only in the iterations where some lane has news.
    bufs, rec, step = jax.lax.cond(
        jnp.any(m.instant | m.done),
        lambda a: _record(prog, lanes, m, *a),
        lambda a: a,
        (bufs, lanes.rec, step),
    )
    count = eqx.tree_at(
        lambda k: k.sub, count, jnp.where(m.rev_end, 0, old.sub + m.instant)
    )
    out = dataclasses.replace(
        lanes,
        y=y,
        y_end=jnp.where(m.done[None], m.end, lanes.y_end),
        count=count,
        need=m.done,
        ctrl=ctrl,
        step=step,
        rec=rec,
        ring=lanes.ring if ring is None else ring,
    )
    return _like(out, lanes), bufs


def _settle(prog: Program, lanes: Lanes, ev, count: Counts):
    """The ring of revolution-end states after this iteration, and the period
    each lane's point settled on (0: none); `(None, 0)` without `Settle`."""
    if prog.settle is None:
        return None, 0
    rev_end = count.rev > lanes.count.rev
    return jax.lax.cond(
        jnp.any(rev_end),
        lambda r: prog.settle.update(
            r, rev_end, count.rev, ev.at, prog.model.error_scales(lanes.c)
        ),
        lambda r: (r, jnp.zeros_like(count.rev)),
        lanes.ring,
    )


def _segment(prog: Program, data: LaneData, lanes: Lanes, bufs: dict, n_iters):
    """Advance one device's lanes by at most `n_iters` iterations."""

    def body(state):
        it, lanes, bufs = state
        lanes = jax.lax.cond(
            jnp.any(lanes.need),
            lambda ln: _assign(prog, data, ln),
            lambda ln: ln,
            lanes,
        )
        lanes, bufs = _iterate(prog, lanes, bufs)
        return it + 1, lanes, bufs

    def cond(state):
        it, lanes, _ = state
        busy = jnp.any(lanes.pt >= 0) | (lanes.head < data.qlen)
        return (it < n_iters) & busy

    # A lane whose point ended in the last iteration takes its next point at
    # the start of the next segment (`need` is carried).
    return jax.lax.while_loop(cond, body, (jnp.int32(0), lanes, bufs))


def _one_device(prog, data, lanes, bufs, n_iters):
    """`_segment` on arrays with a leading device axis of length 1 (one shard)."""
    first = functools.partial(jax.tree_util.tree_map, lambda a: a[0])
    it, lanes, bufs = _segment(prog, first(data), first(lanes), first(bufs), n_iters)
    again = functools.partial(jax.tree_util.tree_map, lambda a: a[None])
    return again(lanes), again(bufs), it[None]


@functools.lru_cache(maxsize=8)
def _compiled(n_devices: int):
    if n_devices == 1:
        return jax.jit(_one_device, donate_argnums=(2, 3))
    mesh = Mesh(np.array(jax.devices()[:n_devices]), ("d",))
    spec = PartitionSpec("d")
    sharded = jax.shard_map(
        _one_device,
        mesh=mesh,
        in_specs=(PartitionSpec(), spec, spec, spec, PartitionSpec()),
        out_specs=(spec, spec, spec),
        check_vma=False,
    )
    return jax.jit(sharded, donate_argnums=(2, 3))


# ---------------------------------------------------------------------------
# the host side


def _point_array(v, n_points: int, name: str) -> np.ndarray:
    """A per-point count (P,), checked to be a whole number >= 0."""
    a = np.broadcast_to(np.asarray(v), (n_points,))
    check_real(name, a, lo=0.0, lo_inclusive=True)
    return a.astype(np.int64)


def _lane_data(layout: Layout, coeffs, batch, nsub) -> LaneData:
    """The loop's read-only inputs per device (NumPy, leading device axis)."""
    safe = np.maximum(layout.gidx, 0)
    i32 = functools.partial(np.asarray, dtype=np.int32)
    points = PointData(
        n_steps=i32(batch.n_steps[safe]),
        n_rev=i32(batch.n_rev[safe]),
        n_trans=i32((batch.n_rev - batch.n_keep)[safe]),
        nsub=i32(nsub[safe]),
        slot=layout.dense_slot,
    )
    return LaneData(
        coeffs=jax.tree_util.tree_map(lambda a: a[safe], coeffs),
        y0=batch.y0[safe],
        points=points,
        next=layout.next,
        queue=layout.queue,
        qlen=layout.qlen,
    )


def _zeros_like_struct(struct, n_devices: int):
    return jax.tree_util.tree_map(
        lambda s: np.zeros((n_devices, *s.shape), s.dtype), struct
    )


def _initial_lanes(prog: Program, coeffs, sizes: Sizes) -> Lanes:
    """Every lane idle (it takes a point in the first iteration)."""
    d, B, n = sizes.n_devices, sizes.lanes, sizes.n_state
    c = jax.tree_util.tree_map(lambda _: jax.ShapeDtypeStruct((B,), float), coeffs)
    y = jax.ShapeDtypeStruct((n, B), float)
    k = jax.ShapeDtypeStruct((B,), jnp.int32)
    ctrl, step = jax.eval_shape(
        lambda c, y, k: prog.controller.init(
            prog.stepper, prog.model, c, prog.model.period(c), y, k, k
        ),
        c,
        y,
        k,
    )
    ints = functools.partial(np.zeros, (d, B), np.int32)
    return Lanes(
        pt=np.full((d, B), -1, np.int32),
        need=np.ones((d, B), bool),
        head=np.zeros((d,), np.int32),
        c=jax.tree_util.tree_map(lambda _: np.ones((d, B)), coeffs),
        T=np.ones((d, B)),
        point=PointData(ints(), ints(), ints(), ints() + 1, ints() - 1),
        y=np.zeros((d, n, B)),
        y_end=np.zeros((d, n, B)),
        count=Counts(ints(), ints(), ints(), ints(), ints()),
        ctrl=_zeros_like_struct(ctrl, d),
        step=_zeros_like_struct(step, d),
        rec=tuple(r.lane_state(sizes) for r in prog.recorders),
        ring=None if prog.settle is None else prog.settle.ring(d, n, B),
    )


def _initial_buffers(prog: Program, sizes: Sizes) -> dict:
    d, P, n = sizes.n_devices, sizes.points, sizes.n_state
    bufs = {
        "status": np.full((d, P), -1, np.int32),  # -1: not finished
        "final": np.full((d, P, n), np.nan),
        "revolutions": np.zeros((d, P), np.int32),
    }
    for r in prog.recorders:
        bufs.update(r.buffers(sizes))
    return bufs


#: wall time a compiled call should take at least, once the segments have
#: grown: each call costs ~1 ms on the host (flattening the carry,
#: dispatching, reading the status back), which is 10% of a 10 ms segment
SEGMENT_S = 0.2


def _run_segments(fn, prog, data, lanes, bufs, n_points, seg, expected, on_segment):
    """Call the compiled loop until every lane is idle; (lanes, bufs, iterations).

    A segment that took less than half of `SEGMENT_S` is followed by one
    twice as long (the loop's iterations are a traced argument: nothing is
    recompiled, and the lanes' arithmetic does not depend on where the
    segments end).
    """
    iters = 0
    qlen = np.asarray(data.qlen)
    while True:
        start = time.perf_counter()
        lanes, bufs, it = fn(prog, data, lanes, bufs, np.int32(seg))
        it = int(np.max(np.asarray(it)))
        if time.perf_counter() - start < SEGMENT_S / 2:
            seg = min(2 * seg, 2**30)
        iters += it
        busy = bool(
            np.any(np.asarray(lanes.pt) >= 0) or np.any(np.asarray(lanes.head) < qlen)
        )
        if on_segment is not None:
            done = int(np.sum(np.asarray(bufs["status"]) >= 0))
            on_segment(done, n_points, iters, expected)
        if not busy or it == 0:
            return lanes, bufs, iters


def _chains(n_points: int, chains) -> list[list[int]]:
    if chains is None:
        return [[p] for p in range(n_points)]
    chains = [list(map(int, ch)) for ch in chains]
    if sorted(p for ch in chains for p in ch) != list(range(n_points)):
        raise ValueError("'chains' must hold every point index exactly once")
    return chains


def run_lanes(
    model,
    stepper: AbstractStepper,
    controller: AbstractController,
    coeffs,
    *,
    n_steps,
    n_rev,
    n_keep,
    recorders: Sequence[AbstractRecorder] = (Samples(),),
    y0: np.ndarray | None = None,
    chains: Sequence[Sequence[int]] | None = None,
    cost=None,
    n_lanes: int | None = None,
    n_devices: int | None = None,
    max_lanes: int | None = None,
    dense: dict[int, int] | None = None,
    segment_tries: int | None = None,
    on_segment: Callable[[int, int, int, int], None] | None = None,
    settle: Settle | None = None,
) -> Record:
    """Run every point of `coeffs` on lanes; return what the recorders keep.

    Called by `rubjax._methods.run_method` (the one door: a method names the
    plug-ins and the recorders), not by the analyses themselves.

    Args:
        model: the vector field (an `AbstractModel`).
        stepper, controller: the plug-ins (`controller.for_points` configures
            it for the batch first, e.g. the constant controller's block).
        coeffs: the model's coefficients with a leading point axis (P,), a
            pytree of NumPy arrays.
        n_steps: the fixed-step policy's steps per revolution per point (P,):
            the constant controller's count, and part of cost estimates.
        n_rev, n_keep: revolutions integrated and kept, ints or (P,) arrays.
        recorders: what to keep (default the Poincaré samples).
        y0: initial state per point (P, n_state); rest (zeros) by default. In
            a chain only the first point's y0 is used, or a point's own y0
            when the point before it failed.
        chains: continuation chains (lists of point indices, each point in one
            chain): each point starts from the final state of the point before
            it. Default: every point on its own.
        cost: estimated tries per point (P,), for the costliest-first order,
            the lane count and progress; default `n_rev * n_steps`.
        n_lanes, n_devices, max_lanes: the lanes and devices
            (`devices_and_lanes`).
        dense: point index -> instants per kept revolution, for the points
            whose orbits a `Dense` recorder keeps.
        segment_tries: tries per lane in the first compiled call (the loop's
            iterations are converted from it; later calls grow to about
            `SEGMENT_S` each); None: one call to the end.
        on_segment: `f(points_done, n_points, iterations_done,
            expected_iterations)` after each segment (the expectation from
            `cost`); may raise to stop.
        settle: end a point once its revolution-end states repeat
            (`rubjax._settle.Settle`), filling the rest from the cycle;
            None (default): every point runs all its revolutions. Points with
            a dense orbit always run to the end.

    Returns:
        A `Record`: the engine's fields (`ENGINE_FIELDS`: `status (P,)`,
        `final (P, n)`, the state where each point ended, with `settle` the
        cycle's state at revolution n_rev, and `revolutions (P,)`, those
        integrated: fewer than n_rev where a point settled or failed), then
        each recorder's declared fields; `iterations` (of the busiest
        device), `n_lanes`, `n_devices`.
    """
    coeffs = jax.tree_util.tree_map(lambda a: np.asarray(a, dtype=float), coeffs)
    n_points = int(jax.tree_util.tree_leaves(coeffs)[0].shape[0])
    batch = _batch(n_points, model.n_state, n_steps, n_rev, n_keep, y0, chains, cost)
    nsub = np.ones(n_points, np.int64)
    dense = {int(p): int(k) for p, k in (dense or {}).items()}
    nsub[list(dense)] = list(dense.values())
    n_devices, n_lanes = devices_and_lanes(
        batch.cost, batch.chains, controller, n_devices, n_lanes, max_lanes
    )
    recorders = tuple(recorders)
    fields = record_fields(recorders)
    if settle is not None and not all(r.fills_settled for r in recorders):
        names = [type(r).__name__ for r in recorders if not r.fills_settled]
        raise ValueError(
            f"'settle' ends points early, which {', '.join(names)} cannot fill "
            "in: use settle=None with Lyapunov exponents"
        )
    controller = controller.for_points(batch.n_steps, nsub, recorders)
    prog = Program(model, stepper, controller, recorders, settle)
    dense_len = {p: int(batch.n_keep[p] * k) for p, k in dense.items()}
    layout = make_layout(batch.chains, batch.cost, n_devices, dense_len)
    sizes = Sizes(
        n_devices=n_devices,
        lanes=n_lanes // n_devices,
        points=layout.Pd,
        dense=layout.Fd,
        max_keep=int(batch.n_keep.max()),
        max_nsub=int(nsub.max()),
        n_state=model.n_state,
    )
    data, lanes, bufs = _place(
        n_devices,
        _lane_data(layout, coeffs, batch, nsub),
        _initial_lanes(prog, coeffs, sizes),
        _initial_buffers(prog, sizes),
    )
    per_advance = controller.tries_per_advance()
    seg = 2**31 - 1 if segment_tries is None else max(1, segment_tries // per_advance)
    expected = predicted_iterations(batch.cost / per_advance, layout, sizes.lanes)
    lanes, bufs, iters = _run_segments(
        _compiled(n_devices), prog, data, lanes, bufs, n_points, seg, expected,
        on_segment,
    )  # fmt: skip
    bufs = jax.device_get(bufs)
    out = {f.name: gather_points(bufs[f.name], layout, n_points) for f in ENGINE_FIELDS}
    for r in recorders:
        out.update(r.gather(bufs, layout))
    return Record.checked(
        fields,
        {f.name: out[f.name] for f in fields},
        n_points,
        iterations=iters,
        n_lanes=n_lanes,
        n_devices=n_devices,
    )


@dataclasses.dataclass(frozen=True)
class _Batch:
    """A batch's per-point protocol, checked (NumPy, P points)."""

    n_steps: np.ndarray
    n_rev: np.ndarray
    n_keep: np.ndarray
    y0: np.ndarray
    chains: list[list[int]]
    cost: np.ndarray


def _batch(n_points: int, n: int, n_steps, n_rev, n_keep, y0, chains, cost) -> _Batch:
    n_steps = _point_array(n_steps, n_points, "n_steps")
    n_rev = _point_array(n_rev, n_points, "n_rev")
    n_keep = _point_array(n_keep, n_points, "n_keep")
    if np.any(n_rev < 1) or np.any(n_keep < 1) or np.any(n_keep > n_rev):
        raise ValueError(
            f"need 1 <= n_keep <= n_rev at every point, got n_keep={n_keep.tolist()}, "
            f"n_rev={n_rev.tolist()}"[:300]
        )
    y0 = np.zeros((n_points, n)) if y0 is None else np.asarray(y0, dtype=float)
    if y0.shape != (n_points, n):
        raise ValueError(f"'y0' must have shape ({n_points}, {n}), got {y0.shape}")
    cost = n_rev * n_steps if cost is None else cost
    cost = np.broadcast_to(np.asarray(cost, dtype=float), (n_points,))
    return _Batch(n_steps, n_rev, n_keep, y0, _chains(n_points, chains), cost)


def _place(n_devices: int, data, lanes, bufs):
    """On the devices, split along the leading device axis (the carry's
    buffers are donated to the loop)."""
    if n_devices == 1:
        return (data, *jax.device_put((lanes, bufs)))
    mesh = Mesh(np.array(jax.devices()[:n_devices]), ("d",))
    return jax.device_put((data, lanes, bufs), NamedSharding(mesh, PartitionSpec("d")))
