"""`rubjax waterfall`: spectra of x and y over a speed sweep, and the cascade plot."""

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
    report_status,
    write_or_fallback,
)

__all__ = ["FILES", "register"]

#: the files written into --out
FILES = ("waterfall.npz", "waterfall.png")


def _save_png(ax, path: Path) -> None:
    from .. import _io

    with _io.atomic_path(path) as tmp:
        ax.figure.savefig(tmp, dpi=150, format="png")


def _cmd_waterfall(args) -> int:
    import numpy as np

    from .. import plot
    from .._chaos.spectra import waterfall

    out = check_out_dir(args.out, FILES)
    if args.num < 2:
        raise CLIError(f"--num must be at least 2, got {args.num}")
    if not 0 < args.start < args.stop:
        raise CLIError(
            f"--start and --stop must satisfy 0 < start < stop, got "
            f"{args.start:g}, {args.stop:g}"
        )
    params = params_from_args(args)
    model = model_from_args(args)
    speeds = np.linspace(args.start, args.stop, args.num)
    t0 = time.perf_counter()
    res = waterfall(
        params,
        speeds,
        model=model,
        n_rev=args.n_rev,
        n_keep=args.n_keep,
        f_max_hz=args.f_max,
        n_freq=args.n_freq,
        progress=True,
    )
    if not write_or_fallback(res.save, out / FILES[0], "waterfall"):
        return 1
    ax = plot.waterfall(res, component=args.component, title=f"{model.name} model")
    _save_png(ax, out / FILES[1])
    print(
        f"{model.name} waterfall: {args.num} speeds s = {args.start:g}..{args.stop:g}, "
        f"{res.frequencies_hz.size} frequencies up to {res.frequencies_hz[-1]:.0f} Hz, "
        f"{time.perf_counter() - t0:.1f} s -> {out}"
    )
    return report_status(res.status, "waterfall", keep_going=False)


def register(sub) -> None:
    """Add the `waterfall` subcommand."""
    p = sub.add_parser(
        "waterfall",
        help="spectra of x, y over a speed sweep -> waterfall.npz, waterfall.png",
        description="Run every speed from rest, take the windowed FFT of x and y "
        "over the kept revolutions, and draw the cascade (speed x frequency x "
        "amplitude) with the orders and natural frequencies marked.",
    )
    p.add_argument("--start", type=float, required=True, help="first speed ratio s")
    p.add_argument("--stop", type=float, required=True, help="last speed ratio s")
    p.add_argument("--num", type=int, required=True, help="number of speeds")
    p.add_argument(
        "--f-max",
        type=float,
        default=None,
        metavar="HZ",
        help="top of the frequency axis, Hz (default 2.5 x max(drive, Omega2/2pi))",
    )
    p.add_argument(
        "--n-freq", type=int, default=1024, help="frequency grid points (default 1024)"
    )
    p.add_argument(
        "--component",
        default="y",
        choices=("x", "y"),
        help="component drawn in waterfall.png (both are in the .npz; default y)",
    )
    add_model_options(p, model="lateral", equations=True)
    add_param_options(p)
    add_run_options(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=_cmd_waterfall)
