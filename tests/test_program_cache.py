"""Traced programs kept on disk (`rubjax._program_cache.cached_jit`).

What must hold: a kept program gives exactly (bit for bit) what
`equinox.filter_jit` gives; a new process reads it back instead of tracing;
a damaged file (cut short, empty, garbage, one byte changed) is traced
again and replaced; calls that cannot be keyed or exported still run, through
`equinox.filter_jit`; different static arguments or shapes are different
programs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rubjax import _program_cache as pc


class Pair(NamedTuple):
    total: jnp.ndarray
    scaled: jnp.ndarray


pc.register_output(Pair)


def _work(x, power, k):
    """A small program with a loop, a static int and a NamedTuple output."""

    def body(_, y):
        return jnp.sin(y) ** power + 0.5 * y

    y = jnp.asarray(x)
    for _ in range(k):
        y = jax.lax.fori_loop(0, 5, body, y)
    return Pair(total=jnp.sum(y), scaled=y * 3.0)


@pytest.fixture()
def folder(tmp_path, monkeypatch):
    monkeypatch.setattr(pc, "program_folder", lambda: tmp_path)
    return tmp_path


def _same(a, b):
    for u, v in zip(a, b, strict=True):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))


def test_kept_program_equals_filter_jit(folder):
    x = jnp.linspace(0.1, 2.0, 7)
    want = eqx.filter_jit(_work)(x, 3, 2)
    got = pc.cached_jit(_work)(x, 3, 2)
    _same(got, want)
    assert isinstance(got, Pair)
    files = list(folder.glob("_work-*.jaxexport"))
    assert len(files) == 1
    # A new wrapper (as in a new process) reads the file and does not trace.
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(pc, "_export", lambda *a: pytest.fail("traced, not read back"))
        _same(pc.cached_jit(_work)(x, 3, 2), want)


def test_static_arguments_and_shapes_are_separate_programs(folder):
    f = pc.cached_jit(_work)
    x = jnp.linspace(0.1, 2.0, 7)
    f(x, 3, 2)
    f(x, 2, 2)  # another static value
    f(jnp.linspace(0.1, 2.0, 8), 3, 2)  # another shape
    assert len(list(folder.glob("_work-*.jaxexport"))) == 3
    _same(f(x, 2, 2), eqx.filter_jit(_work)(x, 2, 2))


def _cut_in_half(blob: bytes) -> bytes:
    return blob[: len(blob) // 2]


def _zero_length(blob: bytes) -> bytes:
    return b""


def _garbage(blob: bytes) -> bytes:
    return np.random.default_rng(0).bytes(len(blob))


def _one_flipped_byte(blob: bytes) -> bytes:
    # In the serialized StableHLO: jax.export.deserialize accepts such a file,
    # and calling the program fails or crashes the process.
    damaged = bytearray(blob)
    damaged[len(blob) // 2] ^= 0x10
    return bytes(damaged)


@pytest.mark.parametrize(
    "damage", [_cut_in_half, _zero_length, _garbage, _one_flipped_byte]
)
def test_damaged_file_is_traced_again_and_replaced(folder, monkeypatch, damage):
    x = jnp.linspace(0.1, 2.0, 7)
    pc.cached_jit(_work)(x, 3, 1)
    (path,) = folder.glob("_work-*.jaxexport")
    damaged = damage(path.read_bytes())
    path.write_bytes(damaged)
    exports = []
    real_export = pc._export
    monkeypatch.setattr(
        pc, "_export", lambda *a: exports.append(a[-1]) or real_export(*a)
    )
    _same(pc.cached_jit(_work)(x, 3, 1), eqx.filter_jit(_work)(x, 3, 1))
    assert exports == [path]  # traced again, not read
    blob = path.read_bytes()
    assert blob != damaged and pc._unpack(blob) is not None
    assert [p.name for p in folder.iterdir()] == [path.name]  # no temporary left
    # ...and the replacement is read back by the next process's wrapper.
    monkeypatch.setattr(pc, "_export", lambda *a: pytest.fail("traced, not read"))
    _same(pc.cached_jit(_work)(x, 3, 1), eqx.filter_jit(_work)(x, 3, 1))


class Unregistered(NamedTuple):
    value: jnp.ndarray


def test_calls_that_cannot_be_kept_still_run(folder):
    x = jnp.linspace(0.1, 2.0, 7)
    # A static argument whose repr is a memory address: no stable key.
    scale = pc.cached_jit(lambda v, fn: fn(v))
    np.testing.assert_array_equal(scale(x, lambda v: 2 * v), 2 * x)
    # An output type the file format cannot record: not exportable.
    wrap = pc.cached_jit(lambda v: Unregistered(v + 1.0))
    out = wrap(x)
    assert isinstance(out, Unregistered)
    np.testing.assert_array_equal(out.value, x + 1.0)
    assert not list(folder.iterdir())


def test_transformations_of_callers_still_compose(folder):
    # Inside a caller's vmap or grad the call is traced into the caller's
    # program (an exported program has no batching rule): no file, and the
    # same numbers as without the cache.
    f = pc.cached_jit(_work)
    xs = jnp.linspace(0.1, 2.0, 12).reshape(3, 4)
    got = jax.vmap(lambda x: f(x, 3, 1).total)(xs)
    want = jax.vmap(lambda x: _work(x, 3, 1).total)(xs)
    np.testing.assert_allclose(got, want, rtol=1e-15)
    g = jax.grad(lambda x: f(x, 3, 1).total)(xs[0])
    np.testing.assert_allclose(g, jax.grad(lambda x: _work(x, 3, 1).total)(xs[0]))
    assert not list(folder.iterdir())


def test_no_folder_no_files(monkeypatch, tmp_path):
    monkeypatch.setattr(pc, "program_folder", lambda: None)
    x = jnp.linspace(0.1, 2.0, 7)
    _same(pc.cached_jit(_work)(x, 3, 1), eqx.filter_jit(_work)(x, 3, 1))
    assert not list(tmp_path.iterdir())


_CHILD = """
import json, sys
import jax.monitoring
traced = []
jax.monitoring.register_event_duration_secs_listener(
    lambda name, secs, fun_name=None, **kw: traced.append(fun_name)
    if name.endswith("jaxpr_trace_duration") else None
)
import jax.numpy as jnp
sys.path.insert(0, sys.argv[1])
import test_program_cache as t
out = t.pc.cached_jit(t._work)(jnp.linspace(0.1, 2.0, 7), 3, 2)
print(json.dumps({"traced": "flat" in traced, "total": float(out.total)}))
"""


def test_a_new_process_reads_instead_of_tracing(tmp_path):
    env = dict(os.environ, RUBJAX_CACHE_DIR=str(tmp_path))
    here = os.path.dirname(__file__)
    runs = [
        json.loads(
            subprocess.run(
                [sys.executable, "-c", _CHILD, here],
                env=env,
                capture_output=True,
                text=True,
                check=True,
                timeout=300,
            ).stdout.strip()
        )
        for _ in range(2)
    ]
    assert runs[0]["traced"] and not runs[1]["traced"]
    assert runs[0]["total"] == runs[1]["total"]
