"""Benchmark: cheaper tries, per-lane error scales and settling on Figure 3.

What changed in the sweep engine, one variant at a time, on the Figure 3
workload (`rubjax.figures.figure3_speeds`' grid without the orbit speeds:
407 speeds 4..410 Hz, 500 revolutions from rest, 125 kept), both models:

* `before`: the former default's settings, `AdaptiveStep(atol=5e-10)` on
  the grid-wide 1 µm scale, with XLA's own `sin`/`cos` (on today's engine
  otherwise, its lane balance included: `bench_engine --before` compares
  with the former commit itself);
* `sincos`: the same with the vectorised polynomial `rubjax._sincos`;
* `default`: `AdaptiveStep()` now, atol 1e-8 of each lane's own response
  (`model.error_scales`);
* `lane_5e-10`, `lane_1e-7`, `lane_5e-7`: other atols on the per-lane scale;
* `plain_5e-7`: atol 5e-7 on the grid-wide scale (the former fast choice);
* `fixed`, `fixed_settle`: `FixedStep()` and `FixedStep(settle=1e-9)`;
* `adaptive_settle`: `AdaptiveStep(settle=1e-6)`;
* `events`, `events_settle`: `AdaptiveStep(events=True)` (tries that end at
  the contact crossing) and the same with `settle=1e-8`; `events_fast`: the
  latter at rtol 5e-6 (`bench_work_precision`: still more accurate at the
  gate speeds than the default);
* `reference`: `AdaptiveStep(rtol=1e-10, atol=1e-12, events=True)`, the
  converged regime of every speed (its tries end at the contact crossings
  since `events=True` means that; before, they were split there).

The former code paths are restored for `before` and the grid-wide variants
by replacing `rubjax._vector_field.sincos` and the rotor models'
`error_scales` in that variant's own fresh process, before anything is
traced. Each variant runs in its own process (one XLA host device per core,
no persistent compilation cache): a first call (trace, compile, run), then
a second, timed as the run; the tries (accepted + rejected; fixed steps for
`FixedStep`) come from the lane engine's counts.

Results per variant and model: run and first-call seconds, tries, ns per try
(wall, both cores), the speeds whose regime (the distinct-value count of the
y samples, `rubjax.distinct_values`, as a period k <= 12 or "many") differs
from the reference's, and how exactly the samples repeat at the speeds the
reference finds periodic (the smallest max |y[k+p] - y[k]| over p <= 12,
relative to the amplitude); for the settling variants also the largest
difference of any kept sample from the same method without settling.

Run: python -m benchmarks.bench_scales [--quick] [--only a,b] [--name NAME]
Writes benchmarks/results/scales.json and scales.md (scales_quick.* with
--quick; NAME.* with --name, e.g. for a run of a few variants).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from . import _common as common

MODELS = ("lateral", "torsional")
N_REV, N_KEEP = 500, 125

#: variant -> (method expression in `rj`, patches); patches: "libm" (XLA's
#: sin/cos), "unit" (the grid-wide error scale)
VARIANTS = {
    "before": ("rj.AdaptiveStep(atol=5e-10)", ("libm", "unit")),
    "sincos": ("rj.AdaptiveStep(atol=5e-10)", ("unit",)),
    "default": ("rj.AdaptiveStep()", ()),
    "lane_5e-10": ("rj.AdaptiveStep(atol=5e-10)", ()),
    "lane_1e-7": ("rj.AdaptiveStep(atol=1e-7)", ()),
    "lane_5e-7": ("rj.AdaptiveStep(atol=5e-7)", ()),
    "plain_5e-7": ("rj.AdaptiveStep(atol=5e-7)", ("unit",)),
    "fixed": ("rj.FixedStep()", ()),
    "fixed_settle": ("rj.FixedStep(settle=1e-9)", ()),
    "adaptive_settle": ("rj.AdaptiveStep(settle=1e-6)", ()),
    "events": ("rj.AdaptiveStep(events=True)", ()),
    "events_settle": ("rj.AdaptiveStep(events=True, settle=1e-8)", ()),
    "events_fast": ("rj.AdaptiveStep(events=True, rtol=5e-6, settle=1e-8)", ()),
    "reference": ("rj.AdaptiveStep(rtol=1e-10, atol=1e-12, events=True)", ()),
}
#: settling variants and the variant without settling they are held to
SETTLED = {
    "fixed_settle": "fixed",
    "adaptive_settle": "default",
    "events_settle": "events",
}

WORKER = r"""
import json, sys, time
import numpy as np
variant, method_src, patches, hz_step, out = sys.argv[1:6]
import jax.numpy as jnp
import rubjax as rj
import rubjax._vector_field as vf
from benchmarks._common import TryCounts
if "libm" in patches:
    vf.sincos = lambda x: (jnp.sin(x), jnp.cos(x))
