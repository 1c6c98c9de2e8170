"""`rubjax identify`: fit Table 1's parameters to a rig's recording or to
steady-state measurements; `rubjax design`, its companion (`cli/design.py`),
is registered with it.

Progress lines go to stderr, so that with `--json` stdout holds exactly one
JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from . import design
from ._errors import CLIError
from ._files import check_out
from ._identify_options import (
    add_fit_options,
    add_output_options,
    check_data_path,
    fit_settings,
    free_from_args,
    load_data_file,
)
from ._physics_options import params_from_args

__all__ = ["register"]

#: where `--synthetic` starts mu and beta unless told otherwise
SYNTHETIC_START = {"mu": 0.25, "beta": 0.08}

_DATA_HELP = """\
--data FILE is a rig's recording or steady-state measurements (docs/files.md).
A recording (.npz arrays, or .csv columns with the probe angles on a first
line '# probe_angles_deg: A, B'):
  time_s (N,) s; probe_a_m, probe_b_m (N,) m; probe_angles_deg (2,) deg from
  x towards y; keyphasor_s (K,) pulse times (.csv: a 'keyphasor' signal
  column, pulses at its rising midpoint crossings); segment (N,) int dwell
  of each sample (optional). alpha is then the unbalance angle from the
  keyphasor mark and is fitted unless --fixed-phase.
