"""Parameter sweeps: whole grids of operating points in one compiled program.

`sweep(params, over={"s": values})` runs every point of a 1-D grid (or a 2-D
map, with two names) on the lane engine (`rubjax._lanes`), chunk by chunk,
through the method's door (`rubjax._methods.run_method`). Any scalar field of
`Params` can be swept, and so can the speed ratio `s`.

What comes back is a record of named fields (`rubjax._record.Record`): the
engine's and each recorder's, as declared (`rubjax._recorder.Field`). The
chunk files (`rubjax._checkpoint`) and the `SweepResult` carry whatever
stored fields the record has, so a recorder passed as `sweep(...,
recorders=...)` reaches the result, its files and a resumed checkpoint with
no other change.

Modes:

* "independent" (the paper's protocol): every point starts from rest.
* "continuation": each point starts from the final state of the previous point
  along the first swept axis, sweeping "up" or "down" (a run-up or a
  coast-down). Where the system has coexisting attractors the two modes can
  land on different ones.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import math
import sys
import time
from collections.abc import Sequence

import jax
import numpy as np

from . import _io
from ._checkpoint import ChunkStore
from ._checks import check_choice, check_int, check_sweep_grid
from ._lanes import chain_start
from ._methods import AbstractMethod, AdaptiveStep, run_method
from ._names import SWEEPABLE, check_speed  # SWEEPABLE: what `over` may name
from ._params import Params
from ._record import Record, record_fields
from ._recorder.base import AbstractRecorder
from ._recorder.dense import Dense
from ._results import SweepResult, extra_fields, field_meta
from ._step_policy import fixed_step_counts
from ._vector_field import make_model, model_params, point_coefficients

__all__ = [
    "CHUNK_WORK",
    "SWEEPABLE",
    "Progress",
    "run_chunk_task",
    "sweep",
    "sweepable",
]


#: a chunk's work when `chunk_size` is not given: fixed-step point-steps, about
#: 30 s of run time at the fixed engine's ~150-200 ns per point-step (less
#: with the adaptive engine). A chunk is the unit of checkpoints.
CHUNK_WORK = 2e8

#: the default `chunk_size`: None cuts chunks by expected work (`CHUNK_WORK`)
DEFAULT_CHUNK = None


class Progress:
    """Prints `points done, elapsed, ETA` to stderr at most every `every` s.

    The one progress printer of the long runs (sweeps, figures, branches,
    bifset, basins): `update` rewrites one line in place (`\\r`), ended by its
    final report; `note` prints a whole line that says what phase starts, so
    that work with no count of its own (a compilation, a post-processing)
    is named while it runs. `total_points` None counts without a total (a
    branch, whose length is not known until it ends); `detail` adds where
    the work has got to (a parameter value) after the ETA.
    """

    def __init__(
        self,
        total_points: int | None,
        label: str = "sweep",
        every: float = 1.0,
        stream=None,
        enabled: bool = True,
        unit: str = "points",
    ):
        self.total = total_points
        self.label = label
        self.unit = unit
        self.every = every
        self.stream = sys.stderr if stream is None else stream
        self.enabled = enabled
        self.start = time.perf_counter()
        self._last = -math.inf
        self._open = False  # a line rewritten in place, not yet ended
        self.base_points = 0  # points finished in earlier chunks
        self.base_work = 0.0
        self.total_work = 1.0

    def update(
        self, points: int, work_done: float, final: bool = False, detail: str = ""
    ) -> None:
        now = time.perf_counter()
        if not self.enabled or (not final and now - self._last < self.every):
            return
        self._last = now
        elapsed = now - self.start
        frac = min(1.0, work_done / max(self.total_work, 1.0))
        eta = elapsed * (1 - frac) / frac if frac > 0 else math.inf
        eta_s = f"{eta:6.1f} s" if math.isfinite(eta) else "   ?  "
        count = f"{points}" if self.total is None else f"{points}/{self.total}"
        print(
            f"\r{self.label}: {count} {self.unit}, "
            f"{elapsed:6.1f} s elapsed, ETA {eta_s}"
            + (f", {detail}" if detail else ""),
            end="\n" if final else "",
            file=self.stream,
            flush=True,
        )
        self._open = not final

    def note(self, text: str) -> None:
        """One whole line, `label: text` (a phase that starts), after ending
        a line that `update` left open."""
        if not self.enabled:
            return
        lead = "\n" if self._open else ""
        print(f"{lead}{self.label}: {text}", file=self.stream, flush=True)
        self._open = False


def sweepable(model) -> tuple[str, ...]:
    """What `over` may name for `model`: `s` and every numeric parameter field."""
    ptype = model.params_type
    numeric = getattr(ptype, "NUMERIC", None)
    if numeric is None:
        numeric = tuple(
            f.name for f in dataclasses.fields(ptype) if not f.metadata.get("static")
        )
    return ("s", *numeric)


@dataclasses.dataclass(frozen=True)
class _Plan:
    """A sweep's grid, flattened in C order (the first axis is the slowest).

    Attributes:
        names, axes, shape: the swept names, their values and the grid shape.
        point_params: the parameters with one entry per point (P,) for swept fields.
        s: speed ratio per point, (P,).
        coeffs: the model's coefficients per point, (P,) NumPy arrays.
        n_steps: fixed steps per revolution per point, (P,) (the cost estimate
            of every method, and the step count of the fixed-step engine).
        chains: continuation chains (lists of point indices), or None.
    """

    names: tuple[str, ...]
    axes: tuple[np.ndarray, ...]
    shape: tuple[int, ...]
    point_params: object
    s: np.ndarray
    coeffs: object
    n_steps: np.ndarray
    chains: list[list[int]] | None

    @property
    def n_points(self) -> int:
        return int(np.prod(self.shape))


def _chains(mode: str, direction: str, shape) -> list[list[int]] | None:
    """Continuation chains run along the first axis, one per value of the second."""
    if mode != "continuation":
        return None
    first = np.arange(shape[0])
    if direction == "down":
        first = first[::-1]
    inner = shape[1] if len(shape) == 2 else 1
    return [[int(i * inner + j) for i in first] for j in range(inner)]


def _plan(mdl, params, over, s, method, mode, direction, n_rev) -> _Plan:
    names, axes = check_sweep_grid(over, sweepable(mdl))
    if "s" in names:
        if s is not None:
            raise ValueError("'s' is swept: do not also pass s=...")
    elif s is None:
        raise ValueError(f"sweeping {names} needs a fixed speed ratio: pass s=...")
    mesh = np.meshgrid(*axes, indexing="ij")
    flat = {n: m.ravel() for n, m in zip(names, mesh, strict=True)}
    shape = tuple(len(a) for a in axes)
    n_points = int(np.prod(shape))
    if "s" not in flat and np.ndim(check_speed(s)) != 0:
        raise ValueError(f"'s' must be a scalar when not swept, got {s!r}")
    s_flat = flat.pop("s") if "s" in flat else np.full(n_points, float(s))
    check_speed(s_flat)
    # dataclasses.replace runs the constructor: swept values are range-checked.
    point_params = dataclasses.replace(params, **flat) if flat else params
    n_steps = np.broadcast_to(
        fixed_step_counts(mdl, point_params, s_flat, method.steps_per_period),
        (n_points,),
    ).copy()
    method.check_budget(s_flat, n_steps, n_rev)
    return _Plan(
        names=names,
        axes=axes,
        shape=shape,
        point_params=point_params,
        s=s_flat,
        coeffs=point_coefficients(mdl, point_params, s_flat),
        n_steps=n_steps,
        chains=_chains(mode, direction, shape),
    )


def _chunks(groups: list[list[int]], work: np.ndarray, chunk_size: int | None):
    """Cut groups of points (single points, or whole chains) into chunks.

    With `chunk_size`, a fixed number of points per chunk; without, chunks of
    about `CHUNK_WORK` fixed-step point-steps each (tens of seconds of run
    time), so that a long sweep checkpoints regularly and a short one is one
    chunk.
    """
    if chunk_size is not None:
        per_chunk = max(1, chunk_size // max(1, len(groups[0])))
        return [groups[i : i + per_chunk] for i in range(0, len(groups), per_chunk)]
    chunks, current, load = [], [], 0.0
    for g in groups:
        current.append(g)
        load += float(np.sum(work[g]))
        if load >= CHUNK_WORK:
            chunks.append(current)
            current, load = [], 0.0
    if current:
        chunks.append(current)
    return chunks


@dataclasses.dataclass(frozen=True)
class ChunkTask:
    """Everything one chunk needs, in plain (picklable) values: a cluster task.

    Attributes:
        model, method: the model and integration method (equinox modules).
        coeffs: the coefficients of the chunk's points, (p,) NumPy arrays.
        n_steps: fixed steps per revolution per point, (p,).
        chains: continuation chains in local point indices, or None.
        n_rev, n_keep: the protocol.
        devices: JAX devices to use (None: all the process has).
        dense_points: local indices of the points whose orbits are recorded.
        recorders: the caller's recorders, after the method's own.
    """

    model: object
    method: object
    coeffs: object
    n_steps: np.ndarray
    chains: list[list[int]] | None
    n_rev: int
    n_keep: int
    devices: int | None = None
    dense_points: tuple[int, ...] = ()
    recorders: tuple[AbstractRecorder, ...] = ()


def _chunk_task(
    plan: _Plan, pts, chains, mdl, method, n_rev, n_keep, devices, dense, recorders
):
    local = {int(p): i for i, p in enumerate(pts)}
    return ChunkTask(
        model=mdl,
        method=method,
        coeffs=jax.tree_util.tree_map(lambda a: np.asarray(a)[pts], plan.coeffs),
        n_steps=plan.n_steps[pts],
        chains=None if chains is None else [[local[p] for p in g] for g in chains],
        n_rev=n_rev,
        n_keep=n_keep,
        devices=devices,
        dense_points=tuple(local[p] for p in dense if p in local),
        recorders=recorders,
    )


#: tries per lane in the first compiled call (a few ms to ~0.1 s); the
#: engine lengthens later calls to `rubjax._lanes.SEGMENT_S`, so progress is
#: reported often at little cost
SEGMENT_TRIES = 4096


def run_chunk_task(task: ChunkTask, on_fraction=None) -> Record:
    """Run one chunk on the lane engine: in this process, or on a cluster worker.

    Returns the chunk's `Record` (its points in order: the engine's fields,
    the method's recorders' and the task's; `dense` maps the task's local
    indices of `dense_points` to their orbits); `on_fraction(points_done,
    fraction_of_work)` is called between segments.
    """

    def on_segment(points_done, n_total, iterations, expected):
        if on_fraction is not None:
            on_fraction(points_done, min(iterations / expected, 0.999))

    out = run_method(
        task.model,
        task.method,
        task.coeffs,
        n_rev=task.n_rev,
        n_keep=task.n_keep,
        n_steps=task.n_steps,
        chains=task.chains,
        recorders=task.method.recorders(task.recorders),
        dense_points=task.dense_points,
        n_devices=task.devices,
        segment_tries=SEGMENT_TRIES,
        on_segment=on_segment,
    )
    return out


def _run_chunks(mdl, method, plan, chunks, store, prog, fields, *, client=None, **kw):
    """Run (or load from the checkpoint) every chunk; the sweep's `Record`.

    The record holds, for every point in flat grid order, each stored field
    of `fields` (`Field.stored`: `(P, *shape)`, whatever the recorders
    declare), and the dense orbits `{point: (n_keep * DENSE_POINTS_PER_REV,
    n_state)}` of the chunks run here. A field a loaded chunk predates
    (`rubjax._checkpoint.MAY_LACK`: `revolutions`) reads n_rev there.
    """
    n_points = plan.n_points
    kept = tuple(f for f in fields if f.stored or not f.per_point)
    legacy = {"revolutions": kw["n_rev"]}
    values: dict = {f.name: {} for f in kept if not f.per_point}
    work = kw["n_rev"] * plan.n_steps
    points = [np.array([p for g in chunk for p in g]) for chunk in chunks]

    def finished(ci, out):
        pts = points[ci]
        if store is not None and not store.has(ci):
            store.save(ci, pts, out, fields)
        for f in kept:
            if not f.per_point:
                for local, v in out.get(f.name, {}).items():
                    values[f.name][int(pts[local])] = v
            elif f.name in out:
                a = np.asarray(out[f.name])
                if f.name not in values:
                    fill = legacy.get(f.name, 0)
                    values[f.name] = np.full((n_points, *a.shape[1:]), fill, f.dtype)
                values[f.name][pts] = a
        prog.base_points += len(pts)
        prog.base_work += float(np.sum(work[pts]))
        prog.update(prog.base_points, prog.base_work)

    todo = []
    for ci, pts in enumerate(points):
        if store is not None and store.has(ci):
            finished(ci, store.load(ci, pts, fields))
        else:
            chains = chunks[ci] if plan.chains is not None else None
            todo.append((ci, _chunk_task(plan, pts, chains, mdl, method, **kw)))
    if client is not None:
        from ._distributed import run_on_cluster

        run_on_cluster(client, run_chunk_task, todo, finished)
    else:
        for ci, task in todo:
            chunk_work = float(np.sum(work[points[ci]]))

            def on_fraction(done, frac, chunk_work=chunk_work):
                prog.update(prog.base_points + done, prog.base_work + frac * chunk_work)

            finished(ci, run_chunk_task(task, on_fraction))
    prog.update(n_points, prog.total_work, final=True)
    for f in kept:  # a field no chunk had (all loaded from older files)
        if f.name not in values:
            values[f.name] = np.full(n_points, legacy[f.name], f.dtype)
    return Record(kept, {f.name: values[f.name] for f in kept})


def _exponents(mdl, method, plan, final, status, lyapunov, n_rev, n_keep):
    """Lyapunov exponents of every point, each from the state it started from."""
    from ._chaos.lyapunov import lyapunov_points

    if lyapunov not in (True, "spectrum"):
        raise ValueError(
            f"'lyapunov' must be True, False or 'spectrum', got {lyapunov!r}"
        )
    # Continuation: a point starts where its predecessor ended (or from rest
    # after a failed one), by the engine's own rule.
    prev = np.full(plan.n_points, -1)
    for chain in plan.chains or ():
        for a, b in itertools.pairwise(chain):
            prev[b] = a
    before = np.maximum(prev, 0)
    rest = np.zeros((mdl.n_state, plan.n_points))
    y0 = chain_start(prev >= 0, status[before], final[before].T, rest)
    out = lyapunov_points(
        mdl,
        plan.coeffs,
        plan.n_steps,
        n_rev=n_rev,
        n_keep=n_keep,
        spectrum=lyapunov == "spectrum",
        y0=np.asarray(y0).T,
        solver=method.tangent_solver,
    )
    return np.asarray(out.exponents)


@contextlib.contextmanager
def _cluster(client):
    """The Dask client to use (None: run here); one rubjax starts is closed after."""
    if client is None:
        yield None
        return
    from ._distributed import connect

    dask_client, owned = connect(client)
    try:
        yield dask_client
    finally:
        if owned:
            dask_client.close()
            if dask_client.cluster is not None:
                dask_client.cluster.close()


def _lane_method(method) -> None:
    """Refuse a method that does not run on the lane engine."""
    if not isinstance(method, AbstractMethod) or not method.runs_on_lanes:
        raise TypeError(
            "sweep's 'method' must be AdaptiveStep(...) or FixedStep(...) or "
            f"Classic(...) (the methods on the lane engine), got {method!r}"
        )


def _sweep_metadata(params, mdl, method, plan, n_rev, n_keep, mode, direction, s):
    """The results file's metadata: parameters, model, method, protocol, grid."""
    return _io.metadata(
        params,
        model=mdl,
        method=method,
        protocol=dict(
            n_rev=n_rev,
            n_keep=n_keep,
            mode=mode,
            direction=direction,
            start="rest" if mode == "independent" else "previous point",
            sample_times="t = m T, m = n_rev-n_keep+1 .. n_rev",
            s=None if s is None else float(s),
        ),
        swept=list(plan.names),
    )


