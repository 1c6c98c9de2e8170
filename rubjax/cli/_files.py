"""The files a command reads and writes: locations checked before any
computing, and results written where asked or, failing that, elsewhere.

The `check_*` functions refuse an input, or an output location that the
writers would refuse or could not write, before anything is computed.
`write_or_fallback` writes a result that took long to compute by the one
write-failure policy of `rubjax._io.write_with_fallback`, with the command
line's fallback places and its exit statuses.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from .._io import WriteError, write_with_fallback
from ._errors import CLIError

__all__ = [
    "check_data_file",
    "check_folder",
    "check_out",
    "check_out_dir",
    "write_or_fallback",
]


# ---------------------------------------------------------------------------
# output locations, checked before any computing


def _probe(folder: Path) -> None:
    """Raise OSError unless a file can be created in the existing `folder`."""
    with tempfile.TemporaryFile(dir=folder):
        pass


def check_folder(path, option: str) -> Path:
    """Refuse a folder that is a file, or that cannot be created or written.

    Nothing is created: the nearest existing ancestor is probed instead.
    """
    folder = base = Path(path)
    try:
        if folder.exists() and not folder.is_dir():
            raise CLIError(f"{option} {str(path)!r} is a file, not a folder")
        base = folder
        while not base.exists() and base != base.parent:
            base = base.parent
        if not base.is_dir():
            raise CLIError(
                f"{option} {str(path)!r} cannot be created: {str(base)!r} is a file"
            )
        _probe(base)
    except OSError as err:
        where = "" if base == folder else f" (in {str(base)!r})"
        raise CLIError(
            f"{option} {str(path)!r} cannot be written{where}: {err.strerror or err}"
        ) from None
    return folder


def check_out(
    path, suffixes: tuple[str, ...] = (".npz",), option: str = "--out"
) -> str:
    """Refuse an output file the writers would refuse or could not write."""
    out = Path(path)
    if out.suffix not in suffixes:
        raise CLIError(f"{option} must end in {' or '.join(suffixes)}, got {path!r}")
    if out.is_dir():
        raise CLIError(f"{option} {path!r} is a folder")
    check_folder(out.parent, f"the folder of {option}")
    if out.suffix == ".nc":
        import importlib.util

        if importlib.util.find_spec("xarray") is None:
            raise CLIError(
                f"{option} {path!r}: NetCDF output needs xarray "
                "(pip install 'rubjax[netcdf]'), or write .npz"
            )
    return path


def check_out_dir(path, files: tuple[str, ...], option: str = "--out") -> Path:
    """Refuse an output folder that cannot be written or holds folders in the way."""
    folder = check_folder(path, option)
    for name in files:
        if (folder / name).is_dir():
            raise CLIError(f"{option} {str(path)!r}: {name!r} there is a folder")
    return folder


def check_data_file(path, option: str = "--data") -> Path:
    """Refuse an input that is missing, a folder, or not an npz (zip) file."""
    from .._io import check_npz_path

    try:
        return check_npz_path(path, "is not a .npz file (numpy.savez writes one)")
    except (OSError, ValueError) as err:
        raise CLIError(f"{option}: {err}") from None


# ---------------------------------------------------------------------------
# writing results that took long to compute


def _fallback_paths(command: str) -> Iterator[Path]:
    """The command line's fallback files: in the current folder, else the
    temporary folder (read only once the result's own file has failed)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    name = f"rubjax-{command}-{stamp}-{os.getpid()}.npz"
    yield Path.cwd() / name
    yield Path(tempfile.gettempdir()) / name


def write_or_fallback(
    write: Callable[[Path], object],
    path,
    command: str,
    *,
    kept: Path | None = None,
) -> bool:
    """Write a computed result to `path`; if that fails, save it elsewhere.

    `write(p)` writes the result to `p` (an `.npz` fallback must work too),
    by `rubjax._io.write_with_fallback`. Returns True on success. When
    `path` cannot be written, the result goes to a fallback file in the
    current folder or the temporary folder (else, with `kept`, it stays in
    that checkpoint folder); one line on stderr names `path`, the reason,
    that a previous file there is unchanged, and where the data are; returns
    False (exit status 1: the data are safe, but not where asked). When they
    are nowhere (a full disk, a file-size limit, no checkpoint), raises the
    `WriteError` of `path`: the command line prints it as one line, exit
    status 2.
    """
    try:
        write_with_fallback(write, path, _fallback_paths(command))
    except WriteError as err:
        if err.fallback is None and kept is None:
            raise
        if err.fallback is None:
            err.note = (
                f"the finished chunks are kept in {str(kept)!r}: rerun the same "
                "command with --resume once the output can be written"
            )
        print(f"rubjax: error: {err}", file=sys.stderr)
        return False
    return True
