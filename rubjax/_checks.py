"""Input checks shared by the public entry points.

Every check runs on concrete Python/NumPy values before anything is traced, and
every error names the argument, what was expected and what was received.
"""

from __future__ import annotations

import difflib
import math
import numbers
import sys
from collections.abc import Iterable

import numpy as np

__all__ = [
    "MAX_STEPS_PER_REV",
    "MAX_STEPS_PER_RUN",
    "S_MAX",
    "check_choice",
    "check_grid",
    "check_int",
    "check_real",
    "check_step_budget",
    "check_sweep_grid",
    "describe_range",
    "unknown_name_error",
]

#: The speed range the fixed-step policy handles (docs/reliability.md).
#: Low s: the step count per revolution grows like 1/s (144/s for Table 1), so a
#: revolution needing more than 2**20 steps (s < 1.4e-4 for Table 1) is refused
#: rather than left to run for hours; one run is also capped at 2**31 - 1 steps
#: (the engine's int32 counters).
MAX_STEPS_PER_REV = 2**20
MAX_STEPS_PER_RUN = 2**31 - 1
#: High s: above s ~ 18 (Table 1) the policy's floor of 8 steps per revolution
#: is what resolves the unbalance forcing, and the forced response of a linear
#: rotor drifts from its closed form by 5e-4 (s = 10), 1.3e-3 (s = 20) and
#: 2.5e-3 (s = 50). s is capped at 20 (five times the paper's top speed) unless
#: the step count per revolution is given explicitly.
S_MAX = 20.0


def _is_tracer(value) -> bool:
    """Whether `value` is a JAX tracer. Without JAX imported nothing is one:
    this module is imported by the command line's checks before JAX is."""
    jax = sys.modules.get("jax")
    return jax is not None and isinstance(value, jax.core.Tracer)


def unknown_name_error(kind: str, name: str, valid: Iterable[str]) -> ValueError:
    """A `ValueError` for an unknown option name, suggesting the closest valid one."""
    valid = list(valid)
    close = difflib.get_close_matches(name, valid, n=1, cutoff=0.5)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return ValueError(
        f"unknown {kind} {name!r}{hint} (valid: {', '.join(map(str, valid))})"
    )


def check_choice(name: str, value, choices: Iterable[str]) -> str:
    """Return `value` if it is one of `choices`, else raise with a suggestion."""
    choices = tuple(choices)
    if not isinstance(value, str):
        raise TypeError(
            f"{name!r} must be one of {choices}, got {type(value).__name__} {value!r}"
        )
    if value not in choices:
        raise unknown_name_error(name, value, choices)
    return value


