"""The emulated MATLAB/Octave ode45 (`rubjax._classic`).

What is checked, and the tolerances (float64 throughout):

* the Dormand-Prince pair through the module's own stage code, with fixed
  steps on a harmonic oscillator: global error ratios per halving of h of
  2^5 (5th-order solution) and 2^4 (embedded 4th-order one), asserted as
  observed orders within 0.35 of 5 and 4;
* both continuous extensions (MATLAB's ntrp45, Octave's Hermite quartic):
  local error O(h^5) at mid-step (order within 0.35 of 5) and exact at the
  step ends (1e-15);
* the MATLAB flavour against MATLAB's own statistics for y' = -2y + t on
  [0, 10] (14 successful steps, 2 failed attempts, 97 function evaluations,
  as printed by MATLAB's `odeset('Stats','on')` in MATLAB Answers #480688,
  2019): exact counts; and against a plain NumPy transcription of ode45.m's
  loop on van der Pol: the same 59 steps and 10 failures, times to 1e-10
  (measured 5.6e-12, round-off of the stage sums);
* the Octave flavour against GNU Octave 7.3's ode45 (van der Pol, mu = 1, on
  [0, 20] from (2, 0), and the same linear problem): exact step and
  rejection counts and the step times to 1e-12 relative, from numbers stored
  here (recorded with Octave 7.3.0) and, where `octave` is installed, from a
  live run; outputs at requested times (Hermite quartic) to 1e-10;
* the rotor: at a tight tolerance (rtol = 1e-10) the Poincaré samples of
  both models and both state forms agree with RK4 at 768 steps per contact
  period to 1e-5 of each component's magnitude (measured 1.8e-6 to 3.1e-6,
  the reference's own error; against diffrax Dopri8 at 1e-11 the
  differences are 1.6e-8 twist, 5.6e-9 phi, 3.6e-9 lateral, s = 2.85, 100
  revolutions, see docs/classic.md); the phi-form field equals the twist
  field (1e-7 relative: theta = phi - Omega t loses digits of phi ~ 1e3);
* status codes: non-finite (1), diverged beyond 100 clearances (2), out of
  steps and step-size underflow at a blow-up (3); a vmapped batch equals the
  single runs.
"""

from __future__ import annotations

import functools
import shutil
import subprocess

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rubjax
from rubjax._classic import (
    _B4,
    _B5,
    Classic,
    PhiForm,
    classic_batch,
    classic_field,
    classic_run,
    dopri_solve,
    dopri_step,
    hermite_quartic,
    ntrp45,
)
from rubjax._vector_field import point_coefficients


def _osc(t, y):
    return jnp.stack([y[1], -y[0]])


def _exact(t):
    return np.array([np.cos(t), -np.sin(t)])


def _vdp(t, y):
    return jnp.stack([y[1], (1 - y[0] ** 2) * y[1] - y[0]])


def _linear(t, y):
    return -2.0 * y + t


# ---------------------------------------------------------------------------
# the pair and its interpolants


@jax.jit
def _fixed_steps(n, h):
    """n fixed steps of the 5th- and the embedded 4th-order solution."""

    def body(_, carry):
        t, y5, y4 = carry
        y_next, _K = dopri_step(_osc, t, y5, _osc(t, y5), h)
        _, K4 = dopri_step(_osc, t, y4, _osc(t, y4), h)
        y4_next = y4 + h * sum(b * K4[j] for j, b in enumerate(_B4))
        return t + h, y_next, y4_next

    y0 = jnp.array([1.0, 0.0])
    return jax.lax.fori_loop(0, n, body, (0.0, y0, y0))


