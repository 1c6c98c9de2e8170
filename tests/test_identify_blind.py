"""Calibration on a blind rig: a recording that rubjax did not make.

tests/blind_rig.py integrates the torsional model written out again from the
spec in NumPy, by SciPy's DOP853 with the exact switched contact law (each
smooth piece on its own, its end located as an event), and records it as a
rig would (probes at 45 and 135 degrees, 20 003.7 Hz, 2 % noise, six dwells
of periods 1, 1, 1, 1, 4, 2). The fit (rubjax's fixed-step RK4 with cut
steps, Newton shooting) meets an integrator and a code other than its own.

* `test_independent_model_is_rubjax_physics`: the independent integrator and
  `rj.simulate` (RK4 with cut steps) agree at one speed to 1e-6 of each
  component's amplitude (measured 4e-8 at 500 steps per revolution, falling
  at RK4's order), so the recording is the same physics, not a different
  model.
* `test_calibration` (slow): the default fit (switched law) lands every
  parameter within 3 standard errors of the truth, with sigma near 1 and no
  flag that the model misses the data (measured: 0.14-0.97 standard errors,
  sigma 0.980).
* `test_smooth_law_is_flagged` (slow): the smooth law's fit of the same
  recording is biased (beta several standard errors off) and says so.
"""

from __future__ import annotations

import numpy as np
import pytest

import rubjax as rj
from rubjax._identify import FIT_CONTACT
from tests import blind_rig

FREE = ("mu", "beta", "zeta_l", "me", "alpha")


@pytest.fixture(scope="module")
def recording():
    """The blind recording (13 s of CPU to integrate)."""
    return blind_rig.blind_recording()


@pytest.fixture(scope="module")
def switched_fit(recording):
    return rj.identify(recording, rj.Params(), FREE, model="torsional")


def standardised(fit) -> dict[str, float]:
    """(estimate - truth) / stderr by name."""
    return {n: (fit.estimates[n] - blind_rig.EXPECTED[n]) / fit.stderr[n] for n in FREE}


def test_independent_model_is_rubjax_physics():
    hz = 108.0
    c = blind_rig.constants(blind_rig.TRUTH, hz)
    revs = np.arange(16, 21)
    _, mine, switches = blind_rig.integrate(c, revs[-1] / hz, revs / hz)
    assert switches > 20  # in and out of contact every revolution
    s = blind_rig.speed_ratio(blind_rig.TRUTH, hz)
    params = blind_rig.truth_params()
    assert s == pytest.approx(float(params.speed_ratio(hz)), rel=1e-14)
    sol = rj.simulate(
        params,
        s,
        model="torsional",
        n_rev=20,
        n_keep=5,
        steps_per_rev=500,
        method=rj.FixedStep(events=True),
    )
    theirs = np.asarray(sol.state)
    amplitude = np.max(np.abs(mine), axis=0)
    assert np.max(np.abs(theirs - mine) / amplitude) < 1e-6


@pytest.mark.slow
def test_recording_is_as_described(recording):
    dwells = rj.process_recording(recording)
    assert [d.period for d in dwells] == list(blind_rig.PERIODS)
    speeds = [d.speed_hz for d in dwells]
    np.testing.assert_allclose(speeds, blind_rig.SPEEDS_HZ, rtol=1e-9)
    for d in dwells:  # every dwell reaches the clearance
        r = np.hypot(d.orbit[:, 0], d.orbit[:, 1] - blind_rig.TRUTH["delta"])
        assert r.max() > blind_rig.TRUTH["R0"]


@pytest.mark.slow
def test_calibration(switched_fit):
    fit = switched_fit
    assert fit.converged, fit.message
    assert fit.period == blind_rig.PERIODS
    z = standardised(fit)
    assert all(abs(v) < 3.0 for v in z.values()), z
    assert 0.9 < fit.sigma < 1.1
    assert fit.model_explains_noise
    assert not any("does not explain" in w for w in fit.warnings)


@pytest.mark.slow
def test_smooth_law_is_flagged(recording, switched_fit):
    fit = rj.identify(
        recording, rj.Params(), FREE, model="torsional", contact=FIT_CONTACT
    )
    z = standardised(fit)
    assert abs(z["beta"]) > 3.0, z
    assert fit.sigma > switched_fit.sigma
    assert not fit.model_explains_noise
    assert any("does not explain" in w for w in fit.warnings)
    assert fit.to_dict()["model_explains_noise"] is False
