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

import jax
import numpy as np
import pytest

import rubjax as rj
from rubjax._rotor import (
    DEFAULT_MODES,
    RubParams,
    beam_rotor,
    craig_bampton,
    fe_rotor,
)
from rubjax._rotor.model import _unbalance_vectors
from rubjax._status import Status

# The test beam rotor: 1 m shaft of 50 mm diameter, 8 elements (9 nodes, 36
# dofs), a 16.6 kg disc at mid-span (node 4), bearings at the ends; a seal
# rub at node 6 (radius 25 mm), the unbalance on the disc.
DISC = (4, 16.6, 16.6 * (3 * 0.15**2 + 0.03**2) / 12, 16.6 * 0.15**2 / 2)
BEAM = beam_rotor(
    8,
    1.0,
    0.05,
    discs=[DISC],
    bearings=[(0, 2e7, 1e4), (8, 2e7, 1e4)],
    rayleigh=(0.0, 2e-5),
)
UNBALANCE = [(4, 2e-4, 0.3)]
RUB_NODE = 6


def beam_model(n_modes=DEFAULT_MODES, **kw):
    return fe_rotor(
        *BEAM[:4],
        rub_node=RUB_NODE,
        radius=0.025,
        unbalance=UNBALANCE,
        n_modes=n_modes,
        **kw,
    )


def full_response(s, omega_ref):
    """The full 36-dof rotor's steady unbalance response: complex amplitudes."""
    M, K, C, G = BEAM[:4]
    w = s * omega_ref
    u_c, u_s = _unbalance_vectors(UNBALANCE, M.shape[0])
    A = K - w**2 * M + 1j * w * (C + w * G)
    return np.linalg.solve(A, w**2 * (u_c - 1j * u_s))


def test_constraint_modes_give_the_static_rub_response_exactly():
    M, K, C, G = BEAM[:4]
    dofs = [4 * RUB_NODE, 4 * RUB_NODE + 1]
    f = np.array([3.0, -2.0])  # N
    full = np.linalg.solve(K, _load(f))
    for n_modes in (0, 2, 10):
        red = craig_bampton(M, K, C, G, dofs, n_modes)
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