def test_dormand_prince_orders_with_fixed_steps():
    err5, err4 = [], []
    for n in (8, 16, 32):
        _, y5, y4 = _fixed_steps(n, 2.0 / n)
        err5.append(np.abs(np.asarray(y5) - _exact(2.0)).max())
        err4.append(np.abs(np.asarray(y4) - _exact(2.0)).max())
    order5 = np.log2(np.array(err5[:-1]) / np.array(err5[1:]))
    order4 = np.log2(np.array(err4[:-1]) / np.array(err4[1:]))
    assert np.all(np.abs(order5 - 5) < 0.35), order5
    assert np.all(np.abs(order4 - 4) < 0.35), order4
    # the 5th-order weights sum to 1 and the FSAL row is the same weights
    assert abs(sum(_B5) - 1) < 1e-15 and abs(sum(_B4) - 1) < 1e-15


@jax.jit
def _one_step_interp(h):
    y = jnp.array([1.0, 0.0])
    ynew, K = dopri_step(_osc, 0.0, y, _osc(0.0, y), h)
    mats = jnp.stack(
        [ntrp45(s, y, K, h) for s in (0.0, 0.5, 1.0)]
        + [hermite_quartic(s, y, ynew, K, h) for s in (0.0, 0.5, 1.0)]
    )
    return ynew, mats


def test_continuous_extensions_order_and_ends():
    errs = {"ntrp45": [], "hermite": []}
    for h in (0.4, 0.2, 0.1):
        ynew, m = map(np.asarray, _one_step_interp(h))
        for name, rows in (("ntrp45", m[:3]), ("hermite", m[3:])):
            np.testing.assert_allclose(rows[0], [1.0, 0.0], rtol=0, atol=1e-15)
            np.testing.assert_allclose(rows[2], ynew, rtol=0, atol=1e-15)
            errs[name].append(np.abs(rows[1] - _exact(h / 2)).max())
    for name, e in errs.items():
        order = np.log2(np.array(e[:-1]) / np.array(e[1:]))
        assert np.all(np.abs(order - 5) < 0.35), (name, order)


# ---------------------------------------------------------------------------
# step sequences against MATLAB and Octave


@functools.partial(jax.jit, static_argnames=("fun", "flavor", "n_record", "max_steps"))
def _solve_jit(fun, y0, tf, t_out, htspan, flavor, n_record, max_steps):
    method = Classic(flavor=flavor, max_steps=max_steps)
    return dopri_solve(
        fun, y0, 0.0, tf, t_out, method, htspan=htspan, n_record=n_record
    )


def _solve(fun, y0, tf, t_out, flavor, htspan=None, n_record=128, max_steps=10**6):
    """One compile per (fun, flavor, shapes), reused across tests."""
    t_out = jnp.asarray(t_out, float)
    htspan = t_out[0] if htspan is None else htspan
    return _solve_jit(
        fun, jnp.asarray(y0, float), jnp.asarray(tf, float), t_out,
        jnp.asarray(htspan, float), flavor, n_record, max_steps,
    )  # fmt: skip


def test_matlab_flavour_matches_matlab_stats():
    # MATLAB: [t,x] = ode45(@(t,x) -2*x+t, [0 10], 0) with Stats on prints
    # "14 successful steps, 2 failed attempts, 97 function evaluations".
    r = _solve(_linear, [0.0], 10.0, np.arange(1.0, 11.0), "matlab", htspan=10.0)
    assert int(r.status) == 0
    assert (int(r.n_accepted), int(r.n_rejected)) == (14, 2)
    assert 6 * (int(r.n_accepted) + int(r.n_rejected)) + 1 == 97
    exact = 10 / 2 - 0.25 + np.exp(-20) / 4
    assert abs(float(r.y_out[-1, 0]) - exact) < 1e-3 * exact
    assert float(r.steps_t[13]) == 10.0  # the stretched last step ends at tf


