"""The adaptive method on the lane engine (`rubjax._lanes`, `rubjax._methods`).

* per-lane acceptance: a batch gives each point the bits it gets alone;
* exact sampling instants: steps end exactly on t = m T (a clock model that
  turns NaN past T), and on the dense instants of flagged points;
* the dynamic queue: segments that lengthen as they go (the independence of
  the lane count, the segments and the device count is the lane contract's,
  tests/test_lane_contract.py, for every method);
* continuation chains, including the restart after a failed point;
* status codes: NaN, divergence, step budget, step collapse;
* the straight-line stages equal diffrax's Dopri5 / Tsit5 step to round-off;
* convergence to a Dopri8 reference as rtol falls, and the 1e-3 gate.

Runs are short (tens of revolutions) and the compiled programs are shared:
the tolerances and revolution counts are traced inputs of the engine, so one
program (lateral model, 4 lanes, 4 kept samples) serves most tests.
"""

from __future__ import annotations

from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rubjax
import rubjax as rj
from rubjax import Status, _lanes
from rubjax._controller import PIController
from rubjax._methods import AdaptiveStep, adaptive_cost, run_method, run_point_on_lanes
from rubjax._schedule import lane_count
from rubjax._stepper import EmbeddedPair, PairState
from rubjax._vector_field import AbstractModel, make_model, point_coefficients

#: the pairs and the diffrax solvers whose tableaux they take
PAIRS = {"tsit5": diffrax.Tsit5, "dopri5": diffrax.Dopri5}

N_KEEP = 4
N_REV = 30
METHOD = AdaptiveStep(pair="tsit5", rtol=5e-7, atol=5e-7)
S = np.array([0.5, 0.9, 1.4, 2.8463, 3.85])


@pytest.fixture(scope="module")
def lateral():
    return make_model("lateral")


def _coeffs(model, s, params=None):
    return point_coefficients(model, params or rubjax.Params(), np.asarray(s, float))


def _run(model, coeffs, **kw):
    kw.setdefault("n_rev", N_REV)
    kw.setdefault("n_keep", N_KEEP)
    kw.setdefault("n_lanes", 4)
    method = kw.pop("method", METHOD)
    return run_method(model, method, coeffs, **kw)


def _take(coeffs, idx):
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[np.atleast_1d(idx)], coeffs)


def _assert_same(a, b, keys=("samples", "status", "final", "accepted", "rejected")):
    for k in keys:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.fixture(scope="module")
def batch(lateral):
    """Five speeds and a point started from NaN, on 4 lanes."""
    c = _coeffs(lateral, np.append(S, 1.0))
    y0 = np.zeros((6, 4))
    y0[5, 0] = np.nan
    return c, y0, _run(lateral, c, y0=y0)


# ---------------------------------------------------------------------------
# per-lane acceptance, status codes


def test_batch_runs_every_point_and_rejects_some_tries(batch):
    _, _, r = batch
    np.testing.assert_array_equal(r["status"], [0, 0, 0, 0, 0, Status.NONFINITE])
    assert np.all(np.isfinite(r["samples"][:5]))
    assert np.all(r["accepted"][:5] > 100) and np.all(r["rejected"][:5] > 0)


def test_each_point_alone_gets_the_same_bits(lateral, batch):
    """A lane rejecting (or failing) does not hold back or change another."""
    c, y0, r = batch
    for p in range(len(y0)):
        alone = _run(lateral, _take(c, p), y0=y0[p : p + 1])
        for k in ("samples", "status", "final", "accepted", "rejected"):
            np.testing.assert_array_equal(alone[k][0], r[k][p], err_msg=f"{k} {p}")


def test_status_codes(lateral):
    c = _coeffs(lateral, [1.0, 2.0])
    y0 = np.zeros((2, 4))
    y0[1] = [1.0, 0.0, 0.0, 0.0]  # a million clearances out: diverged at once
    r = _run(lateral, c, y0=y0)
    np.testing.assert_array_equal(r["status"], [Status.OK, Status.DIVERGED])
    assert np.all(np.isnan(r["samples"][1]))  # ended at the first revolution
    r = _run(
        lateral,
        _coeffs(lateral, [1.0]),
        method=AdaptiveStep(pair="tsit5", rtol=5e-7, atol=5e-7, max_steps=50),
    )
    assert r["status"][0] == Status.MAX_STEPS
    assert r["accepted"][0] + r["rejected"][0] == 50


