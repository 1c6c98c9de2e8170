"""`main`: build the parser from the subcommand modules and dispatch.

Nothing imports this module but the package's `__init__`, so there is one
`CLIError` (in `_errors`) however the command is started (`rubjax`,
`python -m rubjax`, `python -m rubjax.cli`).
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import os
import re
import signal
import sys
import warnings
from collections.abc import Iterator

from . import (
    analyse,
    basins,
    bifset,
    branches,
    figures,
    identify,
    risk,
    runup,
    sensitivity,
    simulate,
    sweep,
    waterfall,
)
from ._errors import CLIError

__all__ = ["SUBCOMMAND_MODULES", "build_parser", "main"]

#: the modules that add subcommands, each through `register(subparsers)`
SUBCOMMAND_MODULES = (
    simulate,
    sweep,
    figures,
    identify,
    analyse,
    branches,
    bifset,
    basins,
    waterfall,
    runup,
    risk,
    sensitivity,
)


def build_parser() -> argparse.ArgumentParser:
    """The `rubjax` parser with every subcommand registered.

    A subcommand whose registration fails raises here: it is never dropped.
    """
    parser = argparse.ArgumentParser(
        prog="rubjax", description="Rotor/stator rub with torsion, in JAX."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in SUBCOMMAND_MODULES:
        module.register(sub)

    def _error(message):  # one line, status 2, instead of argparse's usage dump
        print(f"rubjax: error: {message}", file=sys.stderr)
        raise SystemExit(2)

    parser.error = _error
    for sp in (parser, *_subparsers(parser)):
        sp.error = _error
        # argparse takes `-1e-5,1e-5` (after a space) for an option, as it
        # only knows `-1` and `-1.5` as numbers; no rubjax option starts with
        # a digit, so anything that does is a value.
        sp._negative_number_matcher = _NEGATIVE_NUMBER
    return parser


#: a value that begins like a negative number: `-1`, `-1e-5,1e-5`, `-.5:0.5`
_NEGATIVE_NUMBER = re.compile(r"^-\.?\d")


def _subparsers(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    return [sp for _, sp in _subcommands(parser)]


def _suggest_option(parser: argparse.ArgumentParser, message: str) -> str:
    """Add a 'did you mean' to argparse's unrecognized-option message.

    The options suggested are those of `parser` alone (the subcommand's own,
    when it is a subcommand's parser): an option that another subcommand has
    is no help to this one.
    """
    prefix = "unrecognized arguments: "
    if not message.startswith(prefix):
        return message
    known = sorted({o for a in parser._actions for o in a.option_strings})
    for word in message[len(prefix) :].split():
        flag = word.split("=")[0]
        close = difflib.get_close_matches(flag, known, n=1, cutoff=0.6)
        if word.startswith("-") and close and close[0] != flag:
            return f"{message}; did you mean {close[0]!r}?"
    return message


def _parse(parser: argparse.ArgumentParser, argv: list[str] | None):
    """Parse `argv`; an unknown option is reported against its subcommand."""
    args, extra = parser.parse_known_args(argv)
    if extra:
        sub = dict(_subcommands(parser)).get(args.command, parser)
        message = f"unrecognized arguments: {' '.join(extra)}"
        print(f"rubjax: error: {_suggest_option(sub, message)}", file=sys.stderr)
        raise SystemExit(2)
    return args


def _subcommands(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            yield from action.choices.items()


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


#: the start of JAX's warning that it could not write an entry of its
#: persistent compilation cache (`jax._src.compiler`)
_CACHE_WRITE_FAILED = "Error writing persistent compilation cache entry"


@contextlib.contextmanager
def _warnings_as_lines() -> Iterator[list[str]]:
    """Show each warning as one `rubjax: warning:` line, without its source.

    A warning printed the Python way names the installed file and repeats a
    source line, which says nothing to a person at a command line; the
    message alone is what they can act on. (In Python the warnings keep
    their classes and are shown as Python shows them.)

    JAX's warnings that it could not write an entry of its persistent
    compilation cache are held back instead: what stops JAX writing its cache
    (a full disk, a file-size limit) mostly stops the command's own writes
    too, and their one-line error says what matters, where JAX would print
    one warning per compiled program. The held messages are yielded (as a
    list that fills up) for the caller to summarise or drop.
    """
    held: list[str] = []

    def show(message, category, filename, lineno, file=None, line=None):
        text = _one_line(message)
        if text.startswith(_CACHE_WRITE_FAILED):
            held.append(text)
        else:
            stream = file or sys.stderr
            # On a terminal a progress line may be open (rewritten in place):
            # clear it, so the warning stands on a line of its own and the
            # progress goes on below it.
            lead = "\r\033[K" if stream.isatty() else ""
            print(f"{lead}rubjax: warning: {text}", file=stream)

    with warnings.catch_warnings():
        # "always": a failing write is counted each time, not once per place.
        warnings.filterwarnings("always", message=_CACHE_WRITE_FAILED)
        warnings.showwarning = show
        yield held


def _report_cache_failures(held: list[str]) -> None:
    """One line for the cache entries JAX could not write (the command ran)."""
    if held:
        reason = held[0].rpartition(": ")[2]
        print(
            f"rubjax: warning: JAX could not write {len(held)} compiled program(s) "
            f"to its compilation cache ({reason}); later runs compile them again",
            file=sys.stderr,
        )


def _run(args: argparse.Namespace) -> int:
    """Run the subcommand; its exit status (errors: one line on stderr)."""
    try:
        return int(args.func(args) or 0)
    except (CLIError, ValueError, TypeError, OSError) as err:
        print(f"rubjax: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        ck = getattr(args, "checkpoint", None)
        # a command may say what it kept in its own words (`args.kept`)
        what = getattr(args, "kept", None) or f"finished chunks are in {ck}"
        kept = (
            f"; {what} (rerun with --resume)"
            if ck
            else f"; nothing was kept (rubjax {args.command} writes its result "
            "only when it ends): run the command again"
        )
        # leading newline: a progress line on stderr ends without one
        print(f"\nrubjax: interrupted{kept}", file=sys.stderr)
        return 130
    except Exception as err:  # a bug or a JAX/XLA failure: one line, not a traceback
        if os.environ.get("RUBJAX_DEBUG"):
            raise
        print(
            f"rubjax: internal error: {type(err).__name__}: {_one_line(err)} "
            "(set RUBJAX_DEBUG=1 for the traceback)",
            file=sys.stderr,
        )
        return 1


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `rubjax` console script; returns the exit status."""
    # Before JAX starts: every core a JAX device, so sweeps shard over them.
    from .._runtime import (
        release_programs_after_use,
        use_all_cores,
        use_compilation_cache,
    )

    use_all_cores()
    use_compilation_cache()
    args = _parse(build_parser(), argv)

    # SIGTERM (a batch system's kill) unwinds like Ctrl-C: temporary files are
    # removed and finished checkpoint chunks stay.
    def _terminate(signum, frame):
        raise KeyboardInterrupt

    with contextlib.suppress(ValueError):  # not in the main thread: leave it
        signal.signal(signal.SIGTERM, _terminate)
    # One command runs each shooting program once: it holds one at a time.
    with _warnings_as_lines() as held, release_programs_after_use():
        code = _run(args)
    if code == 0:  # otherwise the command's own line covers the same cause
        _report_cache_failures(held)
    return code
