"""Benchmark: identification of mu and beta, gradient (shooting + implicit AD) vs FD.

The same synthetic problem (Table 1 truth mu = 0.5, beta = 0.04; start mu = 0.25,
beta = 0.08; lateral model, smooth contact 5e-8 m; Poincaré samples + 6 harmonic
amplitudes of x, y at four period-1 speeds s = 0.75, 0.9, 1.05, 1.2; 1 % noise)
is fitted twice:

* rubjax: `rubjax.identify` (Newton shooting for the steady state, residual
  Jacobian by forward-mode AD through the implicit function theorem,
  `optimistix.LevenbergMarquardt` stepped from a host loop);
* baseline: `scipy.optimize.least_squares` with a 2-point finite-difference
  Jacobian on the same simulator run forward only: each residual evaluation
  integrates `--baseline-revs` revolutions from rest at every speed (jitted,
  vmapped over speeds; the same RK4, step count and features), as one would
  without gradients.

It also times `rubjax identify --synthetic --json` in fresh processes with an
empty and then a filled persistent compilation cache (what a user of the
command line sees), and records the gradient check (AD vs central FD, smooth vs switched
contact), the effect of the contact width, and what each kind of measurement
constrains. Writes benchmarks/results/identify.md and identify.json.

Then a rig's recording (tests/rig_recording.py: five parameters off Table 1,
six dwells, probes at 52 and 141 degrees, keyphasor mark at 137 degrees,
19 997.3 Hz, 2 % noise) is fitted from Table 1 for mu, beta, zeta_l, me and
the unbalance angle, and the same fit is made by `scipy.optimize.least_squares`
with a 2-point finite-difference Jacobian on the same residuals (the shooting
residuals without their parameter tangents, from the same start and warm
orbits); the command line is timed in fresh processes, and the standard
errors are calibrated over `--seeds` noise draws. Writes
benchmarks/results/identify_recording.md and identify_recording.json.

Run: .venv/bin/python -m benchmarks.bench_identify [--recording-only]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import scipy
from scipy.optimize import least_squares

import rubjax as rj
from rubjax import _io
from rubjax._identify import FIT_CONTACT, identify, make_loss, synthesize
from rubjax._identify.residuals import build_problem
from rubjax._identify.transforms import to_natural
from rubjax._solve import fixed_step_revs

TRUE = dict(mu=0.5, beta=0.04)
INIT = dict(mu=0.25, beta=0.08)
S_VALUES = (0.75, 0.9, 1.05, 1.2)


def speeds_hz(s_values=S_VALUES):
    p = rj.Params(**TRUE)
    return [float(p.drive_speed(s)) / (2 * np.pi) for s in s_values]


def rel_err(values):
    return {n: abs(v - TRUE[n]) / TRUE[n] for n, v in values.items()}


def gradient_fit(data, contact, **kw):
    res = identify(data, rj.Params(**INIT), model="lateral", contact=contact, **kw)
    vals = dict(mu=res.mu, beta=res.beta)
    return res, vals


def fd_least_squares(residuals, theta0):
    """scipy least_squares (trf) with a 2-point finite-difference Jacobian."""
    return least_squares(
        residuals,
        theta0,
        jac="2-point",
        method="trf",
        xtol=1e-10,
        ftol=1e-10,
        gtol=1e-10,
    )


def baseline_fit(data, contact, n_rev: int):
    """scipy least_squares + FD Jacobian on forward simulations from rest."""
    params0 = rj.Params(**INIT)
    problem = build_problem(
        data,
        params0,
        ("mu", "beta"),
        model="lateral",
        contact=contact,
        steps_per_period=96,
    )
    mdl, n_steps = problem.model, problem.steps_per_rev
    hz_j, dat, weights = problem.speeds_hz, problem.data, problem.weights
    from rubjax._stepper.rk4 import RK4

    @jax.jit
    def residuals(theta):
        p = problem.params(theta)

        def one(h, d, w):
            c = p.coefficients(p.speed_ratio(h))
            T = 2.0 * jnp.pi / c.Omega
            y0 = jnp.zeros(mdl.n_state)
            y, _, _ = fixed_step_revs(mdl, RK4(), c, y0, T, n_steps, n_rev - 1, False)
            _, ends, ys = fixed_step_revs(mdl, RK4(), c, y, T, n_steps, 1, True)
            feats = problem.features(ends, ys, d)
            return problem.weighted_residuals(feats, d, w)

        return jax.vmap(one)(hz_j, dat, weights).ravel()

    theta0 = np.array([np.log(INIT["mu"]), np.log(INIT["beta"] / (1 - INIT["beta"]))])
    t0 = time.perf_counter()
    residuals(jnp.asarray(theta0)).block_until_ready()
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    sol = fd_least_squares(lambda th: np.asarray(residuals(jnp.asarray(th))), theta0)
    t_run = time.perf_counter() - t0
    vals = dict(mu=float(np.exp(sol.x[0])), beta=float(to_natural("logit", sol.x[1])))
    return dict(
        values=vals,
        nfev=int(sol.nfev),
        njev=int(sol.njev or 0),
        sims=int(sol.nfev + 2 * (sol.njev or 0)),
        compile_s=t_compile,
        run_s=t_run,
        total_s=t_compile + t_run,
        loss=float(sol.cost),
        status=int(sol.status),
    )


def gradient_check(contact, label):
    """AD gradient of the loss vs central FD at several relative steps."""
    data = synthesize(
        rj.Params(**TRUE),
        speeds_hz((0.9, 1.2)),
        noise=0.01,
        seed=1,
        contact=contact,
        model="lateral",
    )
    v = jnp.array([0.4, 0.05])
    f = make_loss(data, rj.Params(mu=0.4, beta=0.05), contact=contact, model="lateral")
    g = np.asarray(jax.grad(f)(v))
    rows = []
    for h in (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7):
        fd = np.array(
            [
                (float(f(v.at[i].mul(1 + h))) - float(f(v.at[i].mul(1 - h))))
                / (2 * h * float(v[i]))
                for i in range(2)
            ]
        )
        rows.append(
            dict(
                h=h,
                rel_mu=float(abs(fd[0] - g[0]) / abs(g[0])),
                rel_beta=float(abs(fd[1] - g[1]) / abs(g[1])),
            )
        )
    # Roughness: the AD derivative along a fine line in beta. For a C1 loss the
    # second difference of the derivative is O(dbeta^2); a jump shows as O(1).
    betas = 0.05 * (1 + np.linspace(-2e-3, 2e-3, 41))
    gb = jax.vmap(lambda b: jax.grad(f)(jnp.array([0.4, b])))(jnp.asarray(betas))
    gm = np.asarray(gb[:, 0])
    rough = float(np.max(np.abs(np.diff(gm, 2))) / np.max(np.abs(gm)))
    return dict(contact=label, ad=g.tolist(), rows=rows, roughness_dmu=rough)


def cli_runs(n_cached: int = 2, args=("--synthetic",)):
    """`rubjax identify ARGS --json` in fresh processes, sharing one new cache.

    The first run fills an empty persistent compilation cache, the others read
    it; returns the fit's own `seconds` and the process wall time of each.
    """
    runs = []
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, RUBJAX_CACHE_DIR=cache)
        cmd = [sys.executable, "-m", "rubjax.cli", "identify", *args]
        for i in range(1 + n_cached):
            t0 = time.perf_counter()
            proc = subprocess.run(
                [*cmd, "--json", "--quiet"],
                env=env,
                capture_output=True,
                text=True,
                check=False,
            )
            wall = time.perf_counter() - t0
            obj = json.loads(proc.stdout)
            runs.append(
                dict(
                    cache="empty" if i == 0 else "filled",
                    fit_s=obj["seconds"],
                    process_s=wall,
                    iterations=obj["iterations"],
                    converged=obj["converged"],
                    rc=proc.returncode,
                )
            )
    return runs


# ---------------------------------------------------------------------------
# a rig's recording: five parameters from Table 1, against scipy least_squares


def _residuals_only(problem, warm):
    """r(theta) of `problem`'s residuals without parameter tangents (host).

    The same groups with no free parameters, held at theta's values: the same
    shooting and features, only the Jacobian is left out, which is what a
    finite-difference fit evaluates. Each call warm-starts Newton from the
    previous call's orbits; `calls` counts them.
    """
    import dataclasses

    from rubjax._identify.residuals import residuals_and_jacobian
    from rubjax._identify.transforms import natural_values

    bare = [dataclasses.replace(g, free=(), transforms=()) for g in problem.groups]
    state = {"u": np.asarray(warm), "calls": 0, "failed": 0}

    def residuals(theta):
        values = natural_values(problem.transforms, theta)
        params = problem.params0.replace(
            **{n: float(v) for n, v in zip(problem.free, values, strict=True)}
        )
        parts, states, start = [], [], 0
        for group in bare:
            n = group.speeds_hz.shape[0]
            group = dataclasses.replace(group, params0=params)
            r, _, shots = residuals_and_jacobian(
                group, np.zeros(0), state["u"][start : start + n]
            )
            parts.append(np.asarray(r).ravel())
            states.append(np.asarray(shots.states))
            state["failed"] += int(np.sum(~np.asarray(shots.ok)))
            start += n
        state["u"] = np.concatenate(states)
        state["calls"] += 1
        return np.concatenate(parts)

    return residuals, state


def recording_baseline(fit, dwells, contact):
    """scipy least_squares, 2-point FD Jacobian, on the fit's own residuals.

    Starts where `identify` started (Table 1, alpha from the 1x phase).
    """
    from rubjax._identify.dataset import fit_problem
    from rubjax._identify.transforms import (
        dnatural_dtheta,
        natural_values,
        to_unconstrained,
    )

    start = fit.history[0]["values"]
    params0 = rj.Params(alpha=start["alpha"])
    problem = fit_problem(
        dwells, params0, fit.free, model="lateral", contact=contact, steps_per_period=96
    )
    theta0 = np.array(
        [
            to_unconstrained(k, start[n])
            for n, k in zip(fit.free, problem.transforms, strict=True)
        ]
    )
    warm, _ = problem.warm_start(150)
    residuals, state = _residuals_only(problem, warm)
    t0 = time.perf_counter()
    residuals(theta0)
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(3):  # the best of three: the machine is shared
        state["u"], state["calls"] = np.asarray(warm), 0
        t0 = time.perf_counter()
        sol = fd_least_squares(residuals, theta0)
        times.append(time.perf_counter() - t0)
    run_s = min(times)
    values = natural_values(problem.transforms, sol.x)
    values[-1] = (values[-1] + 180.0) % 360.0 - 180.0
    # the standard errors the FD Jacobian gives, as identify computes them
    m, p = sol.jac.shape
    cov = 2 * sol.cost / (m - p) * np.linalg.inv(sol.jac.T @ sol.jac)
    slope = dnatural_dtheta(problem.transforms, sol.x)
    stderr = np.sqrt(np.diag(cov)) * slope
    return dict(
        values=dict(zip(fit.free, values.tolist(), strict=True)),
        stderr=dict(zip(fit.free, stderr.tolist(), strict=True)),
        nfev=int(sol.nfev),
        njev=int(sol.njev or 0),
        evaluations=state["calls"],
        shooting_failures=state["failed"],
        compile_s=compile_s,
        run_s=run_s,
        status=int(sol.status),
        loss=float(sol.cost),
    )


def calibration(n_seeds: int, free) -> dict:
    """(fit - truth) / stderr over `n_seeds` noise draws of the tests' rig.

    If the standard errors are right, each parameter's z has mean 0 and RMS 1
    (to +-1/sqrt(n) and +-1/sqrt(2n) at one standard deviation).
    """
    from rubjax._identify import simulate_recording
    from tests import rig_recording as rig

    zs = []
    for seed in range(n_seeds):
        rec = simulate_recording(
            rig.TRUTH,
            rig.SPEEDS_HZ,
            sample_rate_hz=rig.SAMPLE_RATE_HZ,
            revolutions=rig.REVOLUTIONS,
            mark_deg=rig.MARK_DEG,
            probe_angles_deg=rig.PROBE_ANGLES_DEG,
            noise=rig.NOISE,
            seed=1000 + seed,
            model="lateral",
            contact=FIT_CONTACT,
        )
        res = identify(rec, rj.Params(), free, model="lateral", contact=FIT_CONTACT)
        zs.append(
            [(res.estimates[n] - rig.EXPECTED[n]) / res.stderr[n] for n in res.free]
        )
    zs = np.array(zs)
    return dict(
        seeds=n_seeds,
        names=list(res.free),
        mean=zs.mean(axis=0).tolist(),
        rms=np.sqrt(np.mean(zs**2, axis=0)).tolist(),
        max_abs=np.max(np.abs(zs), axis=0).tolist(),
    )


def recording_benchmark(out_dir: Path, n_seeds: int = 20) -> dict:
    """Fit the tests' rig recording (tests/rig_recording.py) from Table 1."""
    from rubjax._identify import process_recording, save_recording
    from tests.rig_recording import EXPECTED, SPEEDS_HZ, TRUTH, rig_recording

    print("rig recording ...", file=sys.stderr)
    t0 = time.perf_counter()
    rec = rig_recording()
    simulate_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    dwells = process_recording(rec)
    process_s = time.perf_counter() - t0
    free = ("mu", "beta", "zeta_l", "me")
    # the first fit in the process, two more (the best of them is the warm
    # time: the machine is shared), and one with profiles
    fit, *warm_fits = (
        identify(dwells, rj.Params(), free, model="lateral", contact=FIT_CONTACT)
        for _ in range(3)
    )
    warm_fit = min(warm_fits, key=lambda r: r.seconds)
    profiled = identify(
        dwells,
        rj.Params(),
        free,
        profile_points=5,
        model="lateral",
        contact=FIT_CONTACT,
    )
    print("FD baseline on the same residuals ...", file=sys.stderr)
    contact = rj.Smooth(width=5e-8)
    base = recording_baseline(fit, dwells, contact)
    stderr = dict(fit.stderr)
    with tempfile.TemporaryDirectory() as folder:
        path = str(Path(folder) / "rig.npz")
        save_recording(path, rec)
        cli = cli_runs(1, ("--data", path, "--free", ",".join(free)))
    result = dict(
        truth={k: float(getattr(TRUTH, k)) for k in EXPECTED},
        expected=EXPECTED,
        speeds_hz=list(SPEEDS_HZ),
        samples=rec.size,
        simulate_s=simulate_s,
        process_s=process_s,
        periods=list(fit.period),
        revolutions=[d.n_revolutions for d in dwells],
        estimates=fit.estimates,
        stderr=stderr,
        z={n: (fit.estimates[n] - EXPECTED[n]) / stderr[n] for n in fit.free},
        sigma=fit.sigma,
        iterations=fit.iterations,
        evaluations=fit.evaluations,
        converged=fit.converged,
        fit_s=fit.seconds,
        warm_fit_s=warm_fit.seconds,
        warm_iterations_s=_iterations_s(warm_fit),
        profiles_s=profiled.seconds - warm_fit.seconds,
        profiles={n: p.to_dict() for n, p in profiled.profiles.items()},
        baseline=base,
        baseline_vs_fit_in_stderr={
            n: (base["values"][n] - fit.estimates[n]) / stderr[n] for n in fit.free
        },
        ratio_warm=base["run_s"] / warm_fit.seconds,
        ratio_iterations=base["run_s"] / _iterations_s(warm_fit),
        cli=cli,
    )
    if n_seeds:
        print(f"calibration over {n_seeds} noise draws ...", file=sys.stderr)
        result["calibration"] = calibration(n_seeds, free)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "identify_recording.json").write_text(json.dumps(result, indent=2))
    (out_dir / "identify_recording.md").write_text(_recording_markdown(result))
    return result