if "unit" in patches:
    vf.AbstractRotorModel.error_scales = vf.AbstractRotorModel.scales
p = rj.Params()
s = np.asarray(p.speed_ratio(np.arange(4.0, 411.0, int(hz_step))))
method = eval(method_src)
res, arrays = {}, {}
for model in ("lateral", "torsional"):
    kw = dict(over={"s": s}, model=model, method=method, progress=False)
    t0 = time.perf_counter(); rj.sweep(p, **kw); t1 = time.perf_counter()
    with TryCounts() as counts:
        t2 = time.perf_counter(); r = rj.sweep(p, **kw); t3 = time.perf_counter()
    res[model] = dict(first_s=t1 - t0, run_s=t3 - t2, tries=counts.tries)
    arrays[model] = np.asarray(r.samples[..., :2])
    if r.revolutions is not None:
        arrays[model + "_revolutions"] = np.asarray(r.revolutions)
np.savez(out, **arrays)
print(json.dumps(res))
"""


def _setup_env() -> dict:
    n = os.cpu_count() or 1
    return {
        "RUBJAX_CACHE_DIR": "",
        "XLA_FLAGS": f"--xla_force_host_platform_device_count={n}",
    }


def _run_variant(name: str, hz_step: int, folder: Path) -> dict:
    method, patches = VARIANTS[name]
    out = folder / f"{name}.npz"
    r = common.measure_process(
        [common.PYTHON, "-c", WORKER, name, method, ",".join(patches), str(hz_step),
         str(out)],
        env=_setup_env(),
        timeout=3600,
        cwd=common.REPO,
        label=name,
    )  # fmt: skip
    if r["returncode"] != 0:
        raise RuntimeError(f"{name} failed: {r['stdout'][-2000:]}")
    res = json.loads(r["stdout"].strip().splitlines()[-1])
    with np.load(out) as z:
        arrays = {k: z[k] for k in z.files}
    return dict(method=method, patches=list(patches), models=res, arrays=arrays)


def _regime(counts: np.ndarray) -> np.ndarray:
    return np.where(counts <= 12, counts, 99)


def _repeat_residual(y: np.ndarray) -> np.ndarray:
    amp = np.maximum(np.ptp(y, -1), np.abs(y).max(-1))
    r = np.full(y.shape[0], np.inf)
    for p in range(1, 13):
        r = np.minimum(r, np.abs(y[:, p:] - y[:, :-p]).max(-1) / amp)
    return r


def _analyse(runs: dict, hz: np.ndarray) -> dict:
    import rubjax as rj

    out = {}
    for name, run in runs.items():
        rows = {}
        for m in MODELS:
            xy, ref = run["arrays"][m], runs["reference"]["arrays"][m]
            d, dr = rj.distinct_values(xy[..., 1]), rj.distinct_values(ref[..., 1])
            bad = np.where(_regime(d) != _regime(dr))[0]
            per = dr <= 12
            rr = _repeat_residual(xy[..., 1])[per]
            row = dict(
                **run["models"][m],
                regime_differs=[(int(hz[i]), int(d[i]), int(dr[i])) for i in bad],
                periodic=int(np.sum(d <= 12)),
                repeat_median=float(np.median(rr)),
                repeat_below_1e9=int(np.sum(rr < 1e-9)),
                repeat_below_1e6=int(np.sum(rr < 1e-6)),
            )
            if name in SETTLED:
                base = runs[SETTLED[name]]["arrays"][m]
                amp = np.max(np.abs(base), axis=(-1, -2))
                diff = np.max(np.abs(xy - base), axis=(-1, -2)) / amp
                db = rj.distinct_values(base[..., 1])
                revs = run["arrays"][m + "_revolutions"]
                row.update(
                    max_diff_vs_unsettled=float(np.max(diff)),
                    distinct_changed_vs_unsettled=int(np.sum(d != db)),
                    mean_revolutions=float(np.mean(revs)),
                    settled_points=int(np.sum(revs < N_REV)),
                )
            rows[m] = row
        out[name] = rows
    return out


def markdown(r: dict) -> str:
    a, lines = r["analysis"], []
    lines += [
        "# Figure 3: cheaper tries, per-lane error scales, settling",
        "",
        f"{r['date']}; {r['machine']['cpu']}, {r['machine']['cpus']} CPUs; load "
        f"{r['machine']['load_average_1_5_15min']}. Grid: {len(r['hz'])} speeds, "
        f"{N_REV} revolutions from rest, {N_KEEP} kept; each variant in its own "
        "process, one XLA host device per core, no persistent compilation cache; "
        "run = the second call.",
        "",
        "| variant | method | model | run s | first call s | tries | ns / try "
        "| periodic speeds | regime differs from the reference at (Hz: count / "
        "reference's) | repeat residual at the reference's periodic speeds: median "
        "(< 1e-9, < 1e-6) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, rows in a.items():
        for m, d in rows.items():
            bad = ", ".join(f"{h}: {c}/{cr}" for h, c, cr in d["regime_differs"])
            method = r["runs"][name]["method"].replace("rj.", "")
            if r["runs"][name]["patches"]:
                method += " [" + ", ".join(r["runs"][name]["patches"]) + "]"
            lines.append(
                f"| {name} | `{method}` | {m} | {d['run_s']:.2f} | {d['first_s']:.2f} "
                f"| {d['tries']:,} | {1e9 * d['run_s'] / max(d['tries'], 1):.0f} "
                f"| {d['periodic']} | {len(d['regime_differs'])}: {bad or '-'} "
                f"| {d['repeat_median']:.1e} ({d['repeat_below_1e9']}, "
                f"{d['repeat_below_1e6']}) |"
            )
    lines += [
        "",
        "`[libm]`: XLA's own sin/cos; `[unit]`: atol on the grid-wide 1 µm scale "
        "(the former settings, on today's engine otherwise).",
        "",
        "Settling, against the same method without it:",
        "",
        "| variant | model | points settled | mean revolutions | largest kept-sample "
        "difference / amplitude | distinct counts changed |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name in SETTLED:
        for m, d in a.get(name, {}).items():
            lines.append(
                f"| {name} | {m} | {d['settled_points']} | {d['mean_revolutions']:.0f} "
                f"| {d['max_diff_vs_unsettled']:.1e} | "
                f"{d['distinct_changed_vs_unsettled']} |"
            )
    lines += ["", f"Command: `{r['command']}` ({r['seconds']:.0f} s in all)", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="every 10th Hz (41 speeds)")
    ap.add_argument("--only", help="comma-separated variants (the reference always)")
    ap.add_argument("--name", help="results file name (default scales[_quick])")
    args = ap.parse_args(argv)
    import time

    t0 = time.perf_counter()
    hz_step = 10 if args.quick else 1
    names = list(VARIANTS) if not args.only else args.only.split(",")
    names = [n for n in names if n != "reference"] + ["reference"]
    hz = np.arange(4, 411, hz_step)
    runs = {}
    with tempfile.TemporaryDirectory(prefix="bench_scales_") as tmp:
        for name in names:
            runs[name] = _run_variant(name, hz_step, Path(tmp))
            times = ", ".join(
                f"{m} {v['run_s']:.2f} s" for m, v in runs[name]["models"].items()
            )
            print(f"{name}: {times}", file=sys.stderr, flush=True)
    command = "python -m benchmarks.bench_scales" + (" --quick" if args.quick else "")
    if args.only:
        command += f" --only {args.only}"
    if args.name:
        command += f" --name {args.name}"
    result = dict(
        **common.header(command),
        hz=hz,
        runs={k: {n: v for n, v in r.items() if n != "arrays"} for k, r in runs.items()},  # noqa: E501
        analysis=_analyse(runs, hz),
        seconds=time.perf_counter() - t0,
    )  # fmt: skip
    md = markdown(result)
    name = args.name or ("scales_quick" if args.quick else "scales")
    common.write_results(name, result, md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
