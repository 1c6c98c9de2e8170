"""Declaring options: the library's defaults, subcommands, shared arguments.

Every option used by more than one subcommand is declared once, by one
`add_*_option(s)` function here or in the `_*_options` modules beside this
one; the subcommand modules only call them. An option that a library
function also takes has that function's default (read from its definition
by `api_defaults`, never repeated), so a command line and the call it makes
mean the same. The defaults are read from the library's source, and the
library modules a handler calls are held by `library` and imported when it
runs: building the parser and checking the arguments (`add_check`) import no
JAX, so a bad argument is answered at once.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import weakref
from collections.abc import Callable, Mapping

from .._names import check_speed
from ._errors import CLIError
from ._library_source import class_field_defaults, function_defaults

__all__ = [
    "add_check",
    "add_command",
    "add_component_option",
    "add_max_period_option",
    "add_option",
    "add_out_option",
    "add_quiet_option",
    "add_range_options",
    "add_run_options",
    "add_speed_option",
    "api_defaults",
    "api_kwargs",
    "check_at_least",
    "field_defaults",
    "library",
    "shown",
]


# ---------------------------------------------------------------------------
# the library's defaults, and subcommands


def api_defaults(spec: str) -> dict[str, object]:
    """The defaults of the parameters of the library function `spec`, by name.

    `spec` is "module:name" (`"rubjax._solve:simulate"`). The defaults are
    read from the module's source, without importing it (and JAX with it):
    the parser is built, and a bad option answered, before JAX is imported
    (`_library_source`). A command module reads them once, when it is
    imported; its handler imports the function when it runs (so that it can
    be replaced, as tests do, without changing the options).
    """
    return function_defaults(spec)


def field_defaults(spec: str) -> dict[str, object]:
    """The defaults of the fields of a dataclass (an equinox Module), by name;
    `spec` is "module:name" (`"rubjax._params:Params"`), read as `api_defaults`
    reads a function's."""
    return class_field_defaults(spec)


class _Deferred:
    """A library module (or one of its names), imported on first use."""

    def __init__(self, module: str, name: str | None) -> None:
        self._module, self._name = module, name

    def _target(self):
        module = importlib.import_module(self._module)
        return module if self._name is None else getattr(module, self._name)

    def __getattr__(self, attr: str):
        return getattr(self._target(), attr)

    def __call__(self, *args, **kwargs):
        return self._target()(*args, **kwargs)

    def __repr__(self) -> str:
        where = self._module + ("" if self._name is None else f":{self._name}")
        return f"<deferred {where}>"


def library(spec: str):
    """The library module `spec` ("rubjax._solve"), or a name in it
    ("rubjax._status:Status"), imported when first used, not now.

    A command module holds its library modules this way, so that building
    the parser and checking the arguments import no JAX; its handler's
    `_solve.simulate(...)` then imports the module and looks the function up
    on every call (so that tests can replace it).
    """
    module, _, name = spec.partition(":")
    return _Deferred(module, name or None)


def api_kwargs(args: argparse.Namespace, *names: str) -> dict[str, object]:
    """The options `names` as keyword arguments (their dests are the keywords)."""
    return {name: getattr(args, name) for name in names}


