"""User errors, and the line that reports failed grid points.

A `CLIError` is a mistake of the user's (an option out of range, an output
that cannot be written): the command line prints it as one line and exits
with status 2. `report_status` prints the one line for grid points that
failed and gives the exit status they imply.
"""

from __future__ import annotations

import sys

import numpy as np

__all__ = ["CLIError", "report_status", "status_label"]


class CLIError(Exception):
    """A user error: printed as one line, exit status 2."""


def status_label(code: int) -> str:
    """The label of a status code ("ok", "diverged", ...; "status N" if unknown)."""
    from .._status import Status  # imports JAX: only once a command has run

    try:
        return Status(int(code)).label
    except ValueError:
        return f"status {int(code)}"


def report_status(status, label: str, keep_going: bool) -> int:
    """Print one line for failed grid points; the exit status they imply."""
    from .._status import Status

    status = np.asarray(status)
    bad = status != Status.OK
    if not bad.any():
        return 0
    kinds = ", ".join(
        f"{int((status == c).sum())} {status_label(c)}" for c in np.unique(status[bad])
    )
    print(
        f"rubjax: {label}: {int(bad.sum())} grid points failed ({kinds}); "
        "they are marked in the file's 'status' array",
        file=sys.stderr,
    )
    return 0 if keep_going else 1
