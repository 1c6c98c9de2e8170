"""Regime probability along speed (`rubjax._chaos.risk`, `rubjax risk`).

Every run here is the torsional model from rest, 300 revolutions with the
last 40 classified up to period 8 (one static configuration, so that the
compiled programs are shared), near the period-2 orbit's period doubling at
s = 2.59098 (Table 1; docs/attractors.md).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rubjax
from rubjax._chaos import risk as rk
from rubjax._chaos.classify import classify
from rubjax._identify.fit_file import FitSummary
from rubjax._params import Params
from rubjax._results import save_result
from rubjax._vector_field import make_model, point_coefficients

ROOT = Path(__file__).resolve().parents[1]
RUN = dict(model="torsional", n_rev=300, n_keep=40)
CLASSIFY = dict(max_period=8)
#: across the doubling: period 2, period 2 (just below it), period 4, period 4
SPEEDS = np.array([2.580, 2.589, 2.591, 2.595])


def _fit(sd_beta=0.0, sd_me=0.0, beta=0.04):
    p = Params(beta=beta)
    me = float(p.me)
    cov = np.diag([sd_beta**2, sd_me**2])
    return FitSummary(p, ("beta", "me"), [beta, me], cov, model="torsional")


@pytest.fixture(scope="module")
def certain():
    """A fit with no uncertainty: three equal draws at the four speeds."""
    return rk.regime_probability(
        _fit(), SPEEDS, samples=3, progress=False, **RUN, **CLASSIFY
    )


def test_a_certain_fit_gives_the_plain_sweep_bit_for_bit(certain):
    res = certain
    r = rubjax.sweep(over={"s": SPEEDS}, progress=False, **RUN)
    n_state = r.samples.shape[-1]
    plain = classify(r.samples.reshape(-1, RUN["n_keep"], n_state), status=r.status,
                     **CLASSIFY)  # fmt: skip
    want = rk._regime_codes(plain.labels, plain.periods, CLASSIFY["max_period"])
    assert [res.regimes[j] for j in want] == [
        "period-2", "period-2", "period-4", "period-4",
    ]  # fmt: skip
    for row in res.regime:
        np.testing.assert_array_equal(row, want)
    p = res.probability
    assert set(np.unique(p)) <= {0.0, 1.0}
    np.testing.assert_array_equal(res.of("period-2"), [1, 1, 0, 0])
    # the contact probe from the plain sweep's own final states and samples:
    # equal bits, so the lanes of the batched run ran the sweep's arithmetic
    mdl = make_model("torsional")
    gap = rk.contact_gaps(
        mdl,
        point_coefficients(mdl, Params(), SPEEDS),
        r.final,
        r.samples,
        r.n_steps,
        CLASSIFY["max_period"],
    )
    for row in res.gap:
        np.testing.assert_array_equal(row, gap)
    assert res.contact.all() and np.all(gap > 0)  # these orbits rub
    # a probability of 1 from 3 draws is not a certainty
    lo, hi = res.interval[0, res.regimes.index("period-2")]
    assert hi == 1.0 and 0.3 < lo < 0.5


def test_wilson_interval():
    lo, hi = rk.wilson_interval(np.array([0, 5, 10]), 10)
    assert lo[0] == 0 and math.isclose(hi[0], 1.96**2 / (10 + 1.96**2), rel_tol=1e-3)
    assert math.isclose(lo[1] + hi[1], 1.0) and lo[1] < 0.5 < hi[1]
    assert hi[2] == 1.0 and math.isclose(lo[2], 1 - hi[0])


def test_a_grid_in_hz_is_converted_per_draw():
    fit = _fit(sd_beta=0.0005)
    params, _ = fit.samples(2, seed=3)
    hz = np.asarray(Params().drive_speed(SPEEDS[:2])) / (2 * np.pi)
    _, unit, s = rk._speeds(params, None, hz, 2)
    assert unit == "Hz"
    for m in range(2):
        one = Params(beta=float(np.asarray(params.beta)[m]))
        np.testing.assert_allclose(s[m], one.speed_ratio(hz), rtol=1e-15)
    assert not np.allclose(s[0], s[1])  # a different beta, a different s
    with pytest.raises(ValueError, match="not both"):
        rk._speeds(params, SPEEDS, hz, 2)


def test_result_file_round_trip(certain, tmp_path):
    path = certain.save(tmp_path)
    assert path.name == "risk.npz"
    back = rk.RiskResult.load(path)
    for k in (*rk.RiskResult._ARRAYS, "probability", "interval"):
        np.testing.assert_array_equal(getattr(back, k), getattr(certain, k))
    assert back.regimes == certain.regimes and back.free == ("beta", "me")
    proto = back.meta["protocol"]
    assert (proto["samples"], proto["n_rev"], proto["n_keep"]) == (3, 300, 40)
    assert back.meta["fit"]["covariance"] == [[0.0, 0.0], [0.0, 0.0]]
    assert back.meta["params"]["beta"] == 0.04
    meta = {**certain.file_meta(), "kind": "basins"}
    other = save_result(tmp_path / "b.npz", meta, certain.file_arrays())
    with pytest.raises(ValueError, match="not a rubjax risk file"):
        rk.RiskResult.load(other)


def _fit_json(path, sd_beta=0.0005):
    fit = _fit(sd_beta=sd_beta)
    data = {
        "free": list(fit.free),
        "estimates": dict(zip(fit.free, fit.values.tolist(), strict=True)),
        "covariance": fit.covariance.tolist(),
        "params": fit.params.to_dict(),
        "protocol": {"model": "torsional", "contact": "switched"},
    }
    path.write_text(json.dumps(data))
    return path


def test_cli_writes_the_file_and_the_plot(cli_text, tmp_path):
    fit = ROOT / "docs" / "figures" / "risk_s2p59" / "fit.json"
    # the documented line as tests/test_documented_commands.py shrinks it
    argv = ["risk", "--fit", str(fit), "--s", "2.584:2.6", "--num", "3",
            "--samples", "2", "--n-rev", "300", "--n-keep", "40",
            "--max-period", "8", "--out", str(tmp_path / "out")]  # fmt: skip
    code, out, err = cli_text([*argv, "--json"])
    assert code == 0, err
    data = json.loads(out)
    assert data["grid"] == [2.584, 2.592, 2.6] and data["samples"] == 2
    assert data["regimes"]["period-2"]["probability"][0] == 1.0
    assert "torsional risk" in err  # the progress lines
    res = rk.RiskResult.load(tmp_path / "out" / "risk.npz")
    assert res.regime.shape == (2, 3)
    assert (tmp_path / "out" / "risk.png").stat().st_size > 10_000
    code, out, err = cli_text([*argv, "--quiet"])
    assert code == 0 and err == ""
    assert out.startswith("torsional risk: 2 draws x 3 speeds")
    assert "s = 2.584: period-2 1.00 [0.34, 1.00]; contact 1.00" in out


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--fit", "missing.json"], "--fit: no such file: missing.json"),
        (["--fit", "bad.json"], "--fit: bad.json is not JSON"),
        (["--fit", "other.json"], "is not the JSON of a fit: it has no free"),
        (["--s", "2.6:2.5"], "argument --s: expects START:STOP with 0 < START"),
        (["--s", "fast"], "argument --s: expects START:STOP"),
        (["--samples", "0"], "--samples must be at least 1, got 0"),
        (["--num", "0"], "--num must be at least 1, got 0"),
        (["--s", "2.5:2.5", "--num", "3"], "--num 3 needs START < STOP"),
        (["--hz", "80:90"], "one of the two"),
        (["--n-keep", "16"], "--n-keep must exceed 2 x --max-period = 24"),
    ],
)
def test_cli_errors_name_the_option(cli_text, tmp_path, monkeypatch, extra, match):
    _fit_json(tmp_path / "fit.json")
    (tmp_path / "bad.json").write_text("{not json")
    (tmp_path / "other.json").write_text('{"a": 1}')

    def boom(*args, **kwargs):
        raise AssertionError("computing started")

    monkeypatch.setattr(rk, "regime_probability", boom)
    base = {"--fit": "fit.json", "--s": "2.5:2.6", "--num": "2"}
    for flag, value in zip(extra[::2], extra[1::2], strict=True):
        base[flag] = value
    argv = ["risk", *[x for kv in base.items() for x in kv], "--out", "o"]
    code, out, err = cli_text(argv)
    assert code == 2, (out, err)
    assert err.strip().startswith("rubjax: error: ") and match in err, err


@pytest.mark.slow
def test_lyapunov_exponents_tell_chaos_from_other_motion(tmp_path):
    """The documented line with --lyapunov, as tests/test_documented_commands
    shrinks it (one compiled tangent program for both): the exponents are
    negative on the periodic orbits and positive on the chaotic one."""
    fit = ROOT / "docs" / "figures" / "risk_s2p59" / "fit.json"
    res = rk.regime_probability(
        fit, np.linspace(2.584, 2.6, 3), samples=2, lyapunov=True, progress=False,
        **RUN, **CLASSIFY,
    )  # fmt: skip
    assert res.lyapunov.shape == (2, 3)
    for regime, want in (("period-2", [1, 0, 0]), ("period-4", [0, 1, 0])):
        np.testing.assert_array_equal(res.of(regime), want)
    np.testing.assert_array_equal(res.of("chaotic"), [0, 0, 1])
    assert np.all(res.lyapunov[:, :2] < 0) and np.all(res.lyapunov[:, 2] > 1.0)
    back = rk.RiskResult.load(res.save(tmp_path))
    np.testing.assert_array_equal(back.lyapunov, res.lyapunov)
    assert back.meta["protocol"]["lyapunov"] is True


def _onset(beta: float, lo: float, hi: float) -> float:
    """The speed ratio past which a run from rest is no longer period 2.

    A sweep of 8 speeds in [lo, hi] brackets it (period 2 below, not above);
    within that bracket, 8 more speeds place it at the fraction of them that
    are period 2 (the boundary is a band there, ~1e-4 wide, where the slowly
    decaying transient next to a multiplier of -1 decides it, and points on
    either side interleave)."""
    for last in (False, True):
        s = np.linspace(lo, hi, 10)[1:-1]
        r = rubjax.sweep(over={"s": s}, params=Params(beta=beta), progress=False,
                         **RUN)  # fmt: skip
        n_state = r.samples.shape[-1]
        c = classify(r.samples.reshape(-1, RUN["n_keep"], n_state), status=r.status,
                     **CLASSIFY)  # fmt: skip
        two = (c.labels == 0) & (c.periods == 2)
        if last:
            return lo + (hi - lo) * (np.sum(two) + 0.5) / (s.size + 1)
        i = int(np.argmin(two))
        assert 0 < i and two[:i].all() and not two[i:].any(), (beta, s, c.names)
        lo, hi = s[i - 1], s[i]


@pytest.mark.slow
def test_probability_across_the_doubling_follows_the_delta_method():
    """P(period 2 at s) = P(s < s_bif(beta)) ~ Phi((s_bif - s) / sigma), with
    sigma = |ds_bif / dbeta| sd(beta), the slope a central difference of the
    onset located by sweeps (the onset from rest at this protocol, which the
    probabilities count, not the continuation's 2.59098)."""
    h, sd = 0.001, 0.0005
    s0 = _onset(0.04, 2.580, 2.600)
    slope = (_onset(0.04 + h, 2.580, 2.605) - _onset(0.04 - h, 2.575, 2.600)) / (2 * h)
    # docs/attractors.md: the doubling moves 3.7 in s per unit of beta on
    # average over beta = 0.02-0.07; this is the local slope at 0.04
    assert 3.0 < slope < 6.0
    sigma = slope * sd
    s = s0 + sigma * np.array([-1.0, 0.0, 1.0])
    M = 48
    res = rk.regime_probability(
        _fit(sd_beta=sd), s, samples=M, seed=1, progress=False, **RUN, **CLASSIFY
    )
    p = res.of("period-2")
    phi = np.array([0.5 * math.erfc((x - s0) / (sigma * math.sqrt(2))) for x in s])
    # the same through the draws themselves: period 2 where s lies below the
    # onset moved by the draw's beta (no Monte-Carlo noise of the draws)
    onsets = s0 + slope * (res.draws[:, 0] - 0.04)
    drawn = np.mean(s[None, :] < onsets[:, None], axis=0)
    print(f"onset {s0:.5f}, slope {slope:.3f}, sigma {sigma:.5f}")
    print("P(period-2)", p, "delta method", phi, "by the draws", drawn)
    assert 0.2 < p[1] < 0.8
    assert p[0] >= p[1] >= p[2]
    # 3 binomial standard errors of M draws, and 0.05 for the linearisation
    # and the onset's location
    assert np.all(np.abs(p - phi) <= 3 * np.sqrt(phi * (1 - phi) / M) + 0.05)
    # measured: 0.77, 0.35, 0.02 against 0.81, 0.46, 0.04 by the draws (the
    # delta method's 0.84, 0.50, 0.16): the draws' beta fell low, and up to 5
    # of the 48 sit in the onset's band, where from rest either is seen
    assert np.all(np.abs(p - drawn) <= 0.15)


def test_a_bad_fit_file_is_answered_before_jax(tmp_path):
    code = (
        "import sys, rubjax.cli\n"
        "try:\n"
        "    rubjax.cli.main(['risk', '--fit', 'missing.json', '--s', '1:2',"
        " '--num', '2', '--out', 'o'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "print([m for m in ('jax', 'equinox', 'matplotlib') if m in sys.modules])\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)}, check=True,
    )  # fmt: skip
    assert out.stdout.strip() == "[]", out
    assert "--fit: no such file: missing.json" in out.stderr
