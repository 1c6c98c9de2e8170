"""Branches through contact changes: crossings, grazing, right period doublings.

The torsional model's period-2 branch near the chaotic window (Table 1): its
period doubling at the default resolution against an independent, converged
computation (Newton on two revolutions of a separate fine-step integrator,
finite-difference Jacobian: the multiplier crosses -1 between s = 2.590 and
2.592); the grazing test function on a sampled extremum. The period-4
branch born at the doubling, which grazes at s = 2.59792, is checked in
tests/test_bifset.py, whose chart continues it.

The branch starts from a state of its orbit (from a run of `rubjax
branches`) as Newton's guess, so no warm-up is compiled.
"""

from __future__ import annotations

import numpy as np
import pytest

import rubjax as rj
from rubjax._attractors.grazing import surface_extrema

#: grazing located on continued branches: minutes on 2 cores
pytestmark = pytest.mark.slow

#: a period-2 orbit at s = 2.5816 (SI)
P2_GUESS = [
    -9.058182801695169e-07,
    1.344092903715199e-06,
    -0.0004694469891620888,
    -0.0037272157692747757,
    -1.130842860259097e-05,
    0.007219642976245115,
]


def _branch(params, start, stop, period, guess):
    return rj.continuation(
        params,
        "s",
        start,
        stop,
        period=period,
        model="torsional",
        orbit=np.array(guess),
        switch=False,
        ds_max=0.02,
    )


def test_period_doubling_where_a_converged_computation_puts_it(tmp_path):
    """Table 1: the doubling lies in 2.590-2.592, with a step check that
    moves it by less than 1e-6; no fold is reported, the orbit touches once
    per revolution (2 crossings per period), `periodic_orbit` agrees with
    the branch at one of its points, and the branch file keeps the
    crossings. (mu = 0.4 and 0.6, and the period-4 grazing, are checked on
    the two-parameter chart of tests/test_bifset.py.)"""
    params = rj.Params()
    res = _branch(params, 2.585, 2.595, 2, P2_GUESS)
    assert "fold" not in list(res.bif_type)
    pd = [b for b in res.bifurcations() if b["type"] == "period-doubling"]
    assert len(pd) == 1
    assert 2.590 < pd[0]["param"] < 2.592
    assert pd[0]["detail"] == "stable->unstable"
    assert pd[0]["step_change"] < 1e-3 and abs(pd[0]["param_shift"]) < 1e-6
    assert np.all(res.crossings == 2)
    i = int(np.argmin(np.abs(res.values - 2.5875)))
    po = rj.periodic_orbit(
        params,
        float(res.values[i]),
        model="torsional",
        period=2,
        y0=res.state[i],
        steps_per_rev=int(res.meta["protocol"]["steps_per_rev"]),
        record=False,
    )
    assert np.allclose(po.state, res.state[i], rtol=0, atol=1e-12)
    assert np.abs(po.floquet - res.multipliers[i]).max() < 1e-8
    back = rj.BranchResult.load(res.save(tmp_path / "branches.npz"))
    assert np.array_equal(back.crossings, res.crossings)
    assert back.bifurcations() == res.bifurcations()


def test_surface_extrema_refines_a_sampled_extremum():
    """The parabola through three samples around an extremum of a smooth
    series recovers its value to O(h^4): cos sampled 64 times a period has
    its maximum within 1e-5 of the true one, with the sign kept."""
    t = np.arange(64) / 64 + 0.3 / 64  # no sample at the peak
    for level in (0.9995, 1.0005):
        g = np.cos(2 * np.pi * t) - level
        got = float(surface_extrema(np.asarray(g)))
        assert abs(got - (1.0 - level)) < 1e-5
        assert np.sign(got) == np.sign(1.0 - level)
