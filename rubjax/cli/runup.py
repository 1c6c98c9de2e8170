"""`rubjax runup`: a run-up or coast-down at a constant rate (Hz/s)."""

from __future__ import annotations

import time

from .._io import save_figure
from . import _arguments as arguments
from ._errors import CLIError, status_label
from ._files import check_out_dir, write_or_fallback
from ._physics_options import add_physics_options, physics_from_args

plot = arguments.library("rubjax.plot")
_runup = arguments.library("rubjax._chaos.runup")
Status = arguments.library("rubjax._status:Status")

__all__ = ["DEFAULTS", "FILES", "register"]

#: the options' defaults: those of `rubjax.runup` and (--component) of
#: `rubjax.plot.runup`
DEFAULTS = arguments.api_defaults("rubjax._chaos.runup:runup")
PLOT = arguments.api_defaults("rubjax.plot:runup")

#: the files written into --out (coastdown.npz with --and-back)
FILES = ("runup.npz", "runup.png", "coastdown.npz")


def _check(args) -> None:
    if args.rate <= 0:
        raise CLIError(f"--rate must be positive (Hz/s), got {args.rate:g}")
    if args.start <= 0 or args.stop <= 0 or args.start == args.stop:
        raise CLIError(
            "--start and --stop must be positive and differ, got "
            f"{args.start:g}, {args.stop:g}"
        )


def _cmd_runup(args) -> int:
    out = check_out_dir(args.out, FILES)
    _check(args)
    params, model = physics_from_args(args)
    t0 = time.perf_counter()
    legs = {FILES[0]: (args.start, args.stop)}
    if args.and_back:
        legs[FILES[2]] = (args.stop, args.start)
    results = []
    for name, (a, b) in legs.items():  # each leg written as soon as it is done
        r = _runup.runup(params, a, b, args.rate, model=model, n_settle=args.n_settle)
        if not write_or_fallback(r.save, out / name, "runup"):
            return 1
        results.append(r)
    title = f"{model.name} model ({plot._params_note(params)})"
    ax = plot.runup(results, component=args.component, title=title)
    save_figure(ax.figure, out / FILES[1])
    back = " and back" if args.and_back else ""
    n_revs = sum(r.speeds_s.size for r in results)
    print(
        f"{model.name} ramp s = {args.start:g} -> {args.stop:g} at {args.rate:g} Hz/s"
        f"{back}: {n_revs} revolutions, {time.perf_counter() - t0:.1f} s -> {out}"
    )
    bad = [r for r in results if r.status != Status.OK]
    if bad:
        print(f"rubjax: runup: the run {status_label(bad[0].status)}")
        return 1
    return 0


def register(sub) -> None:
    """Add the `runup` subcommand."""
    p = arguments.add_command(
        sub,
        "runup",
        _cmd_runup,
        "run-up / coast-down at a constant rate -> runup.npz, runup.png",
        "Settle at --start, then ramp the drive speed to --stop at --rate Hz/s "
        "(a coast-down when stop < start); record the envelope and the 1x "
        "amplitude and phase per revolution.",
    )
    arguments.add_range_options(p, "speed ratio s")
    p.add_argument("--rate", type=float, required=True, help="ramp rate, Hz/s")
    p.add_argument(
        "--and-back",
        action="store_true",
        help="also ramp back from --stop to --start (coastdown.npz)",
    )
    arguments.add_option(
        p, "--n-settle", DEFAULTS, "revolutions at the start speed before the ramp"
    )
    arguments.add_component_option(p, PLOT, FILES[1])
    add_physics_options(p, DEFAULTS, run=False)
    arguments.add_out_option(p)
