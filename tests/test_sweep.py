"""Sweeps: agreement with single runs, modes, 2-D maps, results files, solvers.

The sweep engine packs points onto lanes and steps them in lockstep, which is
a different code path from `simulate`'s nested scans; these tests hold the two
together. Periodic speeds are used where values are compared, because at
chaotic points rounding differences (different XLA fusion of the same
formulas) grow over hundreds of revolutions.
"""

from typing import ClassVar

import diffrax
import jax.numpy as jnp
import numpy as np
import pytest

import rubjax as rj
from rubjax._controller.constant import UNROLL, ConstantSteps
from rubjax._schedule import make_layout, predicted_iterations
from rubjax._stepper.rk4 import TableauRK4


def _fixed_sweep(*args, **kw):
    """A sweep on the fixed-step engine, which these tests compare with
    `simulate`'s default (FixedStep); the adaptive engine (the sweep's default)
    has its own checks in tests/test_adaptive.py and below."""
    return rj.sweep(*args, method=rj.FixedStep(), **kw)


P = rj.Params()
# Periodic at 200 revolutions for both models (period 1, 1, 3, 4).
SPEEDS = np.array([0.5, 1.4, 2.85, 3.85])
N_REV, N_KEEP = 200, 20


@pytest.fixture(scope="module")
def lateral_sweep():
    return _fixed_sweep(
        P, {"s": SPEEDS}, model="lateral", n_rev=N_REV, n_keep=N_KEEP, progress=False
    )


@pytest.mark.parametrize("i", range(len(SPEEDS)))
def test_sweep_matches_simulate_point_by_point(lateral_sweep, i):
    """Each grid point equals a single `simulate` run with the same step count.

    Same formulas and step times, different fusion of the arithmetic: the
    samples agree to rounding (1e-12 of the amplitude allows ~1e4 ulps of
    accumulated difference over 200 revolutions of a periodic orbit).
    """
    sol = rj.simulate(P, float(SPEEDS[i]), model="lateral", n_rev=N_REV, n_keep=N_KEEP)
    ref = np.asarray(sol.state)
    amp = np.abs(ref[:, :2]).max()
    assert lateral_sweep.status[i] == 0
    assert lateral_sweep.n_steps[i] == rj.fixed_step_count(P, SPEEDS[i])
    got = lateral_sweep.samples[i]
    np.testing.assert_allclose(got[:, :2], ref[:, :2], rtol=0, atol=1e-12 * amp)
    # Velocities scale with the contact frequency Omega2 ~ 1.9e3 rad/s.
    vel = 1e-12 * amp * float(P.Omega2)
    np.testing.assert_allclose(got[:, 2:], ref[:, 2:], rtol=0, atol=vel)


def test_torsional_sweep_over_rts_matches_simulate():
    rts = np.array([0.5, 2.0])
    res = _fixed_sweep(
        P, {"rts": rts}, s=2.85, n_rev=N_REV, n_keep=N_KEEP, progress=False
    )
    assert res.state_names == ("x", "y", "vx", "vy", "theta", "theta_dot")
    for i, r in enumerate(rts):
        sol = rj.simulate(P.replace(rts=r), 2.85, n_rev=N_REV, n_keep=N_KEEP)
        amp = np.abs(np.asarray(sol.y)).max()
        np.testing.assert_allclose(
            res.y[i], np.asarray(sol.y), rtol=0, atol=1e-12 * amp
        )
        np.testing.assert_allclose(
            res.theta[i],
            np.asarray(sol.theta),
            rtol=1e-8,
            atol=1e-12 * np.abs(np.asarray(sol.theta)).max(),
        )


def test_two_d_map_shape_and_order():
    """A 2-D map is laid out (n_s, n_mu, n_keep); each point is its own run."""
    s = np.array([1.4, 2.85])
    mu = np.array([0.2, 0.5, 0.8])
    res = _fixed_sweep(
        P, {"s": s, "mu": mu}, model="lateral", n_rev=60, n_keep=5, progress=False
    )
    assert res.y.shape == (2, 3, 5) and res.status.shape == (2, 3)
    sol = rj.simulate(P.replace(mu=0.8), 1.4, model="lateral", n_rev=60, n_keep=5)
    amp = np.abs(np.asarray(sol.y)).max()
    np.testing.assert_allclose(res.y[0, 2], np.asarray(sol.y), rtol=0, atol=1e-12 * amp)


def test_continuation_starts_from_the_previous_point():
    """In continuation mode point k starts from point k-1's final state.

    Checked against `simulate` with `y0` set to the previous final state;
    and the first point of the chain starts from rest like `simulate`.
    """
    s = np.array([2.8, 2.85, 2.9])
    up = _fixed_sweep(
        P,
        {"s": s},
        model="lateral",
        mode="continuation",
        n_rev=40,
        n_keep=5,
        progress=False,
    )
    first = rj.simulate(P, 2.8, model="lateral", n_rev=40, n_keep=5)
    np.testing.assert_allclose(up.y[0], np.asarray(first.y), rtol=0, atol=1e-18)
    second = rj.simulate(P, 2.85, model="lateral", n_rev=40, n_keep=5, y0=up.final[0])
    amp = np.abs(np.asarray(second.y)).max()
    np.testing.assert_allclose(up.y[1], np.asarray(second.y), rtol=0, atol=1e-12 * amp)
    # Down: the chain runs the other way and starts from rest at the top.
    down = _fixed_sweep(
        P,
        {"s": s},
        model="lateral",
        mode="continuation",
        direction="down",
        n_rev=40,
        n_keep=5,
        progress=False,
    )
    top = rj.simulate(P, 2.9, model="lateral", n_rev=40, n_keep=5)
    np.testing.assert_allclose(down.y[2], np.asarray(top.y), rtol=0, atol=1e-18)
    assert down.meta["protocol"]["mode"] == "continuation"


