"""The classic fourth-order Runge-Kutta method as a diffrax solver.

diffrax ships no classic RK4; it is the usual fixed-step workhorse for
piecewise-smooth rotordynamics, so it is given here as a Butcher tableau on
diffrax's own explicit Runge-Kutta machinery. It has no embedded error
estimate (`b_error` is zero), so it is for fixed steps only.
"""

from collections.abc import Callable
from typing import ClassVar

import diffrax
import numpy as np

__all__ = ["RK4"]

_rk4_tableau = diffrax.ButcherTableau(
    a_lower=(np.array([0.5]), np.array([0.0, 0.5]), np.array([0.0, 0.0, 1.0])),
    b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
    b_error=np.zeros(4),
    c=np.array([0.5, 0.5, 1.0]),
)


class RK4(diffrax.AbstractERK):
    """Classic 4th-order, 4-stage explicit Runge-Kutta (fixed steps only)."""

    tableau: ClassVar[diffrax.ButcherTableau] = _rk4_tableau
    interpolation_cls: ClassVar[
        Callable[..., diffrax.ThirdOrderHermitePolynomialInterpolation]
    ] = diffrax.ThirdOrderHermitePolynomialInterpolation.from_k

    def order(self, terms):
        del terms
        return 4
