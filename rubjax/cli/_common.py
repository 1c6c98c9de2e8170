"""What the subcommands share: user errors, options, output checks, status lines.

Every option used by more than one subcommand is declared here, once, by one
`add_*_option(s)` function; the subcommand modules only call them. An option
that a library function also takes has that function's default (read from its
signature by `api_defaults`, never repeated), so a command line and the call
it makes mean the same. The `*_from_args` functions turn parsed options into
library objects, and the `check_*` functions refuse, before any computing, an
output location that the writers would refuse or could not write.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import inspect
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

import numpy as np

from .._classic import STATE_FORMS, Classic
from .._contact import CONTACTS, SMOOTH_WIDTH
from .._controller.ode45 import FLAVORS
from .._methods import FixedStep
from .._params import KT_LENGTHS, PARAM_RANGES, Params, check_param_value
from .._settle import SETTLE_MAX_TOL
from .._status import Status
from .._vector_field import EQUATIONS, MODELS

__all__ = [
    "ATTRACTOR_CONTACT",
    "METHODS",
    "CLIError",
    "Checkpoint",
    "add_checkpoint_options",
    "add_command",
    "add_component_option",
    "add_long_run_options",
    "add_max_period_option",
    "add_method_options",
    "add_model_options",
    "add_option",
    "add_out_option",
    "add_param_options",
    "add_physics_options",
    "add_quiet_option",
    "add_range_options",
    "add_run_options",
    "add_scheduler_option",
    "add_speed_option",
    "api_defaults",
    "api_kwargs",
    "check_at_least",
    "check_data_file",
    "check_folder",
    "check_out",
    "check_out_dir",
    "contact_from_args",
    "field_defaults",
    "folder_command",
    "folder_files",
    "long_run_kwargs",
    "method_from_args",
    "model_from_args",
    "params_from_args",
    "parse_set",
    "physics_from_args",
    "report_status",
    "resolve_checkpoint",
    "run_into_folder",
    "save_png",
    "scheduler_from_args",
    "shown",
    "status_label",
    "write_or_fallback",
]


class CLIError(Exception):
    """A user error: printed as one line, exit status 2."""


# ---------------------------------------------------------------------------
# the library's defaults, and subcommands


def api_defaults(fn: Callable) -> dict[str, object]:
    """The defaults of the parameters of the library function `fn`, by name.

    A command module reads them once, when it is imported; its handler looks
    the function up again when it runs (so that it can be replaced, as tests
    do, without changing the options).
    """
    return {
        name: p.default
        for name, p in inspect.signature(fn).parameters.items()
        if p.default is not inspect.Parameter.empty
    }


def field_defaults(cls: type) -> dict[str, object]:
    """The defaults of the fields of a dataclass (an equinox Module), by name."""
    return {
        f.name: f.default
        for f in dataclasses.fields(cls)
        if f.default is not dataclasses.MISSING
    }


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
    The type is the default's unless `type=` is given.
    """
    dest = kw.pop("dest", flag[2:].replace("-", "_"))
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
    """Add the subcommand `name`, run by `handler(args) -> exit status`."""
    p = sub.add_parser(name, help=help, description=description, **kw)
    p.set_defaults(func=handler)
    return p


# ---------------------------------------------------------------------------
# physical parameters: --rts, --kt-length, --set

#: the defaults of `Params` (Table 1)
_PARAMS = field_defaults(Params)


def parse_set(items: list[str] | None) -> dict[str, float]:
    """Parse `--set NAME=VALUE` items into floats (names and ranges checked)."""
    from .._checks import unknown_name_error

    out: dict[str, float] = {}
    for item in items or ():
        if "=" not in item:
            raise CLIError(f"--set expects NAME=VALUE, got {item!r}")
        name, _, text = item.partition("=")
        name = name.strip()
        if name not in Params.NUMERIC:
            raise CLIError(str(unknown_name_error("parameter", name, Params.NUMERIC)))
        try:
            value = float(text)
        except ValueError:
            raise CLIError(f"--set {name}: {text!r} is not a number") from None
        _check_param(f"--set {name}={text.strip()}", name, value)
        out[name] = value
    return out


