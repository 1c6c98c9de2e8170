"""Benchmark: the lane engine against an earlier checkout of rubjax, side by side.

The workloads are the Figure 3 sweep (both models, the 407 drive speeds
4..410 Hz in 1 Hz steps, 500 revolutions from rest, the last 125 kept),
once with the default method (`AdaptiveStep()`) and once with the fixed-step
engine (`FixedStep()`), and a Lyapunov sweep (the lateral model's largest
exponent over 41 speeds 2.3..2.7, fixed steps). Each workload runs in its own
fresh process for each checkout, the two checkouts alternating, `--repeat`
times, with a compilation cache of their own that the first call fills:
`first_s` is the first `rubjax.sweep` call of the process (tracing,
compilation or reading the cache, and the run), `run_s` a second identical
call (the run alone) and `run_cpu_s` its CPU time over all threads (less
sensitive than wall time to other work on the machine).

The same public calls run on both checkouts, so the results are compared too:
at the speeds where both are periodic (their Poincaré samples repeat with a
period <= 12 to 1e-6 of the amplitude) the largest difference relative to the
amplitude, and the number of speeds whose distinct-value count differs.

Run: python -m benchmarks.bench_engine --before /tmp/before [--repeat 2]
     (`git worktree add /tmp/before REV` makes the earlier checkout)
Writes benchmarks/results/engine.json and engine.md (NAME.* with --name NAME).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from . import _common as common

#: the worker, run with the checkout under test first on the module path
WORKER = r"""
import json, sys, time
import numpy as np
import rubjax as rj
kind = sys.argv[1]
p = rj.Params()
def fig3(method):
    s = np.asarray(p.speed_ratio(np.arange(4.0, 411.0, 1.0)))
    out = {}
    for model in ("lateral", "torsional"):
        r = rj.sweep(p, over={"s": s}, model=model, method=method, progress=False)
        out[model] = r
    return out
def lyap(method):
    s = np.linspace(2.3, 2.7, 41)
    r = rj.sweep(p, over={"s": s}, model="lateral", method=rj.FixedStep(),
                 progress=False, lyapunov=True)
    return {"lateral": r}
run = {"fig3-adaptive": lambda: fig3(rj.AdaptiveStep()),
       "fig3-fixed": lambda: fig3(rj.FixedStep()),
       "lyapunov": lambda: lyap(None)}[kind]
t0 = time.perf_counter(); run(); t1 = time.perf_counter()
c1 = time.process_time(); res = run()
t2 = time.perf_counter(); c2 = time.process_time()
lyap = {f"{m}_lyap": r.lyapunov for m, r in res.items() if r.lyapunov is not None}
np.savez(sys.argv[2], **{f"{m}_y": r.y for m, r in res.items()}, **lyap)
print(json.dumps({"first_s": t1 - t0, "run_s": t2 - t1, "run_cpu_s": c2 - c1}))
"""

WORKLOADS = ("fig3-adaptive", "fig3-fixed", "lyapunov")


def _revision(source: str) -> str:
    done = subprocess.run(
        ["git", "-C", source, "rev-parse", "--short", "HEAD"],
        capture_output=True,
        text=True,
    )
    return done.stdout.strip() or source


def _worker(kind: str, source: Path, cache: str, out: Path) -> dict:
    """One fresh process running `kind` on the checkout at `source`."""
    r = common.measure_process(
        [common.PYTHON, "-c", WORKER, kind, str(out)],
        env={"RUBJAX_CACHE_DIR": cache, "XLA_FLAGS": _host_devices()},
        timeout=1800,
        cwd=source,
        label=f"{kind} @ {source.name}",
    )
    if r["returncode"] != 0:
        raise RuntimeError(f"{kind} on {source} failed: {r['stdout'][-2000:]}")
    times = json.loads(r["stdout"].strip().splitlines()[-1])
    return {**times, "process_s": r["wall_s"], "peak_rss_mib": r["peak_rss_mib"]}


def _host_devices() -> str:
    """One XLA device per core, as the `rubjax` command sets them."""
    return f"--xla_force_host_platform_device_count={os.cpu_count() or 1}"


def _periodic(y, rel=1e-6, max_period=12):
    """Period (<= max_period) of each row of samples, 0 if none."""
    amp = np.maximum(np.max(np.abs(y), axis=-1, keepdims=True), 1e-300)
    out = np.zeros(y.shape[0], int)
    for i in range(y.shape[0]):
        for k in range(1, max_period + 1):
            if np.max(np.abs(y[i, k:] - y[i, :-k])) < rel * amp[i, 0]:
                out[i] = k
                break
    return out


def _compare(a: Path, b: Path) -> dict:
    """The two checkouts' results: periodic speeds, their largest difference."""
    import rubjax as rj

    out = {}
    with np.load(a) as fa, np.load(b) as fb:
        for key in fa.files:
            x, y = fa[key], fb[key]
            if key.endswith("_lyap"):
                # Exponents cross zero along the sweep: differences are
                # relative to the largest exponent of the sweep.
                scale = max(float(np.nanmax(np.abs(y))), 1e-300)
                diff = np.abs(x - y)
                out[key] = {
                    "identical": int(np.sum(x == y)),
                    "of": int(x.size),
                    "max_diff_over_max_abs": float(np.nanmax(diff) / scale),
                    "worst_s_index": int(np.nanargmax(diff)),
                }
                continue
            same = (x == y) | (np.isnan(x) & np.isnan(y))
            px, py = _periodic(x), _periodic(y)
            both = (px > 0) & (px == py)
            amp = np.max(np.abs(y), axis=-1)
            diff = np.max(np.abs(x - y), axis=-1) / np.maximum(amp, 1e-300)
            dx, dy = rj.distinct_values(x), rj.distinct_values(y)
            out[key] = {
                "identical_speeds": int(np.sum(np.all(same, axis=-1))),
                "of": int(x.shape[0]),
                "periodic_both": int(both.sum()),
                "period_differs": int(np.sum(px != py)),
                "max_rel_diff_periodic": float(diff[both].max())
                if both.any()
                else None,
                "distinct_count_differs": int(np.sum(dx != dy)),
            }
    return out


