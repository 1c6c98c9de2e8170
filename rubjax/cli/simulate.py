"""`rubjax simulate`: one operating point -> Poincaré samples (.npz)."""

from __future__ import annotations

import sys
import time

import numpy as np

from . import _arguments as arguments
from ._errors import CLIError, status_label
from ._files import check_out, write_or_fallback
from ._method_options import add_method_options, method_from_args
from ._physics_options import add_physics_options, physics_from_args

_solve = arguments.library("rubjax._solve")
Status = arguments.library("rubjax._status:Status")

__all__ = ["register"]

#: the options' defaults: those of `rubjax.simulate`
DEFAULTS = arguments.api_defaults("rubjax._solve:simulate")


def _distinct(values: np.ndarray, amplitude: float, rel: float = 1e-3) -> int:
    """Number of distinct values, merging those closer than rel * amplitude."""
    v = np.sort(np.asarray(values).ravel())
    if v.size == 0 or not np.all(np.isfinite(v)):
        return 0
    tol = rel * max(amplitude, 1e-300)
    return int(1 + np.sum(np.diff(v) > tol))


def _save(args, sol, params, model, method) -> bool:
    """Write the samples and their metadata to --out (see `write_or_fallback`)."""
    from .. import _io

    status = int(sol.status)
    protocol = dict(
        s=args.s,
        **arguments.api_kwargs(args, "n_rev", "n_keep"),
        start="rest",
        sample_times="t = m T, m = n_rev-n_keep+1 .. n_rev",
    )
    meta = _io.metadata(
        params,
        model=model,
        method=method,
        protocol=protocol,
        status=status_label(status),
    )
    arrays = dict(
        **{k: np.asarray(getattr(sol, k)) for k in ("x", "y", "t")},
        status=np.int32(status),
    )
    if "theta" in sol.state_names:
        arrays["theta"] = np.asarray(sol.theta)
    return write_or_fallback(
        lambda path: _io.save_npz(path, meta, **arrays), args.out, "simulate"
    )


def _cmd_simulate(args) -> int:
    check_out(args.out)
    params, model = physics_from_args(args)
    if args.settle is not None:
        raise CLIError(
            "--settle applies to sweeps (sweep, figure3, figure4); simulate "
            "integrates every revolution"
        )
    method = method_from_args(args)
    t0 = time.perf_counter()
    sol = _solve.simulate(
        params,
        args.s,
        model=model,
        method=method,
        **arguments.api_kwargs(args, "n_rev", "n_keep"),
    )
    y = np.asarray(sol.y)
    elapsed = time.perf_counter() - t0
    if not _save(args, sol, params, model, method):
        return 1
    status = status_label(int(sol.status))
    amp = float(np.max(np.abs(y))) if np.all(np.isfinite(y)) else float("nan")
    print(
        f"{model.name} s={args.s:g}: {_distinct(y, amp)} distinct Poincaré points, "
        f"y in [{np.min(y):.4e}, {np.max(y):.4e}] m, status {status}, "
        f"{elapsed:.2f} s -> {args.out}"
    )
    if int(sol.status) != Status.OK:
        print(f"error: the run {status}; results marked in the file", file=sys.stderr)
        return 1
    return 0


def register(sub) -> None:
    """Add the `simulate` subcommand."""
    p = arguments.add_command(
        sub,
        "simulate",
        _cmd_simulate,
        "one operating point -> Poincaré samples (.npz)",
        "Integrate one operating point from rest and keep one sample per "
        "revolution over the last --n-keep revolutions.",
    )
    arguments.add_speed_option(p)
    add_physics_options(p, DEFAULTS)
    add_method_options(p)
    arguments.add_out_option(p, (".npz",))