def _iterations_s(res) -> float:
    """Wall time of the Levenberg-Marquardt iterations alone: from iteration
    0's point (after the warm-up and the phase start) to the last, s."""
    return res.history[-1]["seconds"] - res.history[0]["seconds"]


def _recording_markdown(r) -> str:
    b = r["baseline"]
    rows = [
        [
            n,
            f"{r['expected'][n]:.6g}",
            f"{r['estimates'][n]:.6g}",
            f"{r['stderr'][n]:.3g}",
            f"{r['z'][n]:+.2f}",
            f"{b['values'][n]:.6g}",
            f"{r['baseline_vs_fit_in_stderr'][n]:+.1e}",
            f"{b['stderr'][n] / r['stderr'][n] - 1:+.1e}",
        ]
        for n in r["estimates"]
    ]
    lines = [
        "# Identification from a rig recording (tests/rig_recording.py)",
        "",
        f"Six dwells {r['speeds_hz']} Hz, {r['samples']} samples, periods "
        f"{r['periods']}, revolutions {r['revolutions']}; simulated in "
        f"{r['simulate_s']:.1f} s, processed in {r['process_s']:.2f} s. Start: "
        "Table 1 (alpha from the 1x phase). alpha is the unbalance angle from "
        "the keyphasor mark.",
        "",
        *_table(
            [
                "parameter",
                "truth",
                "fit",
                "stderr",
                "(fit - truth) / stderr",
                "scipy FD fit",
                "(FD - fit) / stderr",
                "FD stderr / stderr - 1",
            ],
            rows,
        ),
        "",
        f"rubjax identify: {r['iterations']} iterations, {r['evaluations']} "
        f"residual+Jacobian evaluations, converged {r['converged']}, sigma "
        f"{r['sigma']:.3f}; {r['fit_s']:.2f} s for the first fit in the process, "
        f"{r['warm_fit_s']:.2f} s for a later one (best of two; warm-up, phase "
        f"start and covariance included), of which the iterations "
        f"{r['warm_iterations_s']:.2f} s; profiles (5 values each) "
        f"{r['profiles_s']:.2f} s more.",
        f"scipy least_squares (trf, 2-point FD Jacobian, same residuals without "
        f"tangents, from the same start and warm orbits): {b['nfev']} residual "
        f"evaluations + {b['njev']} Jacobians = {b['evaluations']} residual "
        f"evaluations, {b['run_s']:.2f} s (best of three; + {b['compile_s']:.2f} s "
        f"first call), status {b['status']}: {r['ratio_iterations']:.1f}x the "
        f"rubjax iterations, {r['ratio_warm']:.1f}x the whole warm fit.",
        "",
        "`rubjax identify --data rig.npz --free mu,beta,zeta_l,me --json` in fresh "
        "processes:",
        "",
        *_table(
            ["compilation cache", "fit s (compile included)", "process s", "rc"],
            [
                [c["cache"], f"{c['fit_s']:.2f}", f"{c['process_s']:.2f}", c["rc"]]
                for c in r["cli"]
            ],
        ),
    ]
    if "calibration" in r:
        c = r["calibration"]
        lines += [
            "",
            f"Calibration: (fit - truth) / stderr over {c['seeds']} noise draws of "
            f"the same rig (seeds 1000..); right standard errors give mean 0 +- "
            f"{1 / np.sqrt(c['seeds']):.2f} and RMS 1 +- "
            f"{1 / np.sqrt(2 * c['seeds']):.2f}.",
            "",
            *_table(
                ["parameter", "mean z", "RMS z", "max |z|"],
                [
                    [n, f"{m:+.2f}", f"{q:.2f}", f"{x:.2f}"]
                    for n, m, q, x in zip(
                        c["names"], c["mean"], c["rms"], c["max_abs"], strict=True
                    )
                ],
            ),
        ]
    return "\n".join(lines) + "\n"


