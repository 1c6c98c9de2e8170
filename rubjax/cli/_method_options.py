"""The integration method's options (--method, --rtol, --atol, --settle,
--steps-per-period, --state-form, --flavor) and the method object they make;
a setting that does not fit the chosen method is refused."""

from __future__ import annotations

import argparse
import math

from .._names import FLAVORS, SETTLE_MAX_TOL, STATE_FORMS
from ._arguments import add_check, api_kwargs, field_defaults
from ._errors import CLIError

__all__ = ["METHODS", "add_method_options", "method_from_args"]


#: --method choices: what each runs
METHODS = {
    "adaptive": "adaptive steps with error control (the default)",
    "fixed": "a fixed whole number of RK4 steps per revolution",
    "reference": "diffrax Dopri8 with a PID controller (slow; reference solutions)",
    "classic": "the classic adaptive integrator (ode45: see --flavor)",
}
_TOLERANT = ("adaptive", "reference", "classic")

#: the settings that fit one method only: option dest -> (method, advice)
_ONLY_WITH = {
    "steps_per_period": (
        "fixed",
        "; adaptive methods choose their steps from --rtol/--atol",
    ),
    "state_form": ("classic", ""),
    "flavor": ("classic", ""),
}

_FIXED = field_defaults("rubjax._methods:FixedStep")
_CLASSIC = field_defaults("rubjax._classic:Classic")


def add_method_options(p: argparse.ArgumentParser) -> None:
    """--method and its settings (each refused with a method it does not fit)."""
    add_check(p, _check_method_options)
    g = p.add_argument_group("integration method")
    g.add_argument(
        "--method",
        default="adaptive",
        choices=tuple(METHODS),
        help="; ".join(f"{k}: {v}" for k, v in METHODS.items()),
    )
    g.add_argument(
        "--rtol",
        type=float,
        default=None,
        metavar="R",
        help=f"relative tolerance ({', '.join(_TOLERANT)}; default the method's)",
    )
    g.add_argument(
        "--atol",
        type=float,
        default=None,
        metavar="A",
        help="absolute tolerance, relative to each point's response scale "
        "(same methods)",
    )
    g.add_argument(
        "--settle",
        type=float,
        default=None,
        metavar="TOL",
        help="end a point once its revolution-end states repeat (period <= 12) "
        "to TOL, its remaining samples filled from the cycle (--method fixed or "
        "adaptive; e.g. 1e-9 with fixed steps; default: every revolution)",
    )
    g.add_argument(
        "--steps-per-period",
        type=int,
        default=None,
        metavar="N",
        help="fixed steps per period of the fastest natural mode "
        f"(--method fixed only; default {_FIXED['steps_per_period']})",
    )
    g.add_argument(
        "--state-form",
        default=None,
        choices=STATE_FORMS,
        help="torsional state variable "
        f"(--method classic only; default {_CLASSIC['state_form']})",
    )
    g.add_argument(
        "--flavor",
        default=None,
        choices=FLAVORS,
        help="whose ode45 the classic integrator follows, MATLAB's or GNU "
        f"Octave's (--method classic only; default {_CLASSIC['flavor']})",
    )


def _check_method_options(args: argparse.Namespace) -> dict[str, float]:
    """Refuse settings that do not fit --method; return the given tolerances."""
    m = args.method
    for dest, (only, advice) in _ONLY_WITH.items():
        if getattr(args, dest) is not None and m != only:
            flag = "--" + dest.replace("_", "-")
            raise CLIError(
                f"{flag} applies only with --method {only} (not {m}){advice}"
            )
    tol = {
        k: getattr(args, k) for k in ("rtol", "atol") if getattr(args, k) is not None
    }
    if tol and m not in _TOLERANT:
        given = " and ".join(f"--{k}" for k in tol)
        verb = "applies" if len(tol) == 1 else "apply"
        raise CLIError(
            f"{given} {verb} only to the adaptive methods ({', '.join(_TOLERANT)}); "
            "--method fixed takes --steps-per-period"
        )
    hi = {"rtol": 1.0, "atol": math.inf}
    for k, v in tol.items():
        if not (math.isfinite(v) and 0 < v < hi[k]):
            raise CLIError(f"--{k} must lie in (0, {hi[k]:g}), got {v:g}")
    settle = getattr(args, "settle", None)
    if settle is not None:
        if m not in ("fixed", "adaptive"):
            raise CLIError(
                f"--settle applies only with --method fixed or adaptive (not {m})"
            )
        if not (math.isfinite(settle) and 0 < settle <= SETTLE_MAX_TOL):
            raise CLIError(
                f"--settle must lie in (0, {SETTLE_MAX_TOL:g}], got {settle:g}"
            )
    return tol


def method_from_args(args: argparse.Namespace):
    """The integration method object of `--method` and its settings."""
    import rubjax

    tol = _check_method_options(args)
    m = args.method
    settle = {"settle": args.settle} if getattr(args, "settle", None) else {}
    if m == "fixed":
        spp = args.steps_per_period
        spp = {} if spp is None else {"steps_per_period": spp}
        return rubjax.FixedStep(**spp, **settle)
    if m == "reference":
        return rubjax.Reference(**tol)
    if m == "classic":
        given = api_kwargs(args, "state_form", "flavor")
        return rubjax.Classic(
            **tol, **{k: v for k, v in given.items() if v is not None}
        )
    return rubjax.AdaptiveStep(**tol, **settle)
