"""`rubjax sensitivity` and `rubjax redesign`: what moves a bifurcation, and
the smallest change that moves it where it should be.

`sensitivity` differentiates a bifurcation of a branches file in every
parameter (`bifurcation_sensitivity`), optionally carries a fit's covariance
to it (`--fit`: the delta method, checked by sampling), and draws a tornado
chart of the relative sensitivities. `redesign` changes chosen parameters by
the least relative amount that moves the bifurcation to a target, and
verifies the result with a fresh continuation.

Progress lines go to stderr, so that with `--json` stdout holds exactly one
JSON object. The branches file, the bifurcation asked for and the fit file
are checked before JAX is imported.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from .._names import PARAM_RANGES
from . import _arguments as arguments
from ._errors import CLIError
from ._files import check_data_file, check_out

_sensitivity = arguments.library("rubjax._attractors.sensitivity")
_uncertainty = arguments.library("rubjax._attractors.bif_uncertainty")
_redesign = arguments.library("rubjax._attractors.redesign")

__all__ = ["BIFURCATION_TYPES", "NEAR_TOL", "register"]

#: the bifurcation types a branches file can hold (`bifurcations.BIFURCATION_TYPES`)
BIFURCATION_TYPES = ("fold", "period-doubling", "neimark-sacker", "grazing")

#: --near must lie within this fraction of max(|near|, the branch's span) of a
#: located bifurcation of the type asked for
NEAR_TOL = 0.01

#: the sampled check's draws when --fit is given (--samples)
DEFAULT_SAMPLES = 200

#: the files written beside the branches file (or --out)
PLOT_NAME = "sensitivity.png"
REDESIGN_NAME = "redesign.json"


# -- checks before JAX -------------------------------------------------------------


def _picked(path: Path, kind: str, near: float) -> tuple[str, float, dict]:
    """(the branch's parameter, the located value, the file's meta) of the
    bifurcation of `kind` nearest `near`, read with NumPy alone; `CLIError`
    naming what the file holds when there is none near."""
    from .._io import load_npz

    try:
        arrays, meta = load_npz(path, required=("bif_type", "bif_param", "values"))
    except ValueError as err:
        raise CLIError(f"--branches: {err}") from None
    if meta.get("kind") != "branches":
        raise CLIError(
            f"--branches: {str(path)!r} is not a branches file (`rubjax branches` "
            "writes one)"
        )
    param = str(meta.get("param", "s"))
    types = [str(t) for t in arrays["bif_type"]]
    values = np.asarray(arrays["bif_param"], dtype=float)
    held = _listed(param, types, values)
    same = [v for t, v in zip(types, values, strict=True) if t == kind]
    if not same:
        raise CLIError(
            f"--type {kind}: {str(path)!r} has no located {kind}; it has: {held}"
        )
    nearest = min(same, key=lambda v: abs(v - near))
    pts = np.asarray(arrays["values"], dtype=float)
    span = float(pts.max() - pts.min()) if pts.size else 0.0
    allowed = NEAR_TOL * max(abs(near), span)
    if abs(nearest - near) > allowed:
        raise CLIError(
            f"--near {near:g}: the nearest {kind} is at {param} = {nearest:.8g}, "
            f"{abs(nearest - near):.3g} away (more than {allowed:.3g}); the file "
            f"has: {held}"
        )
    return param, float(nearest), meta


def _listed(param: str, types: list[str], values: np.ndarray) -> str:
    """'period-doubling at s = 2.59098; grazing at s = 2.5979' (or 'none')."""
    out = []
    for t in dict.fromkeys(types):
        at = ", ".join(f"{v:.8g}" for u, v in zip(types, values, strict=True) if u == t)
        out.append(f"{t} at {param} = {at}")
    return "; ".join(out) or "no bifurcations"


def _names_of(text: str | None, param: str, option: str) -> tuple[str, ...] | None:
    """The names of --vary (None when not given), each a parameter of Table 1
    (or s, for a branch in another parameter), none the branch's own."""
    if text is None:
        return None
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    allowed = tuple(n for n in (*PARAM_RANGES, "s") if n != param)
    if not names:
        raise CLIError(
            f"{option} expects comma-separated parameter names, got {text!r}"
        )
    for n in names:
        if n == param:
            raise CLIError(f"{option}: {n} is the branch's own parameter")
        if n not in allowed:
            raise CLIError(f"{option}: {n!r} is not one of {' '.join(allowed)}")
    if len(set(names)) != len(names):
        raise CLIError(f"{option} names a parameter twice: {text!r}")
    return names