def _ode45_m(f, t0, tf, y0, htspan, rtol=1e-3, atol=1e-6):
    """A line-by-line NumPy transcription of MATLAB's ode45.m main loop.

    Returns the accepted step end times and the number of failed attempts.
    """
    from rubjax._classic import _A, _B5, _C, _E

    y, t, pw, thr = np.array(y0, float), t0, 0.2, atol / rtol
    hmax = 0.1 * abs(tf - t0)
    f0 = np.asarray(f(t, y))
    absh = min(hmax, htspan)
    rh = np.max(np.abs(f0) / np.maximum(np.abs(y), thr)) / (0.8 * rtol**pw)
    if absh * rh > 1:
        absh = 1 / rh
    absh = max(absh, 16 * np.spacing(t))
    K = np.zeros((7, y.size))
    K[0] = f0
    ts, nfailed, done = [], 0, False
    while not done:
        hmin = 16 * np.spacing(t)
        absh = min(hmax, max(hmin, absh))
        h = absh
        if 1.1 * absh >= abs(tf - t):
            h, absh, done = tf - t, abs(tf - t), True
        nofailed = True
        while True:
            for i in range(1, 6):
                yi = y + h * sum(a * K[j] for j, a in enumerate(_A[i]))
                K[i] = f(t + _C[i] * h, yi)
            tnew = tf if done else t + h
            h = tnew - t
            ynew = y + h * sum(b * K[j] for j, b in enumerate(_B5))
            K[6] = f(tnew, ynew)
            errwt = np.maximum(np.maximum(np.abs(y), np.abs(ynew)), thr)
            err = absh * np.max(np.abs(np.asarray(_E) @ K) / errwt)
            if err <= rtol:
                break
            nfailed += 1
            if nofailed:
                nofailed = False
                absh = max(hmin, absh * max(0.1, 0.8 * (rtol / err) ** pw))
            else:
                absh = max(hmin, 0.5 * absh)
            h, done = absh, False
        ts.append(tnew)
        if done:
            break
        if nofailed:
            temp = 1.25 * (err / rtol) ** pw
            absh = absh / temp if temp > 0.2 else 5.0 * absh
        t, y, K[0] = tnew, ynew, K[6]
    return np.array(ts), nfailed


def test_matlab_flavour_matches_a_transcription_of_ode45m():
    """Van der Pol (mu = 1) on [0, 20]: the while_loop against plain ode45.m."""
    vdp = lambda t, y: np.array([y[1], (1 - y[0] ** 2) * y[1] - y[0]])  # noqa: E731
    ts, nfailed = _ode45_m(vdp, 0.0, 20.0, [2.0, 0.0], htspan=20.0)
    r = _solve(_vdp, [2.0, 0.0], 20.0, np.linspace(2.0, 20.0, 10), "matlab", 20.0)
    assert (int(r.n_accepted), int(r.n_rejected)) == (ts.size, nfailed)  # 59, 10
    # round-off of the stage sums only (measured 5.6e-12)
    np.testing.assert_allclose(r.steps_t[: ts.size], ts, rtol=1e-10)


# Octave 7.3.0: [t, y] = ode45(f, [0 20], [2; 0]) for van der Pol, mu = 1.
OCTAVE_VDP_STEPS = np.array(
    [0.068129206905796144, 0.17032301726449034, 0.32361373280253164,
     0.55354980610959359, 0.8907806085520098, 1.3966268122156342,
     2.1553961177110708, 2.7429565001406253, 3.0811816614479532,
     3.3838701074118394, 3.690066587731978, 3.9611249891291513,
     4.3311411540054632, 4.886165401319932, 5.5521944980972942,
     6.0459554070577877, 6.3556420707228565, 6.6652119312903215,
     6.959057706009915, 7.2163403816828646, 7.5563502369860833,
     8.0663650199409105, 8.8313871943731534, 9.4037635237394106,
     9.7087743585096824, 10.009134815596743, 10.30154879056038,
     10.562050689559722, 10.908482626431859, 11.428130531740065,
     12.207602389702371, 12.747848137216129, 13.051943055386218,
     13.348465934069186, 13.617061218731642, 13.875424527783915,
     14.215617715400469, 14.725907496825302, 15.491342168962548,
     16.062738158093595, 16.367241975616558, 16.667500005786987,
     16.96041801466254, 17.220945125563059, 17.567485868996428,
     18.087296984146477, 18.867013656871553, 19.406762419163698,
     19.710696820078098, 20.0]
)  # fmt: skip
OCTAVE_VDP_STATS = (50, 28)  # successful steps, failed attempts
# [t, y] = ode45(f, 0:2:20, [2; 0]): y(:, 1) at t = 2, 4, ..., 20
OCTAVE_VDP_OUT = np.array(
    [0.3227934116897645, -1.7389782090970602, 1.2910668000115271,
     1.2065446187450406, -2.0076736205428594, -0.2961981007138329,
     1.7315235369218209, -1.3203606205460339, -1.194341398898648,
     2.0073784460547448]
)  # fmt: skip
OCTAVE_LINEAR_STATS = (31, 0)  # y' = -2y + t on [0, 10] from 0


