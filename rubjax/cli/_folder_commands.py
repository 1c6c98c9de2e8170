"""Folder commands (basins, bifset, branches, waterfall): one result and its
figure written into the --out folder, NAME.npz and NAME.png."""

from __future__ import annotations

import argparse
import functools
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from .._io import save_figure
from ._arguments import add_command, add_out_option, add_quiet_option
from ._files import check_out_dir, write_or_fallback
from ._physics_options import physics_from_args

if TYPE_CHECKING:
    from .._params import Params

__all__ = ["folder_command", "folder_files", "run_into_folder"]


def folder_files(name: str) -> tuple[str, str]:
    """The files a folder command `name` writes: NAME.npz and NAME.png."""
    return f"{name}.npz", f"{name}.png"


def folder_command(
    name: str,
    steps: tuple[Callable, ...],
    help: str,
    description: str,
    *,
    quiet: bool = False,
    kept: Callable[[object], str] | None = None,
) -> Callable[[object], None]:
    """The `register(subparsers)` of a command that `run_into_folder` runs.

    Args:
        name: the subcommand; it writes NAME.npz and NAME.png into --out.
        steps: (compute, draw, summary, options): the first three as in
            `run_into_folder`; `options(parser)` adds the command's options
            (--out, a folder, is added here).
        help, description: the subcommand's help line and its description.
        quiet: the command prints progress lines: --quiet is added here too
            (after the command's options; `compute` reads `args.quiet`).
        kept: the command checkpoints its finished pieces (--checkpoint,
            default OUT/.partial/NAME/, and --resume are added; `compute`
            reads `args.checkpoint` and `args.resume`): `kept(folder)` says
            what the folder holds, for the line an interrupt prints.
    """
    compute, draw, summary, options = steps

    def register(sub) -> None:
        handler = functools.partial(
            run_into_folder, name, compute, draw, summary, kept=kept
        )
        p = add_command(sub, name, handler, help, description)
        options(p)
        if quiet:
            add_quiet_option(p)
        if kept is not None:
            from ._long_run_options import add_checkpoint_options

            add_checkpoint_options(
                p, f"OUT/.partial/{name}/", what="pieces", keep_going=False
            )
        add_out_option(p)

    register.__doc__ = f"Add the `{name}` subcommand."
    return register


def run_into_folder(
    name: str,
    compute: Callable[[argparse.Namespace, Params, object], object],
    draw: Callable[[argparse.Namespace, object, Params, object], object],
    summary: Callable[[argparse.Namespace, object, object], tuple[str, int]],
    args: argparse.Namespace,
    *,
    kept: Callable[[object], str] | None = None,
) -> int:
    """What basins, branches and waterfall do: one result into the --out folder.

    The handler of the commands of `folder_command`. It checks --out
    (before any computing), builds the parameters and the model of
    `add_physics_options`, runs `compute(args, params, model)` (timed; it
    checks its own options first), writes the result (`.save`) to
    `folder/NAME.npz` and then the figure `draw(args, result, params, model)`
    (a matplotlib Axes) to `folder/NAME.png`, so a figure that fails loses
    none of the data. `summary(args, result, model)` gives the text printed
    (its last line is followed by the time and the files) and the exit status.

    With `kept` (a checkpointed command), the checkpoint folder is checked
    first too (`resolve_checkpoint`: default `folder/.partial/NAME/`), kept
    on an interrupt or a failed write (an interrupt's line then says what it
    holds, in the words of `kept(folder)`, as `args.kept`), and removed once
    the result is written, if it is the default one.

    Returns that exit status, or 1 when the result went to a fallback file
    instead (see `write_or_fallback`; the figure is then not drawn).
    """
    files = folder_files(name)
    folder = check_out_dir(args.out, files)
    npz, png = (folder / f for f in files)
    params, model = physics_from_args(args)
    ck = None
    if kept is not None:
        from ._long_run_options import resolve_checkpoint

        ck = resolve_checkpoint(args, folder / ".partial" / name)
    t0 = time.perf_counter()
    try:
        if ck is None:
            result = compute(args, params, model)
        else:
            with ck.guard():  # kept on an interrupt, or with finished pieces
                result = compute(args, params, model)
    except KeyboardInterrupt:
        if ck is not None:
            args.kept = kept(ck.folder)
        raise
    elapsed = time.perf_counter() - t0
    if not write_or_fallback(
        result.save, npz, name, kept=None if ck is None else ck.folder
    ):
        return 1
    if ck is not None:
        ck.remove()
    save_figure(draw(args, result, params, model).figure, png)
    text, status = summary(args, result, model)
    print(f"{text}, {elapsed:.1f} s -> {npz}, {png}")
    return status
