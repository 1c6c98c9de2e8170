"""Embedded Runge-Kutta pairs as straight-line stages, from a Butcher tableau.

diffrax's generic explicit Runge-Kutta code runs its stages in an inner loop
that suits large states; for a 4- or 6-variable rotor state on a batch of
lanes the loop costs more than the arithmetic, so the stages are written out
at trace time from the tableau's numbers (zero coefficients skipped). The
pairs are first-same-as-last: the last stage is the derivative at the new
point, carried to the next step as the stepper's state.

The tableaux are diffrax's (`diffrax.Tsit5.tableau`, `diffrax.Dopri5.tableau`),
except for the error weights of MATLAB's and Octave's `ode45`, whose embedded
fourth-order solution differs from diffrax's Dormand-Prince one (Shampine &
Reichelt 1997, `ode45.m`): the stages and the fifth-order solution are the
same, so the emulation shares every stage with the adaptive engine.
"""

from __future__ import annotations

from typing import NamedTuple

import diffrax
import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .base import AbstractStepper, Step

__all__ = ["ODE45_ERROR", "EmbeddedPair", "PairState", "Tableau", "stages"]


class Tableau(NamedTuple):
    """A first-same-as-last Butcher tableau as plain floats (static)."""

    a: tuple[tuple[float, ...], ...]  # rows of A below the diagonal, stages 2..s
    c: tuple[float, ...]  # nodes of stages 2..s (the last is 1: FSAL)
    b: tuple[float, ...]  # solution weights over the first s - 1 stages
    e: tuple[float, ...]  # error weights over all s stages


def _from_diffrax(solver: type) -> Tableau:
    tab = solver.tableau
    a = tuple(tuple(float(v) for v in np.asarray(r)) for r in tab.a_lower)
    c = tuple(float(v) for v in np.asarray(tab.c))
    b = tuple(float(v) for v in np.asarray(tab.b_sol))
    e = tuple(float(v) for v in np.asarray(tab.b_error))
    # FSAL: the last stage is evaluated at the solution (its row is b), at t + h.
    assert tab.fsal and c[-1] == 1.0 and np.allclose(a[-1], b[:-1])
    return Tableau(a, c, b[:-1], e)


#: b5 - b4 of MATLAB's and Octave's ode45 over the seven stages (`ode45.m`'s E)
ODE45_ERROR = (
    71 / 57600,
    0.0,
    -71 / 16695,
    71 / 1920,
    -17253 / 339200,
    22 / 525,
    -1 / 40,
)

#: the tableaux by name
TABLEAUX: dict[str, Tableau] = {
    "tsit5": _from_diffrax(diffrax.Tsit5),
    "dopri5": _from_diffrax(diffrax.Dopri5),
    "ode45": _from_diffrax(diffrax.Dopri5)._replace(e=ODE45_ERROR),
}


def _combo(weights, ks):
    acc = None
    for w, k in zip(weights, ks, strict=False):
        if w == 0.0:
            continue
        term = w * k
        acc = term if acc is None else acc + term
    return acc


def stages(model, tab: Tableau, c, t, h, y, k0, t_end=None):
    """The stages of one step from `(t, y)` with `k0 = f(t, y)`.

    `t_end` is the time of the last (FSAL) stage, t + h by default (MATLAB
    evaluates it at the stretched end time, Octave at its compensated sum).
    Returns `(y1, ks)`: the solution at t + h and the s stage derivatives,
    the last one f(t_end, y1).
    """
    ks = [k0]
    yi = y
    for i, row in enumerate(tab.a):
        yi = y + h * _combo(row, ks)
        if i == len(tab.a) - 1:
            ti = t + h if t_end is None else t_end
        else:
            ti = t + tab.c[i] * h
        ks.append(model(ti, yi, c))
    return yi, ks  # the FSAL stage's input is the solution


class PairState(eqx.Module):
    """An embedded pair's carry: f at the current point, and optionally the
    stages of the last step (for output by interpolation).

    Attributes:
        k0: f(t, y), `(n, *lanes)`.
        ks: the last step's s stages `(s, n, *lanes)`, or None.
    """

    k0: jnp.ndarray
    ks: jnp.ndarray | None = None


class EmbeddedPair(AbstractStepper):
    """A first-same-as-last embedded pair; `err` is h times the error weights
    applied to the stages.

    Attributes:
        name: "tsit5" (Tsitouras 5(4)), "dopri5" (Dormand-Prince 5(4)) or
            "ode45" (Dormand-Prince with MATLAB's error weights).
        keep_stages: also carry the stages of the last step (`PairState.ks`),
            for a continuous extension.
    """

    name: str = eqx.field(default="tsit5", static=True)
    keep_stages: bool = eqx.field(default=False, static=True)

    @property
    def tableau(self) -> Tableau:
        return TABLEAUX[self.name]

    def init(self, model, c, t, h, y):
        del h
        k0 = model(t, y, c)
        ks = None
        if self.keep_stages:
            ks = jnp.zeros((len(self.tableau.e), *jnp.shape(y)), y.dtype)
        return PairState(k0, ks)

    def step(self, model, c, t, h, y, state, t_end=None):
        """A step (`Step`); `t_end` the time of the last (FSAL) stage, as for
        `stages` (the ode45 controller's stretched or Kahan-summed end)."""
        y1, ks = stages(model, self.tableau, c, t, h, y, state.k0, t_end)
        err = h * _combo(self.tableau.e, ks)
        state1 = PairState(ks[-1], jnp.stack(ks) if self.keep_stages else None)
        return Step(y1, err, state1, h)
