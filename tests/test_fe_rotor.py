"""The finite-element rotor (`rubjax._rotor`): its reduction, its field on the
model contract, the paper's rotor as a special case, and its convergence in
the number of modes.

* the constraint modes represent a static force at the rub node exactly, for
  any number of modes;
* a one-node FE model built to be the paper's rotor (disc on a massless
  shaft of stiffness K1, contact stiffness K2 - K1, no gyroscopics) gives the
  lateral model's Poincaré samples through `rj.sweep` to 1e-9 of the
  clearance, with either friction law;
* a beam rotor (8 Euler-Bernoulli elements, two bearings, one disc with
  gyroscopics): its linear steady response converges to the full-matrix
  frequency-domain solution as modes are added (exact with all of them), and
  a run without contact stays on it;
* the contract: lanes, jit, both sides' fields agree on the clearance circle
  (so the cut steps carry the flow's derivative), failure codes, metadata;
* (slow) periodic orbits with rubbing: the orbit and its Floquet multipliers
  converge as modes are added, and carry their step check.
"""

from __future__ import annotations

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import rubjax as rj
from rubjax._rotor import (
    DEFAULT_MODES,
    RubParams,
    fe_rotor,
    reduce_on_rub,
)
from rubjax._rotor.example import (
    BEARINGS,
    DISC,
    MATRICES,
    RUB_NODE,
    example_rotor,
    full_response,
)
from rubjax._status import Status

# The test beam rotor (rubjax/_rotor/example.py): 36 dofs, a disc at node 4,
# bearings at the ends, a seal rub at node 6.
BEAM = MATRICES


def beam_model(n_modes=DEFAULT_MODES, bearing_nodes=BEARINGS, **kw):
    return example_rotor(n_modes, bearing_nodes, **kw)


def test_constraint_modes_give_the_static_rub_response_exactly():
    M, K, C, G = BEAM[:4]
    dofs = [4 * RUB_NODE, 4 * RUB_NODE + 1]
    f = np.array([3.0, -2.0])  # N
    full = np.linalg.solve(K, _load(f))
    for n_modes in (0, 2, 10):
        red = reduce_on_rub(M, K, C, G, dofs, n_modes)
        np.testing.assert_array_equal(red.T[dofs], np.eye(2, 2 + n_modes))
        z = np.linalg.solve(red.K, np.r_[f, np.zeros(n_modes)])
        np.testing.assert_allclose(z[:2], full[dofs], rtol=1e-10)
        np.testing.assert_allclose(
            red.T @ z, full, rtol=1e-9, atol=1e-12 * abs(full).max()
        )


def _load(f):
    q = np.zeros(BEAM.M.shape[0])
    q[[4 * RUB_NODE, 4 * RUB_NODE + 1]] = f
    return q


def jeffcott(friction):
    """The paper's rotor (Table 1) as a one-node FE model, its parameters and
    the lateral model's coefficients at s = 1.

    The node's rotations carry a small inertia and stiffness of their own:
    with no gyroscopics they are uncoupled from (x, y) and never excited, and
    with n_modes=0 they are not kept, so the state is (x, y, vx, vy).
    """
    c = jax.tree_util.tree_map(float, rj.Params().coefficients(1.0))
    M = np.diag([c.M, c.M, 0.1, 0.1])
    K = np.diag([c.K1, c.K1, 1e3, 1e3])
    C = np.diag([c.Cl, c.Cl, 0.0, 0.0])
    model = fe_rotor(
        M,
        K,
        C,
        rub_node=0,
        radius=c.a,
        # the lateral model's unbalance phase lags: psi = Omega t - alpha
        unbalance=[(0, c.me, -c.alpha)],
        n_modes=0,
        # s means what it means for the paper's rotor: Omega = s Omega2 Omega_y
        omega_ref=c.Omega,
        friction=friction,
    )
    params = RubParams(
        clearance=c.R0, contact_stiffness=c.K2 - c.K1, mu=c.mu, delta=c.delta
    )
    return model, params, c


