"""Numerical faults are reported, not hidden.

Faults injected (docs/reliability.md lists the outcome of each):

* NaN from the model: a contact law (the `AbstractContact` extension point)
  that returns NaN beyond 4 µm of penetration; with Table 1 that depth is
  reached at s = 1.0 and 2.0 (8 µm) but not at s = 0.5 or 1.4 (0.6, 1.3 µm).
* NaN from a legitimate parameter: mu = 50 with the printed equations, whose
  lateral friction feeds the whirl until the state overflows.
* Divergence: a linear rotor (beta = 1) with no damping driven at its
  resonance (s = 1) with a large unbalance grows linearly past 100 clearances.
* Step budget: the adaptive solver with max_steps = 10.

Each must give the right `Status` in `simulate` and `sweep`, leave the good
points of the same sweep bit-identical to a sweep without the bad ones, be
written to files, be left out of plots, and make the CLI exit 1 (0 with
--keep-going).

A write that fails (a file-size limit, a full disk) must print one line that
names the file and says the previous one is unchanged, exit 2, and leave that
file as it was.
"""

from __future__ import annotations

import errno
import os
import subprocess
import sys
from typing import ClassVar

import jax.numpy as jnp
import numpy as np
import pytest

from rubjax import (
    AbstractContact,
    FixedStep,
    Params,
    Reference,
    Status,
    SweepResult,
    simulate,
    sweep,
)
from rubjax._io import load_npz
from rubjax.cli import main

N_REV, N_KEEP = 20, 5


class NaNBeyond(AbstractContact):
    """The switched law, but NaN beyond `limit` metres of penetration."""

    name: ClassVar[str] = "nan_beyond"
    limit: float = 4e-6

    def normal_force(self, depth, depth_rate, K1, K2):
        f = (K2 - K1) * jnp.maximum(depth, 0.0)
        return jnp.where(depth > self.limit, jnp.nan, f)


GOOD_S, BAD_S = [0.5, 1.4], [1.0, 2.0]


@pytest.fixture(scope="module")
def nan_sweep():
    return sweep(
        method=FixedStep(),
        over={"s": sorted(GOOD_S + BAD_S)},
        contact=NaNBeyond(),
        n_rev=N_REV,
        n_keep=N_KEEP,
        progress=False,
    )


def test_injected_nan_is_reported_by_simulate():
    for s in BAD_S:
        assert (
            int(
                simulate(
                    None, s, contact=NaNBeyond(), n_rev=N_REV, n_keep=N_KEEP
                ).status
            )
            == Status.NONFINITE
        )
    for s in GOOD_S:
        sol = simulate(None, s, contact=NaNBeyond(), n_rev=N_REV, n_keep=N_KEEP)
        assert int(sol.status) == Status.OK and np.all(
            np.isfinite(np.asarray(sol.state))
        )


def test_injected_nan_is_reported_by_sweep_and_good_points_unaffected(nan_sweep):
    s = nan_sweep.values
    bad = np.isin(s, BAD_S)
    np.testing.assert_array_equal(
        nan_sweep.status, np.where(bad, Status.NONFINITE, Status.OK)
    )
    assert np.all(np.isfinite(nan_sweep.samples[~bad]))
    # The good points are bit-for-bit what a sweep of them alone gives (with
    # the plain switched law, which agrees with NaNBeyond below its limit):
    # a failing neighbour in the same chunk and lanes changes nothing.
    clean = sweep(
        over={"s": GOOD_S},
        method=FixedStep(),
        n_rev=N_REV,
        n_keep=N_KEEP,
        progress=False,
    )
    np.testing.assert_array_equal(nan_sweep.samples[~bad], clean.samples)
    np.testing.assert_array_equal(nan_sweep.final[~bad], clean.final)
    # ...and what simulate gives for each (same arithmetic as the engine).
    for i, sv in enumerate(GOOD_S):
        sol = simulate(None, sv, n_rev=N_REV, n_keep=N_KEEP)
        np.testing.assert_allclose(
            clean.samples[i],
            np.asarray(sol.state),
            rtol=0,
            atol=1e-12 * np.max(np.abs(clean.samples[i])),
        )


def test_status_survives_files(nan_sweep, tmp_path):
    for name in ("r.npz", "r.nc"):
        if name.endswith(".nc"):
            pytest.importorskip("xarray")
        back = SweepResult.load(nan_sweep.save(tmp_path / name))
        np.testing.assert_array_equal(back.status, nan_sweep.status)
        np.testing.assert_array_equal(back.ok, nan_sweep.ok)