def machine():
    return dict(
        platform=platform.platform(),
        processor=platform.processor() or platform.machine(),
        cpus=os.cpu_count(),
        device=str(jax.devices()[0]),
        python=platform.python_version(),
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--baseline-revs",
        type=int,
        default=300,
        help="revolutions per forward simulation in the FD baseline",
    )
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--quick", action="store_true", help="skip the width/kind studies")
    ap.add_argument(
        "--seeds",
        type=int,
        default=20,
        help="noise draws of the rig recording's calibration (0: none)",
    )
    ap.add_argument(
        "--recording-only",
        action="store_true",
        help="only the rig recording's fit (results/identify_recording.{md,json})",
    )
    args = ap.parse_args(argv)
    out_dir = Path(args.out)
    if args.recording_only:
        print(_recording_markdown(recording_benchmark(out_dir, args.seeds)))
        return
    contact = rj.Smooth(width=5e-8)
    hz = speeds_hz()
    data = synthesize(
        rj.Params(**TRUE), hz, noise=0.01, seed=0, contact=contact, model="lateral"
    )
    result: dict[str, object] = dict(
        date=datetime.datetime.now().isoformat(timespec="seconds"),
        command="python -m benchmarks.bench_identify " + " ".join(argv or sys.argv[1:]),
        machine=machine(),
        versions=_io.versions() | {"scipy": scipy.__version__},
        problem=dict(
            true=TRUE,
            init=INIT,
            s=S_VALUES,
            speeds_hz=hz,
            noise=0.01,
            kinds=list(data.kinds),
            model="lateral",
            contact="smooth 5e-8 m",
        ),
    )

    print("gradient fit ...", file=sys.stderr)
    # First call compiles; the second, on the same shapes, shows the run time.
    res, vals = gradient_fit(data, contact)
    res2, _ = gradient_fit(data, contact)
    result["gradient"] = dict(
        values=vals,
        rel_err=rel_err(vals),
        stderr=dict(mu=res.stderr["mu"], beta=res.stderr["beta"]),
        z=dict(
            mu=(vals["mu"] - 0.5) / res.stderr["mu"],
            beta=(vals["beta"] - 0.04) / res.stderr["beta"],
        ),
        correlation=float(res.correlation[0, 1]),
        sigma=res.sigma,
        iterations=res.iterations,
        evaluations=res.evaluations,
        total_s=res.seconds,
        warm_total_s=res2.seconds,
        loss=res.loss,
        converged=res.converged,
        max_multiplier=res.max_multiplier,
    )
    print("FD baseline ...", file=sys.stderr)
    base = baseline_fit(data, contact, args.baseline_revs)
    base["rel_err"] = rel_err(base["values"])
    base["rel_diff_to_gradient"] = {
        n: abs(base["values"][n] - vals[n]) / vals[n] for n in vals
    }
    result["baseline"] = base
    result["baseline_revs"] = args.baseline_revs
    result["ratio_total"] = base["total_s"] / res.seconds
    result["ratio_warm"] = base["run_s"] / res2.seconds

    print("command line, persistent compilation cache ...", file=sys.stderr)
    result["cli"] = cli_runs()

    print("gradient checks ...", file=sys.stderr)
    result["gradcheck"] = [
        gradient_check(rj.Smooth(width=5e-8), "smooth 5e-8 m"),
        gradient_check(rj.Switched(), "switched"),
    ]

    if not args.quick:
        print("width and kind studies ...", file=sys.stderr)
        widths = []
        for w in (1e-8, 5e-8, 1e-7):
            c = rj.Smooth(width=w)
            d = synthesize(
                rj.Params(**TRUE), hz, noise=0.01, seed=0, contact=c, model="lateral"
            )
            r, v = gradient_fit(d, c)
            widths.append(
                dict(
                    width=w,
                    values=v,
                    rel_err=rel_err(v),
                    stderr=[r.stderr[n] for n in r.free],
                    corr=float(r.correlation[0, 1]),
                    iterations=r.iterations,
                    seconds=r.seconds,
                    converged=r.converged,
                )
            )
        result["widths"] = widths
        kinds = []
        for kd in (("samples",), ("spectra",), ("orbits",), ("samples", "spectra")):
            d = synthesize(
                rj.Params(**TRUE),
                hz,
                kinds=kd,
                noise=0.01,
                seed=0,
                contact=contact,
                model="lateral",
            )
            r, v = gradient_fit(d, contact)
            kinds.append(
                dict(
                    kinds=list(kd),
                    n=d.size,
                    values=v,
                    rel_err=rel_err(v),
                    rel_stderr=[r.stderr["mu"] / 0.5, r.stderr["beta"] / 0.04],
                    corr=float(r.correlation[0, 1]),
                    iterations=r.iterations,
                    converged=r.converged,
                )
            )
        result["kinds"] = kinds

    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "identify.json").write_text(json.dumps(result, indent=2))
    (out_dir / "identify.md").write_text(_markdown(result))
    print(_markdown(result))
    print(_recording_markdown(recording_benchmark(out_dir, args.seeds)))


