"""Benchmark: the Figure 3 sweep, rubjax against the ways a user would otherwise do it.

The workload is the same for every contender: both models (lateral and
torsional), the 407 drive speeds 4..410 Hz in 1 Hz steps (s =
`Params.speed_ratio(hz)`, Table 1 parameters, switched contact, printed
equations), 500 revolutions from rest, the last 125 sampled once per
revolution. The contenders:

* **rubjax figure3** - the whole `rubjax figure3 --out DIR` process as a user
  runs it: import, compile, both sweeps, and also the result file, two PNGs
  and 8 dense orbit runs. Wall time and peak RSS of the process.
* **rubjax.sweep** - the public function in a fresh process (host devices =
  cores, as the CLI sets them), both models, called twice: the first call
  compiles and runs, the second reuses the compiled program. The JAX
  compile-time events (tracing, lowering, XLA compile) of the first call are
  summed to split it into compile and run.
* **numba RK4** - `baselines.poincare_numba_rk4_grid`: classic RK4 hand-written
  on scalars and compiled with Numba, one thread, one speed after another,
  with exactly rubjax's step count per revolution at every speed
  (`rubjax.steps_array`), so both do the same arithmetic work. Its compile
  time (first call) is reported apart from its run time.
* **diffrax vmap** - the straightforward first attempt with diffrax: Tsit5 with a
  PID step-size controller, `SaveAt(ts=...)` at the sample times, `jax.vmap`
  over the whole grid, rubjax's own vector fields (`rubjax.Lateral()`,
  `rubjax.Torsional()`) with `Params.coefficients(s)` as the arguments. Under
  `vmap` every lane keeps stepping until the slowest lane (the lowest speed)
  has finished, which is exactly what a first attempt pays for. Measured on a
  41-speed subset spread over the grid (cost ~ lanes x the slowest lane's
  steps, so it extrapolates linearly in the lane count) and on the full grid
  too when the subset predicts the full run fits the time limit.
* **solve_ivp loop** - `baselines.poincare_solve_ivp`: SciPy's DOP853 with a
  pure-Python right-hand side, one call per speed. Measured on ~12 speeds spread
  over the grid (plus the accuracy points), both models, and EXTRAPOLATED to the
  full grid: the cost per simulated second, time x s, is interpolated linearly
  in s and summed over the grid (the pure 1/s law, corrected for the change
  between contact and no-contact regimes).

Fairness: the adaptive contenders get the loosest tolerance of a ladder (1e-6,
1e-7, ...) that meets the accuracy bar; the fixed-step ones use rubjax's step
counts. The bar: at speeds in periodic regimes (verified on the reference), the
(x, y) Poincaré samples must agree with a converged reference, rubjax
`Adaptive(Dopri8, rtol=atol=1e-11)` (checked itself against SciPy DOP853 at
rtol 1e-12), to within 1e-3 of the response amplitude, or the contender's
timing does not count. The errors are printed and recorded.

Also measured: cost per integrated revolution as the grid grows (51, 102, 204,
407 speeds) and as n_rev grows (100, 200, 500), and a 2-D map of 400 speeds x
100 RTS values at a reduced number of revolutions (peak RSS, points/s, and the
full-protocol time estimated from the measured cost per revolution).

Every contender runs in its own fresh process, one after another, so that
compile caches, memory and threads do not leak between them.

Run: python -m benchmarks.bench_sweep [--quick]   (or python -m benchmarks.run_all)
Writes benchmarks/results/sweep.json and sweep.md (results/quick/ with --quick).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks import _common as common

#: accuracy bar: max |sample - reference| / response amplitude
ACCURACY_BAR = 1e-3
#: speeds whose nearest grid points are checked (periodic regimes expected)
ACCURACY_TARGETS = (0.5, 0.75, 0.9, 1.4, 2.85, 3.85)
#: tolerance ladder for the adaptive contenders (loosest first)
RTOL_LADDER = (1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
MODELS = ("lateral", "torsional")

FULL = dict(
    quick=False,
    hz_step=1,  # 407 speeds
    n_rev=500,
    n_keep=125,
    ivp_subset=12,
    ivp_check_reference=True,
    diffrax_subset_step=10,  # every 10th speed: 41
    diffrax_full_limit_s=600.0,
    scaling_steps=(8, 4, 2),  # grid subsets of 51, 102, 204 speeds (+ the full 407)
    scaling_n_rev=(100, 200),  # (+ the full 500)
    map_shape=(400, 100),
    map_n_rev=(50, 40, 30, 20),  # the largest that is predicted to fit map_budget_s
    map_budget_s=300.0,
)

QUICK = dict(
    quick=True,
    hz_step=10,  # the `--reduced` grid: 41 speeds
    n_rev=20,
    n_keep=10,
    ivp_subset=4,
    ivp_check_reference=True,
    diffrax_subset_step=4,
    diffrax_full_limit_s=60.0,
    scaling_steps=(4,),
    scaling_n_rev=(10,),
    map_shape=(40, 10),
    map_n_rev=(10,),
    map_budget_s=30.0,
)


# ---------------------------------------------------------------------------
# the workload


def workload(cfg: dict) -> dict:
    """The speed grid, rubjax's step counts and the accuracy points."""
    import rubjax as rj
    from rubjax._solve import steps_array

    params = rj.Params()
    hz = np.arange(4, 411, cfg["hz_step"], dtype=float)
    s = np.asarray(params.speed_ratio(hz))
    steps = steps_array(params, s)
    acc = sorted({int(np.argmin(np.abs(s - t))) for t in ACCURACY_TARGETS})
    return dict(
        hz=hz.tolist(),
        s=s.tolist(),
        steps=steps.tolist(),
        n_rev=cfg["n_rev"],
        n_keep=cfg["n_keep"],
        acc_idx=acc,
        acc_s=[float(s[i]) for i in acc],
    )


def map_grid(shape) -> tuple[np.ndarray, np.ndarray]:
    """The 2-D map's axes: speeds over the Figure 3 range, RTS 0.05..5."""
    import rubjax as rj

    params = rj.Params()
    s = np.linspace(params.speed_ratio(4.0), params.speed_ratio(410.0), shape[0])
    return np.asarray(s), np.linspace(0.05, 5.0, shape[1])


