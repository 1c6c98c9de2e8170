"""Run-up and coast-down (rubjax._chaos.runup): the ramped drive and its limits.

* at rate 0 the ramped model is the constant-speed model (same samples);
* as the rate -> 0 the run-up's once-per-revolution samples approach the
  stepped continuation sweep (`sweep(..., mode="continuation")`) through a
  period-1 range (s = 1.15-1.30, lateral model: docs/reproduction.md, check e);
* results save, load and plot.
"""

from __future__ import annotations

import numpy as np
import pytest

import rubjax
from rubjax._chaos.runup import (
    RampLateral,
    RampTorsional,
    RunupResult,
    make_ramp,
    runup,
)

S0, S1 = 1.15, 1.30
RATES = (40.0, 10.0)  # Hz/s


@pytest.fixture(scope="module")
def ramps(table1):
    return [runup(table1, S0, S1, r, model="lateral", n_settle=300) for r in RATES]


@pytest.fixture(scope="module")
def stepped(table1):
    s = np.linspace(S0, S1, 7)
    res = rubjax.sweep(
        table1,
        over={"s": s},
        model="lateral",
        mode="continuation",
        n_rev=300,
        n_keep=10,
        progress=False,
    )
    return s, res.y[:, -1]


def test_rate_zero_is_the_constant_speed_model(table1):
    s = 1.4
    omega = float(table1.drive_speed(s))
    ramp = RampLateral(rate=0.0)
    y0 = np.array([0, 0, 0, 0, 0.0, omega])
    a = rubjax.simulate(table1, s, model=ramp, n_rev=60, n_keep=5, y0=y0)
    b = rubjax.simulate(table1, s, model="lateral", n_rev=60, n_keep=5)
    assert a.state.shape == (5, 6)
    np.testing.assert_allclose(a.state[:, :4], b.state, rtol=0, atol=1e-6 * 1e-6)
    np.testing.assert_allclose(a.state[:, 5], omega)


def test_make_ramp_models():
    assert isinstance(make_ramp("torsional", 5.0), RampTorsional)
    m = make_ramp("lateral", -5.0)
    assert m.state_names[-2:] == ("phi_d", "Omega_d")
    assert m.to_dict()["rate_hz_per_s"] == -5.0


def test_ramp_covers_the_range(ramps, table1):
    for r, rate in zip(ramps, RATES, strict=True):
        assert r.status == 0 and r.rate_hz_per_s == rate
        # per-revolution speeds: the first and last whole revolutions' middles
        assert r.speeds_s[0] == pytest.approx(S0, abs=1e-2)
        assert r.speeds_s[-1] == pytest.approx(S1, abs=1e-2)
        assert np.all(np.diff(r.speeds_s) > 0)
        # the envelope holds the once-per-revolution sample and the 1x amplitude
        assert np.all((r.y_min <= r.y + 1e-12) & (r.y <= r.y_max + 1e-12))
        assert np.all(r.amp_1x_y <= 0.5 * (r.y_max - r.y_min) * 1.05 + 1e-9)


def test_slow_ramp_approaches_the_stepped_sweep(ramps, stepped):
    s, y_sweep = stepped
    inner = slice(1, -1)
    amp = np.max(np.abs(y_sweep))
    errs = [
        np.max(np.abs(np.interp(s[inner], r.speeds_s, r.y) - y_sweep[inner])) / amp
        for r in ramps
    ]
    # The lag of a ramp behind the steady state is proportional to the rate.
    assert errs[1] < 0.5 * errs[0]
    assert errs[1] < 0.02


def test_save_load_plot(ramps, tmp_path):
    path = ramps[1].save(tmp_path)
    assert path.name == "runup.npz"
    back = RunupResult.load(path)
    np.testing.assert_array_equal(back.amp_1x_y, ramps[1].amp_1x_y)
    assert back.rate_hz_per_s == RATES[1]
    ax = rubjax.plot.runup(list(ramps))
    assert ax.get_ylabel() == "$y$ (µm)"
    ax.figure.savefig(tmp_path / "r.png")
