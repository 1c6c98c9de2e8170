"""Lyapunov exponents (rubjax._chaos.lyapunov) and the classification of points.

The expensive runs are module fixtures, each compiled once: the Lorenz
largest exponent, its spectrum, and one batched rotor run (a periodic and a
chaotic speed side by side) plus the chaotic speed at twice the length.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import rubjax
from rubjax._attractors.shooting import monodromy
from rubjax._chaos.classify import (
    CHAOTIC,
    FAILED,
    PERIODIC,
    QUASI_PERIODIC,
    UNRESOLVED,
    classify,
    distinct_values,
    repeat_period,
    zero_one_test,
)
from rubjax._chaos.lyapunov import lyapunov, lyapunov_points
from rubjax.examples import Lorenz, LorenzParams

#: Viswanath (1998): the largest exponent of Lorenz at (10, 28, 8/3)
LORENZ_LAMBDA1 = 0.9056

#: Lorenz time averaged over (after 20 units of transient). The finite-time
#: exponent fluctuates about its limit with a standard deviation measured at
#: 0.0047 (0.5 %) over T = 1000 and 0.0034 (0.37 %) over T = 2000 (16 starts
#: each; docs/chaos.md), so at T = 2000 the 2 % tolerance is over 5 standard
#: deviations: robust to the start, the platform and round-off.
LORENZ_T = 2000

#: RK4 steps per unit of Lorenz time (h = 0.01, the usual step for Lorenz;
#: the policy's 312 moves the exponent by less than 0.1 %)
LORENZ_STEPS = 100

#: the periodic and chaotic speeds (lateral model): s = 1.4 is period 1 and
#: s = 2.6 lies in the chaotic band 2.60-2.61 (docs/reproduction.md, row 5)
S_PERIODIC, S_CHAOTIC = 1.4, 2.6


@pytest.fixture(scope="module")
def lorenz_points():
    """Lorenz from a start on the attractor's basin and from a diverging start."""
    mdl = Lorenz()
    c = mdl.coefficients(LorenzParams(rho=np.array([28.0, 28.0])), None)
    y0 = np.array([[1.0, 1.0, 20.0], [1e7, 1e7, 1e7]])
    return lyapunov_points(
        mdl,
        c,
        np.array([LORENZ_STEPS, LORENZ_STEPS]),
        n_rev=LORENZ_T + 20,
        n_keep=LORENZ_T,
        y0=y0,
    )


@pytest.fixture(scope="module")
def lorenz_lambda1(lorenz_points):
    return lorenz_points.exponents[0]


@pytest.fixture(scope="module")
def lorenz_spectrum():
    return lyapunov(
        LorenzParams(),
        model=Lorenz(),
        n_rev=320,
        n_keep=300,
        y0=[1.0, 1.0, 20.0],
        spectrum=True,
        steps_per_rev=LORENZ_STEPS,
    )


@pytest.fixture(scope="module")
def rotor_runs(table1):
    """One program: the periodic and chaotic speeds over 125 kept revolutions,
    and the chaotic one again over 250 (the run length doubled)."""
    res = lyapunov(
        table1,
        np.array([S_PERIODIC, S_CHAOTIC, S_CHAOTIC]),
        model="lateral",
        n_rev=np.array([500, 500, 625]),
        n_keep=np.array([125, 125, 250]),
        full_output=True,
    )
    short = dataclasses.replace(
        res,
        exponents=res.exponents[:2],
        samples=res.samples[:2, :125],
        status=res.status[:2],
        final=res.final[:2],
        n_steps=res.n_steps[:2],
    )
    return short, res.exponents[2]


def test_lorenz_largest_exponent(lorenz_lambda1):
    assert abs(lorenz_lambda1 / LORENZ_LAMBDA1 - 1) < 0.02


def test_lorenz_spectrum(lorenz_spectrum):
    lam = lorenz_spectrum
    assert lam.shape == (3,)
    # The sum is the (constant) divergence -(sigma + 1 + beta) of the field.
    assert lam.sum() == pytest.approx(-(10 + 1 + 8 / 3), rel=2e-3)
    assert abs(lam[1]) < 0.02  # the flow direction: a zero exponent
    assert abs(lam[0] / LORENZ_LAMBDA1 - 1) < 0.05


def test_periodic_point_matches_floquet(table1, rotor_runs):
    """At a period-1 point, lambda_1 = ln|largest Floquet multiplier| / T."""
    short, _ = rotor_runs
    assert short.status.tolist() == [0, 0]
    assert repeat_period(short.samples[:1])[0] == 1
    mdl = rubjax.make_model("lateral")
    c = mdl.coefficients(table1, np.float64(S_PERIODIC))
    mono = np.asarray(monodromy(mdl, c, short.final[0], int(short.n_steps[0]), 1))
    T = float(table1.period(S_PERIODIC))
    floquet = np.log(np.max(np.abs(np.linalg.eigvals(mono)))) / T
    assert short.exponents[0] == pytest.approx(floquet, rel=0.05)
    assert short.exponents[0] < 0


def test_chaotic_point_positive_and_stable(rotor_runs):
    short, long = rotor_runs
    lam_125, lam_250 = short.exponents[1], long
    assert lam_125 > 10.0 and lam_250 > 10.0
    # A finite-time average over a chaotic orbit is itself a random number:
    # over 24 starts 1e-9 m apart it came out 54 +- 18 /s over 125 kept
    # revolutions and 52 +- 8 over 500 (docs/chaos.md). The two lengths here
    # agree within twice that spread.
    assert abs(lam_250 / lam_125 - 1) < 0.66


