"""Progress on long work, --quiet, and a bifset that resumes.

* `Progress`, the one printer of the long runs: a count without a total, a
  detail after the ETA, and a phase line (`note`) that ends an open line.
* The command line: `branches`, `bifset` and `basins` print their phases'
  progress on stderr, and nothing there with --quiet (the computation
  stubbed where the test is about printing; a tiny real `basins` run).
* `bifset` interrupted after its first pieces (the seed branch, a curve)
  keeps them in its checkpoint, and resumes to the same result, bit for bit,
  as an uninterrupted run; the command's interrupt line says what is kept.
  The chart is the Mathieu equation's (two states: seconds), continued in
  `a` over two period-doubling curves (the tongue boundaries b1 and a1)
  through three slices of `q`.
"""

from __future__ import annotations

import io
import os
import types

import numpy as np
import pytest

import rubjax as rj
from rubjax._attractors import bifset as bs
from rubjax._attractors.bifset_checkpoint import describe
from rubjax._sweep import Progress
from rubjax.examples import Mathieu, MathieuParams


@pytest.fixture
def cli(cli_text):
    """Run main() in tmp_path; return (status, stdout, stderr)."""
    return cli_text


# ---------------------------------------------------------------------------
# the printer


def test_progress_counts_without_a_total_and_notes_end_an_open_line():
    out = io.StringIO()
    p = Progress(None, "branch 0 (period 1)", stream=out)
    p.update(3, 0.5, detail="s = 1.42")
    p.note("period-doubling at s = 1.43")
    p.update(7, 1.0, final=True, detail="s = 1.49, left the range")
    lines = out.getvalue().split("\n")
    assert lines[0].startswith("\rbranch 0 (period 1): 3 points, ")
    assert lines[0].endswith(", s = 1.42")
    assert lines[1] == "branch 0 (period 1): period-doubling at s = 1.43"
    assert lines[2].startswith("\rbranch 0 (period 1): 7 points, ")
    assert lines[2].endswith("ETA    0.0 s, s = 1.49, left the range")
    assert lines[3] == ""
    quiet = io.StringIO()
    q = Progress(None, "x", stream=quiet, enabled=False)
    q.note("a phase")
    q.update(1, 1.0, final=True)
    assert quiet.getvalue() == ""


# ---------------------------------------------------------------------------
# the Mathieu chart, and its interrupted and resumed runs

KW = dict(
    names=("a", "q"),
    ranges={"a": (-0.5, 2.5), "q": (0.8, 1.2)},
    model=Mathieu(),
    period=1,
    kinds=("period-doubling",),
    n_slices=3,
    max_switches=0,
    steps_per_rev=100,
    class_map={"skip": True},
)


def _chart(**kw):
    return rj.bifset(MathieuParams(a=-0.5, q=1.0), **{**KW, **kw})


@pytest.fixture(scope="module")
def chart():
    return _chart(progress=False)


def _identical(a: rj.BifSet, b: rj.BifSet) -> None:
    x, y = a.arrays(), b.arrays()
    assert list(x) == list(y)
    for k in x:
        assert x[k].dtype == y[k].dtype and x[k].shape == y[k].shape, k
        assert x[k].tobytes() == y[k].tobytes(), k
    assert a.meta["protocol"] == b.meta["protocol"]


def test_mathieu_chart_follows_both_tongue_boundaries(chart):
    from scipy.special import mathieu_a, mathieu_b

    assert list(chart.curve_type) == ["period-doubling"] * 2
    for i, ref in enumerate((mathieu_b, mathieu_a)):
        c = chart.curve(i)
        assert {0.8, 1.0, 1.2} <= set(np.round(c["p2"], 12))  # and in between
        want = [ref(1, q) for q in c["p2"]]
        assert np.allclose(c["p1"], want, atol=1e-4), (c["p1"], want)


def _interrupt_at_call(monkeypatch, n: int) -> list:
    """`_both_ways` (one curve) raises KeyboardInterrupt at its n-th call."""
    real, calls = bs._both_ways, []

    def both_ways(*args, **kwargs):
        calls.append(args[2])
        if len(calls) == n:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(bs, "_both_ways", both_ways)
    return calls


