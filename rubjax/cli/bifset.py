"""`rubjax bifset`: bifurcation curves in two parameters over a class map
-> bifset.npz, bifset.png."""

from __future__ import annotations

import argparse

from .._names import PARAM_RANGES
from . import _arguments as arguments
from ._errors import CLIError
from ._folder_commands import folder_command, folder_files
from ._physics_options import ATTRACTOR_CONTACT, add_physics_options

_bifset = arguments.library("rubjax._attractors.bifset")

__all__ = ["DEFAULTS", "FILES", "register"]

#: the options' defaults: those of `rubjax.bifset`
DEFAULTS = arguments.api_defaults("rubjax._attractors.bifset:bifset")

FILES = folder_files("bifset")

#: the parameters a chart can span: s and the numeric fields of Table 1
#: (--rts already sets a value, so its range is --rts-range)
NAMES = ("s", *PARAM_RANGES)


def _flag(name: str) -> str:
    return "--rts-range" if name == "rts" else f"--{name}"


def _dest(name: str) -> str:
    return f"range_{name}"


def _range_or_value(text: str):
    """START:STOP (a range) or one number (a fixed value, for --s)."""
    parts = text.split(":")
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expects START:STOP, got {text!r}") from None
    if len(values) == 1:
        return values[0]
    if len(values) != 2 or not values[0] < values[1]:
        raise argparse.ArgumentTypeError(
            f"expects START:STOP with START < STOP, got {text!r}"
        )
    return values


def _names(text: str) -> tuple[str, str]:
    names = tuple(n.strip() for n in text.split(","))
    if len(names) != 2 or names[0] == names[1]:
        raise argparse.ArgumentTypeError(f"expects two different names, got {text!r}")
    for n in names:
        if n not in NAMES:
            raise argparse.ArgumentTypeError(
                f"{n!r} is not s or a Table 1 parameter ({' '.join(NAMES)})"
            )
    return names


def _source(text: str) -> tuple[str, float]:
    kind, _, value = text.partition("@")
    if kind not in _bifset.CURVE_TYPES or not value:
        raise argparse.ArgumentTypeError(
            f"expects TYPE@VALUE with TYPE one of {', '.join(_bifset.CURVE_TYPES)}, "
            f"got {text!r}"
        )
    try:
        return kind, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expects a number after @, got {text!r}"
        ) from None


def _grid(text: str) -> tuple[int, int]:
    try:
        nx, ny = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expects NXxNY, got {text!r}") from None
    if (nx, ny) != (0, 0) and min(nx, ny) < 2:
        raise argparse.ArgumentTypeError(f"expects NX, NY >= 2 (or 0x0), got {text!r}")
    return nx, ny


def _ranges(args) -> tuple[dict, float]:
    """{name: (start, stop)} of --params, and the speed ratio when s is fixed."""
    ranges, s = {}, 1.0
    for name in NAMES:
        given = getattr(args, _dest(name))
        if given is None:
            continue
        if name == "s" and not isinstance(given, tuple):
            s = given
            continue
        if name not in args.params:
            raise CLIError(f"{_flag(name)} is given, but {name} is not in --params")
        if not isinstance(given, tuple):
            raise CLIError(f"{_flag(name)} expects START:STOP, got {given}")
        ranges[name] = given
    for name in args.params:
        if name not in ranges:
            raise CLIError(
                f"--params names {name}: give its range as {_flag(name)} START:STOP"
            )
    return ranges, s


def _compute(args, params, model):
    """The curves and the map (the names and ranges checked first)."""
    ranges, s = _ranges(args)
    arguments.check_at_least(args, period=1, n_slices=3)
    nx, ny = args.map
    cmap = (
        {"skip": True}
        if nx == 0
        else {"nx": nx, "ny": ny, "n_rev": args.n_rev, "n_keep": args.n_keep}
    )
    options = arguments.api_kwargs(
        args, "period", "source", "n_slices", "steps_per_rev", "n_warmup"
    )
    return _bifset.bifset(
        params,
        args.params,
        ranges,
        model=model,
        s=s,
        class_map=cmap,
        progress=not args.quiet,
        checkpoint=args.checkpoint,
        resume=args.resume,
        **options,
    )


def _draw(args, res, params, model):
    from .._attractors.plot import bifset as plot_bifset

    return plot_bifset(res, title=f"{model.name}: period-{args.period} bifurcations")