def test_samples_are_simulates(table1, rotor_runs):
    """The run behind the exponent is simulate's run with the same steps (fixed,
    cut at the contact switch)."""
    short, _ = rotor_runs
    sol = rubjax.simulate(
        table1,
        S_PERIODIC,
        model="lateral",
        n_rev=500,
        n_keep=125,
        method=rubjax.FixedStep(events=True),
    )
    np.testing.assert_allclose(short.samples[0], np.asarray(sol.state), atol=1e-15)


def test_points_api_failed_and_shapes(lorenz_points):
    """A diverging point gets NaN and its status; others are unaffected."""
    res = lorenz_points
    assert res.exponents.shape == (2,) and res.samples.shape == (2, LORENZ_T, 3)
    assert res.status[0] == 0 and res.status[1] != 0
    assert np.isfinite(res.exponents[0]) and np.isnan(res.exponents[1])


# -- classification -----------------------------------------------------------


def test_distinct_values_counting_rule():
    y = np.tile([1.0, 2.0, 3.0], 40) + 1e-9
    assert distinct_values(y) == 3
    assert distinct_values(np.ones(10)) == 1
    assert distinct_values(np.stack([np.ones(9), np.arange(9.0)])).tolist() == [1, 9]
    assert distinct_values([1.0, np.nan]) == 0


def _logistic(n: int, x: float = 0.3) -> np.ndarray:
    out = np.empty(n)
    for i in range(n):
        x = 4.0 * x * (1.0 - x)
        out[i] = x
    return out


def test_zero_one_test_separates_chaos_from_regular():
    m = np.arange(125)
    assert zero_one_test(_logistic(125)) > 0.8
    golden = (np.sqrt(5) - 1) / 2
    assert zero_one_test(np.cos(2 * np.pi * golden * m)) < 0.5
    assert zero_one_test(np.full(125, 2.0)) == 0.0  # a constant is regular


def test_classify_from_samples_and_exponents():
    m = np.arange(125)
    golden = (np.sqrt(5) - 1) / 2
    y = np.stack(
        [
            np.tile([1.0, 2.0, 5.0], 42)[:125],  # period 3
            np.cos(2 * np.pi * golden * m),  # quasi-periodic
            _logistic(125),  # chaotic
            _logistic(125, 0.7),  # not periodic, exponent negative
            np.full(125, np.nan),  # failed
        ]
    )
    T = 0.004
    lam = np.array([-20.0, 0.0, 60.0, -20.0, 0.0])  # 1/s
    cl = classify(y, lam, period=T)
    assert cl.labels.tolist() == [PERIODIC, QUASI_PERIODIC, CHAOTIC, UNRESOLVED, FAILED]
    assert cl.periods.tolist() == [3, 0, 0, 0, 0]
    assert cl.names[:3] == ["period-3", "quasi-periodic", "chaotic"]
    # Without exponents the 0-1 test decides what is not periodic.
    alone = classify(y[:3])
    assert alone.labels.tolist() == [PERIODIC, QUASI_PERIODIC, CHAOTIC]


def test_bifurcation_coloured_by_class(rotor_runs):
    from matplotlib.figure import Figure

    short, _ = rotor_runs
    cl = classify(short.samples, short.exponents, period=[0.0045, 0.0037])
    assert cl.names == ["period-1", "chaotic"]
    ax = Figure().add_subplot()
    rubjax.plot.bifurcation(
        [S_PERIODIC, S_CHAOTIC], short.samples[..., 1], classes=cl, ax=ax
    )
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["period-1", "chaotic"]
    ax2 = rubjax.plot.lyapunov([S_PERIODIC, S_CHAOTIC], short.exponents, classes=cl)
    assert ax2.figure is not None


@pytest.mark.slow
def test_sweep_adds_the_exponent_of_every_point(tmp_path):
    """`sweep(..., lyapunov=True)` gives each point the exponent `lyapunov`
    computes for it alone (the same fixed-step tangent run: to 1e-9
    relative), and the exponents survive the file round trip."""
    import rubjax as rj

    kw = dict(model="lateral", n_rev=60, n_keep=40)
    res = rj.sweep(
        over={"s": [1.4, 2.603]},
        method=rj.FixedStep(),
        progress=False,
        lyapunov=True,
        **kw,
    )
    assert res.lyapunov.shape == (2,)
    alone = rj.lyapunov(rj.Params(), 1.4, **kw)
    np.testing.assert_allclose(res.lyapunov[0], alone, rtol=1e-9)
    sol = rj.simulate(rj.Params(), 1.4, lyapunov=True, **kw)
    np.testing.assert_allclose(float(sol.lyapunov), alone, rtol=1e-12)
    path = res.save(tmp_path / "l.npz")
    np.testing.assert_array_equal(rj.SweepResult.load(path).lyapunov, res.lyapunov)


@pytest.mark.slow
def test_step_check_falls_at_rk4_order_at_a_periodic_point():
    """At the lateral period-2 point s = 2.5 the exponent's change on
    doubling the steps (tangent steps cut at the contact switch) falls by
    at least 8 from 64 to 128 steps a revolution (order >= 3; RK4's is 4;
    measured 2.9e-3 -> 1.8e-4 1/s over 250 revolutions, 16-fold)."""
    changes = [
        float(
            lyapunov(
                rubjax.Params(),
                [2.5],
                model="lateral",
                n_rev=250,
                n_keep=100,
                check_steps=True,
                steps_per_rev=n,
            ).step_change[0]
        )
        for n in (64, 128)
    ]
    assert changes[0] < 5e-3 and changes[1] < changes[0] / 8, changes