def run(before: str, repeat: int) -> dict:
    trees = {"after": common.REPO, "before": Path(before).resolve()}
    out = {
        "machine": common.machine(),
        "versions": common.versions(),
        "date": common.now(),
        "before": _revision(before),
        "after": _revision(str(common.REPO)),
        "repeat": repeat,
    }
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        caches = {k: tempfile.mkdtemp(dir=tmp) for k in trees}
        for kind in WORKLOADS:
            files = {}
            for i in range(repeat):
                for name, tree in trees.items():
                    files[name] = Path(tmp) / f"{kind}-{name}.npz"
                    t = _worker(kind, tree, caches[name], files[name])
                    rows.append({"workload": kind, "tree": name, "round": i, **t})
                    print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
            out.setdefault("results", {})[kind] = _compare(
                files["after"], files["before"]
            )
    out["rows"] = rows
    out["summary"] = _summary(rows)
    return out


def _summary(rows) -> dict:
    """Per workload: the best run time of each checkout and their ratio."""
    out = {}
    for kind in WORKLOADS:
        best = {}
        for tree in ("before", "after"):
            sel = [r for r in rows if r["workload"] == kind and r["tree"] == tree]
            best[tree] = {
                "run_s": min(r["run_s"] for r in sel),
                "run_cpu_s": min(r["run_cpu_s"] for r in sel),
                "first_s": min(r["first_s"] for r in sel),
                "process_s": min(r["process_s"] for r in sel),
                "peak_rss_mib": max(r["peak_rss_mib"] for r in sel),
            }
        ratio = {
            k: best["after"][k] / best["before"][k] for k in ("run_s", "run_cpu_s")
        }
        best["run_ratio_after_over_before"] = ratio["run_s"]
        best["cpu_ratio_after_over_before"] = ratio["run_cpu_s"]
        out[kind] = best
    return out


def markdown(r: dict) -> str:
    lines = [
        "# The lane engine against the previous engines",
        "",
        f"{r['date']}; {r['machine']['cpu']}, {r['machine']['cpus']} CPUs; "
        f"before = {r['before']}, after = {r['after']}; best of {r['repeat']} "
        "fresh processes each, the two checkouts alternating.",
        "",
        "| workload | before run s | after run s | after / before "
        "| CPU s before / after | CPU after / before | before first call s "
        "| after first call s | peak RSS before / after MiB |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for kind, s in r["summary"].items():
        b, a = s["before"], s["after"]
        lines.append(
            f"| {kind} | {b['run_s']:.2f} | {a['run_s']:.2f} | "
            f"{s['run_ratio_after_over_before']:.2f} | {b['run_cpu_s']:.1f} / "
            f"{a['run_cpu_s']:.1f} | {s['cpu_ratio_after_over_before']:.2f} | "
            f"{b['first_s']:.2f} | {a['first_s']:.2f} | "
            f"{b['peak_rss_mib']:.0f} / {a['peak_rss_mib']:.0f} |"
        )
    lines += ["", "Results compared (after against before):", ""]
    for kind, res in r["results"].items():
        for key, v in res.items():
            lines.append(f"* {kind}, {key}: {json.dumps(v)}")
    lines += ["", "Command: `python -m benchmarks.bench_engine --before CHECKOUT`", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, help="an earlier checkout of rubjax")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument(
        "--name", default="engine", help="results file name (default: engine)"
    )
    args = ap.parse_args(argv)
    r = run(args.before, args.repeat)
    common.write_results(args.name, r, markdown(r))
    print(markdown(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