def test_nonfinite_coefficient_in_contact_is_reported(lateral):
    c = _coeffs(lateral, [1.4, 1.4])
    c = eqx.tree_at(lambda c: c.K2, c, np.array([c.K2[0], np.nan]))
    r = _run(lateral, c)
    np.testing.assert_array_equal(r["status"], [Status.OK, Status.NONFINITE])


def test_legitimate_divergence_is_reported(lateral):
    """Undamped linear resonance grows past 100 clearances (as tests/test_faults)."""
    p = rubjax.Params(beta=1.0, zeta_l=0.0, me=1e-2)
    r = _run(lateral, _coeffs(lateral, [1.0], p), n_rev=200)
    assert r["status"][0] == Status.DIVERGED


# ---------------------------------------------------------------------------
# exact sampling instants


class Clock(AbstractModel):
    """du/dt = 1 for 0 <= t <= T, NaN outside: any stage beyond T poisons the run."""

    name: ClassVar[str] = "clock"
    state_names: ClassVar[tuple[str, ...]] = ("u",)
    params_type: ClassVar[type] = dict

    def coefficients(self, params, s):
        return dict(T=jnp.asarray(s))

    def __call__(self, t, u, c):
        ok = (t >= 0.0) & (t <= c["T"])
        return jnp.where(ok, 1.0, jnp.nan)[None] + 0.0 * u

    def period(self, c):
        return c["T"]

    def fastest_rate(self, c):
        return 2 * jnp.pi / c["T"] * 3.0

    def scales(self, c):
        return jnp.ones_like(c["T"])[None]

    def failure(self, u, c):
        return jnp.where(jnp.all(jnp.isfinite(u), axis=0), Status.OK, Status.NONFINITE)

    def to_dict(self):
        return {"name": "clock"}


@pytest.fixture(scope="module")
def clock_runs():
    T = np.array([1.0, 0.3, 2.7])
    c = dict(T=T)
    plain = run_method(Clock(), METHOD, c, n_rev=6, n_keep=N_KEEP, n_lanes=4)
    dense = run_method(
        Clock(), METHOD, c, n_rev=6, n_keep=N_KEEP, n_lanes=4, dense_points=[1], n_sub=8
    )
    return T, plain, dense


def test_steps_end_exactly_on_the_sampling_instants(clock_runs):
    T, r, _ = clock_runs
    np.testing.assert_array_equal(r["status"], 0)
    m = np.arange(6 - N_KEEP + 1, 7)
    np.testing.assert_allclose(r["samples"][..., 0], m[None] * T[:, None], rtol=1e-13)
    # one clipped step per revolution at most: far fewer tries than a fine grid
    assert np.all(r["accepted"] < 60)


def test_dense_instants_and_samples(clock_runs):
    T, plain, r = clock_runs
    d = r["dense"][1][:, 0]
    k = np.arange(1, N_KEEP * 8 + 1)
    np.testing.assert_allclose(d, (6 - N_KEEP) * T[1] + k * T[1] / 8, rtol=1e-13)
    np.testing.assert_array_equal(d[7::8], r["samples"][1, :, 0])
    # the unflagged points are untouched by the flag
    for p in (0, 2):
        np.testing.assert_array_equal(r["samples"][p], plain["samples"][p])
    assert set(r["dense"]) == {1}


# ---------------------------------------------------------------------------
# queue, lanes, devices, segments, chains


def test_single_point_path_matches_the_batch(lateral, batch):
    """`run_point_on_lanes` (2 lanes, one idle) gives a sweep's bits."""
    c, _, r = batch
    for p in (0, 2):
        one = run_point_on_lanes(
            METHOD,
            lateral,
            jax.tree_util.tree_map(lambda a, p=p: a[p], c),
            n_rev=N_REV,
            n_keep=N_KEEP,
        )
        np.testing.assert_array_equal(one["samples"], r["samples"][p])
        assert one["status"] == 0 and one["accepted"] == r["accepted"][p]


