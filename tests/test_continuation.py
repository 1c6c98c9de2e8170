"""Pseudo-arclength continuation of periodic orbits (`rubjax.continuation`).

* Mathieu (`rubjax.examples.Mathieu`), continued in `a` at q = 1: the trivial
  orbit's multipliers pass +1 at the characteristic values of period pi
  (even order: a0, b2, a2) and -1 at those of period 2 pi (odd order: b1,
  a1); each is located to 1e-6 of `scipy.special.mathieu_a` / `mathieu_b`.
* The lateral rotor (switched law) in s from 1.40 to 1.49: the period-1
  branch doubles where a brute-force run-up doubles its count (within one
  grid step), the period-2 branch is switched onto, and a long simulation
  started on a continued stable orbit stays on it.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import mathieu_a, mathieu_b

import rubjax as rj
from rubjax._attractors.branch_result import BranchResult
from rubjax._attractors.continuation import continuation
from rubjax._attractors.plot import branches as plot_branches
from rubjax.examples import Mathieu, MathieuParams

#: branches continued through their bifurcations: minutes on 2 cores
pytestmark = pytest.mark.slow

Q = 1.0


@pytest.fixture(scope="module")
def mathieu():
    return continuation(
        MathieuParams(a=-1.0, q=Q),
        "a",
        -1.0,
        5.0,
        model=Mathieu(),
        steps_per_rev=400,
        switch=False,
    )


def test_mathieu_crossings_at_characteristic_values(mathieu):
    want = [
        ("fold", mathieu_a(0, Q)),
        ("period-doubling", mathieu_b(1, Q)),
        ("period-doubling", mathieu_a(1, Q)),
        ("fold", mathieu_b(2, Q)),
        ("fold", mathieu_a(2, Q)),
    ]
    got = sorted(zip(mathieu.bif_param, mathieu.bif_type, strict=True))
    assert [t for _, t in got] == [t for t, _ in want]
    for (p, _), (_, ref) in zip(got, want, strict=True):
        assert abs(p - ref) < 1e-6
    # inside the stable bands the multipliers stay on the unit circle
    a = mathieu.values
    band = (a > mathieu_a(1, Q) + 0.05) & (a < mathieu_b(2, Q) - 0.05)
    assert band.any() and np.all(mathieu.stability[band] == 0)
    assert np.all(mathieu.stability[a < mathieu_a(0, Q) - 0.05] == -1)


@pytest.fixture(scope="module")
def rotor():
    return continuation(
        rj.Params(),
        "s",
        1.40,
        1.49,
        period=1,
        model="lateral",
        contact="switched",
        ds_max=0.1,
    )


@pytest.fixture(scope="module")
def brute():
    """A run-up (each speed from the previous final state), as in the docs."""
    p = rj.Params()
    grid = np.round(np.arange(1.40, 1.4901, 0.01), 4)
    N = rj.fixed_step_count(p, grid.min(), model="lateral")
    u, counts, ys = None, [], []
    for s in grid:
        sol = rj.simulate(
            p, float(s), model="lateral", n_rev=250, n_keep=40, steps_per_rev=N, y0=u
        )
        u = np.asarray(sol.state[-1])
        y = np.sort(np.asarray(sol.y))
        amp = max(np.ptp(y), np.abs(y).max())
        counts.append(1 + int(np.sum(np.diff(y) > 1e-3 * amp)))
        ys.append(np.asarray(sol.y))
    return grid, np.array(counts), np.array(ys), N


def test_rotor_period_doubling_matches_brute_force(rotor, brute):
    grid, counts, _, N = brute
    assert rotor.meta["protocol"]["steps_per_rev"] == N
    pd = rotor.bif_param[
        (rotor.bif_type == "period-doubling") & (rotor.bif_branch == 0)
    ]
    assert pd.size >= 1
    doubles = grid[1:][(counts[1:] == 2 * counts[:-1])]
    assert doubles.size >= 1
    step = grid[1] - grid[0]
    for p in pd:
        assert np.min(np.abs(doubles - p)) <= step + 1e-12
    # the period-1 branch is stable before the doubling and unstable after it
    b0 = rotor.branch == 0
    before = b0 & (rotor.values < pd[0] - 1e-3)
    after = b0 & (rotor.values > pd[0] + 1e-3)
    assert np.all(rotor.stable[before]) and not np.any(rotor.stable[after])
    m = rotor.bif_multiplier[rotor.bif_type == "period-doubling"][0]
    assert abs(m + 1.0) < 1e-3


def test_switched_period_two_branch_is_followed(rotor):
    b1 = rotor.branch == 1
    assert b1.any() and np.all(rotor.period[b1] == 2)
    assert rotor.stable[b1].any()
    # it starts at the doubling
    pd = rotor.bif_param[rotor.bif_type == "period-doubling"][0]
    assert abs(rotor.values[b1].min() - pd) < 0.01


def test_stable_continued_orbit_survives_a_long_run(rotor):
    b1 = np.flatnonzero((rotor.branch == 1) & rotor.stable)
    i = b1[np.argmin(np.abs(rotor.values[b1] - 1.48))]
    s, u = float(rotor.values[i]), rotor.state[i]
    pts = rotor.points[i, :2, 1]
    sol = rj.simulate(
        rj.Params(),
        s,
        model="lateral",
        n_rev=300,
        n_keep=40,
        steps_per_rev=rotor.meta["protocol"]["steps_per_rev"],
        y0=u,
    )
    y = np.asarray(sol.y)
    dist = np.min(np.abs(y[:, None] - pts[None, :]), axis=1)
    assert np.max(dist) < 1e-3 * np.max(np.abs(pts))


def test_branch_file_round_trip_and_plot(rotor, brute, tmp_path):
    path = rotor.save(tmp_path / "branches.npz")
    back = BranchResult.load(path)
    np.testing.assert_array_equal(back.values, rotor.values)
    np.testing.assert_array_equal(back.multipliers, rotor.multipliers)
    np.testing.assert_array_equal(back.bif_type, rotor.bif_type)
    assert back.param == "s" and back.state_names == rotor.state_names
    with np.load(path, allow_pickle=False) as z:
        assert z["bif_type"].dtype.kind == "U"
    grid, _, ys, _ = brute
    ax = plot_branches(back, (grid, ys))
    ax.figure.savefig(tmp_path / "b.png")
    assert (tmp_path / "b.png").stat().st_size > 1000


def test_bad_parameter_name():
    with pytest.raises(ValueError, match="cannot vary"):
        continuation(rj.Params(), "nonsense", 1.0, 1.1, model="lateral")


def test_neimark_sacker_test_function():
    # No branch in the tests has a Neimark-Sacker point; check the detector's
    # logic on multipliers: a complex pair leaving the unit circle counts, a
    # pair turning real does not, and the located point must sit on the circle.
    from rubjax._attractors.arclength import _Point
    from rubjax._attractors.bifurcations import _changed, _is_crossing, _ns_test

    def pt(mult):
        mult = np.asarray(mult, dtype=complex)
        return _Point(None, None, None, None, mult)

    inside = [0.9 * np.exp(0.7j), 0.9 * np.exp(-0.7j), 0.3]
    outside = [1.1 * np.exp(0.7j), 1.1 * np.exp(-0.7j), 0.3]
    real = [1.2, 0.7, 0.3]
    a, b, c = pt(inside), pt(outside), pt(real)
    fa, fb = _ns_test(a.mult), _ns_test(b.mult)
    assert fa < 0 < fb
    assert _changed("neimark-sacker", a, b, fa, fb)
    assert not _changed("neimark-sacker", a, c, fa, _ns_test(c.mult))
    assert _is_crossing("neimark-sacker", np.array([np.exp(0.7j), np.exp(-0.7j)]))
    assert not _is_crossing("neimark-sacker", np.array([1.0 + 0j, 0.5]))