def test_plot_leaves_failed_points_out_and_marks_them(nan_sweep):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rubjax.plot import bifurcation

    ax = bifurcation(nan_sweep.values, nan_sweep.y, nan_sweep.status)
    plotted = np.asarray(ax.collections[0].get_offsets())
    bad = ~nan_sweep.ok
    assert set(np.unique(plotted[:, 0])) == set(nan_sweep.values[~bad])
    crosses = [ln for ln in ax.get_lines() if ln.get_marker() == "x"]
    assert len(crosses) == 1 and crosses[0].get_color() == "red"
    np.testing.assert_array_equal(crosses[0].get_xdata(), nan_sweep.values[bad])
    assert "failed runs (2)" in [t.get_text() for t in ax.get_legend().get_texts()]
    # A point marked OK but holding NaN is not dropped silently either.
    y = nan_sweep.y.copy()
    y[0, 0] = np.nan
    ax2 = bifurcation(nan_sweep.values, y, np.zeros(len(y), int))
    assert [ln.get_xdata()[0] for ln in ax2.get_lines()] == [nan_sweep.values[0]]
    plt.close("all")


def test_legitimate_divergence_is_reported():
    """Undamped linear resonance: amplitude grows ~ linearly past 100 R0."""
    p = Params(beta=1.0, zeta_l=0.0, me=1e-2)
    sol = simulate(p, 1.0, model="lateral", n_rev=200, n_keep=10)
    assert int(sol.status) == Status.DIVERGED
    r = sweep(
        p,
        {"me": [25e-6, 1e-2]},
        s=1.0,
        model="lateral",
        n_rev=200,
        n_keep=10,
        progress=False,
    )
    # me = 25 µm grows to ~1 mm in 200 revolutions: large, but not diverged.
    np.testing.assert_array_equal(r.status, [Status.OK, Status.DIVERGED])


def test_step_budget_exhaustion_is_reported():
    sol = simulate(
        None, 1.4, model="lateral", method=Reference(max_steps=10), n_rev=5, n_keep=2
    )
    assert int(sol.status) == Status.MAX_STEPS


def test_first_failure_decides_the_status():
    """simulate reports the first failing revolution's code, as the engine does:
    a run that leaves 100 clearances and later overflows is DIVERGED."""
    sol = simulate(
        None,
        2.0,
        model="lateral",
        n_rev=3,
        n_keep=1,
        y0=jnp.array([1.0, 0.0, 0.0, 0.0]),
    )
    assert int(sol.status) == Status.DIVERGED


# ---------------------------------------------------------------------------
# the CLI reports faults with exit status 1 unless --keep-going


@pytest.fixture
def cli(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))

    def run(argv):
        code = main(argv)
        return code, capsys.readouterr()

    return run


def test_cli_simulate_fault_exits_1_and_file_has_status(cli, tmp_path):
    code, out = cli(
        [
            "simulate",
            "--method",
            "fixed",
            "--s",
            "2",
            "--set",
            "mu=50",
            "--n-rev",
            "100",
            "--n-keep",
            "5",
            "--out",
            "f.npz",
        ]
    )
    assert code == 1
    assert "status nonfinite" in out.out
    assert out.err.strip().splitlines() == [
        "error: the run nonfinite; results marked in the file"
    ]
    arrays, meta = load_npz(tmp_path / "f.npz")
    assert int(arrays["status"]) == Status.NONFINITE and meta["status"] == "nonfinite"


@pytest.mark.parametrize("keep_going", [False, True])
def test_cli_sweep_fault_exit_status(cli, tmp_path, keep_going):
    argv = [
        "sweep",
        "--method",
        "fixed",
        "--param",
        "mu",
        "--values",
        "0.5,50",
        "--s",
        "2",
        "--n-rev",
        "100",
        "--n-keep",
        "5",
        "--out",
        "f.npz",
    ] + (["--keep-going"] if keep_going else [])
    code, out = cli(argv)
    assert code == (0 if keep_going else 1)
    assert "1 grid points failed (1 nonfinite)" in out.err
    r = SweepResult.load(tmp_path / "f.npz")
    np.testing.assert_array_equal(r.status, [Status.OK, Status.NONFINITE])
    assert np.all(np.isfinite(r.samples[0]))


def test_adaptive_blow_up_is_reported_promptly(cli, tmp_path):
    """Under the default adaptive engine the same blow-up (mu = 50) shrinks the
    steps as it grows; the failure test runs after every accepted step, so it
    is reported as diverged within a few revolutions' work instead of running
    out of its step budget."""
    code, out = cli(
        [
            "simulate",
            "--s",
            "2",
            "--set",
            "mu=50",
            "--n-rev",
            "100",
            "--n-keep",
            "5",
            "--out",
            "f.npz",
        ]
    )
    assert code == 1 and "status diverged" in out.out
    arrays, _ = load_npz(tmp_path / "f.npz")
    assert int(arrays["status"]) == Status.DIVERGED


