"""simulate(): the linear limit, the Solution, input checks, the baseline, the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import rubjax
from benchmarks.baselines import poincare_numba_rk4
from rubjax import (
    FixedStep,
    Params,
    Reference,
    Smooth,
    Status,
    fixed_step_count,
    simulate,
)
from rubjax.cli import main

# ---------------------------------------------------------------------------
# linear limit: beta = 1, mu = 0 is the damped Jeffcott rotor


LINEAR_SPEEDS = [0.5, 1.0, 2.0]  # Omega / sqrt(K1/M): below, at and above resonance


@pytest.mark.parametrize("model", ["lateral", "torsional"])
@pytest.mark.parametrize("s", LINEAR_SPEEDS)
def test_linear_limit_matches_jeffcott(linear_params, jeffcott, model, s):
    """Poincaré samples from rest vs the closed-form steady unbalance response.

    With beta = 1, Omega_y = 1 and Omega2 = sqrt(K1/M), so s is the frequency
    ratio itself. The field is smooth, so RK4's global error is O((Omega2 h)^4);
    at the default 48 steps per natural period the measured errors are 1.1e-6
    (s = 0.5), 4.9e-5 (s = 1, resonance, where the response is most sensitive to
    the step's numerical damping) and 1.9e-5 (s = 2) of the amplitude; the
    tolerance 1e-4 is twice the worst. With mu = 0 the twist stays exactly zero,
    so the torsional model must give the same samples.
    """
    u, amp = jeffcott(linear_params, s)
    sol = simulate(linear_params, s, model=model, n_rev=200, n_keep=10)
    st = np.asarray(sol.state)
    W = float(linear_params.drive_speed(s))
    assert int(sol.status) == Status.OK
    assert np.max(np.abs(st[:, :2] - u[:2])) <= 1e-4 * amp
    assert np.max(np.abs(st[:, 2:4] - u[2:])) <= 1e-4 * amp * W
    if model == "torsional":
        np.testing.assert_array_equal(st[:, 4:], 0.0)


@pytest.mark.parametrize("model", ["lateral", "torsional"])
def test_error_scales_are_the_jeffcott_response(linear_params, jeffcott, model):
    """The adaptive engine's per-lane scale is the closed-form response |Z|
    (capped at the 1 µm unit, floored at 1e-12 m), for every state component
    in proportion to the grid-wide `scales`; and in the linear limit the
    orbit the engine finds has that radius (to the 1e-6 the run reaches)."""
    mdl = rubjax.make_model(model)
    s = np.array([0.02, 0.1, 0.5, 1.0, 2.0])
    c = mdl.coefficients(linear_params, jnp.asarray(s))
    amp = np.array([jeffcott(linear_params, v)[1] for v in s])
    want = np.clip(amp, 1e-12, 1e-6) / 1e-6
    # `scales` is one unit for the grid: (n_state,) when it does not vary.
    ratio = np.asarray(mdl.error_scales(c)) / np.asarray(mdl.scales(c)).reshape(-1, 1)
    np.testing.assert_allclose(ratio, np.broadcast_to(want, ratio.shape), rtol=1e-12)
    sol = simulate(linear_params, 0.1, model=model, n_rev=200, n_keep=4,
                   method=rubjax.AdaptiveStep())  # fmt: skip
    radius = np.hypot(*np.asarray(sol.state)[:, :2].T)
    np.testing.assert_allclose(radius, amp[1], rtol=1e-6)


def test_linear_limit_steady_start(linear_params, jeffcott):
    """Started on the closed-form steady state, the run stays on it (tests y0)."""
    u, amp = jeffcott(linear_params, 2.0)
    sol = simulate(linear_params, 2.0, model="lateral", n_rev=200, n_keep=200, y0=u)
    assert np.max(np.abs(np.asarray(sol.state)[:, :2] - u[:2])) <= 1e-4 * amp


def test_delta_plays_no_role_in_linear_limit(linear_params, jeffcott):
    """beta = 1: K2 = K1, so the contact force and the rest term vanish identically.

    delta below, at and beyond the clearance must give the same samples; only
    rounding could differ, so the bound is 1e-12 of the amplitude.
    """
    _, amp = jeffcott(linear_params, 1.0)
    runs = [
        np.asarray(
            simulate(
                linear_params.replace(delta=d),
                1.0,
                model="torsional",
                n_rev=200,
                n_keep=10,
            ).state
        )
        for d in (0.0, 5e-4, 1e-3, 2e-3)
    ]
    for run in runs[1:]:
        assert np.max(np.abs(run - runs[0])) <= 1e-12 * amp


# ---------------------------------------------------------------------------
# the Solution object


def test_solution_layout(table1):
    s, n_rev, n_keep = 2.85, 40, 6
    n = fixed_step_count(table1, s)
    sol = simulate(table1, s, model="torsional", n_rev=n_rev, n_keep=n_keep, dense=True)
    T = float(table1.period(s))
    np.testing.assert_allclose(np.asarray(sol.t), T * np.arange(35, 41), rtol=1e-14)
    assert sol.state.shape == (n_keep, 6)
    assert sol.state_names == ("x", "y", "vx", "vy", "theta", "theta_dot")
    np.testing.assert_array_equal(np.asarray(sol.y), np.asarray(sol.state[:, 1]))
    np.testing.assert_array_equal(np.asarray(sol.theta), np.asarray(sol.state[:, 4]))
    assert sol.orbit.shape == (n_keep * n, 6) and sol.orbit_t.shape == (n_keep * n,)
    # The orbit passes through every sample: each revolution's last step is m T.
    np.testing.assert_array_equal(
        np.asarray(sol.orbit[n - 1 :: n]), np.asarray(sol.state)
    )
    np.testing.assert_allclose(
        np.asarray(sol.orbit_t[n - 1 :: n]), np.asarray(sol.t), rtol=1e-13
    )
    lat = simulate(table1, s, model="lateral", n_rev=n_rev, n_keep=n_keep)
    assert lat.state.shape == (n_keep, 4) and lat.orbit is None
    with pytest.raises(AttributeError, match="no twist"):
        _ = lat.theta


def test_status_codes(table1):
    bad = simulate(
        table1,
        2.0,
        model="lateral",
        n_rev=3,
        n_keep=1,
        y0=jnp.array([jnp.nan, 0.0, 0.0, 0.0]),
    )
    assert int(bad.status) == Status.NONFINITE
    far = simulate(
        table1,
        2.0,
        model="lateral",
        n_rev=3,
        n_keep=1,
        y0=jnp.array([1.0, 0.0, 0.0, 0.0]),
    )
    assert int(far.status) == Status.DIVERGED


# ---------------------------------------------------------------------------
# input checks: each error names the argument


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"s": 0.0}, ValueError, r"'s' must lie in \(0, inf\), got 0"),
        ({"s": -1.0}, ValueError, r"'s' must lie in"),
        ({"s": float("nan")}, ValueError, r"'s' must be finite"),
        ({"s": float("inf")}, ValueError, r"'s' must be finite"),
        ({"n_rev": 0}, ValueError, r"'n_rev' must lie in \[1, inf\], got 0"),
        ({"n_rev": 10.5}, TypeError, r"'n_rev' must be an integer"),
        (
            {"n_rev": 10, "n_keep": 11},
            ValueError,
            r"'n_keep' must lie in \[1, 10\], got 11",
        ),
        ({"n_keep": 0}, ValueError, r"'n_keep' must lie in"),
        (
            {"y0": np.zeros(4)},
            ValueError,
            r"'y0' must have shape \(6,\) for the torsional",
        ),
        ({"y0": np.zeros((1, 6))}, ValueError, r"'y0' must have shape \(6,\)"),
        (
            {"model": "lateral", "y0": np.zeros(6)},
            ValueError,
            r"'y0' must have shape \(4,\)",
        ),
        (
            {"model": "torsion"},
            ValueError,
            r"unknown model 'torsion'; did you mean 'torsional'",
        ),
        (
            {"contact": "smoth"},
            ValueError,
            r"unknown contact 'smoth'; did you mean 'smooth'",
        ),
        ({"contact": 3}, TypeError, r"'contact' must be"),
        ({"equations": "consistant"}, ValueError, r"unknown equations 'consistant'"),
        ({"method": "rk4"}, TypeError, r"'method' must be one of FixedStep"),
        ({"steps_per_rev": 0}, ValueError, r"'steps_per_rev' must lie in"),
        ({"params": {"mu": 0.5}}, TypeError, r"'params' must be a rubjax.Params"),
    ],
)
def test_bad_arguments_are_named(kwargs, exc, match):
    kwargs = {"s": 2.0, "n_rev": 5, "n_keep": 2, **kwargs}
    params = kwargs.pop("params", None)
    s = kwargs.pop("s")
    with pytest.raises(exc, match=match):
        simulate(params, s, **kwargs)


def test_bad_method_options():
    with pytest.raises(ValueError, match=r"'steps_per_period' must lie in \[4, inf\]"):
        FixedStep(steps_per_period=2)


# ---------------------------------------------------------------------------
# cross-check against the independent NumPy/Numba implementation


CROSS_SPEEDS = [1.4, 2.85, 3.85]  # period 1, 3 and 4 with Table 1


@pytest.mark.parametrize("model", ["lateral", "torsional"])
@pytest.mark.parametrize("s", CROSS_SPEEDS)
def test_matches_numba_baseline(table1, amplitude, model, s):
    """500 revolutions, 125 samples: rubjax vs benchmarks.baselines.poincare_numba_rk4.

    Same method (classic RK4, same step count, phase restarted each revolution)
    in separately written code, so they differ by rounding alone, and the
    periodic attractors here contract such differences. Measured: at most
    5.4e-13 of each component's amplitude; tolerance 1e-10.
    """
    n = fixed_step_count(table1, s)
    ours = np.asarray(simulate(table1, s, model=model).state)
    ref = poincare_numba_rk4(s, model, steps_per_rev=n)
    assert ours.shape == ref.shape == (125, 6 if model == "torsional" else 4)
    for k in range(ref.shape[1]):
        assert np.max(np.abs(ours[:, k] - ref[:, k])) <= 1e-10 * amplitude(ref[:, k]), k


def test_adaptive_matches_numba_baseline_short(table1, amplitude):
    """The Reference path (diffeqsolve in global time) on the same short run.

    Reference Dopri8 at rtol = atol = 1e-10 (3e-9 of the amplitude from
    Dopri8 at 1e-12) vs the baseline's RK4 at 32x the default steps over 50
    revolutions of the start-up transient, where the impacts are hardest and RK4
    needs the extra steps (8x: 7.1e-6, 16x: 2.2e-6, 32x: 1.7e-7 measured);
    tolerance 1e-6.
    """
    s = 2.85
    n = 32 * fixed_step_count(table1, s)
    ours = np.asarray(
        simulate(
            table1,
            s,
            model="torsional",
            n_rev=50,
            n_keep=10,
            method=Reference(rtol=1e-10, atol=1e-10),
        ).y
    )
    ref = poincare_numba_rk4(s, "torsional", n_rev=50, n_keep=10, steps_per_rev=n)[:, 1]
    assert np.max(np.abs(ours - ref)) <= 1e-6 * amplitude(ref)


# ---------------------------------------------------------------------------
# the command line


META_DERIVED = ("M", "K1", "K2", "J", "Kt", "Cl", "Ct")


def _check_output_file(path: Path, model: str, n_keep: int):
    arrays, meta = rubjax._io.load_npz(path)
    for key in ("x", "y", "t"):
        assert arrays[key].shape == (n_keep,)
    assert int(arrays["status"]) == Status.OK
    assert meta["model"] == model and meta["contact"] == "switched"
    assert meta["params"]["mu"] == 0.5 and meta["params"]["kt_length"] == "shaft"
    for key in META_DERIVED:
        assert isinstance(meta["derived"][key], float), key
    assert meta["protocol"]["s"] == 2.85 and meta["protocol"]["start"] == "rest"
    # the CLI's default method, described in full
    assert meta["method"]["kind"] == "adaptive_step"
    assert meta["method"]["pair"] == "tsit5" and meta["method"]["rtol"] == 5e-7
    for pkg in ("rubjax", "jax", "diffrax", "numpy"):
        assert meta["versions"][pkg]
    return arrays, meta


def test_cli_simulate_in_process(tmp_path, table1, capsys):
    out = tmp_path / "F.npz"
    rc = main(["simulate", "--s", "2.85", "--model", "torsional", "--out", str(out)])
    assert rc == 0
    arrays, _ = _check_output_file(out, "torsional", 125)
    assert "3 distinct Poincaré points" in capsys.readouterr().out
    # The file holds exactly what simulate returns for the same inputs (the
    # CLI's default method is the sweep's, AdaptiveStep).
    sol = simulate(table1, 2.85, model="torsional", method=rubjax.AdaptiveStep())
    np.testing.assert_array_equal(arrays["y"], np.asarray(sol.y))
    np.testing.assert_array_equal(arrays["theta"], np.asarray(sol.theta))


def test_cli_console_script(tmp_path):
    exe = Path(sys.executable).with_name("rubjax")
    out = tmp_path / "F.npz"
    proc = subprocess.run(
        [
            str(exe),
            "simulate",
            "--s",
            "2.85",
            "--model",
            "torsional",
            "--out",
            str(out),
            "--n-rev",
            "40",
            "--n-keep",
            "10",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    _check_output_file(out, "torsional", 10)
    meta = json.loads(str(np.load(out, allow_pickle=False)["meta"]))
    assert meta["protocol"]["n_rev"] == 40


@pytest.mark.parametrize(
    ("argv", "word"),
    [
        (["--s", "-1"], "'s'"),
        (["--s", "abc"], "--s"),
        ([], "--s"),
        (["--s", "2", "--set", "bogus=1"], "bogus"),
        (["--s", "2", "--set", "beta=2"], "'beta'"),
        (["--s", "2", "--set", "mu"], "NAME=VALUE"),
        (["--s", "2", "--n-rev", "10", "--n-keep", "20"], "'n_keep'"),
        (["--s", "2", "--width", "1e-9"], "--width"),
        (["--s", "2", "--model", "torsion"], "--model"),
        (["--s", "2", "--kt-length", "quarter"], "--kt-length"),
    ],
)
def test_cli_bad_arguments(tmp_path, capsys, argv, word):
    out = tmp_path / "bad.npz"
    try:
        rc = main(["simulate", *argv, "--out", str(out)])
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rubjax: error:"), err
    assert word in lines[0] and "Traceback" not in err
    assert not out.exists()


def test_cli_smooth_contact_width(tmp_path):
    out = tmp_path / "s.npz"
    rc = main(
        [
            "simulate",
            "--s",
            "1.4",
            "--model",
            "lateral",
            "--contact",
            "smooth",
            "--width",
            "1e-8",
            "--n-rev",
            "40",
            "--n-keep",
            "5",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    arrays, meta = rubjax._io.load_npz(out)
    assert meta["contact"] == "smooth" and meta["contact_width_m"] == 1e-8
    sol = simulate(
        Params(),
        1.4,
        model="lateral",
        contact=Smooth(width=1e-8),
        n_rev=40,
        n_keep=5,
        method=rubjax.AdaptiveStep(),
    )
    np.testing.assert_array_equal(arrays["y"], np.asarray(sol.y))
