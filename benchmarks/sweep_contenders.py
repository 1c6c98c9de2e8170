"""The Figure 3 sweep benchmark's contenders: one worker function each.

Every worker runs in its own fresh process (`python -m benchmarks.bench_sweep
--worker NAME --spec SPEC.json --result OUT.json`, started by the driver in
`bench_sweep`), takes the JSON spec of `sweep_workload.workload` (plus the
reference samples and the accuracy gate the driver adds) and returns a
JSON-able dict. `rubjax_cli` times the `rubjax figure3` command itself.

Workers: `reference`, `rubjax_sweep`, `numba` (fixed RK4, one thread),
`numba_dp5` (adaptive Dormand-Prince 5(4), one thread), `numba_dp5_prange`
(the same over all cores), `diffrax`, `ivp` (solve_ivp), `map`.
"""

from __future__ import annotations

import functools
import os
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks import _common as common
from benchmarks.sweep_workload import (
    ACCURACY_BAR,
    MODELS,
    RTOL_LADDER,
    map_grid,
    rubjax_method,
    total_steps,
)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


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

    def record(self) -> dict:
        """The last timed block as a dict (wall, compile, run seconds)."""
        return dict(wall_s=self.wall, compile_s=self.compile, run_s=self.run)


def set_host_devices():
    """One XLA host device per core, as the `rubjax` CLI sets them."""
    # The in-process measurements time the same program as the CLI.
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        n = os.cpu_count() or 1
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}"


def ladder(run_acc, reference: dict, gate: list[int]):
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
        _log(f"  rtol {rtol:.0e}: worst error {worst:.2e}")
        if worst <= ACCURACY_BAR:
            return rtol, tried, samples, True
    return rtol, tried, samples, False


def _at_acc(samples, spec: dict) -> dict:
    """{str(i): samples[i]} at the accuracy points of a (n, n_keep, n_state) array."""
    return {str(i): np.asarray(samples[i]).tolist() for i in spec["acc_idx"]}


# ---------------------------------------------------------------------------
# the reference