Measurements (.npz): speeds_hz (n,) Hz; period (int, default 1); and at
  least one of samples (n, k, 2), orbits (n, k*P, 2), spectra (n, H, 2), m."""


def _floats(text: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise CLIError(
            f"--speeds expects comma-separated numbers, got {text!r}"
        ) from None
    if not vals:
        raise CLIError("--speeds is empty")
    return vals


def _start(args, free) -> tuple:
    """The starting parameters: --set, then --init-mu/--init-beta.

    Returns (start, base): `base` is --set alone (the synthetic truth's base).
    """
    base = params_from_args(args)
    given = {item.partition("=")[0].strip() for item in args.set or ()}
    start = {}
    for name in ("mu", "beta"):
        init = getattr(args, f"init_{name}")
        if init is not None and name in given:
            raise CLIError(
                f"give the start of {name} by --set {name}=... or --init-{name}, "
                "not both"
            )
        if init is not None:
            start[name] = init
        elif args.synthetic and name in free and name not in given:
            start[name] = SYNTHETIC_START[name]
    return base.replace(**start), base


def _synthetic(args, base, contact):
    """Noisy synthetic measurements from --true-mu/--true-beta at --speeds."""
    from .. import _identify
    from .._identify import save_measurements

    truth = base.replace(mu=args.true_mu, beta=args.true_beta)
    # Omega = s Omega_s1, from one compiled evaluation of the derived values
    # (eager array operations would compile one small program each).
    omega_s1 = float(truth.derived_arrays()["Omega_s1"])
    hz = [s * omega_s1 / (2 * math.pi) for s in _floats(args.speeds)]
    kinds = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    data = _identify.synthesize(
        truth,
        hz,
        kinds=kinds,
        noise=args.noise,
        seed=args.seed,
        model=args.model,
        contact=contact,
    )
    if args.save_data:
        save_measurements(args.save_data, data)
    return data


def _check(args) -> tuple[str, ...]:
    """The checks that need no JAX (run before it is imported): the data's
    source, the files, and the free parameters, which it returns."""
    if args.synthetic and args.data is not None:
        raise CLIError("give either --synthetic or --data, not both")
    if not args.synthetic and args.data is None:
        raise CLIError("give --synthetic or --data FILE")
    if args.save_data is not None:
        if not args.synthetic:
            raise CLIError("--save-data writes synthetic data: use it with --synthetic")
        check_out(args.save_data, option="--save-data")
    if args.data is not None:
        check_data_path(args.data)
    return free_from_args(args)


def _load(args, settings, free):
    """The data of --synthetic or --data, and the start."""
    start, base = _start(args, free)
    if args.data is not None:
        return load_data_file(args), start, free
    return _synthetic(args, base, settings["contact"]), start, free


def _summary(res) -> str:
    """The human-readable result: one line per parameter with its unit, then
    how the fit ended, its residuals and the dwells, and a warning line when
    the model does not explain a recording to within its noise."""
    from ._identify_options import cli_message, is_recording, unit_label

    width = max(len(n) for n in res.free)
    lines = []
    for name, value, ok in zip(res.free, res.values, res.identifiable, strict=True):
        note = "" if ok else "  (not identifiable)"
        err = f"{res.stderr[name]:.2g}"
        lines.append(
            f"{name:<{width}} = {value:<12.6g} +- {err:<8} {unit_label(name)}{note}"
        )
    if is_recording(res):
        scale = "RMS of the residuals / the recording's noise estimate"
    else:
        scale = "RMS of the residuals / each measurement's RMS"
    lines += [
        f"{cli_message(res)} ({res.iterations} iterations, {res.seconds:.1f} s)",
        f"residuals: sigma {res.sigma:.3g} ({scale}), loss {res.loss:.4e} "
        "(half their sum of squares, dimensionless)",
        "dwells: "
        + ", ".join(f"{float(v):.6g}" for v in res.speeds_hz)
        + " Hz; periods "
        + ", ".join(str(k) for k in res.period)
        + " revolutions",
    ]
    if res.model_explains_noise is False:
        from .._identify.diagnosis import unexplained_note

        lines.append("warning: " + unexplained_note(res.sigma, res.sigma_limit))
    return "\n".join(lines)


def _cmd_identify(args) -> int:
    free = _check(args)
    from .. import _identify
    from .._identify.engine import ShootingError

    settings = fit_settings(args)
    data, start, free = _load(args, settings, free)
    try:
        res = _identify.identify(
            data, start, free, profile_points=args.profiles, **settings
        )
    except ShootingError as err:
        print(f"rubjax: error: {err}", file=sys.stderr)
        return 1
    out = res.to_dict()
    out.update(model=args.model, contact=args.contact, data=args.data or "synthetic")
    if hasattr(data, "kinds"):
        out.update(kinds=list(data.kinds))
    if args.synthetic:
        out.update(
            true_mu=args.true_mu,
            true_beta=args.true_beta,
            noise=args.noise,
            speeds_s=_floats(args.speeds),
            seed=args.seed,
        )
    print(json.dumps(out) if args.json else _summary(res))
    if not res.converged:
        from ._identify_options import not_converged_line

        print(not_converged_line(res), file=sys.stderr)
        return 1
    return 0


#: the options of synthetic data (the truth, the speeds, the noise, the file)
_SYNTHETIC_OPTIONS = (
    ("--true-mu", dict(type=float, default=0.5)),
    ("--true-beta", dict(type=float, default=0.04)),
    (
        "--speeds",
        dict(
            default="0.75,0.9,1.05,1.2",
            help="speed ratios s of the true system (synthetic data)",
        ),
    ),
    (
        "--noise",
        dict(
            type=float,
            default=0.01,
            help="relative noise (std / RMS of each measurement)",
        ),
    ),
    ("--seed", dict(type=int, default=0)),
    (
        "--kinds",
        dict(
            default="samples,spectra",
            help="synthetic measurement kinds: samples, orbits, spectra",
        ),
    ),
    (
        "--save-data",
        dict(
            default=None,
            metavar="FILE.npz",
            help="also write the synthetic data in the --data format",
        ),
    ),
)


def _add_synthetic_options(src) -> None:
    src.add_argument(
        "--synthetic",
        action="store_true",
        help="generate noisy measurements from --true-mu/--true-beta",
    )
    for flag, kw in _SYNTHETIC_OPTIONS:
        src.add_argument(flag, **kw)


def register(sub) -> None:
    """Add the `identify` subcommand, and `design` beside it."""
    p = sub.add_parser(
        "identify",
        help="fit Table 1 parameters to a rig's recording or to steady-state "
        "measurements",
        description=(
            "Fit any of Table 1's parameters by Newton shooting + "
            "Levenberg-Marquardt (optimistix), with their standard errors, "
            "correlations, identifiability and (--profiles) profile likelihoods."
        ),
        epilog=_DATA_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_synthetic_options(p.add_argument_group("synthetic data"))
    fit = p.add_argument_group("fit")
    add_fit_options(fit)
    for name in ("mu", "beta"):
        fit.add_argument(
            f"--init-{name}",
            type=float,
            default=None,
            help=f"start of {name} (as --set {name}; --synthetic: "
            f"{SYNTHETIC_START[name]})",
        )
    fit.add_argument(
        "--profiles",
        type=int,
        default=0,
        metavar="N",
        help="profile likelihood of each parameter on N values (default 0: none)",
    )
    add_output_options(p)
    p.set_defaults(func=_cmd_identify)
    design.register(sub)
