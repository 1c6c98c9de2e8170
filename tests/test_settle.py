"""Settling (`FixedStep(settle=...)`): points end early on a detected cycle.

The promise: a settled sweep gives the samples of the full run, only
cheaper. Measured on the whole Figure 3 grid (407 speeds, both models, 500
revolutions) at settle=1e-9: no distinct-value count changed and no kept
sample moved by more than 4.7e-9 of its point's amplitude. The bound below,
1e-8, is twice that worst case; the amplitude is the largest |x|, |y| of the
point's kept samples.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import rubjax as rj
from rubjax._settle import Settle, cycle_states
from rubjax.cli import main

#: speeds (Hz): period 2 at 20 Hz and 1 at 51 and 92 Hz after 300
#: revolutions, not periodic at 150 Hz; period 4, 3 and 4 at 266, 292, 395 Hz
HZ = (20.0, 51.0, 92.0, 150.0, 266.0, 292.0, 395.0)
N_REV, N_KEEP = 300, 60
BOUND = 1e-8


@pytest.fixture(scope="module")
def runs():
    p = rj.Params()
    s = np.asarray(p.speed_ratio(np.asarray(HZ)))
    kw = dict(model="lateral", n_rev=N_REV, n_keep=N_KEEP, progress=False)
    full = rj.sweep(p, over={"s": s}, method=rj.FixedStep(), **kw)
    settled = rj.sweep(p, over={"s": s}, method=rj.FixedStep(settle=1e-9), **kw)
    return full, settled


def _rel(a, b):
    amp = np.max(np.abs(b[..., :2]), axis=(-1, -2))
    return np.max(np.abs(a[..., :2] - b[..., :2]), axis=(-1, -2)) / amp


def test_settled_sweep_gives_the_full_runs_samples(runs):
    full, settled = runs
    assert np.all(_rel(settled.samples, full.samples) <= BOUND)
    amp = np.max(np.abs(full.samples[..., :2]), axis=(-1, -2))
    final = np.max(np.abs(settled.final[:, :2] - full.final[:, :2]), axis=-1)
    assert np.all(final <= BOUND * amp)
    np.testing.assert_array_equal(
        rj.distinct_values(settled.y), rj.distinct_values(full.y)
    )


def test_revolutions_say_where_each_point_ended(runs):
    full, settled = runs
    assert full.revolutions is None
    # The period-1 points settle; the one that is not periodic runs to the
    # end (the period 3 and 4 points are still closing in after 300).
    assert np.all(settled.revolutions[:3] < N_REV)
    assert rj.distinct_values(full.y)[3] > 12 and settled.revolutions[3] == N_REV
    assert np.all(settled.revolutions <= N_REV)
    assert settled.meta["method"]["settle"] == 1e-9


def test_revolutions_are_saved_and_loaded(runs, tmp_path):
    _, settled = runs
    settled.save(tmp_path / "r.npz")
    back = rj.SweepResult.load(tmp_path / "r.npz")
    np.testing.assert_array_equal(back.revolutions, settled.revolutions)


def test_continuation_hands_on_the_cycle_state():
    """In a chain the next point starts from the settled point's state at
    revolution n_rev (the cycle's phase there), as if it had run on."""
    p = rj.Params()
    s = np.asarray(p.speed_ratio(np.array([90.0, 91.0, 92.0])))
    kw = dict(model="lateral", n_rev=N_REV, n_keep=N_KEEP, progress=False)
    kw.update(mode="continuation")
    full = rj.sweep(p, over={"s": s}, method=rj.FixedStep(), **kw)
    settled = rj.sweep(p, over={"s": s}, method=rj.FixedStep(settle=1e-9), **kw)
    assert np.all(settled.revolutions < N_REV)
    assert np.all(_rel(settled.samples, full.samples) <= BOUND)


def test_the_rule_finds_the_smallest_period_and_its_phases():
    rule = Settle(jnp.asarray(1e-9), max_period=3)
    ring = jnp.zeros((rule.ring_len, 2, 3))
    floor = jnp.zeros((2, 3))
    for rev in range(1, 9):
        # lane 0: period 2; lane 1: period 1; lane 2: never repeats
        x = jnp.array([(1.0, 2.0)[rev % 2], 5.0, float(rev)])
        at = jnp.stack([x, jnp.array([0.5, 0.0, 1.0])])
        ring, period = rule.update(ring, jnp.ones(3, bool), jnp.full(3, rev), at, floor)
    np.testing.assert_array_equal(period, [2, 1, 0])
    later = jnp.arange(9, 14)[None].repeat(3, 0)
    states = cycle_states(ring, jnp.full(3, 8), period, later)[..., 0]
    np.testing.assert_array_equal(states[0], [2.0, 1.0, 2.0, 1.0, 2.0])
    np.testing.assert_array_equal(states[1], 5.0)


@pytest.mark.parametrize("bad", [0.0, -1e-9, 1e-3, float("nan")])
def test_settle_is_checked(bad):
    with pytest.raises(ValueError, match="'settle'"):
        rj.FixedStep(settle=bad)
    with pytest.raises(ValueError, match="'settle'"):
        rj.AdaptiveStep(settle=bad)


def test_cli_sweep_settles_and_refuses_bad_settings(tmp_path, capsys):
    out = tmp_path / "r.npz"
    args = ["sweep", "--model", "lateral", "--param", "s", "--start", "0.8",
            "--stop", "0.9", "--num", "3", "--n-rev", "200", "--n-keep", "20",
            "--method", "fixed", "--quiet"]  # fmt: skip
    assert main([*args, "--settle", "1e-9", "--out", str(out)]) == 0
    res = rj.SweepResult.load(out)
    assert res.meta["method"]["settle"] == 1e-9 and np.all(res.revolutions < 200)
    for bad, msg in (
        (["--settle", "1e-2"], "--settle must lie in (0, 0.0001]"),
        (["--settle", "1e-9", "--method", "classic"], "--settle applies only"),
    ):
        capsys.readouterr()
        assert main([*args, *bad, "--out", str(tmp_path / "x.npz")]) == 2
        assert msg in capsys.readouterr().err


#: adaptive tries that end at the contact crossing (`AdaptiveStep(events=True)`)
#: make the revolution-end states repeat to ~1e-10, so adaptive points settle
#: too; the issue's bar for the fill: within 1e-6 of the amplitude
ADAPTIVE_HZ = (51.0, 92.0, 150.0, 292.0)
ADAPTIVE_BOUND = 1e-6


@pytest.mark.slow
def test_adaptive_events_settle_to_the_full_runs_samples():
    p = rj.Params()
    s = np.asarray(p.speed_ratio(np.asarray(ADAPTIVE_HZ)))
    kw = dict(model="lateral", n_rev=200, n_keep=40, progress=False)
    full = rj.sweep(p, over={"s": s}, method=rj.AdaptiveStep(events=True), **kw)
    method = rj.AdaptiveStep(events=True, settle=1e-8)
    settled = rj.sweep(p, over={"s": s}, method=method, **kw)
    assert np.all(_rel(settled.samples, full.samples) <= ADAPTIVE_BOUND)
    # the period-1 points end early; the one that is not periodic runs on
    assert np.all(settled.revolutions[:2] < 200)
    assert rj.distinct_values(full.y)[2] > 12 and settled.revolutions[2] == 200
    np.testing.assert_array_equal(
        rj.distinct_values(settled.y), rj.distinct_values(full.y)
    )
