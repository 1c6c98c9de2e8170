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
towards its instant and reports an `Event`, and *recorders*
(`rubjax._recorder`) keep what is wanted of each point. A point's arithmetic
does not depend on the lane or device it runs on, so results do not depend on
the lane count, the chunking or the device count (with at least two lanes per
device: XLA compiles a lone lane differently).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from jaxtyping import Array, Bool, Float, Int, PyTree

from ._controller.base import AbstractController, Target, where_lanes
from ._recorder.base import AbstractRecorder, Moment, Sizes, drop_index, gather_points
from ._recorder.samples import Samples
from ._schedule import Layout, lane_count, make_layout, predicted_iterations
from ._status import Status, first_of
from ._stepper.base import AbstractStepper

__all__ = ["Program", "run_lanes"]


class Program(eqx.Module):
    """What the loop runs: a model and its plug-ins (numbers are traced
    leaves, so one compiled program serves every tolerance; the structure is
    static)."""

    model: eqx.Module
    stepper: AbstractStepper
    controller: AbstractController
    recorders: tuple[AbstractRecorder, ...]


class LaneData(eqx.Module):
    """One device's read-only inputs: its points and queue (Pd points, Qd chains)."""

    coeffs: PyTree[Float[Array, " Pd"]]
    y0: Float[Array, "Pd n"]
    n_steps: Int[Array, " Pd"]
    n_rev: Int[Array, " Pd"]
    n_trans: Int[Array, " Pd"]
    nsub: Int[Array, " Pd"]
    dense_slot: Int[Array, " Pd"]
    next: Int[Array, " Pd"]
    queue: Int[Array, " Qd"]
    qlen: Int[Array, ""]


class Lanes(eqx.Module):
    """The loop's carry per lane (B lanes, lanes last), as diffrax's `State`.

    Attributes:
        pt: the lane's point (local index), -1 when idle; need: it wants one.
        head: the next chain of the device's queue.
        c, T: the point's coefficients and period.
        y: the state; y_end: the state at the end of the lane's last point.
        n_rev, n_trans, nsub, slot: the point's protocol and dense slot.
        rev, sub: revolutions done, instants done in this revolution.
        code: this iteration's status; acc, rej: tries so far.
        ctrl, step, rec: the controller's, stepper's and recorders' states.
    """

    pt: Int[Array, " B"]
    need: Bool[Array, " B"]
    head: Int[Array, ""]
    c: PyTree[Float[Array, " B"]]
    T: Float[Array, " B"]
    y: Float[Array, "n B"]
    y_end: Float[Array, "n B"]
    n_rev: Int[Array, " B"]
    n_trans: Int[Array, " B"]
    nsub: Int[Array, " B"]
    slot: Int[Array, " B"]
    rev: Int[Array, " B"]
    sub: Int[Array, " B"]
    code: Int[Array, " B"]
    acc: Int[Array, " B"]
    rej: Int[Array, " B"]
    ctrl: PyTree
    step: PyTree
    rec: tuple