def map_steps_per_rev(shape) -> int:
    """Steps per revolution summed over the 2-D map (rubjax's step counts)."""
    import rubjax as rj
    from rubjax._solve import steps_array

    s, rts = map_grid(shape)
    S, R = np.meshgrid(s, rts, indexing="ij")
    return int(np.sum(steps_array(rj.Params().replace(rts=R.ravel()), S.ravel())))


def choose_map_n_rev(cfg: dict, spec: dict, sweep_result: dict) -> tuple[int, float]:
    """The largest of cfg["map_n_rev"] whose map run is predicted to fit the budget.

    The prediction uses the torsional sweep's measured run time per point-step.
    Returns (n_rev, predicted run seconds).
    """
    run_s = sweep_result["models"]["torsional"]["second"]["run_s"]
    per_step = run_s / total_steps(spec)
    per_rev = map_steps_per_rev(cfg["map_shape"])
    for nr in cfg["map_n_rev"]:
        if per_step * per_rev * nr <= cfg["map_budget_s"]:
            return nr, per_step * per_rev * nr
    nr = cfg["map_n_rev"][-1]
    return nr, per_step * per_rev * nr


def total_steps(spec: dict, idx=None) -> int:
    """Steps of one model over (a subset of) the grid: sum of steps/rev x n_rev."""
    steps = np.asarray(spec["steps"])
    steps = steps if idx is None else steps[np.asarray(idx)]
    return int(steps.sum()) * spec["n_rev"]


# ---------------------------------------------------------------------------
# workers: each runs in its own process (`--worker NAME`)


class CompileTimer:
    """Sums JAX's compile events (tracing, lowering to MLIR, XLA compile)."""

    EVENTS = (
        "/jax/core/compile/jaxpr_trace_duration",
        "/jax/core/compile/jaxpr_to_mlir_module_duration",
        "/jax/core/compile/backend_compile_duration",
    )

    def __init__(self):
        import jax.monitoring

        self.total = 0.0
        jax.monitoring.register_event_duration_secs_listener(self._on_event)

    def _on_event(self, name, duration, **_):
        if name in self.EVENTS:
            self.total += duration

    def __enter__(self):
        self._start = self.total
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.wall = time.perf_counter() - self._t0
        self.compile = self.total - self._start
        self.run = self.wall - self.compile


def _set_host_devices():
    # The CLI splits the CPU into one XLA host device per core; the in-process
    # measurements do the same so that they time the same program.
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        n = os.cpu_count() or 1
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}"


