"""The physics options: the model (--model, --contact, --width, --equations)
and its parameters (--rts, --kt-length, --set), and the objects they make."""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from typing import TYPE_CHECKING

from .._checks import unknown_name_error
from .._names import (
    CONTACT_NAMES,
    EQUATIONS,
    KT_LENGTHS,
    MODEL_NAMES,
    PARAM_RANGES,
    SMOOTH_WIDTH,
    WIDTH_LAWS,
    check_param_value,
    check_width,
)
from ._arguments import add_check, add_run_options, field_defaults
from ._errors import CLIError

if TYPE_CHECKING:
    from .._params import Params

__all__ = [
    "ATTRACTOR_CONTACT",
    "add_model_options",
    "add_param_options",
    "add_physics_options",
    "contact_from_args",
    "model_from_args",
    "params_from_args",
    "parse_set",
    "physics_from_args",
]


# ---------------------------------------------------------------------------
# physical parameters: --rts, --kt-length, --set

#: the defaults of `Params` (Table 1)
_PARAMS = field_defaults("rubjax._params:Params")


def parse_set(items: list[str] | None) -> dict[str, float]:
    """Parse `--set NAME=VALUE` items into floats (names and ranges checked)."""
    out: dict[str, float] = {}
    for item in items or ():
        if "=" not in item:
            raise CLIError(f"--set expects NAME=VALUE, got {item!r}")
        name, _, text = item.partition("=")
        name = name.strip()
        if name not in PARAM_RANGES:
            raise CLIError(str(unknown_name_error("parameter", name, PARAM_RANGES)))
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
    values = _param_values(args)
    from .._params import Params  # imports JAX: after the checks

    return Params(kt_length=getattr(args, "kt_length", _PARAMS["kt_length"]), **values)


def _param_values(args: argparse.Namespace) -> dict[str, float]:
    """The values of `--rts` and `--set`, checked (their names and ranges)."""
    values = parse_set(getattr(args, "set", None))
    rts = getattr(args, "rts", None)
    if rts is not None:
        if "rts" in values:
            raise CLIError(
                "give the torsional stiffness by --rts or --set rts, not both"
            )
        _check_param(f"--rts {rts:g}", "rts", rts)
        values["rts"] = rts
    return values


def add_param_options(
    p: argparse.ArgumentParser, *, rts: bool = True, rts_help: str = ""
) -> None:
    """--rts, --kt-length, --set: the physical parameters (Table 1 by default).

    Args:
        rts: offer --rts (not where rts is swept anyway).
        rts_help: added to the help of --rts.
    """
    add_check(p, _param_values)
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
    return WIDTH_LAWS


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
    add_check(p, _check_width)
    defaults = defaults or {}
    model = model or defaults["model"]
    contact = contact or defaults["contact"]
    p.add_argument(
        "--model", default=model, choices=MODEL_NAMES, help=f"default {model}"
    )
    why = f": {contact_help}" if contact_help else ""
    p.add_argument(
        "--contact",
        default=contact,
        choices=CONTACT_NAMES,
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

    _check_width(args)
    if args.width is None and default is not None and default.name == args.contact:
        return default
    return make_contact(args.contact, args.width)


def _check_width(args: argparse.Namespace) -> None:
    """Refuse --width with a law that has none, or out of its range."""
    laws = _laws_with_width()
    if args.width is not None:
        if args.contact not in laws:
            raise CLIError(f"--width applies only with --contact {' or '.join(laws)}")
        check_width(args.width)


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
