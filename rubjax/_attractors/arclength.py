"""One branch's fixed-point problem for pseudo-arclength continuation.

`_Problem` is the period-k fixed-point problem in the scaled unknowns
X = (z, p / p_scale) of `rubjax._attractors.continuation`: its residual and
Jacobian from one compiled program (`shooting.map_and_jacobian`), the Newton
corrector on F(X) = 0 with the arclength condition, and the unit tangent of a
corrected point. `_Point` is a corrected point with its monodromy, Floquet
multipliers and contact profile; `_first_point` starts a branch.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from .._vector_field import AbstractSwitchedModel
from .grazing import contact_profile
from .shooting import ShootingError, map_and_jacobian, sorted_eigvals

#: nothing public: `_Problem`, `_Point` and `_first_point` serve the continuation
#: modules beside this one (`continuation`, `bifurcations`, `bifset`)
__all__: list[str] = []


@dataclasses.dataclass
class _Point:
    X: np.ndarray  # (n + 1,) scaled unknowns
    t: np.ndarray  # (n + 1,) unit tangent
    mono: np.ndarray  # (n, n) scaled monodromy
    ends: np.ndarray  # (k, n) SI
    mult: np.ndarray  # (n,) complex
    crossings: int = 0  # crossings of the contact switch per period
    graze: float = math.nan  # g at the orbit's extremum nearest zero, m


class _Problem:
    """The fixed-point problem of one period, with its compiled Jacobian."""

    def __init__(self, model, params, s, param, p_scale, scale, n_steps, k, tol, tol_p):
        self.model, self.params, self.param = model, params, param
        self.s = jnp.asarray(s, dtype=float)
        self.p_scale, self.scale, self.n_steps, self.k = p_scale, scale, n_steps, k
        self.n = int(scale.shape[0])
        self.tol, self.tol_p = tol, tol_p
        self.switches = isinstance(model, AbstractSwitchedModel) and model.switches()

    def _args(self, X):
        return (
            self.model,
            self.params,
            self.s,
            self.param,
            jnp.asarray(X[:-1]),
            jnp.asarray(X[-1] * self.p_scale),
            self.scale,
            self.n_steps,
            self.k,
        )

    def contact(self, X) -> tuple[int, float]:
        """(crossings per period, graze value) of the orbit at X."""
        if not self.switches:
            return 0, math.nan
        crossings, graze = contact_profile(*self._args(X))
        return int(crossings), float(graze)

    def eval(self, X):
        phi, jac, ends = map_and_jacobian(*self._args(X))
        jac = np.array(jac)
        jac[:, -1] *= self.p_scale
        F = np.asarray(phi) - X[:-1]
        mono = jac[:, :-1].copy()
        jac[:, :-1] -= np.eye(self.n)
        return F, jac, mono, np.asarray(ends)

    def correct(self, Xp, t_ref, X_ref, ds, max_iter=12):
        """Newton on F = 0, t_ref . (X - X_ref) = ds from Xp; (point, iters) or None."""
        X = np.array(Xp, dtype=float)
        for it in range(1, max_iter + 1):
            F, J, _, _ = self.eval(X)
            if not np.all(np.isfinite(F)) or not np.all(np.isfinite(J)):
                return None
            H = np.append(F, t_ref @ (X - X_ref) - ds)
            A = np.vstack([J, t_ref])
            try:
                dX = np.linalg.solve(A, -H)
            except np.linalg.LinAlgError:
                return None
            X = X + dX
            if np.max(np.abs(dX)) < self.tol * (1.0 + np.max(np.abs(X))):
                return self.point(X, t_ref), it
        return None

    def point(self, X, t_ref):
        F, J, mono, ends = self.eval(X)
        if np.max(np.abs(F)) > 1e-6:
            raise ShootingError("corrector ended off the branch")
        A = np.vstack([J, t_ref])
        t = np.linalg.solve(A, np.eye(self.n + 1)[-1])
        t /= np.linalg.norm(t)
        if t @ t_ref < 0:
            t = -t
        return _Point(X, t, mono, ends, sorted_eigvals(mono), *self.contact(X))

    def state(self, X):
        return np.asarray(X[:-1] * self.scale)

    def value(self, X):
        return float(X[-1] * self.p_scale)


def _first_point(prob: _Problem, state, start, stop) -> _Point:
    """The first point: the orbit `state` (SI) at `start`, heading to `stop`."""
    X0 = np.append(
        np.asarray(state) / np.asarray(prob.scale), float(start) / prob.p_scale
    )
    _, J, _, _ = prob.eval(X0)
    t0 = np.linalg.svd(J)[2][-1]  # the null vector of [F_z, F_p]
    direction = 1.0 if stop > start else -1.0
    if t0[-1] * direction < 0:
        t0 = -t0
    return prob.point(X0, t0)
