"""The vectorised float64 sine/cosine of the vector field against NumPy's.

NumPy's `sin`/`cos` are accurate to within an ulp; `rubjax._sincos.sincos`
is held to the same class: at most 1 ulp from NumPy's value (both may
round the other way), measured in units of the spacing at the result.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rubjax  # noqa: F401  (float64 on)
from rubjax._sincos import SINCOS_RANGE, sincos

_jit = jax.jit(sincos)


def _ulps(got, want):
    # Spacing at the larger of the two, and at least that of 2**-60 (below
    # it an absolute error of 1e-18 next to a zero of sin is no concern).
    scale = np.spacing(np.maximum(np.abs(want), 2.0**-60))
    return np.abs(np.asarray(got) - want) / scale


@pytest.mark.parametrize(
    "lo, hi",
    [
        (-2 * np.pi, 4 * np.pi),  # one revolution's drive angle, with margin
        (-10.0, 500 * 2 * np.pi + 10),  # 500 revolutions on one clock
        (-SINCOS_RANGE, SINCOS_RANGE),  # the documented range
    ],
)
def test_within_an_ulp_of_numpy(lo, hi):
    x = np.random.default_rng(7).uniform(lo, hi, 400_000)
    s, c = _jit(x)
    assert _ulps(s, np.sin(x)).max() <= 1.0
    assert _ulps(c, np.cos(x)).max() <= 1.0


def test_near_multiples_of_half_pi():
    # Where the reduction cancels most: k pi/2 and its neighbours.
    k = np.arange(-4000, 4001)
    x = np.concatenate([k * (np.pi / 2), np.nextafter(k * (np.pi / 2), np.inf)])
    s, c = _jit(x)
    assert np.abs(np.asarray(s) - np.sin(x)).max() <= 2.0**-60
    assert np.abs(np.asarray(c) - np.cos(x)).max() <= 2.0**-60


def test_derivatives_are_the_exact_functions():
    x = jnp.linspace(-7.0, 7.0, 101)
    ds = jax.vmap(jax.grad(lambda v: sincos(v)[0]))(x)
    dc = jax.vmap(jax.grad(lambda v: sincos(v)[1]))(x)
    d2s = jax.vmap(jax.grad(jax.grad(lambda v: sincos(v)[0])))(x)
    np.testing.assert_allclose(ds, np.cos(x), rtol=0, atol=2e-16)
    np.testing.assert_allclose(dc, -np.sin(x), rtol=0, atol=2e-16)
    np.testing.assert_allclose(d2s, -np.sin(x), rtol=0, atol=2e-16)
    _, t = jax.jvp(sincos, (x,), (2.0 * jnp.ones_like(x),))
    np.testing.assert_allclose(t[0], 2 * np.cos(x), rtol=0, atol=5e-16)


def test_float32_uses_the_library_functions():
    x = np.linspace(-3, 3, 11, dtype=np.float32)
    s, c = sincos(jnp.asarray(x))
    assert s.dtype == jnp.float32
    np.testing.assert_array_equal(s, jnp.sin(x))
    np.testing.assert_array_equal(c, jnp.cos(x))


def test_lowers_without_a_library_call():
    """The point of the function: no scalar `sin`/`cos` left in the program."""
    hlo = jax.jit(sincos).lower(jnp.zeros(64)).as_text()
    assert "sine" not in hlo and "cosine" not in hlo