def _check_param(option: str, name: str, value: float) -> None:
    """Refuse a value outside the parameter's range, naming the option and range."""
    try:
        check_param_value(name, value)
    except ValueError as err:
        raise CLIError(f"{option}: {err}") from None


def params_from_args(args: argparse.Namespace) -> Params:
    """A `Params` from the `--rts`, `--kt-length` and `--set` options."""
    values = parse_set(getattr(args, "set", None))
    rts = getattr(args, "rts", None)
    if rts is not None:
        if "rts" in values:
            raise CLIError(
                "give the torsional stiffness by --rts or --set rts, not both"
            )
        _check_param(f"--rts {rts:g}", "rts", rts)
        values["rts"] = rts
    return Params(kt_length=getattr(args, "kt_length", _PARAMS["kt_length"]), **values)


def add_param_options(
    p: argparse.ArgumentParser, *, rts: bool = True, rts_help: str = ""
) -> None:
    """--rts, --kt-length, --set: the physical parameters (Table 1 by default).

    Args:
        rts: offer --rts (not where rts is swept anyway).
        rts_help: added to the help of --rts.
    """
    names = " ".join(PARAM_RANGES)
    if rts:
        p.add_argument(
            "--rts",
            type=float,
            default=None,
            help=f"relative torsional stiffness (Table 1: {_PARAMS['rts']:g})"
            + rts_help,
        )
    p.add_argument(
        "--kt-length",
        default=_PARAMS["kt_length"],
        choices=KT_LENGTHS,
        help=f"torsional length that derives Kt_ref (default {_PARAMS['kt_length']})",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help=f"set a physical parameter by its Table 1 name ({names}); repeatable",
    )


# ---------------------------------------------------------------------------
# the model: --model, --contact, --width, --equations

#: why the attractor commands (analyse, basins, branches) integrate the
#: switched law unless told otherwise, for their --contact help
ATTRACTOR_CONTACT = (
    "the paper's law, with the shooting's steps cut at the switch so that "
    "multipliers converge at RK4's order; the smooth law's narrow ramp is "
    "not resolved by the steps"
)


def _laws_with_width() -> tuple[str, ...]:
    return tuple(
        name
        for name, cls in CONTACTS.items()
        if "width" in {f.name for f in dataclasses.fields(cls)}
    )


def add_model_options(
    p: argparse.ArgumentParser,
    defaults: Mapping[str, object] | None = None,
    *,
    model: str | None = None,
    contact: str | None = None,
    equations: bool = True,
    width_default: str | None = None,
    contact_help: str = "",
) -> None:
    """--model, --contact, --width (and --equations): which equations to integrate.

    Args:
        defaults: the `api_defaults` of the library function the subcommand
            calls: its `model`, `contact` and `equations` are the defaults.
        model, contact: defaults that differ from `defaults` (or stand in
            for them).
        equations: offer --equations (the subcommand passes it on).
        width_default: how the subcommand's help states the default width
            (default: the library default of the chosen law).
        contact_help: why the default law is the default, for its help.
    """
    defaults = defaults or {}
    model = model or defaults["model"]
    contact = contact or defaults["contact"]
    p.add_argument(
        "--model", default=model, choices=tuple(MODELS), help=f"default {model}"
    )
    why = f": {contact_help}" if contact_help else ""
    p.add_argument(
        "--contact",
        default=contact,
        choices=tuple(CONTACTS),
        help=f"default {contact}{why}",
    )
    laws = " or ".join(_laws_with_width())
    p.add_argument(
        "--width",
        type=float,
        default=None,
        metavar="M",
        help=f"width of the {laws} contact law, m (only with --contact {laws}; "
        + (width_default or f"default: the law's own, {SMOOTH_WIDTH:g} m")
        + ")",
    )
    if equations:
        default = defaults.get("equations", EQUATIONS[0])
        p.add_argument(
            "--equations",
            default=default,
            choices=EQUATIONS,
            help=f"as printed in the paper, or sign-corrected (default {default})",
        )


