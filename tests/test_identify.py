"""Shooting, gradients and identification (`rubjax._attractors.shooting`, `_identify`).

Kept quick: two period-1 speeds, the lateral model, compiled functions shared
through module-scoped fixtures.
"""

import itertools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rubjax as rj
from rubjax import cli
from rubjax._attractors.shooting import detect_period, periodic_orbit
from rubjax._identify import (
    Measurements,
    identify,
    load_measurements,
    make_loss,
    save_measurements,
    synthesize,
)

TRUE = rj.Params(mu=0.5, beta=0.04)
CONTACT = rj.Smooth(width=5e-8)


def _hz(s_values):
    return [float(TRUE.drive_speed(s)) / (2 * np.pi) for s in s_values]


@pytest.fixture(scope="module")
def data2():
    # Two period-1 speeds with contact over ~15-20 % of the revolution.
    return synthesize(
        TRUE, _hz((0.9, 1.2)), noise=0.01, seed=1, contact=CONTACT, model="lateral"
    )


@pytest.mark.slow
def test_shooting_matches_long_simulation():
    # The Newton fixed point is the state a 500-revolution run settles to.
    po = periodic_orbit(TRUE, 1.4, contact=CONTACT, model="lateral")
    sim = rj.simulate(TRUE, 1.4, model="lateral", contact=CONTACT, n_rev=500, n_keep=1)
    assert po.period == 1 and bool(po.converged)
    scale = np.max(np.abs(np.asarray(sim.state[0, :2])))
    # Transient left after 500 revs: 0.87^500 ~ 1e-30; RK4 arithmetic is identical,
    # so the difference is round-off plus the Newton tolerance (1e-16 m).
    np.testing.assert_allclose(
        po.samples[0, :2], sim.state[0, :2], rtol=0, atol=1e-9 * scale
    )
    assert (
        np.max(np.abs(po.multipliers(TRUE, 1.4, model="lateral", contact=CONTACT)))
        < 1.0
    )


def test_detect_period():
    y = np.tile(np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]), (6, 1))
    assert detect_period(y) == 3
    assert detect_period(np.random.default_rng(0).normal(size=(20, 2))) is None


@pytest.mark.slow
def test_gradient_matches_central_differences(data2):
    # Smooth contact, period-1 regime: implicit AD vs central FD with relative
    # step 1e-4. FD truncation error is O(h^2) ~ 1e-8 relative and the shooting
    # tolerance (1e-10 of the state scale) adds ~1e-10 / 1e-4 = 1e-6 at worst,
    # so 1e-4 relative is a real check with margin.
    v = jnp.array([0.4, 0.05])
    f = make_loss(data2, rj.Params(mu=0.4, beta=0.05), contact=CONTACT, model="lateral")
    g = np.asarray(jax.grad(f)(v))
    h = 1e-4
    for i in range(2):
        fd = (float(f(v.at[i].mul(1 + h))) - float(f(v.at[i].mul(1 - h)))) / (
            2 * h * float(v[i])
        )
        assert abs(fd - g[i]) <= 1e-4 * abs(g[i]), (i, fd, g[i])


def test_recovery_two_speeds(data2):
    res = identify(
        data2,
        rj.Params(mu=0.25, beta=0.08),
        contact=CONTACT,
        max_iter=20,
        model="lateral",
    )
    assert res.converged, res.message
    # 1 % noise on 2 x 14 numbers: the stderr is ~0.5 % (mu), ~0.3 % (beta).
    assert abs(res.mu - 0.5) / 0.5 < 0.02
    assert abs(res.beta - 0.04) / 0.04 < 0.02
    # honest uncertainties: truth within 3 standard errors
    assert abs(res.mu - 0.5) < 3 * res.stderr["mu"]
    assert abs(res.beta - 0.04) < 3 * res.stderr["beta"]
    assert len(res.history) >= res.iterations and res.history[0]["values"]["mu"] == 0.25


def test_failed_shooting_is_rejected_not_taken(data2, monkeypatch):
    # Every trial point after the initial one reports a failed shooting solve:
    # the fit must reject each (the loss is made infinite), never move off the
    # initial point, and stop with a message naming the failure.
    from rubjax._identify import groups

    real = groups.residuals_and_jacobian
    calls = []

    def failing(problem, theta, *a):
        r, J, shots = real(problem, theta, *a)
        calls.append(1)
        if len(calls) > 1:
            shots = shots._replace(ok=jnp.zeros_like(shots.ok))
        return r, J, shots

    monkeypatch.setattr(groups, "residuals_and_jacobian", failing)
    seen = []
    res = identify(
        data2,
        rj.Params(mu=0.25, beta=0.08),
        contact=CONTACT,
        max_iter=20,
        callback=seen.append,
        model="lateral",
    )
    assert not res.converged and "shooting failed" in res.message
    assert res.mu == 0.25 and abs(res.beta - 0.08) < 1e-15
    assert all(not e["accepted"] and not e["shooting_ok"] for e in seen[1:])
    # each rejection shrinks the solver's step: the damping grows
    lams = [e["lam"] for e in seen[1:]]
    assert all(b > a for a, b in itertools.pairwise(lams))


