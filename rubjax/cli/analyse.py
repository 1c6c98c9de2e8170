"""`rubjax analyse`: the response from rest: period, Floquet, Lyapunov, class."""

from __future__ import annotations

import json

import numpy as np

from . import _arguments as arguments
from ._errors import CLIError, status_label
from ._physics_options import ATTRACTOR_CONTACT, add_physics_options, physics_from_args

_solve = arguments.library("rubjax._solve")
_classify = arguments.library("rubjax._chaos.classify")

__all__ = ["DEFAULTS", "analyse", "register"]

#: the options' defaults: the run from rest is `rubjax.simulate`'s, the period
#: search `rubjax.classify`'s (the orbit is then solved for that model, with
#: `periodic_orbit`)
DEFAULTS = {
    **arguments.api_defaults("rubjax._solve:simulate"),
    "max_period": arguments.api_defaults("rubjax._chaos.classify:classify")[
        "max_period"
    ],
}


def analyse(
    params,
    s,
    model,
    *,
    n_rev=DEFAULTS["n_rev"],
    n_keep=DEFAULTS["n_keep"],
    max_period=DEFAULTS["max_period"],
) -> dict:
    """Period, Floquet moduli, stability and class of the response from rest.

    Args:
        params, s, model: as in `rubjax.simulate` (a model instance).
        n_rev, n_keep: the run from rest, revolutions.
        max_period: the largest period looked for, revolutions.

    Returns a JSON-ready dict (the `--json` line).
    """
    from .._attractors.shooting import ShootingError, periodic_orbit

    sol = _solve.simulate(
        params, s, model=model, n_rev=n_rev, n_keep=n_keep, lyapunov=True
    )
    status = int(sol.status)
    exponent = float(sol.lyapunov)
    T = float(params.period(s)) if hasattr(params, "period") else None
    cls = _classify.classify(
        np.asarray(sol.state)[None],
        lyapunov=[exponent],
        period=T,
        status=[status],
        max_period=max_period,
    )
    period = int(cls.periods[0]) or None
    out = {
        "s": float(s),
        "model": model.name,
        "contact": model.contact.name if hasattr(model, "contact") else None,
        "status": status_label(status),
        "period": period,
        "stable": None,
        "stability": None,
        "floquet_moduli": [],
        "floquet_multipliers": [],
        "lyapunov": exponent if np.isfinite(exponent) else None,
        "class": cls.names[0],
    }
    if period is None:
        return out
    try:
        po = periodic_orbit(
            params,
            s,
            model=model,
            period=period,
            y0=sol,
            steps_per_rev=None,
            record=False,
        )
    except ShootingError:
        return out
    m = po.multipliers()
    out["floquet_moduli"] = [float(v) for v in np.abs(m)]
    out["floquet_multipliers"] = [[float(v.real), float(v.imag)] for v in m]
    out["stability"] = po.stability
    out["stable"] = bool(po.stable)
    return out


def _cmd_analyse(args) -> int:
    if not 1 <= args.max_period <= args.n_keep // 2:
        raise CLIError(
            f"--max-period must lie in 1..n_keep/2 = {args.n_keep // 2}, "
            f"got {args.max_period}"
        )
    params, model = physics_from_args(args)
    res = analyse(
        params,
        args.s,
        model,
        **arguments.api_kwargs(args, "n_rev", "n_keep", "max_period"),
    )
    if res["period"] is None:
        text = f"no period <= {args.max_period} ({res['class']})"
    else:
        mod = ", ".join(f"{v:.6f}" for v in res["floquet_moduli"]) or "n/a"
        text = (
            f"period {res['period']}, Floquet moduli [{mod}], "
            f"{res['stability'] or 'stability unknown (shooting failed)'}"
        )
    print(f"{model.name} s={args.s:g}: {text}; status {res['status']}")
    if args.json:
        print(json.dumps(res))
    return 0


def register(sub) -> None:
    """Add the `analyse` subcommand."""
    p = arguments.add_command(
        sub,
        "analyse",
        _cmd_analyse,
        "period, Floquet multipliers and stability of the response from rest",
        "Run from rest, detect the period of the Poincaré samples (up to "
        "--max-period), solve the periodic orbit by Newton shooting and report "
        "its Floquet multipliers and stability; with --json the last line is "
        "one JSON object.",
    )
    arguments.add_speed_option(p)
    add_physics_options(p, DEFAULTS, contact_help=ATTRACTOR_CONTACT)
    arguments.add_max_period_option(p, DEFAULTS)
    p.add_argument("--json", action="store_true", help="end with one JSON line")
