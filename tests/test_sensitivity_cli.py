"""`rubjax sensitivity`: a bifurcation's sensitivities, their tornado chart,
and a fit's uncertainty carried to the bifurcation.

The bad inputs are answered from the branches file alone, before anything
is computed (the library call is replaced by one that fails the test). The
command runs on the torsional period-2 branch of Table 1 through its period
doubling near s = 2.591 (`tests/sensitivity_cases.py`, shared with
tests/test_redesign.py), and the fit's uncertainty is checked as the issue
asks: the delta method's standard error against the spread of the
bifurcation located in draws of the fit's Gaussian, within 20 %, on a fit
of a synthetic recording.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from rubjax._attractors.branch_result import BranchResult
from rubjax._io import FORMAT_VERSION
from rubjax.cli import main
from tests import sensitivity_cases as cases

pytestmark = pytest.mark.xdist_group(cases.GROUP)


def _fake_branches(path, types=("period-doubling", "grazing"), at=(2.591, 2.598)):
    """A branches file with the given bifurcations (nothing computed)."""
    n, m, ns = 3, len(types), 6
    BranchResult(
        param="s",
        values=np.array([2.585, 2.59, 2.595]),
        state=np.zeros((n, ns)),
        points=np.zeros((n, 2, ns)),
        multipliers=np.zeros((n, ns), complex),
        stability=np.ones(n, int),
        branch=np.zeros(n, int),
        period=np.full(n, 2),
        bif_param=np.array(at, float),
        bif_type=np.array(types),
        bif_branch=np.zeros(m, int),
        bif_state=np.zeros((m, ns)),
        bif_multiplier=np.full(m, -1.0 + 0j),
        state_names=("x", "y", "vx", "vy", "phi", "dphi"),
        meta={
            "format": "rubjax",
            "format_version": FORMAT_VERSION,
            "protocol": {"steps_per_rev": 56},
        },
    ).save(path)
    return str(path)


@pytest.fixture
def no_compute(monkeypatch):
    """Fail the test if the command gets as far as computing."""
    from rubjax._attractors import sensitivity

    def refuse(*a, **k):
        raise AssertionError("the command computed before refusing its input")

    monkeypatch.setattr(sensitivity, "bifurcation_sensitivity", refuse)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--type", "fold", "--near", "2.591"], "has no located fold; it has: "
         "period-doubling at s = 2.591; grazing at s = 2.598"),
        (["--type", "period-doubling", "--near", "2.7"], "the nearest "
         "period-doubling is at s = 2.591"),
        (["--type", "grazing", "--near", "2.598", "--vary", "beta,nu"],
         "'nu' is not one of"),
        (["--type", "grazing", "--near", "2.598", "--vary", "s"],
         "s is the branch's own parameter"),
        (["--type", "grazing", "--near", "2.598", "--fit", "nofit.json"],
         "--fit: no such file"),
        (["--type", "grazing", "--near", "2.598", "--samples", "10"],
         "--samples needs --fit"),
    ],
)  # fmt: skip
def test_bad_input_is_refused_before_computing(
    tmp_path, capsys, no_compute, monkeypatch, extra, message
):
    monkeypatch.chdir(tmp_path)
    path = _fake_branches(tmp_path / "branches.npz")
    assert main(["sensitivity", "--branches", path, *extra]) == 2
    err = capsys.readouterr().err
    assert message in err, err


def test_missing_or_foreign_branches_file(tmp_path, capsys, no_compute):
    argv = ["--type", "period-doubling", "--near", "2.591"]
    assert main(["sensitivity", "--branches", str(tmp_path / "no.npz"), *argv]) == 2
    assert "--branches" in capsys.readouterr().err
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(2))
    assert main(["redesign", "--branches", str(other), *argv, "--target", "2.6",
                 "--vary", "beta"]) == 2  # fmt: skip
    assert "--branches" in capsys.readouterr().err


@pytest.fixture(scope="module")
def branches_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("sens") / "branches.npz"
    cases.branch_at().save(path)
    return path


@pytest.mark.slow
def test_json_keys_table_and_tornado_plot(branches_file, capsys):
    """One JSON object with the issue's keys (SI sensitivities, relative ones,
    the step check); the table states units; the tornado chart and the JSON
    file are written beside the branches file."""
    argv = ["sensitivity", "--branches", str(branches_file), "--type",
            "period-doubling", "--near", "2.591", "--vary", cases.NAMES]  # fmt: skip
    assert main([*argv, "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("type", "param", "value", "sensitivity", "relative", "step_change"):
        assert key in out
    assert out["type"] == "period-doubling" and out["param"] == "s"
    assert abs(out["value"] - 2.5909778) < 1e-6
    assert set(out["sensitivity"]) == {"beta", "me", "zeta_l", "mu"}
    assert out["step_change"] is not None and out["step_change"] < 1e-2
    sens = cases.doubling()
    for name, v in out["sensitivity"].items():  # the API's numbers, to the bit
        assert v == sens.sensitivity[name]
    assert (branches_file.parent / "sensitivity.png").stat().st_size > 0
    saved = json.loads((branches_file.parent / "sensitivity.json").read_text())
    assert saved["sensitivity"] == out["sensitivity"]
    assert main([*argv, "--quiet", "--no-step-check"]) == 0
    table = capsys.readouterr().out
    assert "1/(kg m)" in table and "relative" in table and "zeta_l" in table


@pytest.mark.slow
def test_delta_method_agrees_with_sampling(branches_file, tmp_path, capsys):
    """The issue's bar: on a fit of a synthetic recording, the delta method's
    standard error of the doubling's location and the spread of the doubling
    located in 100 draws of the fit's Gaussian agree within 20 % (100 draws
    estimate a standard deviation to 7 %); every draw is accounted for."""
    fit = cases.FIT_FILE  # `cases.synthetic_fit()`, stored
    argv = ["sensitivity", "--branches", str(branches_file), "--type",
            "period-doubling", "--near", "2.591", "--vary", cases.NAMES,
            "--no-step-check", "--fit", str(fit), "--samples", "100", "--json",
            "--quiet", "--out", str(tmp_path / "s.png")]  # fmt: skip
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    interval = out["interval"]
    assert interval["samples"] == 100
    assert interval["located"] + interval["failed"] == 100
    assert interval["located"] >= 95
    assert out["stderr"] > 0
    assert abs(interval["stderr"] / out["stderr"] - 1) < 0.2, (interval, out)
    assert interval["low"] < out["value_at_fit"] < interval["high"]
