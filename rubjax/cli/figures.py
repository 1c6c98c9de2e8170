"""`rubjax figure3`, `rubjax figure4` and `rubjax figures`: the paper's figures."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from . import _arguments as arguments
from ._errors import CLIError, report_status
from ._files import check_out_dir
from ._long_run_options import (
    Checkpoint,
    add_long_run_options,
    long_run_kwargs,
    resolve_checkpoint,
)
from ._method_options import add_method_options, method_from_args
from ._physics_options import add_param_options, params_from_args

__all__ = ["DEFAULTS", "FILES", "default_checkpoint", "register"]

#: the options' defaults: those of `rubjax.sweep`, which `rubjax.figures.figure3`
#: and `figure4` share (read from `sweep`: importing `rubjax.figures` loads
#: matplotlib, which every command would then pay for; tests/test_cli.py checks
#: that the figures' own defaults agree)
DEFAULTS = arguments.api_defaults("rubjax._sweep:sweep")

#: the files each figure writes into --out
FILES = {
    "figure3": ("figure3.npz", "figure3.png", "figure3_classes.png", "orbits.png"),
    "figure4": ("figure4.npz", "figure4.png"),
}

#: the subcommands: name -> (figures drawn, what they are)
COMMANDS = {
    "figure3": (
        ("figure3",),
        "the paper's Figure 3 (both models, 407 speeds) and orbits",
    ),
    "figure4": (("figure4",), "the paper's Figure 4 (s = 2.5, RTS 0.01..5.00)"),
    "figures": (("figure3", "figure4"), "Figures 3 and 4"),
}


def default_checkpoint(out, command: str) -> Path:
    """The checkpoint folder used without --checkpoint: `OUT/.partial/COMMAND/`."""
    return Path(out) / ".partial" / command


def _prepare(args, figures: tuple[str, ...]) -> tuple[dict, Checkpoint]:
    """Check every option and output location; the figure functions' kwargs."""
    files = tuple(f for fig in figures for f in FILES[fig])
    check_out_dir(args.out, files)
    params = params_from_args(args)
    if "figure3" not in figures and any(
        i.partition("=")[0].strip() == "rts" for i in args.set or ()
    ):
        raise CLIError("figure 4 sweeps rts; drop --set rts")
    method = method_from_args(args)
    ck = resolve_checkpoint(args, default_checkpoint(args.out, args.command))
    kwargs = dict(
        params=params,
        method=method,
        **arguments.api_kwargs(args, "reduced", "n_rev", "n_keep"),
        **long_run_kwargs(args, ck),
    )
    return kwargs, ck


def _lost_write(args, ck: Checkpoint, err: OSError) -> int:
    from .._io import WriteError, failure_reason

    what = (
        str(err)
        if isinstance(err, WriteError)  # it names the file and what is left
        else f"could not write into {args.out!r} ({failure_reason(err)})"
    )
    print(
        f"rubjax: error: {what}; the finished sweeps are kept in "
        f"{str(ck.folder)!r}: rerun the same command with --resume once the "
        "folder can be written",
        file=sys.stderr,
    )
    return 1


def _statuses(fig: str, res, keep_going: bool) -> list[int]:
    """The exit statuses that the failed points of one figure imply."""
    if fig == "figure4":
        return [report_status(res.status, "figure 4", keep_going)]
    return [
        report_status(res[m].status, f"figure 3 {m}", keep_going)
        for m in ("lateral", "torsional")
    ]


def _run(args, figures: tuple[str, ...]) -> int:
    from .. import figures as lib

    kwargs, ck = _prepare(args, figures)
    codes = []
    with ck.guard():
        for fig in figures:
            t0 = time.perf_counter()
            try:
                extra = {"lyapunov": args.lyapunov} if fig == "figure3" else {}
                res = getattr(lib, fig)(args.out, **kwargs, **extra)
            except OSError as err:  # the sweeps' chunks are on disk: say where
                if not ck.has_chunks():
                    raise
                return _lost_write(args, ck, err)
            first, *rest = FILES[fig]
            print(
                f"figure {fig[-1]}: {time.perf_counter() - t0:.1f} s -> "
                f"{Path(args.out) / first}, {', '.join(rest)}"
            )
            codes += _statuses(fig, res, args.keep_going)
    ck.remove()
    return max(codes)


def _register_one(sub, name: str, figures: tuple[str, ...], text: str) -> None:
    files = ", ".join(f for fig in figures for f in FILES[fig])
    p = arguments.add_command(
        sub,
        name,
        lambda args: _run(args, figures),
        text,
        f"{text[0].upper()}{text[1:]}: writes {files} into --out. Finished "
        "chunks are checkpointed, so a killed run continues with --resume.",
    )
    p.add_argument("--reduced", action="store_true", help="thinned grids (quick look)")
    if "figure3" in figures:
        p.add_argument(
            "--lyapunov",
            action="store_true",
            help="classify Figure 3's speeds by Lyapunov exponents as well as "
            "samples (figure3_classes.png; about 1.9x the CPU time)",
        )
    # Figure 4 sweeps rts: no --rts there (and --set rts is refused).
    add_param_options(
        p,
        rts="figure3" in figures,
        rts_help="" if name == "figure3" else " (Figure 3 only; Figure 4 sweeps it)",
    )
    arguments.add_run_options(p, DEFAULTS)
    add_method_options(p)
    add_long_run_options(p, f"OUT/.partial/{name}/")
    arguments.add_out_option(p)


def register(sub) -> None:
    """Add the `figure3`, `figure4` and `figures` subcommands."""
    for name, (figures, text) in COMMANDS.items():
        _register_one(sub, name, figures, text)