def test_lengthened_segments_give_the_same_bits(lateral, batch, monkeypatch):
    c, y0, r = batch
    # Every call counts as quick, so each segment is twice the one before.
    monkeypatch.setattr(_lanes, "SEGMENT_S", 1e9)
    calls = []
    seg = _run(
        lateral, c, y0=y0, segment_tries=20, on_segment=lambda *a: calls.append(a)
    )
    _assert_same(seg, r)
    iterations = [a[2] for a in calls]
    assert iterations[:3] == [20, 60, 140]


def test_continuation_chains(lateral):
    s = [1.0, 1.2, 1.4, 0.9, 2.0]
    c = _coeffs(lateral, s)
    # point 1 fails (NaN stiffness in contact): point 2 restarts from rest
    c = eqx.tree_at(lambda c: c.K2, c, np.where(np.arange(5) == 1, np.nan, c.K2))
    chains = [[0, 1, 2], [3, 4]]
    r = _run(lateral, c, chains=chains)
    assert list(r["status"]) == [0, Status.NONFINITE, 0, 0, 0]
    # the same, point by point
    a0 = _run(lateral, _take(c, 0))
    a2 = _run(lateral, _take(c, 2))
    a3 = _run(lateral, _take(c, 3))
    a4 = _run(lateral, _take(c, 4), y0=a3["final"])
    for p, a in ((0, a0), (2, a2), (3, a3), (4, a4)):
        np.testing.assert_array_equal(r["samples"][p], a["samples"][0], err_msg=str(p))
    # chain order matters: point 4 did not start from rest
    assert not np.array_equal(
        a4["samples"][0], _run(lateral, _take(c, 4))["samples"][0]
    )


def _adaptive_lane_count(cost, n_devices):
    chains = [[p] for p in range(len(cost))]
    return lane_count(cost, n_devices, PIController.max_lanes_per_device, chains)


def test_lane_count_choice():
    cost = np.array([100.0] + [10.0] * 50)
    assert _adaptive_lane_count(cost, 1) == 8
    assert _adaptive_lane_count(cost, 2) % 2 == 0
    assert _adaptive_lane_count(np.ones(3), 2) == 4  # 2 points on one device
    assert _adaptive_lane_count(np.ones(1000), 1) == 64


def test_cost_estimate_orders_low_speeds_first(lateral):
    cost = adaptive_cost(lateral, _coeffs(lateral, [0.04, 1.0, 4.0]), 500)
    assert cost[0] > cost[1] > cost[2]


def test_cost_estimate_is_within_2x_of_the_defaults_tries(lateral):
    """The estimate sizes the lanes and drives the progress ETA: within a
    factor 2 of the default's tries at speeds across Figure 3 (the fit is
    within 30 % on its 500-revolution runs)."""
    c = _coeffs(lateral, [0.04, 0.3, 1.0, 4.0])
    r = _run(lateral, c, method=AdaptiveStep())
    ratio = (r["accepted"] + r["rejected"]) / adaptive_cost(lateral, c, N_REV)
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio


# ---------------------------------------------------------------------------
# the pair against diffrax, accuracy