def contact_from_args(args: argparse.Namespace, default=None):
    """The contact law of `--contact` and `--width`.

    Args:
        default: a contact-law instance used when `--contact` names its law
            and `--width` is not given (a subcommand's own default width).
    """
    from .._contact import make_contact

    laws = _laws_with_width()
    if args.width is not None:
        if args.contact not in laws:
            raise CLIError(f"--width applies only with --contact {' or '.join(laws)}")
    elif default is not None and default.name == args.contact:
        return default
    return make_contact(args.contact, args.width)


def model_from_args(args: argparse.Namespace, contact_default=None):
    """The model of `--model`, `--contact`, `--width` and `--equations`."""
    from .._vector_field import make_model

    return make_model(
        args.model,
        contact_from_args(args, contact_default),
        getattr(args, "equations", EQUATIONS[0]),
    )


def add_physics_options(
    p: argparse.ArgumentParser,
    defaults: Mapping[str, object],
    *,
    run: bool = True,
    rts_help: str = "",
    contact_help: str = "",
) -> None:
    """The model, the physical parameters and (with `run`) --n-rev, --n-keep.

    `defaults` are the `api_defaults` of the library function the subcommand
    calls; `rts_help` and `contact_help` as in `add_param_options` and
    `add_model_options`.
    """
    add_model_options(p, defaults, contact_help=contact_help)
    add_param_options(p, rts_help=rts_help)
    if run:
        add_run_options(p, defaults)


def physics_from_args(args: argparse.Namespace, contact_default=None):
    """(`Params`, model) of the options of `add_physics_options`."""
    return params_from_args(args), model_from_args(args, contact_default)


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
# the integration method: --method, --rtol, --atol, --steps-per-period,
# --state-form, --flavor

#: --method choices: what each runs
METHODS = {
    "adaptive": "adaptive steps with error control (the default)",
    "fixed": "a fixed whole number of RK4 steps per revolution",
    "reference": "diffrax Dopri8 with a PID controller (slow; reference solutions)",
    "classic": "the classic adaptive integrator (ode45: see --flavor)",
}
_TOLERANT = ("adaptive", "reference", "classic")

#: the settings that fit one method only: option dest -> (method, advice)
_ONLY_WITH = {
    "steps_per_period": (
        "fixed",
        "; adaptive methods choose their steps from --rtol/--atol",
    ),
    "state_form": ("classic", ""),
    "flavor": ("classic", ""),
}

_FIXED, _CLASSIC = field_defaults(FixedStep), field_defaults(Classic)


def add_method_options(p: argparse.ArgumentParser) -> None:
    """--method and its settings (each refused with a method it does not fit)."""
    g = p.add_argument_group("integration method")
    g.add_argument(
        "--method",
        default="adaptive",
        choices=tuple(METHODS),
        help="; ".join(f"{k}: {v}" for k, v in METHODS.items()),
    )
    g.add_argument(
        "--rtol",
        type=float,
        default=None,
        metavar="R",
        help=f"relative tolerance ({', '.join(_TOLERANT)}; default the method's)",
    )
    g.add_argument(
        "--atol",
        type=float,
        default=None,
        metavar="A",
        help="absolute tolerance, relative to each point's response scale "
        "(same methods)",
    )
    g.add_argument(
        "--settle",
        type=float,
        default=None,
        metavar="TOL",
        help="end a point once its revolution-end states repeat (period <= 12) "
        "to TOL, its remaining samples filled from the cycle (--method fixed or "
        "adaptive; e.g. 1e-9 with fixed steps; default: every revolution)",
    )
    g.add_argument(
        "--steps-per-period",
        type=int,
        default=None,
        metavar="N",
        help="fixed steps per period of the fastest natural mode "
        f"(--method fixed only; default {_FIXED['steps_per_period']})",
    )
    g.add_argument(
        "--state-form",
        default=None,
        choices=STATE_FORMS,
        help="torsional state variable "
        f"(--method classic only; default {_CLASSIC['state_form']})",
    )
    g.add_argument(
        "--flavor",
        default=None,
        choices=FLAVORS,
        help="whose ode45 the classic integrator follows, MATLAB's or GNU "
        f"Octave's (--method classic only; default {_CLASSIC['flavor']})",
    )


