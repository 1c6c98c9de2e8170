"""`rubjax design`: which dwell speeds to measure next (D-optimal design).

With `--data`, the recording (or measurements) is fitted first, and the new
dwells are chosen to add most to what it already tells; without it, the
design is made at the parameters of `--set` (Table 1 by default). Progress
lines go to stderr; with `--json` stdout holds one JSON object.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from ._errors import CLIError
from ._identify_options import (
    add_fit_options,
    add_output_options,
    check_data_path,
    fit_settings,
    free_from_args,
    load_data_file,
)
from ._physics_options import params_from_args

__all__ = ["parse_candidates", "register"]


def parse_candidates(text: str) -> np.ndarray:
    """`--candidates`: START:STOP:NUM (NUM equally spaced speeds, Hz, ends
    included) or a comma-separated list of speeds, Hz."""
    try:
        if ":" in text:
            start, stop, num = text.split(":")
            count = int(num)
            if count < 1:
                raise ValueError
            hz = np.linspace(float(start), float(stop), count)
        else:
            hz = np.array([float(v) for v in text.split(",") if v.strip()])
    except ValueError:
        raise CLIError(
            f"--candidates expects START:STOP:NUM (Hz, NUM >= 1 an integer) or "
            f"comma-separated speeds in Hz, got {text!r}"
        ) from None
    if hz.size == 0 or not np.all(np.isfinite(hz)) or np.any(hz <= 0):
        raise CLIError(
            f"--candidates must be finite positive speeds in Hz, got {text!r}"
        )
    return hz


def _summary(result) -> str:
    """The chosen speeds, each parameter's predicted standard error with its
    unit (and the fit's, with --data), and the candidates left out."""
    from ._identify_options import unit_of

    lines = ["measure next: " + ", ".join(f"{v:.6g}" for v in result.speeds_hz) + " Hz"]
    before = result.stderr_prior
    width = max(len(n) for n in result.free)
    for name in result.free:
        unit = unit_of(name)
        after = f" {unit}" if unit else ""
        now = "" if before is None else f" (now {before[name]:.2g}{after})"
        tail = "" if unit else ", dimensionless"
        lines.append(
            f"  {name:<{width}} predicted stderr {result.stderr[name]:.2g}{after}"
            f"{now}{tail}"
        )
    lines.append(
        f"  assuming {result.noise_m:.3g} m probe noise per resampled point, "
        f"{result.revolutions} revolutions per dwell"
    )
    lines += [f"  left out {line}" for line in result.excluded]
    return "\n".join(lines)


def _refuse_unconverged(prior, path: str) -> None:
    """A `CLIError` (exit 2, one line) for a fit to --data that did not converge."""
    from .._identify.diagnosis import misfit
    from ._identify_options import is_recording

    if misfit(prior.sigma, is_recording(prior)):
        names = ",".join(prior.suggested_free)
        why = f"residuals {prior.sigma:.3g} times the recording's noise estimate; " + (
            f"try --free {names}" if names else "check --model and --contact"
        )
    else:
        why = prior.message.split(";")[0].removeprefix("stopped: ")
    raise CLIError(
        f"the fit to --data {path} did not converge ({why}), so its covariance "
        "is not a basis for a design: fix the fit (rubjax identify --data with "
        "the same options says more), or pass --allow-unconverged"
    )


def _cmd_design(args) -> int:
    hz = parse_candidates(args.candidates)
    if not 1 <= args.dwells <= hz.size:
        raise CLIError(
            f"--dwells must lie in [1, {hz.size}] (the number of candidates), "
            f"got {args.dwells}"
        )
    free = free_from_args(args)
    if args.data is not None:
        check_data_path(args.data)
    from .. import _identify  # imports JAX: after the checks that need none
    from .._identify.engine import ShootingError

    settings = fit_settings(args)
    params = params_from_args(args)
    prior = None
    if args.data is not None:
        data = load_data_file(args)
        try:
            prior = _identify.identify(data, params, free, **settings)
        except ShootingError as err:
            print(f"rubjax: error: {err}", file=sys.stderr)
            return 1
        if not prior.converged and not args.allow_unconverged:
            _refuse_unconverged(prior, args.data)
    settings.pop("max_iter")  # the design itself does not iterate
    result = _identify.design(
        hz,
        args.dwells,
        None if prior is not None else params,
        free,
        prior=prior,
        noise_m=args.noise_m,
        revolutions=args.revolutions,
        **settings,
    )
    out = result.to_dict()
    if prior is not None:
        out["fit"] = prior.to_dict()
    print(json.dumps(out) if args.json else _summary(result))
    return 0


def register(sub) -> None:
    """Add the `design` subcommand."""
    p = sub.add_parser(
        "design",
        help="choose the dwell speeds that would best determine the parameters",
        description=(
            "D-optimal choice of --dwells speeds among --candidates, from the "
            "AD Jacobians of the model's steady state (and of a fit to --data)."
        ),
    )
    p.add_argument(
        "--candidates",
        required=True,
        metavar="START:STOP:NUM",
        help="candidate speeds, Hz: NUM equally spaced from START to STOP, or a "
        "comma-separated list",
    )
    p.add_argument(
        "--dwells", type=int, required=True, metavar="K", help="speeds to choose"
    )
    p.add_argument(
        "--noise-m",
        type=float,
        default=None,
        help="probe noise per resampled point, m (default: the recording's "
        "scatter, else 1e-7)",
    )
    p.add_argument(
        "--revolutions",
        type=int,
        default=None,
        help="revolutions per new dwell (default: the recording's, else 30)",
    )
    p.add_argument(
        "--allow-unconverged",
        action="store_true",
        help="design from the fit to --data even if it did not converge "
        "(refused otherwise, exit 2)",
    )
    add_fit_options(p)
    add_output_options(p)
    p.set_defaults(func=_cmd_design)