def test_octave_flavour_matches_octave_73():
    r = _solve(_vdp, [2.0, 0.0], 20.0, np.arange(2.0, 21.0, 2.0), "octave")
    assert int(r.status) == 0
    assert (int(r.n_accepted), int(r.n_rejected)) == OCTAVE_VDP_STATS
    np.testing.assert_allclose(r.steps_t[:50], OCTAVE_VDP_STEPS, rtol=1e-12)
    np.testing.assert_allclose(r.y_out[:, 0], OCTAVE_VDP_OUT, rtol=0, atol=1e-10)
    r = _solve(_linear, [0.0], 10.0, np.arange(1.0, 11.0), "octave")
    assert (int(r.n_accepted), int(r.n_rejected)) == OCTAVE_LINEAR_STATS


@pytest.mark.skipif(shutil.which("octave-cli") is None, reason="Octave not installed")
def test_octave_flavour_matches_live_octave(tmp_path):
    script = tmp_path / "vdp.m"
    script.write_text(
        "f = @(t,y) [y(2); (1 - y(1)^2)*y(2) - y(1)];\n"
        "[t, y] = ode45(f, [0 20], [2; 0]);\n"
        'printf("%.17g ", t(2:end)); printf("\\n");\n'
        "[t, y] = ode45(f, [0 7.5], [0.5; -1]);\n"
        'printf("%.17g ", t(2:end)); printf("\\n");\n'
    )
    out = subprocess.run(
        ["octave-cli", "-q", str(script)], capture_output=True, text=True, timeout=60
    ).stdout.strip()
    lines = out.splitlines()
    cases = (([2.0, 0.0], 20.0), ([0.5, -1.0], 7.5))
    for line, (y0, tf) in zip(lines, cases, strict=True):
        steps = np.array([float(v) for v in line.split()])
        r = _solve(_vdp, y0, tf, np.linspace(tf / 10, tf, 10), "octave")
        assert int(r.n_accepted) == steps.size
        np.testing.assert_allclose(r.steps_t[: steps.size], steps, rtol=1e-12)


# ---------------------------------------------------------------------------
# the rotor


@pytest.fixture(scope="module")
def table1():
    return rubjax.Params()


N_REV, N_KEEP = 100, 20


@pytest.fixture(scope="module")
def run():
    fns = {}

    def _run(model, s, method, y0=None, params=None):
        params = rubjax.Params() if params is None else params
        mdl = fns.setdefault(model, rubjax.make_model(model))
        y0 = np.zeros(mdl.n_state) if y0 is None else np.asarray(y0, float)
        return classic_run(mdl, params.coefficients(s), y0, N_REV, N_KEEP, method)

    return _run


