"""Lyapunov exponents from the tangent dynamics of the fixed-step RK4 map.

The exponents are those of the map that the solvers actually iterate: the
fixed-step RK4 step of `simulate` and the fixed-step sweep (the same step
count per revolution, the same time since the start of the revolution),
differentiated in forward mode (`rubjax._stepper.Tangent`). The tangent
vectors ride along with the state through every step and are renormalised
once per revolution (period `model.period(c)`), in the scaled norm of
`model.scales(c)` (1 µm, 1 µm * Omega2, ... for the rotor), so that metres and
metres per second are weighed alike (`rubjax._recorder.lyapunov`):

* largest exponent: one tangent vector, lambda_1 = sum(log |v_m|) / (n_keep T)
  over the kept revolutions (the tangent runs over the transient too, which
  aligns it with the most unstable direction before the average starts), or
  by default the least-squares slope of the accumulated log growth (see
  `growth_rate`: it damps the bounded oscillation of |v| that a complex pair
  of multipliers causes at periodic points);
* spectrum: n_state tangents, re-orthonormalised by QR once a revolution
  (Benettin et al. 1980; Shimada & Nagashima 1979), lambda_i =
  sum(log |R_ii|) / (n_keep T), sorted in decreasing order.

Exponents are in 1/s for the rotor models (per unit of the model's time for
others, e.g. the Lorenz system's own time).

The switched contact law has a kink (a jump in stiffness at r = R0). Forward
AD through a fixed step takes the derivative of the branch that each RK4
stage evaluates: a stage with r < R0 contributes the stiffness K1, one with
r >= R0 the stiffness K2, and the jump of the contact force across the
surface (zero here: the force is continuous) contributes no saltation term.
Because the force is continuous, the saltation matrix of the flow is the
identity, so this stage-wise derivative is the derivative of the fixed-step
map almost everywhere, and it is the limit of the smooth law's tangent as the
width -> 0 (docs/chaos.md measures both).

Batched form. `lyapunov_points` runs many points on the lane engine
(`rubjax._lanes`), as a sweep does, through the same door (`run_method`)
with the method `TangentStep`: each point with its own step count per
revolution (the policy's, as in `simulate` and `sweep`), a lane taking the
next point as soon as it finishes one, so lanes never wait for the slowest
point of the grid.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_choice, check_int, check_real
from .._controller.constant import ConstantSteps
from .._methods import AbstractPolicyStepMethod, LaneParts, run_method
from .._recorder.lyapunov import ESTIMATORS, Lyapunov
from .._recorder.samples import Samples
from .._step_policy import DEFAULT_STEPS_PER_PERIOD, fixed_step_counts
from .._stepper.rk4 import RK4
from .._stepper.solver import SolverStepper
from .._stepper.switching import Switching
from .._stepper.tangent import Tangent
from .._vector_field import make_model, model_params, point_coefficients

__all__ = [
    "LyapunovResult",
    "TangentStep",
    "growth_rate",
    "lyapunov",
    "lyapunov_points",
]

#: most lanes of `lyapunov_points` (the fixed-step engine's per-device optimum)
DEFAULT_LANES = 32


class TangentStep(AbstractPolicyStepMethod):
    """Fixed steps with tangent vectors: the method of `lyapunov_points`.

    The fixed-step map of `FixedStep(solver)`, its steps cut at the contact
    switch (so that the tangents converge at the solver's order), with the
    tangents carried through every step (`rubjax._stepper.Tangent`) and
    renormalised once a revolution by the `Lyapunov` recorder. It runs on
    lanes only (no `simulate`), never settles and records no dense orbits.

    Attributes:
        solver: the fixed-step diffrax solver (default `RK4()`).
        spectrum: carry n_state tangents (the spectrum) instead of one.
        estimator: "fit" or "endpoint" (see `growth_rate`).
    """

    solver: diffrax.AbstractSolver = RK4()
    spectrum: bool = eqx.field(default=False, static=True)
    estimator: str = eqx.field(default="fit", static=True)

    traceable: ClassVar[bool] = False
    runs_on_lanes: ClassVar[bool] = True
    records_dense: ClassVar[bool] = False
    steps_per_period: ClassVar[int] = DEFAULT_STEPS_PER_PERIOD

    def __check_init__(self):
        check_choice("estimator", self.estimator, ESTIMATORS)

    @property
    def settles(self):
        return False

    def to_dict(self) -> dict[str, object]:
        return {
            "kind": "tangent_step",
            "solver": type(self.solver).__name__,
            "spectrum": self.spectrum,
            "estimator": self.estimator,
        }

    def lane_parts(self, model) -> LaneParts:
        inner = Switching(SolverStepper(self.solver))
        return LaneParts(model, Tangent(inner, self.spectrum), ConstantSteps())

    def recorders(self, extra=()):
        return (Samples(), Lyapunov(self.spectrum, self.estimator), *extra)

    def check_budget(self, s, n_steps, n_rev, *, explicit=False):
        del s, n_steps, n_rev, explicit  # the caller's step counts are taken

    def run_point(self, model, c, y0, *, n_rev, n_keep, n_steps, dense):
        raise TypeError(
            "TangentStep runs batches on lanes only: use rubjax.lyapunov, or "
            "simulate(..., lyapunov=True)"
        )


@dataclasses.dataclass(frozen=True)
class LyapunovResult:
    """Exponents and Poincaré samples of a batch of points (NumPy, SI units).

    Attributes:
        exponents: (P,) largest exponent, or (P, n_state) the spectrum in
            decreasing order; 1/s for the rotor (model time units otherwise).
            NaN where the run failed.
        samples: (P, n_keep, n_state) states at t = m T over the kept
            revolutions (SI units for the rotor: m, m/s, rad, rad/s).
        status: (P,) `Status` codes (0 ok).
        final: (P, n_state) state at the end of each run.
        n_steps: (P,) fixed steps per revolution used.
        step_change: with `lyapunov(..., check_steps=True)`, (P,) or
            (P, n_state): how far each exponent moved when the same run was
            repeated with twice the steps per revolution, 1/s (None
            otherwise). At a periodic point that is the step error; at a
            chaotic one it also holds the finite-time estimate's own
            scatter, since the doubled run's trajectory separates from the
            first.
    """

    exponents: np.ndarray
    samples: np.ndarray
    status: np.ndarray
    final: np.ndarray
    n_steps: np.ndarray
    step_change: np.ndarray | None = None


def growth_rate(logs, estimator: str = "fit"):
    """Mean log growth per revolution from per-revolution logs (n, ...).

    "endpoint": the plain average, i.e. log(|v_n| / |v_0|) / n. "fit": the
    least-squares slope of the accumulated log growth against the revolution
    count (with an intercept). Both converge to the exponent; the fit
    is far less sensitive to the bounded oscillation of |v| that a
    complex or nearly degenerate pair of multipliers causes (see the module
    docstring), which dominates the end-point estimate at a periodic point.
    The lane engine keeps the same fit as running sums
    (`rubjax._recorder.lyapunov.fit_slope`).
    """
    n = logs.shape[0]
    if estimator == "endpoint" or n < 2:
        return jnp.mean(logs, axis=0)
    cum = jnp.concatenate([jnp.zeros_like(logs[:1]), jnp.cumsum(logs, axis=0)])
    x = jnp.arange(n + 1.0) - n / 2.0
    x = x.reshape(-1, *([1] * (logs.ndim - 1)))
    return jnp.sum(x * cum, axis=0) / jnp.sum(x * x)


def lyapunov_points(
    model,
    coeffs,
    n_steps,
    *,
    n_rev: int = 500,
    n_keep: int = 125,
    spectrum: bool = False,
    y0=None,
    solver=None,
    lanes: int = DEFAULT_LANES,
    estimator: str = "fit",
) -> LyapunovResult:
    """Lyapunov exponents of many points on the lane engine (the sweep's form).

    Args:
        model: a model instance.
        coeffs: the points' coefficients, a pytree whose leaves are (P,) arrays
            (what `rubjax._vector_field.point_coefficients` returns).
        n_steps: (P,) fixed steps per revolution of each point.
        n_rev, n_keep: revolutions integrated, and kept for the average and the
            samples (the tangent runs over all of them): ints, or (P,) arrays
            (one run length per point, still one program; `samples` then has
            max(n_keep) rows, NaN beyond a point's own n_keep).
        spectrum: the whole spectrum (QR) instead of the largest exponent.
        y0: (P, n_state) initial states (default rest; a continuation sweep
            passes each point's predecessor's final state).
        solver: a fixed-step diffrax solver (default `RK4()`).
        lanes: most lanes (points side by side, over all devices); fewer are
            used when the longest point bounds the run time anyway.
        estimator: "fit" (least-squares slope of the accumulated log growth,
            the default) or "endpoint" (its plain average); see `growth_rate`.

    Returns:
        A `LyapunovResult` in the order of the points.
    """
    lanes = check_int("lanes", lanes, minimum=1)
    check_choice("estimator", estimator, ESTIMATORS)
    method = TangentStep(RK4() if solver is None else solver, bool(spectrum), estimator)
    n_steps = np.asarray(n_steps, dtype=np.int64).ravel()
    coeffs = _broadcast(coeffs, n_steps.size)
    out = run_method(
        model,
        method,
        coeffs,
        n_steps=n_steps,
        n_rev=n_rev,
        n_keep=n_keep,
        y0=y0,
        max_lanes=lanes,
    )
    return LyapunovResult(
        out["exponents"], out["samples"], out["status"], out["final"], n_steps.copy()
    )


def _broadcast(coeffs, P: int):
    """Coefficient leaves broadcast to (P,) (NumPy)."""
    return jax.tree_util.tree_map(
        lambda a: np.broadcast_to(np.asarray(a, dtype=float), (P,)), coeffs
    )


def lyapunov(
    params=None,
    s=1.0,
    *,
    model="torsional",
    contact="switched",
    equations: str = "printed",
    n_rev: int = 500,
    n_keep: int = 125,
    spectrum: bool = False,
    y0=None,
    steps_per_rev: int | None = None,
    steps_per_period: int = DEFAULT_STEPS_PER_PERIOD,
    solver=None,
    estimator: str = "fit",
    full_output: bool = False,
    check_steps: bool = False,
):
    """Lyapunov exponents at one speed (or a 1-D array of speeds), in 1/s.

    Args:
        params: parameters of the model; None (default) is the model's default
            (Table 1 `Params()` for the rotor).
        s: speed ratio (dimensionless, >= 0; default 1.0), a scalar or a 1-D
            array of P speeds (one compiled program for all).
        model, contact, equations: as in `simulate` (or a model instance, e.g.
            `rubjax.examples.Lorenz()`); defaults "torsional", "switched",
            "printed".
        n_rev: revolutions (periods) integrated from `y0` (or one per speed);
            default 500.
        n_keep: the last revolutions, over which the exponents are averaged
            (or one per speed; still one compiled program); default 125.
        spectrum: return all n_state exponents (QR), largest first (default
            False: the largest only).
        y0: initial state (n_state,) or (P, n_state), SI units; None (default)
            is rest.
        steps_per_rev: override the fixed-step count per revolution; None
            (default) uses the policy.
        steps_per_period: steps per fastest natural period (the policy);
            default 48.
        solver: fixed-step solver; None (default) is `RK4()`, as `simulate`.
        estimator: "fit" (default) or "endpoint" (see `growth_rate`).
        full_output: return the whole `LyapunovResult` (samples, status);
            default False.
        check_steps: also repeat the run with twice the steps per
            revolution and keep how far each exponent moved
            (`LyapunovResult.step_change`; implies `full_output`); default
            False. The tangent steps are cut at the contact switch, so at a
            periodic point the change falls at RK4's order.

    Returns:
        The largest exponent (a float; (P,) for an array of speeds), or the
        spectrum (n_state,) / (P, n_state); NaN where the run failed.
    """
    mdl = make_model(model, contact, equations)
    params = model_params(mdl, params)
    scalar = np.ndim(s) == 0
    s_arr = np.atleast_1d(np.asarray(check_real("s", s, lo=0.0), dtype=float))
    if s_arr.ndim != 1:
        raise ValueError(f"'s' must be a scalar or 1-D, got shape {s_arr.shape}")
    if steps_per_rev is not None:
        n_steps = np.full(
            s_arr.shape, check_int("steps_per_rev", steps_per_rev, minimum=1)
        )
    else:
        n_steps = np.broadcast_to(
            fixed_step_counts(mdl, params, s_arr, steps_per_period), s_arr.shape
        )
    coeffs = point_coefficients(mdl, params, s_arr)
    if y0 is not None:
        y0 = np.broadcast_to(np.asarray(y0, dtype=float), (s_arr.size, mdl.n_state))

    def run(steps):
        return lyapunov_points(
            mdl,
            coeffs,
            steps,
            n_rev=n_rev,
            n_keep=n_keep,
            spectrum=spectrum,
            y0=y0,
            solver=solver,
            lanes=min(DEFAULT_LANES, s_arr.size),
            estimator=estimator,
        )

    res = run(n_steps)
    if check_steps:
        doubled = run(2 * np.asarray(n_steps))
        change = np.abs(doubled.exponents - res.exponents)
        return dataclasses.replace(res, step_change=change)
    if full_output:
        return res
    out = res.exponents
    return (float(out[0]) if not spectrum else out[0]) if scalar else out
