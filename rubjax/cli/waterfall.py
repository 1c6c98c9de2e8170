"""`rubjax waterfall`: spectra of x and y over a speed sweep, and the cascade plot."""

from __future__ import annotations

import numpy as np

from . import _arguments as arguments
from ._errors import CLIError, report_status
from ._folder_commands import folder_command, folder_files
from ._physics_options import add_physics_options

plot = arguments.library("rubjax.plot")
_spectra = arguments.library("rubjax._chaos.spectra")

__all__ = ["DEFAULTS", "FILES", "register"]

#: the options' defaults: those of `rubjax.waterfall` and (--component) of
#: `rubjax.plot.waterfall`
DEFAULTS = arguments.api_defaults("rubjax._chaos.spectra:waterfall")
PLOT = arguments.api_defaults("rubjax.plot:waterfall")

#: the files written into --out
FILES = folder_files("waterfall")


def _compute(args, params, model):
    """The spectra at --num speeds from --start to --stop (checked first)."""
    arguments.check_at_least(args, num=2)
    if not 0 < args.start < args.stop:
        raise CLIError(
            f"--start and --stop must satisfy 0 < start < stop, got "
            f"{args.start:g}, {args.stop:g}"
        )
    return _spectra.waterfall(
        params,
        np.linspace(args.start, args.stop, args.num),
        model=model,
        progress=not args.quiet,
        **arguments.api_kwargs(args, "n_rev", "n_keep", "f_max_hz", "n_freq"),
    )


def _draw(args, res, params, model):
    """The cascade of the --component spectra."""
    title = (
        f"{model.name} model ({plot._params_note(params)})\nspectra of the last"
        f" {args.n_keep} of {args.n_rev} revolutions from rest"
    )
    return plot.waterfall(res, component=args.component, title=title)


def _summary(args, res, model) -> tuple[str, int]:
    """The totals; exit status 1 if some speeds failed (one line says so)."""
    f = res.frequencies_hz
    text = (
        f"{model.name} waterfall: {args.num} speeds s = {args.start:g}..{args.stop:g}, "
        f"{f.size} frequencies up to {f[-1]:.0f} Hz"
    )
    return text, report_status(res.status, "waterfall", keep_going=False)


def _options(p) -> None:
    """The options of `rubjax waterfall`, but --quiet and --out."""
    arguments.add_range_options(p, "speed ratio s", num="number of speeds")
    p.add_argument(
        "--f-max",
        dest="f_max_hz",
        type=float,
        default=DEFAULTS["f_max_hz"],
        metavar="HZ",
        help="top of the frequency axis, Hz (default 2.5 x max(drive, Omega2/2pi))",
    )
    arguments.add_option(p, "--n-freq", DEFAULTS, "frequency grid points")
    arguments.add_component_option(p, PLOT, FILES[1])
    add_physics_options(p, DEFAULTS)


#: adds the `waterfall` subcommand
register = folder_command(
    "waterfall",
    (_compute, _draw, _summary, _options),
    quiet=True,
    help="spectra of x, y over a speed sweep -> waterfall.npz, waterfall.png",
    description="Run every speed from rest, take the windowed FFT of x and y "
    "over the kept revolutions, and draw the cascade (speed x frequency x "
    "amplitude) with the orders and natural frequencies marked.",
)
