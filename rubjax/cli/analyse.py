"""`rubjax analyse`: the response from rest: period, Floquet, Lyapunov, class."""

from __future__ import annotations

import json

import numpy as np

from ._common import (
    CLIError,
    add_model_options,
    add_param_options,
    add_run_options,
    model_from_args,
    params_from_args,
    status_label,
)

__all__ = ["analyse", "register"]


def analyse(params, s, model, *, n_rev=500, n_keep=125, max_period=12) -> dict:
    """Period, Floquet moduli, stability and class of the response from rest."""
    from .._attractors.shooting import ShootingError, periodic_orbit
    from .._chaos.classify import classify
    from .._solve import simulate

    sol = simulate(params, s, model=model, n_rev=n_rev, n_keep=n_keep, lyapunov=True)
    status = int(sol.status)
    exponent = float(sol.lyapunov)
    T = float(params.period(s)) if hasattr(params, "period") else None
    cls = classify(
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
    params = params_from_args(args)
    model = model_from_args(args)
    res = analyse(
        params,
        args.s,
        model,
        n_rev=args.n_rev,
        n_keep=args.n_keep,
        max_period=args.max_period,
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
    p = sub.add_parser(
        "analyse",
        help="period, Floquet multipliers and stability of the response from rest",
        description="Run from rest, detect the period of the Poincaré samples "
        "(up to --max-period), solve the periodic orbit by Newton shooting and "
        "report its Floquet multipliers and stability; with --json the last line "
        "is one JSON object.",
    )
    p.add_argument("--s", type=float, required=True, help="speed ratio s")
    add_model_options(p)
    add_param_options(p)
    add_run_options(p)
    p.add_argument(
        "--max-period", type=int, default=12, help="largest period looked for"
    )
    p.add_argument("--json", action="store_true", help="end with one JSON line")
    p.set_defaults(func=_cmd_analyse)
