"""A float64 sine and cosine that XLA:CPU vectorises.

XLA's float64 `sin` and `cos` on CPU are scalar calls per element: in the
torsional vector field they take about 45 of the 61 ns one evaluation costs
per lane. `sincos` computes both from one range reduction and two short
polynomials, all plain multiply-adds and selects, which XLA fuses into the
vector field's loop body and runs on SIMD lanes.

Method (the classic one of fdlibm / Cody & Waite):

* reduction: k = round(x * 2/pi), y = x - k pi/2 with pi/2 split into a
  33-bit head (k * head is exact for |k| < 2**20), a 33-bit second part and
  a tail, subtracted with a compensated step, so y keeps full precision even
  where x is close to a multiple of pi/2;
* kernels on |y| <= pi/4: the minimax polynomials of fdlibm's `__kernel_sin`
  (degree 13) and `__kernel_cos` (degree 14), whose own error is below
  2**-58;
* the quadrant k mod 4 picks and signs the two results.

Accuracy: within about 1 ulp of the correctly rounded value for
|x| <= `SINCOS_RANGE` (tested against NumPy in `tests/test_sincos.py`); the
drive angle of the rotor models is Omega t + theta - alpha with t the time
since the start of the current revolution, a few radians, and `simulate`'s
reference solver (t from 0 to n_rev T) stays in range up to 250,000
revolutions. Beyond the range the reduction loses digits gradually (the
head product is no longer exact).

Derivatives are defined analytically (d sin = cos dx, d cos = -sin dx), so
forward and reverse mode, to any order, see the exact functions, not the
polynomials' rounding.

Non-float64 inputs (float32 runs) fall back to `jnp.sin` / `jnp.cos`: the
constants here are float64 ones.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

__all__ = ["SINCOS_RANGE", "sincos"]

#: |x| up to which the reduction is exact (k * pi/2's head has 33 bits)
SINCOS_RANGE = 2.0**20 * 1.5707963267948966

_TWO_OVER_PI = 6.36619772367581382433e-01
# pi/2 = _P1 + _P2 + _P2T: _P1 and _P2 have 33 significant bits each.
_P1 = 1.57079632673412561417e00
_P2 = 6.07710050630396597660e-11
_P2T = 2.02226624879595063154e-21

# fdlibm's __kernel_sin: sin y ~ y + y^3 (S1 + z S2 + ... + z^5 S6), z = y^2
_S = (
    -1.66666666666666324348e-01,
    8.33333333332248946124e-03,
    -1.98412698298579493134e-04,
    2.75573137070700676789e-06,
    -2.50507602534068634195e-08,
    1.58969099521155010221e-10,
)
# fdlibm's __kernel_cos: cos y ~ 1 - z/2 + z^2 (C1 + z C2 + ... + z^5 C6)
_C = (
    4.16666666666666019037e-02,
    -1.38888888888741095749e-03,
    2.48015872894767294178e-05,
    -2.75573143513906633035e-07,
    2.08757232129817482790e-09,
    -1.13596475577881948265e-11,
)


def _horner(z, coeffs):
    acc = coeffs[-1]
    for a in reversed(coeffs[:-1]):
        acc = a + z * acc
    return acc


def _sincos_f64(x):
    k = jnp.round(x * _TWO_OVER_PI)
    # Compensated subtraction of k pi/2 (fdlibm's second reduction stage):
    # t is exact, and w carries what r = t - k _P2 rounded away.
    t = x - k * _P1
    w = k * _P2
    r = t - w
    w = k * _P2T - ((t - r) - w)
    y = r - w
    z = y * y
    s = y + (y * z) * _horner(z, _S)
    hz = 0.5 * z
    one_minus = 1.0 - hz
    # fdlibm's split of 1 - z/2: what the subtraction rounds away comes back.
    c = one_minus + (((1.0 - one_minus) - hz) + (z * z) * _horner(z, _C))
    q = k - 4.0 * jnp.floor(0.25 * k)  # the quadrant, 0..3
    odd = (q == 1.0) | (q == 3.0)
    sin_x = jnp.where(odd, c, s)
    cos_x = jnp.where(odd, s, c)
    sin_x = jnp.where(q >= 2.0, -sin_x, sin_x)
    cos_x = jnp.where((q == 1.0) | (q == 2.0), -cos_x, cos_x)
    return sin_x, cos_x


@jax.custom_jvp
def sincos(x: Float[Array, "*shape"]) -> tuple[Float[Array, "*shape"], ...]:
    """`(sin x, cos x)` of an array of angles in rad, elementwise (see the module)."""
    x = jnp.asarray(x)
    if x.dtype != jnp.float64:
        return jnp.sin(x), jnp.cos(x)
    return _sincos_f64(x)


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = sincos(x)
    return (s, c), (c * dx, -s * dx)
