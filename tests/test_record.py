"""One named record out of the lane engine: a new output is one recorder.

A toy recorder, defined here and nowhere in the package (the largest |x| of
a point's kept samples, kept as a running maximum per lane), is passed to
`sweep(..., recorders=...)`. Its declared field comes back

* in the `SweepResult` (`res.fields`), equal to what the samples say, with
  the samples themselves unchanged by it;
* from the result's `.npz` (and NetCDF) file;
* from a checkpoint: a sweep interrupted after its first chunk, resumed,
  ends with the same field, bit for bit, and the first chunk's file holds it.

No module of rubjax names the toy field: it reaches the result and the
checkpoint by its declaration alone (`rubjax._recorder.Field`). Also: chunk
files written before `revolutions` existed still load, a declared field
that a file lacks is refused, and two recorders declaring one name are.

One compiled program serves the sweeps here (the same grid chunking, so the
same lane count); the plain sweep for comparison costs a second one.
"""

from __future__ import annotations

from typing import ClassVar

import jax.numpy as jnp
import numpy as np
import pytest

import rubjax as rj
from rubjax._checkpoint import ChunkStore
from rubjax._methods import LANE_RECORDERS
from rubjax._record import Record, record_fields
from rubjax._recorder.base import AbstractRecorder, Field, gather_points, put
from rubjax._sweep import Progress


class MaxAbsX(AbstractRecorder):
    """The largest |x| over each point's kept revolutions' samples, m."""

    fills_settled: ClassVar[bool] = False

    def fields(self):
        doc = "largest |x| over the kept samples"
        return (Field("max_abs_x", (), "float64", "m", doc),)

    def buffers(self, sizes):
        return {"max_abs_x": np.full((sizes.n_devices, sizes.points), np.nan)}

    def lane_state(self, sizes):
        return np.zeros((sizes.n_devices, sizes.lanes))

    def start(self, state, need, model, c, y, step_state):
        return jnp.where(need, 0.0, state), step_state

    def record(self, state, bufs, m, step_state, model, c):
        state = jnp.where(m.kept, jnp.maximum(state, jnp.abs(m.at[0])), state)
        return state, put(bufs, m.done, m.pt, {"max_abs_x": state}), step_state

    def gather(self, bufs, layout):
        out = gather_points(bufs["max_abs_x"], layout, layout.n_points)
        return {"max_abs_x": out}


GRID = {"s": np.array([0.9, 1.4, 2.85, 3.85])}
KW = dict(n_rev=12, n_keep=4, chunk_size=2, progress=False)
TOY = (MaxAbsX(),)


@pytest.fixture(scope="module")
def with_toy():
    return rj.sweep(over=GRID, recorders=TOY, **KW)


def test_the_toy_field_reaches_the_result(with_toy):
    res = with_toy
    assert set(res.fields) == {"max_abs_x"}
    np.testing.assert_array_equal(
        res.fields["max_abs_x"], np.max(np.abs(res.x), axis=-1)
    )
    assert res.meta["fields"]["max_abs_x"]["unit"] == "m"


@pytest.mark.slow
def test_the_toy_recorder_changes_nothing_else(with_toy):
    """The same bits as without it (a second compiled program, ~10 s)."""
    res = with_toy
    plain = rj.sweep(over=GRID, **KW)
    for name in ("samples", "status", "final"):
        np.testing.assert_array_equal(getattr(res, name), getattr(plain, name))
    assert plain.fields == {} and "fields" not in plain.meta


def test_the_toy_field_survives_the_files(with_toy, tmp_path):
    back = rj.SweepResult.load(with_toy.save(tmp_path / "r.npz"))
    np.testing.assert_array_equal(
        back.fields["max_abs_x"], with_toy.fields["max_abs_x"]
    )
    np.testing.assert_array_equal(back.samples, with_toy.samples)
    pytest.importorskip("xarray")
    nc = rj.SweepResult.load(with_toy.save(tmp_path / "r.nc"))
    np.testing.assert_array_equal(nc.fields["max_abs_x"], with_toy.fields["max_abs_x"])


class _StopAfter(Progress):
    """Raises KeyboardInterrupt at the first report after `n` points."""

    def __init__(self, n):
        super().__init__(len(GRID["s"]), enabled=False)
        self.n = n

    def update(self, points, work_done, final=False):
        if self.base_points >= self.n:
            raise KeyboardInterrupt


