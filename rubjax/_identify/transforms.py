"""Free parameters: which can be fitted, and their unconstrained coordinates.

The fit works in unconstrained coordinates theta, one per free parameter,
chosen from the parameter's range in `PARAM_RANGES`:

* "logit" for a ratio in (0, 1] (beta): theta = log(v / (1 - v));
* "log" for a positive quantity (mu, zeta_l, me, E, ...): theta = log(v);
* "radians" for an angle in degrees (alpha): theta = v in radians;
* "identity" for any other unbounded value.

So the bounds hold at every trial point, and one unit of theta means about
the same everywhere (an e-fold of a positive value, a radian of an angle),
which is what the Levenberg-Marquardt damping (J^T J + lambda I) assumes and
what the identifiability test in `uncertainty` measures against.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .._names import FITTABLE, validate_free
from .._params import PARAM_RANGES

__all__ = [
    "FITTABLE",
    "dnatural_dtheta",
    "natural_value",
    "natural_values",
    "to_natural",
    "to_unconstrained",
    "transform_for",
    "validate_free",
]

_DEG = 180.0 / math.pi


def transform_for(name: str) -> str:
    """The transform of a parameter, from its range: "logit", "log", "radians"
    or "identity"."""
    lo, _, hi, _, unit, _ = PARAM_RANGES[name]
    if lo == 0.0 and hi == 1.0:
        return "logit"
    if lo == 0.0 and math.isinf(hi):
        return "log"
    if math.isinf(lo) and math.isinf(hi):
        return "radians" if unit == "deg" else "identity"
    raise ValueError(f"no transform for parameter {name!r}")  # pragma: no cover


def to_natural(kind: str, theta):
    """The natural value of an unconstrained coordinate (traceable)."""
    inverse = {
        "logit": jax.nn.sigmoid,
        "log": jnp.exp,
        "radians": lambda v: v * _DEG,
        "identity": lambda v: v,
    }
    return inverse[kind](theta)


def to_unconstrained(kind: str, value: float) -> float:
    """The unconstrained coordinate of a natural value (checked: inside the range)."""
    if kind == "logit":
        if not 0.0 < value < 1.0:
            raise ValueError(f"initial value {value:g} must lie strictly inside (0, 1)")
        return math.log(value / (1.0 - value))
    if kind == "log":
        if value <= 0.0:
            raise ValueError(
                f"initial value {value:g} must be > 0 (fitted on a log scale)"
            )
        return math.log(value)
    if kind == "radians":
        return value / _DEG
    return value


def natural_value(kind: str, theta: float) -> float:
    """`to_natural` on the host, for one concrete coordinate.

    The fit's host loop reports and checks values in NumPy: an eager JAX
    operation would compile a small program of its own in every new process.
    """
    if kind == "logit":
        return float(1.0 / (1.0 + math.exp(-theta)))
    if kind == "log":
        return math.exp(theta)
    if kind == "radians":
        return float(theta) * _DEG
    return float(theta)


def natural_values(transforms: Sequence[str], theta) -> np.ndarray:
    """The natural values of the coordinates `theta`, (p,) (host)."""
    return np.array(
        [
            natural_value(kind, float(t))
            for kind, t in zip(transforms, np.asarray(theta, dtype=float), strict=True)
        ]
    )


def dnatural_dtheta(transforms: Sequence[str], theta) -> np.ndarray:
    """d(natural value)/d(theta) per coordinate, shape (p,) (host, analytic)."""
    out = []
    for kind, t in zip(transforms, np.asarray(theta, dtype=float), strict=True):
        value = natural_value(kind, float(t))
        slope = {
            "logit": value * (1.0 - value),
            "log": value,
            "radians": _DEG,
            "identity": 1.0,
        }
        out.append(slope[kind])
    return np.array(out)
