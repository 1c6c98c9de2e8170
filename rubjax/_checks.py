"""Input checks shared by the public entry points.

Every check runs on concrete Python/NumPy values before anything is traced, and
every error names the argument, what was expected and what was received.
"""

from __future__ import annotations

import difflib
import math
import numbers
from collections.abc import Iterable

import jax
import numpy as np

__all__ = [
    "check_choice",
    "check_int",
    "check_real",
    "check_grid",
    "unknown_name_error",
]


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


def check_real(
    name: str, value, *, lo: float = -math.inf, hi: float = math.inf,
    lo_inclusive: bool = False, hi_inclusive: bool = False,
):  # fmt: skip
    """Check a real scalar or array (concrete values only; tracers pass through)."""
    if isinstance(value, jax.core.Tracer):
        return value
    if isinstance(value, bool | str):
        raise TypeError(f"{name!r} must be a real number, got {value!r}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(
            f"{name!r} must be a real number, got {type(value).__name__} {value!r}"
        ) from None
    rng = (
        f"{'[' if lo_inclusive else '('}{lo:g}, {hi:g}{']' if hi_inclusive else ')'}"
    )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name!r} must be finite, got {value!r}; allowed {rng}")
    ok = (arr >= lo if lo_inclusive else arr > lo) & (
        arr <= hi if hi_inclusive else arr < hi
    )
    if not np.all(ok):
        bad = np.asarray(arr[~ok] if arr.ndim else arr).ravel()[0]
        raise ValueError(f"{name!r} must lie in {rng}, got {bad:g}")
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