def _check_method_options(args: argparse.Namespace) -> dict[str, float]:
    """Refuse settings that do not fit --method; return the given tolerances."""
    m = args.method
    for dest, (only, advice) in _ONLY_WITH.items():
        if getattr(args, dest) is not None and m != only:
            flag = "--" + dest.replace("_", "-")
            raise CLIError(
                f"{flag} applies only with --method {only} (not {m}){advice}"
            )
    tol = {
        k: getattr(args, k) for k in ("rtol", "atol") if getattr(args, k) is not None
    }
    if tol and m not in _TOLERANT:
        given = " and ".join(f"--{k}" for k in tol)
        verb = "applies" if len(tol) == 1 else "apply"
        raise CLIError(
            f"{given} {verb} only to the adaptive methods ({', '.join(_TOLERANT)}); "
            "--method fixed takes --steps-per-period"
        )
    hi = {"rtol": 1.0, "atol": math.inf}
    for k, v in tol.items():
        if not (math.isfinite(v) and 0 < v < hi[k]):
            raise CLIError(f"--{k} must lie in (0, {hi[k]:g}), got {v:g}")
    settle = getattr(args, "settle", None)
    if settle is not None:
        if m not in ("fixed", "adaptive"):
            raise CLIError(
                f"--settle applies only with --method fixed or adaptive (not {m})"
            )
        if not (math.isfinite(settle) and 0 < settle <= SETTLE_MAX_TOL):
            raise CLIError(
                f"--settle must lie in (0, {SETTLE_MAX_TOL:g}], got {settle:g}"
            )
    return tol


def method_from_args(args: argparse.Namespace):
    """The integration method object of `--method` and its settings."""
    import rubjax

    tol = _check_method_options(args)
    m = args.method
    settle = {"settle": args.settle} if getattr(args, "settle", None) else {}
    if m == "fixed":
        spp = args.steps_per_period
        spp = {} if spp is None else {"steps_per_period": spp}
        return rubjax.FixedStep(**spp, **settle)
    if m == "reference":
        return rubjax.Adaptive(**tol)
    if m == "classic":
        given = api_kwargs(args, "state_form", "flavor")
        return rubjax.Classic(
            **tol, **{k: v for k, v in given.items() if v is not None}
        )
    return rubjax.AdaptiveStep(**tol, **settle)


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
        required=s is None,
        default=None if keep_none else s,
        help="speed ratio s" if s is None else f"speed ratio {when} (default {s:g})",
    )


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
# checkpoints: --checkpoint, --resume, --keep-going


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


def add_checkpoint_options(p: argparse.ArgumentParser, default: str) -> None:
    """--checkpoint, --resume, --keep-going: long runs that survive a kill."""
    p.add_argument(
        "--checkpoint",
        default=None,
        metavar="DIR",
        help=f"folder for finished chunks (default {default}, removed on success)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from the chunks in the checkpoint folder",
    )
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
        return self.folder.is_dir() and any(self.folder.rglob("chunk_*.npz"))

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


# ---------------------------------------------------------------------------
# writing results that took long to compute


def _fallback_paths(command: str) -> Iterator[Path]:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    name = f"rubjax-{command}-{stamp}-{os.getpid()}.npz"
    yield Path.cwd() / name
    yield Path(tempfile.gettempdir()) / name


def _write_fallback(write: Callable[[Path], object], command: str) -> Path | None:
    """Where `write` could save the result instead (None: nowhere)."""
    for fallback in _fallback_paths(command):
        try:
            write(fallback)
        except Exception:  # any writer failure: try the next place
            continue
        return fallback
    return None


