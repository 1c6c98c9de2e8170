"""A fit's estimates and covariance, from `identify`'s result or its JSON.

What is carried to other computations (a bifurcation's standard error, the
probability of each regime along speed) is the fit's Gaussian: the fitted
parameters' values and their Gauss-Newton covariance, in each parameter's
`Params` unit, with the parameters that were held fixed. `FitSummary` reads
it from an `IdentifyResult` or from the JSON that `rubjax identify --json`
prints (or `IdentifyResult.to_dict()` written to a file), and draws samples
of it as one batched `Params`.

Samples are drawn in the natural units, where the covariance is stated (the
delta method works there too); a draw outside a parameter's allowed range
(a negative friction coefficient, beta above 1) is redrawn, and how many
were is reported, since a Gaussian that reaches outside the range is itself
a sign that the fit does not determine that parameter well.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping

import numpy as np

from .._io import FIT_KEYS, read_fit_json
from .._names import PARAM_RANGES
from .._params import Params

__all__ = ["FitSummary"]

#: the most rounds of redrawing samples that fall outside a parameter's range
MAX_REDRAWS = 20


def _inside(name: str, values: np.ndarray) -> np.ndarray:
    """Which of `values` (any shape) lie in the allowed range of `name`."""
    lo, lo_inc, hi, hi_inc, _, _ = PARAM_RANGES[name]
    above = values >= lo if lo_inc else values > lo
    below = values <= hi if hi_inc else values < hi
    return above & below & np.isfinite(values)


@dataclasses.dataclass(frozen=True)
class FitSummary:
    """The Gaussian of a fit: estimates, covariance and the fixed parameters.

    Attributes:
        params: the fitted `Params` (free ones at their estimates, the others
            as fixed in the fit).
        free: (p,) the fitted parameters' names.
        values: (p,) their estimates, in their `Params` units.
        covariance: (p, p) the estimates' covariance, in those units squared.
        sigma: the fit's residual scale (about 1 when the model explains a
            recording to its noise); NaN when not known.
        converged: whether the fit said it converged.
        model, contact: the model and contact law the fit used (names;
            `identify`'s defaults, "torsional" and "switched", when the
            source does not say).
        source: where it came from (a file's path, or "result").
    """

    params: Params
    free: tuple[str, ...]
    values: np.ndarray
    covariance: np.ndarray
    sigma: float = math.nan
    converged: bool = True
    model: str = "torsional"
    contact: str = "switched"
    source: str = "result"

    def __post_init__(self):
        p = len(self.free)
        values = np.asarray(self.values, dtype=float).reshape(-1)
        cov = np.asarray(self.covariance, dtype=float)
        if values.shape != (p,) or cov.shape != (p, p):
            raise ValueError(
                f"a fit of {p} parameters needs {p} values and a {p}x{p} "
                f"covariance, got {values.shape} and {cov.shape} ({self.source})"
            )
        if not np.all(np.isfinite(cov)):
            bad = [
                n
                for n, row in zip(self.free, cov, strict=True)
                if not np.all(np.isfinite(row))
            ]
            raise ValueError(
                f"the fit ({self.source}) leaves {', '.join(bad)} undetermined "
                "(an infinite or missing variance): fix them or fit them from "
                "more data before carrying the fit's uncertainty"
            )
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "covariance", 0.5 * (cov + cov.T))

    @property
    def stderr(self) -> dict[str, float]:
        """Standard error by name, in each parameter's `Params` unit."""
        sd = np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))
        return dict(zip(self.free, map(float, sd), strict=True))

    @classmethod
    def of(cls, fit) -> FitSummary:
        """A `FitSummary` from an `IdentifyResult`, a JSON dict, a path to a
        JSON file, or a `FitSummary` (returned as it is)."""
        if isinstance(fit, FitSummary):
            return fit
        if isinstance(fit, str | os.PathLike):
            return cls.load(fit)
        if isinstance(fit, Mapping):
            return cls.from_dict(fit)
        if hasattr(fit, "covariance") and hasattr(fit, "free"):
            protocol = getattr(fit, "protocol", {}) or {}
            return cls(
                params=fit.params,
                free=tuple(fit.free),
                values=np.asarray(fit.values, dtype=float),
                covariance=np.asarray(fit.covariance, dtype=float),
                sigma=float(fit.sigma),
                converged=bool(fit.converged),
                model=protocol.get("model") or "torsional",
                contact=protocol.get("contact") or "switched",
            )
        raise TypeError(
            "'fit' must be an IdentifyResult, the JSON of `rubjax identify "
            "--json` (a dict or a file's path) or a FitSummary, got "
            f"{type(fit).__name__}"
        )

    @classmethod
    def load(cls, path) -> FitSummary:
        """Read the JSON object that `rubjax identify --json` prints."""
        return cls.from_dict(read_fit_json(path), source=os.fspath(path))

    @classmethod
    def from_dict(cls, data: Mapping, source: str = "dict") -> FitSummary:
        """From `IdentifyResult.to_dict()` (what `identify --json` prints)."""
        missing = [k for k in FIT_KEYS if k not in data]
        if missing:
            raise ValueError(
                f"{source} is not the JSON of a fit: it has no {', '.join(missing)} "
                "(write it with `rubjax identify ... --json`)"
            )
        free = tuple(data["free"])
        known = {k: v for k, v in data["params"].items() if v is not None}
        params = Params(**known)
        cov = np.array(
            [[np.nan if v is None else v for v in row] for row in data["covariance"]],
            dtype=float,
        ).reshape(len(free), len(free))
        protocol = data.get("protocol") or {}
        return cls(
            params=params,
            free=free,
            values=np.array([data["estimates"][n] for n in free], dtype=float),
            covariance=cov,
            sigma=float(data.get("sigma", math.nan)),
            converged=bool(data.get("converged", True)),
            model=data.get("model") or protocol.get("model") or "torsional",
            contact=data.get("contact") or protocol.get("contact") or "switched",
            source=source,
        )

    def samples(self, n: int, seed: int = 0) -> tuple[Params, int]:
        """`n` draws of the fit's Gaussian as one batched `Params`.

        Returns:
            `(params, redrawn)`: `params` with each free field of shape (n,)
            (the fixed ones as in the fit); `redrawn`, how many draws fell
            outside a parameter's allowed range and were drawn again.

        Raises `ValueError` when draws keep falling outside the ranges
        (`MAX_REDRAWS` rounds): the Gaussian is then no description of
        the parameters.
        """
        if int(n) < 1:
            raise ValueError(f"'samples' must be >= 1, got {n}")
        rng = np.random.default_rng(seed)
        # eigh: a covariance that is only positive semi-definite still draws
        w, V = np.linalg.eigh(self.covariance)
        root = V * np.sqrt(np.clip(w, 0.0, None))
        out = np.empty((int(n), len(self.free)))
        todo = np.arange(int(n))
        redrawn = 0
        for _ in range(MAX_REDRAWS + 1):
            draw = (
                self.values + rng.standard_normal((todo.size, len(self.free))) @ root.T
            )
            ok = np.all(
                [_inside(name, draw[:, j]) for j, name in enumerate(self.free)], axis=0
            )
            out[todo[ok]] = draw[ok]
            todo = todo[~ok]
            if not todo.size:
                break
            redrawn += int(todo.size)
        else:
            raise ValueError(
                f"{todo.size} of {n} draws of the fit's Gaussian stay outside the "
                f"allowed ranges of {', '.join(self.free)} after {MAX_REDRAWS} "
                "redraws: the fit does not determine them well enough to sample"
            )
        fields = {name: out[:, j] for j, name in enumerate(self.free)}
        return self.params.replace(**fields), redrawn

    def delta_stderr(self, gradient: Mapping[str, float]) -> float:
        """The delta method: the standard error of a quantity q(theta) whose
        derivative in each free parameter is `gradient` (name -> dq/dtheta, in
        q's unit per the parameter's unit; a free parameter missing from it
        counts as 0), sqrt(g^T C g)."""
        g = np.array([float(gradient.get(n, 0.0)) for n in self.free])
        return float(math.sqrt(max(float(g @ self.covariance @ g), 0.0)))
