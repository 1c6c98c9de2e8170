"""Shooting on lanes with forward tangents (`rubjax._attractors.lane_newton`).

Checked against independent code paths: each lane's orbit and Floquet
multipliers against `periodic_orbit` at that speed alone (a host Newton loop
around `jax.jacfwd` of the two-level RK4 loop), and the orbit's parameter
derivative from the implicit function theorem against central finite
differences of whole shooting solves. Three speeds on a four-variable state,
so that a lane axis mixed up with the state axis cannot pass.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rubjax as rj
from rubjax._attractors.lane_newton import lane_warmup, shoot_lanes
from rubjax._attractors.shooting import periodic_orbit
from rubjax._vector_field import make_model

#: many orbits and their sensitivities by Newton shooting, with step checks
pytestmark = pytest.mark.slow

CONTACT = rj.Smooth(width=5e-8)
TRUE = rj.Params(mu=0.5, beta=0.04)
SPEEDS = np.array([0.8, 1.0, 1.2])  # period-1 with contact at all three
N_STEPS = 160


def _coefficients(model, mu):
    return model.coefficients(TRUE.replace(mu=mu), jnp.asarray(SPEEDS))


@pytest.fixture(scope="module")
def lateral():
    model = make_model("lateral", CONTACT)
    c = _coefficients(model, TRUE.mu)
    start = jnp.zeros((model.n_state, SPEEDS.size))
    y, ends = lane_warmup(model, c, start, N_STEPS, 150, 4)
    return model, c, y, np.asarray(ends)


def test_lanes_match_single_orbits(lateral):
    model, c, y, _ = lateral
    shot = shoot_lanes(model, c, None, y, N_STEPS, 1)
    assert bool(jnp.all(shot.ok))
    for lane, s in enumerate(SPEEDS):
        po = periodic_orbit(
            TRUE,
            s,
            contact=CONTACT,
            period=1,
            y0=y[:, lane],
            steps_per_rev=N_STEPS,
            model="lateral",
        )
        scale = float(np.max(np.abs(po.state[:2])))
        # Both solve the same discrete map to 1e-10 of the 1 µm scale (1e-16 m);
        # 1e-9 of the amplitude (~1e-14 m) is far above that and far below
        # any wrong axis or wrong time.
        np.testing.assert_allclose(
            shot.state[:, lane][:2], po.state[:2], rtol=0, atol=1e-9 * scale
        )
        np.testing.assert_allclose(
            shot.orbit[:, :2, lane], po.orbit[:, :2], rtol=0, atol=1e-9 * scale
        )
        # The multipliers (0.86 in modulus here) from the monodromy that comes
        # with the tangent pass, against Newton's last Jacobian there.
        mult = np.linalg.eigvals(np.asarray(shot.monodromy[lane]))
        got = np.sort_complex(mult)
        want = np.sort_complex(np.asarray(po.multipliers()))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-8)


def test_parameter_derivative_matches_finite_differences(lateral):
    model, c, y, _ = lateral
    mu = float(TRUE.mu)
    dc = jax.jvp(lambda m: _coefficients(model, m), (jnp.asarray(mu),), (1.0,))[1]
    tangents = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], dc)
    shot = shoot_lanes(model, c, tangents, y, N_STEPS, 1)
    h = 1e-4 * mu
    up = shoot_lanes(model, _coefficients(model, mu + h), None, y, N_STEPS, 1)
    down = shoot_lanes(model, _coefficients(model, mu - h), None, y, N_STEPS, 1)
    fd = (np.asarray(up.orbit) - np.asarray(down.orbit)) / (2 * h)
    got = np.asarray(shot.d_orbit[0])
    # Central differences: truncation O(h^2) ~ 1e-8 relative, and the Newton
    # tolerance (1e-16 m) over 2h = 1e-4 adds ~1e-12 m per unit mu against
    # derivatives of ~1e-6 m: 1e-5 of the largest derivative is a real check.
    for lane in range(SPEEDS.size):
        size = np.max(np.abs(fd[:, :2, lane]))
        np.testing.assert_allclose(
            got[:, :2, lane], fd[:, :2, lane], rtol=0, atol=1e-5 * size
        )
    np.testing.assert_allclose(
        shot.d_samples[0], shot.d_orbit[0][N_STEPS - 1 :: N_STEPS], rtol=0, atol=0
    )


def test_warmup_ends_are_revolution_ends(lateral):
    _, _, _, ends = lateral
    # After 150 revolutions the period-1 orbit repeats to well under 1e-6 of
    # its size (multiplier 0.86: 0.86^150 ~ 1e-10).
    size = np.max(np.abs(ends[:, :2]))
    assert np.max(np.abs(ends[1:, :2] - ends[:-1, :2])) < 1e-6 * size


def test_failed_lane_is_reported_not_returned(lateral):
    model, c, y, _ = lateral
    bad = y.at[:, 1].set(jnp.nan)
    shot = shoot_lanes(model, c, None, bad, N_STEPS, 1)
    assert list(np.asarray(shot.ok)) == [True, False, True]