def write_or_fallback(
    write: Callable[[Path], object],
    path,
    command: str,
    *,
    kept: Checkpoint | None = None,
) -> bool:
    """Write a computed result to `path`; if that fails, save it elsewhere.

    `write(p)` writes the result to `p` (an `.npz` fallback must work too).
    Returns True on success. When `path` cannot be written, the result goes
    to a fallback file in the current folder or the temporary folder (else,
    with `kept`, it stays in that checkpoint folder); one line on stderr
    names `path`, the reason, that a previous file there is unchanged, and
    where the data are; returns False (exit status 1: the data are safe, but
    not where asked). When they are nowhere (a full disk, a file-size limit,
    no checkpoint), raises the `WriteError` of `path`: the command line
    prints it as one line, exit status 2.
    """
    from .._io import write_error

    existed = Path(path).exists()
    try:
        write(Path(path))
        return True
    except Exception as err:  # any writer failure: never lose the computed data
        failed = err
    fallback = _write_fallback(write, command)
    if fallback is not None:
        note = f"the results were saved to {str(fallback)!r} instead"
    elif kept is not None:
        note = (
            f"the finished chunks are kept in {str(kept.folder)!r}: rerun the same "
            "command with --resume once the output can be written"
        )
    else:
        note = "no fallback location could be written either"
        raise write_error(path, failed, existed, note) from None
    print(f"rubjax: error: {write_error(path, failed, existed, note)}", file=sys.stderr)
    return False


def save_png(fig, path: Path) -> None:
    """Write the matplotlib figure `fig` to `path` (.png, 150 dpi) atomically."""
    from .._io import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=150, format="png")


def folder_files(name: str) -> tuple[str, str]:
    """The files a folder command `name` writes: NAME.npz and NAME.png."""
    return f"{name}.npz", f"{name}.png"


def folder_command(
    name: str, steps: tuple[Callable, ...], help: str, description: str
) -> Callable[[object], None]:
    """The `register(subparsers)` of a command that `run_into_folder` runs.

    Args:
        name: the subcommand; it writes NAME.npz and NAME.png into --out.
        steps: (compute, draw, summary, options): the first three as in
            `run_into_folder`; `options(parser)` adds the command's options
            (--out, a folder, is added here).
        help, description: the subcommand's help line and its description.
    """
    compute, draw, summary, options = steps

    def register(sub) -> None:
        handler = functools.partial(run_into_folder, name, compute, draw, summary)
        p = add_command(sub, name, handler, help, description)
        options(p)
        add_out_option(p)

    register.__doc__ = f"Add the `{name}` subcommand."
    return register


def run_into_folder(
    name: str,
    compute: Callable[[argparse.Namespace, Params, object], object],
    draw: Callable[[argparse.Namespace, object, Params, object], object],
    summary: Callable[[argparse.Namespace, object, object], tuple[str, int]],
    args: argparse.Namespace,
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

    Returns that exit status, or 1 when the result went to a fallback file
    instead (see `write_or_fallback`; the figure is then not drawn).
    """
    files = folder_files(name)
    folder = check_out_dir(args.out, files)
    npz, png = (folder / f for f in files)
    params, model = physics_from_args(args)
    t0 = time.perf_counter()
    result = compute(args, params, model)
    elapsed = time.perf_counter() - t0
    if not write_or_fallback(result.save, npz, name):
        return 1
    save_png(draw(args, result, params, model).figure, png)
    text, status = summary(args, result, model)
    print(f"{text}, {elapsed:.1f} s -> {npz}, {png}")
    return status


# ---------------------------------------------------------------------------
# status lines


def status_label(code: int) -> str:
    try:
        return Status(int(code)).label
    except ValueError:
        return f"status {int(code)}"


def report_status(status, label: str, keep_going: bool) -> int:
    """Print one line for failed grid points; the exit status they imply."""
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
