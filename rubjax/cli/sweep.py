"""`rubjax sweep`: a 1-D parameter sweep -> Poincaré samples (.npz or .nc)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .._checks import check_sweep_grid
from .._names import SWEEPABLE
from . import _arguments as arguments
from ._errors import CLIError, report_status
from ._files import check_out, write_or_fallback
from ._long_run_options import add_long_run_options, long_run_kwargs, resolve_checkpoint
from ._method_options import add_method_options, method_from_args
from ._physics_options import add_physics_options, physics_from_args

_sweep = arguments.library("rubjax._sweep")

__all__ = ["default_checkpoint", "register"]

#: the options' defaults: those of `rubjax.sweep`, and (--s, which `sweep`
#: requires when s is not swept) of `rubjax.simulate`
DEFAULTS = arguments.api_defaults("rubjax._sweep:sweep")
SPEED = arguments.api_defaults("rubjax._solve:simulate")

#: the suffixes of --out (.nc: NetCDF, with xarray)
SUFFIXES = (".npz", ".nc")


def default_checkpoint(out) -> Path:
    """The checkpoint folder used without --checkpoint: `OUT.partial/`."""
    out = Path(out)
    return out.with_name(out.name + ".partial")


def _values(args) -> np.ndarray:
    if args.values is not None:
        if any(v is not None for v in (args.start, args.stop, args.num)):
            raise CLIError("give either --values or --start/--stop/--num, not both")
        try:
            return np.array([float(v) for v in args.values.split(",") if v.strip()])
        except ValueError:
            raise CLIError(
                f"--values must be numbers separated by commas, got {args.values!r}"
            ) from None
    if None in (args.start, args.stop, args.num):
        raise CLIError("give --values V1,V2,... or all of --start, --stop and --num")
    if args.num < 1:
        raise CLIError(f"--num must be at least 1, got {args.num}")
    return np.linspace(args.start, args.stop, args.num)


def _check_swept(args) -> float | None:
    """The fixed speed ratio; refuse options the swept parameter overrides."""
    if args.param == "s":
        if args.s is not None:
            raise CLIError("--s is the swept parameter here; drop --s")
        return None
    if args.param == "rts" and args.rts is not None:
        raise CLIError("--rts is the swept parameter here; drop --rts")
    if any(item.partition("=")[0].strip() == args.param for item in args.set or ()):
        raise CLIError(
            f"{args.param} is the swept parameter here; drop --set {args.param}"
        )
    return SPEED["s"] if args.s is None else args.s


def _check_grid(args) -> None:
    """--param and its values, by the sweep's own check (before JAX)."""
    check_sweep_grid({args.param: _values(args)}, SWEEPABLE)


def _cmd_sweep(args) -> int:
    check_out(args.out, SUFFIXES)
    s = _check_swept(args)
    values = _values(args)
    params, model = physics_from_args(args)
    method = method_from_args(args)
    ck = resolve_checkpoint(args, default_checkpoint(args.out))
    t0 = time.perf_counter()
    with ck.guard():
        r = _sweep.sweep(
            params,
            {args.param: values},
            s=s,
            model=model,
            method=method,
            **arguments.api_kwargs(
                args, "mode", "direction", "n_rev", "n_keep", "devices", "chunk_size"
            ),
            **long_run_kwargs(args, ck),
        )
    if not write_or_fallback(r.save, args.out, "sweep", kept=ck.folder):
        return 1
    ck.remove()
    print(
        f"{model.name} sweep over {args.param}: {len(values)} points in "
        f"{time.perf_counter() - t0:.1f} s -> {args.out}"
    )
    return report_status(r.status, "sweep", args.keep_going)


def register(sub) -> None:
    """Add the `sweep` subcommand."""
    p = arguments.add_command(
        sub,
        "sweep",
        _cmd_sweep,
        "a 1-D parameter sweep -> Poincaré samples (.npz or .nc)",
        "Simulate every value of one parameter from rest (or by continuation) "
        "and keep one sample per revolution. Finished chunks are checkpointed, "
        "so a killed run continues with --resume.",
    )
    p.add_argument(
        "--param", required=True, help=f"parameter to sweep: {', '.join(SWEEPABLE)}"
    )
    arguments.add_check(p, _check_grid)
    p.add_argument("--values", metavar="V1,V2,...", help="comma-separated values")
    arguments.add_range_options(
        p,
        "value",
        num="number of equally spaced values",
        required=False,
        note=" (with --stop, --num)",
    )
    arguments.add_speed_option(p, SPEED, when="when not swept", keep_none=True)
    arguments.add_option(
        p,
        "--mode",
        DEFAULTS,
        "each point from rest, or from the previous point's final state",
        choices=("independent", "continuation"),
    )
    arguments.add_option(
        p,
        "--direction",
        DEFAULTS,
        "the order of a continuation sweep",
        choices=("up", "down"),
    )
    p.add_argument("--devices", type=int, default=None, help="JAX devices to use")
    p.add_argument(
        "--chunk-size",
        type=int,
        default=DEFAULTS["chunk_size"],
        help="points per chunk, the unit of checkpointing (default: chunks of "
        "about 30 s of expected run time)",
    )
    add_physics_options(p, DEFAULTS, rts_help="; not with --param rts")
    add_method_options(p)
    add_long_run_options(p, "OUT.partial/ beside --out")
    arguments.add_out_option(p, SUFFIXES)
