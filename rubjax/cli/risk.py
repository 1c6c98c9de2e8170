"""`rubjax risk`: the probability of each regime along speed, for a fit
-> risk.npz, risk.png.

The fit's Gaussian (its estimates and covariance, from `rubjax identify
--json`) is sampled; every draw runs at every speed of the grid from rest,
as one batched run, and the regimes are counted. With `--json`, stdout holds
exactly one JSON object (the progress lines and the files go to stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from .._io import save_figure
from . import _arguments as arguments
from ._errors import CLIError, report_status
from ._files import check_out_dir, write_or_fallback
from ._folder_commands import folder_files
from ._physics_options import add_model_options, model_from_args

_risk = arguments.library("rubjax._chaos.risk")
_plot = arguments.library("rubjax._chaos.risk_plot")
_fit_file = arguments.library("rubjax._identify.fit_file")

__all__ = ["DEFAULTS", "FILES", "register"]

#: the options' defaults: those of `rubjax.regime_probability`
DEFAULTS = arguments.api_defaults("rubjax._chaos.risk:regime_probability")

#: the files written into --out
FILES = folder_files("risk")

#: the keys a fit's JSON must have (`FitSummary.from_dict`)


def _range(text: str) -> tuple[float, float]:
    """START:STOP with 0 < START <= STOP (a speed range)."""
    parts = text.split(":")
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expects START:STOP, got {text!r}") from None
    if len(values) != 2 or not 0 < values[0] <= values[1] < float("inf"):
        raise argparse.ArgumentTypeError(
            f"expects START:STOP with 0 < START <= STOP, got {text!r}"
        )
    return values


def _check(args) -> None:
    """The options a run needs, checked before JAX is imported."""
    if (args.s is None) == (args.hz is None):
        raise CLIError("give the speeds as --s START:STOP (speed ratio) or "
                       "--hz START:STOP (drive frequency), one of the two")  # fmt: skip
    arguments.check_at_least(args, num=1, samples=1, n_rev=1, n_keep=1, max_period=1)
    start, stop = args.s or args.hz
    if args.num == 1 and start != stop:
        raise CLIError(f"--num 1 needs START = STOP, got {start:g}:{stop:g}")
    if args.num > 1 and start == stop:
        raise CLIError(f"--num {args.num} needs START < STOP, got {start:g}:{stop:g}")
    if args.n_keep > args.n_rev:
        raise CLIError(
            f"--n-keep must be at most --n-rev = {args.n_rev}, got {args.n_keep}"
        )
    if args.n_keep <= 2 * args.max_period:
        raise CLIError(
            f"--n-keep must exceed 2 x --max-period = {2 * args.max_period}, "
            f"got {args.n_keep}"
        )
    _check_fit_file(args.fit)


def _check_fit_file(path: str) -> None:
    """Refuse a fit file that is missing or is not the JSON of a fit."""
    from .._io import read_fit_json

    try:
        read_fit_json(path)
    except ValueError as err:
        raise CLIError(f"--fit: {err}") from None


def _handler(args) -> int:
    files = check_out_dir(args.out, FILES)
    npz, png = (files / f for f in FILES)
    grid = np.linspace(*(args.s or args.hz), args.num)
    model = model_from_args(args)
    fit = _fit_file.FitSummary.load(args.fit)
    if fit.model is not None and fit.model != model.name:
        print(
            f"rubjax: warning: the fit is of the {fit.model} model; the "
            f"{model.name} model runs (--model)",
            file=sys.stderr,
        )
    t0 = time.perf_counter()
    res = _risk.regime_probability(
        fit,
        **({"s": grid} if args.s else {"hz": grid}),
        samples=args.samples,
        seed=args.seed,
        model=model,
        n_rev=args.n_rev,
        n_keep=args.n_keep,
        max_period=args.max_period,
        lyapunov=args.lyapunov,
        progress=not args.quiet,
    )
    elapsed = time.perf_counter() - t0
    if not write_or_fallback(res.save, npz, "risk"):
        return 1
    save_figure(_plot.risk(res).figure, png)
    status = report_status(res.status, "risk", keep_going=True)
    where = f"{elapsed:.1f} s -> {npz}, {png}"
    if args.json:
        print(json.dumps({**res.to_dict(), "files": [str(npz), str(png)]}))
        print(f"rubjax risk: {where}", file=sys.stderr)
    else:
        print(f"{_summary(res)}\n{where}")
    return status


def _summary(res) -> str:
    """Per speed: the likeliest regimes and the contact probability."""
    lines = []
    p, iv = res.probability, res.interval
    unit = "s" if res.unit == "s" else "f"
    for i, x in enumerate(res.grid):
        order = np.argsort(-p[i], kind="stable")
        parts = [
            f"{res.regimes[j]} {p[i, j]:.2f} [{iv[i, j, 0]:.2f}, {iv[i, j, 1]:.2f}]"
            for j in order[:3]
            if p[i, j] > 0
        ]
        hz = " Hz" if res.unit == "Hz" else ""
        lines.append(
            f"  {unit} = {x:.5g}{hz}: {', '.join(parts)}; "
            f"contact {res.contact_probability[i]:.2f}"
        )
    head = (
        f"{res.meta.get('model')} risk: {res.n_samples} draws x {res.grid.size} "
        f"speeds, probabilities with their "
        f"{100 * _risk._confidence(res.z):.0f} % Wilson intervals"
    )
    return "\n".join([head, *lines])


def register(sub) -> None:
    """Add the `risk` subcommand."""
    p = arguments.add_command(
        sub,
        "risk",
        _handler,
        help="regime probabilities along speed from a fit -> risk.npz, risk.png",
        description="Draw --samples parameter sets from a fit's Gaussian "
        "(its estimates and covariance, `rubjax identify ... --json > "
        "fit.json`), run each at every speed from rest as one batched run, "
        "classify every run (period k, quasi-periodic, chaotic) and whether "
        "it touches the stator, and write the probability of each regime at "
        "each speed, with Wilson intervals, and its stacked plot.",
    )
    p.add_argument(
        "--fit", required=True, metavar="FILE", help="the fit's JSON (identify --json)"
    )
    p.add_argument(
        "--s",
        type=_range,
        metavar="START:STOP",
        help="speed ratios from START to STOP (the same s for every draw)",
    )
    p.add_argument(
        "--hz",
        type=_range,
        metavar="START:STOP",
        help="drive frequencies, Hz, instead of --s (each draw's speed ratio "
        "is 2 pi f / Omega_s1 of its own beta)",
    )
    p.add_argument("--num", type=int, required=True, help="number of speeds")
    arguments.add_option(p, "--samples", DEFAULTS, "draws of the fit's Gaussian")
    arguments.add_option(p, "--seed", DEFAULTS, "seed of the draws")
    add_model_options(p, DEFAULTS, model="torsional")
    arguments.add_run_options(p, DEFAULTS)
    arguments.add_max_period_option(p, DEFAULTS)
    p.add_argument(
        "--lyapunov",
        action="store_true",
        help="also compute each run's largest Lyapunov exponent (about 1.9x "
        "the CPU time), so that chaos and quasi-periodic motion are told apart "
        "by it and not by the 0-1 test alone",
    )
    p.add_argument(
        "--json", action="store_true", help="print the probabilities as JSON"
    )
    arguments.add_quiet_option(p)
    arguments.add_out_option(p)
    arguments.add_check(p, _check)
