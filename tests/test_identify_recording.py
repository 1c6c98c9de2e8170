"""Identification from a rig's recording, end to end (rubjax._identify).

The recording is tests/rig_recording.py's: five parameters off Table 1, six
dwells, probes at 52 and 141 degrees, the keyphasor mark at 137 degrees,
19 997.3 Hz sampling and 2 % noise. One fit from Table 1 (module fixture,
profiles included) serves the recovery, profile and command-line tests; the
not-identifiable case and the design reuse its compiled programs (the same
shapes: six lanes, 32 points per revolution, five free parameters).
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

import rubjax as rj
from rubjax import cli
from rubjax._identify import (
    FIT_CONTACT,
    design,
    identify,
    process_recording,
    save_recording,
    simulate_recording,
)
from rubjax._identify.diagnosis import MAX_SIGMA
from tests.rig_recording import (
    EXPECTED,
    MARK_DEG,
    PROBE_ANGLES_DEG,
    REVOLUTIONS,
    SAMPLE_RATE_HZ,
    SPEEDS_HZ,
    TRUTH,
    rig_recording,
)

#: fits of a simulated rig recording, with profiles and designs: minutes on 2 cores
pytestmark = pytest.mark.slow

FREE = "mu,beta,zeta_l,me"

#: chi-square quantile, 5 degrees of freedom, 99.9 %: the joint test of the
#: five errors against their covariance
CHI2_5_999 = 20.515


@pytest.fixture(scope="module")
def recording():
    return rig_recording()


@pytest.fixture(scope="module")
def fit(recording):
    return identify(
        recording,
        rj.Params(),
        FREE,
        profile_points=5,
        model="lateral",
        contact=FIT_CONTACT,
    )


def test_generator_matches_the_closed_form(jeffcott):
    # A linear rotor (beta = 1, mu = 0) has the closed-form steady state
    # z = Z exp(i Omega t): the recording's probes must read its projections,
    # and the keyphasor must fire where Omega t passes the mark.
    linear = rj.Params(beta=1.0, mu=0.0, zeta_l=0.05)
    rec = simulate_recording(
        linear,
        SPEEDS_HZ,
        sample_rate_hz=SAMPLE_RATE_HZ,
        revolutions=REVOLUTIONS,
        mark_deg=MARK_DEG,
        probe_angles_deg=PROBE_ANGLES_DEG,
        noise=0.0,
        model="lateral",
        contact=FIT_CONTACT,
    )
    a = np.deg2rad(PROBE_ANGLES_DEG)
    for d, hz in enumerate(SPEEDS_HZ):
        chosen = rec.segment == d
        t = rec.time_s[chosen]
        pulses = rec.keyphasor_s[(rec.keyphasor_s >= t[0]) & (rec.keyphasor_s <= t[-1])]
        # the drive angle at the recording's times, from its own keyphasor
        angle = np.deg2rad(MARK_DEG) + 2 * np.pi * hz * (t - pulses[0])
        s = 2 * np.pi * hz / float(linear.Omega_s1)
        state, amplitude = jeffcott(linear, s)
        z = (state[0] + 1j * state[1]) * np.exp(1j * angle)
        for probe, v in ((rec.probe_a_m, a[0]), (rec.probe_b_m, a[1])):
            expected = z.real * np.cos(v) + z.imag * np.sin(v)
            # The transient after 150 revolutions has decayed by e^-40 (zeta_l =
            # 0.05); Dopri8's global error at rtol 1e-10 over ~16 000 steps is
            # 2.5e-8 of the amplitude (measured); 1e-7 of it is the tolerance
            # (a wrong sign or angle convention would be of order 1).
            np.testing.assert_allclose(
                probe[chosen], expected, rtol=0, atol=1e-7 * amplitude
            )


def test_recovery_from_table1(fit):
    assert fit.converged, fit.message
    assert fit.free == ("mu", "beta", "zeta_l", "me", "alpha")  # phase by default
    assert fit.period == (1,) * 6 and not fit.warnings
    # speeds from the keyphasor: exact pulses, so rounding only
    np.testing.assert_allclose(fit.speeds_hz, SPEEDS_HZ, rtol=1e-10)
    errors = np.array([fit.estimates[n] - EXPECTED[n] for n in fit.free])
    z = errors / np.array([fit.stderr[n] for n in fit.free])
    # each parameter within 3 of its standard errors, and all five jointly
    # within the 99.9 % ellipsoid of their covariance
    assert np.all(np.abs(z) < 3.0), dict(zip(fit.free, z, strict=True))
    assert errors @ np.linalg.solve(fit.covariance, errors) < CHI2_5_999
    # The residuals are weighted by the scatter's standard errors: sigma^2
    # has 379 degrees of freedom, relative spread sqrt(2/379) = 7 %; 5 of them.
    assert abs(fit.sigma**2 - 1.0) < 5 * np.sqrt(2 / 379), fit.sigma
    assert fit.seconds < 300.0  # the fit, profiles included, in under 5 minutes
    orbits = process_recording(rig_recording())
    assert (
        len(fit.model_orbits) == 6
        and fit.model_orbits[0].shape == orbits[0].orbit.shape
    )


def test_fixed_phase(recording):
    # phase=False (--fixed-phase): alpha, the angle from the mark, is held at
    # params0's value (here the true -77 deg) and the other four are fitted.
    alpha = EXPECTED["alpha"]
    held = identify(
        recording,
        rj.Params(alpha=alpha),
        FREE,
        phase=False,
        model="lateral",
        contact=FIT_CONTACT,
    )
    assert held.free == ("mu", "beta", "zeta_l", "me") and held.converged
    assert float(held.params.alpha) == alpha
    for name, value in held.estimates.items():
        assert abs(value - EXPECTED[name]) < 3 * held.stderr[name], name


def test_two_free_parameters_cannot_match_the_rig(recording):
    # The default free set (mu, beta; alpha with the phase) with zeta_l and me
    # held at Table 1, off the rig's: the iteration settles on residuals far
    # above the recording's noise (sigma 68 measured with the default model),
    # and the fit says so: not converged, with what to free.
    res = identify(
        recording, rj.Params(), "mu,beta", model="lateral", contact=FIT_CONTACT
    )
    assert not res.converged and res.sigma > MAX_SIGMA, res.sigma
    assert res.suggested_free == ("mu", "beta", "zeta_l", "me")
    assert f"the residuals are {res.sigma:.3g} times the recording's noise" in (
        res.message
    )
    assert "try free='mu,beta,zeta_l,me'" in res.message


def test_profiles_agree_with_the_covariance(fit):
    # A well-identified case (standard errors 0.03-0.05 % of the values):
    # the profile must be the covariance's parabola. The Gauss-Newton
    # covariance leaves out the residuals' own curvature sum(r d2r), about
    # 1/sqrt(m) = 5 % of J^T J here, and the model's change over +-2
    # standard errors is far smaller: 10 % of delta_chi2 is the tolerance.
    for name, profile in fit.profiles.items():
        far = profile.quadratic > 0.5
        assert np.all(profile.converged), name
        np.testing.assert_allclose(
            profile.delta_chi2[far], profile.quadratic[far], rtol=0.1, err_msg=name
        )
        assert abs(profile.delta_chi2[2]) < 1e-6  # the centre is the optimum


def test_speeds_that_never_touch_are_flagged(recording):
    # The rotor 30 um further from the stator: the orbits (<= 9 um at these
    # speeds) never reach the clearance, so mu has no effect and beta acts
    # only through the damping Cl ~ zeta_l / sqrt(beta).
    far = {"delta": 0.97e-3}
    rec = rig_recording(TRUTH.replace(**far))
    res = identify(rec, rj.Params(**far), FREE, model="lateral", contact=FIT_CONTACT)
    text = " ".join(res.warnings)
    assert not res.identifiable[res.free.index("mu")]
    assert not res.identifiable[res.free.index("beta")]
    assert "mu (standard error unbounded) is not identifiable" in text
    # Cl = 2 zeta_l sqrt(K1 M / beta): the data fix zeta_l / sqrt(beta)
    assert "beta, zeta_l are not separately identifiable" in text
    assert "the data fix zeta_l * beta^-0.5)" in text
    assert "no dwell's averaged orbit reaches the clearance" in text
    # me and the phase stay determined
    assert res.identifiable[res.free.index("me")]
    assert res.identifiable[res.free.index("alpha")]


def test_design_adds_to_the_fit(fit):
    candidates = np.linspace(60.0, 160.0, 6)
    plan = design(candidates, 2, prior=fit, model="lateral", contact=FIT_CONTACT)
    assert plan.free == fit.free and plan.speeds_hz.size == 2
    assert set(plan.speeds_hz) <= set(candidates)
    # more information can only shrink the variances: (F0 + F)^-1 <= F0^-1
    # stderr and estimates: one labelled form, by name
    assert set(plan.stderr) == set(fit.stderr) == set(fit.estimates)
    for name, err in plan.stderr.items():
        assert err <= fit.stderr[name] * (1 + 1e-9), name
    assert plan.log_det == pytest.approx(plan.log_det_of(plan.speeds_hz), rel=1e-12)
    # No single exchange of a chosen speed for another usable one raises the
    # criterion: the exchange algorithm's stopping rule, checked by brute force.
    usable = [
        c
        for c, k in zip(candidates, plan.periods, strict=True)
        if k and c not in plan.speeds_hz
    ]
    assert usable and len(usable) + 2 + len(plan.excluded) == candidates.size
    for i, c in itertools.product(range(2), usable):
        swapped = plan.speeds_hz.copy()
        swapped[i] = c
        assert plan.log_det_of(swapped) <= plan.log_det + 1e-9 * abs(plan.log_det)


def test_cli_identify_and_design(tmp_path, capsys, recording):
    path = tmp_path / "rig.npz"
    save_recording(path, recording)
    fit_model = ["--model", "lateral", "--contact", "smooth"]
    rc = cli.main(
        ["identify", "--data", str(path), "--free", FREE, *fit_model, "--json"]
    )
    out, err = capsys.readouterr()
    obj = json.loads(out)  # stdout is exactly one JSON object
    assert rc == 0 and obj["converged"] and "identify: iter" in err
    for key in ("estimates", "stderr", "correlation", "speeds_hz", "period"):
        assert key in obj
    assert set(obj["estimates"]) == {"mu", "beta", "zeta_l", "me", "alpha"}
    assert obj["period"] == [1] * 6 and len(obj["correlation"]) == 5
    assert obj["params"]["mu"] == obj["estimates"]["mu"]
    assert obj["protocol"]["points_per_rev"] == 32
    # design, after fitting the same file: the compiled programs of the fit
    # and of test_design_adds_to_the_fit serve again
    argv = [
        "design",
        "--data",
        str(path),
        "--free",
        FREE,
        *fit_model,
        "--json",
        "--quiet",
    ]
    rc = cli.main([*argv, "--candidates", "60:160:6", "--dwells", "2"])
    obj = json.loads(capsys.readouterr().out)
    assert rc == 0 and len(obj["speeds_hz"]) == 2 and obj["fit"]["converged"]
    assert set(obj["stderr"]) == {"mu", "beta", "zeta_l", "me", "alpha"}
