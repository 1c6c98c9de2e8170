"""The options of long runs: checkpoints (--checkpoint, --resume,
--keep-going), a Dask cluster (--scheduler) and --quiet, and the
`Checkpoint` folder they name."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import shutil
from collections.abc import Iterator
from pathlib import Path

from ._arguments import add_quiet_option
from ._errors import CLIError
from ._files import check_folder

__all__ = [
    "Checkpoint",
    "add_checkpoint_options",
    "add_long_run_options",
    "add_scheduler_option",
    "long_run_kwargs",
    "resolve_checkpoint",
    "scheduler_from_args",
]


def add_scheduler_option(p: argparse.ArgumentParser) -> None:
    """`--scheduler`: run the sweep's chunks on a Dask cluster."""
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the chunks on a Dask cluster: a scheduler address "
        "(tcp://host:8786) or local:N for N local worker processes "
        "(needs pip install 'rubjax[distributed]')",
    )


def scheduler_from_args(args: argparse.Namespace) -> str | None:
    """`--scheduler`, checked before any computing (dask must be installed)."""
    import importlib.util

    if args.scheduler is not None and importlib.util.find_spec("distributed") is None:
        raise CLIError(
            "--scheduler needs dask.distributed: pip install 'rubjax[distributed]'"
        )
    return args.scheduler


def add_checkpoint_options(
    p: argparse.ArgumentParser,
    default: str,
    *,
    what: str = "chunks",
    keep_going: bool = True,
) -> None:
    """--checkpoint, --resume (and --keep-going): long runs that survive a kill.

    `what` names the finished work kept (a sweep's "chunks"); `keep_going`
    adds --keep-going, for a command whose grid points can fail.
    """
    p.add_argument(
        "--checkpoint",
        default=None,
        metavar="DIR",
        help=f"folder for finished {what} (default {default}, removed on success)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help=f"continue from the {what} in the checkpoint folder",
    )
    if keep_going:
        p.add_argument(
            "--keep-going",
            action="store_true",
            help="exit 0 even if some grid points failed",
        )


@dataclasses.dataclass(frozen=True)
class Checkpoint:
    """Where a command keeps its finished chunks.

    Attributes:
        folder: the checkpoint folder.
        default: True if the command chose it (then it is removed on success).
    """

    folder: Path
    default: bool

    def has_work(self) -> bool:
        """Whether the folder holds a sweep's manifest (here or one level down)."""
        f = self.folder
        return f.is_dir() and any(
            p.is_file() for p in (*f.glob("manifest.json"), *f.glob("*/manifest.json"))
        )

    def has_chunks(self) -> bool:
        """Whether the folder holds finished work: a sweep's chunk, or any
        other finished file (a bifset's seed branch or curve); temporary
        files do not end in `.npz`."""
        return self.folder.is_dir() and any(self.folder.rglob("*.npz"))

    def remove(self) -> None:
        """Delete a default folder (and an emptied parent `.partial/`)."""
        if not self.default:
            return
        shutil.rmtree(self.folder, ignore_errors=True)
        parent = self.folder.parent
        if parent.name == ".partial":
            with contextlib.suppress(OSError):
                parent.rmdir()  # only if empty

    @contextlib.contextmanager
    def guard(self) -> Iterator[None]:
        """On a failure (not an interrupt), remove a default folder this run
        created that holds no finished chunk; success is the caller's to mark."""
        existed = self.folder.exists()
        try:
            yield
        except KeyboardInterrupt:
            raise
        except BaseException:
            if self.default and not existed and not self.has_chunks():
                self.remove()
            raise


def resolve_checkpoint(args: argparse.Namespace, default: Path) -> Checkpoint:
    """The checkpoint folder of `--checkpoint` (else `default`), checked.

    Sets `args.checkpoint` to it, so that an interrupt names it.
    """
    given = args.checkpoint is not None
    ck = Checkpoint(Path(args.checkpoint) if given else Path(default), not given)
    option = "--checkpoint" if given else "the checkpoint folder"
    check_folder(ck.folder, option)
    if args.resume and not given and not ck.has_work():
        raise CLIError(
            f"--resume needs a checkpoint: {str(ck.folder)!r} (the default for this "
            "--out) holds none; give --checkpoint DIR if the run used another folder"
        )
    if not args.resume and ck.has_work():
        raise CLIError(
            f"{option} {str(ck.folder)!r} holds the finished chunks of an earlier "
            "run: add --resume to continue it, or delete the folder to start afresh"
        )
    args.checkpoint = str(ck.folder)
    return ck


def add_long_run_options(p: argparse.ArgumentParser, checkpoint_default: str) -> None:
    """What a long, checkpointed run takes: checkpoints, --scheduler, --quiet.

    `checkpoint_default` says where the chunks go without --checkpoint.
    """
    add_checkpoint_options(p, checkpoint_default)
    add_scheduler_option(p)
    add_quiet_option(p)


def long_run_kwargs(args: argparse.Namespace, ck: Checkpoint) -> dict[str, object]:
    """The library's keywords for the options of `add_long_run_options`."""
    return dict(
        checkpoint=ck.folder,
        resume=args.resume,
        client=scheduler_from_args(args),
        progress=not args.quiet,
    )
