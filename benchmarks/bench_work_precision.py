"""Benchmark: work against precision on the Figure 3 grid, rubjax and its peers.

The fair comparison between integrators is at equal accuracy. For each
contender and setting: the run time of the grid (both models, compile
excluded: the second call for JAX, the kernel's second use for numba) against
its error, the largest `_common.sample_error` (x, y over the reference's
amplitude) at the six gate speeds of `bench_sweep` (51, 77, 92, 144, 292,
395 Hz, periodic in the reference), against the converged reference that
`bench_sweep` stored in `benchmarks/results/sweep.json` (rubjax
`Reference(Dopri8, rtol=atol=1e-11)`, the same protocol: 500 revolutions
from rest, the last 125 kept).

Grid: every `--hz-step`-th Hz of Figure 3's 4..410 Hz (default 10: 41
speeds) and the six gate speeds, both models. Contenders, each family in its
own process one after another:

* rubjax: `AdaptiveStep` (the default, rtol 5e-7; also 5e-6 and 5e-8),
  `AdaptiveStep(events=True)` (tries that end at the contact crossing) at the
  same rtols and with `settle=1e-8` (rtol 5e-7 and 5e-6), `FixedStep()`
  (RK4, 48 steps per contact period; also 96) and `FixedStep(settle=1e-9)`;
  2 XLA host devices; time also as CPU seconds (all threads);
* numba fixed RK4 (`baselines.poincare_numba_rk4_grid`, one thread, rubjax's
  step counts at 48 and 96 steps per contact period);
* numba Dormand-Prince 5(4) (`baselines.poincare_numba_dp5_grid`), one thread
  and `prange` over both cores, rtol 1e-5 .. 1e-8;
* diffrax Tsit5 + PID under `jax.vmap` over the grid, rtol 1e-5 .. 1e-8;
* SciPy `solve_ivp` DOP853 per speed, rtol 1e-6 .. 1e-8: run at the gate
  speeds only (its error there is measured); its grid time is EXTRAPOLATED
  as the mean time per gate speed times the grid's speeds (marked).

The machine may be shared: the load is recorded before and after each family.

Run: python -m benchmarks.bench_work_precision [--hz-step N] [--only a,b]
Writes benchmarks/results/work_precision.{json,md,png}.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time

import numpy as np

from . import _common as common

MODELS = ("lateral", "torsional")
N_REV, N_KEEP = 500, 125
GATE_HZ = (51, 77, 92, 144, 292, 395)
FAMILIES = ("rubjax", "numba", "numba_dp5", "diffrax", "solve_ivp")

RUBJAX = {
    "adaptive rtol 5e-6": "rj.AdaptiveStep(rtol=5e-6)",
    "adaptive (default)": "rj.AdaptiveStep()",
    "adaptive rtol 5e-8": "rj.AdaptiveStep(rtol=5e-8)",
    "events rtol 5e-6": "rj.AdaptiveStep(events=True, rtol=5e-6)",
    "events": "rj.AdaptiveStep(events=True)",
    "events rtol 5e-8": "rj.AdaptiveStep(events=True, rtol=5e-8)",
    "events + settle 1e-8": "rj.AdaptiveStep(events=True, settle=1e-8)",
    "events rtol 5e-6 + settle 1e-8": (
        "rj.AdaptiveStep(events=True, rtol=5e-6, settle=1e-8)"
    ),
    "fixed RK4 48": "rj.FixedStep()",
    "fixed RK4 96": "rj.FixedStep(steps_per_period=96)",
    "fixed RK4 48 + settle 1e-9": "rj.FixedStep(settle=1e-9)",
}
DP5_RTOLS = (1e-5, 1e-6, 1e-7, 1e-8)
DIFFRAX_RTOLS = (1e-5, 1e-6, 1e-7, 1e-8)
IVP_RTOLS = (1e-6, 1e-7, 1e-8)
RK4_PER_PERIOD = (48, 96)


def grid(hz_step: int) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """(hz, s, indices of the gate speeds)."""
    import rubjax as rj

    hz = np.union1d(np.arange(4, 411, hz_step), GATE_HZ).astype(float)
    s = np.asarray(rj.Params().speed_ratio(hz))
    return hz, s, [int(np.flatnonzero(hz == g)[0]) for g in GATE_HZ]


def reference() -> dict:
    """{model: {gate Hz: samples (n_keep, n_state)}} from sweep.json."""
    d = json.loads((common.RESULTS / "sweep.json").read_text())
    hz = np.asarray(d["spec"]["hz"])
    out = {m: {} for m in MODELS}
    for key, v in d["parts"]["reference"]["result"].items():
        model, i = key.split("/")
        out[model][round(float(hz[int(i)]))] = np.asarray(v["samples"])
    return out


def _errors(samples: dict, ref: dict) -> dict:
    """{model: max error over the gate speeds}; samples {model: {hz: array}}."""
    return {
        m: max(common.sample_error(samples[m][h], ref[m][h]) for h in GATE_HZ)
        for m in MODELS
    }


# ---------------------------------------------------------------------------
# workers (one process each): {setting: {run_s, samples: {model: {hz: list}}}}


def _gate_samples(y, hz, gate) -> dict:
    return {int(hz[i]): np.asarray(y[i]).tolist() for i in gate}


def worker_rubjax(hz, s, gate) -> dict:
    import rubjax as rj

    p = rj.Params()
    out = {}
    for name, src in RUBJAX.items():
        method = eval(src)
        row = dict(method=src, run_s=0.0, cpu_s=0.0, first_s=0.0, samples={})
        for model in MODELS:
            kw = dict(over={"s": s}, model=model, method=method, progress=False)
            t0 = time.perf_counter()
            rj.sweep(p, **kw)
            t1, c1 = time.perf_counter(), time.process_time()
            r = rj.sweep(p, **kw)
            t2 = time.perf_counter()
            row["first_s"] += t1 - t0
            row["run_s"] += t2 - t1
            row["cpu_s"] += time.process_time() - c1
            row["samples"][model] = _gate_samples(r.samples, hz, gate)
        out[name] = row
        print(f"rubjax {name}: {row['run_s']:.2f} s", file=sys.stderr, flush=True)
    return out


def worker_numba(hz, s, gate) -> dict:
    from benchmarks import baselines

    baselines.poincare_numba_rk4(1.0, "torsional", n_rev=1, n_keep=1, steps_per_rev=8)
    out = {}
    for k in RK4_PER_PERIOD:
        steps = common.fixed_steps_per_rev(s, steps_per_period=k)
        row = dict(run_s=0.0, cpu_s=0.0, samples={})
        for model in MODELS:
            t0, c0 = time.perf_counter(), time.process_time()
            y = baselines.poincare_numba_rk4_grid(
                s, model, n_rev=N_REV, n_keep=N_KEEP, n_steps=steps
            )
            row["run_s"] += time.perf_counter() - t0
            row["cpu_s"] += time.process_time() - c0
            row["samples"][model] = _gate_samples(y, hz, gate)
        out[f"RK4 {k}"] = row
        print(f"numba RK4 {k}: {row['run_s']:.2f} s", file=sys.stderr, flush=True)
    return out


def worker_numba_dp5(hz, s, gate) -> dict:
    from benchmarks import baselines

    out = {}
    for parallel in (False, True):
        # compile (first call of each variant)
        baselines.poincare_numba_dp5_grid(s[:2], "lateral", n_rev=2, n_keep=1,
                                          parallel=parallel)  # fmt: skip
        for rtol in DP5_RTOLS:
            row = dict(run_s=0.0, cpu_s=0.0, samples={})
            for model in MODELS:
                t0, c0 = time.perf_counter(), time.process_time()
                y, _ = baselines.poincare_numba_dp5_grid(
                    s, model, n_rev=N_REV, n_keep=N_KEEP, rtol=rtol, parallel=parallel
                )
                row["run_s"] += time.perf_counter() - t0
                row["cpu_s"] += time.process_time() - c0
                row["samples"][model] = _gate_samples(y, hz, gate)
            name = f"DP5{' prange' if parallel else ''} rtol {rtol:.0e}"
            out[name] = row
            print(f"numba {name}: {row['run_s']:.2f} s", file=sys.stderr, flush=True)
    return out


def worker_diffrax(hz, s, gate) -> dict:
    import jax.numpy as jnp

    import rubjax as rj
    from benchmarks.sweep_contenders import _diffrax_solver

    fns = {
        m: _diffrax_solver(rj.Lateral() if m == "lateral" else rj.Torsional(),
                           N_REV, N_KEEP)
        for m in MODELS
    }  # fmt: skip
    out = {}
    for rtol in DIFFRAX_RTOLS:
        row = dict(run_s=0.0, cpu_s=0.0, first_s=0.0, samples={})
        for model in MODELS:
            t0 = time.perf_counter()
            fns[model](jnp.asarray(s), jnp.asarray(rtol))[0].block_until_ready()
            t1, c1 = time.perf_counter(), time.process_time()
            ys = fns[model](jnp.asarray(s), jnp.asarray(rtol))[0].block_until_ready()
            row["first_s"] += t1 - t0
            row["run_s"] += time.perf_counter() - t1
            row["cpu_s"] += time.process_time() - c1
            row["samples"][model] = _gate_samples(np.asarray(ys), hz, gate)
        out[f"Tsit5 vmap rtol {rtol:.0e}"] = row
        print(f"diffrax rtol {rtol:.0e}: {row['run_s']:.2f} s", file=sys.stderr,
              flush=True)  # fmt: skip
    return out


def worker_solve_ivp(hz, s, gate) -> dict:
    from benchmarks import baselines

    out = {}
    for rtol in IVP_RTOLS:
        row = dict(run_s=0.0, samples={}, extrapolated=True)
        gate_s = 0.0
        for model in MODELS:
            row["samples"][model] = {}
            for i in gate:
                t0 = time.perf_counter()
                y = baselines.poincare_solve_ivp(
                    float(s[i]), model, n_rev=N_REV, n_keep=N_KEEP, rtol=rtol
                )
                gate_s += time.perf_counter() - t0
                row["samples"][model][int(hz[i])] = np.asarray(y).tolist()
        row["gate_s"] = gate_s
        row["run_s"] = gate_s / len(gate) * len(s)
        out[f"DOP853 rtol {rtol:.0e}"] = row
        print(f"solve_ivp rtol {rtol:.0e}: gate speeds {gate_s:.1f} s",
              file=sys.stderr, flush=True)  # fmt: skip
    return out


def _worker(family: str, hz_step: int) -> None:
    if family in ("rubjax", "diffrax"):
        from benchmarks.sweep_contenders import set_host_devices

        set_host_devices()
    hz, s, gate = grid(hz_step)
    res = globals()[f"worker_{family}"](hz, s, gate)
    print(json.dumps(res))


# ---------------------------------------------------------------------------
# the driver


def _run_family(family: str, hz_step: int) -> dict:
    env = dict(os.environ, RUBJAX_CACHE_DIR="")
    load0 = list(os.getloadavg())
    t0 = time.perf_counter()
    p = subprocess.run(
        [common.PYTHON, "-m", "benchmarks.bench_work_precision", "--worker", family,
         "--hz-step", str(hz_step)],
        cwd=common.REPO, env=env, capture_output=True, text=True, timeout=3600,
    )  # fmt: skip
    sys.stderr.write(p.stderr[-3000:])
    if p.returncode != 0:
        raise RuntimeError(f"{family} failed ({p.returncode})")
    rows = json.loads(p.stdout.strip().splitlines()[-1])
    return dict(
        rows=rows,
        wall_s=time.perf_counter() - t0,
        load_before=load0,
        load_after=list(os.getloadavg()),
    )


def analyse(families: dict, ref: dict) -> list[dict]:
    out = []
    for fam, f in families.items():
        for name, row in f["rows"].items():
            samples = {
                m: {int(h): np.asarray(v) for h, v in row["samples"][m].items()}
                for m in MODELS
            }
            err = _errors(samples, ref)
            out.append(
                dict(
                    family=fam,
                    setting=name,
                    run_s=row["run_s"],
                    cpu_s=row.get("cpu_s"),
                    first_s=row.get("first_s"),
                    extrapolated=bool(row.get("extrapolated", False)),
                    error=max(err.values()),
                    error_by_model=err,
                )
            )
    return out


def plot(rows: list[dict], path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5.5))
    markers = dict(rubjax="o", numba="s", numba_dp5="^", diffrax="D", solve_ivp="v")
    for fam in dict.fromkeys(r["family"] for r in rows):
        sub = [r for r in rows if r["family"] == fam]
        groups: dict[str, list] = {}
        for r in sub:
            # one line per method, through its tolerances
            key = re.sub(r" rtol \S+", "", r["setting"]).replace(" (default)", "")
            groups.setdefault(key, []).append(r)
        for key, g in groups.items():
            g = sorted(g, key=lambda r: r["error"])
            label = f"{fam}: {key}" + (
                " (time extrapolated)" if g[0]["extrapolated"] else ""
            )
            ax.plot([r["error"] for r in g], [r["run_s"] for r in g],
                    marker=markers.get(fam, "o"), linestyle="-" if len(g) > 1 else "",
                    label=label)  # fmt: skip
    ax.axvline(1e-3, color="grey", linestyle=":", linewidth=1)
    ax.text(1e-3, ax.get_ylim()[0], " 1e-3 gate", color="grey", va="bottom")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(
        "max error at the gate speeds vs the converged reference (of amplitude)"
    )
    ax.set_ylabel("run time, both models, compile excluded (s)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6.5, loc="best", ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def markdown(r: dict) -> str:
    m = r["machine"]
    lines = [
        "# Work against precision on the Figure 3 grid",
        "",
        f"{r['date']}; {m['cpu']}, {m['cpus']} CPUs. Grid: {r['n_speeds']} speeds "
        f"(every {r['hz_step']}th Hz of 4..410 and the gate speeds "
        f"{', '.join(map(str, GATE_HZ))} Hz), both models, {N_REV} revolutions "
        f"from rest, {N_KEEP} kept. Error: the largest `_common.sample_error` at "
        "the gate speeds, both models, against the converged reference of "
        "`benchmarks/results/sweep.json` (rubjax `Reference(Dopri8, "
        "rtol=atol=1e-11)`). Time: the grid's run, both models, compile "
        "excluded; solve_ivp's EXTRAPOLATED from the gate speeds.",
        "",
        "![work-precision](work_precision.png)",
        "",
        "| family | setting | run s | CPU s | error (max) | lateral | torsional "
        "| load before / after |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in sorted(r["rows"], key=lambda x: (x["family"], x["run_s"])):
        f = r["families"][row["family"]]
        t = f"{row['run_s']:.2f}" + (" (extrap.)" if row["extrapolated"] else "")
        e = row["error_by_model"]
        cpu = "-" if row.get("cpu_s") is None else f"{row['cpu_s']:.2f}"
        lines.append(
            f"| {row['family']} | {row['setting']} | {t} | {cpu} | "
            f"{row['error']:.1e} | "
            f"{e['lateral']:.1e} | {e['torsional']:.1e} | "
            f"{f['load_before'][0]:.1f} / {f['load_after'][0]:.1f} |"
        )
    lines += ["", f"Command: `{r['command']}` ({r['seconds']:.0f} s in all)", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hz-step", type=int, default=10, help="every N-th Hz")
    ap.add_argument("--only", help="comma-separated families: " + ", ".join(FAMILIES))
    ap.add_argument(
        "--merge",
        action="store_true",
        help="keep the other families' rows of the existing work_precision.json",
    )
    ap.add_argument("--worker", choices=FAMILIES, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        _worker(args.worker, args.hz_step)
        return 0
    t0 = time.perf_counter()
    fams = FAMILIES if not args.only else tuple(args.only.split(","))
    families = {f: _run_family(f, args.hz_step) for f in fams}
    ref = reference()
    rows = analyse(families, ref)
    fam_info = {
        k: {n: v for n, v in f.items() if n != "rows"} for k, f in families.items()
    }
    if args.merge:
        old = json.loads((common.RESULTS / "work_precision.json").read_text())
        if old["hz_step"] != args.hz_step:
            ap.error(f"--merge: the stored run has --hz-step {old['hz_step']}")
        rows = [r for r in old["rows"] if r["family"] not in families] + rows
        fam_info = {**old["families"], **fam_info}
    s = grid(args.hz_step)[1]
    command = f"python -m benchmarks.bench_work_precision --hz-step {args.hz_step}"
    if args.only:
        command += f" --only {args.only}"
    if args.merge:
        command += " --merge (onto the stored run of the other families)"
    result = dict(
        **common.header(command),
        hz_step=args.hz_step,
        n_speeds=len(s),
        families=fam_info,
        rows=rows,
        seconds=time.perf_counter() - t0,
    )  # fmt: skip
    md = markdown(result)
    common.write_results("work_precision", result, md)
    plot(rows, common.RESULTS / "work_precision.png",
         f"Figure 3 grid ({len(s)} speeds, both models); {result['machine']['cpu']}, "
         f"load {result['machine']['load_average_1_5_15min'][0]:.1f}")  # fmt: skip
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