@pytest.mark.slow
@pytest.mark.parametrize("model", ["torsional", "lateral"])
def test_tight_tolerance_matches_reference(table1, run, model):
    """Both models and state forms against RK4 at 768 steps per contact period.

    Measured differences 1.8e-6 to 3.1e-6 of each component's magnitude (the
    reference's own error over this transient), asserted below 1e-5. Against
    diffrax Dopri8 at rtol = atol = 1e-11 (docs/classic.md) the differences
    are 1.6e-8 (twist), 5.6e-9 (phi) and 3.6e-9 (lateral).
    """
    ref = rubjax.simulate(
        table1,
        2.85,
        model=model,
        n_rev=N_REV,
        n_keep=N_KEEP,
        method=rubjax.FixedStep(steps_per_period=768),
    )
    yr = np.asarray(ref.state)
    scale = np.abs(yr).max(axis=0)
    forms = ("twist", "phi") if model == "torsional" else ("twist",)
    for form in forms:
        r = run(model, 2.85, Classic(rtol=1e-10, atol=1e-13, state_form=form))
        assert int(r.status) == 0
        np.testing.assert_allclose(r.t, ref.t, rtol=1e-14)
        # theta and theta_dot too: the phi-form output is converted to the twist
        err = np.abs(np.asarray(r.state) - yr).max(axis=0) / scale
        assert np.all(err < 1e-5), (form, err)


def test_defaults_are_matlabs_and_lateral_has_one_form():
    m = Classic()
    assert (float(m.rtol), float(m.atol), m.state_form, m.flavor) == (
        1e-3,
        1e-6,
        "twist",
        "matlab",
    )
    assert m.max_step is None  # hmax = 0.1 |tf - t0|
    lat, tor = rubjax.make_model("lateral"), rubjax.make_model("torsional")
    assert classic_field(lat, Classic(state_form="phi")) is lat
    assert classic_field(tor, Classic(state_form="twist")) is tor
    assert isinstance(classic_field(tor, Classic(state_form="phi")), PhiForm)


