"""The classic fourth-order Runge-Kutta method as a diffrax solver.

diffrax ships no classic RK4, the usual fixed-step workhorse for
piecewise-smooth rotordynamics. Two forms are given, both behind diffrax's
public solver interface (`init`/`step`, usable in `diffeqsolve` too):

* `RK4`: the four stages written out in straight-line code. diffrax's generic
  explicit Runge-Kutta runs its stages in an inner (checkpointed) while loop,
  which suits large states and reverse-mode memory, but for a 4- or 6-variable
  state that loop costs more than the arithmetic: a straight-line step is
  what the fixed-step engine runs (benchmarks/RESULTS.md has the numbers).
* `TableauRK4`: the same method as a Butcher tableau on diffrax's own
  `AbstractERK` machinery, kept as an independent implementation that the
  tests check `RK4` against.

Neither has an embedded error estimate, so both are for fixed steps only.
"""

from collections.abc import Callable
from typing import ClassVar

import diffrax
import jax.tree_util as jtu
import numpy as np

__all__ = ["RK4", "TableauRK4"]


def _axpy(y, a, k):
    """y + a * k over pytrees (a: scalar or per-lane array)."""
    return jtu.tree_map(lambda yi, ki: yi + a * ki, y, k)


class RK4(diffrax.AbstractSolver):
    """Classic 4th-order, 4-stage explicit Runge-Kutta (fixed steps only).

    Straight-line stages; `t0`, `t1` may be arrays broadcasting against the
    state's trailing axis (one step size per lane in the batched engine).
    Dense output is linear between steps. It has no settings (construct it
    as `RK4()`); the step size, s, is set by the caller (`FixedStep`'s
    policy in rubjax).
    """

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar[Callable[..., diffrax.LocalLinearInterpolation]] = (
        diffrax.LocalLinearInterpolation
    )

    def order(self, terms):
        del terms
        return 4

    def init(self, terms, t0, t1, y0, args):
        del terms, t0, t1, y0, args
        return None

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump
        h = t1 - t0
        half = t0 + 0.5 * h
        k1 = terms.vf(t0, y0, args)
        k2 = terms.vf(half, _axpy(y0, 0.5 * h, k1), args)
        k3 = terms.vf(half, _axpy(y0, 0.5 * h, k2), args)
        k4 = terms.vf(t1, _axpy(y0, h, k3), args)
        y1 = jtu.tree_map(
            lambda y, a, b, c, d: y + (h / 6.0) * (a + 2.0 * (b + c) + d),
            y0,
            k1,
            k2,
            k3,
            k4,
        )
        dense_info = dict(y0=y0, y1=y1)
        return y1, None, dense_info, None, diffrax.RESULTS.successful

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)


_rk4_tableau = diffrax.ButcherTableau(
    a_lower=(np.array([0.5]), np.array([0.0, 0.5]), np.array([0.0, 0.0, 1.0])),
    b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
    b_error=np.zeros(4),
    c=np.array([0.5, 0.5, 1.0]),
)


class TableauRK4(diffrax.AbstractERK):
    """Classic RK4 as a Butcher tableau on diffrax's generic ERK code."""

    tableau: ClassVar[diffrax.ButcherTableau] = _rk4_tableau
    interpolation_cls: ClassVar[
        Callable[..., diffrax.ThirdOrderHermitePolynomialInterpolation]
    ] = diffrax.ThirdOrderHermitePolynomialInterpolation.from_k

    def order(self, terms):
        del terms
        return 4