def test_interrupted_bifset_resumes_bit_identical(tmp_path, monkeypatch, chart):
    ck = tmp_path / "ck"
    calls = _interrupt_at_call(monkeypatch, 1)  # after the seed branch
    with pytest.raises(KeyboardInterrupt):
        _chart(checkpoint=ck, progress=False)
    assert sorted(p.name for p in ck.iterdir()) == ["manifest.json", "seed.npz"]
    calls = _interrupt_at_call(monkeypatch, 2)  # after the first curve
    with pytest.raises(KeyboardInterrupt):
        _chart(checkpoint=ck, resume=True, progress=False)
    assert len(calls) == 2 and (ck / "curve_000.npz").is_file()
    assert describe(ck) == f"the seed branch and 1 of 2 curve(s) are kept in {ck}"
    monkeypatch.undo()
    calls = _interrupt_at_call(monkeypatch, 0)  # counts only
    _identical(_chart(checkpoint=ck, resume=True, progress=False), chart)
    assert len(calls) == 1  # the second curve alone was computed
    # a finished checkpoint resumes to the same result without computing
    _identical(_chart(checkpoint=ck, resume=True, progress=False), chart)
    assert len(calls) == 1


def test_bifset_checkpoint_refuses_other_inputs_and_a_restart(tmp_path, chart):
    ck = tmp_path / "ck"
    _chart(checkpoint=ck, progress=False)
    with pytest.raises(ValueError, match="already holds a two-parameter"):
        _chart(checkpoint=ck, progress=False)
    with pytest.raises(ValueError, match="holds a different two-parameter"):
        _chart(checkpoint=ck, resume=True, n_slices=4, progress=False)
    with pytest.raises(ValueError, match="needs a checkpoint folder"):
        _chart(resume=True, progress=False)


def test_bifset_progress_names_every_phase(capsys, chart):
    _chart(progress=True)
    err = capsys.readouterr().err
    lines = [seg for line in err.split("\n") for seg in line.split("\r") if seg]
    assert (
        lines[0] == "bifset: the seed branch: period 1 in a from -0.5 to 2.5, at q = 1"
    )
    assert any(x.startswith("bifset seed branch 0 (period 1): ") for x in lines)
    assert "bifset seed branch 0 (period 1): period-doubling at a = " in err
    assert "bifset: curve 1/2: period-doubling (period 1) from a = -0.110249" in err
    assert "bifset: curve 2/2: period-doubling (period 1) from a = 1.85911" in err
    done = [x for x in lines if x.startswith("bifset curve 2/2: 3/3 slices")]
    assert done and done[-1].endswith("5 points, ends: range / range")


# ---------------------------------------------------------------------------
# the command line: progress on stderr, none with --quiet


def _stub_branch():
    """A `BranchResult` the branches command can write, summarise and draw."""
    from rubjax._attractors.branch_result import BranchResult

    e = np.zeros((0,))
    return BranchResult(
        param="s",
        values=np.array([1.4, 1.41]),
        state=np.zeros((2, 4)),
        points=np.zeros((2, 1, 4)),
        multipliers=np.full((2, 4), 0.5 + 0j),
        stability=np.ones(2, np.int64),
        branch=np.zeros(2, np.int64),
        period=np.ones(2, np.int64),
        bif_param=e,
        bif_type=np.zeros(0, "U16"),
        bif_branch=np.zeros(0, np.int64),
        bif_state=np.zeros((0, 4)),
        bif_multiplier=e.astype(complex),
        state_names=("x", "y", "vx", "vy"),
        meta={"protocol": {"steps_per_rev": 8}},
    )


@pytest.mark.parametrize("quiet", [False, True])
def test_branches_shows_progress_unless_quiet(cli, monkeypatch, quiet):
    import rubjax._solve
    from rubjax._attractors import continuation as cont

    seen = {}

    def continuation(*args, progress, **kwargs):
        seen["progress"] = progress
        Progress(None, "continuation", enabled=progress).note("a phase")
        return _stub_branch()

    def simulate(*args, **kwargs):
        n = kwargs["n_keep"]
        return types.SimpleNamespace(state=np.zeros((n, 4)), y=np.zeros(n))

    monkeypatch.setattr(cont, "continuation", continuation)
    monkeypatch.setattr(rubjax._solve, "simulate", simulate)
    argv = ["branches", "--start", "1.4", "--stop", "1.41", "--brute", "2"]
    code, out, err = cli([*argv, *(["--quiet"] if quiet else []), "--out", "b"])
    assert code == 0, err
    assert seen["progress"] is not quiet
    assert "2 points on 1 branch(es)" in out
    if quiet:
        assert err == ""
    else:
        assert "continuation: a phase" in err
        assert "branches: brute-force run-up: 2/2 points" in err