def _row(*cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _table(header, rows) -> list[str]:
    return [_row(*header), _row(*(["---"] * len(header))), *(_row(*r) for r in rows)]


def _markdown(r) -> str:
    g, b = r["gradient"], r["baseline"]
    m = r["machine"]
    gv, bv = g["values"], b["values"]
    d = b["rel_diff_to_gradient"]
    lines = [
        "# Identification benchmark: gradient (shooting + implicit AD) vs FD",
        "",
        f"Date {r['date']}; command `{r['command']}`.",
        f"Machine: {m['processor']}, {m['cpus']} CPUs, {m['platform']}, "
        f"JAX device {m['device']}.",
        "Versions: " + ", ".join(f"{k} {v}" for k, v in r["versions"].items()) + ".",
        "",
        "Problem: truth mu=0.5, beta=0.04; start mu=0.25, beta=0.08; lateral model,",
        f"smooth contact 5e-8 m; speeds s={list(r['problem']['s'])} (period 1); "
        f"measurements {r['problem']['kinds']}, 1 % noise.",
        "",
        *_table(
            [
                "method",
                "mu",
                "beta",
                "rel. err mu",
                "rel. err beta",
                "iterations",
                "simulations / evals",
                "compile+run s",
                "warm run s",
            ],
            [
                [
                    "rubjax identify (optimistix LM, implicit AD)",
                    f"{gv['mu']:.5f}",
                    f"{gv['beta']:.6f}",
                    f"{g['rel_err']['mu']:.2e}",
                    f"{g['rel_err']['beta']:.2e}",
                    g["iterations"],
                    f"{g['evaluations']} residual+Jacobian evals",
                    f"{g['total_s']:.2f}",
                    f"{g['warm_total_s']:.2f}",
                ],
                [
                    f"scipy least_squares, FD, {r['baseline_revs']} revs from rest",
                    f"{bv['mu']:.5f}",
                    f"{bv['beta']:.6f}",
                    f"{b['rel_err']['mu']:.2e}",
                    f"{b['rel_err']['beta']:.2e}",
                    f"{b['njev']} Jacobians",
                    f"{b['nfev']} + {2 * b['njev']} FD = {b['sims']}",
                    f"{b['total_s']:.2f}",
                    f"{b['run_s']:.2f}",
                ],
            ],
        ),
        "",
        f"Wall-time ratio baseline / gradient: {r['ratio_total']:.1f}x including "
        f"compilation, {r['ratio_warm']:.1f}x warm (compiled) runs. The two optima "
        f"differ by {d['mu']:.1e} (mu) and {d['beta']:.1e} (beta) relative.",
        f"Gradient fit: stderr mu {g['stderr']['mu']:.2e}, beta "
        f"{g['stderr']['beta']:.2e}; (fit - truth)/stderr = {g['z']['mu']:+.2f}, "
        f"{g['z']['beta']:+.2f}; correlation {g['correlation']:+.2f}; sigma "
        f"{g['sigma']:.4f}; converged {g['converged']}, largest Floquet multiplier "
        f"{g['max_multiplier']:.3f}.",
        "",
        "## Command line: `rubjax identify --synthetic --json` in fresh processes",
        "",
        *_table(
            ["compilation cache", "fit s (compile included)", "process s", "rc"],
            [
                [c["cache"], f"{c['fit_s']:.2f}", f"{c['process_s']:.2f}", c["rc"]]
                for c in r.get("cli", [])
            ],
        ),
        "",
        "## Gradient check: AD (implicit) vs central FD, relative error per component",
        "",
        *_table(
            ["contact", "h (relative)", "mu", "beta"],
            [
                [
                    gc["contact"],
                    f"{row['h']:.0e}",
                    f"{row['rel_mu']:.1e}",
                    f"{row['rel_beta']:.1e}",
                ]
                for gc in r["gradcheck"]
                for row in gc["rows"]
            ],
        ),
        "",
        "Roughness of dL/dmu along a line of 41 beta values within ±0.2 % "
        "(max |second difference| / max |dL/dmu|): "
        + ", ".join(
            f"{gc['contact']}: {gc['roughness_dmu']:.1e}" for gc in r["gradcheck"]
        )
        + ".",
    ]
    if "widths" in r:
        lines += ["", "## Contact width", ""]
        lines += _table(
            [
                "width m",
                "rel. err mu",
                "rel. err beta",
                "stderr mu",
                "stderr beta",
                "corr",
                "iterations",
                "s",
            ],
            [
                [
                    f"{w['width']:.0e}",
                    f"{w['rel_err']['mu']:.1e}",
                    f"{w['rel_err']['beta']:.1e}",
                    f"{w['stderr'][0]:.1e}",
                    f"{w['stderr'][1]:.1e}",
                    f"{w['corr']:+.2f}",
                    w["iterations"],
                    f"{w['seconds']:.1f}",
                ]
                for w in r["widths"]
            ],
        )
        lines += ["", "## Which measurements constrain what", ""]
        lines += _table(
            [
                "kinds",
                "numbers",
                "rel. err mu",
                "rel. err beta",
                "rel. stderr mu",
                "rel. stderr beta",
                "corr",
                "converged",
            ],
            [
                [
                    "+".join(k["kinds"]),
                    k["n"],
                    f"{k['rel_err']['mu']:.1e}",
                    f"{k['rel_err']['beta']:.1e}",
                    f"{k['rel_stderr'][0]:.1e}",
                    f"{k['rel_stderr'][1]:.1e}",
                    f"{k['corr']:+.2f}",
                    k["converged"],
                ]
                for k in r["kinds"]
            ],
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
