"""Sweeps on a Dask cluster: the same bits as one process, none lost to a dead worker.

A `LocalCluster` of two worker processes on loopback (one XLA device each)
runs a small sweep chunk by chunk. Each test here pays the cluster's start-up
(two fresh processes importing JAX), so they share one cluster.
"""

from __future__ import annotations

import os
import signal
import sys
import time

import numpy as np
import pytest

import rubjax as rj
from rubjax._sweep import Progress

#: Dask clusters of worker processes, each compiling its own programs
pytestmark = pytest.mark.slow

distributed = pytest.importorskip("distributed")

GRID = {"s": np.array([0.5, 1.0, 1.4, 2.0, 2.85, 3.85])}
KW = dict(n_rev=20, n_keep=5, progress=False, chunk_size=1, method=rj.FixedStep())


@pytest.fixture(scope="module")
def reference():
    return rj.sweep(over=GRID, **KW)


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    from rubjax._distributed import connect

    cache = str(tmp_path_factory.mktemp("xla-cache"))
    c, owned = connect("local:2", cache_dir=cache)
    assert owned
    yield c
    c.close()
    c.cluster.close()


def test_cluster_sweep_is_bit_identical(client, reference):
    res = rj.sweep(over=GRID, client=client, **KW)
    np.testing.assert_array_equal(res.samples, reference.samples)
    np.testing.assert_array_equal(res.status, reference.status)
    np.testing.assert_array_equal(res.final, reference.final)


class _KillAWorker(Progress):
    """Kills one worker process (SIGKILL) when the first chunk comes back."""

    def __init__(self, client, n):
        super().__init__(n, enabled=False)
        self.client = client
        self.killed = None

    def update(self, points, work_done, final=False):
        if self.killed is None and points > 0:
            pids = self.client.run(os.getpid)
            self.killed = sorted(pids.values())[0]
            os.kill(self.killed, signal.SIGKILL)


@pytest.mark.skipif(sys.platform == "win32", reason="needs POSIX signals")
def test_a_killed_worker_loses_nothing(client, reference, tmp_path):
    prog = _KillAWorker(client, len(GRID["s"]))
    ck = tmp_path / "ck"
    kw = {**KW, "progress": prog}
    res = rj.sweep(over=GRID, client=client, checkpoint=ck, **kw)
    assert prog.killed is not None
    np.testing.assert_array_equal(res.samples, reference.samples)
    # every chunk reached the checkpoint folder, so a resume computes nothing
    assert len(list(ck.glob("chunk_*.npz"))) == len(GRID["s"])
    again = rj.sweep(over=GRID, checkpoint=ck, resume=True, **KW)
    np.testing.assert_array_equal(again.samples, reference.samples)


def test_unreachable_scheduler_fails_fast():
    t0 = time.perf_counter()
    with pytest.raises(OSError, match=r"cannot reach the Dask scheduler at"):
        rj.sweep(over={"s": [1.0]}, client="tcp://127.0.0.1:9", **KW)
    assert time.perf_counter() - t0 < 30.0  # CONNECT_TIMEOUT_S plus slack


@pytest.mark.parametrize(
    "address, match",
    [
        ("local:0", r"'local:N' needs a positive number of workers"),
        ("local:two", r"'local:N' needs a positive number of workers"),
        ("somehost", r"has no port"),
        ("", r"'client' must be"),
    ],
)
def test_bad_addresses_are_refused(address, match):
    with pytest.raises(ValueError, match=match):
        rj.sweep(over={"s": [1.0]}, client=address, **KW)


def test_missing_dask_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ImportError, match=r"pip install 'rubjax\[distributed\]'"):
        rj.sweep(over={"s": [1.0]}, client="local:1", **KW)


def test_cli_bad_scheduler_is_one_line_exit_2(tmp_path, capsys):
    from rubjax.cli import main

    out = tmp_path / "s.npz"
    argv = ["sweep", "--param", "s", "--values", "1.0", "--n-rev", "2"]
    argv += ["--n-keep", "1", "--method", "fixed", "--out", str(out)]
    assert main([*argv, "--scheduler", "local:zero"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'local:N' needs a positive number" in err[0]
    assert main([*argv, "--scheduler", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "cannot reach the Dask scheduler" in err[-1]