def _like(new, old):
    """`new` cast leaf by leaf to the dtypes of `old` (loop carries keep types)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.asarray(a).astype(b.dtype), new, old)


def _assign(prog: Program, data: LaneData, lanes: Lanes) -> Lanes:
    """Lanes whose point ended take their next one (chain, then queue)."""
    need = lanes.need
    n_q = data.queue.shape[0]
    nxt = jnp.where(lanes.pt >= 0, data.next[jnp.maximum(lanes.pt, 0)], -1)
    from_chain = need & (lanes.pt >= 0) & (nxt >= 0)
    take = need & ~from_chain
    # Several lanes finishing together take distinct chains.
    idx = lanes.head + jnp.cumsum(take) - 1
    queued = jnp.where(
        take & (idx < data.qlen), data.queue[jnp.minimum(idx, n_q - 1)], -1
    )
    pt = jnp.where(need, jnp.where(from_chain, nxt, queued), lanes.pt)
    p = jnp.maximum(pt, 0)
    # A chain goes on from the previous point's end, unless that point failed.
    cont = from_chain & (lanes.code == Status.OK)
    y_start = jnp.where(cont[None], lanes.y_end, data.y0[p].T)
    c = jax.tree_util.tree_map(lambda a: a[p], data.coeffs)
    T = prog.model.period(c)
    ctrl, step = prog.controller.init(
        prog.stepper, prog.model, c, T, y_start, data.n_steps[p], data.n_rev[p]
    )
    rec = []
    for r, s in zip(prog.recorders, lanes.rec, strict=True):
        s, step = r.start(s, need, prog.model, c, y_start, step)
        rec.append(s)
    fresh = (c, T, y_start, ctrl, step, tuple(rec))
    kept = (lanes.c, lanes.T, lanes.y, lanes.ctrl, lanes.step, lanes.rec)
    c, T, y, ctrl, step, rec = where_lanes(need, fresh, kept)
    zero = jnp.zeros_like(lanes.rev)
    point = (data.n_rev[p], data.n_trans[p], data.nsub[p], data.dense_slot[p])
    was = (lanes.n_rev, lanes.n_trans, lanes.nsub, lanes.slot)
    n_rev, n_trans, nsub, slot = (
        jnp.where(need, a, b) for a, b in zip(point, was, strict=True)
    )
    out = Lanes(
        pt=pt,
        need=jnp.zeros_like(need),
        head=lanes.head + jnp.sum(take),
        c=c,
        T=T,
        y=y,
        y_end=lanes.y_end,
        n_rev=n_rev,
        n_trans=n_trans,
        nsub=nsub,
        slot=slot,
        rev=jnp.where(need, zero, lanes.rev),
        sub=jnp.where(need, zero, lanes.sub),
        code=jnp.where(need, Status.OK, lanes.code),
        acc=jnp.where(need, zero, lanes.acc),
        rej=jnp.where(need, zero, lanes.rej),
        ctrl=ctrl,
        step=step,
        rec=rec,
    )
    return _like(out, lanes)


def _iterate(prog: Program, lanes: Lanes, bufs: dict) -> tuple[Lanes, dict]:
    """One advance of every lane, then the bookkeeping."""
    model, controller = prog.model, prog.controller
    active = lanes.pt >= 0
    nsub = jnp.where(lanes.rev >= lanes.n_trans, lanes.nsub, 1)
    target = Target(lanes.rev, lanes.sub, nsub)
    y, ctrl, step, ev = controller.advance(
        prog.stepper, model, lanes.c, lanes.T, lanes.y, lanes.ctrl, lanes.step, target
    )
    acc = lanes.acc + jnp.where(active, ev.accepted, 0)
    rej = lanes.rej + jnp.where(active, ev.rejected, 0)
    code = first_of(
        jnp.where(ev.check, model.failure(ev.check_y, lanes.c), Status.OK),
        ev.code,
        jnp.where(acc + rej >= controller.max_tries(), Status.MAX_STEPS, Status.OK),
    )
    failed = active & (code != Status.OK)
    instant = active & ev.reached & ~failed
    rev_end = instant & target.last
    rev = lanes.rev + rev_end
    done = active & (failed | (rev_end & (rev >= lanes.n_rev)))
    at = jnp.where(ev.reached[None], ev.at, y)
    m = Moment(
        pt=lanes.pt,
        slot=lanes.slot,
        at=at,
        instant=instant,
        rev_end=rev_end,
        kept=rev_end & (rev > lanes.n_trans),
        sample=rev - lanes.n_trans - 1,
        dense=instant & (lanes.slot >= 0) & (lanes.rev >= lanes.n_trans),
        dense_index=(lanes.rev - lanes.n_trans) * lanes.nsub + lanes.sub,
        done=done,
        code=code,
        T=lanes.T,
        n_keep=lanes.n_rev - lanes.n_trans,
        accepted=acc,
        rejected=rej,
    )

    def write(args):
        bufs, rec, step = args
        pt = drop_index(done, lanes.pt, bufs["status"].shape[0])
        bufs = {
            **bufs,
            "status": bufs["status"].at[pt].set(code, mode="drop"),
            "final": bufs["final"].at[pt].set(at.T, mode="drop"),
        }
        new = []
        for r, s in zip(prog.recorders, rec, strict=True):
            s, bufs, step = r.record(s, bufs, m, step, model, lanes.c)
            new.append(s)
        return _like(bufs, args[0]), tuple(new), step

    # The scatters only in the iterations where some lane has news.
    bufs, rec, step = jax.lax.cond(
        jnp.any(instant | done), write, lambda a: a, (bufs, lanes.rec, step)
    )
    out = eqx.tree_at(
        lambda ln: (ln.y, ln.y_end, ln.rev, ln.sub, ln.code, ln.acc, ln.rej, ln.need),
        lanes,
        (
            y,
            jnp.where(done[None], at, lanes.y_end),
            rev,
            jnp.where(rev_end, 0, lanes.sub + instant),
            code,
            acc,
            rej,
            done,
        ),
    )
    out = eqx.tree_at(lambda ln: (ln.ctrl, ln.step, ln.rec), out, (ctrl, step, rec))
    return _like(out, lanes), bufs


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
    a = np.broadcast_to(np.asarray(v), (n_points,)).astype(np.int64)
    if np.any(a < 0):
        raise ValueError(f"'{name}' must be non-negative at every point, got {v!r}")
    return a


def _lane_data(layout: Layout, coeffs, y0, n_steps, n_rev, n_keep, nsub) -> LaneData:
    """The loop's read-only inputs per device (NumPy, leading device axis)."""
    safe = np.maximum(layout.gidx, 0)
    i32 = functools.partial(np.asarray, dtype=np.int32)
    return LaneData(
        coeffs=jax.tree_util.tree_map(lambda a: a[safe], coeffs),
        y0=y0[safe],
        n_steps=i32(n_steps[safe]),
        n_rev=i32(n_rev[safe]),
        n_trans=i32((n_rev - n_keep)[safe]),
        nsub=i32(nsub[safe]),
        dense_slot=layout.dense_slot,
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
    lane = jax.ShapeDtypeStruct((B,), jnp.float64)
    c = jax.tree_util.tree_map(lambda _: lane, coeffs)
    y = jax.ShapeDtypeStruct((n, B), jnp.float64)
    count = jax.ShapeDtypeStruct((B,), jnp.int32)
    ctrl, step = jax.eval_shape(
        lambda c, y, k: prog.controller.init(
            prog.stepper, prog.model, c, prog.model.period(c), y, k, k
        ),
        c,
        y,
        count,
    )
    ints = functools.partial(np.zeros, (d, B), np.int32)
    return Lanes(
        pt=np.full((d, B), -1, np.int32),
        need=np.ones((d, B), bool),
        head=np.zeros((d,), np.int32),
        c=jax.tree_util.tree_map(lambda _: np.ones((d, B)), coeffs),
        T=np.ones((d, B)),
        y=np.zeros((d, n, B)),
        y_end=np.zeros((d, n, B)),
        n_rev=ints(),
        n_trans=ints(),
        nsub=ints() + 1,
        slot=ints() - 1,
        rev=ints(),
        sub=ints(),
        code=ints(),
        acc=ints(),
        rej=ints(),
        ctrl=_zeros_like_struct(ctrl, d),
        step=_zeros_like_struct(step, d),
        rec=tuple(r.lane_state(sizes) for r in prog.recorders),
    )


def _initial_buffers(prog: Program, sizes: Sizes) -> dict:
    d, P, n = sizes.n_devices, sizes.points, sizes.n_state
    bufs = {
        "status": np.full((d, P), -1, np.int32),  # -1: not finished
        "final": np.full((d, P, n), np.nan),
    }
    for r in prog.recorders:
        bufs.update(r.buffers(sizes))
    return bufs


def _run_segments(fn, prog, data, lanes, bufs, n_points, seg, expected, on_segment):
    """Call the compiled loop until every lane is idle; (lanes, bufs, iterations)."""
    seg = np.int32(seg)
    iters = 0
    qlen = np.asarray(data.qlen)
    while True:
        lanes, bufs, it = fn(prog, data, lanes, bufs, seg)
        it = int(np.max(np.asarray(it)))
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
    n_devices: int = 1,
    dense: dict[int, int] | None = None,
    segment_tries: int | None = None,
    on_segment: Callable[[int, int, int, int], None] | None = None,
) -> dict:
    """Run every point of `coeffs` on lanes; return what the recorders keep.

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
        n_lanes: total lanes (a multiple of n_devices); default `lane_count`.
        n_devices: JAX devices to split the lanes (and the queues) over.
        dense: point index -> instants per kept revolution, for the points
            whose orbits a `Dense` recorder keeps.
        segment_tries: tries per lane per compiled call (the loop's
            iterations are converted from it); None: one call to the end.
        on_segment: `f(points_done, n_points, iterations_done,
            expected_iterations)` after each segment (the expectation from
            `cost`); may raise to stop.

    Returns:
        dict with `status (P,)`, `final (P, n)` (the state where each point
        ended), each recorder's outputs, `iterations` (of the busiest device),
        `n_lanes`, `n_devices`.
    """
    coeffs = jax.tree_util.tree_map(lambda a: np.asarray(a, dtype=float), coeffs)
    n_points = int(jax.tree_util.tree_leaves(coeffs)[0].shape[0])
    n = model.n_state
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
    chains = _chains(n_points, chains)
    dense = {int(p): int(k) for p, k in (dense or {}).items()}
    nsub = np.ones(n_points, np.int64)
    for p, k in dense.items():
        nsub[p] = k
    cost = n_rev * n_steps if cost is None else cost
    cost = np.broadcast_to(np.asarray(cost, dtype=float), (n_points,))
    n_devices = max(1, min(int(n_devices), len(chains)))
    if not 1 <= n_devices <= len(jax.devices()):
        raise ValueError(f"'n_devices' must be in [1, {len(jax.devices())}]")
    if n_lanes is None:
        n_lanes = lane_count(cost, n_devices, controller.max_lanes_per_device, chains)
    if n_lanes % n_devices:
        raise ValueError(f"'n_lanes' ({n_lanes}) must be a multiple of n_devices")
    recorders = tuple(recorders)
    controller = controller.for_points(n_steps, nsub, recorders)
    prog = Program(model, stepper, controller, recorders)
    layout = make_layout(
        chains, cost, n_devices, {p: int(n_keep[p] * k) for p, k in dense.items()}
    )
    sizes = Sizes(
        n_devices=n_devices,
        lanes=n_lanes // n_devices,
        points=layout.Pd,
        dense=layout.Fd,
        max_keep=int(n_keep.max()),
        max_nsub=int(nsub.max()),
        n_state=n,
    )
    data = _lane_data(layout, coeffs, y0, n_steps, n_rev, n_keep, nsub)
    lanes = _initial_lanes(prog, coeffs, sizes)
    bufs = _initial_buffers(prog, sizes)
    if n_devices > 1:
        sh = NamedSharding(
            Mesh(np.array(jax.devices()[:n_devices]), ("d",)), PartitionSpec("d")
        )
        data, lanes, bufs = jax.device_put((data, lanes, bufs), sh)
    else:
        lanes, bufs = jax.device_put((lanes, bufs))  # device buffers: donated
    per_advance = controller.tries_per_advance()
    seg = 2**31 - 1 if segment_tries is None else max(1, segment_tries // per_advance)
    expected = predicted_iterations(cost / per_advance, layout, sizes.lanes)
    fn = _compiled(n_devices)
    lanes, bufs, iters = _run_segments(
        fn, prog, data, lanes, bufs, n_points, seg, expected, on_segment
    )
    bufs = jax.device_get(bufs)
    out = {
        "status": _gather(bufs["status"], layout),
        "final": _gather(bufs["final"], layout),
    }
    for r in recorders:
        out.update(r.gather(bufs, layout))
    out.update(iterations=iters, n_lanes=n_lanes, n_devices=n_devices, layout=layout)
    return out


def _gather(buf, layout: Layout) -> np.ndarray:
    return gather_points(buf, layout, layout.n_points)