@pytest.mark.parametrize(
    "friction", ["printed", pytest.param("consistent", marks=pytest.mark.slow)]
)
def test_the_papers_rotor_as_an_fe_model_gives_the_lateral_models_samples(friction):
    model, params, c = jeffcott(friction)
    assert model.state_names == rj.Lateral.state_names
    speeds = np.array([1.4, 3.85])  # period 1 and chaos in Figure 3
    kw = dict(n_rev=150, n_keep=10, method=rj.FixedStep(), progress=False)
    fe = rj.sweep(params, {"s": speeds}, model=model, **kw)
    lat = rj.sweep(None, {"s": speeds}, model="lateral", equations=friction, **kw)
    assert np.all(fe.status == Status.OK)
    assert np.any(np.hypot(lat.x, lat.y - c.delta) > c.R0)  # the runs rub
    np.testing.assert_array_equal(fe.status, lat.status)
    for name in ("x", "y"):
        err = np.max(np.abs(fe.component(name) - lat.component(name)))
        assert err < 1e-9 * c.R0, (name, err / c.R0)


def linear_amplitudes(model, s):
    """The reduced model's steady linear response, complex, on all dofs."""
    u = np.asarray(model.linear_state(RubParams(), s))
    w = s * model.omega_ref
    T, nz = np.asarray(model.T), model.n_coord
    return T @ u[:nz] - 1j * (T @ u[nz:]) / w


@pytest.mark.parametrize("s", [0.8, 1.7, 3.0])
def test_the_linear_response_converges_to_the_full_systems(s):
    """Without the stator, the reduced rotor's unbalance response at the rub
    and disc nodes against the full 36-dof frequency-domain solution: within
    1e-5 with the default modes, and exact (round-off) with all of them;
    without the bearings' static shapes the same modes give only 1e-3."""
    nodes = [4 * RUB_NODE, 4 * RUB_NODE + 1, 4 * DISC[0], 4 * DISC[0] + 1]
    errors = {}
    for n_modes in (0, 2, DEFAULT_MODES, 16, None):
        model = beam_model(n_modes)
        X = full_response(s, model.omega_ref)
        Q = linear_amplitudes(model, s)
        errors[n_modes] = np.max(np.abs(Q[nodes] - X[nodes])) / np.max(np.abs(X[nodes]))
    assert errors[None] < 1e-11, errors
    assert errors[DEFAULT_MODES] < 1e-5, errors
    assert errors[16] < errors[DEFAULT_MODES] < errors[0], errors
    model = beam_model(bearing_nodes=())
    X = full_response(s, model.omega_ref)
    bare = np.max(np.abs(linear_amplitudes(model, s)[nodes] - X[nodes]))
    assert 1e-4 < bare / np.max(np.abs(X[nodes])) < 1e-3


def test_a_run_without_contact_stays_on_the_linear_response():
    """The time-domain field against the frequency-domain solution: started on
    the linear steady state (the stator out of reach), the Poincaré samples
    stay on it to the fixed step's accuracy, and the full dofs (the disc's
    too) follow from `displacements`."""
    model = beam_model()
    params = RubParams(clearance=1e-2)
    s = 1.7
    u0 = model.linear_state(params, s)
    sol = rj.simulate(params, s, model=model, n_rev=4, n_keep=2, y0=u0)
    assert sol.status == Status.OK
    np.testing.assert_allclose(
        sol.state,
        np.broadcast_to(u0, sol.state.shape),
        rtol=0,
        atol=1e-6 * np.max(np.abs(u0[:2])),
    )
    X = full_response(s, model.omega_ref)
    q = np.asarray(model.displacements(sol.state[-1]))
    disc = [4 * DISC[0], 4 * DISC[0] + 1]
    np.testing.assert_allclose(q[disc], X[disc].real, atol=1e-3 * np.abs(X[disc]).max())