def worker_reference(spec: dict) -> dict:
    """Converged reference at the accuracy points (and a SciPy cross-check)."""
    _set_host_devices()
    import rubjax as rj

    params = rj.Params()
    method = rj.Adaptive(rtol=1e-11, atol=1e-11)
    out = {}
    for model in MODELS:
        for i, s in zip(spec["acc_idx"], spec["acc_s"], strict=True):
            t0 = time.perf_counter()
            # steps_per_rev only sets the first trial step of the adaptive
            # solver; a constant keeps one compiled program for all speeds.
            sol = rj.simulate(
                params,
                s,
                model=model,
                n_rev=spec["n_rev"],
                n_keep=spec["n_keep"],
                method=method,
                steps_per_rev=64,
            )
            ref = np.asarray(sol.state)
            entry = dict(
                samples=ref.tolist(),
                status=int(sol.status),
                period=common.period_of(ref),
                seconds=time.perf_counter() - t0,
            )
            # The SciPy cross-check of the reference is slow (~1 min per point
            # at 500 revolutions), so it runs on three torsional points only.
            if (
                spec.get("ivp_check_reference")
                and model == "torsional"
                and i
                in (
                    spec["acc_idx"][0],
                    spec["acc_idx"][len(spec["acc_idx"]) // 2],
                    spec["acc_idx"][-1],
                )
            ):
                from benchmarks import baselines

                t0 = time.perf_counter()
                ivp = baselines.poincare_solve_ivp(
                    s, model, n_rev=spec["n_rev"], n_keep=spec["n_keep"], rtol=1e-12
                )
                entry["ivp_1e-12_error"] = common.sample_error(ivp, ref)
                entry["ivp_1e-12_seconds"] = time.perf_counter() - t0
            out[f"{model}/{i}"] = entry
            print(
                f"reference {model} s={s:.4f}: period {entry['period']}, "
                f"{entry['seconds']:.1f} s",
                file=sys.stderr,
                flush=True,
            )
    return out


def worker_rubjax_sweep(spec: dict) -> dict:
    """`rubjax.sweep` twice per model (compile+run, run), then the scaling study."""
    _set_host_devices()
    import jax

    import rubjax as rj

    timer = CompileTimer()
    params = rj.Params()
    s = np.asarray(spec["s"])
    acc = spec["acc_idx"]
    kw = dict(n_rev=spec["n_rev"], n_keep=spec["n_keep"])
    out = dict(devices=[str(d) for d in jax.devices()], models={})
    for model in MODELS:
        calls = []
        for _ in range(2):
            with timer as t:
                r = rj.sweep(params, {"s": s}, model=model, **kw)
            calls.append(dict(wall_s=t.wall, compile_s=t.compile, run_s=t.run))
        samples = np.asarray(r.samples)
        out["models"][model] = dict(
            first=calls[0],
            second=calls[1],
            n_failed=int(np.sum(np.asarray(r.status) != 0)),
            samples={str(i): samples[i].tolist() for i in acc},
        )
    # Scaling (torsional): grid subsets at the full n_rev, then n_rev on the full grid.
    base = out["models"]["torsional"]["second"]
    rows = [
        dict(
            points=len(s),
            n_rev=spec["n_rev"],
            steps=total_steps(spec),
            run_s=base["run_s"],
            compile_s=None,
        )
    ]
    for step in spec["scaling_steps"]:
        idx = np.arange(0, len(s), step)
        with timer as t:
            rj.sweep(params, {"s": s[idx]}, model="torsional", **kw)
        rows.append(
            dict(
                points=len(idx),
                n_rev=spec["n_rev"],
                steps=total_steps(spec, idx),
                run_s=t.run,
                compile_s=t.compile,
            )
        )
    for n_rev in spec["scaling_n_rev"]:
        with timer as t:
            rj.sweep(
                params,
                {"s": s},
                model="torsional",
                n_rev=n_rev,
                n_keep=min(spec["n_keep"], n_rev),
            )
        steps = int(np.sum(spec["steps"])) * n_rev
        rows.append(
            dict(
                points=len(s),
                n_rev=n_rev,
                steps=steps,
                run_s=t.run,
                compile_s=t.compile,
            )
        )
    for row in rows:
        row["ns_per_point_step"] = 1e9 * row["run_s"] / row["steps"]
        row["ms_per_point_rev"] = 1e3 * row["run_s"] / (row["points"] * row["n_rev"])
    out["scaling"] = rows
    return out


def worker_numba(spec: dict) -> dict:
    """Numba RK4 over the grid, one thread, rubjax's step counts."""
    t0 = time.perf_counter()
    from benchmarks import baselines

    import_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    # The first call compiles the kernel (one signature serves both models).
    baselines.poincare_numba_rk4(1.0, "torsional", n_rev=1, n_keep=1, steps_per_rev=8)
    compile_s = time.perf_counter() - t0
    out = dict(import_s=import_s, compile_s=compile_s, models={})
    for model in MODELS:
        t0 = time.perf_counter()
        y = baselines.poincare_numba_rk4_grid(
            spec["s"],
            model,
            n_rev=spec["n_rev"],
            n_keep=spec["n_keep"],
            n_steps=spec["steps"],
        )
        run_s = time.perf_counter() - t0
        out["models"][model] = dict(
            run_s=run_s,
            ns_per_point_step=1e9 * run_s / total_steps(spec),
            samples={str(i): y[i].tolist() for i in spec["acc_idx"]},
        )
        print(f"numba {model}: {run_s:.1f} s", file=sys.stderr, flush=True)
    return out


def _ladder(run_acc, reference: dict, gate: list[int]):
    """Loosest tolerance of RTOL_LADDER whose samples meet the accuracy bar.

    `run_acc(rtol)` returns {f"{model}/{i}": samples} at the accuracy points.
    Returns (rtol, errors per rung, samples of the chosen rung, passed).
    """
    tried = []
    for rtol in RTOL_LADDER:
        samples = run_acc(rtol)
        errs = {
            k: common.sample_error(v, reference[k]["samples"])
            for k, v in samples.items()
        }
        worst = max(e for k, e in errs.items() if int(k.split("/")[1]) in gate)
        tried.append(dict(rtol=rtol, errors=errs, worst_gated=worst))
        print(
            f"  rtol {rtol:.0e}: worst error {worst:.2e}", file=sys.stderr, flush=True
        )
        if worst <= ACCURACY_BAR:
            return rtol, tried, samples, True
    return rtol, tried, samples, False


def worker_ivp(spec: dict) -> dict:
    """SciPy DOP853 per speed: tolerance ladder, then a timed subset of speeds."""
    from benchmarks import baselines

    s = np.asarray(spec["s"])
    seconds: dict[str, dict[int, float]] = {m: {} for m in MODELS}

    def run(model, i, rtol):
        t0 = time.perf_counter()
        y = baselines.poincare_solve_ivp(
            float(s[i]), model, n_rev=spec["n_rev"], n_keep=spec["n_keep"], rtol=rtol
        )
        return y, time.perf_counter() - t0

    def run_acc(rtol):
        out = {}
        for model in MODELS:
            for i in spec["acc_idx"]:
                y, dt = run(model, i, rtol)
                seconds[model][i] = dt
                out[f"{model}/{i}"] = y.tolist()
        return out

    print("solve_ivp tolerance ladder:", file=sys.stderr, flush=True)
    rtol, tried, samples, passed = _ladder(
        run_acc, spec["reference"], spec["ladder_gate"]
    )
    subset = np.unique(
        np.round(np.linspace(0, len(s) - 1, spec["ivp_subset"])).astype(int)
    )
    for model in MODELS:
        for i in subset:
            if int(i) not in seconds[model]:
                _, seconds[model][int(i)] = run(model, int(i), rtol)
                print(
                    f"solve_ivp {model} s={s[i]:.3f}: {seconds[model][int(i)]:.1f} s",
                    file=sys.stderr,
                    flush=True,
                )
    return dict(
        rtol=rtol,
        passed=passed,
        ladder=tried,
        samples=samples,
        seconds={m: {str(k): v for k, v in d.items()} for m, d in seconds.items()},
    )


def worker_diffrax(spec: dict) -> dict:
    """diffrax Tsit5 + PID, vmapped over the grid: ladder, subset, maybe full grid."""
    import diffrax
    import jax
    import jax.numpy as jnp

    import rubjax as rj
    from benchmarks.baselines import STATE_SCALES

    timer = CompileTimer()
    params = rj.Params()
    n_rev, n_keep = spec["n_rev"], spec["n_keep"]
    s_all = np.asarray(spec["s"])

    def make(model):
        scale = jnp.asarray(STATE_SCALES[: model.n_state])

        def solve(s, rtol):
            c = params.coefficients(s)
            T = 2 * jnp.pi / c.Omega
            sol = diffrax.diffeqsolve(
                diffrax.ODETerm(model),
                diffrax.Tsit5(),
                t0=0.0,
                t1=n_rev * T,
                dt0=None,
                y0=jnp.zeros(model.n_state),
                args=c,
                saveat=diffrax.SaveAt(ts=jnp.arange(n_rev - n_keep + 1, n_rev + 1) * T),
                stepsize_controller=diffrax.PIDController(rtol=rtol, atol=rtol * scale),
                max_steps=2**22,
                throw=False,
            )
            return (
                sol.ys,
                sol.result == diffrax.RESULTS.successful,
                sol.stats["num_steps"],
            )

        return jax.jit(jax.vmap(solve, in_axes=(0, None)))

    fns = {m: make(rj.Lateral() if m == "lateral" else rj.Torsional()) for m in MODELS}

    def run(model, idx, rtol):
        with timer as t:
            ys, ok, steps = fns[model](jnp.asarray(s_all[idx]), jnp.asarray(rtol))
            ys = np.asarray(ys)
        return ys, np.asarray(ok), np.asarray(steps), t

    def run_acc(rtol):
        out = {}
        for model in MODELS:
            ys, ok, _, _ = run(model, spec["acc_idx"], rtol)
            if not ok.all():
                raise RuntimeError(f"diffrax failed at an accuracy point (rtol {rtol})")
            for j, i in enumerate(spec["acc_idx"]):
                out[f"{model}/{i}"] = ys[j].tolist()
        return out

    print("diffrax tolerance ladder:", file=sys.stderr, flush=True)
    rtol, tried, samples, passed = _ladder(
        run_acc, spec["reference"], spec["ladder_gate"]
    )
    out = dict(rtol=rtol, passed=passed, ladder=tried, samples=samples, runs={})
    sub = np.arange(0, len(s_all), spec["diffrax_subset_step"])
    grids = [("subset", sub)]
    for name, idx in grids:  # the subset may append the full grid below
        for model in MODELS:
            _, ok, steps, t = run(model, idx, rtol)
            out["runs"][f"{name}/{model}"] = dict(
                points=len(idx),
                wall_s=t.wall,
                compile_s=t.compile,
                run_s=t.run,
                n_failed=int(np.sum(~ok)),
                max_steps=int(steps.max()),
                mean_steps=float(steps.mean()),
            )
            print(
                f"diffrax {name} {model} ({len(idx)} speeds): {t.wall:.1f} s "
                f"(compile {t.compile:.1f} s)",
                file=sys.stderr,
                flush=True,
            )
        if name == "subset":
            predicted = sum(
                out["runs"][f"subset/{m}"]["run_s"] * len(s_all) / len(idx)
                + out["runs"][f"subset/{m}"]["compile_s"]
                for m in MODELS
            )
            out["predicted_full_s"] = predicted
            if predicted <= spec["diffrax_full_limit_s"]:
                grids.append(("full", np.arange(len(s_all))))
    return out


def worker_map(spec: dict) -> dict:
    """A 2-D map, speeds x RTS, torsional model, through `rubjax.sweep`."""
    _set_host_devices()
    import rubjax as rj

    timer = CompileTimer()
    params = rj.Params()
    s, rts = map_grid(spec["map_shape"])
    n_s, n_rts = len(s), len(rts)
    with timer as t:
        r = rj.sweep(
            params,
            {"s": s, "rts": rts},
            model="torsional",
            n_rev=spec["map_n_rev"],
            n_keep=spec["map_n_keep"],
        )
    return dict(
        shape=[n_s, n_rts],
        s_range=[float(s[0]), float(s[-1])],
        rts_range=[float(rts[0]), float(rts[-1])],
        n_rev=spec["map_n_rev"],
        n_keep=spec["map_n_keep"],
        wall_s=t.wall,
        compile_s=t.compile,
        run_s=t.run,
        steps=int(np.sum(r.n_steps)) * spec["map_n_rev"],
        n_failed=int(np.sum(np.asarray(r.status) != 0)),
        samples_mib=np.asarray(r.samples).nbytes / 2**20,
    )


WORKERS = dict(
    reference=worker_reference,
    rubjax_sweep=worker_rubjax_sweep,
    numba=worker_numba,
    ivp=worker_ivp,
    diffrax=worker_diffrax,
    map=worker_map,
)


def _run_worker(name: str, spec: dict, tmp: Path, env=None, timeout=None) -> dict:
    spec_path, result_path = tmp / f"{name}.spec.json", tmp / f"{name}.result.json"
    spec_path.write_text(json.dumps(spec))
    cmd = [
        common.PYTHON,
        "-m",
        "benchmarks.bench_sweep",
        "--worker",
        name,
        "--spec",
        str(spec_path),
        "--result",
        str(result_path),
    ]
    m = common.measure_process(cmd, env=env, timeout=timeout, label=name)
    if m["returncode"] != 0:
        raise RuntimeError(
            f"worker {name} failed (exit {m['returncode']}):\n{m['stdout']}"
        )
    return dict(
        result=json.loads(result_path.read_text()),
        wall_s=m["wall_s"],
        peak_rss_mib=m["peak_rss_mib"],
        command="python -m benchmarks.bench_sweep --worker " + name,
    )


def _rubjax_cli(spec: dict, cfg: dict, tmp: Path) -> dict:
    """The whole `rubjax figure3` process: wall, peak RSS, samples from its file."""
    exe = Path(common.PYTHON).parent / "rubjax"
    cmd = [str(exe)] if exe.exists() else [common.PYTHON, "-m", "rubjax"]
    out_dir = tmp / "figure3"
    args = ["figure3", "--out", str(out_dir)]
    if cfg["quick"]:
        args.append("--reduced")
    if spec["n_rev"] != 500 or spec["n_keep"] != 125:
        args += ["--n-rev", str(spec["n_rev"]), "--n-keep", str(spec["n_keep"])]
    # A fresh persistent compilation cache: the first run compiles everything
    # (the number the targets use); the second is a user's repeated run.
    env = {"RUBJAX_CACHE_DIR": str(tmp / "xla_cache")}
    m = common.measure_process(cmd + args, label="rubjax figure3", env=env)
    if m["returncode"] != 0:
        raise RuntimeError(
            f"rubjax figure3 failed (exit {m['returncode']}):\n{m['stdout']}"
        )
    warm = common.measure_process(
        cmd + args, label="rubjax figure3 (warm cache)", env=env
    )
    with np.load(out_dir / "figure3.npz") as f:
        if not np.allclose(f["s"], spec["s"], rtol=1e-12, atol=0):
            raise RuntimeError(
                "rubjax figure3 ran a different speed grid than the benchmark"
            )
        samples = {}
        n_failed = {}
        for model in MODELS:
            xy = np.stack([f[f"x_{model}"], f[f"y_{model}"]], axis=-1)
            samples[model] = {str(i): xy[i].tolist() for i in spec["acc_idx"]}
            n_failed[model] = int(np.sum(f[f"status_{model}"] != 0))
    return dict(
        command="rubjax " + " ".join(a if a != str(out_dir) else "DIR" for a in args),
        wall_s=m["wall_s"],
        warm_wall_s=warm["wall_s"],
        peak_rss_mib=m["peak_rss_mib"],
        stdout=m["stdout"].strip(),
        samples=samples,
        n_failed=n_failed,
    )


# ---------------------------------------------------------------------------
# analysis


def extrapolate_ivp(
    s_grid, seconds: dict[str, float], n_points: int | None = None
) -> float:
    """Full-grid time of one model from per-speed times at some speeds.

    The cost per simulated second, time x s (up to a constant), is interpolated
    linearly in s between the measured speeds (held constant beyond them) and
    summed over the grid as cost(s) / s.
    """
    s_grid = np.asarray(s_grid)
    idx = np.array(sorted(int(k) for k in seconds))
    t = np.array([seconds[str(i)] for i in idx])
    w = t * s_grid[idx]
    return float(np.sum(np.interp(s_grid, s_grid[idx], w) / s_grid))


def _all_ok(*oks):
    """False if any accuracy check failed, None if any was not judged, else True."""
    if any(ok is False for ok in oks):
        return False
    return None if any(ok is None for ok in oks) else True


def analyse(cfg: dict, spec: dict, parts: dict) -> dict:
    """Accuracy per contender, the headline numbers and the targets."""
    ref = parts["reference"]["result"]
    acc_keys = [f"{m}/{i}" for m in MODELS for i in spec["acc_idx"]]
    gate = spec["gate"]

    def errors(samples_by_key):
        errs = {
            k: common.sample_error(samples_by_key[k], ref[k]["samples"])
            for k in acc_keys
        }
        gated = [e for k, e in errs.items() if int(k.split("/")[1]) in gate]
        if not gated:  # no periodic point (short runs): reported, not judged
            return dict(errors=errs, worst=max(errs.values()), ok=None)
        return dict(errors=errs, worst=max(gated), ok=max(gated) <= ACCURACY_BAR)

    cli = parts["cli"]
    sw = parts["rubjax_sweep"]["result"]
    nb = parts["numba"]["result"]
    dx = parts["diffrax"]["result"]
    ivp = parts["ivp"]["result"]
    acc = dict(
        rubjax_figure3=errors(
            {f"{m}/{i}": v for m in MODELS for i, v in cli["samples"][m].items()}
        ),
        rubjax_sweep=errors(
            {
                f"{m}/{i}": v
                for m in MODELS
                for i, v in sw["models"][m]["samples"].items()
            }
        ),
        numba=errors(
            {
                f"{m}/{i}": v
                for m in MODELS
                for i, v in nb["models"][m]["samples"].items()
            }
        ),
        diffrax=errors(dx["samples"]),
        solve_ivp=errors(ivp["samples"]),
    )

    s = np.asarray(spec["s"])
    n = len(s)
    numba_total = nb["compile_s"] + sum(nb["models"][m]["run_s"] for m in MODELS)
    sweep_first = sum(sw["models"][m]["first"]["wall_s"] for m in MODELS)
    sweep_run = sum(sw["models"][m]["second"]["wall_s"] for m in MODELS)
    sweep_compile = sum(sw["models"][m]["first"]["compile_s"] for m in MODELS)
    dx_full = {m: dx["runs"].get(f"full/{m}") for m in MODELS}
    if all(dx_full.values()):
        dx_total = sum(r["wall_s"] for r in dx_full.values())
        dx_how = "measured on the full grid"
    else:
        dx_total = dx["predicted_full_s"]
        dx_how = (
            f"EXTRAPOLATED from {dx['runs']['subset/lateral']['points']} speeds "
            f"(run time x {n}/{dx['runs']['subset/lateral']['points']} + compile)"
        )
    ivp_est = {m: extrapolate_ivp(s, ivp["seconds"][m]) for m in MODELS}
    ivp_total = sum(ivp_est.values())
    ivp_measured = {m: sum(ivp["seconds"][m].values()) for m in MODELS}
    headline = dict(
        rubjax_figure3_wall_s=cli["wall_s"],
        rubjax_figure3_warm_wall_s=cli.get("warm_wall_s"),
        rubjax_figure3_peak_rss_mib=cli["peak_rss_mib"],
        rubjax_sweep_first_calls_s=sweep_first,
        rubjax_sweep_second_calls_s=sweep_run,
        rubjax_sweep_compile_s=sweep_compile,
        rubjax_sweep_process_wall_s=parts["rubjax_sweep"]["wall_s"],
        numba_compile_s=nb["compile_s"],
        numba_run_s=sum(nb["models"][m]["run_s"] for m in MODELS),
        numba_compile_plus_run_s=numba_total,
        numba_process_wall_s=parts["numba"]["wall_s"],
        numba_peak_rss_mib=parts["numba"]["peak_rss_mib"],
        diffrax_total_s=dx_total,
        diffrax_how=dx_how,
        solve_ivp_total_s=ivp_total,
        solve_ivp_how=(
            f"EXTRAPOLATED from {len(ivp['seconds']['lateral'])} speeds per model "
            f"(measured {sum(ivp_measured.values()):.1f} s in all)"
        ),
        solve_ivp_per_model_s=ivp_est,
    )

    def target(name, value, op, bar, valid, unit="", note=""):
        # valid: True, False (an accuracy bar failed) or None (not judged)
        met = value <= bar if op == "<=" else value >= bar
        margin = value / bar
        return dict(
            name=name,
            value=value,
            op=op,
            bar=bar,
            met=bool(met and valid is not False),
            valid=valid,
            margin=margin,
            unit=unit,
            note=note,
        )

    cli_ok = acc["rubjax_figure3"]["ok"]
    mem = parts["map"]
    targets = [
        target(
            "rubjax figure3 process / numba (compile + run)",
            cli["wall_s"] / numba_total,
            "<=",
            1.0,
            _all_ok(cli_ok, acc["numba"]["ok"]),
            "x",
            "whole process incl. PNGs and orbits vs numba kernel compile + both grids",
        ),
        target(
            "diffrax vmap / rubjax figure3 process",
            dx_total / cli["wall_s"],
            ">=",
            20.0,
            _all_ok(cli_ok, acc["diffrax"]["ok"]),
            "x",
            dx_how,
        ),
        target(
            "solve_ivp loop / rubjax figure3 process",
            ivp_total / cli["wall_s"],
            ">=",
            200.0,
            _all_ok(cli_ok, acc["solve_ivp"]["ok"]),
            "x",
            "solve_ivp time extrapolated",
        ),
        target(
            "rubjax figure3 peak RSS",
            cli["peak_rss_mib"] / 1024,
            "<=",
            1.0,
            True,
            "GiB",
        ),
        target(
            "2-D map {} x {} peak RSS".format(*mem["result"]["shape"]),
            mem["peak_rss_mib"] / 1024,
            "<=",
            1.0,
            True,
            "GiB",
            f"at n_rev = {mem['result']['n_rev']}; "
            f"{mem['result']['n_failed']} failed points",
        ),
    ]
    return dict(accuracy=acc, headline=headline, targets=targets)


def estimate_full(quick: dict) -> dict:
    """Rough duration of the full run, from a quick run's measured per-step rates.

    Run times scale with the work (steps x revolutions); compile times are taken
    as they were in the quick run. The reference's SciPy cross-check (3 points
    at rtol 1e-12) was measured at ~45 s per point at 500 revolutions.
    """
    qs, q = quick["spec"], quick["parts"]
    full = workload(FULL)
    f = (sum(full["steps"]) * FULL["n_rev"]) / (sum(qs["steps"]) * qs["n_rev"])
    sw = q["rubjax_sweep"]["result"]
    compile_s = sum(sw["models"][m]["first"]["compile_s"] for m in MODELS)
    run_s = sum(sw["models"][m]["second"]["run_s"] for m in MODELS)
    est = {"reference": 20.0 + 3 * 45.0}
    est["rubjax figure3"] = q["cli"]["wall_s"] + run_s * (f - 1)
    sweep_full = run_s * f
    scaling = (sweep_full / 2) * (
        sum(1 / k for k in FULL["scaling_steps"])
        + sum(FULL["scaling_n_rev"]) / FULL["n_rev"]
    )
    n_compiles = 2 + len(FULL["scaling_steps"]) + len(FULL["scaling_n_rev"])
    est["rubjax.sweep + scaling"] = (
        compile_s / 2 * n_compiles + 2 * sweep_full + scaling
    )
    nb = q["numba"]["result"]
    est["numba"] = nb["compile_s"] + sum(nb["models"][m]["run_s"] for m in MODELS) * f
    # diffrax under vmap: cost ~ lanes x the slowest lane's steps (which grow
    # with n_rev); subset and, if predicted under the limit, the full grid.
    dxr = q["diffrax"]["result"]["runs"]
    n_f = len(full["s"])
    lanes_f = n_f // FULL["diffrax_subset_step"] + 1
    dx = 0.0
    for m in MODELS:
        r = dxr[f"subset/{m}"]
        lane_step = r["run_s"] / (r["points"] * r["max_steps"])
        max_steps_f = r["max_steps"] * FULL["n_rev"] / qs["n_rev"]
        sub = lane_step * lanes_f * max_steps_f
        dx += 3 * r["compile_s"] + sub
        if sub * n_f / lanes_f * 2 <= FULL["diffrax_full_limit_s"]:
            dx += sub * n_f / lanes_f
    est["diffrax"] = dx
    ivp = q["ivp"]["result"]["seconds"]
    per_pt = np.mean([v for m in MODELS for v in ivp[m].values()])
    n_ivp = 2 * (FULL["ivp_subset"] + len(full["acc_idx"]) * 2)  # ~2 ladder rungs
    est["solve_ivp"] = per_pt * n_ivp * FULL["n_rev"] / qs["n_rev"]
    _, map_run = choose_map_n_rev(FULL, quick["spec"], sw)
    est["2-D map"] = map_run + compile_s / 2
    return dict(
        seconds={k: float(v) for k, v in est.items()},
        total_s=float(sum(est.values())),
        note=f"run times scaled by the work ratio ({f:.0f}x) from the quick run; "
        "solve_ivp's quick runs are mostly pre-contact transients, so its share is "
        "the least certain; treat the total as +-50 %",
    )


def _fmt_s(x):
    return f"{x:.3g} s" if x < 100 else f"{x:.0f} s"


def markdown(r: dict) -> str:
    """The Markdown section of RESULTS.md for this bench."""
    cfg, spec, parts, an = r["config"], r["spec"], r["parts"], r["analysis"]
    h = an["headline"]
    n = len(spec["s"])
    lines = [
        "## Figure 3 sweep: rubjax against numba, diffrax and solve_ivp",
        "",
        f"Workload: both models x {n} speeds "
        f"(s = {spec['s'][0]:.4f} .. {spec['s'][-1]:.4f}, "
        f"{spec['hz'][0]:.0f}..{spec['hz'][-1]:.0f} Hz in {cfg['hz_step']} Hz steps) x "
        f"{spec['n_rev']} revolutions from rest, last {spec['n_keep']} kept; "
        f"{total_steps(spec):,} RK4 steps per model at rubjax's step counts. "
        f"Command: `{r['command']}`.",
    ]
    if cfg["quick"]:
        lines += [
            "",
            "**QUICK RUN: reduced grid and revolutions; these numbers do not "
            "measure the targets.**",
        ]
    lines += ["", "### Accuracy (timings count only where the bar is met)", ""]
    ref = parts["reference"]["result"]
    gate = spec["gate"]
    lines.append(
        "Reference: rubjax `Adaptive(Dopri8, rtol=atol=1e-11)`. Error = max |(x, y) - "
        "reference| over the kept samples / max radius of the reference samples. "
        f"Bar: {ACCURACY_BAR:g} at the periodic points (period marked)."
        + (
            ""
            if spec["gate_periodic"]
            else " No accuracy point was verified periodic at this n_rev, so the "
            "accuracy is reported but not judged (the tolerance ladder compared the "
            "same transient trajectory at every point)."
        )
    )
    lines.append("")
    keys = [f"{m}/{i}" for m in MODELS for i in spec["acc_idx"]]
    names = list(an["accuracy"])
    has_ivp = any("ivp_1e-12_error" in ref[k] for k in keys)
    head = ["model", "s", "ref. period", *(["ref. vs solve_ivp 1e-12"] * has_ivp)]
    head += names
    rows = []
    for k in keys:
        model, i = k.split("/")
        mark = "" if int(i) in gate else "*"
        row = [model, f"{spec['s'][int(i)]:.4f}", str(ref[k]["period"] or "-") + mark]
        if has_ivp:
            e = ref[k].get("ivp_1e-12_error")
            row.append("" if e is None else f"{e:.1e}")
        row += [f"{an['accuracy'][c]['errors'][k]:.1e}" for c in names]
        rows.append(row)
    verdicts = {True: "yes", False: "**NO**", None: "not judged"}
    rows.append(
        [
            "worst gated",
            "",
            "",
            *([""] * has_ivp),
            *(f"{an['accuracy'][c]['worst']:.1e}" for c in names),
        ]
    )
    rows.append(
        [
            "meets the bar",
            "",
            "",
            *([""] * has_ivp),
            *(verdicts[an["accuracy"][c]["ok"]] for c in names),
        ]
    )
    lines.append(common.table(head, rows))
    lines.append("")
    lines.append(
        "`*`: not gated (reference not periodic there; `-`: no period <= 12). "
        "Tolerances chosen by the "
        f"ladder {', '.join(f'{x:.0e}' for x in RTOL_LADDER)} (loosest passing): "
        f"solve_ivp DOP853 rtol {parts['ivp']['result']['rtol']:.0e}, "
        f"diffrax Tsit5 rtol {parts['diffrax']['result']['rtol']:.0e} "
        "(atol = rtol x typical size of each state component)."
    )

    lines += ["", "### Wall time, both models, whole grid", ""]
    cli = parts["cli"]
    rows = [
        [
            "rubjax figure3 (whole process)",
            _fmt_s(h["rubjax_figure3_wall_s"]),
            f"{h['rubjax_figure3_peak_rss_mib']:.0f}",
            "measured",
            f"`{cli['command']}` (also writes figure3.npz, 2 PNGs, 8 dense orbit "
            "runs), empty compilation cache",
        ],
        [
            "rubjax figure3, repeated (warm compilation cache)",
            _fmt_s(h["rubjax_figure3_warm_wall_s"]),
            "",
            "measured",
            "the same command again: compiled programs come from the persistent cache",
        ],
        [
            "rubjax.sweep, first calls (compile + run)",
            _fmt_s(h["rubjax_sweep_first_calls_s"]),
            f"{parts['rubjax_sweep']['peak_rss_mib']:.0f}",
            "measured",
            f"compile {h['rubjax_sweep_compile_s']:.1f} s (JAX compile events)",
        ],
        [
            "rubjax.sweep, second calls (run only)",
            _fmt_s(h["rubjax_sweep_second_calls_s"]),
            "",
            "measured",
            "same sweeps, compiled program reused",
        ],
        [
            "numba RK4, 1 thread (compile + run)",
            _fmt_s(h["numba_compile_plus_run_s"]),
            f"{h['numba_peak_rss_mib']:.0f}",
            "measured",
            f"compile {h['numba_compile_s']:.2f} s, run {h['numba_run_s']:.1f} s; "
            f"process {h['numba_process_wall_s']:.1f} s",
        ],
        [
            "diffrax Tsit5 vmap (compile + run)",
            _fmt_s(h["diffrax_total_s"]),
            f"{parts['diffrax']['peak_rss_mib']:.0f}",
            "measured" if "measured" in h["diffrax_how"] else "extrapolated",
            h["diffrax_how"],
        ],
        [
            "solve_ivp DOP853 loop",
            _fmt_s(h["solve_ivp_total_s"]),
            f"{parts['ivp']['peak_rss_mib']:.0f}",
            "**extrapolated**",
            h["solve_ivp_how"],
        ],
    ]
    lines.append(
        common.table(["contender", "time", "peak RSS MiB", "how", "notes"], rows)
    )
    lines += ["", "Per model:", ""]
    sw = parts["rubjax_sweep"]["result"]["models"]
    nb = parts["numba"]["result"]["models"]
    dx = parts["diffrax"]["result"]["runs"]
    rows = []
    for m in MODELS:
        dxm = dx.get(f"full/{m}") or dx[f"subset/{m}"]
        rows.append(
            [
                m,
                f"{sw[m]['first']['wall_s']:.2f} ({sw[m]['first']['compile_s']:.2f} "
                f"compile)",
                f"{sw[m]['second']['wall_s']:.2f}",
                f"{1e9 * sw[m]['second']['run_s'] / total_steps(spec):.0f}",
                f"{nb[m]['run_s']:.2f}",
                f"{nb[m]['ns_per_point_step']:.0f}",
                f"{dxm['wall_s']:.1f} ({dxm['points']} speeds, {dxm['compile_s']:.1f} "
                f"compile, max {dxm['max_steps']:,} steps/lane)",
                f"{h['solve_ivp_per_model_s'][m]:.0f} (extrap.)",
            ]
        )
    lines.append(
        common.table(
            [
                "model",
                "rubjax.sweep 1st s",
                "2nd s",
                "ns/point-step",
                "numba s",
                "numba ns/point-step",
                "diffrax s",
                "solve_ivp s",
            ],
            rows,
        )
    )

    lines += ["", "### Targets (ratios from this one run)", ""]
    rows = []
    for t in an["targets"]:
        if t["met"]:
            verdict = "met"
        elif t["valid"] is False:
            verdict = "**does not count** (accuracy bar failed)"
        else:
            verdict = "**not met**"
        if t["valid"] is None:
            verdict += " (accuracy not judged)"
        how = f"{t['margin']:.3g}x the bar"
        rows.append(
            [
                t["name"],
                f"{t['value']:.3g} {t['unit']}",
                f"{t['op']} {t['bar']:g}",
                verdict,
                how,
                t["note"],
            ]
        )
    lines.append(
        common.table(
            ["target", "measured", "bar", "verdict", "value / bar", "notes"], rows
        )
    )
    other = [
        f"rubjax.sweep (both models, first calls) / numba compile + run: "
        f"{h['rubjax_sweep_first_calls_s'] / h['numba_compile_plus_run_s']:.2f}x",
        f"rubjax.sweep run only / numba run only: "
        f"{h['rubjax_sweep_second_calls_s'] / h['numba_run_s']:.2f}x "
        f"(rubjax on {len(parts['rubjax_sweep']['result']['devices'])} XLA host "
        "devices, "
        "numba on one thread)",
        f"rubjax figure3 process / numba process: "
        f"{h['rubjax_figure3_wall_s'] / h['numba_process_wall_s']:.2f}x",
        f"rubjax figure3 repeated (warm cache) / numba compile + run: "
        f"{h['rubjax_figure3_warm_wall_s'] / h['numba_compile_plus_run_s']:.2f}x",
    ]
    lines += ["", "Other ratios: " + "; ".join(other) + "."]

    lines += ["", "### Compile vs run, and scaling (torsional, rubjax.sweep)", ""]
    rows = [
        [
            row["points"],
            row["n_rev"],
            f"{row['steps']:,}",
            "" if row["compile_s"] is None else f"{row['compile_s']:.2f}",
            f"{row['run_s']:.2f}",
            f"{row['ms_per_point_rev']:.3f}",
            f"{row['ns_per_point_step']:.0f}",
        ]
        for row in sorted(
            parts["rubjax_sweep"]["result"]["scaling"],
            key=lambda x: (x["n_rev"], x["points"]),
        )
    ]
    lines.append(
        common.table(
            [
                "speeds",
                "n_rev",
                "point-steps",
                "compile s",
                "run s",
                "ms / point-rev",
                "ns / point-step",
            ],
            rows,
        )
    )
    lines.append("")
    lines.append(
        "Linear scaling shows as a constant ns / point-step down the table (ms / "
        "point-rev also depends on the mix of speeds: low speeds need more steps per "
        "revolution). The full-grid row's run time is the second call above "
        "(compile already done)."
    )

    mp = parts["map"]
    mr = mp["result"]
    pts = mr["shape"][0] * mr["shape"][1]
    full_est = mr["compile_s"] + mr["run_s"] * 500 / mr["n_rev"]
    lines += [
        "",
        "### 2-D map: speeds x RTS (torsional)",
        "",
        f"{mr['shape'][0]} speeds (s = {mr['s_range'][0]:.3f}.."
        f"{mr['s_range'][1]:.3f}) x {mr['shape'][1]} RTS values "
        f"({mr['rts_range'][0]}..{mr['rts_range'][1]}) = {pts:,} points, "
        f"**run at a reduced {mr['n_rev']} revolutions** (last {mr['n_keep']} "
        f"kept), not the 500 of the paper's protocol. Command: `{mp['command']}` "
        "(progress printed while it runs).",
        "",
        f"Wall {mr['wall_s']:.1f} s (compile {mr['compile_s']:.1f} s, run "
        f"{mr['run_s']:.1f} s); {pts / mr['wall_s']:.0f} points/s at {mr['n_rev']} "
        f"revolutions; {1e9 * mr['run_s'] / mr['steps']:.0f} ns per point-step; "
        f"peak RSS {mp['peak_rss_mib']:.0f} MiB (samples array "
        f"{mr['samples_mib']:.1f} MiB); {mr['n_failed']} failed points. Full protocol "
        "(500 revolutions, 125 kept) estimated from the measured cost per revolution: "
        f"{full_est:.0f} s ({full_est / 60:.1f} min); its samples array would be "
        f"{mr['samples_mib'] * 125 / mr['n_keep']:.0f} MiB.",
    ]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------
# driver


def run(cfg: dict, command: str) -> dict:
    """All contenders, one process each, in sequence; returns the result dict."""
    t_start = time.perf_counter()
    spec = workload(cfg)
    spec.update(
        {
            k: cfg[k]
            for k in (
                "ivp_subset",
                "ivp_check_reference",
                "diffrax_subset_step",
                "diffrax_full_limit_s",
                "scaling_steps",
                "scaling_n_rev",
            )
        }
    )
    n = len(spec["s"])
    print(
        f"bench_sweep: {n} speeds x 2 models x {spec['n_rev']} revolutions"
        f"{' (QUICK)' if cfg['quick'] else ''}",
        file=sys.stderr,
        flush=True,
    )
    parts = {}
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmpdir:
        tmp = Path(tmpdir)
        parts["reference"] = _run_worker("reference", spec, tmp)
        ref = parts["reference"]["result"]
        periodic = [
            i
            for i in spec["acc_idx"]
            if all(ref[f"{m}/{i}"]["period"] is not None for m in MODELS)
        ]
        spec["gate_periodic"] = bool(periodic)
        spec["gate"] = periodic
        spec["ladder_gate"] = periodic or list(spec["acc_idx"])
        spec["reference"] = {k: dict(samples=v["samples"]) for k, v in ref.items()}
        parts["cli"] = _rubjax_cli(spec, cfg, tmp)
        parts["rubjax_sweep"] = _run_worker("rubjax_sweep", spec, tmp)
        parts["numba"] = _run_worker("numba", spec, tmp, env={"NUMBA_NUM_THREADS": "1"})
        parts["diffrax"] = _run_worker("diffrax", spec, tmp)
        parts["ivp"] = _run_worker("ivp", spec, tmp)
        n_rev_map, _ = choose_map_n_rev(cfg, spec, parts["rubjax_sweep"]["result"])
        map_spec = dict(
            map_shape=cfg["map_shape"],
            map_n_rev=n_rev_map,
            map_n_keep=max(1, n_rev_map // 2),
        )
        parts["map"] = _run_worker("map", map_spec, tmp)
    del spec["reference"]
    result = dict(
        date=common.now(),
        command=command,
        machine=common.machine(),
        versions=common.versions(),
        config=cfg,
        spec=spec,
        parts=parts,
        seconds=time.perf_counter() - t_start,
    )
    result["analysis"] = analyse(cfg, spec, parts)
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help="tiny sizes (41 speeds, 20 revolutions): checks the scripts",
    )
    ap.add_argument("--worker", choices=sorted(WORKERS), help=argparse.SUPPRESS)
    ap.add_argument("--spec", help=argparse.SUPPRESS)
    ap.add_argument("--result", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        spec = json.loads(Path(args.spec).read_text())
        out = WORKERS[args.worker](spec)
        Path(args.result).write_text(json.dumps(out, default=common._json_default))
        return 0
    cfg = QUICK if args.quick else FULL
    command = "python -m benchmarks.bench_sweep" + (" --quick" if args.quick else "")
    result = run(cfg, command)
    md = markdown(result)
    name = "quick/sweep" if args.quick else "sweep"
    common.write_results(name, result, md)
    print(md)
    if args.quick:
        est = estimate_full(result)
        result["full_run_estimate"] = est
        common.write_results(name, result, md)
        print(f"estimated full run: {est['total_s'] / 60:.0f} min ({est['note']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
