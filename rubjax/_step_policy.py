"""The fixed-step policy: how many steps per period each operating point gets.

One place for the rule that `simulate`, the sweep engine, shooting and
identification all use, so that the same point gets the same step count (and
the same arithmetic) wherever it is run; and the error-controlled methods'
estimate of the tries a point takes (`adaptive_cost`).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import numpy as np

from ._checks import check_int

__all__ = [
    "COST_POWER",
    "COST_SCALE",
    "DEFAULT_STEPS_PER_PERIOD",
    "STEP_MULTIPLE",
    "adaptive_cost",
    "fast_periods",
    "fixed_step_count",
    "fixed_step_counts",
    "is_traced",
    "policy_steps",
    "resolve_steps",
    "steps_for_fast_periods",
]

#: steps per period of the fastest natural mode: RK4 at 48 keeps the Poincaré
#: samples within 1e-3 of the amplitude of a converged reference (docs/model.md)
DEFAULT_STEPS_PER_PERIOD = 48

#: step counts per period are rounded up to a multiple of this, so that the
#: batched engine can run STEP_MULTIPLE steps between its bookkeeping checks;
#: `simulate` uses the same counts, so sweeps and single runs agree.
STEP_MULTIPLE = 8


def is_traced(*values) -> bool:
    """Whether any leaf of `values` is a JAX tracer (inside jit/vmap/grad)."""
    return any(
        isinstance(v, jax.core.Tracer) for v in jax.tree_util.tree_leaves(values)
    )


def fast_periods(model, c):
    """Periods of the fastest natural mode per forcing period, T / T_fast."""
    return model.fastest_rate(c) * model.period(c) / (2.0 * math.pi)


@eqx.filter_jit
def _periods_per_fast_period(model, params, s):
    return fast_periods(model, model.coefficients(params, s))


@eqx.filter_jit
def _fast_periods_of(model, coeffs):
    return fast_periods(model, coeffs)


def policy_steps(model, coeffs, steps_per_period: int = DEFAULT_STEPS_PER_PERIOD):
    """The policy's steps per revolution from the model's coefficients (P,)."""
    ratio = np.asarray(_fast_periods_of(model, coeffs))
    return steps_for_fast_periods(ratio, steps_per_period)


#: the adaptive cost estimate: tries per revolution ~ COST_SCALE * k**COST_POWER,
#: k the fast periods per revolution, fitted to Figure 3 under the default
#: `AdaptiveStep()` (both models measured 887-901 tries per revolution at
#: s = 0.039 (k = 77), 180 at s = 0.31 (k = 9.6), 88-90 at s = 0.62, 35 at
#: s = 1.95, 22-23 at s = 4 (k = 0.75); the fit is within 30 % at these and
#: 16-64 Hz). It orders the queues, sizes the lane count and drives progress
#: estimates: a poor estimate costs a little idling at the end and a wrong
#: ETA, never a wrong result.
COST_SCALE = 27.0
COST_POWER = 0.8


def adaptive_cost(model, coeffs, n_rev) -> np.ndarray:
    """Estimated tries per point (P,) of an error-controlled method, from the
    fast periods per revolution."""
    k = np.asarray(_fast_periods_of(model, coeffs))
    return np.asarray(n_rev) * COST_SCALE * np.maximum(k, 0.0) ** COST_POWER


def fixed_step_counts(
    model, params, s, steps_per_period: int = DEFAULT_STEPS_PER_PERIOD
) -> np.ndarray:
    """Steps per period of the fixed-step policy, per point (concrete values only).

    `ceil(steps_per_period * T / T_fast)` with T the model's forcing period and
    T_fast the period of its fastest natural mode, rounded up to a multiple of
    `STEP_MULTIPLE`; broadcasts over batched parameter fields and `s`.
    """
    if is_traced(params, s):
        raise ValueError(
            "the step count depends on the parameters and s, which are being traced "
            "here (inside jit/vmap/grad); pass steps_per_rev=N explicitly, e.g. "
            "N = rubjax.fixed_step_count(params, s_values) computed outside"
        )
    ratio = np.asarray(
        _periods_per_fast_period(model, params, np.asarray(s, dtype=float))
    )
    return steps_for_fast_periods(ratio, steps_per_period)


def steps_for_fast_periods(ratio, steps_per_period: int) -> np.ndarray:
    """The policy's count for `ratio` fast periods per revolution (NumPy)."""
    # A relative allowance, so that round-off in T / T_fast never adds a step
    # where the exact ratio is a whole number.
    n = np.ceil(steps_per_period * np.asarray(ratio) * (1.0 - 1e-12))
    return (STEP_MULTIPLE * np.ceil(n / STEP_MULTIPLE)).astype(np.int64)


def fixed_step_count(
    params,
    s,
    *,
    model="torsional",
    steps_per_period: int = DEFAULT_STEPS_PER_PERIOD,
) -> int:
    """Steps per revolution of the fixed-step policy (the max over a batch).

    Pass the result as `steps_per_rev=N` where the parameters or `s` are traced
    (inside `jit`, `vmap` or `grad`), where it cannot be derived.

    Args:
        params: the parameters (fields may be arrays; they broadcast with `s`).
        s: speed ratio(s), dimensionless, scalar or array.
        model: the model (a name or instance; default "torsional"); the two
            rotor models share one fastest mode, so this matters only for
            other models.
        steps_per_period: steps per period of the fastest natural mode
            (default 48).

    Returns:
        The largest step count per revolution over the batch, a multiple of 8.
    """
    from ._vector_field import make_model

    return int(
        np.max(fixed_step_counts(make_model(model), params, s, steps_per_period))
    )


def resolve_steps(
    model,
    params,
    s,
    steps_per_rev: int | None,
    steps_per_period: int = DEFAULT_STEPS_PER_PERIOD,
    *,
    multiple_of: int | None = None,
) -> int:
    """The fixed step count per revolution: the caller's, or the policy's.

    The policy's count (the max over `s`) is raised to a multiple of
    `multiple_of` when given, e.g. so that orbit points fall on steps.
    """
    if steps_per_rev is not None:
        return check_int("steps_per_rev", steps_per_rev, minimum=1)
    n = int(np.max(fixed_step_counts(model, params, s, steps_per_period)))
    if multiple_of:
        n = multiple_of * -(-n // multiple_of)
    return n
