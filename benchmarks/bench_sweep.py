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
  (`_common.fixed_steps_per_rev`), so both do the same arithmetic work. Its
  compile time (first call) is reported apart from its run time.
* **numba DP5 adaptive** - `baselines.poincare_numba_dp5_grid`: the fair
  adaptive peer, a hand-written Dormand-Prince 5(4) loop compiled with Numba
  (FSAL, I controller with safety 0.9 and factors 0.2..10, every step clipped
  to end exactly on t = mT), rtol from the same ladder as the other adaptive
  contenders. Two variants, each in its own process: one thread, and
  `numba.prange` over the speeds on all cores. Accepted and rejected steps
  per model and the costliest point's steps are recorded; compile time apart.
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
`Reference(Dopri8, rtol=atol=1e-11)` (checked itself against SciPy DOP853 at
rtol 1e-12), to within 1e-3 of the response amplitude, or the contender's
timing does not count. The errors are printed and recorded.

Also measured: cost per integrated revolution as the grid grows (51, 102, 204,
407 speeds) and as n_rev grows (100, 200, 500), and a 2-D map of 400 speeds x
100 RTS values, at the paper's full protocol (500 revolutions, 125 kept) by
default, or with `--map-protocol reduced` at the largest of 50, 40, 30, 20
revolutions predicted to fit 300 s (then the full-protocol time is estimated
from the measured cost per revolution).

The rubjax contenders take their method from `sweep_workload.RUBJAX_METHOD`
("fixed": `rubjax.FixedStep()`; "adaptive": the per-lane adaptive engine),
through `sweep_workload.rubjax_method(spec)`; `--rubjax-method` overrides it.

Every contender runs in its own fresh process, one after another, so that
compile caches, memory and threads do not leak between them.

Code: this module is the driver (configuration, one process per contender,
the result file); `sweep_workload` the grids and sizes, `sweep_contenders` the
workers, `sweep_analysis` the accuracy gate, ratios and targets,
`sweep_report` the Markdown.

Run: python -m benchmarks.bench_sweep [--quick] [--map-protocol full|reduced]
     (or python -m benchmarks.run_all)
Writes benchmarks/results/sweep.json and sweep.md (results/quick/ with --quick).
One contender alone, e.g. the 2-D map: python -m benchmarks.bench_sweep
--worker map [--map-protocol reduced] (prints its JSON). Rebuild the Markdown
from a result file: python -m benchmarks.sweep_report benchmarks/results/sweep.json
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import _common as common
from benchmarks.sweep_analysis import analyse, estimate_full, extrapolate_ivp
from benchmarks.sweep_contenders import WORKERS, rubjax_cli
from benchmarks.sweep_report import markdown
from benchmarks.sweep_workload import (
    ACCURACY_BAR,
    ACCURACY_TARGETS,
    FULL,
    MODELS,
    QUICK,
    RTOL_LADDER,
    SPEC_KEYS,
    map_spec,
    rubjax_method,
    workload,
)

__all__ = [
    "ACCURACY_BAR",
    "ACCURACY_TARGETS",
    "FULL",
    "MODELS",
    "QUICK",
    "RTOL_LADDER",
    "WORKERS",
    "analyse",
    "estimate_full",
    "extrapolate_ivp",
    "main",
    "markdown",
    "rubjax_method",
    "run",
    "workload",
]


def _run_worker(name: str, spec: dict, tmp: Path, env=None, timeout=None) -> dict:
    """`python -m benchmarks.bench_sweep --worker NAME` in a fresh process."""
    spec_path, result_path = tmp / f"{name}.spec.json", tmp / f"{name}.result.json"
    spec_path.write_text(json.dumps(spec))
    cmd = [common.PYTHON, "-m", "benchmarks.bench_sweep", "--worker", name]
    cmd += ["--spec", str(spec_path), "--result", str(result_path)]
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


def _gate(spec: dict, ref: dict) -> None:
    """Accuracy gate: the points where the reference is periodic in both models."""
    periodic = [
        i
        for i in spec["acc_idx"]
        if all(ref[f"{m}/{i}"]["period"] is not None for m in MODELS)
    ]
    spec["gate_periodic"] = bool(periodic)
    spec["gate"] = periodic
    spec["ladder_gate"] = periodic or list(spec["acc_idx"])
    spec["reference"] = {k: dict(samples=v["samples"]) for k, v in ref.items()}


