"""What a recorder provides: what the lane engine keeps of each point's run.

A recorder owns some per-point output buffers and, if it needs one, a
per-lane state. The engine calls `start` for the lanes that take a new point,
and `record` in every iteration where some lane reached an instant or
finished its point (under one `lax.cond`, so iterations without either pay
nothing). `gather` puts its buffers back in point order on the host.

A recorder declares its outputs (`fields`: name, shape per point, dtype,
unit), and everything downstream goes by those declarations: the engine's
`rubjax._lanes.Record`, the sweep's chunk files (`rubjax._checkpoint`) and
its result (`rubjax._results.SweepResult`). A new output is a new recorder;
nothing else changes.
"""

from __future__ import annotations

import abc
from typing import Any, ClassVar, NamedTuple

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from .._shapes import LaneBool, LaneFloat, LaneInt, LaneState

__all__ = [
    "AbstractRecorder",
    "AbstractStatelessRecorder",
    "Field",
    "Moment",
    "Sizes",
    "check_values",
    "components",
    "gather_points",
    "put",
]


class Field(NamedTuple):
    """One output of the lane engine, as a recorder (or the engine) declares it.

    Attributes:
        name: the key in the record, the chunk files and the result file.
        shape: the shape of one point's value, as dimension names or ints:
            `()` a scalar, `("n_keep", "n_state")` the samples. Names that
            recur across fields must take one size in one record (the
            checkpoint's and the result's shape checks).
        dtype: the NumPy dtype of the values ("float64", "int32", ...).
        unit: the unit ("SI" for states in the model's units, "1/s", "" for
            counts and codes).
        doc: what it holds, one line (shown in the result's documentation).
        stored: written to chunk checkpoints and result files; False for a
            run's diagnostics (the tries per point) and for dense orbits.
        per_point: the value is an array `(P, *shape)` over the points; False
            for a mapping `{point: array}` (the dense orbits of a few points).
    """

    name: str
    shape: tuple[str | int, ...]
    dtype: str
    unit: str
    doc: str
    stored: bool = True
    per_point: bool = True


#: dtype kinds that count as one (a file's int32 codes read as int64 ones)
_KINDS = {"i": "integer", "u": "integer", "f": "float", "b": "bool", "c": "complex"}


def check_values(fields, values: dict, lead: tuple[int, ...], where: str) -> None:
    """Raise `ValueError` (naming `where`) unless every per-point field in
    `values` has shape `(*lead, *field.shape)` and its declared kind of dtype.

    A dimension named in several fields (`"n_state"`, `"n_keep"`) must have
    one size across them; a missing field is an error.
    """
    sizes: dict[str, int] = {}
    for f in fields:
        if not f.per_point:
            continue
        if f.name not in values:
            raise ValueError(f"{where}: the field {f.name!r} is missing")
        a = np.asarray(values[f.name])
        tail = a.shape[len(lead) :]
        ok = a.shape[: len(lead)] == tuple(lead) and len(tail) == len(f.shape)
        for dim, size in zip(f.shape, tail, strict=False):
            want = sizes.setdefault(dim, size) if isinstance(dim, str) else dim
            ok = ok and size == want
        if not ok:
            expected = (*lead, *(sizes.get(d, d) for d in f.shape))
            raise ValueError(
                f"{where}: {f.name!r} has shape {a.shape}, expected {expected}"
            )
        kind = _KINDS.get(np.dtype(f.dtype).kind)
        if _KINDS.get(a.dtype.kind) != kind:
            raise ValueError(
                f"{where}: {f.name!r} has dtype {a.dtype}, expected {kind}s ({f.dtype})"
            )


class Sizes(eqx.Module):
    """The shapes a recorder sizes its buffers by (host integers, static)."""

    n_devices: int = eqx.field(static=True)
    lanes: int = eqx.field(static=True)  # per device
    points: int = eqx.field(static=True)  # padded points per device
    dense: int = eqx.field(static=True)  # padded dense points per device
    max_keep: int = eqx.field(static=True)  # the most kept revolutions of a point
    max_nsub: int = eqx.field(static=True)  # the most dense instants per revolution
    n_state: int = eqx.field(static=True)


