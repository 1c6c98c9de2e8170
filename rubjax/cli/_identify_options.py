"""What `identify` and `design` share: their fit options and data files.

`add_fit_options` declares, once, the options of a fit (the data file, the
free parameters, the recording's processing, the model, the parameters,
output); `fit_settings` turns them into the keyword arguments of
`rubjax._identify.identify`, and `load_data_file` reads `--data`.
"""

from __future__ import annotations

from pathlib import Path

from .._names import FIT_WIDTH
from ._arguments import api_defaults
from ._errors import CLIError
from ._files import check_data_file
from ._physics_options import add_model_options, add_param_options, contact_from_args

__all__ = [
    "add_fit_options",
    "add_output_options",
    "cli_message",
    "fit_settings",
    "free_from_args",
    "is_recording",
    "load_data_file",
    "not_converged_line",
    "unit_label",
    "unit_of",
    "user_terms",
]

DATA_HELP = (
    "a rig's recording (.npz or .csv: two probes and a keyphasor, "
    "docs/files.md) or steady-state measurements (.npz)"
)


def _identify_defaults() -> dict[str, object]:
    # From the module that defines it: the parser is built anew for every
    # command, and a replaced `rubjax._identify.identify` (as tests replace
    # it) must not change the options' defaults.
    return api_defaults("rubjax._identify.fit:identify")


#: `rubjax.identify`'s defaults (model, contact law, free parameters, ...)
IDENTIFY_DEFAULTS = _identify_defaults()

#: --free's default: `rubjax.identify`'s, as the option spells it
FREE_DEFAULT = ",".join(IDENTIFY_DEFAULTS["free"])


def add_fit_options(p, *, data_required: bool = False) -> None:
    """--data, --free, --fixed-phase, --points-per-rev, --max-period, --max-iter,
    --n-warmup, the model (identify's defaults; --contact smooth is 5e-8 m
    wide unless --width says otherwise) and the parameters (--set)."""
    p.add_argument(
        "--data",
        default=None,
        required=data_required,
        metavar="FILE",
        help=DATA_HELP,
    )
    p.add_argument(
        "--free",
        default=FREE_DEFAULT,
        metavar="NAMES",
        help="comma-separated parameters to fit, by their --set names "
        f"(default {FREE_DEFAULT}); starting values from --set, else Table 1",
    )
    p.add_argument(
        "--fixed-phase",
        action="store_true",
        help="recordings: hold the unbalance angle from the keyphasor mark at "
        "--set alpha instead of fitting it",
    )
    p.add_argument(
        "--points-per-rev",
        type=int,
        default=32,
        help="recordings: orbit points per revolution of the order tracking",
    )
    p.add_argument(
        "--max-period",
        type=int,
        default=8,
        help="recordings: largest period (revolutions) looked for in a dwell",
    )
    add_model_options(
        p,
        IDENTIFY_DEFAULTS,
        equations=False,
        width_default=f"default for a fit {FIT_WIDTH:g} m, "
        "wider than elsewhere so that gradients are smooth",
    )
    p.add_argument("--max-iter", type=int, default=40)
    p.add_argument(
        "--n-warmup",
        type=int,
        default=150,
        help="transient revolutions before the first Newton solve",
    )
    add_param_options(p)


def add_output_options(p) -> None:
    """--json (one JSON object on stdout) and --quiet (no progress lines)."""
    p.add_argument(
        "--json", action="store_true", help="print one JSON object on stdout"
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def free_from_args(args) -> tuple[str, ...]:
    """The names of --free, checked (known to Params, distinct, at least one)."""
    from .._names import validate_free

    try:
        return validate_free(args.free)
    except ValueError as err:
        raise CLIError(f"--free: {err}") from None


def fit_settings(args) -> dict:
    """The keyword arguments of `identify` that come from the fit options."""
    from .._identify import FIT_CONTACT

    return dict(
        phase=not args.fixed_phase,
        points_per_rev=args.points_per_rev,
        max_period=args.max_period,
        model=args.model,
        contact=contact_from_args(args, FIT_CONTACT),
        max_iter=args.max_iter,
        n_warmup=args.n_warmup,
        verbose=not args.quiet,
    )


def unit_of(name: str) -> str:
    """The unit of parameter `name` ("kg m", "deg"; "" for a dimensionless one)."""
    from .._params import PARAM_RANGES

    unit = PARAM_RANGES[name][4]
    return "" if unit == "-" else unit


def unit_label(name: str) -> str:
    """The unit a person reads beside a value of parameter `name` ("kg m",
    "deg (from the keyphasor mark)" for alpha, "(dimensionless)")."""
    if name == "alpha":
        return "deg (from the keyphasor mark)"
    return unit_of(name) or "(dimensionless)"


def is_recording(res) -> bool:
    """Whether a fit's data were a recording (sigma against its noise)."""
    return res.protocol.get("data") == "recording"


def _explained(res, cli: bool) -> str:
    from .._identify.diagnosis import explain, stop_kind

    return explain(
        res.free, res.sigma, is_recording(res), stop_kind(res.message), cli=cli
    )


def cli_message(res) -> str:
    """`res.message` with its advice in the command line's terms (`--free`)."""
    if res.converged:
        return res.message
    return res.message.replace(_explained(res, False), _explained(res, True))


def not_converged_line(res) -> str:
    """The one stderr line of a fit that did not converge: how it stopped,
    the residual against the noise, the likely cause and what to try."""
    from .._identify.diagnosis import stop_kind

    how = res.message.split(";")[0].removeprefix("stopped: ")
    if stop_kind(res.message) == "converged":
        how = "the iteration met its tolerances"
        if res.max_multiplier >= 1.0:
            how += f" on an unstable orbit (|multiplier| {res.max_multiplier:.3f} >= 1)"
    return f"rubjax: identify: not converged ({how}): {_explained(res, True)}"


def user_terms(err: ValueError) -> str:
    """A data-file error without numpy's advice about unpickling."""
    text = str(err)
    if "pickle" in text:
        head = text.split(" (")[0] if " (" in text else "the data file"
        return f"{head}: it holds object (pickled) data; data files are plain arrays"
    return text


def check_data_path(path) -> None:
    """`--data` names a file that exists (checked before JAX is imported;
    what the file holds is checked when it is read)."""
    if Path(path).is_dir():
        raise CLIError(f"--data: {path!r} is a folder, not a file")
    if not Path(path).is_file():
        raise CLIError(f"--data: no such file: {path!r}")


def load_data_file(args):
    """`--data`: a recording (.csv, or .npz with `time_s`), processed into its
    dwells with --points-per-rev and --max-period, or `Measurements`.

    Raises `CLIError` (one line, naming --data) for a missing or unreadable
    file, or a recording that cannot be used.
    """
    from .._identify import load_measurements, load_recording, process_recording
    from .._io import read_arrays

    path = args.data
    check_data_path(path)
    if Path(path).suffix == ".csv":
        reader = load_recording
    else:
        check_data_file(path)
        try:
            names = read_arrays(path, holds="data files")
        except ValueError as err:
            raise CLIError(f"--data: {user_terms(err)}") from None
        reader = load_recording if "time_s" in names else load_measurements
    try:
        data = reader(path)  # its messages name the file
    except ValueError as err:
        raise CLIError(f"--data: {user_terms(err)}") from None
    if reader is load_measurements:
        return data
    try:
        return process_recording(
            data, points_per_rev=args.points_per_rev, max_period=args.max_period
        )
    except ValueError as err:
        raise CLIError(f"--data {path!r}: {err}") from None