@pytest.mark.parametrize("pair", sorted(PAIRS))
def test_stages_equal_diffrax_step(lateral, pair):
    c = jax.tree_util.tree_map(lambda a: a[0], _coeffs(lateral, [1.4]))
    y = jnp.array([1.1e-4, -2e-5, 0.3, 0.1])  # in contact: r > R0
    t0, h = 1e-3, 2e-4
    solver = PAIRS[pair]()
    term = diffrax.ODETerm(lateral)

    @jax.jit
    def theirs(y):
        st = solver.init(term, t0, t0 + h, y, c)
        return solver.step(term, t0, t0 + h, y, c, st, made_jump=False)[:2]

    y1, err = theirs(y)

    @jax.jit
    def ours(y):
        k0 = lateral(jnp.asarray(t0), y, c)
        step = EmbeddedPair(pair).step(lateral, c, t0, h, y, PairState(k0))
        return step.y1, step.state.k0, step.err

    z1, k1, zerr = ours(y)
    np.testing.assert_allclose(z1, y1, rtol=1e-14, atol=1e-18)
    np.testing.assert_allclose(
        zerr, err, rtol=1e-9, atol=1e-14 * float(jnp.max(jnp.abs(y)))
    )
    np.testing.assert_allclose(k1, lateral(jnp.asarray(t0 + h), z1, c), rtol=1e-14)


@pytest.fixture(scope="module")
def reference(lateral):
    """Dopri8 at rtol = atol = 1e-11, N_REV revolutions from rest."""
    method = rubjax.Reference(solver=diffrax.Dopri8(), rtol=1e-11, atol=1e-11)
    out = {}
    for s in (0.8968, 2.8463):
        sol = rubjax.simulate(
            None,
            s,
            model=lateral,
            n_rev=N_REV,
            n_keep=N_KEEP,
            method=method,
            steps_per_rev=64,
        )
        out[s] = np.asarray(sol.state)
    return out


def _error(samples, ref):
    amp = np.max(np.hypot(ref[:, 0], ref[:, 1]))
    return float(np.max(np.abs(samples[:, :2] - ref[:, :2])) / amp)


def test_converges_to_the_reference_as_rtol_falls(lateral, reference):
    c = _coeffs(lateral, [2.8463])
    errs = []
    for tol in (1e-4, 1e-6, 1e-8):
        method = AdaptiveStep(pair="tsit5", rtol=tol, atol=tol)
        errs.append(
            _error(_run(lateral, c, method=method)["samples"][0], reference[2.8463])
        )
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 1e-6


def test_default_tolerance_meets_the_gate(lateral, reference):
    r = _run(lateral, _coeffs(lateral, list(reference)))
    for p, (s, ref) in enumerate(reference.items()):
        assert _error(r["samples"][p], ref) < 1e-3, s


# ---------------------------------------------------------------------------
# inputs


def test_method_validation():
    with pytest.raises(ValueError, match="'rtol'"):
        AdaptiveStep(rtol=0.0)
    with pytest.raises(ValueError, match="'pair'"):
        AdaptiveStep(pair="rk4")
    with pytest.raises(ValueError, match="'max_steps'"):
        AdaptiveStep(max_steps=0)
    with pytest.raises(ValueError, match="'factormax'"):
        AdaptiveStep(factormax=0.5)
    d = METHOD.to_dict()
    assert d["pair"] == "tsit5" and d["rtol"] == 5e-7


def test_run_validation(lateral):
    c = _coeffs(lateral, [1.0, 2.0])
    with pytest.raises(ValueError, match="'y0'"):
        run_method(lateral, METHOD, c, n_rev=2, n_keep=1, y0=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="'chains'"):
        run_method(lateral, METHOD, c, n_rev=2, n_keep=1, chains=[[0]])
    with pytest.raises(TypeError, match="'method'"):
        run_method(lateral, rubjax.Reference(), c, n_rev=2, n_keep=1)


def test_default_keeps_the_slow_speeds_periodic():
    """Below s ~ 0.25 the Poincaré samples are picometres to nanometres; the
    default atol (1e-8 of each lane's own response, `error_scales`) resolves
    them, so the default sweep finds the period-1 response the fixed-step
    engine finds there (at a plain atol 5e-7 of 1 µm these speeds scattered
    over 40-100 distinct values)."""
    s = [0.039, 0.078]
    res = rj.sweep(over={"s": s}, model="lateral", progress=False)
    ref = rj.sweep(
        over={"s": s}, model="lateral", method=rj.FixedStep(), progress=False
    )
    np.testing.assert_array_equal(rj.distinct_values(res.y), [1, 1])
    np.testing.assert_array_equal(rj.distinct_values(ref.y), [1, 1])
