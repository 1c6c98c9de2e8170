"""`redesign` and `rubjax redesign`: the least relative change that moves a
bifurcation to a target, verified by a fresh continuation.

The torsional period-2 doubling of Table 1 (s = 2.59098,
`tests/sensitivity_cases.py`) is moved to s = 2.600 by changing beta and
zeta_l. The issue's bar: the verified location (a continuation at the new
parameters, its own locator) within 1e-3 of the target. The change is the
minimum-norm one to first order: at the solution the relative change lies
along the row of sensitivities (any component across it would move the
bifurcation by nothing and only lengthen the change).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from rubjax.cli import main
from tests import sensitivity_cases as cases

pytestmark = [pytest.mark.xdist_group(cases.GROUP), pytest.mark.slow]

TARGET = 2.600


@pytest.fixture(scope="module")
def result():
    from rubjax._attractors.redesign import redesign

    return redesign(cases.doubling(), target=TARGET, vary=("beta", "zeta_l"))


def test_verified_location_within_1e3_of_target(result):
    assert result.converged and abs(result.predicted - TARGET) < 1e-4
    assert result.verified is not None and result.verified_ok
    assert abs(result.verified - TARGET) < 1e-3, result.to_dict()
    # the verifying continuation is a fresh one at the new parameters
    assert float(result.check.meta["params"]["beta"]) == result.new["beta"]
    assert result.old == {"beta": 0.04, "zeta_l": 0.01}


def test_change_is_minimum_norm(result):
    """x along theta0 * d s / d theta at the solution, to first order."""
    from rubjax._attractors.sensitivity import sensitivity_at

    at = sensitivity_at(cases.doubling(), result.params)
    row = np.array([result.old[n] * at.sensitivity[n] for n in result.vary])
    x = np.array([result.relative[n] for n in result.vary])
    cos = abs(row @ x) / (np.linalg.norm(row) * np.linalg.norm(x))
    assert cos > 0.99, (row, x)
    for n in result.vary:
        assert result.new[n] == pytest.approx(result.old[n] * (1 + result.relative[n]))


def test_command_json(tmp_path, capsys):
    """The command changes all four parameters of `cases.NAMES` (the
    sensitivities' compiled program is the other tests')."""
    path = tmp_path / "branches.npz"
    cases.branch_at().save(path)
    argv = ["redesign", "--branches", str(path), "--type", "period-doubling",
            "--near", "2.591", "--target", str(TARGET), "--vary", cases.NAMES,
            "--json", "--quiet"]  # fmt: skip
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["verified_ok"] and abs(out["verified"] - TARGET) < 1e-3
    names = set(cases.NAMES.split(","))
    assert set(out["old"]) == set(out["new"]) == set(out["relative"]) == names
    assert out["params"]["beta"] == out["new"]["beta"]
    saved = json.loads((tmp_path / "redesign.json").read_text())
    assert saved["new"] == out["new"]