def _fit_free(path: str) -> list[str]:
    """The free parameters of a fit's JSON (read without JAX)."""
    from .._io import read_fit_json

    try:
        return [str(n) for n in read_fit_json(path)["free"]]
    except ValueError as err:
        raise CLIError(f"--fit: {err}") from None


def _out_png(args, branches: Path) -> Path:
    out = Path(args.out) if args.out is not None else branches.parent / PLOT_NAME
    check_out(out, (".png",))
    return out


def _common(args) -> tuple[Path, str, float, dict]:
    path = check_data_file(args.branches, "--branches")
    if not math.isfinite(args.near):
        raise CLIError(f"--near must be a finite number, got {args.near}")
    param, located, meta = _picked(path, args.type, args.near)
    return path, param, located, meta


# -- units ----------------------------------------------------------------------------


def _unit(name: str) -> str:
    """The `Params` unit of a parameter (s: dimensionless, '-')."""
    if name == "s":
        return "-"
    return PARAM_RANGES[name][4] if name in PARAM_RANGES else "?"


def _per(top: str, bottom: str) -> str:
    """The unit of d top / d bottom ('-' dimensionless)."""
    if bottom == "-":
        return top
    if " " in bottom or "/" in bottom:  # kg m, kg/m^3: a unit of several parts
        bottom = f"({bottom})"
    return f"1/{bottom}" if top == "-" else f"{top}/{bottom}"


# -- sensitivity --------------------------------------------------------------------


def _run_sensitivity(args) -> int:
    path, param, located, _ = _common(args)
    names = _names_of(args.vary, param, "--vary")
    free = _fit_free(args.fit) if args.fit is not None else []
    if args.fit is None and args.samples is not None:
        raise CLIError("--samples needs --fit (the draws are of the fit's Gaussian)")
    samples = DEFAULT_SAMPLES if args.samples is None else args.samples
    if args.fit is not None and (samples < 0 or samples == 1):
        raise CLIError(f"--samples must be 0 (none) or at least 2, got {samples}")
    if names is not None and free:
        names = (*names, *(n for n in free if n not in names))
    png = _out_png(args, path)
    if args.fit is not None and png.with_suffix(".json").resolve() == (
        Path(args.fit).resolve()
    ):
        raise CLIError(
            f"--out {str(png)!r} would write its JSON over --fit {args.fit!r}: "
            "name the chart otherwise"
        )
    from .._sweep import Progress

    shown = Progress(None, "sensitivity", enabled=not args.quiet)
    t0 = time.perf_counter()
    sens = _sensitivity.bifurcation_sensitivity(
        str(path),
        type=args.type,
        near=located,
        names=names,
        step_check=args.step_check,
        progress=not args.quiet,
    )
    out = sens.to_dict()
    unc = None
    if args.fit is not None:
        unc = _uncertainty.bifurcation_uncertainty(
            sens, args.fit, samples=samples, seed=args.seed, progress=shown
        )
        out.update(unc.to_dict())
    elapsed = time.perf_counter() - t0
    out["seconds"] = elapsed
    result = png.with_suffix(".json")
    from .._attractors.plot import sensitivity_tornado
    from .._io import atomic_path, save_figure

    with atomic_path(result) as tmp:
        tmp.write_text(json.dumps(out, indent=1) + "\n", encoding="utf-8")
    save_figure(sensitivity_tornado(sens).figure, png)
    if args.json:
        print(json.dumps(out))
    else:
        print(_table(sens, unc))
        print(f"{elapsed:.1f} s -> {result}, {png}")
    return 0


