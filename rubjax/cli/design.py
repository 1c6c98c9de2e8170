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
    lines = ["measure next: " + ", ".join(f"{v:.6g}" for v in result.speeds_hz) + " Hz"]
    before = result.stderr_prior
    for j, name in enumerate(result.free):
        now = "" if before is None else f" (now {before[j]:.2g})"
        lines.append(f"  {name}: predicted stderr {result.stderr[j]:.2g}{now}")
    lines += [f"  left out {line}" for line in result.excluded]
    return "\n".join(lines)


def _cmd_design(args) -> int:
    from .. import _identify
    from .._identify.engine import ShootingError

    hz = parse_candidates(args.candidates)
    if not 1 <= args.dwells <= hz.size:
        raise CLIError(
            f"--dwells must lie in [1, {hz.size}] (the number of candidates), "
            f"got {args.dwells}"
        )
    free = free_from_args(args)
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
    add_fit_options(p)
    add_output_options(p)
    p.set_defaults(func=_cmd_design)