def _recorders(recorders, method, mdl, names, dense) -> tuple[tuple, tuple, dict]:
    """The caller's recorders, checked; the run's fields; and what the
    metadata says of them (nothing without any, so that the metadata and the
    checkpoint fingerprint of a plain sweep do not change).

    With `dense` points the fields include the `Dense` recorder's, which the
    engine adds for them (`run_method`), so that the orbits are kept.
    """
    recorders = tuple(recorders)
    for r in recorders:
        if not isinstance(r, AbstractRecorder):
            raise TypeError(
                "'recorders' must hold recorders (subclasses of "
                f"rubjax._recorder.AbstractRecorder), got {r!r}"
            )
    run_with = method.recorders(recorders)
    if dense and not any(isinstance(r, Dense) for r in run_with):
        run_with = (*run_with, Dense())
    fields = record_fields(run_with)
    extra = extra_fields(fields, names, mdl.state_names)
    if not recorders:
        return recorders, fields, {}
    return (
        recorders,
        fields,
        {"recorders": [repr(r) for r in recorders], **field_meta(extra)},
    )


def _store(checkpoint, meta, plan, resume, chunk_size) -> ChunkStore | None:
    """The checkpoint folder's chunk store, or None without one."""
    if checkpoint is None:
        return None
    return ChunkStore(
        checkpoint,
        meta,
        grid=dict(zip(plan.names, plan.axes, strict=True)),
        resume=resume,
        chunk_size=chunk_size if chunk_size is not None else f"work:{CHUNK_WORK:g}",
    )