def _table(sens, unc) -> str:
    """The sensitivities as a table, largest |relative| first, with units."""
    p = sens.param
    pu = _unit(p)
    where = f"{sens.type} at {p} = {sens.value:.10g}"
    step = (
        ""
        if not math.isfinite(sens.step_change)
        else f"; step check at twice the steps: relative sensitivities change by "
        f"up to {sens.step_change:.1e}"
        + (
            ""
            if not math.isfinite(getattr(sens, "step_shift", math.nan))
            else f", {p} by {sens.step_shift:+.1e}"
        )
    )
    lines = [f"{where} (period {sens.period}, {sens.steps_per_rev} steps/rev{step})"]
    head = f"  {'parameter':<9} {'value':>12} {'unit':<7} {'d' + p + '/dθ':>12} "
    lines.append(head + f"{'unit':<10} {'relative':>10}")
    order = sorted(
        sens.sensitivity,
        key=lambda n: -abs(sens.relative[n]) if math.isfinite(sens.relative[n]) else 0,
    )
    for n in order:
        theta = (
            float(sens.s) if n == "s" else float(np.asarray(getattr(sens.params, n)))
        )
        u = _unit(n)
        lines.append(
            f"  {n:<9} {theta:>12.5g} {u:<7} {sens.sensitivity[n]:>12.4e} "
            f"{_per(pu, u):<10} {sens.relative[n] + 0.0:>+10.4g}"  # no -0
        )
    lines.append(
        f"  (relative: θ/{p} · d{p}/dθ, the % change of the location per % change "
        "of the parameter)"
    )
    if unc is not None:
        lo, hi = unc.interval
        unit = "" if pu == "-" else f" {pu}"
        moved = (
            f" (re-located at the fit's estimates: {p} = {unc.value:.10g})"
            if unc.offset
            else ""
        )
        lines.append(
            f"fit ({', '.join(unc.free)}){moved}: standard error of {p} by the "
            f"delta method {unc.stderr:.4g}{unit}"
        )
        if unc.n_samples:
            lines.append(
                f"  sampled: {unc.n_samples} draws, {unc.n_located} located, "
                f"{unc.n_failed} not located ({unc.redrawn} redrawn outside a "
                f"range); standard error {unc.sampled_stderr:.4g}{unit} "
                f"(ratio {unc.ratio:.3f}), {100 * unc.level:g} % interval "
                f"{lo:.8g}-{hi:.8g}"
            )
    return "\n".join(lines)


# -- redesign -----------------------------------------------------------------------


def _run_redesign(args) -> int:
    path, param, located, _ = _common(args)
    vary = _names_of(args.vary, param, "--vary")
    if not math.isfinite(args.target):
        raise CLIError(f"--target must be a finite number, got {args.target}")
    if args.tol <= 0 or args.verify_tol <= 0:
        raise CLIError("--tol and --verify-tol must be positive")
    out = Path(args.out) if args.out is not None else path.parent / REDESIGN_NAME
    check_out(out, (".json",))
    from .._sweep import Progress

    shown = Progress(None, "redesign", enabled=not args.quiet)
    t0 = time.perf_counter()
    sens = _sensitivity.bifurcation_sensitivity(
        str(path),
        type=args.type,
        near=located,
        names=vary,
        step_check=False,
        progress=not args.quiet,
    )
    res = _redesign.redesign(
        sens,
        target=args.target,
        vary=vary,
        tol=args.tol,
        verify_tol=args.verify_tol,
        max_iter=args.max_iter,
        window=args.window,
        progress=shown,
    )
    elapsed = time.perf_counter() - t0
    data = {**res.to_dict(), "params": res.params.to_dict(), "seconds": elapsed}
    from .._io import atomic_path

    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(data))
    else:
        print(_redesign_text(res))
        print(f"{elapsed:.1f} s -> {out}")
    return 0 if res.converged and res.verified_ok else 1


def _redesign_text(res) -> str:
    p = res.param
    lines = [
        f"{res.type} moved from {p} = {res.start:.8g} to the target {res.target:.8g} "
        f"in {res.iterations} Gauss-Newton iterate(s) (|change| {res.change_norm:.4g})"
    ]
    for n in res.vary:
        u = _unit(n)
        u = "" if u == "-" else f" {u}"
        lines.append(
            f"  {n:<8} {res.old[n]:.6g}{u} -> {res.new[n]:.8g}{u} "
            f"({100 * res.relative[n]:+.4g} %)"
        )
    lines.append(
        f"  predicted {p} = {res.predicted:.10g} (Newton on the augmented system"
        + ("" if res.converged else f"; NOT within {res.tol:g} of the target")
        + ")"
    )
    if res.verified is None:
        lines.append(
            f"  verified: the fresh continuation over {p} = {res.window[0]:.6g}-"
            f"{res.window[1]:.6g} found no {res.type}"
        )
    else:
        ok = "within" if res.verified_ok else "NOT within"
        lines.append(
            f"  verified {p} = {res.verified:.10g} by a fresh continuation "
            f"({abs(res.verified - res.target):.1e} from the target: {ok} "
            f"{res.verify_tol:g})"
        )
    return "\n".join(lines)