def test_the_field_on_lanes_jit_and_the_switching_surface():
    """The contract: a lane batch (n_state, B) gives each lane's field, both
    sides' fields agree on the clearance circle
    (so cut steps carry the flow's derivative: no saltation), the surface is
    the distance from the stator centre less the clearance, a blow-up and a
    NaN are failures, and the metadata is JSON."""
    model = beam_model(2)
    params = RubParams(clearance=1e-5, contact_stiffness=1e7, mu=0.3, delta=2e-6)
    c = model.coefficients(params, 1.1)
    rng = np.random.default_rng(0)
    n = model.n_state
    u = 1e-5 * rng.standard_normal((n, 5))
    u[model.n_coord :] *= 300.0
    cl = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (5,)), c)
    # one program per shape, not op by op
    field = eqx.filter_jit(lambda t, u, c: model(t, u, c))
    batch = np.asarray(field(0.3e-3, u, cl))
    for j in range(5):
        one = np.asarray(field(0.3e-3, u[:, j], c))
        np.testing.assert_allclose(batch[:, j], one, rtol=1e-14, atol=1e-30)
    # Put every lane on the surface: r = R0 around (0, delta).
    angle = rng.uniform(0, 2 * np.pi, 5)
    u[0], u[1] = 1e-5 * np.cos(angle), 2e-6 + 1e-5 * np.sin(angle)
    np.testing.assert_allclose(model.surface(u, cl), 0.0, atol=1e-20)
    on_side = eqx.filter_jit(lambda t, u, c, side: model.field(t, u, c, side))
    inside = np.asarray(on_side(0.0, u, cl, jnp.zeros(5, bool)))
    touching = np.asarray(on_side(0.0, u, cl, jnp.ones(5, bool)))
    np.testing.assert_allclose(touching, inside, rtol=1e-12, atol=0)
    u[0, 0], u[1, 1] = np.nan, 1.0
    codes = np.asarray(eqx.filter_jit(lambda u, c: model.failure(u, c))(u, cl))
    assert list(codes[:3]) == [Status.NONFINITE, Status.DIVERGED, Status.OK]
    meta = json.loads(json.dumps(model.to_dict()))
    assert meta["name"] == "fe_rotor" and meta["n_coord"] == model.n_coord
    assert beam_model(4).to_dict()["fingerprint"] != meta["fingerprint"]


def test_the_contact_force_pushes_back_and_friction_opposes_the_slip():
    """At the rub node the stator's force is k_c (r - R0) along -n in contact,
    zero out of it, and its tangential part mu times that against the contact
    point's slip (consistent) or along the spin (printed)."""
    params = RubParams(clearance=1e-5, contact_stiffness=1e7, mu=0.2)
    for friction, sign in (("consistent", -1.0), ("printed", 1.0)):
        model = beam_model(0, friction=friction)
        c = model.coefficients(params, 1.0)
        u = np.zeros(model.n_state)
        u[0] = 1.2e-5  # 2 µm in along +x: n = (1, 0), t = (0, 1)
        fx, fy = model.rub_force(jnp.asarray(u), c)
        assert np.isclose(float(fx), -1e7 * 2e-6, rtol=1e-12)
        assert np.isclose(float(fy), sign * 0.2 * 1e7 * 2e-6, rtol=1e-9)
        u[0] = 0.9e-5
        assert model.rub_force(jnp.asarray(u), c) == (0.0, 0.0)


@pytest.mark.slow
def test_a_rubbing_orbits_multipliers_converge_in_the_modes():
    """A period-1 orbit of the beam rotor rubbing on an off-centre seal (in
    contact over part of each revolution): Newton shooting through the cut
    steps converges with any number of modes, the default's multipliers pass
    their step check and lie within 1e-4 of those with 8 modes (measured
    4.4e-5; 2 modes: 1.3e-3), and so does the orbit (3e-5). About 90 s
    on 2 cores: three orbits of 10 to 16 coordinates at 430-1430 steps per
    revolution (16 per period of the fastest shape)."""
    params = RubParams(clearance=10e-6, contact_stiffness=1e7, mu=0.05, delta=4e-6)
    s = 0.8
    orbits = {}
    for n_modes in (2, DEFAULT_MODES, 8):
        model = beam_model(n_modes)
        default = n_modes == DEFAULT_MODES
        orbits[n_modes] = rj.periodic_orbit(
            params,
            s,
            model=model,
            y0=model.linear_state(params, s),
            period=1,
            steps_per_period=16,
            record=default,
            check_steps=default,
        )
        assert orbits[n_modes].converged
        if default:
            # The orbit enters and leaves contact: the steps were cut there.
            g = np.asarray(
                model.surface(
                    jnp.asarray(orbits[n_modes].orbit).T,
                    model.coefficients(params, s),
                )
            )
            assert g.min() < 0.0 < g.max()

    def dominant(orbit):
        m = np.asarray(orbit.multipliers())
        return m[np.argsort(-np.abs(m), kind="stable")][:4]

    ref = dominant(orbits[8])
    change = np.max(np.abs(dominant(orbits[DEFAULT_MODES]) - ref))
    assert change < 1e-4
    assert np.max(np.abs(dominant(orbits[2]) - ref)) > 5 * change
    assert orbits[DEFAULT_MODES].step_check.change < 1e-6
    rub = np.asarray(orbits[8].state[:2])
    moved = np.asarray(orbits[DEFAULT_MODES].state[:2]) - rub
    assert np.max(np.abs(moved)) < 1e-4 * np.max(np.abs(rub))