def _dense_points(dense, method, n_points: int) -> tuple[int, ...]:
    """The flat indices of the points whose orbits are recorded, checked."""
    dense = tuple(int(i) for i in dense)
    if dense and not method.records_dense:
        raise ValueError("'dense' orbits need method=AdaptiveStep(...)")
    if any(not 0 <= i < n_points for i in dense):
        raise ValueError(f"'dense' indices must lie in [0, {n_points})")
    return dense


def _check_options(mode, direction, n_rev, n_keep, chunk_size, method, progress):
    check_choice("mode", mode, ("independent", "continuation"))
    check_choice("direction", direction, ("up", "down"))
    n_rev = check_int("n_rev", n_rev, minimum=1)
    n_keep = check_int("n_keep", n_keep, minimum=1, maximum=n_rev)
    if chunk_size is not None:
        chunk_size = check_int("chunk_size", chunk_size, minimum=1)
    _lane_method(method)
    if not isinstance(progress, bool | Progress):
        raise TypeError(
            f"'progress' must be True, False or a Progress, got {progress!r}"
        )
    return n_rev, n_keep, chunk_size


def sweep(
    params: Params | None = None,
    over: dict | None = None,
    *,
    s: float | None = None,
    model="torsional",
    contact="switched",
    equations: str = "printed",
    mode: str = "independent",
    direction: str = "up",
    n_rev: int = 500,
    n_keep: int = 125,
    method=None,
    chunk_size: int | None = DEFAULT_CHUNK,
    devices: int | None = None,
    progress: bool | Progress = True,
    checkpoint=None,
    resume: bool = False,
    client=None,
    lyapunov: bool | str = False,
    dense=(),
    recorders: Sequence[AbstractRecorder] = (),
) -> SweepResult:
    """Simulate every point of a parameter grid; return its Poincaré samples.

    Args:
        params: base parameters (Table 1 by default); swept fields override.
        over: one or two names from `sweepable(model)` (`s` and the numeric
            parameter fields; `SWEEPABLE` for the rotor) mapped to 1-D grids,
            e.g. `{"s": np.arange(0.5, 4, 0.01)}` or `{"s": ..., "rts": ...}`.
        s: the speed ratio when `s` is not swept.
        model, contact, equations: as in `simulate`.
        mode: "independent" (each point from rest) or "continuation" (each
            point from the previous point's final state along the first axis).
        direction: "up" or "down", the order of a continuation sweep.
        n_rev, n_keep: revolutions integrated and kept, as in `simulate`.
        method: `AdaptiveStep()` (default: per-lane error control, the
            cheapest at the documented accuracy), `FixedStep()` (a whole
            number of RK4 steps per revolution) or `Classic()` (ode45).
        chunk_size: points per chunk (memory bound and checkpoint unit); by
            default chunks of about `CHUNK_WORK` point-steps (tens of seconds).
        devices: JAX devices to spread the lanes over (default: all).
        progress: print progress to stderr (or pass a `Progress`).
        checkpoint: optional folder; each finished chunk is saved there, and
            with `resume=True` finished chunks are loaded instead of rerun.
        client: run the chunks on a Dask cluster: a `distributed.Client`, a
            scheduler address ("tcp://host:8786"), or "local:N" for a local
            cluster of N worker processes (needs `pip install rubjax[distributed]`).
            Each chunk is one task on one worker, with all of that worker's
            cores; results are bit-identical to a run in this process.

        lyapunov: also compute the largest Lyapunov exponent of every point
            (True), or the whole spectrum ("spectrum"), from the tangent
            dynamics of the fixed-step RK4 map (`rubjax.lyapunov`), each point
            from the state the sweep started it from; about 1.9x the CPU time
            of a fixed-step sweep. In `res.lyapunov`, 1/s.

        dense: flat indices (C order) of grid points whose whole orbit over the
            kept revolutions is also recorded, at `DENSE_POINTS_PER_REV`
            instants per revolution (adaptive method only; steps also end on
            those instants, so these points' samples differ from an
            unrecorded run at the tolerance level). In `res.dense`.

        recorders: more outputs: recorders (`rubjax._recorder.AbstractRecorder`
            subclasses) run after the method's own. Each stored field a
            recorder declares (`fields()`) comes back in `res.fields[name]`,
            `(*grid, *shape)`, and is written to the result's files and the
            checkpoint's chunks; the recorders' reprs and fields enter the
            metadata (and so the checkpoint's fingerprint).

    Returns:
        A `SweepResult` (grid, samples, status, final states, metadata, and
        the `recorders`' fields), built from the sweep's record.
    """
    mdl = make_model(model, contact, equations)
    params = model_params(mdl, params)
    if over is None:
        raise ValueError("'over' is required, e.g. over={'s': [1.0, 2.0, 3.0]}")
    method = AdaptiveStep() if method is None else method
    n_rev, n_keep, chunk_size = _check_options(
        mode, direction, n_rev, n_keep, chunk_size, method, progress
    )
    if resume and checkpoint is None:
        raise ValueError("'resume=True' needs a checkpoint folder: pass checkpoint=...")
    plan = _plan(mdl, params, over, s, method, mode, direction, n_rev)
    meta = _sweep_metadata(params, mdl, method, plan, n_rev, n_keep, mode, direction, s)
    dense = _dense_points(dense, method, plan.n_points)
    recorders, fields, described = _recorders(
        recorders, method, mdl, plan.names, bool(dense)
    )
    meta.update(described)
    prog = (
        progress
        if isinstance(progress, Progress)
        else Progress(plan.n_points, label=f"{mdl.name} sweep", enabled=progress)
    )
    work = n_rev * plan.n_steps
    prog.total_work = float(np.sum(work))
    groups = plan.chains or [[p] for p in range(plan.n_points)]
    chunks = _chunks(groups, work, chunk_size)
    store = _store(checkpoint, meta, plan, resume, chunk_size)
    with _cluster(client) as dask_client:
        record = _run_chunks(
            mdl,
            method,
            plan,
            chunks,
            store,
            prog,
            fields,
            client=dask_client,
            n_rev=n_rev,
            n_keep=n_keep,
            devices=devices,
            dense=dense,
            recorders=recorders,
        )
    exponents = None
    if lyapunov:
        exponents = _exponents(
            mdl, method, plan, record["final"], record["status"], lyapunov, n_rev,
            n_keep,
        )  # fmt: skip
        exponents = exponents.reshape(*plan.shape, *exponents.shape[1:])
    return SweepResult.from_record(
        record,
        names=plan.names,
        axes=plan.axes,
        n_steps=plan.n_steps.reshape(plan.shape),
        state_names=mdl.state_names,
        meta=meta,
        lyapunov=exponents,
        settles=method.settles,
    )
