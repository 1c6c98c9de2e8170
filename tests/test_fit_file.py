"""`FitSummary`: a fit's Gaussian read back from `identify`'s JSON, sampled,
and carried by the delta method."""

import json

import numpy as np
import pytest

from rubjax._identify.fit_file import FitSummary
from rubjax._params import Params


def _summary():
    cov = np.array([[4e-6, 1e-8], [1e-8, 1e-8]])
    return FitSummary(Params(mu=0.3, beta=0.05), ("mu", "beta"), [0.3, 0.05], cov)


def test_json_round_trip(tmp_path):
    fit = _summary()
    data = {
        "free": list(fit.free),
        "estimates": dict(zip(fit.free, fit.values.tolist(), strict=True)),
        "covariance": fit.covariance.tolist(),
        "params": fit.params.to_dict(),
        "sigma": 1.01,
        "converged": True,
        "protocol": {"model": "torsional", "contact": "switched"},
    }
    path = tmp_path / "fit.json"
    path.write_text(json.dumps(data))
    back = FitSummary.of(path)
    assert back.free == fit.free
    np.testing.assert_array_equal(back.values, fit.values)
    np.testing.assert_array_equal(back.covariance, fit.covariance)
    assert back.model == "torsional" and back.contact == "switched"
    assert float(back.params.mu) == 0.3


def test_samples_follow_the_covariance():
    fit = _summary()
    params, redrawn = fit.samples(20_000, seed=1)
    draws = np.stack([np.asarray(params.mu), np.asarray(params.beta)], axis=1)
    # 20 000 draws: each sample variance has a relative standard error of
    # sqrt(2 / n) = 1 %, the sample correlation one of 1 / sqrt(n) = 0.7 %;
    # both are asserted to 4 of those, the mean to 4 standard errors
    sample = np.cov(draws.T)
    np.testing.assert_allclose(np.diag(sample), np.diag(fit.covariance), rtol=0.04)
    corr = sample[0, 1] / np.sqrt(sample[0, 0] * sample[1, 1])
    true = fit.covariance[0, 1] / np.sqrt(fit.covariance[0, 0] * fit.covariance[1, 1])
    assert abs(corr - true) < 4 / np.sqrt(20_000)
    se = np.sqrt(np.diag(fit.covariance) / 20_000)
    assert np.all(np.abs(draws.mean(0) - fit.values) < 4 * se)
    assert redrawn == 0


def test_draws_outside_a_range_are_redrawn():
    # beta's standard error as large as beta: about 16 % of the draws are <= 0
    fit = FitSummary(Params(), ("beta",), [0.04], [[0.04**2]])
    params, redrawn = fit.samples(1000, seed=2)
    assert np.all(np.asarray(params.beta) > 0)
    assert 100 < redrawn < 250


def test_delta_method():
    fit = _summary()
    g = {"mu": 2.0, "beta": -3.0}
    v = np.array([2.0, -3.0])
    assert fit.delta_stderr(g) == pytest.approx(np.sqrt(v @ fit.covariance @ v))
    assert fit.delta_stderr({}) == 0.0


def test_bad_sources_are_named(tmp_path):
    bad = tmp_path / "fit.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="is not JSON"):
        FitSummary.load(bad)
    bad.write_text(json.dumps({"free": ["mu"]}))
    with pytest.raises(ValueError, match="no estimates, covariance, params"):
        FitSummary.load(bad)
    with pytest.raises(ValueError, match="undetermined"):
        FitSummary(Params(), ("mu",), [0.3], [[np.inf]])