def check_int(name: str, value, *, minimum: int = 1, maximum: int | None = None) -> int:
    """Return `value` as an int in [minimum, maximum], else raise."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(
            f"{name!r} must be an integer, got {type(value).__name__} {value!r}"
        )
    value = int(value)
    hi = "inf" if maximum is None else str(maximum)
    if value < minimum or (maximum is not None and value > maximum):
        raise ValueError(f"{name!r} must lie in [{minimum}, {hi}], got {value}")
    return value


def describe_range(
    lo: float, hi: float, lo_inclusive: bool, hi_inclusive: bool, unit: str = ""
) -> str:
    """An interval in the usual notation, e.g. "(0, 1]" or "[0, inf) m"."""
    lo_s = "-inf" if math.isinf(lo) else f"{lo:g}"
    hi_s = "inf" if math.isinf(hi) else f"{hi:g}"
    rng = f"{'[' if lo_inclusive else '('}{lo_s}, {hi_s}{']' if hi_inclusive else ')'}"
    return f"{rng} {unit}" if unit and unit != "-" else rng


def check_real(
    name: str,
    value,
    *,
    lo: float = -math.inf,
    hi: float = math.inf,
    lo_inclusive: bool = False,
    hi_inclusive: bool = False,
    what: str | None = None,
    unit: str = "",
):
    """Check a real scalar or array (concrete values only; tracers pass through).

    Args:
        name: the argument's name, as the user wrote it.
        value: the value to check.
        lo, hi, lo_inclusive, hi_inclusive: the allowed interval.
        what: how the argument is named in messages (default `'name'`), e.g.
            "parameter 'beta' (stiffness ratio K1/K2)".
        unit: the unit shown with the interval.

    Every message names the argument, the allowed interval and the value
    received, in plain numbers (never an array repr).
    """
    if _is_tracer(value):
        return value
    label = f"{name!r}" if what is None else what
    if isinstance(value, bool | str):
        raise TypeError(f"{label} must be a real number, got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(
            f"{label} must be a real number, got {type(value).__name__} {value!r}"
        ) from None
    rng = describe_range(lo, hi, lo_inclusive, hi_inclusive, unit)
    if not np.all(np.isfinite(arr)):
        bad = np.asarray(arr[~np.isfinite(arr)] if arr.ndim else arr).ravel()[0]
        raise ValueError(f"{label} must be finite, got {bad:g}; allowed range {rng}")
    ok = (arr >= lo if lo_inclusive else arr > lo) & (
        arr <= hi if hi_inclusive else arr < hi
    )
    if not np.all(ok):
        bad = np.asarray(arr[~ok] if arr.ndim else arr).ravel()[0]
        raise ValueError(f"{label} must lie in {rng}, got {bad:g}")
    return value


def check_grid(name: str, values) -> np.ndarray:
    """A 1-D, non-empty, finite grid without duplicates, as a float array."""
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"grid {name!r} must be a sequence of numbers") from None
    if arr.ndim == 0:
        arr = arr[None]
    if arr.ndim != 1:
        raise ValueError(f"grid {name!r} must be 1-D, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"grid {name!r} is empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"grid {name!r} contains NaN or inf")
    uniq, counts = np.unique(arr, return_counts=True)
    if np.any(counts > 1):
        raise ValueError(
            f"grid {name!r} contains duplicate values, e.g. {uniq[counts > 1][0]:g}"
        )
    return arr


def check_sweep_grid(over: dict, valid: tuple[str, ...]):
    """The names and grids of a sweep's `over` (one or two of `valid`, each a
    grid of `check_grid`), checked; else raise."""
    if not isinstance(over, dict) or not 1 <= len(over) <= 2:
        raise ValueError(
            "'over' must be a dict of one or two parameters to sweep, e.g. "
            "{'s': np.linspace(0.5, 4, 100)}"
        )
    names, values = [], []
    for name, vals in over.items():
        if name not in valid:
            raise unknown_name_error("sweep parameter", name, valid)
        names.append(name)
        values.append(check_grid(name, vals))
    return tuple(names), tuple(values)


def check_step_budget(s, n_steps, n_rev: int, *, explicit: bool = False) -> None:
    """Refuse speeds the fixed-step policy cannot handle (concrete values).

    Args:
        s: speed ratio(s), scalar or (P,).
        n_steps: steps per revolution at each s (same shape, broadcastable).
        n_rev: revolutions per run.
        explicit: the step count was given by the caller (lifts the S_MAX cap).
    """
    s = np.atleast_1d(np.asarray(s, dtype=float))
    n = np.broadcast_to(np.asarray(n_steps, dtype=np.int64), s.shape)
    if not explicit and np.any(s > S_MAX):
        raise ValueError(
            f"'s' must be at most {S_MAX:g} for the fixed-step policy, got "
            f"{float(s.max()):g}: beyond it 8 steps per revolution under-resolve "
            "the unbalance forcing (pass steps_per_rev=N to take charge of the step)"
        )
    i = int(np.argmax(n))
    if n[i] > MAX_STEPS_PER_REV:
        s_min = float(s[i]) * float(n[i]) / MAX_STEPS_PER_REV
        raise ValueError(
            f"'s'={float(s[i]):g} needs {int(n[i])} steps per revolution (limit "
            f"{MAX_STEPS_PER_REV}); the lowest s these parameters allow is about "
            f"{s_min:.2g}"
        )
    if int(n[i]) * n_rev > MAX_STEPS_PER_RUN:
        raise ValueError(
            f"'s'={float(s[i]):g} needs {int(n[i])} steps per revolution; {n_rev} "
            f"revolutions exceed the step budget of {MAX_STEPS_PER_RUN} steps per run: "
            "raise the lowest s or lower 'n_rev'"
        )
