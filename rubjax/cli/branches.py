"""`rubjax branches`: continue a branch of periodic orbits -> branches.npz, .png."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .._params import PARAM_RANGES
from ._common import (
    CLIError,
    add_model_options,
    add_param_options,
    check_out_dir,
    model_from_args,
    params_from_args,
    write_or_fallback,
)

__all__ = ["register"]

FILES = ("branches.npz", "branches.png")


def _brute_force(params, model, param, s, values, n_steps, n_rev, n_keep):
    """A run-up over `values` (each run starts where the previous one ended)."""
    import jax.numpy as jnp

    from .._attractors.shooting import with_param
    from .._solve import simulate

    u, ys = None, []
    for v in values:
        prm, sv = with_param(params, s, param, jnp.asarray(float(v)))
        sol = simulate(
            prm,
            float(sv),
            model=model,
            n_rev=n_rev,
            n_keep=n_keep,
            steps_per_rev=n_steps,
            y0=u,
        )
        state = np.asarray(sol.state)
        u = state[-1] if np.all(np.isfinite(state[-1])) else None
        ys.append(np.asarray(sol.y))
    return np.asarray(values, float), np.array(ys)


def _cmd_branches(args) -> int:
    from .._attractors.continuation import continuation
    from .._attractors.plot import branches as plot_branches

    out = check_out_dir(args.out, FILES)
    if args.start == args.stop:
        raise CLIError("--start and --stop must differ")
    if args.period < 1:
        raise CLIError(f"--period must be a positive integer, got {args.period}")
    params = params_from_args(args)
    model = model_from_args(args)
    t0 = time.perf_counter()
    res = continuation(
        params,
        args.param,
        args.start,
        args.stop,
        period=args.period,
        s=args.s,
        model=model,
        steps_per_rev=args.steps_per_rev,
        ds_max=args.ds_max,
        max_points=args.max_points,
        switch=not args.no_switch,
        n_warmup=args.n_warmup,
    )
    n_steps = int(res.meta["protocol"]["steps_per_rev"])
    brute = None
    if args.brute > 0:
        values = np.linspace(args.start, args.stop, args.brute)
        brute = _brute_force(
            params, model, args.param, args.s, values, n_steps, args.n_warmup, 40
        )
    elapsed = time.perf_counter() - t0
    npz = out / FILES[0]
    if not write_or_fallback(res.save, npz, "branches"):
        return 1
    ax = plot_branches(res, brute, title=f"{model.name}: period-{args.period} branch")
    ax.figure.savefig(Path(out) / FILES[1], dpi=150)
    for b in res.bifurcations():
        k = int(res.period[res.branch == b["branch"]][0])
        note = "" if b["smooth"] else ", non-smooth"
        print(
            f"  {b['type']} at {args.param} = {b['param']:.8g} "
            f"(branch {b['branch']}, period {k}{note})"
        )
    print(
        f"{model.name}: {len(res.values)} points on {res.n_branches} branch(es), "
        f"{len(res.bif_param)} bifurcation(s), {elapsed:.1f} s -> {npz}, "
        f"{Path(out) / FILES[1]}"
    )
    return 0


def register(sub) -> None:
    """Add the `branches` subcommand."""
    p = sub.add_parser(
        "branches",
        help="continue a branch of periodic orbits (Floquet multipliers, "
        "bifurcations) -> branches.npz, branches.png",
        description="Pseudo-arclength continuation of the period-K orbit that a "
        "run from rest reaches at --start, to --stop, with Floquet multipliers, "
        "folds, period doublings (and a switch onto the doubled branch) and "
        "Neimark-Sacker points; the plot puts the branches over a brute-force "
        "run-up diagram.",
    )
    p.add_argument(
        "--param",
        default="s",
        choices=("s", *PARAM_RANGES),
        help="the continued parameter (default s)",
    )
    p.add_argument("--start", type=float, required=True, help="start of the range")
    p.add_argument("--stop", type=float, required=True, help="end of the range")
    p.add_argument("--period", type=int, default=1, help="period K in revolutions")
    p.add_argument(
        "--s", type=float, default=2.5, help="speed ratio when --param is not s"
    )
    add_model_options(p)
    add_param_options(p)
    p.add_argument(
        "--n-warmup",
        type=int,
        default=500,
        help="revolutions from rest before the first orbit, and per brute-force "
        "point (default 500)",
    )
    p.add_argument(
        "--steps-per-rev", type=int, default=None, help="fixed RK4 steps per revolution"
    )
    p.add_argument(
        "--ds-max", type=float, default=0.05, help="largest arclength step (scaled)"
    )
    p.add_argument("--max-points", type=int, default=400, help="points per branch")
    p.add_argument(
        "--no-switch", action="store_true", help="do not switch at period doublings"
    )
    p.add_argument(
        "--brute",
        type=int,
        default=21,
        metavar="N",
        help="brute-force run-up points under the branches (0: none; default 21)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=_cmd_branches)