def test_schedule_balances_work_and_keeps_every_point():
    n_steps = np.array([3696, 40, 40, 40, 80, 80, 160, 1000])
    layout = make_layout([[p] for p in range(8)], 10 * n_steps, 1, {})
    pts = layout.queue[layout.queue >= 0]
    assert sorted(pts.tolist()) == list(range(len(n_steps)))
    # A block is the shortest revolution: 40 steps, in iterations of UNROLL steps.
    ctrl = ConstantSteps().for_points(n_steps, np.ones(8, int), ())
    assert (ctrl.block, ctrl.unroll) == (40 // UNROLL, UNROLL)
    blocks = -(-(10 * n_steps // UNROLL) // ctrl.block)
    # The costliest point is alone on its lane and sets the length (and one
    # more iteration finds every lane idle).
    iters = predicted_iterations(10 * n_steps / (ctrl.block * UNROLL), layout, 3)
    assert iters == blocks.max() + 1


def test_results_round_trip(lateral_sweep, tmp_path):
    path = lateral_sweep.save(tmp_path / "r.npz")
    back = rj.SweepResult.load(path)
    assert back.names == ("s",)
    np.testing.assert_array_equal(back.samples, lateral_sweep.samples)
    np.testing.assert_array_equal(back.status, lateral_sweep.status)
    assert back.meta["derived"]["K1"] == pytest.approx(2.4740e6, rel=1e-4)
    assert back.meta["protocol"]["n_rev"] == N_REV
    z = np.load(path, allow_pickle=False)
    assert z["x"].shape == (len(SPEEDS), N_KEEP) and z["values"].shape == (len(SPEEDS),)


def test_netcdf_round_trip(lateral_sweep, tmp_path):
    pytest.importorskip("xarray")
    path = lateral_sweep.save(tmp_path / "r.nc")
    back = rj.SweepResult.load(path)
    np.testing.assert_array_equal(back.samples, lateral_sweep.samples)
    assert back.meta["swept"] == ["s"]


def test_straight_line_rk4_equals_the_butcher_tableau_version():
    """`RK4` (straight-line stages) vs diffrax's generic ERK with the same
    tableau: one step agrees to rounding, in and out of contact."""
    model = rj.Torsional()
    term = diffrax.ODETerm(model)
    c = P.coefficients(2.85)
    rng = np.random.default_rng(0)
    for _ in range(5):
        y0 = jnp.asarray(
            rng.normal(size=6) * np.array([3e-6, 3e-6, 5e-3, 5e-3, 1e-4, 1e-2])
        )
        h = 2 * np.pi / float(c.Omega) / 56
        a = rj.RK4().step(term, 0.1 * h, 1.1 * h, y0, c, None, False)[0]
        st = TableauRK4().init(term, 0.1 * h, 1.1 * h, y0, c)
        b = TableauRK4().step(term, 0.1 * h, 1.1 * h, y0, c, st, False)[0]
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-25)


class _NaNBeyond(rj.AbstractContact):
    """The switched law, but NaN beyond 4 µm of penetration (a fault injection:
    with Table 1 that depth is reached at s = 2 but not at s = 0.5)."""

    name: ClassVar[str] = "nan_beyond"

    def normal_force(self, depth, depth_rate, K1, K2):
        f = (K2 - K1) * jnp.maximum(depth, 0.0)
        return jnp.where(depth > 4e-6, jnp.nan, f)


def test_continuation_restarts_from_rest_after_a_failure():
    """A failed point does not poison the rest of a continuation chain: sweeping
    down from s = 2 (fails) to 0.5, the point after the failure restarts from
    rest, so it equals a fresh run at its speed."""
    s = np.array([0.5, 2.0])
    kw = dict(model="lateral", contact=_NaNBeyond(), n_rev=20, n_keep=5)
    res = _fixed_sweep(
        P, {"s": s}, mode="continuation", direction="down", progress=False, **kw
    )
    assert res.status[1] == rj.Status.NONFINITE
    assert res.status[0] == rj.Status.OK
    fresh = rj.simulate(P, 0.5, **kw)
    amp = np.abs(np.asarray(fresh.y)).max()
    np.testing.assert_allclose(res.y[0], np.asarray(fresh.y), rtol=0, atol=1e-12 * amp)


def test_adaptive_sweep_equals_adaptive_simulate():
    """The default engine: `simulate(..., method=AdaptiveStep())` gives each
    point's samples bit for bit, as the sweep computes them."""
    speeds = [0.5, 1.4, 2.85]
    res = rj.sweep(over={"s": speeds}, n_rev=N_REV, n_keep=N_KEEP, progress=False)
    assert res.meta["method"]["kind"] == "adaptive_step"
    for i, s in enumerate(speeds):
        sol = rj.simulate(P, s, method=rj.AdaptiveStep(), n_rev=N_REV, n_keep=N_KEEP)
        np.testing.assert_array_equal(np.asarray(sol.state), res.samples[i])


def test_sweep_keeps_the_dense_orbits_it_is_asked_for():
    """`sweep(..., dense=...)` returns the flagged points' orbits (they were
    recorded but dropped, so `rubjax figure3` ran its four orbits again), the
    same bits as `simulate(..., dense=True)` on the same engine."""
    kw = dict(model="lateral", n_rev=20, n_keep=5)
    res = rj.sweep(P, over={"s": [1.0, 1.4]}, dense=[1], progress=False, **kw)
    assert res.dense is not None and sorted(res.dense) == [1]
    sol = rj.simulate(P, 1.4, method=rj.AdaptiveStep(), dense=True, **kw)
    np.testing.assert_array_equal(res.dense[1], np.asarray(sol.orbit))