@pytest.mark.parametrize("quiet", [False, True])
def test_bifset_command_passes_progress_and_its_checkpoint(
    cli, tmp_path, monkeypatch, quiet
):
    seen = {}

    def bifset(*args, progress, checkpoint, resume, **kwargs):
        seen.update(progress=progress, checkpoint=checkpoint, resume=resume)
        raise KeyboardInterrupt

    monkeypatch.setattr(bs, "bifset", bifset)
    argv = ["bifset", "--s", "2.4:2.7", "--mu", "0.3:0.7"]
    code, _, err = cli([*argv, *(["--quiet"] if quiet else []), "--out", "f"])
    ck = os.path.join("f", ".partial", "bifset")
    assert code == 130
    assert seen == {"progress": not quiet, "checkpoint": ck, "resume": False}
    assert err.strip() == (
        f"rubjax: interrupted; nothing is kept in {ck} yet (rerun with --resume)"
    )
    # nothing was written: nothing to resume, as for a sweep
    code, _, err = cli([*argv, "--resume", "--out", "f"])
    assert code == 2 and "--resume needs a checkpoint" in err


def test_bifset_command_interrupted_then_resumed(cli, tmp_path, monkeypatch, chart):
    """The command keeps its pieces on an interrupt, says so, resumes from
    them, and removes the default checkpoint once the result is written."""
    real = bs.bifset

    def mathieu(*args, progress, checkpoint, resume, **kwargs):
        return real(
            MathieuParams(a=-0.5, q=1.0),
            **KW,
            progress=progress,
            checkpoint=checkpoint,
            resume=resume,
        )

    monkeypatch.setattr(bs, "bifset", mathieu)
    both_ways = bs._both_ways
    _interrupt_at_call(monkeypatch, 2)
    argv = ["bifset", "--s", "2.4:2.7", "--mu", "0.3:0.7", "--map", "0x0"]
    code, _, err = cli([*argv, "--out", "f"])
    ck = os.path.join("f", ".partial", "bifset")
    assert code == 130
    assert err.rstrip().split("\n")[-1] == (
        f"rubjax: interrupted; the seed branch and 1 of 2 curve(s) are kept in {ck} "
        "(rerun with --resume)"
    )
    monkeypatch.setattr(bs, "_both_ways", both_ways)
    code, _, err = cli([*argv, "--out", "f"])
    assert code == 2 and "add --resume" in err
    code, _, err = cli([*argv, "--resume", "--out", "f"])
    assert code == 0, err
    assert "curve 1/2: period-doubling (period 1) from a = -0.110249: from the " in err
    assert not (tmp_path / ck).exists() and not (tmp_path / "f" / ".partial").exists()
    _identical(rj.BifSet.load(tmp_path / "f" / "bifset.npz"), chart)


@pytest.mark.parametrize("quiet", [False, True])
def test_basins_post_sweep_phases_show_unless_quiet(cli, monkeypatch, quiet):
    """After the runs' progress line: the identification, then the Floquet
    multipliers attractor by attractor (the runs and the shooting stubbed:
    every start reaches one period-2 orbit)."""
    from rubjax._attractors import basins as bsn
    from rubjax._status import Status

    def run_starts(model, c, U, n_steps, n_rev, n_keep, max_period, progress):
        B, n = U.shape
        last = np.tile(np.array([[1.0], [2.0]]), (B, max_period // 2, n))
        progress.update(B, B, final=True)
        return {
            "lag_diff": np.tile(np.array([1.0, *[0.0] * (max_period - 1)]), (B, 1)),
            "last": last,
            "amplitude": np.full(B, 2.0),
            "status": np.full(B, Status.OK),
            "final": np.zeros((B, n)),
        }

    monkeypatch.setattr(bsn, "_run_starts", run_starts)
    monkeypatch.setattr(bsn, "_stability", lambda *args: (0.5, 1))
    argv = ["basins", "--s", "2.5", "--grid", "2"]
    code, out, err = cli([*argv, *(["--quiet"] if quiet else []), "--out", "b"])
    assert code == 0, err
    assert "label 0: period-2, 100.0 % of the starts, stable" in out
    if quiet:
        assert err == ""
        return
    lines = [seg for line in err.split("\n") for seg in line.split("\r") if seg]
    assert lines[0].startswith("basins: 4/4 starts, ")
    assert lines[1] == "basins: identifying the attractors of the 4 starts"
    assert lines[2].startswith("basins: Floquet multipliers: 0/1 attractors, ")
    assert lines[2].endswith(", Newton shooting a period-2 orbit")
    assert lines[3].startswith("basins: Floquet multipliers: 1/1 attractors, ")
    assert len(lines) == 4
