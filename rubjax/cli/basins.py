"""`rubjax basins`: basins of attraction on a grid of starts -> basins.npz, .png."""

from __future__ import annotations

import argparse

from . import _arguments as arguments
from ._folder_commands import folder_command, folder_files
from ._physics_options import ATTRACTOR_CONTACT, add_physics_options

_basins = arguments.library("rubjax._attractors.basins")

__all__ = ["DEFAULTS", "FILES", "register"]

#: the options' defaults: those of `rubjax.basins`
DEFAULTS = arguments.api_defaults("rubjax._attractors.basins:basins")

FILES = folder_files("basins")


def _range(text: str) -> tuple[float, float]:
    """MIN,MAX (metres) of an option; argparse names the option in its error."""
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expects MIN,MAX in metres, got {text!r}"
        ) from None
    if not lo <= hi:
        raise argparse.ArgumentTypeError(f"MIN must not exceed MAX, got {text!r}")
    return lo, hi


def _compute(args, params, model):
    """The basins of the --x0 x --y0 grid of starts (--grid checked first)."""
    arguments.check_at_least(args, grid=1)
    return _basins.basins(
        params,
        args.s,
        model=model,
        progress=not args.quiet,
        **arguments.api_kwargs(
            args, "x0", "y0", "grid", "n_rev", "n_keep", "tol", "max_period"
        ),
    )


def _draw(args, res, params, model):
    """The basin map (µm axes)."""
    from .._attractors.plot import basins as plot_basins

    return plot_basins(res, title=f"{model.name}: basins at s = {args.s:g}")


def _summary(args, res, model) -> tuple[str, int]:
    """One line per attractor class, then the totals; exit status 0."""
    rows = [
        f"  label {row['label']}: {row['class']}, {100 * row['fraction']:.1f} % "
        f"of the starts, {row['stability'] or '-'}"
        for row in res.table()
    ]
    last = (
        f"{model.name} s={args.s:g}: {args.grid}x{args.grid} starts, "
        f"{res.n_attractors} attractor class(es)"
    )
    return "\n".join([*rows, last]), 0


def _options(p) -> None:
    """The options of `rubjax basins`, but --out."""
    arguments.add_speed_option(p)
    for axis in ("x0", "y0"):
        arguments.add_option(
            p, f"--{axis}", DEFAULTS, f"MIN,MAX of {axis}, m", type=_range
        )
    arguments.add_option(p, "--grid", DEFAULTS, "N starts per axis", minimum=1)
    arguments.add_option(
        p,
        "--tol",
        DEFAULTS,
        "identification tolerance, relative to the largest |x|, |y| sample",
    )
    arguments.add_max_period_option(p, DEFAULTS)
    add_physics_options(p, DEFAULTS, contact_help=ATTRACTOR_CONTACT)
    arguments.add_quiet_option(p)


#: adds the `basins` subcommand
register = folder_command(
    "basins",
    (_compute, _draw, _summary, _options),
    "which attractor each start on a grid of displacements reaches "
    "-> basins.npz, basins.png",
    "Run the model from an N x N grid of initial displacements (x0, y0; "
    "the rest of the state at rest) as one batched program, identify the "
    "attractor each reaches from its Poincaré samples, and label them "
    "canonically (by period, then by the smallest Poincaré point).",
)