def _summary(args, res, model) -> tuple[str, int]:
    """One line per curve and per codimension-two point; exit status 0."""
    p1, p2 = res.names
    lines = []
    for i, (kind, k, end) in enumerate(
        zip(res.curve_type, res.curve_period, res.curve_end, strict=True)
    ):
        c = res.curve(i)
        if len(c["p1"]) == 0:
            lines.append(f"  {kind} (period {k}): not found again")
            continue
        lines.append(
            f"  {kind} (period {k}): {len(c['p1'])} points, {p2} "
            f"{c['p2'][0]:.4g}-{c['p2'][-1]:.4g}, {p1} {c['p1'].min():.6g}-"
            f"{c['p1'].max():.6g}; ends: {end[0]} / {end[1]}"
        )
    for kind, c, a, b in zip(
        res.codim2_type, res.codim2_curve, res.codim2_p1, res.codim2_p2, strict=True
    ):
        lines.append(f"  codim-2 {kind} on curve {c} at {p1} = {a:.6g}, {p2} = {b:.4g}")
    counts = res.class_map.counts() if res.class_map is not None else {}
    shown = ", ".join(f"{n} {v}" for n, v in counts.items())
    lines.append(
        f"{model.name}: {len(res.curve_type)} curve(s), {len(res.codim2_type)} "
        f"codimension-two point(s)" + (f"; map: {shown}" if shown else "")
    )
    return "\n".join(lines), 0


def _options(p) -> None:
    """The options of `rubjax bifset`, but --out."""
    p.add_argument(
        "--params",
        type=_names,
        default=DEFAULTS["names"],
        metavar="P1,P2",
        help="the branch parameter and the second one (default s,mu): s or any "
        "Table 1 name, each with its range as --NAME START:STOP (--rts-range "
        "for rts)",
    )
    for name in NAMES:
        unit = PARAM_RANGES[name][4] if name in PARAM_RANGES else "-"
        unit = "" if unit == "-" else f", {unit}"
        p.add_argument(
            _flag(name),
            dest=_dest(name),
            type=_range_or_value,
            default=None,
            metavar="START:STOP",
            help=argparse.SUPPRESS
            if name not in ("s", "mu", "beta", "rts")
            else (
                f"range of {name}{unit}"
                + (
                    " (or one value: the speed ratio when s is not in --params)"
                    if name == "s"
                    else ""
                )
            ),
        )
    arguments.add_option(
        p, "--period", DEFAULTS, "period K of the branch in revolutions"
    )
    p.add_argument(
        "--from",
        dest="source",
        type=_source,
        default=None,
        metavar="TYPE@VALUE",
        help="follow only this bifurcation of the branch (e.g. period-doubling@2.591)",
    )
    p.add_argument(
        "--n-slices",
        type=int,
        default=DEFAULTS["n_slices"],
        help=f"values of the second parameter (default {DEFAULTS['n_slices']})",
    )
    p.add_argument(
        "--map",
        type=_grid,
        default=(41, 13),
        metavar="NXxNY",
        help="the brute-force class map's grid, each point run --n-rev revolutions "
        "from rest and classified from the last --n-keep (0x0: none; default 41x13)",
    )
    arguments.add_run_options(p, {"n_rev": 300, "n_keep": 100})  # of the map
    arguments.add_option(
        p, "--n-warmup", DEFAULTS, "revolutions from rest to the first orbit"
    )
    p.add_argument(
        "--steps-per-rev",
        type=int,
        default=None,
        help="fixed RK4 steps per revolution (default: the policy's)",
    )
    add_physics_options(p, DEFAULTS, run=False, contact_help=ATTRACTOR_CONTACT)
    arguments.add_quiet_option(p)


def _kept(folder) -> str:
    """What a checkpoint folder holds (the seed branch, k of n curves ...)."""
    from .._attractors.bifset_checkpoint import describe

    return describe(folder)


#: adds the `bifset` subcommand
register = folder_command(
    "bifset",
    (_compute, _draw, _summary, _options),
    "bifurcation curves in two parameters over a class map -> bifset.npz, bifset.png",
    "Continue the period-K branch in the first parameter, follow each "
    "fold, period doubling, Neimark-Sacker point and grazing found on it "
    "through the range of the second parameter (codimension-two points "
    "flagged), and draw the curves over a brute-force map of the two "
    "parameters coloured by class (period k, quasi-periodic, chaotic; from "
    "one lane-engine sweep with Lyapunov exponents). Finished pieces (the "
    "seed branch, each curve, the map's chunks) are checkpointed, so a killed "
    "run continues with --resume.",
    kept=_kept,
)
