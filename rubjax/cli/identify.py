"""`rubjax identify`: fit mu and beta to steady-state measurements.

Progress lines go to stderr, so that with `--json` stdout holds exactly one
JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from .._identify import FIT_CONTACT
from ._common import (
    CLIError,
    add_model_options,
    add_param_options,
    check_data_file,
    check_out,
    contact_from_args,
    params_from_args,
)

__all__ = ["register"]

_DATA_HELP = """\
--data FILE.npz holds plain arrays (no pickles):
  speeds_hz  (n,)        drive speeds, Hz
  period     int scalar  revolutions per period k of the steady state (default 1)
and at least one of, each (n, L, 2) with the last axis (x, y) in metres:
  samples    L = k       Poincare samples at t = m T, m = 1..k
  orbits     L = k*P     x, y at P equally spaced times per revolution
  spectra    L = H       amplitudes of x, y at j Omega / k, j = 0..H-1
See docs/identification.md."""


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


def _user_terms(err: ValueError) -> str:
    """A data-file error without numpy's advice about unpickling."""
    text = str(err)
    if "pickle" in text:
        head = text.split(" (")[0] if " (" in text else "the data file"
        return f"{head}: it holds object (pickled) data; measurements are plain arrays"
    return text


def _load(args):
    """The measurements of --synthetic or --data (files checked first)."""
    from .._identify import load_measurements, save_measurements, synthesize

    if args.synthetic and args.data is not None:
        raise CLIError("give either --synthetic or --data, not both")
    if not args.synthetic and args.data is None:
        raise CLIError("give --synthetic or --data FILE.npz")
    if args.save_data is not None:
        if not args.synthetic:
            raise CLIError("--save-data writes synthetic data: use it with --synthetic")
        check_out(args.save_data, option="--save-data")
    fitted = {i.partition("=")[0].strip() for i in args.set or ()} & {"mu", "beta"}
    if fitted:
        name = sorted(fitted)[0]
        raise CLIError(
            f"{name} is fitted: give --init-{name} (and --true-{name} with "
            f"--synthetic), not --set {name}"
        )
    base = params_from_args(args)
    contact = contact_from_args(args, FIT_CONTACT)
    if args.data is not None:
        check_data_file(args.data)
        try:
            return load_measurements(args.data), base, contact
        except ValueError as err:
            raise CLIError(f"--data: {_user_terms(err)}") from None
    truth = base.replace(mu=args.true_mu, beta=args.true_beta)
    # Omega = s Omega_s1, from one compiled evaluation of the derived values
    # (eager array operations would compile one small program each).
    omega_s1 = float(truth.derived_arrays()["Omega_s1"])
    hz = [s * omega_s1 / (2 * math.pi) for s in _floats(args.speeds)]
    kinds = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    data = synthesize(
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
    return data, base, contact


def _cmd_identify(args) -> int:
    from .._attractors.shooting import ShootingError
    from .._identify import identify

    try:
        data, base, contact = _load(args)
        res = identify(
            data,
            base.replace(mu=args.init_mu, beta=args.init_beta),
            free=("mu", "beta"),
            model=args.model,
            contact=contact,
            max_iter=args.max_iter,
            n_warmup=args.n_warmup,
            verbose=not args.quiet,
        )
    except ShootingError as err:
        print(f"rubjax: error: {err}", file=sys.stderr)
        return 1
    out = res.to_dict()
    out.update(
        model=args.model,
        contact=args.contact,
        kinds=list(data.kinds),
        speeds_hz=data.speeds_hz.tolist(),
        period=data.period,
    )
    if args.synthetic:
        out.update(
            true_mu=args.true_mu,
            true_beta=args.true_beta,
            noise=args.noise,
            speeds_s=_floats(args.speeds),
            seed=args.seed,
        )
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"mu = {res.mu:.6g} +- {res.stderr[0]:.2g}, beta = {res.beta:.6g} "
            f"+- {res.stderr[1]:.2g} (corr {res.correlation[0, 1]:+.2f}); "
            f"{res.iterations} iterations, loss {res.loss:.4e}, {res.seconds:.1f} s; "
            f"{res.message}"
        )
    return 0 if res.converged else 1


def register(sub) -> None:
    """Add the `identify` subcommand."""
    p = sub.add_parser(
        "identify",
        help="fit friction mu and stiffness ratio beta to steady-state responses",
        description=(
            "Fit mu and beta by Newton shooting + Levenberg-Marquardt (optimistix)."
        ),
        epilog=_DATA_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = p.add_argument_group("data")
    src.add_argument(
        "--synthetic",
        action="store_true",
        help="generate noisy data from --true-mu/--true-beta",
    )
    src.add_argument(
        "--data", default=None, metavar="FILE.npz", help="measurements file"
    )
    src.add_argument("--true-mu", type=float, default=0.5)
    src.add_argument("--true-beta", type=float, default=0.04)
    src.add_argument(
        "--speeds",
        default="0.75,0.9,1.05,1.2",
        help="speed ratios s of the true system (synthetic data)",
    )
    src.add_argument(
        "--noise",
        type=float,
        default=0.01,
        help="relative noise (std / RMS of each measurement)",
    )
    src.add_argument("--seed", type=int, default=0)
    src.add_argument(
        "--kinds",
        default="samples,spectra",
        help="synthetic measurement kinds: samples, orbits, spectra",
    )
    src.add_argument(
        "--save-data",
        default=None,
        metavar="FILE.npz",
        help="also write the synthetic data in the --data format",
    )
    fit = p.add_argument_group("fit")
    fit.add_argument("--init-mu", type=float, default=0.25)
    fit.add_argument("--init-beta", type=float, default=0.08)
    add_model_options(
        fit,
        model="lateral",
        contact=FIT_CONTACT.name,
        equations=False,
        width_default=f"default for identify {float(FIT_CONTACT.width):g} m, "
        "wider than elsewhere so that gradients are smooth",
    )
    fit.add_argument("--max-iter", type=int, default=40)
    fit.add_argument(
        "--n-warmup",
        type=int,
        default=150,
        help="transient revolutions before the first Newton solve",
    )
    add_param_options(fit)
    p.add_argument(
        "--json", action="store_true", help="print one JSON object on stdout"
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=_cmd_identify)
