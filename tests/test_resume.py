"""Interrupted work loses nothing; the same inputs give the same bits.

* CLI in a subprocess: `rubjax sweep --checkpoint` killed with SIGKILL after
  its first chunk, then `--resume`, ends bit-identical to an uninterrupted
  run (three separate processes); SIGINT exits 130 with one line and leaves
  only complete chunks.
* Python API: a sweep interrupted between chunks resumes to the same bits;
  a checkpoint folder refuses another sweep, another chunking, and reuse
  without resume; temporary files of a killed writer are cleaned up.
* Atomic writes: a failed write leaves the old file and no temporary.
* Determinism: repeated runs in one process, a subprocess with two XLA
  devices, and several lane packings (2 lanes with queues, chunks of 2,
  devices=1, the default, single-point chunks) all give bit-identical
  samples (docs/reliability.md).

The subprocess tests cost JAX's start-up and one compile each (~3-5 s).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from rubjax import SweepResult, _io, simulate, sweep
from rubjax._sweep import Progress

# A sweep of four one-point chunks of about half a second each (s = 0.005, the
# costliest speeds, at 100 revolutions), so that a signal sent when the first
# chunk file appears arrives while the run is still going.
SLOW = [
    "--param",
    "s",
    "--values",
    "0.005,0.0051,0.0052,0.0053",
    "--n-rev",
    "100",
    "--n-keep",
    "5",
    "--chunk-size",
    "1",
]
N_CHUNKS = 4


def _env():
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[1])
    return env


def _cli(args, cwd, **kw):
    return [sys.executable, "-m", "rubjax", "sweep", *args], dict(
        cwd=cwd, env=_env(), **kw
    )


def _run_until_first_chunk(args, cwd, chunk: Path, sig) -> tuple[int, str]:
    """Start the CLI, wait for `chunk` to appear, send `sig`; (status, stderr)."""
    cmd, kw = _cli(args, cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc = subprocess.Popen(cmd, **kw)
    deadline = time.monotonic() + 120
    while not chunk.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.01)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    return proc.returncode, err


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    d = tmp_path_factory.mktemp("full")
    cmd, kw = _cli([*SLOW, "--out", "full.npz"], d, capture_output=True, text=True)
    out = subprocess.run(cmd, **kw, timeout=300)
    assert out.returncode == 0, out.stderr
    return SweepResult.load(d / "full.npz")


def _assert_identical(a: SweepResult, b: SweepResult):
    for name in ("samples", "status", "final", "n_steps"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for x, y in zip(a.axes, b.axes, strict=True):
        np.testing.assert_array_equal(x, y)


def _chunks(ck: Path) -> list[Path]:
    return sorted(ck.glob("chunk_*.npz"))


@pytest.mark.slow
def test_sigint_then_sigkill_then_resume_is_bit_identical(tmp_path, uninterrupted):
    """SIGINT after the first chunk (exit 130, one line, complete chunks only),
    SIGKILL of the resumed run after its first new chunk, a last --resume: the
    result is bit-identical to the uninterrupted run (three processes)."""
    ck = tmp_path / "ck"
    args = [*SLOW, "--checkpoint", str(ck), "--out", "r.npz"]
    code, err = _run_until_first_chunk(
        args, tmp_path, ck / "chunk_00000.npz", signal.SIGINT
    )
    assert code == 130
    assert "Traceback" not in err
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip()]
    assert lines[-1] == (
        f"rubjax: interrupted; finished chunks are in {ck} (rerun with --resume)"
    )
    assert sum(ln.startswith("rubjax:") for ln in lines) == 1
    n_after_sigint = len(_chunks(ck))
    assert 1 <= n_after_sigint < N_CHUNKS, "the interrupt came too late"
    assert not list(ck.glob(".*.tmp")) and not (tmp_path / "r.npz").exists()
    # Every chunk left is complete and holds exactly the uninterrupted numbers.
    flat = uninterrupted.samples.reshape(-1, *uninterrupted.samples.shape[-2:])
    for path in _chunks(ck):
        arrays, _ = _io.load_npz(path)
        np.testing.assert_array_equal(arrays["samples"], flat[arrays["points"]])

    nxt = ck / f"chunk_{n_after_sigint:05d}.npz"
    code, _ = _run_until_first_chunk([*args, "--resume"], tmp_path, nxt, signal.SIGKILL)
    assert code == -signal.SIGKILL
    assert len(_chunks(ck)) < N_CHUNKS, "the kill came too late"
    assert not (tmp_path / "r.npz").exists()

    cmd, kw = _cli([*args, "--resume"], tmp_path, capture_output=True, text=True)
    out = subprocess.run(cmd, **kw, timeout=300)
    assert out.returncode == 0, out.stderr
    assert len(_chunks(ck)) == N_CHUNKS and not list(ck.glob(".*.tmp"))
    _assert_identical(SweepResult.load(tmp_path / "r.npz"), uninterrupted)


# ---------------------------------------------------------------------------
# the Python API

GRID = {"s": np.array([0.5, 1.0, 1.4, 2.0, 2.85, 3.85])}
KW = dict(n_rev=20, n_keep=5, progress=False)


@pytest.fixture(scope="module")
def reference():
    return sweep(over=GRID, **KW)


class _StopAfter(Progress):
    """Raises KeyboardInterrupt at the first progress report after `n` points."""

    def __init__(self, n):
        super().__init__(6, enabled=False)
        self.n = n

    def update(self, points, work_done, final=False):
        if self.base_points >= self.n:
            raise KeyboardInterrupt


def test_interrupted_sweep_resumes_bit_identical(tmp_path, reference):
    ck = tmp_path / "ck"
    kw = {**KW, "chunk_size": 2}
    with pytest.raises(KeyboardInterrupt):
        sweep(over=GRID, checkpoint=ck, **{**kw, "progress": _StopAfter(2)})
    assert [p.name for p in sorted(ck.glob("chunk_*.npz"))] == ["chunk_00000.npz"]
    _assert_identical(sweep(over=GRID, checkpoint=ck, resume=True, **kw), reference)
    # A finished checkpoint resumes to the same result without computing.
    _assert_identical(sweep(over=GRID, checkpoint=ck, resume=True, **kw), reference)


def test_checkpoint_refuses_mixing(tmp_path):
    ck = tmp_path / "ck"
    kw = {**KW, "chunk_size": 3}
    sweep(over={"s": [1.0, 2.0]}, checkpoint=ck, **kw)
    with pytest.raises(ValueError, match="already holds a sweep; pass resume=True"):
        sweep(over={"s": [1.0, 2.0]}, checkpoint=ck, **kw)
    with pytest.raises(ValueError, match="holds a different sweep"):
        sweep(over={"s": [1.0, 2.5]}, checkpoint=ck, resume=True, **kw)
    with pytest.raises(ValueError, match="holds a different sweep"):
        sweep(over={"s": [1.0, 2.0]}, checkpoint=ck, resume=True, **{**kw, "n_rev": 21})
    with pytest.raises(
        ValueError, match=r"cut into chunks of 3 points; resume with chunk_size=3"
    ):
        sweep(
            over={"s": [1.0, 2.0]},
            checkpoint=ck,
            resume=True,
            **{**kw, "chunk_size": 1},
        )
    (ck / "manifest.json").write_text("{broken")
    with pytest.raises(ValueError, match=r"manifest\.json' is damaged"):
        sweep(over={"s": [1.0, 2.0]}, checkpoint=ck, resume=True, **kw)


def test_damaged_chunk_and_stale_temporaries(tmp_path, reference):
    ck = tmp_path / "ck"
    kw = {**KW, "chunk_size": 2}
    sweep(over=GRID, checkpoint=ck, **kw)
    stale = ck / ".chunk_00001.npz.abc123.tmp"  # what a SIGKILL mid-write leaves
    stale.write_bytes(b"partial")
    _assert_identical(sweep(over=GRID, checkpoint=ck, resume=True, **kw), reference)
    assert not stale.exists()
    (ck / "chunk_00001.npz").write_bytes(b"garbage")
    with pytest.raises(
        ValueError, match=r"checkpoint chunk is unusable: .*chunk_00001.npz"
    ):
        sweep(over=GRID, checkpoint=ck, resume=True, **kw)
    (ck / "chunk_00001.npz").unlink()  # delete it to recompute, as the message says
    _assert_identical(sweep(over=GRID, checkpoint=ck, resume=True, **kw), reference)


def test_atomic_write_keeps_old_file_on_failure(tmp_path):
    path = tmp_path / "out.npz"
    _io.save_npz(path, {"format": "rubjax", "format_version": 1}, a=np.arange(3))
    before = path.read_bytes()
    with pytest.raises(RuntimeError), _io.atomic_path(path) as tmp:
        tmp.write_bytes(b"half a file")
        raise RuntimeError("killed mid-write")
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["out.npz"]
    mask = os.umask(0)
    os.umask(mask)
    assert (path.stat().st_mode & 0o777) == (0o666 & ~mask)


# ---------------------------------------------------------------------------
# determinism


def test_repeated_runs_are_bit_identical(reference):
    _assert_identical(sweep(over=GRID, **KW), reference)
    a = simulate(None, 2.85, n_rev=20, n_keep=5)
    b = simulate(None, 2.85, n_rev=20, n_keep=5)
    np.testing.assert_array_equal(np.asarray(a.state), np.asarray(b.state))


def test_lane_packing_does_not_change_the_bits(reference, monkeypatch):
    """Two lanes (three points queued on each), chunks of 2 points, and
    devices=1: bit-identical to the default packing."""
    from rubjax._controller import ConstantSteps, PIController

    monkeypatch.setattr(ConstantSteps, "max_lanes_per_device", 2)
    monkeypatch.setattr(PIController, "max_lanes_per_device", 2)
    _assert_identical(sweep(over=GRID, **KW), reference)
    monkeypatch.undo()
    _assert_identical(sweep(over=GRID, chunk_size=2, **KW), reference)
    _assert_identical(sweep(over=GRID, devices=1, **KW), reference)


def test_single_lane_agrees_to_rounding(reference):
    """Single-point chunks: XLA compiles different arithmetic for a size-1 lane
    axis (measured 1.3e-15 m, 2e-12 relative, when the engine ran one lane),
    so the sweep always runs at least two lanes per device; a chunk of one
    point then gives the same bits as any other packing (docs/reliability.md)."""
    one = sweep(over={"s": GRID["s"][:2]}, chunk_size=1, **KW)
    np.testing.assert_array_equal(one.samples, reference.samples[:2])


LANES_SCRIPT = textwrap.dedent(
    """
    import sys
    import numpy as np
    import jax
    import rubjax
    assert len(jax.devices()) == 2, jax.devices()
    grid = {"s": np.array([0.5, 1.0, 1.4, 2.0, 2.85, 3.85])}
    kw = dict(n_rev=20, n_keep=5, progress=False)
    np.savez(sys.argv[1], two_devices=rubjax.sweep(over=grid, **kw).samples)
    """
)


def test_other_process_and_device_count_give_the_same_bits(tmp_path, reference):
    """A fresh process with two XLA CPU devices (lanes sharded over them):
    bit-identical to this process's single-device sweep."""
    env = _env()
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    out = tmp_path / "lanes.npz"
    run = subprocess.run(
        [sys.executable, "-c", LANES_SCRIPT, str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    with np.load(out) as z:
        for name in z.files:
            np.testing.assert_array_equal(z[name], reference.samples, err_msg=name)