def test_a_rejected_step_at_the_loss_floor_ends_the_iteration():
    # MINPACK's ftol test counts a rejected step's change of the loss too: a
    # switched-law fit's loss is flat to its rounding at the optimum, and its
    # rejected steps there changed it by less than ftol (tests/blind_rig.py)
    from types import SimpleNamespace

    from rubjax._identify.lm import _at_noise_floor

    loss = 304.948
    for change, stops in ((1e-13, True), (-1e-13, True), (1e-8, False)):
        trial = SimpleNamespace(loss=loss * (1 + change))
        assert _at_noise_floor(SimpleNamespace(loss=loss, trial=trial), 1e-10) is stops


def _write(path, **arrays):
    np.savez(path, **arrays)
    return str(path)


@pytest.mark.parametrize(
    "arrays, match",
    [
        (dict(samples=np.zeros((2, 1, 2))), "speeds_hz"),
        (dict(speeds_hz=np.array([90.0, 120.0]), samples=np.zeros((2, 3))), "shape"),
        (
            dict(speeds_hz=np.array([90.0, 120.0]), samples=np.full((2, 1, 2), np.nan)),
            "NaN",
        ),
        (dict(speeds_hz=np.array([90.0, 120.0])), "at least one"),
        (
            dict(speeds_hz=np.array([90.0, -1.0]), spectra=np.ones((2, 4, 2))),
            "positive",
        ),
        (
            dict(
                speeds_hz=np.array([90.0]), spectra=np.ones((1, 4, 2)), extra=np.ones(2)
            ),
            "unknown",
        ),
    ],
)
def test_malformed_data_files(tmp_path, capsys, arrays, match):
    path = _write(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match=match):
        load_measurements(path)
    assert cli.main(["identify", "--data", path, "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rubjax: error:") and "\n" not in err


def _text_file(path):
    path.write_text("speeds_hz,x,y\n90.0,1e-6,2e-6\n")


def _object_array(path):
    np.savez(path, speeds_hz=np.array([90.0, None], dtype=object))


@pytest.mark.parametrize(
    "make, match",
    [
        (_text_file, "not a readable .npz file"),
        (_object_array, "pickled"),
        (lambda path: path.mkdir(), "folder"),
    ],
)
def test_unreadable_data_files(tmp_path, capsys, make, match):
    # A file that is not an npz of plain arrays: a message in the user's terms,
    # not numpy's advice about allow_pickle.
    path = tmp_path / "bad.npz"
    make(path)
    with pytest.raises(ValueError, match=match) as info:
        load_measurements(path)
    assert "allow_pickle" not in str(info.value)
    assert cli.main(["identify", "--data", str(path), "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rubjax: error:") and "\n" not in err
    assert "allow_pickle" not in err


def test_cli_missing_file(capsys):
    assert cli.main(["identify", "--data", "/nonexistent/x.npz"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_measurements_roundtrip(tmp_path, data2):
    save_measurements(tmp_path / "d.npz", data2)
    back = load_measurements(tmp_path / "d.npz")
    assert back.period == data2.period and back.kinds == data2.kinds
    np.testing.assert_array_equal(back.spectra, data2.spectra)


def test_cli_synthetic_json(capsys):
    rc = cli.main(
        [
            "identify",
            "--synthetic",
            "--model",
            "lateral",
            "--contact",
            "smooth",
            "--speeds",
            "0.9,1.2",
            "--seed",
            "1",
            "--max-iter",
            "15",
            "--json",
        ]
    )
    out, err = capsys.readouterr()
    obj = json.loads(out)  # stdout is exactly one JSON object
    assert rc == 0 and obj["converged"]
    for key in ("mu", "beta", "iterations", "loss", "seconds", "stderr", "converged"):
        assert key in obj
    assert abs(obj["mu"] - 0.5) < 0.02 * 0.5 and abs(obj["beta"] - 0.04) < 0.02 * 0.04
    assert "identify: iter" in err  # progress went to stderr


def test_measurements_validation():
    with pytest.raises(ValueError, match="period"):
        Measurements(np.array([90.0]), period=2, samples=np.zeros((1, 1, 2)))
