"""`rubjax basins`: basins of attraction on a grid of starts -> basins.npz, .png."""

from __future__ import annotations

import time
from pathlib import Path

from ._common import (
    CLIError,
    add_model_options,
    add_param_options,
    add_run_options,
    check_out_dir,
    model_from_args,
    params_from_args,
    write_or_fallback,
)

__all__ = ["register"]

FILES = ("basins.npz", "basins.png")


def _range(text: str, option: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        lo, hi = (float(v) for v in parts)
    except ValueError:
        raise CLIError(f"{option} expects MIN,MAX in metres, got {text!r}") from None
    if not lo <= hi:
        raise CLIError(f"{option}: MIN must not exceed MAX, got {text!r}")
    return lo, hi


def _cmd_basins(args) -> int:
    from .._attractors.basins import basins
    from .._attractors.plot import basins as plot_basins

    out = check_out_dir(args.out, FILES)
    x0 = _range(args.x0, "--x0")
    y0 = _range(args.y0, "--y0")
    if args.grid < 1:
        raise CLIError(f"--grid must be a positive integer, got {args.grid}")
    params = params_from_args(args)
    model = model_from_args(args)
    t0 = time.perf_counter()
    res = basins(
        params,
        args.s,
        x0=x0,
        y0=y0,
        grid=args.grid,
        model=model,
        n_rev=args.n_rev,
        n_keep=args.n_keep,
        tol=args.tol,
        max_period=args.max_period,
    )
    elapsed = time.perf_counter() - t0
    npz = out / FILES[0]
    if not write_or_fallback(res.save, npz, "basins"):
        return 1
    ax = plot_basins(res, title=f"{model.name}: basins at s = {args.s:g}")
    ax.figure.savefig(Path(out) / FILES[1], dpi=150)
    for row in res.table():
        stab = row["stability"] or "-"
        print(
            f"  label {row['label']}: {row['class']}, {100 * row['fraction']:.1f} % "
            f"of the starts, {stab}"
        )
    print(
        f"{model.name} s={args.s:g}: {args.grid}x{args.grid} starts, "
        f"{res.n_attractors} attractor class(es), {elapsed:.1f} s -> {npz}, "
        f"{Path(out) / FILES[1]}"
    )
    return 0


def register(sub) -> None:
    """Add the `basins` subcommand."""
    p = sub.add_parser(
        "basins",
        help="which attractor each start on a grid of displacements reaches "
        "-> basins.npz, basins.png",
        description="Run the model from an N x N grid of initial displacements "
        "(x0, y0; the rest of the state at rest) as one batched program, identify "
        "the attractor each reaches from its Poincaré samples, and label them "
        "canonically (by period, then by the smallest Poincaré point).",
    )
    p.add_argument("--s", type=float, required=True, help="speed ratio s")
    p.add_argument("--x0", default="-1e-5,1e-5", help="MIN,MAX of x0, m")
    p.add_argument("--y0", default="-1e-5,1e-5", help="MIN,MAX of y0, m")
    p.add_argument("--grid", type=int, default=5, help="N starts per axis")
    p.add_argument(
        "--tol",
        type=float,
        default=1e-3,
        help="identification tolerance, relative to the largest |x|, |y| sample",
    )
    p.add_argument(
        "--max-period", type=int, default=12, help="largest period identified"
    )
    add_model_options(p)
    add_param_options(p)
    add_run_options(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=_cmd_basins)
