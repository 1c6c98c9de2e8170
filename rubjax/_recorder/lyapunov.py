"""Lyapunov exponents: running sums of the tangents' log growth per revolution.

Needs a `rubjax._stepper.Tangent` stepper, and every revolution's end at the
end of an advance (the constant controller's aligned blocks), since the
tangents are renormalised there. Once a revolution, in the scaled norm of
`model.scales(c)` (so that metres and metres per second are weighed alike):

* one tangent: its log growth; the exponent is the least-squares slope of the
  accumulated growth over the kept revolutions ("fit"), or its average
  ("endpoint"), per unit time;
* the spectrum: the tangents re-orthonormalised by QR, the logs of |R_ii|
  (Benettin et al. 1980; Shimada & Nagashima 1979).

The tangents run over the transient too, which aligns them with the most
unstable directions before the averages start.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._status import Status
from .base import AbstractRecorder, Field, gather_points, put

__all__ = ["ESTIMATORS", "Lyapunov", "fit_slope", "initial_tangents", "renormalise"]

ESTIMATORS = ("fit", "endpoint")


def renormalise(V, scale, spectrum: bool):
    """(V normalised, log growth) in the scaled norm; QR when `spectrum`."""
    if not spectrum:
        W = V / scale
        nrm = jnp.sqrt(jnp.sum(W * W, axis=0))
        return V / nrm, jnp.log(nrm)
    W = V / scale[:, None]  # (n, m, *lanes)
    Wl = jnp.moveaxis(jnp.moveaxis(W, 0, -1), 0, -1)  # (*lanes, n, m)
    Q, R = jnp.linalg.qr(Wl)
    logs = jnp.log(jnp.abs(jnp.diagonal(R, axis1=-2, axis2=-1)))  # (*lanes, m)
    Q = jnp.moveaxis(jnp.moveaxis(Q, -1, 0), -1, 0)  # (n, m, *lanes)
    return Q * scale[:, None], jnp.moveaxis(logs, -1, 0)


def initial_tangents(scale, spectrum: bool):
    """The starting tangents for a scale `(n, *lanes)`: the scaled unit
    vectors (spectrum), or one fixed generic direction."""
    n = scale.shape[0]
    lanes = scale.shape[1:]
    if spectrum:
        eye = jnp.eye(n).reshape(n, n, *([1] * len(lanes)))
        return eye * scale[:, None]
    # A fixed, generic direction (not aligned with any coordinate axis).
    w = jax.random.normal(jax.random.PRNGKey(0), (n,))
    w = (w / jnp.linalg.norm(w)).reshape(n, *([1] * len(lanes)))
    return jnp.broadcast_to(w * scale, (n, *lanes))


def fit_slope(cum, S_c, S_xc, n, estimator: str):
    """Slope per revolution from running sums of the accumulated log growth.

    The points are (j, cum_j), j = 0..n, cum_0 = 0, S_c = sum cum_j and
    S_xc = sum j cum_j; `n` may be traced (one count per lane).
    """
    n = jnp.asarray(n, dtype=float)
    if estimator == "endpoint":
        return cum / n
    m = n + 1.0
    sx = n * (n + 1) / 2.0
    sxx = n * (n + 1) * (2 * n + 1) / 6.0
    fit = (m * S_xc - sx * S_c) / (m * sxx - sx * sx)
    return jnp.where(n >= 2, fit, cum / n)


class Sums(eqx.Module):
    """Per lane: the accumulated log growth and its two running sums."""

    cum: jnp.ndarray
    S_c: jnp.ndarray
    S_xc: jnp.ndarray


class Lyapunov(AbstractRecorder):
    """The largest Lyapunov exponent (or the spectrum) of each point, 1/s.

    Attributes:
        spectrum: every exponent (n_state tangents, QR) instead of the largest.
        estimator: "fit" (least-squares slope) or "endpoint" (average).
    """

    spectrum: bool = eqx.field(default=False, static=True)
    estimator: str = eqx.field(default="fit", static=True)

    needs_aligned_instants: ClassVar[bool] = True

    def _shape(self, sizes):
        lanes = (sizes.n_devices, sizes.lanes)
        return (sizes.n_devices, sizes.n_state, sizes.lanes) if self.spectrum else lanes

    def fields(self):
        what = "the spectrum, largest first" if self.spectrum else "the largest"
        doc = f"Lyapunov exponents: {what} (NaN where the run failed)"
        shape = ("n_state",) if self.spectrum else ()
        return (Field("exponents", shape, "float64", "1/s", doc),)

    def buffers(self, sizes):
        shape = (sizes.n_devices, sizes.points)
        if self.spectrum:
            shape = (*shape, sizes.n_state)
        return {"exponents": np.full(shape, np.nan)}

    def lane_state(self, sizes):
        z = np.zeros(self._shape(sizes))
        return Sums(z, z, z)

    def start(self, state, need, model, c, y, step_state):
        del y
        scale = jax.lax.stop_gradient(model.scales(c))
        scale = jnp.broadcast_to(scale, (scale.shape[0], need.shape[0]))
        V = jnp.where(need, initial_tangents(scale, self.spectrum), step_state.V)
        zero = jnp.zeros_like(state.cum)
        sums = Sums(
            *(jnp.where(need, zero, a) for a in (state.cum, state.S_c, state.S_xc))
        )
        return sums, eqx.tree_at(lambda s: s.V, step_state, V)

    def record(self, state, bufs, m, step_state, model, c):
        scale = jax.lax.stop_gradient(model.scales(c))
        scale = jnp.broadcast_to(scale, m.at.shape)
        Vn, logs = renormalise(step_state.V, scale, self.spectrum)
        V = jnp.where(m.rev_end, Vn, step_state.V)
        jj = (m.sample + 1).astype(float)
        cum = jnp.where(m.kept, state.cum + logs, state.cum)
        S_c = state.S_c + jnp.where(m.kept, cum, 0.0)
        S_xc = state.S_xc + jnp.where(m.kept, jj * cum, 0.0)
        lam = fit_slope(cum, S_c, S_xc, m.n_keep, self.estimator) / m.T
        lam = jnp.where(m.code == Status.OK, lam, jnp.nan)
        bufs = put(bufs, m.done, m.pt, {"exponents": lam.T if self.spectrum else lam})
        step_state = eqx.tree_at(lambda s: s.V, step_state, V)
        return Sums(cum, S_c, S_xc), bufs, step_state

    def gather(self, bufs, layout):
        lam = gather_points(bufs["exponents"], layout, layout.n_points)
        if self.spectrum:
            lam = -np.sort(-lam, axis=-1)
        return {"exponents": lam}