def _reference_checked(spec: dict) -> set[int]:
    """Torsional points whose reference is cross-checked by SciPy at 1e-12.

    The check is slow (~1 min per point at 500 revolutions): three points.
    """
    if not spec.get("ivp_check_reference"):
        return set()
    acc = spec["acc_idx"]
    return {acc[0], acc[len(acc) // 2], acc[-1]}


def _reference_point(rj, model: str, s: float, spec: dict) -> dict:
    t0 = time.perf_counter()
    # steps_per_rev only sets the first trial step of the adaptive solver; a
    # constant keeps one compiled program for all speeds.
    sol = rj.simulate(
        rj.Params(),
        s,
        model=model,
        n_rev=spec["n_rev"],
        n_keep=spec["n_keep"],
        method=rj.Reference(rtol=1e-11, atol=1e-11),
        steps_per_rev=64,
    )
    ref = np.asarray(sol.state)
    return dict(
        samples=ref.tolist(),
        status=int(sol.status),
        period=common.period_of(ref),
        seconds=time.perf_counter() - t0,
    )


def _ivp_cross_check(entry: dict, model: str, s: float, spec: dict) -> None:
    from benchmarks import baselines

    t0 = time.perf_counter()
    ivp = baselines.poincare_solve_ivp(
        s, model, n_rev=spec["n_rev"], n_keep=spec["n_keep"], rtol=1e-12
    )
    entry["ivp_1e-12_error"] = common.sample_error(ivp, entry["samples"])
    entry["ivp_1e-12_seconds"] = time.perf_counter() - t0


def worker_reference(spec: dict) -> dict:
    """Converged reference at the accuracy points (and a SciPy cross-check)."""
    set_host_devices()
    import rubjax as rj

    checked = _reference_checked(spec)
    out = {}
    for model in MODELS:
        for i, s in zip(spec["acc_idx"], spec["acc_s"], strict=True):
            entry = _reference_point(rj, model, s, spec)
            if model == "torsional" and i in checked:
                _ivp_cross_check(entry, model, s, spec)
            out[f"{model}/{i}"] = entry
            _log(
                f"reference {model} s={s:.4f}: period {entry['period']}, "
                f"{entry['seconds']:.1f} s"
            )
    return out


# ---------------------------------------------------------------------------
# rubjax


def _scaling_row(points, n_rev, steps, run_s, compile_s) -> dict:
    return dict(
        points=points,
        n_rev=n_rev,
        steps=steps,
        run_s=run_s,
        compile_s=compile_s,
        ns_per_point_step=1e9 * run_s / steps,
        ms_per_point_rev=1e3 * run_s / (points * n_rev),
    )


def _sweep_scaling(rj, timer, spec: dict, base: dict) -> list[dict]:
    """Torsional: grid subsets at the full n_rev, then n_rev on the full grid."""
    params, method = rj.Params(), rubjax_method(spec)
    s = np.asarray(spec["s"])
    n_rev, n_keep = spec["n_rev"], spec["n_keep"]
    rows = [_scaling_row(len(s), n_rev, total_steps(spec), base["run_s"], None)]
    for step in spec["scaling_steps"]:
        idx = np.arange(0, len(s), step)
        with timer as t:
            rj.sweep(
                params,
                {"s": s[idx]},
                model="torsional",
                n_rev=n_rev,
                n_keep=n_keep,
                method=method,
            )
        steps = total_steps(spec, idx)
        rows.append(_scaling_row(len(idx), n_rev, steps, t.run, t.compile))
    for nr in spec["scaling_n_rev"]:
        with timer as t:
            rj.sweep(
                params,
                {"s": s},
                model="torsional",
                n_rev=nr,
                n_keep=min(n_keep, nr),
                method=method,
            )
        steps = int(np.sum(spec["steps"])) * nr
        rows.append(_scaling_row(len(s), nr, steps, t.run, t.compile))
    return rows


def _rk4_step(model, c, t, h, y):
    k1 = model(t, y, c)
    k2 = model(t + h / 2, y + (h / 2) * k1, c)
    k3 = model(t + h / 2, y + (h / 2) * k2, c)
    k4 = model(t + h, y + h * k3, c)
    return y + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)


def try_flops(rj, lanes: int = 64) -> dict:
    """XLA's count of floating-point operations per lane: one field
    evaluation, one RK4 step, and one try of each 5(4) pair (its stages and
    error estimate; the controller's norm adds about 4 per state component).

    Counted on rubjax's own vector field (its polynomial sin/cos included),
    and used for every contender: all evaluate the same equations, so this is
    the work a try needs, whatever code does it.
    """
    import jax
    import jax.numpy as jnp

    from rubjax._stepper.pair import EmbeddedPair, PairState

    def flops(fn, *args):
        cost = jax.jit(fn).lower(*args).compile().cost_analysis()
        cost = cost[0] if isinstance(cost, list) else cost
        return float(cost.get("flops", 0.0)) / lanes

    def field(mdl, c, t, h, y, k0):
        return mdl(t, y, c)

    def tsit5(mdl, c, t, h, y, k0):
        step = EmbeddedPair("tsit5").step(mdl, c, t, h, y, PairState(k0))
        return step.y1, step.err

    def dopri5(mdl, c, t, h, y, k0):
        step = EmbeddedPair("dopri5").step(mdl, c, t, h, y, PairState(k0))
        return step.y1, step.err

    def rk4(mdl, c, t, h, y, k0):
        return _rk4_step(mdl, c, t, h, y)

    out = {}
    for model in MODELS:
        mdl = rj.make_model(model)
        c = mdl.coefficients(rj.Params(), jnp.full(lanes, 1.4))
        t, h = jnp.zeros(lanes), jnp.full(lanes, 1e-4)
        y = jnp.full((mdl.n_state, lanes), 1e-6)
        # Everything an argument, so that nothing folds at compile time.
        args = (c, t, h, y, mdl(t, y, c))
        out[model] = {
            name: flops(functools.partial(fn, mdl), *args)
            for name, fn in (
                ("field", field), ("rk4_step", rk4), ("tsit5_try", tsit5),
                ("dopri5_try", dopri5),
            )
        }  # fmt: skip
    return out


def worker_rubjax_sweep(spec: dict) -> dict:
    """`rubjax.sweep` twice per model (compile+run, run), then the scaling study."""
    set_host_devices()
    import jax

    import rubjax as rj

    timer = CompileTimer()
    params, method = rj.Params(), rubjax_method(spec)
    s = np.asarray(spec["s"])
    kw = dict(n_rev=spec["n_rev"], n_keep=spec["n_keep"], method=method)
    out = dict(
        devices=[str(d) for d in jax.devices()],
        method=spec.get("rubjax_method", "fixed"),
        method_repr=repr(method),
        models={},
    )
    for model in MODELS:
        calls = []
        for _ in range(2):
            with timer, common.TryCounts() as counts:
                r = rj.sweep(params, {"s": s}, model=model, **kw)
            calls.append(timer.record())
        out["models"][model] = dict(
            first=calls[0],
            second=calls[1],
            tries=counts.tries,
            n_failed=int(np.sum(np.asarray(r.status) != 0)),
            samples=_at_acc(np.asarray(r.samples), spec),
        )
    out["flops"] = try_flops(rj)
    base = out["models"]["torsional"]["second"]
    out["scaling"] = _sweep_scaling(rj, timer, spec, base)
    return out


def worker_map(spec: dict) -> dict:
    """A 2-D map, speeds x RTS, torsional model, through `rubjax.sweep`."""
    set_host_devices()
    import rubjax as rj

    timer = CompileTimer()
    s, rts = map_grid(spec["map_shape"])
    n_rev, n_keep = spec["map_n_rev"], spec["map_n_keep"]
    with timer as t:
        r = rj.sweep(
            rj.Params(),
            {"s": s, "rts": rts},
            model="torsional",
            n_rev=n_rev,
            n_keep=n_keep,
            method=rubjax_method(spec),
        )
    return dict(
        shape=[len(s), len(rts)],
        s_range=[float(s[0]), float(s[-1])],
        rts_range=[float(rts[0]), float(rts[-1])],
        n_rev=n_rev,
        n_keep=n_keep,
        method=spec.get("rubjax_method", "fixed"),
        wall_s=t.wall,
        compile_s=t.compile,
        run_s=t.run,
        steps=int(np.sum(r.n_steps)) * n_rev,
        n_failed=int(np.sum(np.asarray(r.status) != 0)),
        samples_mib=np.asarray(r.samples).nbytes / 2**20,
    )


def rubjax_cli(spec: dict, cfg: dict, tmp: Path) -> dict:
    """The whole `rubjax figure3` process: wall, peak RSS, samples from its file.

    Run twice with a fresh persistent compilation cache: the first run
    compiles everything (the number the targets use); the second is a user's
    repeated run.
    """
    exe = Path(common.PYTHON).parent / "rubjax"
    cmd = [str(exe)] if exe.exists() else [common.PYTHON, "-m", "rubjax"]
    out_dir = tmp / "figure3"
    args = ["figure3", "--out", str(out_dir)]
    if cfg["quick"]:
        args.append("--reduced")
    if spec["n_rev"] != 500 or spec["n_keep"] != 125:
        args += ["--n-rev", str(spec["n_rev"]), "--n-keep", str(spec["n_keep"])]
    env = {"RUBJAX_CACHE_DIR": str(tmp / "xla_cache")}
    m = common.measure_process(cmd + args, label="rubjax figure3", env=env)
    if m["returncode"] != 0:
        raise RuntimeError(
            f"rubjax figure3 failed (exit {m['returncode']}):\n{m['stdout']}"
        )
    warm = common.measure_process(
        cmd + args, label="rubjax figure3 (warm cache)", env=env
    )
    samples, n_failed = _figure3_samples(out_dir / "figure3.npz", spec)
    return dict(
        command="rubjax " + " ".join(a if a != str(out_dir) else "DIR" for a in args),
        wall_s=m["wall_s"],
        warm_wall_s=warm["wall_s"],
        peak_rss_mib=m["peak_rss_mib"],
        stdout=m["stdout"].strip(),
        samples=samples,
        n_failed=n_failed,
    )


def _figure3_samples(path: Path, spec: dict) -> tuple[dict, dict]:
    """(x, y) samples at the accuracy points, and failed points, per model."""
    with np.load(path) as f:
        if not np.allclose(f["s"], spec["s"], rtol=1e-12, atol=0):
            raise RuntimeError(
                "rubjax figure3 ran a different speed grid than the benchmark"
            )
        samples, n_failed = {}, {}
        for model in MODELS:
            xy = np.stack([f[f"x_{model}"], f[f"y_{model}"]], axis=-1)
            samples[model] = _at_acc(xy, spec)
            n_failed[model] = int(np.sum(f[f"status_{model}"] != 0))
    return samples, n_failed


# ---------------------------------------------------------------------------
# numba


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
            samples=_at_acc(y, spec),
        )
        _log(f"numba {model}: {run_s:.1f} s")
    return out