# ---------------------------------------------------------------------------
# a write that fails (a file-size limit, a full disk): one line, exit status 2,
# the previous file untouched

# The limit is set once rubjax is imported: `import rubjax` itself compiles a
# few small programs, before the command line can hold back JAX's warnings.
_LIMITED = """
import resource, sys
from rubjax.cli import main
limit = int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.slow
def test_cli_write_past_a_file_size_limit_is_one_line(tmp_path):
    """Under RLIMIT_FSIZE every write past 1 KiB fails with EFBIG (Python
    ignores SIGXFSZ): the result, its fallbacks, and JAX's compilation cache
    (fresh here, so JAX tries to write every program it compiles)."""
    previous = b"results of an earlier run"
    (tmp_path / "a.npz").write_bytes(previous)
    (tmp_path / "tmp").mkdir()
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(RUBJAX_CACHE_DIR=str(tmp_path / "cache"), TMPDIR=str(tmp_path / "tmp"))
    argv = ["simulate", "--s", "1.4", "--model", "lateral", "--method", "fixed"]
    argv += ["--n-rev", str(N_REV), "--n-keep", str(N_KEEP), "--out", "a.npz"]
    proc = subprocess.run(
        [sys.executable, "-c", _LIMITED, "1024", *argv],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines() == [
        "rubjax: error: could not write 'a.npz' (File too large); the previous "
        "'a.npz' is unchanged; no fallback location could be written either"
    ]
    assert proc.stdout == ""
    assert (tmp_path / "a.npz").read_bytes() == previous
    # no temporary file and no fallback file left anywhere
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "cache", "tmp"]
    assert not any((tmp_path / "tmp").iterdir())


def test_cli_full_disk_keeps_the_checkpoint_and_says_so(cli, tmp_path, monkeypatch):
    """ENOSPC when the sweep's result is written, and for every fallback: one
    line that names the file and the kept chunks; exit status 1 (the data
    are safe, but not where asked)."""

    def full(self, path):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(SweepResult, "save", full)
    argv = ["sweep", "--method", "fixed", "--param", "s", "--values", "0.5,1.4"]
    code, out = cli(
        [*argv, "--n-rev", "2", "--n-keep", "1", "--quiet", "--out", "f.npz"]
    )
    assert code == 1
    assert out.err.strip().splitlines() == [
        "rubjax: error: could not write 'f.npz' (No space left on device); no file "
        "was left under that name; the finished chunks are kept in 'f.npz.partial': "
        "rerun the same command with --resume once the output can be written"
    ]
    assert any((tmp_path / "f.npz.partial").glob("chunk_*.npz"))
    assert not (tmp_path / "f.npz").exists()


def test_one_write_failure_policy_for_library_and_cli(tmp_path, monkeypatch):
    """`_io.write_with_fallback` is the one policy: the asked-for file fails,
    the first fallback that works holds the data and the `WriteError` names
    both; with no fallback left it says so. `save_npz_safely` follows it, and
    still refuses arrays no `.npz` can hold before writing anything."""
    from rubjax import _io

    monkeypatch.setattr("tempfile.tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    target, spare = tmp_path / "full" / "a.npz", tmp_path / "b.npz"

    def write(path):
        if path.parent.name == "full":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        _io.save_npz(path, {"format": "rubjax"}, y=np.arange(3.0))

    with pytest.raises(_io.WriteError) as err:
        _io.write_with_fallback(write, target, (target, spare))
    assert err.value.fallback == spare and err.value.errno == errno.ENOSPC
    assert str(err.value) == (
        f"could not write {str(target)!r} (No space left on device); no file "
        f"was left under that name; the results were saved to {str(spare)!r} "
        "instead"
    )
    with pytest.raises(_io.WriteError, match="no fallback location") as err:
        _io.write_with_fallback(write, target, (target,))
    assert err.value.fallback is None
    with pytest.raises(TypeError, match="numbers only"):
        _io.save_npz_safely(spare, {}, y=np.array(["text"], dtype=object))
    (tmp_path / "ro").mkdir()
    monkeypatch.setattr(_io, "_write_npz", _failing_in(tmp_path / "ro", _io._write_npz))
    with pytest.raises(_io.WriteError) as err:
        _io.save_npz_safely(tmp_path / "ro" / "c.npz", {}, y=np.arange(2.0))
    assert err.value.fallback == tmp_path / "tmp" / f"rubjax-{os.getpid()}-c.npz"
    assert np.array_equal(np.load(err.value.fallback)["y"], np.arange(2.0))


def _failing_in(folder, write):
    """`write`, failing with ENOSPC for any file in `folder`."""

    def failing(path, payload):
        if path.parent == folder:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return write(path, payload)

    return failing