class Moment(eqx.Module):
    """One iteration's news for the recorders (lanes last, B lanes).

    Attributes:
        pt: each lane's point (local index on its device), -1 when idle.
        slot: the point's dense-orbit slot, -1 when its orbit is not recorded.
        at: the state at the instant reached, or the failing state, `(n, B)`.
        instant: the lane reached an instant (and did not fail there).
        rev_end: ... and it is the end of a revolution.
        kept: ... of a kept revolution; `sample` is its index among them.
        dense: ... an instant of a recorded orbit; `dense_index` its index.
        done: the lane finished its point (`code` its status).
        T: the point's period, s; n_keep: its kept revolutions.
        accepted, rejected: the point's tries so far.
        rev: the point's revolutions done.
        end: the state the point ends with, where `done` (`at`, or with
            settling the cycle's state at revolution n_rev).
        period: with settling (`rubjax._settle`), the period of the cycle
            the lane's point settled on in this iteration (0: it did not);
            `ring` the lanes' last revolution-end states `(L, n, B)`. Both
            None without settling.
    """

    pt: LaneInt
    slot: LaneInt
    at: LaneState
    instant: LaneBool
    rev_end: LaneBool
    kept: LaneBool
    sample: LaneInt
    dense: LaneBool
    dense_index: LaneInt
    done: LaneBool
    code: LaneInt
    T: LaneFloat
    n_keep: LaneInt
    accepted: LaneInt
    rejected: LaneInt
    rev: LaneInt
    end: LaneState
    period: LaneInt | None = None
    ring: Float[Array, "L n B"] | None = None


def put(bufs: dict, mask, rows, values: dict, *index) -> dict:
    """`bufs[k][rows, *index] = values[k]` for the masked lanes only.

    The other lanes' row is out of bounds, so the scatter (`mode="drop"`)
    leaves it alone. `values` are per lane, lanes first.
    """
    out = dict(bufs)
    for k, v in values.items():
        row = jnp.where(mask, rows, bufs[k].shape[0])
        out[k] = bufs[k].at[(row, *index)].set(v, mode="drop")
    return out


def components(at, which: tuple[int, ...] | None):
    """The rows `which` of a state `(n, B)` (all of them for None)."""
    return at if which is None else at[np.asarray(which)]


class AbstractRecorder(eqx.Module):
    """Keeps part of each point's run (abstract; recorders are final).

    Attributes (class variables):
        needs_aligned_instants: the recorder changes the stepper's state at
            instants (the Lyapunov tangents' renormalisation), so every
            instant must fall on the end of an advance.
        fills_settled: its outputs are complete for a point that ends early
            on a cycle (`rubjax._settle`); the engine refuses settling with
            a recorder that cannot.
    """

    needs_aligned_instants: ClassVar[bool] = False
    fills_settled: ClassVar[bool] = False

    @abc.abstractmethod
    def fields(self) -> tuple[Field, ...]:
        """The outputs `gather` returns, declared (name, shape per point,
        dtype, unit): the record, the checkpoint and the result follow them."""

    @abc.abstractmethod
    def buffers(self, sizes: Sizes) -> dict[str, np.ndarray]:
        """Initial output buffers, each with a leading device axis (host)."""

    @abc.abstractmethod
    def lane_state(self, sizes: Sizes) -> PyTree[Any]:
        """Initial per-lane state (host arrays, leading device axis, lanes
        last), or None."""

    @abc.abstractmethod
    def start(self, state, need, model, c, y, step_state):
        """`(state, step_state)` for lanes taking a new point (`need`)."""

    @abc.abstractmethod
    def record(self, state, bufs: dict, m: Moment, step_state, model, c):
        """`(state, bufs, step_state)` after an iteration's instants and ends."""

    @abc.abstractmethod
    def gather(self, bufs: dict, layout) -> dict[str, Any]:
        """This recorder's outputs in point order (host arrays)."""


def gather_points(buf: np.ndarray, layout, n_points: int) -> np.ndarray:
    """A per-point buffer `(n_devices, Pd, ...)` back in point order `(P, ...)`."""
    gidx = layout.gidx
    mask = gidx >= 0
    out = np.empty((n_points, *buf.shape[2:]), dtype=buf.dtype)
    out[gidx[mask]] = np.asarray(buf)[mask]
    return out


class AbstractStatelessRecorder(AbstractRecorder):
    """A recorder that keeps no per-lane state, only its output buffers."""

    def lane_state(self, sizes):
        del sizes

    def start(self, state, need, model, c, y, step_state):
        del need, model, c, y
        return state, step_state