def _dp5_run(baselines, spec: dict, s, model: str, rtol: float, parallel: bool):
    return baselines.poincare_numba_dp5_grid(
        s,
        model,
        n_rev=spec["n_rev"],
        n_keep=spec["n_keep"],
        rtol=rtol,
        parallel=parallel,
    )


def _dp5_model_stats(spec: dict, info: dict, run_s: float) -> dict:
    """Step counts of one model over the grid, and its costliest point."""
    acc = np.asarray(info["accepted"])
    rej = np.asarray(info["rejected"])
    tries = acc + rej
    j = int(np.argmax(tries))
    return dict(
        run_s=run_s,
        accepted=int(acc.sum()),
        rejected=int(rej.sum()),
        ns_per_try=1e9 * run_s / max(1, int(tries.sum())),
        n_failed=int(np.sum(np.asarray(info["status"]) != 0)),
        costliest=dict(
            index=j,
            s=float(spec["s"][j]),
            accepted=int(acc[j]),
            rejected=int(rej[j]),
        ),
    )


def _dp5_worker(spec: dict, parallel: bool) -> dict:
    """DP5 ladder at the accuracy points, then the whole grid at the chosen rtol.

    The prange variant takes the serial variant's rtol when the driver passes
    it (`spec["numba_dp5_rtol"]`: the same kernel gives the same samples).
    """
    import numba

    from benchmarks import baselines

    t0 = time.perf_counter()
    # The first call compiles the kernel (one signature serves both models).
    _dp5_run(
        baselines, dict(spec, n_rev=1, n_keep=1), [1.0], "torsional", 1e-6, parallel
    )
    compile_s = time.perf_counter() - t0
    acc_s = spec["acc_s"]

    def run_acc(rtol):
        out = {}
        for model in MODELS:
            y, _ = _dp5_run(baselines, spec, acc_s, model, rtol, parallel)
            out.update(
                {f"{model}/{i}": y[j].tolist() for j, i in enumerate(spec["acc_idx"])}
            )
        return out

    out = dict(
        compile_s=compile_s,
        parallel=parallel,
        threads=numba.get_num_threads() if parallel else 1,
        atol="rtol x baselines.STATE_SCALES",
        state_scales=baselines.STATE_SCALES.tolist(),
        controller=dict(
            kind="I (elementary), exponent 1/5, no growth after a rejection",
            safety=baselines.DP5_SAFETY,
            factor_min=baselines.DP5_FACTOR_MIN,
            factor_max=baselines.DP5_FACTOR_MAX,
            norm="RMS over the state, scale atol + rtol max(|u|, |u_new|)",
        ),
        models={},
    )
    if parallel and spec.get("numba_dp5_rtol"):
        out.update(rtol=float(spec["numba_dp5_rtol"]), ladder=None, passed=None)
    else:
        _log(f"numba DP5 {'prange ' if parallel else ''}tolerance ladder:")
        rtol, tried, _, passed = ladder(run_acc, spec["reference"], spec["ladder_gate"])
        out.update(rtol=rtol, ladder=tried, passed=passed)
    for model in MODELS:
        t0 = time.perf_counter()
        y, info = _dp5_run(baselines, spec, spec["s"], model, out["rtol"], parallel)
        run_s = time.perf_counter() - t0
        out["models"][model] = dict(
            **_dp5_model_stats(spec, info, run_s), samples=_at_acc(y, spec)
        )
        _log(f"numba DP5 {'prange' if parallel else '1 thread'} {model}: {run_s:.1f} s")
    if parallel:
        out["threading_layer"] = numba.threading_layer()
    return out