def test_the_default_adaptive_sweep_runs_the_fe_model():
    """`rj.sweep`'s default method (per-lane error control) takes the FE
    model as it is: on the paper's rotor it agrees with the lateral model's
    adaptive sweep to the tolerance (the two models' error scales differ, so
    not to the bit: measured 3.6e-7 of the clearance)."""
    model, params, c = jeffcott("printed")
    speeds = np.array([1.4, 3.85])
    kw = dict(n_rev=150, n_keep=10, progress=False)
    fe = rj.sweep(params, {"s": speeds}, model=model, **kw)
    lat = rj.sweep(None, {"s": speeds}, model="lateral", **kw)
    assert np.all(fe.status == Status.OK)
    assert np.max(np.abs(fe.y - lat.y)) < 1e-5 * c.R0


def test_rest_is_an_equilibrium_with_a_preloaded_stator_and_smooth_contact():
    """With the stator centre beyond the clearance (delta > R0: pressed on
    at rest) and no friction, rest is an equilibrium: the normal force there
    is subtracted, as in the rotor models; the same with the smooth law."""
    params = RubParams(clearance=1e-5, contact_stiffness=1e7, mu=0.0, delta=1.5e-5)
    for contact in (rj.Switched(), rj.Smooth(width=1e-7)):
        model = beam_model(2, contact=contact)
        assert model.switches() == isinstance(contact, rj.Switched)
        c = model.coefficients(params, 1.0)
        u = jnp.zeros(model.n_state)
        # At t with Omega t = pi/2 the unbalance force is along +-y; take
        # the unbalance out to see the contact alone.
        c = eqx.tree_at(lambda k: k.unbalance, c, jnp.asarray(0.0))
        np.testing.assert_array_equal(np.asarray(model(0.0, u, c)), 0.0)
        assert float(model.surface(u, c)) == pytest.approx(5e-6)


def test_error_scales_follow_each_lanes_linear_response():
    """The adaptive engine's per-lane scales: the rub node's linear unbalance
    response, capped at 1 µm and floored, as in the rotor models; on the
    paper's rotor they are the lateral model's to round-off."""
    model, params, _ = jeffcott("printed")
    s = jnp.asarray([0.05, 0.3, 1.4])
    ours = np.asarray(model.error_scales(model.coefficients(params, s)))
    theirs = np.asarray(rj.Lateral().error_scales(rj.Params().coefficients(s)))
    np.testing.assert_allclose(ours, theirs, rtol=1e-14)
    assert ours[0, 0] < ours[0, 1] < ours[0, 2] == 1e-6


def test_the_beam_rotors_forward_whirl_stiffens_with_speed():
    """The disc's gyroscopic sign (`beam_rotor`): of the second mode pair
    (the disc tilting), the forward whirl (x leading y by a quarter period)
    rises with the speed and the backward whirl falls."""
    M, K, G = BEAM.M, BEAM.K, BEAM.G
    n = len(M)

    def second_pair(omega):
        A = np.block(
            [
                [np.zeros((n, n)), np.eye(n)],
                [-np.linalg.solve(M, K), -np.linalg.solve(M, omega * G)],
            ]
        )
        lam, vec = np.linalg.eig(A)
        up = np.imag(lam) > 0
        lam, vec = lam[up], vec[:, up]
        order = np.argsort(lam.imag)[2:4]
        # forward: y = -i x at a node off mid-span (node 2)
        forward = [np.real(1j * vec[9, j] / vec[8, j]) > 0 for j in order]
        return {f: w for f, w in zip(forward, lam[order].imag, strict=True)}

    # At rest the pair is one double frequency (either whirl).
    rest = np.sqrt(scipy.linalg.eigh(K, M, eigvals_only=True)[2])
    fast = second_pair(3000.0)
    assert fast[True] > 1.2 * rest and fast[False] < 0.8 * rest
