"""`StopAtSwitch`: `Switching(stop=True)`'s tries, the crossing located cheaply.

Checked against `Switching(stop=True)` itself (the general stepper it stands
for): the same crossing on the same interpolant, the same step on lanes that
cross and bit for bit the same on lanes that do not; and a short sweep of
`AdaptiveStep(events=True)` against the same sweep through `Switching`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rubjax as rj
from rubjax._methods import LaneParts
from rubjax._stepper import EmbeddedPair, StopAtSwitch, Switching
from rubjax._stepper.stop_at_switch import circle_root
from rubjax._vector_field import make_model, point_coefficients

PAIR = EmbeddedPair("tsit5")


def _crossing_steps(model_name: str):
    """A lane batch of tries, about half of them crossing r = R0: states on
    a ring around the contact circle, stepped for a tenth of a fast period."""
    model = make_model(model_name)
    p = rj.Params()
    n = 16
    c = point_coefficients(model, p, np.full(n, 1.4))
    c = jax.tree_util.tree_map(jnp.asarray, c)
    rng = np.random.default_rng(0)
    phi = rng.uniform(0, 2 * np.pi, n)
    r = float(p.R0) * (1 + rng.uniform(-0.02, 0.02, n))
    y = np.zeros((model.n_state, n))
    y[0], y[1] = r * np.cos(phi), float(p.delta) + r * np.sin(phi)
    # velocities across the circle, in and out
    v = rng.uniform(-1, 1, n) * 2e-3
    y[2], y[3] = v * np.cos(phi), v * np.sin(phi)
    y = jnp.asarray(y)
    h = 0.1 * 2 * jnp.pi / model.fastest_rate(c)
    return model, c, jnp.zeros(n), h, y


@pytest.mark.parametrize("model_name", ["lateral", "torsional"])
def test_the_step_is_switchings_stop(model_name):
    model, c, t, h, y = _crossing_steps(model_name)
    # Iterated to convergence on both sides: with the default 4 Newton
    # iterations a nearly grazing lane (index 1 here) stops 1e-10 of R0 short
    # of the circle in both, from secant guesses on different functions.
    fast = StopAtSwitch(PAIR, newton_iters=10)
    ref = Switching(PAIR, stop=True, newton_iters=10)
    state = ref.init(model, c, t, h, y)
    a = jax.jit(fast.step, static_argnums=0)(model, c, t, h, y, state)
    b = jax.jit(ref.step, static_argnums=0)(model, c, t, h, y, state)
    crossed = np.asarray(b.h_taken < h)
    assert 3 <= crossed.sum() <= len(crossed) - 3  # both kinds of lane
    np.testing.assert_array_equal(np.asarray(a.state.side), np.asarray(b.state.side))
    np.testing.assert_allclose(a.h_taken, b.h_taken, rtol=1e-12, atol=0)
    scale = np.max(np.abs(np.asarray(b.y1)), axis=1, keepdims=True) + 1e-300
    assert np.max(np.abs(np.asarray(a.y1 - b.y1)) / scale) < 1e-10
    # lanes that do not cross: the wrapped pair's step, bit for bit
    keep = ~crossed
    np.testing.assert_array_equal(np.asarray(a.y1)[:, keep], np.asarray(b.y1)[:, keep])
    np.testing.assert_array_equal(
        np.asarray(a.state.inner.k0)[:, keep], np.asarray(b.state.inner.k0)[:, keep]
    )


def test_the_root_lies_on_the_circle():
    """On crossing lanes, the interpolant's rub node at theta is at r = R0."""
    model, c, t, h, y = _crossing_steps("lateral")
    state = PAIR.init(model.on_side(model.surface(y, c) > 0), c, t, h, y)
    side = model.surface(y, c) > 0
    s = PAIR.step(model.on_side(side), c, t, h, y, state)
    cross = np.asarray((model.surface(s.y1, c) > 0) != side)
    theta = circle_root(y, s.y1, state.k0, s.state.k0, h, c.delta, c.R0, 8)
    t2, t3 = theta**2, theta**3
    yc = (
        (2 * t3 - 3 * t2 + 1) * y
        + (t3 - 2 * t2 + theta) * (h * state.k0)
        + (3 * t2 - 2 * t3) * s.y1
        + (t3 - t2) * (h * s.state.k0)
    )
    g = np.asarray(model.surface(yc, c))[cross]
    assert cross.sum() >= 3
    assert np.max(np.abs(g)) < 1e-12 * float(rj.Params().R0)


class _SwitchingStop(rj.AdaptiveStep):
    """`AdaptiveStep(events=True)` through the general `Switching(stop=True)`."""

    def lane_parts(self, model):
        parts = rj.AdaptiveStep.lane_parts(self, model)
        stepper = Switching(EmbeddedPair(self.pair), stop=True)
        return LaneParts(model, stepper, parts.controller, settle=parts.settle)


def test_a_sweep_matches_switchings_tries():
    """Three lateral speeds, 8 revolutions: the same tries to a few, and the
    samples to 1e-8 of the amplitude."""
    p, s = rj.Params(), [0.6, 1.4, 2.85]
    kw = dict(over={"s": s}, model="lateral", n_rev=8, n_keep=4, progress=False)
    a = rj.sweep(p, method=rj.AdaptiveStep(events=True), **kw).samples
    b = rj.sweep(p, method=_SwitchingStop(events=True), **kw).samples
    amp = np.max(np.abs(b[..., :2]))
    assert np.max(np.abs(a - b)[..., :2]) < 1e-8 * amp