def shown(value: object) -> str:
    """A default as a help text states it: `0.05`, `1e-05,1e-05` for a pair."""
    if isinstance(value, tuple | list):
        return ",".join(shown(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def add_option(
    p, flag: str, defaults: Mapping[str, object], help: str, **kw
) -> argparse.Action:
    """`flag`, whose default is the library's `defaults[dest]`, stated in `help`.

    The dest is the flag's name (`--n-freq`: `n_freq`) unless `dest=` is
    given; it is the library's keyword, so `api_kwargs` passes the value on.
    The type is the default's unless `type=` is given. `minimum=N` refuses
    a number below N when the command line is parsed.
    """
    dest = kw.pop("dest", flag[2:].replace("-", "_"))
    if "minimum" in kw:
        kw["action"] = functools.partial(_AtLeast, minimum=kw.pop("minimum"))
    default = defaults[dest]
    if default is not None:
        kw.setdefault("type", type(default))
    return p.add_argument(
        flag,
        dest=dest,
        default=default,
        help=f"{help} (default {shown(default)})",
        **kw,
    )


def add_command(
    sub, name: str, handler: Callable, help: str, description: str, **kw
) -> argparse.ArgumentParser:
    """Add the subcommand `name`, run by `handler(args) -> exit status`.

    The checks its options add (`add_check`) run first, before the handler
    imports the library (and JAX with it).
    """
    p = sub.add_parser(name, help=help, description=description, **kw)
    checks = _CHECKS.setdefault(p, [])

    @functools.wraps(handler)
    def checked(args):
        for check in checks:
            check(args)
        return handler(args)

    p.set_defaults(func=checked)
    return p


#: parser -> the checks of `add_check`, in the order added
_CHECKS: weakref.WeakKeyDictionary[argparse.ArgumentParser, list[Callable]] = (
    weakref.WeakKeyDictionary()
)


def add_check(p: argparse.ArgumentParser, check: Callable) -> None:
    """Run `check(args)` (raising `CLIError` for a bad argument) before the
    handler of the subcommand `p` (of `add_command`): a check that needs no
    JAX answers before the handler imports it."""
    if p in _CHECKS:
        _CHECKS[p].append(check)


class _AtLeast(argparse.Action):
    """An integer option refused when parsed if below `minimum`."""

    def __init__(self, *args, minimum: int, **kw):
        super().__init__(*args, **kw)
        self.minimum = minimum

    def __call__(self, parser, namespace, value, option_string=None):
        if value < self.minimum:
            raise argparse.ArgumentError(
                self, f"must be at least {self.minimum}, got {value}"
            )
        setattr(namespace, self.dest, value)


# ---------------------------------------------------------------------------
# --n-rev, --n-keep


def add_run_options(p: argparse.ArgumentParser, defaults: Mapping[str, object]) -> None:
    """--n-rev, --n-keep: the protocol of every run (from rest).

    Their defaults are `defaults["n_rev"]` and `defaults["n_keep"]`, those of
    the library function the subcommand calls.
    """
    n_rev, n_keep = defaults["n_rev"], defaults["n_keep"]
    p.add_argument(
        "--n-rev",
        type=int,
        default=n_rev,
        help=f"revolutions integrated (default {n_rev})",
    )
    p.add_argument(
        "--n-keep",
        type=int,
        default=n_keep,
        help="revolutions kept at the end, one Poincaré sample each "
        f"(default {n_keep})",
    )


# ---------------------------------------------------------------------------
# arguments several subcommands take: --s, --start/--stop/--num, --component,
# --max-period, --quiet, --out


def add_speed_option(
    p: argparse.ArgumentParser,
    defaults: Mapping[str, object] | None = None,
    *,
    when: str = "",
    keep_none: bool = False,
) -> None:
    """--s, the speed ratio: required, or (`when` it applies) `defaults["s"]`.

    Args:
        defaults: the library function's defaults; None: --s is required.
        when: when --s applies, for its help ("when not swept").
        keep_none: leave --s None when not given (the subcommand applies
            the default itself, after telling whether --s was given).
    """
    s = None if defaults is None else defaults["s"]
    p.add_argument(
        "--s",
        type=float,
        action=_CheckedSpeed,
        required=s is None,
        default=None if keep_none else s,
        help="speed ratio s" if s is None else f"speed ratio {when} (default {s:g})",
    )


class _CheckedSpeed(argparse.Action):
    """--s, refused when parsed if out of range (the library's check, run
    before JAX is imported)."""

    def __call__(self, parser, namespace, value, option_string=None):
        try:
            check_speed(value)
        except ValueError as err:
            raise argparse.ArgumentError(self, str(err)) from None
        setattr(namespace, self.dest, value)


def add_range_options(
    p: argparse.ArgumentParser,
    what: str,
    *,
    num: str = "",
    required: bool = True,
    note: str = "",
) -> None:
    """--start, --stop (and --num, if `num` says what it counts): a range of `what`.

    `note` is added to the help of --start.
    """
    p.add_argument("--start", type=float, required=required, help=f"first {what}{note}")
    p.add_argument("--stop", type=float, required=required, help=f"last {what}")
    if num:
        p.add_argument("--num", type=int, required=required, help=num)


def add_component_option(
    p: argparse.ArgumentParser, defaults: Mapping[str, object], figure: str
) -> None:
    """--component: x or y, drawn in `figure` (`defaults`: the plot function's)."""
    add_option(
        p,
        "--component",
        defaults,
        f"component drawn in {figure}, both being in the .npz",
        choices=("x", "y"),
    )


def add_max_period_option(
    p: argparse.ArgumentParser, defaults: Mapping[str, object]
) -> None:
    """--max-period: the largest period (revolutions) a response is tested for."""
    add_option(p, "--max-period", defaults, "largest period looked for")


def add_quiet_option(p: argparse.ArgumentParser) -> None:
    """--quiet: no progress lines (they go to stderr)."""
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def add_out_option(p: argparse.ArgumentParser, suffixes: tuple[str, ...] = ()) -> None:
    """--out: an output file ending in one of `suffixes`, or (none) a folder."""
    if not suffixes:
        p.add_argument("--out", required=True, metavar="DIR", help="output folder")
        return
    one = len(suffixes) == 1
    p.add_argument(
        "--out",
        required=True,
        metavar="FILE" + (suffixes[0] if one else ""),
        help="output file, " + " or ".join(suffixes),
    )


def check_at_least(args: argparse.Namespace, **minimums: int) -> None:
    """Refuse an integer option below its minimum (`grid=1`: --grid >= 1)."""
    for dest, minimum in minimums.items():
        value = getattr(args, dest)
        if value < minimum:
            flag = "--" + dest.replace("_", "-")
            raise CLIError(f"{flag} must be at least {minimum}, got {value}")