def test_phi_form_field_is_the_twist_field(table1):
    """f_phi at (phi, phi_dot) = (Omega t + theta, Omega + theta_dot)."""
    tor = rubjax.make_model("torsional")
    c = table1.coefficients(2.5)
    rng = np.random.default_rng(0)
    for _ in range(5):
        t = rng.uniform(0, 1.0)
        u = np.concatenate(
            [rng.normal(0, 2e-6, 2), rng.normal(0, 5e-3, 2), rng.normal(0, 1e-4, 2)]
        )
        w = np.asarray(u).copy()
        w[4] += float(c.Omega) * t
        w[5] += float(c.Omega)
        f_tw = np.asarray(tor(t, jnp.asarray(u), c))
        f_phi = np.asarray(PhiForm(tor)(t, jnp.asarray(w), c))
        np.testing.assert_allclose(f_phi[:4], f_tw[:4], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(f_phi[4], f_tw[4] + float(c.Omega), rtol=1e-15)
        np.testing.assert_allclose(f_phi[5], f_tw[5], rtol=1e-7)


def test_status_codes(run):
    assert int(run("torsional", 2.85, Classic(), y0=[np.nan] + [0.0] * 5).status) == 1
    r = run("torsional", 2.85, Classic(), y0=[1.0] + [0.0] * 5)  # 1 m off centre
    assert int(r.status) == 2
    assert np.all(np.isnan(np.asarray(r.state)))
    r = _solve(_linear, [0.0], 10.0, np.arange(1.0, 11.0), "matlab", max_steps=5)
    assert int(r.status) == 3 and int(r.n_accepted) + int(r.n_rejected) == 5
    # y' = y^2 blows up at t = 1: step-size underflow in both flavours
    for flavor in ("matlab", "octave"):
        res = _solve(lambda t, y: y**2, [1.0], 2.0, [0.5, 2.0], flavor)
        assert int(res.status) == 3
        assert abs(float(res.y_out[0, 0]) - 2.0) < 1e-2
        assert 0.999 < float(res.t_final) < 1.0


def test_batch_equals_single_runs(table1, run):
    """vmap gives the single runs at a tight tolerance.

    At the defaults the step sequence is a discontinuous function of the
    round-off (accept/reject decisions), and XLA's vectorised arithmetic
    differs from the scalar one in the last bit, so batch and single runs of
    the same point can take different steps; measured at s = 1.4 after 100
    revolutions: up to 9 % of the amplitude apart (rtol 1e-3), 0.4 % (1e-5),
    1.7e-16 (1e-8).
    """
    method = Classic(rtol=1e-8, atol=1e-11)
    s = jnp.array([1.4, 2.85])
    coeffs = jax.vmap(table1.coefficients)(s)
    b = classic_batch(rubjax.make_model("torsional"), coeffs, N_REV, N_KEEP, method)
    assert b.state.shape == (2, N_KEEP, 6) and b.status.shape == (2,)
    for i, si in enumerate((1.4, 2.85)):
        one = run("torsional", si, method)
        np.testing.assert_allclose(b.state[i], one.state, rtol=1e-10, atol=1e-18)
        assert int(b.n_accepted[i]) == int(one.n_accepted)
        assert int(b.n_rejected[i]) == int(one.n_rejected)


def test_bad_options():
    with pytest.raises(ValueError, match="state_form"):
        Classic(state_form="angle")
    with pytest.raises(ValueError, match="flavor"):
        Classic(flavor="scipy")
    with pytest.raises(ValueError, match="rtol"):
        Classic(rtol=-1.0)


# ---------------------------------------------------------------------------
# the method through rubjax's entry points


@pytest.mark.slow
def test_simulate_sweep_and_cli_run_the_classic_method(tmp_path):
    """`simulate`, `sweep` and `rubjax simulate --method classic` run the same
    emulation as `classic_run` / `classic_batch`, and the files say which
    method made them. All of them run the lane engine's program, so given the
    same coefficients (the sweep's program computes them; an eager
    `Params.coefficients` can differ in the last bit, which an adaptive
    integrator amplifies through its accept/reject decisions) they agree to
    well within the bound, 1e-7 of the amplitude at rtol 1e-10."""
    p, m = rubjax.Params(), Classic(rtol=1e-10, atol=1e-13)
    kw = dict(n_rev=30, n_keep=4)
    sol = rubjax.simulate(p, 1.4, method=m, **kw)
    coeffs = point_coefficients(rubjax.Torsional(), p, np.array([1.4, 2.0]))
    c = jax.tree_util.tree_map(lambda a: a[0], coeffs)
    ref = classic_run(rubjax.Torsional(), c, np.zeros(6), 30, 4, m)
    amp = np.max(np.abs(ref.state), axis=0)
    assert np.all(np.abs(np.asarray(sol.state) - ref.state) <= 1e-7 * amp)
    res = rubjax.sweep(over={"s": [1.4, 2.0]}, method=m, progress=False, **kw)
    batch = classic_batch(rubjax.Torsional(), coeffs, 30, 4, m)
    amp = np.max(np.abs(batch.state), axis=(0, 1))
    assert np.all(np.abs(res.samples - np.asarray(batch.state)) <= 1e-7 * amp)
    assert res.meta["method"]["kind"] == "classic"
    assert res.meta["method"]["rtol"] == 1e-10
    with pytest.raises(ValueError, match="runs every point from rest"):
        rubjax.sweep(over={"s": [1.4, 2.0]}, method=m, mode="continuation", **kw)
    dense = rubjax.simulate(p, 1.4, method=m, dense=True, **kw)
    assert dense.orbit.shape == (4 * 64, 6)
    # the orbit's every 64th point is a sample (steps are not changed by output)
    np.testing.assert_allclose(dense.orbit[63::64], sol.state, rtol=1e-9, atol=1e-20)
    from rubjax.cli import main

    out = tmp_path / "c.npz"
    argv = ["simulate", "--s", "1.4", "--method", "classic", "--rtol", "1e-10"]
    argv += ["--atol", "1e-13", "--n-rev", "30", "--n-keep", "4", "--out", str(out)]
    assert main(argv) == 0
    arrays, meta = rubjax._io.load_npz(out)
    np.testing.assert_array_equal(arrays["y"], np.asarray(sol.y))
    assert meta["method"]["state_form"] == "twist"