def worker_numba_dp5(spec: dict) -> dict:
    """Numba adaptive DP5 over the grid, one thread."""
    return _dp5_worker(spec, parallel=False)


def worker_numba_dp5_prange(spec: dict) -> dict:
    """Numba adaptive DP5 over the grid, `prange` over the speeds (all cores)."""
    return _dp5_worker(spec, parallel=True)


# ---------------------------------------------------------------------------
# solve_ivp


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
        seconds[model][int(i)] = time.perf_counter() - t0
        return y

    def run_acc(rtol):
        return {
            f"{m}/{i}": run(m, i, rtol).tolist()
            for m in MODELS
            for i in spec["acc_idx"]
        }

    _log("solve_ivp tolerance ladder:")
    rtol, tried, samples, passed = ladder(
        run_acc, spec["reference"], spec["ladder_gate"]
    )
    subset = np.unique(
        np.round(np.linspace(0, len(s) - 1, spec["ivp_subset"])).astype(int)
    )
    for model in MODELS:
        for i in (int(i) for i in subset if int(i) not in seconds[model]):
            run(model, i, rtol)
            _log(f"solve_ivp {model} s={s[i]:.3f}: {seconds[model][i]:.1f} s")
    return dict(
        rtol=rtol,
        passed=passed,
        ladder=tried,
        samples=samples,
        seconds={m: {str(k): v for k, v in d.items()} for m, d in seconds.items()},
    )


