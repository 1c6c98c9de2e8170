"""What `identify` and `design` tell a person (`_identify.diagnosis`, the CLI).

Cheap: the fit itself is stubbed (`rubjax._identify.identify` replaced by a
function that returns a made-up `IdentifyResult`), so these tests check the
messages, exit statuses and units exactly, with nothing compiled. The real
fits of the rig recording that these messages describe are in
tests/test_identify_recording.py.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

import rubjax as rj
import rubjax._identify
from rubjax import cli
from rubjax._identify import Design, IdentifyResult, Measurements, save_measurements
from rubjax._identify.diagnosis import (
    explain,
    misfit,
    sigma_limit,
    stop_kind,
    suggest_free,
    unexplained_note,
)
from rubjax._identify.transforms import validate_free

#: the rig recording's six dwells (tests/rig_recording.py), Hz
SPEEDS_HZ = (71.3, 83.9, 96.2, 108.7, 121.1, 133.6)

#: the library's note on the default fit of the rig recording (mu, beta and
#: alpha free; the other parameters at Table 1): sigma 68 measured
MISFIT_NOTE = (
    "the residuals are 68.2 times the recording's noise estimate (sigma; it is "
    "about 1 when the model explains the data to within their noise): with only "
    "mu, beta, alpha free the model cannot match the data: the parameters held "
    "fixed (params0's) are likely off the rig's; try free='mu,beta,zeta_l,me'"
)

#: the same in the command line's terms
MISFIT_CLI = (
    "the residuals are 68.2 times the recording's noise estimate (sigma; it is "
    "about 1 when the model explains the data to within their noise): with only "
    "mu, beta, alpha free the model cannot match the data: the parameters held "
    "fixed (their --set values, else Table 1) are likely off the rig's; try "
    "--free mu,beta,zeta_l,me"
)


def _result(
    free=("mu", "beta", "alpha"), sigma=68.2, how="converged", data="recording"
):
    """A made-up fit, as `identify` would return it (message included)."""
    free = tuple(free)
    values = {"mu": 0.317081, "beta": 0.0467961, "zeta_l": 0.02, "me": 3.5e-5}
    values["alpha"] = -80.8641
    errors = {"mu": 0.013, "beta": 0.00088, "zeta_l": 1.6e-5, "me": 1e-8}
    errors["alpha"] = 1.3
    recording = data == "recording"
    far = misfit(sigma, recording)
    stopped = {
        "converged": "converged: relative loss change below ftol",
        "max_iter": "reached max_iter=40",
    }[how]
    converged = how == "converged" and not far
    message = stopped
    if not converged:
        note = explain(free, sigma, recording, stop_kind(stopped))
        message += "; " + ("but " if how == "converged" else "") + note
    p = len(free)
    return IdentifyResult(
        params=rj.Params(),
        free=free,
        values=np.array([values[n] for n in free]),
        stderr={n: errors[n] for n in free},
        covariance=np.diag([errors[n] ** 2 for n in free]),
        correlation=np.eye(p),
        loss=0.5 * sigma**2 * 379,
        sigma=sigma,
        iterations=13,
        evaluations=14,
        seconds=12.9,
        converged=converged,
        message=message,
        history=(),
        max_multiplier=0.5,
        speeds_hz=np.array(SPEEDS_HZ),
        period=(1,) * 6,
        identifiable=np.ones(p, bool),
        protocol={"data": data},
        suggested_free=suggest_free(free) if far else (),
    )


@pytest.fixture
def data_file(tmp_path, monkeypatch):
    """A small measurements file in tmp_path (the fit is stubbed anyway)."""
    monkeypatch.chdir(tmp_path)
    data = Measurements(
        np.array(SPEEDS_HZ[:2]), period=1, samples=np.full((2, 1, 2), 1e-5)
    )
    save_measurements(tmp_path / "rig.npz", data)
    return "rig.npz"


@pytest.fixture
def stub_fit(monkeypatch):
    """Replace the fit (and fail the design) by what each test sets."""
    made = {}

    def fake_identify(data, params0=None, free=("mu", "beta"), **kwargs):
        made["identify_kwargs"] = kwargs
        return made["result"]

    def no_design(*args, **kwargs):
        raise AssertionError("the design ran")

    monkeypatch.setattr(rubjax._identify, "identify", fake_identify)
    monkeypatch.setattr(rubjax._identify, "design", no_design)
    return made


# ---------------------------------------------------------------------------
# the diagnosis


def test_suggested_free_adds_the_rigs_unknowns():
    assert suggest_free(("mu", "beta", "alpha")) == ("mu", "beta", "zeta_l", "me")
    assert suggest_free(("me",)) == ("me", "mu", "beta", "zeta_l")
    everything = ("mu", "beta", "zeta_l", "me", "alpha")
    assert suggest_free(everything) == ("mu", "beta", "zeta_l", "me", "delta")
    assert suggest_free((*everything, "delta")) == ()


def test_misfit_only_against_a_noise_estimate():
    assert misfit(68.2, True) and misfit(float("nan"), True)
    assert not misfit(1.23, True) and not misfit(3.0, True)
    assert not misfit(68.2, False)  # measurements carry no noise estimate


def test_sigma_limit_is_the_noise_spread():
    # tests/blind_rig.py's dwells: periods 1, 1, 1, 1, 4, 2 at 32 points per
    # revolution over 24 revolutions, 5 parameters
    m_d = [64, 64, 64, 64, 256, 128]
    nu = [736, 736, 736, 736, 640, 704]
    var = 2 / 635 + sum((a / 640) ** 2 * 2 / b for a, b in zip(m_d, nu, strict=True))
    limit = sigma_limit(m_d, nu, 5)
    assert limit == pytest.approx(math.sqrt(1 + 3 * math.sqrt(var)), rel=1e-12)
    assert 1.08 < limit < 1.1  # the switched fit's 0.980 is in, the smooth 1.17 out
    assert sigma_limit(m_d, nu, 5, z=0.0) == 1.0
    note = unexplained_note(1.17, limit)
    assert note.startswith("sigma 1.17 is above 1.09, the most the recording's noise")
    assert "does not explain the data to within their noise" in note
    assert "standard errors (the noise's alone) are optimistic" in note


def test_summary_says_the_model_misses_the_noise(data_file, stub_fit, capsys):
    free = ("mu", "beta", "zeta_l", "me", "alpha")
    result = _result(free, sigma=1.17)
    note = unexplained_note(1.17, 1.087)
    stub_fit["result"] = dataclasses.replace(
        result,
        model_explains_noise=False,
        sigma_limit=1.087,
        warnings=(note,),
    )
    assert cli.main(["identify", "--data", data_file]) == 0
    out, err = capsys.readouterr()
    assert out.splitlines()[-1] == "warning: " + note
    assert err == ""
    assert cli.main(["identify", "--data", data_file, "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["model_explains_noise"] is False and obj["sigma_limit"] == 1.087
    assert obj["warnings"] == [note]
    stub_fit["result"] = dataclasses.replace(result, model_explains_noise=True)
    assert cli.main(["identify", "--data", data_file]) == 0
    assert not capsys.readouterr().out.splitlines()[-1].startswith("warning")


def test_explain_the_rig_misfit():
    free = ("mu", "beta", "alpha")
    assert explain(free, 68.2, True, "converged") == MISFIT_NOTE
    assert explain(free, 68.2, True, "max_iter", cli=True) == MISFIT_CLI
    near = explain(free, 1.1, True, "max_iter", cli=True)
    assert near == (
        "the residuals are 1.1 times the recording's noise estimate (sigma; it is "
        "about 1 when the model explains the data to within their noise): more "
        "iterations (--max-iter) may finish it"
    )
    all_free = ("mu", "beta", "zeta_l", "me", "delta", "alpha")
    assert explain(all_free, 9.0, True, "converged", cli=True).endswith(
        "off the rig's; every usual unknown is free: check the model and contact "
        "law (--model, --contact)"
    )
    assert explain(("mu", "beta"), 0.05, False, "failed", cli=True) == (
        "the residuals' RMS is 0.05 of each measurement's RMS (sigma, "
        "dimensionless; compare it with the measurements' relative noise); if it "
        "is well above that, try --free mu,beta,zeta_l,me"
    )


def test_stderr_and_estimates_share_one_labelled_form():
    res = _result(sigma=1.1)
    assert list(res.stderr) == list(res.estimates) == list(res.free)
    out = res.to_dict()
    assert out["stderr"] == res.stderr and out["estimates"] == res.estimates
    assert out["suggested_free"] == [] and _result().to_dict()["suggested_free"] == [
        "mu",
        "beta",
        "zeta_l",
        "me",
    ]


def test_free_one_for_l_suggests_zeta_l(capsys):
    valid = "E, G, L, R0, d, a, h, me, alpha, beta, delta, rho, mu, zeta_t, zeta_l, rts"
    with pytest.raises(ValueError) as info:
        validate_free("mu,zeta_1")
    assert str(info.value) == (
        f"unknown parameter 'zeta_1'; did you mean 'zeta_l'? (valid: {valid})"
    )
    with pytest.raises(ValueError, match=r"did you mean 'R0'\?"):
        validate_free("RO")
    with pytest.raises(ValueError, match=r"did you mean 'zeta_t'\?"):
        validate_free("zeta_x")  # not a look-alike: difflib's closest
    assert cli.main(["identify", "--synthetic", "--free", "zeta_1"]) == 2
    err = capsys.readouterr().err
    assert err == (
        "rubjax: error: --free: unknown parameter 'zeta_1'; did you mean "
        f"'zeta_l'? (valid: {valid})\n"
    )


# ---------------------------------------------------------------------------
# rubjax identify


def test_identify_unconverged_names_the_residual_and_the_free(
    data_file, stub_fit, capsys
):
    stub_fit["result"] = _result()
    assert cli.main(["identify", "--data", data_file, "--quiet"]) == 1
    out, err = capsys.readouterr()
    assert err == (
        "rubjax: identify: not converged (the iteration met its tolerances): "
        + MISFIT_CLI
        + "\n"
    )
    assert out.splitlines() == [
        "mu    = 0.317081     +- 0.013    (dimensionless)",
        "beta  = 0.0467961    +- 0.00088  (dimensionless)",
        "alpha = -80.8641     +- 1.3      deg (from the keyphasor mark)",
        "converged: relative loss change below ftol; but "
        + MISFIT_CLI
        + " (13 iterations, 12.9 s)",
        "residuals: sigma 68.2 (RMS of the residuals / the recording's noise "
        "estimate), loss 8.8141e+05 (half their sum of squares, dimensionless)",
        "dwells: 71.3, 83.9, 96.2, 108.7, 121.1, 133.6 Hz; periods 1, 1, 1, 1, 1, "
        "1 revolutions",
    ]
    assert stub_fit["identify_kwargs"]["verbose"] is False  # --quiet


def test_identify_max_iter_json(data_file, stub_fit, capsys):
    stub_fit["result"] = _result(how="max_iter")
    assert cli.main(["identify", "--data", data_file, "--json"]) == 1
    out, err = capsys.readouterr()
    obj = json.loads(out)  # stdout stays one JSON object
    assert obj["suggested_free"] == ["mu", "beta", "zeta_l", "me"]
    assert not obj["converged"] and obj["stderr"] == {
        "mu": 0.013,
        "beta": 0.00088,
        "alpha": 1.3,
    }
    assert err == "rubjax: identify: not converged (reached max_iter=40): " + (
        MISFIT_CLI + "\n"
    )


def test_identify_converged_shows_units(data_file, stub_fit, capsys):
    stub_fit["result"] = _result(("mu", "beta", "zeta_l", "me", "alpha"), sigma=1.23)
    assert cli.main(["identify", "--data", data_file]) == 0
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert lines[3] == "me     = 3.5e-05      +- 1e-08    kg m"
    assert lines[5] == (
        "converged: relative loss change below ftol (13 iterations, 12.9 s)"
    )
    assert err == ""


# ---------------------------------------------------------------------------
# rubjax design


def test_design_refuses_an_unconverged_fit(data_file, stub_fit, capsys):
    stub_fit["result"] = _result()
    argv = ["design", "--data", data_file, "--candidates", "60:160:6", "--dwells", "2"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err == (
        "rubjax: error: the fit to --data rig.npz did not converge (residuals "
        "68.2 times the recording's noise estimate; try --free "
        "mu,beta,zeta_l,me), so its covariance is not a basis for a design: fix "
        "the fit (rubjax identify --data with the same options says more), or "
        "pass --allow-unconverged\n"
    )
    stub_fit["result"] = _result(how="max_iter", sigma=1.1)
    assert cli.main(argv) == 2
    assert "did not converge (reached max_iter=40)" in capsys.readouterr().err


def test_design_goes_on_when_told(data_file, stub_fit, monkeypatch, capsys):
    prior = _result()
    stub_fit["result"] = prior
    seen = {}

    def fake_design(hz, n_dwells, params, free, *, prior, **kwargs):
        seen["prior"] = prior
        return Design(
            speeds_hz=np.array([71.3, 133.6]),
            free=prior.free,
            stderr={"mu": 0.002, "beta": 9e-5, "alpha": 0.2},
            stderr_prior=dict(prior.stderr),
            log_det=1.0,
            candidates_hz=np.asarray(hz),
            periods=np.ones(hz.size, int),
            excluded=("160 Hz: shooting failed",),
            params=prior.params,
            noise_m=2.5e-7,
            revolutions=24,
            information=np.zeros((hz.size, 3, 3)),
            prior_information=np.zeros((3, 3)),
            scale=np.ones(3),
            protocol={},
            seconds=1.0,
        )

    monkeypatch.setattr(rubjax._identify, "design", fake_design)
    argv = ["design", "--data", data_file, "--candidates", "60:160:6", "--dwells", "2"]
    assert cli.main([*argv, "--allow-unconverged", "--quiet"]) == 0
    out, err = capsys.readouterr()
    assert seen["prior"] is prior and err == ""
    assert out.splitlines() == [
        "measure next: 71.3, 133.6 Hz",
        "  mu    predicted stderr 0.002 (now 0.013), dimensionless",
        "  beta  predicted stderr 9e-05 (now 0.00088), dimensionless",
        "  alpha predicted stderr 0.2 deg (now 1.3 deg)",
        "  assuming 2.5e-07 m probe noise per resampled point, 24 revolutions per "
        "dwell",
        "  left out 160 Hz: shooting failed",
    ]


def test_design_from_an_unconverged_prior_warns():
    # In Python the design goes on, with a warning (the CLI shows it as one
    # 'rubjax: warning:' line); the check comes before anything is computed.
    from rubjax._identify.design import _setup

    with pytest.warns(UserWarning) as caught:
        setup = _setup(_result(), None, None, True, None, None, {})
    assert str(caught[0].message) == (
        "designing from a fit that did not converge (sigma 68.2): its covariance "
        "need not be the data's, so the predicted standard errors may mislead"
    )
    assert setup.free == ("mu", "beta", "alpha")


def test_design_summary_without_a_fit_has_units():
    import dataclasses

    from rubjax.cli.design import _summary

    plan = Design(
        speeds_hz=np.array([95.0, 100.0, 105.0]),
        free=("me", "zeta_l"),
        stderr={"me": 6e-9, "zeta_l": 4.7e-6},
        stderr_prior=None,
        log_det=1.0,
        candidates_hz=np.array([95.0, 100.0, 105.0]),
        periods=np.ones(3, int),
        excluded=(),
        params=rj.Params(),
        noise_m=1e-7,
        revolutions=30,
        information=np.zeros((3, 2, 2)),
        prior_information=np.zeros((2, 2)),
        scale=np.ones(2),
        protocol={},
        seconds=1.0,
    )
    assert _summary(plan).splitlines() == [
        "measure next: 95, 100, 105 Hz",
        "  me     predicted stderr 6e-09 kg m",
        "  zeta_l predicted stderr 4.7e-06, dimensionless",
        "  assuming 1e-07 m probe noise per resampled point, 30 revolutions per dwell",
    ]
    prior = dataclasses.replace(plan, stderr_prior={"me": 1e-8, "zeta_l": 1.3e-5})
    assert _summary(prior).splitlines()[1] == (
        "  me     predicted stderr 6e-09 kg m (now 1e-08 kg m)"
    )


# ---------------------------------------------------------------------------
# progress


def test_waiting_line_shows_the_time_while_a_call_runs():
    import io
    import time

    from rubjax._identify.waiting import waiting

    buf = io.StringIO()
    t0 = time.perf_counter()
    with waiting("design: warm-up ...", True, t0, every=0.05, stream=buf):
        time.sleep(0.3)
    text = buf.getvalue()
    shown = text.split("\r")[1:]
    # rewritten in place at least twice, each time the message and the seconds
    assert len(shown) >= 3 and text.endswith("s\n") and text.count("\n") == 1
    assert all(
        line.startswith("design: warm-up ... ") and line.rstrip("\n").endswith("s")
        for line in shown
    )
    quiet = io.StringIO()
    with waiting("design: warm-up ...", False, t0, every=0.05, stream=quiet):
        time.sleep(0.1)
    assert quiet.getvalue() == ""


def test_profiles_show_the_sweeps_progress_line(monkeypatch, capsys):
    import types

    from rubjax._identify import profiles as profiles_module

    def fake_profile(problem, fit, uncertainty, j, n, settings, log, tick):
        for _ in range(n):
            tick()
        log(f"profile {problem.free[j]}: done")
        return j

    monkeypatch.setattr(profiles_module, "_one_profile", fake_profile)
    problem = types.SimpleNamespace(free=("mu", "beta"))
    logged = []
    out = profiles_module.profiles(
        problem, None, None, 3, None, logged.append, progress=True
    )
    assert out == {"mu": 0, "beta": 1}
    err = capsys.readouterr().err
    # the last state of the line, and the profiles' own lines after it
    assert err.split("\r")[-1].startswith("identify: profiles: 6/6 fits, ")
    assert err.endswith("ETA    0.0 s\n")
    assert logged == ["profile mu: done", "profile beta: done"]
    profiles_module.profiles(problem, None, None, 3, None, logged.append)
    assert capsys.readouterr().err == ""
