"""jit, vmap and grad through simulate.

Short runs (50-60 revolutions) at s = 1.4 (period-1 with Table 1); the step
count is given explicitly because s, beta and rts may be traced.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rubjax import Params, fixed_step_count, simulate

S = 1.4
N_REV, N_KEEP = 50, 5


@pytest.fixture(scope="module")
def n_steps(table1):
    # Steps for the slowest speed of the vmapped batch below (the most needed).
    return fixed_step_count(table1, np.array([S, 2.0, 2.85]))


def _y(params, s, n_steps, model="torsional", **kw):
    return simulate(
        params, s, model=model, n_rev=N_REV, n_keep=N_KEEP, steps_per_rev=n_steps, **kw
    ).y


def test_jit_matches_eager(table1, n_steps, amplitude):
    f = jax.jit(lambda s, mu: _y(table1.replace(mu=mu), s, n_steps))
    eager = np.asarray(_y(table1, S, n_steps))
    # Same arithmetic in one compiled graph; allow rounding only.
    np.testing.assert_allclose(
        np.asarray(f(S, 0.5)), eager, rtol=0, atol=1e-12 * amplitude(eager)
    )


def test_traced_speed_needs_explicit_steps(table1):
    with pytest.raises(ValueError, match="pass steps_per_rev=N explicitly"):
        jax.jit(lambda s: simulate(table1, s, n_rev=5, n_keep=1).y)(S)


def test_vmap_over_speed_matches_loop(table1, n_steps, amplitude):
    s_values = jnp.array([S, 2.0, 2.85])
    batched = np.asarray(jax.vmap(lambda s: _y(table1, s, n_steps))(s_values))
    assert batched.shape == (3, N_KEEP)
    for i, s in enumerate(np.asarray(s_values)):
        single = np.asarray(_y(table1, float(s), n_steps))
        np.testing.assert_allclose(
            batched[i], single, rtol=0, atol=1e-12 * amplitude(single)
        )


def test_vmap_over_mu_matches_loop(table1, n_steps, amplitude):
    mus = jnp.array([0.0, 0.2, 0.5, 0.8])
    batched = np.asarray(
        jax.vmap(lambda mu: _y(table1.replace(mu=mu), S, n_steps))(mus)
    )
    for i, mu in enumerate(np.asarray(mus)):
        single = np.asarray(_y(table1.replace(mu=float(mu)), S, n_steps))
        np.testing.assert_allclose(
            batched[i], single, rtol=0, atol=1e-12 * amplitude(single)
        )
    # Friction matters: the batch members differ (by > 1e-3 of the amplitude).
    assert np.max(np.abs(batched[0] - batched[-1])) > 1e-3 * amplitude(batched[0])


def test_vmap_over_batched_params_pytree(table1, n_steps, amplitude):
    """A Params whose fields carry a batch axis, mapped with a pytree in_axes."""
    mus = jnp.array([0.1, 0.5])
    rts = jnp.array([0.5, 2.0])
    batch = Params(mu=mus, rts=rts)
    in_axes = jax.tree_util.tree_map(lambda _: None, table1)
    in_axes = eqx.tree_at(
        lambda p: (p.mu, p.rts), in_axes, (0, 0), is_leaf=lambda x: x is None
    )
    # rts changes omega_t; the step count must cover the stiffest member.
    n = max(n_steps, fixed_step_count(batch, S))
    batched = np.asarray(jax.vmap(lambda p: _y(p, S, n), in_axes=(in_axes,))(batch))
    for i in range(2):
        single = np.asarray(_y(Params(mu=float(mus[i]), rts=float(rts[i])), S, n))
        np.testing.assert_allclose(
            batched[i], single, rtol=0, atol=1e-12 * amplitude(single)
        )


@pytest.mark.slow
def test_grad_matches_finite_differences(table1):
    """d mean(y) / d mu and d mean(y) / d beta, smooth contact, torsional model.

    60 revolutions at s = 1.4 (beta also moves Omega = s Omega2 Omega_y, and the
    step count is held fixed). Central differences with relative steps 1e-4
    for mu and 1e-5 for beta: their truncation error falls as h^2 (measured for
    beta: 2.0e-3 at 1e-3, 7.4e-6 at 1e-4, 6.2e-8 at 1e-5), and at these steps
    the measured disagreement is 6.8e-9 (mu) and 6.2e-8 (beta); tolerance 1e-6.
    """
    n = fixed_step_count(table1, S)

    def f(mu, beta):
        p = table1.replace(mu=mu, beta=beta)
        sol = simulate(p, S, contact="smooth", n_rev=60, n_keep=10, steps_per_rev=n)
        return jnp.mean(sol.y)

    mu0, beta0 = 0.5, 0.04
    g_mu, g_beta = jax.jit(jax.grad(f, argnums=(0, 1)))(mu0, beta0)
    fj = jax.jit(f)
    h_mu, h_beta = 1e-4 * mu0, 1e-5 * beta0
    fd_mu = (fj(mu0 + h_mu, beta0) - fj(mu0 - h_mu, beta0)) / (2 * h_mu)
    fd_beta = (fj(mu0, beta0 + h_beta) - fj(mu0, beta0 - h_beta)) / (2 * h_beta)
    assert np.isfinite(g_mu) and np.isfinite(g_beta) and g_mu != 0 and g_beta != 0
    assert float(g_mu) == pytest.approx(float(fd_mu), rel=1e-6)
    assert float(g_beta) == pytest.approx(float(fd_beta), rel=1e-6)
