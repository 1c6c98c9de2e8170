"""How converged a derivative is: the same quantity again with the steps doubled.

A trajectory can look converged long before its derivative is: steps that
straddle the contact switch leave the monodromy with a first-order error
while the orbit itself is good to many digits. Every result here that
carries a derivative (Floquet multipliers, a bifurcation's location) is
therefore recomputed on the map with twice the steps per revolution, and the
change is reported with it: with the steps cut at the switch
(`rubjax._stepper.Switching`) it falls 16-fold per doubling (RK4's order),
and a change above `STEP_TOL` means the result is not converged.

The doubled map is `rubjax._fixed_run.run_fixed_steps` with the step count as a
traced argument (its loop over the steps becomes a `lax.while_loop`, which
forward-mode AD goes through), so one compiled program serves every step
count: the check costs one compilation per model and period, not one per
resolution.
"""

from __future__ import annotations

import dataclasses
import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._fixed_run import run_fixed_steps
from .lane_newton import STEPPER

__all__ = [
    "STEP_TOL",
    "StepCheck",
    "StepConvergenceWarning",
    "check_steps",
    "refined_monodromy",
    "sorted_eigvals",
]

#: the largest change of a multiplier on doubling the steps that counts as
#: converged: a tenth of the 0.01 that separates a verdict from its neighbour
#: (a multiplier of -1.01 from a period doubling)
STEP_TOL = 1e-3


class StepConvergenceWarning(UserWarning):
    """A derivative changed by more than `STEP_TOL` when the steps were doubled."""


@dataclasses.dataclass(frozen=True)
class StepCheck:
    """The multipliers at `steps` and at twice as many steps per revolution.

    Attributes:
        steps: the steps per revolution of the result, and of the check.
        multipliers: (n_state,) complex, at `steps[0]`, largest modulus first.
        doubled: (n_state,) complex, at `steps[1]` (the orbit re-solved there).
        change: the largest distance from a multiplier to its nearest
            counterpart at twice the steps, both ways (dimensionless).
    """

    steps: tuple[int, int]
    multipliers: np.ndarray
    doubled: np.ndarray
    change: float

    @property
    def converged(self) -> bool:
        """Whether the change is below `STEP_TOL`."""
        return bool(self.change < STEP_TOL)

    def as_dict(self) -> dict:
        """JSON-ready: steps, change, converged."""
        return {
            "steps_per_rev": list(self.steps),
            "change": float(self.change),
            "converged": self.converged,
        }


@eqx.filter_jit
def refined_monodromy(model, c, u, n_steps, k: int, iters: int = 3, stepper=STEPPER):
    """Newton on Phi_k(u) = u at `n_steps` (traced) from `u`; (u, scaled
    monodromy, residual). A few iterations: `u` is the orbit at another
    resolution, off by the integration error only."""
    scale = model.scales(c)

    def phi(z):
        out = run_fixed_steps(model, stepper, c, z * scale, n_steps, k)[0] / scale
        return out, out

    eye = jnp.eye(u.shape[0])

    def newton(_, carry):
        z = carry[0]
        mono, f = jax.jacfwd(phi, has_aux=True)(z)
        return z - jnp.linalg.solve(mono - eye, f - z), z, mono, f

    # One loop of iters + 1 Jacobians, keeping the last one's point, rather
    # than iters + 1 copies of the Jacobian in the program: the same
    # arithmetic, a quarter of the program (on XLA:CPU a copy of the
    # switched map's Jacobian holds ~250 MB once compiled).
    z0 = u / scale
    init = (z0, z0, jnp.zeros((u.shape[0],) * 2), z0)
    _, z, mono, f = jax.lax.fori_loop(0, iters + 1, newton, init)
    return z * scale, mono, jnp.max(jnp.abs(f - z))


def sorted_eigvals(mono) -> np.ndarray:
    """Eigenvalues of a (scaled) monodromy, largest modulus first."""
    ev = np.linalg.eigvals(np.asarray(mono))
    return ev[np.argsort(-np.abs(ev), kind="stable")]


def multiplier_change(a, b) -> float:
    """Largest distance from a multiplier of `a` to the nearest of `b`, both ways."""
    a, b = np.asarray(a), np.asarray(b)
    d = np.abs(a[:, None] - b[None, :])
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


def check_steps(
    model, c, u, n_steps: int, k: int, multipliers, *, where="", stepper=STEPPER
):
    """`StepCheck` of multipliers computed at `n_steps`: the orbit re-solved
    and its multipliers recomputed at 2 `n_steps` with the same `stepper`;
    warns (`StepConvergenceWarning`) when they moved by more than `STEP_TOL`."""
    doubled_steps = jnp.asarray(2 * n_steps, jnp.int32)  # traced: one program
    _, mono, _ = refined_monodromy(
        model, c, jnp.asarray(u), doubled_steps, k, stepper=stepper
    )
    doubled = sorted_eigvals(mono)
    check = StepCheck(
        (int(n_steps), 2 * int(n_steps)),
        np.asarray(multipliers),
        doubled,
        multiplier_change(multipliers, doubled),
    )
    if not check.converged:
        warnings.warn(
            f"Floquet multipliers{' ' + where if where else ''} changed by "
            f"{check.change:.2g} when the steps per revolution were doubled "
            f"({n_steps} -> {2 * n_steps}): not converged; raise steps_per_rev",
            StepConvergenceWarning,
            stacklevel=3,
        )
    return check