# ---------------------------------------------------------------------------
# diffrax


def _diffrax_solver(model, n_rev: int, n_keep: int):
    """jit(vmap(solve)) over speeds: Tsit5 + PID, samples at t = mT."""
    import diffrax
    import jax
    import jax.numpy as jnp

    import rubjax as rj
    from benchmarks.baselines import STATE_SCALES

    params = rj.Params()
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
        ok = sol.result == diffrax.RESULTS.successful
        return sol.ys, ok, sol.stats["num_steps"]

    return jax.jit(jax.vmap(solve, in_axes=(0, None)))


def _diffrax_grid_run(run, model, name, idx, rtol) -> dict:
    _, ok, steps, t = run(model, idx, rtol)
    _log(
        f"diffrax {name} {model} ({len(idx)} speeds): {t['wall_s']:.1f} s "
        f"(compile {t['compile_s']:.1f} s)"
    )
    return dict(
        points=len(idx),
        **t,
        n_failed=int(np.sum(~ok)),
        max_steps=int(steps.max()),
        mean_steps=float(steps.mean()),
    )


def worker_diffrax(spec: dict) -> dict:
    """diffrax Tsit5 + PID, vmapped over the grid: ladder, subset, maybe full grid."""
    import jax.numpy as jnp

    import rubjax as rj

    timer = CompileTimer()
    s_all = np.asarray(spec["s"])
    fns = {
        m: _diffrax_solver(
            rj.Lateral() if m == "lateral" else rj.Torsional(),
            spec["n_rev"],
            spec["n_keep"],
        )
        for m in MODELS
    }

    def run(model, idx, rtol):
        with timer:
            ys, ok, steps = fns[model](jnp.asarray(s_all[idx]), jnp.asarray(rtol))
            ys = np.asarray(ys)
        return ys, np.asarray(ok), np.asarray(steps), timer.record()

    def run_acc(rtol):
        out = {}
        for model in MODELS:
            ys, ok, _, _ = run(model, spec["acc_idx"], rtol)
            if not ok.all():
                raise RuntimeError(f"diffrax failed at an accuracy point (rtol {rtol})")
            out.update(
                {f"{model}/{i}": ys[j].tolist() for j, i in enumerate(spec["acc_idx"])}
            )
        return out

    _log("diffrax tolerance ladder:")
    rtol, tried, samples, passed = ladder(
        run_acc, spec["reference"], spec["ladder_gate"]
    )
    out = dict(rtol=rtol, passed=passed, ladder=tried, samples=samples, runs={})
    sub = np.arange(0, len(s_all), spec["diffrax_subset_step"])
    for model in MODELS:
        out["runs"][f"subset/{model}"] = _diffrax_grid_run(
            run, model, "subset", sub, rtol
        )
    out["predicted_full_s"] = sum(
        out["runs"][f"subset/{m}"]["run_s"] * len(s_all) / len(sub)
        + out["runs"][f"subset/{m}"]["compile_s"]
        for m in MODELS
    )
    if out["predicted_full_s"] <= spec["diffrax_full_limit_s"]:
        full = np.arange(len(s_all))
        for model in MODELS:
            out["runs"][f"full/{model}"] = _diffrax_grid_run(
                run, model, "full", full, rtol
            )
    return out


WORKERS = dict(
    reference=worker_reference,
    rubjax_sweep=worker_rubjax_sweep,
    numba=worker_numba,
    numba_dp5=worker_numba_dp5,
    numba_dp5_prange=worker_numba_dp5_prange,
    ivp=worker_ivp,
    diffrax=worker_diffrax,
    map=worker_map,
)