def _contenders(cfg: dict, spec: dict, tmp: Path) -> dict:
    """Every contender, one process each, in sequence."""
    one_thread = {"NUMBA_NUM_THREADS": "1"}
    parts = {"reference": _run_worker("reference", spec, tmp)}
    _gate(spec, parts["reference"]["result"])
    parts["cli"] = rubjax_cli(spec, cfg, tmp)
    parts["rubjax_sweep"] = _run_worker("rubjax_sweep", spec, tmp)
    parts["numba"] = _run_worker("numba", spec, tmp, env=one_thread)
    parts["numba_dp5"] = _run_worker("numba_dp5", spec, tmp, env=one_thread)
    prange_spec = dict(spec, numba_dp5_rtol=parts["numba_dp5"]["result"]["rtol"])
    parts["numba_dp5_prange"] = _run_worker("numba_dp5_prange", prange_spec, tmp)
    parts["diffrax"] = _run_worker("diffrax", spec, tmp)
    parts["ivp"] = _run_worker("ivp", spec, tmp)
    mspec = map_spec(cfg, spec, parts["rubjax_sweep"]["result"])
    parts["map"] = _run_worker("map", mspec, tmp)
    if cfg["map_protocol"] != "full":
        parts["map"]["command"] += " --map-protocol reduced"
    return parts


def run(cfg: dict, command: str) -> dict:
    """All contenders, one process each, in sequence; returns the result dict."""
    t_start = time.perf_counter()
    spec = workload(cfg)
    spec.update({k: cfg[k] for k in SPEC_KEYS})
    print(
        f"bench_sweep: {len(spec['s'])} speeds x 2 models x {spec['n_rev']} "
        f"revolutions{' (QUICK)' if cfg['quick'] else ''}",
        file=sys.stderr,
        flush=True,
    )
    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmpdir:
        parts = _contenders(cfg, spec, Path(tmpdir))
    del spec["reference"]
    result = dict(
        **common.header(command),
        config=cfg,
        spec=spec,
        parts=parts,
        seconds=time.perf_counter() - t_start,
    )
    result["analysis"] = analyse(cfg, spec, parts)
    return result


def _config(args) -> dict:
    cfg = dict(QUICK if args.quick else FULL)
    if args.map_protocol:
        cfg["map_protocol"] = args.map_protocol
    if args.rubjax_method:
        cfg["rubjax_method"] = args.rubjax_method
    return cfg


def _command(args) -> str:
    cmd = "python -m benchmarks.bench_sweep" + (" --quick" if args.quick else "")
    if args.map_protocol:
        cmd += f" --map-protocol {args.map_protocol}"
    if args.rubjax_method:
        cmd += f" --rubjax-method {args.rubjax_method}"
    return cmd


def _worker_main(args) -> int:
    """One contender in this process; `--worker map` also runs without --spec."""
    if args.spec:
        spec = json.loads(Path(args.spec).read_text())
    elif args.worker == "map":
        spec = map_spec(_config(args), None, None)
    else:
        raise SystemExit(f"--worker {args.worker} needs --spec (the driver writes it)")
    out = WORKERS[args.worker](spec)
    text = json.dumps(out, default=common._json_default)
    if args.result:
        Path(args.result).write_text(text)
    else:
        print(text)
    return 0


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help="tiny sizes (41 speeds, 20 revolutions): checks the scripts",
    )
    ap.add_argument(
        "--map-protocol",
        choices=("full", "reduced"),
        help="the 2-D map at the paper's 500 revolutions / 125 kept (default of the "
        "full run) or at a reduced n_rev that fits 300 s (default with --quick)",
    )
    ap.add_argument(
        "--rubjax-method",
        choices=("fixed", "adaptive"),
        help="method of the rubjax.sweep contender and the map "
        "(default: sweep_workload.RUBJAX_METHOD)",
    )
    ap.add_argument("--worker", choices=sorted(WORKERS), help=argparse.SUPPRESS)
    ap.add_argument("--spec", help=argparse.SUPPRESS)
    ap.add_argument("--result", help=argparse.SUPPRESS)
    return ap


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.worker:
        return _worker_main(args)
    cfg = _config(args)
    result = run(cfg, _command(args))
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
