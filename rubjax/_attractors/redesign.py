"""Design against rub: the smallest relative change that moves a bifurcation.

The problem: find the relative changes x = (theta - theta0) / theta0 of the
chosen parameters of least norm |x| for which the bifurcation's location
p(theta) is a target t. Solved by Gauss-Newton on the sensitivities: with J
the row of d p / d x (theta0 times the sensitivities), each iterate is the
minimum-norm solution of the linearised constraint,

    x_next = J^T (J J^T)^-1 (t - p(x) + J x),

which at convergence is the minimum-norm change to first order (x lies in
J's row space). At each iterate the bifurcation is located afresh at the
new parameters (Newton on its augmented system from the last located point
moved by its sensitivities, `sensitivity_at`), with its sensitivities
there, so the iterates follow it and J is exact at each. A step that would
change a parameter by more than `max_step` (relative) is shortened, and one
after which the bifurcation is not located is halved.

The result is then verified independently: a fresh pseudo-arclength
continuation (`continuation`) at the new parameters over a window about the
target, whose own locator gives the bifurcation of the same type nearest
the target.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["RedesignResult", "redesign"]

#: halvings of a step after which the bifurcation is not located, before giving up
MAX_HALVINGS = 4


@dataclasses.dataclass(frozen=True)
class RedesignResult:
    """A redesign: new parameters, the changes, and the verified location.

    Locations are in the unit of the branch's parameter `param`; parameter
    values in their `Params` units (alpha in degrees).

    Attributes:
        type, param: the bifurcation's type and the branch's parameter.
        target: the location asked for.
        start: the location at the old parameters.
        vary: the parameters changed.
        old, new: name -> value before and after, for `vary`.
        relative: name -> (new - old) / old.
        predicted: the location at the new parameters by the Newton solve of
            the last iterate.
        converged: |predicted - target| < tol.
        iterations: Gauss-Newton iterates taken.
        history: per iterate: `values` (name -> value), `location`, `step`
            (the norm of the relative change from the previous iterate).
        verified: the location that a fresh continuation at the new
            parameters gives (the bifurcation of the same type nearest the
            target), None if it found none.
        verified_ok: |verified - target| <= verify_tol.
        tol, verify_tol: the two tolerances.
        window: (start, stop) of the verifying continuation.
        params: the new parameters (the model's parameter class).
        check: the verifying continuation's `BranchResult` (not in `to_dict`).
    """

    type: str
    param: str
    target: float
    start: float
    vary: tuple[str, ...]
    old: dict[str, float]
    new: dict[str, float]
    relative: dict[str, float]
    predicted: float
    converged: bool
    iterations: int
    history: list
    verified: float | None
    verified_ok: bool
    tol: float
    verify_tol: float
    window: tuple[float, float]
    params: object = None
    check: object = None

    @property
    def change_norm(self) -> float:
        """|x|, the norm of the relative changes."""
        return float(np.linalg.norm(list(self.relative.values())))

    def to_dict(self) -> dict:
        """JSON-ready: everything but `params` and `check` (the new
        parameters are `new`, with the others unchanged)."""
        return {
            "type": self.type,
            "param": self.param,
            "target": self.target,
            "start": self.start,
            "vary": list(self.vary),
            "old": dict(self.old),
            "new": dict(self.new),
            "relative": dict(self.relative),
            "change_norm": self.change_norm,
            "predicted": self.predicted,
            "converged": self.converged,
            "iterations": self.iterations,
            "verified": self.verified,
            "verified_error": None
            if self.verified is None
            else abs(self.verified - self.target),
            "verified_ok": self.verified_ok,
            "tol": self.tol,
            "verify_tol": self.verify_tol,
            "window": list(self.window),
            "history": list(self.history),
        }


def redesign(
    sens_or_branches,
    *,
    target: float,
    vary,
    type: str | None = None,
    near: float | None = None,
    tol: float = 1e-4,
    verify_tol: float = 1e-3,
    max_iter: int = 20,
    max_step: float = 0.25,
    window: float | None = None,
    verify: bool = True,
    progress=None,
) -> RedesignResult:
    """The smallest relative change of `vary` that moves a bifurcation to `target`.

    Args:
        sens_or_branches: the bifurcation's `BifurcationSensitivity`, or a
            `BranchResult` (then `type` and `near` pick the bifurcation).
        target: where the bifurcation is to lie, in the branch parameter's
            unit.
        vary: the parameters changed (names of the model's numeric
            parameters, none of them 0: the change is relative).
        type, near: the bifurcation's type and about where it lies (only with
            a `BranchResult`).
        tol: the iterates stop at |p - target| < tol (default 1e-4).
        verify_tol: the verified location must lie within this of the target
            (default 1e-3).
        max_iter: the most iterates (default 20).
        max_step: the largest relative change of any parameter in one
            iterate (default 0.25); a longer step is shortened.
        window: half-width of the verifying continuation's range about the
            target; None (default): 0.005 times max(|target|, 1).
        verify: run the verifying continuation (default True).
        progress: a `rubjax._sweep.Progress` whose `note` names each iterate
            and the verification, or None (silent).

    Returns:
        A `RedesignResult`.

    Raises:
        ValueError: for an unknown or zero-valued parameter in `vary`, a
            bifurcation not located at the first iterate, or new parameters
            outside their allowed ranges.
    """
    from .sensitivity import bifurcation_sensitivity

    vary = _names(vary)
    if hasattr(sens_or_branches, "sensitivity"):
        sens = sens_or_branches
    else:
        if type is None or near is None:
            raise ValueError(
                "with a BranchResult, give the bifurcation's type and near"
            )
        sens = bifurcation_sensitivity(
            sens_or_branches, type=type, near=near, names=vary, step_check=False
        )
    missing = [n for n in vary if n not in sens.sensitivity]
    if missing:
        raise ValueError(
            f"no sensitivity to {', '.join(missing)} "
            f"(have {', '.join(sens.sensitivity)})"
        )
    theta0 = np.array([float(np.asarray(getattr(sens.params, n))) for n in vary])
    zero = [n for n, v in zip(vary, theta0, strict=True) if v == 0]
    if zero:
        raise ValueError(
            f"{', '.join(zero)} is 0 in the branch's parameters: a relative change "
            "of it means nothing; vary other parameters"
        )
    target, tol, verify_tol = float(target), float(tol), float(verify_tol)
    J = theta0 * np.array([float(sens.sensitivity[n]) for n in vary])
    x = np.zeros(len(vary))
    p = p0 = float(sens.value)
    here = sens  # the last located point: the next Newton solve starts there
    history = [_entry(vary, theta0, x, p, 0.0)]
    iterations = 0
    while abs(p - target) >= tol and iterations < max_iter:
        iterations += 1
        if not np.any(J):
            raise ValueError(
                f"the {sens.type} does not move with {', '.join(vary)} "
                "(all sensitivities 0): vary other parameters"
            )
        step = J * (target - p + J @ x) / (J @ J) - x
        longest = float(np.max(np.abs(step)))
        if longest > max_step:
            step *= max_step / longest
        for _ in range(MAX_HALVINGS + 1):
            theta = theta0 * (1 + x + step)
            found = _located(here, vary, theta)
            if found is not None:
                break
            step = 0.5 * step
        else:
            raise ValueError(
                f"the {sens.type} was lost at iterate {iterations} "
                f"({_shown(vary, theta)}): not located even after "
                f"{MAX_HALVINGS} halvings of the step"
            )
        here = found
        x, p = x + step, float(here.value)
        J = theta0 * np.array([float(here.sensitivity[n]) for n in vary])
        history.append(_entry(vary, theta0, x, p, float(np.linalg.norm(step))))
        if progress is not None:
            progress.note(
                f"iterate {iterations}: {_shown(vary, theta)} -> {sens.param} = "
                f"{p:.8g} (target {target:.8g})"
            )
    theta = theta0 * (1 + x)
    new_params = sens.params.replace(**dict(zip(vary, theta, strict=True)))
    w = 0.005 * max(abs(target), 1.0) if window is None else float(window)
    win = (target - w, target + w)
    verified, check = None, None
    if verify:
        if progress is not None:
            progress.note(
                f"verifying: a fresh continuation at the new parameters over "
                f"{sens.param} = {win[0]:.6g}-{win[1]:.6g}"
            )
        verified, check = _verify(sens, here, new_params, win, target, progress)
    return RedesignResult(
        type=str(sens.type),
        param=str(sens.param),
        target=target,
        start=p0,
        vary=vary,
        old=dict(zip(vary, map(float, theta0), strict=True)),
        new=dict(zip(vary, map(float, theta), strict=True)),
        relative=dict(zip(vary, map(float, x), strict=True)),
        predicted=p,
        converged=abs(p - target) < tol,
        iterations=iterations,
        history=history,
        verified=verified,
        verified_ok=verified is not None and abs(verified - target) <= verify_tol,
        tol=tol,
        verify_tol=verify_tol,
        window=win,
        params=new_params,
        check=check,
    )


def _names(vary) -> tuple[str, ...]:
    names = tuple(
        n.strip() for n in (vary.split(",") if isinstance(vary, str) else vary)
    )
    if not names or len(set(names)) != len(names):
        raise ValueError(f"'vary' must name different parameters, got {vary!r}")
    return names


def _shown(vary, theta) -> str:
    return ", ".join(f"{n} = {v:.6g}" for n, v in zip(vary, theta, strict=True))


def _entry(vary, theta0, x, p, step) -> dict:
    return {
        "values": {n: float(v) for n, v in zip(vary, theta0 * (1 + x), strict=True)},
        "location": float(p),
        "step": step,
    }


def _located(here, vary, theta):
    """`here`'s bifurcation re-located at `theta` (`sensitivity_at`: from
    `here`'s point moved by its sensitivities), or None where Newton does not
    converge.

    A parameter pushed outside its allowed range raises `ValueError` (from
    `Params.replace`): that is no place to look for it, and says so.
    """
    from .sensitivity import sensitivity_at

    params = here.params.replace(**dict(zip(vary, map(float, theta), strict=True)))
    try:
        found = sensitivity_at(here, params)
    except ValueError:  # Newton did not converge: the caller halves the step
        return None
    return found if math.isfinite(float(found.value)) else None


def _verify(sens, here, params, win, target, progress):
    """(the location nearest `target` of a fresh continuation, its result)."""
    from .continuation import continuation

    period = int(sens.period)
    res = continuation(
        params,
        param=sens.param,
        start=win[0],
        stop=win[1],
        period=period,
        s=float(sens.s),
        model=sens.model,
        orbit=np.asarray(here.state),
        steps_per_rev=int(sens.steps_per_rev),
        switch=False,
        progress=False if progress is None else progress,
    )
    found = [
        b["param"]
        for b in res.bifurcations()
        if b["type"] == sens.type and win[0] <= b["param"] <= win[1]
    ]
    if not found:
        return None, res
    return float(min(found, key=lambda v: abs(v - target))), res
