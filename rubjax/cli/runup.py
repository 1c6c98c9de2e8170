"""`rubjax runup`: a run-up or coast-down at a constant rate (Hz/s)."""

from __future__ import annotations

import time
from pathlib import Path

from ._common import (
    CLIError,
    add_model_options,
    add_param_options,
    check_out_dir,
    model_from_args,
    params_from_args,
    status_label,
    write_or_fallback,
)

__all__ = ["FILES", "register"]

#: the files written into --out (coastdown.npz with --and-back)
FILES = ("runup.npz", "runup.png", "coastdown.npz")


def _cmd_runup(args) -> int:
    from .. import _io, plot
    from .._chaos.runup import runup

    out = check_out_dir(args.out, FILES)
    if args.rate <= 0:
        raise CLIError(f"--rate must be positive (Hz/s), got {args.rate:g}")
    if args.start <= 0 or args.stop <= 0 or args.start == args.stop:
        raise CLIError(
            "--start and --stop must be positive and differ, got "
            f"{args.start:g}, {args.stop:g}"
        )
    params = params_from_args(args)
    model = model_from_args(args)
    t0 = time.perf_counter()
    legs = [(args.start, args.stop, "runup.npz")]
    if args.and_back:
        legs.append((args.stop, args.start, "coastdown.npz"))
    results = []
    for a, b, name in legs:
        r = runup(params, a, b, args.rate, model=model, n_settle=args.n_settle)
        if not write_or_fallback(r.save, out / name, "runup"):
            return 1
        results.append(r)
    ax = plot.runup(results, component=args.component, title=f"{model.name} model")
    with _io.atomic_path(Path(out) / "runup.png") as tmp:
        ax.figure.savefig(tmp, dpi=150, format="png")
    bad = [r for r in results if r.status != 0]
    back = " and back" if args.and_back else ""
    n_revs = sum(r.speeds_s.size for r in results)
    print(
        f"{model.name} ramp s = {args.start:g} -> {args.stop:g} at {args.rate:g} Hz/s"
        f"{back}: {n_revs} revolutions, {time.perf_counter() - t0:.1f} s -> {out}"
    )
    if bad:
        print(f"rubjax: runup: the run {status_label(bad[0].status)}")
        return 1
    return 0


def register(sub) -> None:
    """Add the `runup` subcommand."""
    p = sub.add_parser(
        "runup",
        help="run-up / coast-down at a constant rate -> runup.npz, runup.png",
        description="Settle at --start, then ramp the drive speed to --stop at "
        "--rate Hz/s (a coast-down when stop < start); record the envelope and "
        "the 1x amplitude and phase per revolution.",
    )
    p.add_argument("--start", type=float, required=True, help="start speed ratio s")
    p.add_argument("--stop", type=float, required=True, help="end speed ratio s")
    p.add_argument("--rate", type=float, required=True, help="ramp rate, Hz/s")
    p.add_argument(
        "--and-back",
        action="store_true",
        help="also ramp back from --stop to --start (coastdown.npz)",
    )
    p.add_argument(
        "--n-settle",
        type=int,
        default=300,
        help="revolutions at the start speed before the ramp (default 300)",
    )
    p.add_argument(
        "--component", default="y", choices=("x", "y"), help="plotted (default y)"
    )
    add_model_options(p, model="lateral", equations=True)
    add_param_options(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=_cmd_runup)
