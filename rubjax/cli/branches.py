"""`rubjax branches`: continue a branch of periodic orbits -> branches.npz, .png."""

from __future__ import annotations

import numpy as np

from .._names import PARAM_RANGES
from . import _arguments as arguments
from ._errors import CLIError
from ._folder_commands import folder_command, folder_files
from ._physics_options import ATTRACTOR_CONTACT, add_physics_options

_continuation = arguments.library("rubjax._attractors.continuation")

__all__ = ["DEFAULTS", "FILES", "register"]

#: the options' defaults: those of `rubjax.continuation`
DEFAULTS = arguments.api_defaults("rubjax._attractors.continuation:continuation")

FILES = folder_files("branches")

#: Poincaré samples kept per brute-force point (the last revolutions of its run)
BRUTE_KEEP = 40


def _brute_force(params, model, args, n_steps):
    """A run-up over `--brute` values of the range, each run of `--n-warmup`
    revolutions starting where the previous one ended; (values, y samples)."""
    import jax.numpy as jnp

    from .._attractors.shooting import with_param
    from .._solve import simulate
    from .._sweep import Progress

    values = np.linspace(args.start, args.stop, args.brute)
    shown = Progress(
        len(values), "branches: brute-force run-up", enabled=not args.quiet
    )
    shown.total_work = float(len(values))
    u, ys = None, []
    for i, v in enumerate(values):
        shown.update(i, i, detail=f"{args.param} = {v:.6g}")
        prm, sv = with_param(params, args.s, args.param, jnp.asarray(float(v)))
        sol = simulate(
            prm,
            float(sv),
            model=model,
            n_rev=args.n_warmup,
            n_keep=BRUTE_KEEP,
            steps_per_rev=n_steps,
            y0=u,
        )
        state = np.asarray(sol.state)
        u = state[-1] if np.all(np.isfinite(state[-1])) else None
        ys.append(np.asarray(sol.y))
    shown.update(len(values), len(values), final=True)
    return values, np.array(ys)


def _compute(args, params, model):
    """The continued branches (--start, --stop and --period checked first)."""
    if args.start == args.stop:
        raise CLIError("--start and --stop must differ")
    arguments.check_at_least(args, period=1)
    return _continuation.continuation(
        params,
        model=model,
        **arguments.api_kwargs(args, "param", "start", "stop", "period", "s"),
        **arguments.api_kwargs(args, "n_warmup", "steps_per_rev", "ds_max"),
        **arguments.api_kwargs(args, "max_points", "switch"),
        progress=not args.quiet,
    )


def _draw(args, res, params, model):
    """The branches over the brute-force run-up (run here, after the branches
    are written, with the branches' steps per revolution)."""
    from .._attractors.plot import branches as plot_branches

    brute = None
    if args.brute > 0:
        n_steps = int(res.meta["protocol"]["steps_per_rev"])
        brute = _brute_force(params, model, args, n_steps)
    title = f"{model.name}: period-{args.period} branch"
    return plot_branches(res, brute, title=title)


def _summary(args, res, model) -> tuple[str, int]:
    """One line per bifurcation, then the totals; exit status 0."""
    lines = []
    for b in res.bifurcations():
        k = int(res.period[res.branch == b["branch"]][0])
        step = (
            ""
            if b["param_shift"] is None
            else f"; step check: multiplier {b['step_change']:.1e}, "
            f"{args.param} {b['param_shift']:+.1e}"
        )
        lines.append(
            f"  {b['type']} at {args.param} = {b['param']:.8g} "
            f"(branch {b['branch']}, period {k}; {b['detail']}{step})"
        )
    lines.append(
        f"{model.name}: {len(res.values)} points on {res.n_branches} branch(es), "
        f"{len(res.bif_param)} bifurcation(s)"
    )
    return "\n".join(lines), 0


def _options(p) -> None:
    """The options of `rubjax branches`, but --out."""
    arguments.add_option(
        p, "--param", DEFAULTS, "the continued parameter", choices=("s", *PARAM_RANGES)
    )
    arguments.add_range_options(p, "value of the continued parameter")
    arguments.add_option(p, "--period", DEFAULTS, "period K in revolutions")
    arguments.add_speed_option(p, DEFAULTS, when="when --param is not s")
    add_physics_options(p, DEFAULTS, run=False, contact_help=ATTRACTOR_CONTACT)
    arguments.add_option(
        p,
        "--n-warmup",
        DEFAULTS,
        "revolutions from rest before the first orbit, and per brute-force point",
    )
    p.add_argument(
        "--steps-per-rev",
        type=int,
        default=DEFAULTS["steps_per_rev"],
        help="fixed RK4 steps per revolution (default: "
        f"{DEFAULTS['steps_per_period']} per period of the fastest natural mode, "
        "at whichever end of the range needs more)",
    )
    arguments.add_option(p, "--ds-max", DEFAULTS, "largest arclength step (scaled)")
    arguments.add_option(p, "--max-points", DEFAULTS, "points per branch")
    p.add_argument(
        "--no-switch",
        dest="switch",
        action="store_false",
        default=DEFAULTS["switch"],
        help="do not switch at period doublings",
    )
    p.add_argument(
        "--brute",
        type=int,
        default=21,
        metavar="N",
        help="brute-force run-up points under the branches (0: none; default 21)",
    )
    arguments.add_quiet_option(p)


#: adds the `branches` subcommand
register = folder_command(
    "branches",
    (_compute, _draw, _summary, _options),
    "continue a branch of periodic orbits (Floquet multipliers, "
    "bifurcations) -> branches.npz, branches.png",
    "Pseudo-arclength continuation of the period-K orbit that a run from "
    "rest reaches at --start, to --stop, with Floquet multipliers, folds, "
    "period doublings (and a switch onto the doubled branch) and "
    "Neimark-Sacker points; the plot puts the branches over a brute-force "
    "run-up diagram.",
)