def test_the_toy_field_survives_a_resumed_checkpoint(with_toy, tmp_path):
    ck = tmp_path / "ck"
    with pytest.raises(KeyboardInterrupt):
        rj.sweep(
            over=GRID, checkpoint=ck, recorders=TOY, **{**KW, "progress": _StopAfter(2)}
        )
    chunks = sorted(ck.glob("chunk_*.npz"))
    assert [p.name for p in chunks] == ["chunk_00000.npz"]
    with np.load(chunks[0], allow_pickle=False) as z:
        np.testing.assert_array_equal(z["max_abs_x"], with_toy.fields["max_abs_x"][:2])
    # A checkpoint of one set of recorders is no checkpoint of another.
    with pytest.raises(ValueError, match="holds a different sweep"):
        rj.sweep(over=GRID, checkpoint=ck, resume=True, **KW)
    res = rj.sweep(over=GRID, checkpoint=ck, resume=True, recorders=TOY, **KW)
    for name in ("samples", "status", "final"):
        np.testing.assert_array_equal(getattr(res, name), getattr(with_toy, name))
    np.testing.assert_array_equal(res.fields["max_abs_x"], with_toy.fields["max_abs_x"])


# ---------------------------------------------------------------------------
# the declarations, without running anything


def _chunk_values(n, n_keep=3, n_state=4, with_revolutions=True):
    values = {
        "status": np.zeros(n, np.int32),
        "final": np.ones((n, n_state)),
        "samples": np.full((n, n_keep, n_state), 2.0),
    }
    if with_revolutions:  # int32, as the code before the record wrote it
        values["revolutions"] = np.full(n, 7, np.int32)
    return values


def _store(tmp_path, resume=False):
    return ChunkStore(tmp_path / "ck", {"a": 1}, {"s": np.arange(4.0)}, resume=resume)


def test_chunks_hold_the_declared_fields_and_old_chunks_still_load(tmp_path):
    fields = record_fields(LANE_RECORDERS)
    store = _store(tmp_path)
    store.save(0, np.array([0, 1]), _chunk_values(2), fields)
    # A chunk written before `revolutions` existed (the format is the same).
    old = {k: v for k, v in _chunk_values(2, with_revolutions=False).items()}
    store.save(
        1, np.array([2, 3]), {**old, "revolutions": None}, fields[:2] + fields[3:]
    )
    store = _store(tmp_path, resume=True)
    got = store.load(0, [0, 1], fields)
    assert sorted(got) == ["final", "revolutions", "samples", "status"]
    assert "accepted" not in got  # the tries are not stored (`Field.stored`)
    assert "revolutions" not in store.load(1, [2, 3], fields)
    with pytest.raises(ValueError, match="max_abs_x"):
        store.load(0, [0, 1], record_fields((*LANE_RECORDERS, *TOY)))


def test_chunks_refuse_values_unlike_their_declarations(tmp_path):
    fields = record_fields(LANE_RECORDERS)
    store = _store(tmp_path)
    bad = _chunk_values(2)
    bad["final"] = np.ones((2, 5))  # n_state 5, against the samples' 4
    store.save(0, np.array([0, 1]), bad, fields)
    with pytest.raises(ValueError, match=r"'samples' has shape \(2, 3, 4\), expect"):
        _store(tmp_path, resume=True).load(0, [0, 1], fields)


def test_sweep_refuses_what_is_not_a_recorder_or_takes_a_result_name():
    with pytest.raises(TypeError, match="'recorders' must hold recorders"):
        rj.sweep(over=GRID, recorders=[object()], **KW)

    class Clash(MaxAbsX):
        def fields(self):
            return (Field("x", (), "float64", "m", "a name the result uses"),)

    with pytest.raises(ValueError, match=r"fields \['x'\] take names"):
        rj.sweep(over=GRID, recorders=[Clash()], **KW)


def test_a_record_refuses_a_name_declared_twice_or_a_bad_shape():
    with pytest.raises(ValueError, match=r"'max_abs_x'.* twice"):
        record_fields((*TOY, *TOY))
    fields = record_fields(TOY)
    values = {**_chunk_values(3), "max_abs_x": np.zeros((3, 2))}
    values = {f.name: values[f.name] for f in fields}
    with pytest.raises(ValueError, match="'max_abs_x' has shape"):
        Record.checked(fields, values, 3)
    values["max_abs_x"] = np.zeros(3)
    rec = Record.checked(fields, values, 3, iterations=5)
    assert rec["revolutions"].dtype == np.int64 and rec.iterations == 5
    assert [f.name for f in rec.stored()] == [f.name for f in fields]