# -- the parsers ------------------------------------------------------------------


def _bifurcation_options(p) -> None:
    p.add_argument(
        "--branches",
        required=True,
        metavar="FILE.npz",
        help="a branches file (`rubjax branches` writes DIR/branches.npz)",
    )
    p.add_argument(
        "--type",
        required=True,
        choices=BIFURCATION_TYPES,
        help="the bifurcation's type",
    )
    p.add_argument(
        "--near",
        required=True,
        type=float,
        help="about where it lies, in the branch's parameter (the located one "
        "of that type nearest this is taken)",
    )


def register(sub) -> None:
    """Add the `sensitivity` and `redesign` subcommands."""
    p = arguments.add_command(
        sub,
        "sensitivity",
        _run_sensitivity,
        "the derivative of a bifurcation's location in every parameter "
        "(and its uncertainty from a fit) -> sensitivity.json, sensitivity.png",
        "Differentiate a bifurcation of a branches file (fold, period doubling, "
        "Neimark-Sacker point, grazing) in every parameter at once, by the "
        "implicit function theorem on its augmented system, in SI units and "
        "relative (theta/p dp/dtheta), with a step check at twice the steps. "
        "With --fit, carry the fit's covariance to it: the delta method's "
        "standard error, checked by locating it in --samples draws of the "
        "fit's Gaussian (one batched program). Writes the JSON and a tornado "
        "chart beside the branches file (or --out).",
    )
    _bifurcation_options(p)
    p.add_argument(
        "--vary",
        default=None,
        metavar="NAMES",
        help="differentiate in these parameters only (comma-separated; "
        "default: every parameter; a fit's free ones are added)",
    )
    p.add_argument(
        "--fit",
        default=None,
        metavar="FIT.json",
        help="a fit's JSON (`rubjax identify ... --json > fit.json`): add its "
        "standard error (delta method) and a sampled interval",
    )
    p.add_argument(
        "--samples",
        type=int,
        default=None,
        metavar="N",
        help=f"draws of the fit's Gaussian (default {DEFAULT_SAMPLES}; 0: the "
        "delta method alone)",
    )
    p.add_argument("--seed", type=int, default=0, help="the draws' seed (default 0)")
    p.add_argument(
        "--no-step-check",
        dest="step_check",
        action="store_false",
        help="skip the recomputation at twice the steps per revolution",
    )
    p.add_argument(
        "--json", action="store_true", help="print one JSON object instead of a table"
    )
    p.add_argument(
        "--out",
        default=None,
        metavar="FILE.png",
        help=f"the tornado chart (default: {PLOT_NAME} beside the branches file); "
        "the JSON is written beside it (.json)",
    )
    arguments.add_quiet_option(p)

    q = arguments.add_command(
        sub,
        "redesign",
        _run_redesign,
        "the smallest relative change of parameters that moves a bifurcation "
        "to a target, verified -> redesign.json",
        "Gauss-Newton on the bifurcation's sensitivities for the least-norm "
        "relative change of the --vary parameters that puts it at --target, "
        "re-locating it at each iterate, then verified by a fresh continuation "
        "at the new parameters over a window about the target. Exit status 1 "
        "when it does not converge or the verified location misses the target "
        "by more than --verify-tol.",
    )
    _bifurcation_options(q)
    q.add_argument(
        "--target",
        required=True,
        type=float,
        help="where the bifurcation is to lie, in the branch's parameter",
    )
    q.add_argument(
        "--vary",
        required=True,
        metavar="NAMES",
        help="the parameters to change (comma-separated, none of them 0)",
    )
    q.add_argument(
        "--tol",
        type=float,
        default=1e-4,
        help="stop at |location - target| < TOL (default 1e-4)",
    )
    q.add_argument(
        "--verify-tol",
        type=float,
        default=1e-3,
        help="the verified location must lie this close (default 1e-3)",
    )
    q.add_argument(
        "--max-iter", type=int, default=20, help="the most iterates (default 20)"
    )
    q.add_argument(
        "--window",
        type=float,
        default=None,
        help="half-width of the verifying continuation's range about the target "
        "(default 0.005 max(|target|, 1))",
    )
    q.add_argument(
        "--json", action="store_true", help="print one JSON object instead of text"
    )
    q.add_argument(
        "--out",
        default=None,
        metavar="FILE.json",
        help=f"the result (default: {REDESIGN_NAME} beside the branches file)",
    )
    arguments.add_quiet_option(q)
