"""Benchmark: `AdaptiveStep(events=True)` against `AdaptiveStep()` on Figure 3.

The question: does cutting the adaptive engine's tries at the contact switch
r = R0 (`events=True`: the embedded pair wrapped in
`rubjax._stepper.switching.Switching`) reduce the rejected tries of the
Figure 3 sweeps, and what does it do to the accepted steps, the run time and
the results?

Workload: the Figure 3 sweep of `rubjax figure3` (`rubjax.figures
.figure3_speeds`: the 407 drive speeds 4..410 Hz in 1 Hz steps, 500
revolutions from rest, the last 125 kept), both models, without the four
orbit speeds that `figure3` adds to the grid. `--quick`: every 10th Hz (41
speeds), for a smoke run. Methods, everything else equal, progress off:

* `plain`: `AdaptiveStep()`, the default;
* `events`: `AdaptiveStep(events=True)`, as the library builds it
  (`rubjax._methods.AdaptiveStep.lane_parts`): a try that crosses r = R0
  stops at the located crossing (the PI controller advances by the step's
  `h_taken`), and the next try starts there on the other side;
* `events_switching`: the same tries, with the crossing located by
  `Switching(..., stop=True)` in every loop iteration, as the library did
  before `StopAtSwitch` (its cost against `events`');
* `events_split` (unless `--no-split`): the same pair wrapped in
  `Switching(..., stop=False)`, as the library built `events=True` before
  (a try that crosses is split at the located crossing into a step up to it
  on the first side and one from it to the end of the try on the other; the
  error the controller sees is the larger of the two parts'). No public
  method builds it now, so this benchmark subclasses `AdaptiveStep`
  (`_SplitAtSwitch`).

All runs in one process, with one XLA host device per core (as the `rubjax`
command sets them) and the persistent compilation cache off, so that
`first_s` (the first call: tracing, compilation and the run; `compile_s` the
part JAX reports as compilation) is honest. Then `--repeat` rounds of timed
calls, the methods alternating within a round: `run_s` is the best wall time
of a second or later call, `run_cpu_s` its process CPU time.

Step statistics. `rubjax.sweep`'s result keeps no step counts, and
`simulate(...)` returns none either; the lane engine's `run_method` returns
accepted and rejected tries per point, and `sweep` drops them. This benchmark
wraps `rubjax._sweep.run_method` (the one rubjax private it reaches into
besides the split variant's parts, `RUBJAX_PRIVATES`) to keep them from the
very calls that are timed: per point `accepted`, `rejected`, and per call the
lane loop's `iterations` (busiest device) and lanes per device.

Touching. The rotor at rest sits on the stator (delta = R0, the stator's
centre at (0, delta)), so an orbit may touch between its samples. An untimed
plain sweep records every speed's orbit at 64 instants per kept revolution
(`sweep(..., dense=...)`) and gives the largest r = hypot(x, y - delta) along
it; a speed touches where that reaches R0. Rejected (and accepted) tries per
revolution are reported over all speeds, the orbit-touching ones, those whose
kept samples reach R0, and those that touch only between samples; and per
speed the ratio of each method's rejected tries to plain's.

Results, each method on its own: the speeds periodic (`_common.period_of`,
period <= 12, to 1e-3 and to 1e-5 of the amplitude), how exactly the samples
repeat at the periodic speeds (max |u[k+p] - u[k]| / amplitude), and the
error against a converged reference (`Reference(rtol=atol=1e-11)`, as
`bench_sweep`'s) at the accuracy gate's speeds (`GATE_HZ`, where the
reference is periodic), `_common.sample_error`. Each events variant against
plain: the distinct-value count of the y samples per speed
(`rubjax.distinct_values`, the counting rule of the figures' classes) and the
speeds whose count changes; at the speeds periodic to 1e-3 in both with the
same period, the largest and median difference of the kept (x, y) samples
relative to the plain run's amplitude (smallest over shifts of the samples
by less than the period: the same cycle entered at another phase counts as
the same); speeds bit-identical; failed points. Where the methods disagree on
the regime (period k <= 12 by the distinct count, or many values), the
reference is run too, and each method's agreement with it is counted.

The machine may be shared: the wall times are then noisy, and the CPU times
(`run_cpu_s`, over both threads) say more about the work done.

Run: python -m benchmarks.bench_events [--repeat N] [--quick] [--no-split]
Writes benchmarks/results/events.json and events.md (events_quick.* with
--quick), each atomically.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from . import _common as common

#: the rubjax privates used here (see the module docstring)
RUBJAX_PRIVATES = (
    "rubjax._sweep.run_method",
    "rubjax._methods.LaneParts",
    "rubjax._stepper.switching.Switching",
)

MODELS = ("lateral", "torsional")
N_REV, N_KEEP = 500, 125
#: the accuracy gate's speeds of `bench_sweep` (Hz; periodic in the reference)
GATE_HZ = (51, 77, 92, 144, 292, 395)
#: period tolerances (of the amplitude): the counting rule's, and the strict one
LOOSE, STRICT = 1e-3, 1e-5
#: a distinct-value count above this is "many" (not periodic)
MAX_PERIOD = 12
#: most speeds whose regime changed that get a reference run (per model)
MAX_ARBITRATED = 24


def _setup_process() -> None:
    """One XLA device per core and no persistent cache: before JAX starts."""
    if "jax" in sys.modules:
        print(
            "bench_events: JAX already imported; device count and cache as they are",
            file=sys.stderr,
        )
    os.environ.setdefault("RUBJAX_CACHE_DIR", "")
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        n = os.cpu_count() or 1
        os.environ["XLA_FLAGS"] = (
            f"{flags} --xla_force_host_platform_device_count={n}".strip()
        )


def _methods(with_split: bool) -> dict:
    """The methods compared, by name (plain first: the reference)."""
    import rubjax as rj
    from rubjax._methods import LaneParts
    from rubjax._stepper.stop_at_switch import StopAtSwitch
    from rubjax._stepper.switching import Switching

    def pair_of(parts):
        """The embedded pair inside `AdaptiveStep(events=True)`'s stepper."""
        inner = parts.stepper
        return inner.stepper if isinstance(inner, Switching | StopAtSwitch) else inner

    class _SplitAtSwitch(rj.AdaptiveStep):
        """`AdaptiveStep(events=True)` with `Switching(stop=False)` (benchmark only)."""

        def lane_parts(self, model):
            parts = rj.AdaptiveStep.lane_parts(self, model)
            return LaneParts(
                model, Switching(pair_of(parts), stop=False), parts.controller
            )

        def to_dict(self):
            return {**rj.AdaptiveStep.to_dict(self), "switching": "split"}

    class _StopBySwitching(rj.AdaptiveStep):
        """`AdaptiveStep(events=True)` as it was before `StopAtSwitch`:
        `Switching(stop=True)`, its crossing located in every iteration
        (benchmark only: the same tries, to compare their cost)."""

        def lane_parts(self, model):
            parts = rj.AdaptiveStep.lane_parts(self, model)
            return LaneParts(
                model, Switching(pair_of(parts), stop=True), parts.controller
            )

        def to_dict(self):
            return {**rj.AdaptiveStep.to_dict(self), "switching": "stop"}

    out = {
        "plain": rj.AdaptiveStep(),
        "events": rj.AdaptiveStep(events=True),
        "events_switching": _StopBySwitching(events=True),
    }
    if with_split:
        out["events_split"] = _SplitAtSwitch(events=True)
    return out


class _Counts:
    """Wraps `rubjax._sweep.run_method`: keeps each call's step statistics."""

    def __init__(self):
        import rubjax._sweep as sweep_module

        self._module = sweep_module
        self._orig = sweep_module.run_method
        self.calls = []

    def __enter__(self):
        orig, calls = self._orig, self.calls

        def run_method(*args, **kw):
            out = orig(*args, **kw)
            calls.append(
                dict(
                    accepted=np.asarray(out["accepted"], np.int64),
                    rejected=np.asarray(out["rejected"], np.int64),
                    iterations=int(out.iterations),
                    n_lanes=int(out.n_lanes),
                    n_devices=int(out.n_devices),
                )
            )
            return out

        self._module.run_method = run_method
        return self

    def __exit__(self, *exc):
        self._module.run_method = self._orig

    def take(self, n_points: int) -> dict:
        """The calls since the last `take`, as one sweep's statistics."""
        calls, self.calls[:] = list(self.calls), []
        acc = np.concatenate([c["accepted"] for c in calls])
        rej = np.concatenate([c["rejected"] for c in calls])
        if acc.shape != (n_points,):
            raise RuntimeError(
                f"step counts of {acc.shape} points, expected {n_points}"
            )
        return dict(
            accepted=acc,
            rejected=rej,
            iterations=sum(c["iterations"] for c in calls),
            n_lanes=calls[0]["n_lanes"],
            n_devices=calls[0]["n_devices"],
            chunks=len(calls),
        )


def _sweep(rj, params, s, model, method):
    return rj.sweep(
        params,
        over={"s": s},
        model=model,
        method=method,
        n_rev=N_REV,
        n_keep=N_KEEP,
        progress=False,
    )


def _timed(rj, counts, params, s, model, method) -> tuple:
    """One sweep: (result, statistics, wall s, CPU s)."""
    t0, c0 = time.perf_counter(), time.process_time()
    res = _sweep(rj, params, s, model, method)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return res, counts.take(len(s)), wall, cpu


def _radius(samples, params) -> np.ndarray:
    """Distance from the stator's centre (0, delta), per state of (..., n_state)."""
    return np.hypot(samples[..., 0], samples[..., 1] - float(params.delta))


def _orbit_radius(rj, params, s, model) -> np.ndarray:
    """Largest r along each speed's orbit over the kept revolutions (untimed).

    A plain sweep that records every point's orbit at 64 instants per kept
    revolution (`sweep(..., dense=...)`); only its maxima are kept.
    """
    res = rj.sweep(
        params,
        over={"s": s},
        model=model,
        n_rev=N_REV,
        n_keep=N_KEEP,
        dense=range(len(s)),
        progress=False,
    )
    return np.array([np.max(_radius(res.dense[i], params)) for i in range(len(s))])


def _reference(rj, params, s, model) -> np.ndarray:
    """Converged samples at one speed (as `bench_sweep`'s reference)."""
    sol = rj.simulate(
        params,
        float(s),
        model=model,
        n_rev=N_REV,
        n_keep=N_KEEP,
        method=rj.Reference(rtol=1e-11, atol=1e-11),
        steps_per_rev=64,
    )
    return np.asarray(sol.state)


def _gate_points(hz) -> list[int]:
    """Indices of the grid speeds nearest `GATE_HZ` (distinct)."""
    return sorted({int(np.argmin(np.abs(hz - h))) for h in GATE_HZ})


def _stats(v) -> dict:
    v = np.asarray(v, float)
    if not v.size:
        return dict(speeds=0, mean=None, median=None, max=None)
    return dict(
        speeds=int(v.size),
        mean=float(v.mean()),
        median=float(np.median(v)),
        max=float(v.max()),
    )


def _repeat_residual(u, p: int) -> float:
    """max |u[k + p] - u[k]| of (x, y) over the amplitude (how exactly it repeats)."""
    xy = np.asarray(u, float)[:, :2]
    amp = float(np.max(np.hypot(xy[:, 0], xy[:, 1])))
    return float(np.max(np.abs(xy[p:] - xy[:-p])) / amp)


def _aligned_error(u, ref, p: int) -> float:
    """`sample_error` of `u` against `ref`, smallest over shifts j < p of `u`'s
    samples (the same cycle of period p, entered at another phase)."""
    n = len(u)
    return min(common.sample_error(u[j:], ref[: n - j]) for j in range(p))


def _periods(samples, rel_tol) -> list:
    return [common.period_of(u, rel_tol=rel_tol) for u in samples]


def _own_results(res, ref_samples: dict) -> dict:
    """One run's results on their own: periodicity, error against the reference."""
    loose = _periods(res.samples, LOOSE)
    resid = [
        _repeat_residual(u, p) for u, p in zip(res.samples, loose, strict=True) if p
    ]
    gate = {}
    for i, ref in ref_samples.items():
        if common.period_of(ref) is not None:
            gate[int(i)] = common.sample_error(res.samples[i], ref)
    return dict(
        periodic_1e_3=int(sum(1 for p in loose if p)),
        periodic_1e_5=int(sum(1 for p in _periods(res.samples, STRICT) if p)),
        repeat_residual_periodic=_stats(resid),
        error_vs_reference=gate,
        max_error_vs_reference=max(gate.values()) if gate else None,
        failed=int(np.sum(res.status != 0)),
    )


def _compare(rj, res, ref, hz) -> dict:
    """`res` against the plain run `ref`: distinct counts, periodic differences."""
    dc, dr = rj.distinct_values(res.y), rj.distinct_values(ref.y)
    changed = np.flatnonzero(dc != dr)
    same = np.all(res.samples == ref.samples, axis=(-1, -2))
    pr, pc = _periods(ref.samples, LOOSE), _periods(res.samples, LOOSE)
    both = [i for i, (a, b) in enumerate(zip(pr, pc, strict=True)) if a and a == b]
    errs = np.array([common.sample_error(res.samples[i], ref.samples[i]) for i in both])
    aligned = np.array(
        [_aligned_error(res.samples[i], ref.samples[i], pr[i]) for i in both]
    )
    worst = both[int(np.argmax(aligned))] if both else None
    shifted = [i for i, e, a in zip(both, errs, aligned, strict=True) if e > LOOSE >= a]
    return dict(
        distinct_count_changed=int(changed.size),
        changed=[
            dict(
                hz=int(hz[i]), s=float(ref.values[i]), plain=int(dr[i]), this=int(dc[i])
            )
            for i in changed
        ],
        identical_speeds=int(same.sum()),
        periodic_both_same_period=len(both),
        period_changed=int(sum(1 for a, b in zip(pr, pc, strict=True) if a != b)),
        max_rel_diff_periodic_raw=float(errs.max()) if both else None,
        max_rel_diff_periodic=float(aligned.max()) if both else None,
        median_rel_diff_periodic=float(np.median(aligned)) if both else None,
        worst_hz=int(hz[worst]) if worst is not None else None,
        other_phase_hz=[int(hz[i]) for i in shifted],
    )


def _regime(count: int) -> str:
    """A distinct-value count as a regime: "k" (period k <= 12) or "many"."""
    return str(count) if 0 < count <= MAX_PERIOD else "many"


def _arbitrate(rj, params, s, hz, model, results) -> dict:
    """The converged reference at the speeds whose regime (`_regime` of the
    distinct count) differs between the methods: which method agrees with it.

    At most `MAX_ARBITRATED` speeds (the lowest first are skipped: they cost
    the reference most); untimed.
    """
    counts = {k: rj.distinct_values(r.y) for k, r in results.items()}
    regimes = {k: [_regime(int(c)) for c in v] for k, v in counts.items()}
    idx = [i for i in range(len(s)) if len({reg[i] for reg in regimes.values()}) > 1]
    picked = idx[-MAX_ARBITRATED:]
    speeds, agree = [], dict.fromkeys(results, 0)
    for i in picked:
        ref = _reference(rj, params, s[i], model)
        ref_count = int(rj.distinct_values(ref[:, 1]))
        row = dict(hz=int(hz[i]), reference=ref_count)
        for k in results:
            row[k] = int(counts[k][i])
            agree[k] += regimes[k][i] == _regime(ref_count)
        speeds.append(row)
    return dict(
        speeds_changed=len(idx),
        arbitrated=len(picked),
        agree_with_reference=agree,
        speeds=speeds,
    )


def _time_methods(rj, counts, params, s, model, methods, repeat, compile_totals):
    """First calls, then `repeat` rounds with the methods alternating."""
    rows = {k: dict(run_s_all=[], run_cpu_s_all=[], repeatable=True) for k in methods}
    results, stats = {}, {}
    for name, method in methods.items():
        before = dict(compile_totals)
        res, st, wall, cpu = _timed(rj, counts, params, s, model, method)
        row = rows[name]
        row["first_s"] = wall
        row["first_cpu_s"] = cpu
        row["compile_s"] = compile_totals["compile_s"] - before["compile_s"]
        row["programs"] = compile_totals["programs"] - before["programs"]
        results[name], stats[name] = res, st
        _log(model, name, "first call", wall, st)
    for i in range(repeat):
        for name, method in methods.items():
            res, st, wall, cpu = _timed(rj, counts, params, s, model, method)
            row = rows[name]
            row["run_s_all"].append(wall)
            row["run_cpu_s_all"].append(cpu)
            row["repeatable"] &= bool(
                np.array_equal(st["accepted"], stats[name]["accepted"])
                and np.array_equal(st["rejected"], stats[name]["rejected"])
                and np.array_equal(res.samples, results[name].samples)
            )
            results[name], stats[name] = res, st
            _log(model, name, f"round {i + 1}", wall, st)
    return rows, results, stats


def _model_run(rj, counts, params, s, hz, model, methods, repeat, compile_totals):
    rows, results, stats = _time_methods(
        rj, counts, params, s, model, methods, repeat, compile_totals
    )
    # Untimed diagnostics: the orbits' reach, and the converged reference.
    t0 = time.perf_counter()
    orbit_r = _orbit_radius(rj, params, s, model)
    counts.take(len(s))
    orbit_touch = orbit_r >= float(params.R0)
    sample_touch = np.max(_radius(results["plain"].samples, params), -1) >= float(
        params.R0
    )
    gate = _gate_points(hz)
    ref = {i: _reference(rj, params, s[i], model) for i in gate}
    print(
        f"[{model}] diagnostics {time.perf_counter() - t0:.1f} s: orbit touches at "
        f"{int(orbit_touch.sum())} of {len(s)} speeds, samples at "
        f"{int(sample_touch.sum())}",
        file=sys.stderr,
        flush=True,
    )
    groups = {
        "all": np.ones(len(s), bool),
        "orbit_touching": orbit_touch,
        "samples_touching": sample_touch,
        "orbit_touching_not_at_samples": orbit_touch & ~sample_touch,
    }
    plain_rej = stats["plain"]["rejected"]
    for name, row in rows.items():
        st = stats[name]
        acc, rej = st["accepted"], st["rejected"]
        tries = int(acc.sum() + rej.sum())
        row.update(
            run_s=min(row["run_s_all"]),
            run_cpu_s=min(row["run_cpu_s_all"]),
            accepted=int(acc.sum()),
            rejected=int(rej.sum()),
            tries=tries,
            rejected_fraction=float(rej.sum() / tries),
            iterations=st["iterations"],
            n_lanes=st["n_lanes"],
            n_devices=st["n_devices"],
            chunks=st["chunks"],
            us_per_iteration=1e6 * min(row["run_s_all"]) / st["iterations"],
            rejected_per_rev={k: _stats(rej[g] / N_REV) for k, g in groups.items()},
            accepted_per_rev={k: _stats(acc[g] / N_REV) for k, g in groups.items()},
            rejected_over_plain_per_speed=_stats(rej / np.maximum(plain_rej, 1)),
            results=_own_results(results[name], ref),
            per_point=dict(accepted=acc.tolist(), rejected=rej.tolist()),
        )
        if name != "plain":
            row["against_plain"] = _compare(rj, results[name], results["plain"], hz)
    return dict(
        orbit_touching_speeds=int(orbit_touch.sum()),
        samples_touching_speeds=int(sample_touch.sum()),
        orbit_clearance_min_over_max_r=float(np.min(orbit_r) / float(params.R0)),
        gate_hz=[int(hz[i]) for i in gate],
        gate_reference_periods=[common.period_of(ref[i]) for i in gate],
        regime_changes=_arbitrate(rj, params, s, hz, model, results),
        methods=rows,
    )


def run(repeat: int, quick: bool, with_split: bool) -> dict:
    _setup_process()
    import rubjax as rj
    from rubjax.figures import figure3_speeds

    params = rj.Params()
    s = np.asarray(figure3_speeds(params, reduced=quick))
    hz = np.rint(s * float(params.Omega_s1) / (2 * np.pi)).astype(int)
    methods = _methods(with_split)
    compile_totals = common.compile_event_totals()
    out = dict(
        machine=common.machine(),
        versions=common.versions(),
        date=common.now(),
        quick=quick,
        repeat=repeat,
        with_split=with_split,
        protocol=dict(
            n_rev=N_REV, n_keep=N_KEEP, speeds=len(s), hz=[int(hz[0]), int(hz[-1])]
        ),
        methods={k: m.to_dict() for k, m in methods.items()},
        xla_flags=os.environ.get("XLA_FLAGS", ""),
        models={},
    )
    t0 = time.perf_counter()
    with _Counts() as counts:
        for model in MODELS:
            out["models"][model] = _model_run(
                rj, counts, params, s, hz, model, methods, repeat, compile_totals
            )
    out["total_s"] = time.perf_counter() - t0
    out["machine_after"] = common.machine()["load_average_1_5_15min"]
    return out


def _log(model, name, what, wall, st) -> None:
    print(
        f"[{model} {name} {what}] {wall:.2f} s, {int(st['accepted'].sum())} accepted,"
        f" {int(st['rejected'].sum())} rejected, {st['iterations']} iterations",
        file=sys.stderr,
        flush=True,
    )


def _fmt(v, spec) -> str:
    return "-" if v is None else format(v, spec)


def markdown(r: dict) -> str:
    m = r["machine"]
    grid = "every 10th Hz (--quick)" if r["quick"] else "1 Hz steps"
    p = r["protocol"]
    lines = [
        "# Adaptive steps cut at the contact switch (`AdaptiveStep(events=...)`)",
        "",
        f"{r['date']}; {m['cpu']}, {m['cpus']} CPUs, {m['platform']}; load "
        f"(1, 5, 15 min) {_load(m['load_average_1_5_15min'])} before, "
        f"{_load(r['machine_after'])} after. Figure 3 grid: {p['speeds']} speeds "
        f"{p['hz'][0]}..{p['hz'][1]} Hz in {grid}, {p['n_rev']} revolutions from "
        f"rest, {p['n_keep']} kept. One process, `XLA_FLAGS={r['xla_flags']}`, "
        f"no persistent compilation cache. Run = best of {r['repeat']} call(s) "
        "after the first (methods alternating); first call = trace, compile and "
        "run (compile = JAX's backend-compile events).",
        "",
        "`plain` = `AdaptiveStep()`; `events` = `AdaptiveStep(events=True)` as "
        "the library builds it (the try stops at the crossing); `events_split` = "
        "the same pair in `Switching(stop=False)` (benchmark-local, the library's "
        "`events=True` before: the crossing try is split at the crossing and goes "
        "on to its end).",
        "",
        "## Cost",
        "",
    ]
    cost_header = [
        "model",
        "method",
        "run s",
        "best CPU s",
        "first call s (compile s)",
        "accepted",
        "rejected",
        "rejected %",
        "loop iterations",
        "µs / iteration",
        "rejected / rev, mean over all speeds",
        "rejected / rev at sample-touching speeds / the others (mean)",
        "rejected vs plain per speed (median)",
    ]
    body = []
    for model, mr in r["models"].items():
        for name, row in mr["methods"].items():
            rp = row["rejected_per_rev"]
            body.append(
                [
                    model,
                    name,
                    f"{row['run_s']:.2f}",
                    f"{row['run_cpu_s']:.1f}",
                    f"{row['first_s']:.1f} ({row['compile_s']:.1f})",
                    f"{row['accepted']:,}",
                    f"{row['rejected']:,}",
                    f"{100 * row['rejected_fraction']:.1f}",
                    f"{row['iterations']:,}",
                    f"{row['us_per_iteration']:.1f}",
                    _fmt(rp["all"]["mean"], ".2f"),
                    f"{_fmt(rp['samples_touching']['mean'], '.2f')} / "
                    f"{_fmt(rp['orbit_touching_not_at_samples']['mean'], '.2f')}",
                    _fmt(row["rejected_over_plain_per_speed"]["median"], ".2f"),
                ]
            )
    lines += [common.table(cost_header, body), ""]
    for model, mr in r["models"].items():
        lines.append(
            f"* {model}: the orbit reaches r >= R0 at {mr['orbit_touching_speeds']} "
            f"of {p['speeds']} speeds (orbits at 64 instants per kept revolution), "
            f"the kept samples at {mr['samples_touching_speeds']}."
        )
    lines += ["", "## Results", ""]
    res_header = [
        "model",
        "method",
        "periodic speeds (1e-3 / 1e-5)",
        "repeat residual at periodic speeds (median)",
        "max error vs reference at gate speeds",
        "distinct count changed vs plain",
        "max / median diff vs plain at periodic speeds (phase-aligned)",
        "failed",
    ]
    body = []
    for model, mr in r["models"].items():
        for name, row in mr["methods"].items():
            own, cmp = row["results"], row.get("against_plain", {})
            body.append(
                [
                    model,
                    name,
                    f"{own['periodic_1e_3']} / {own['periodic_1e_5']}",
                    _fmt(own["repeat_residual_periodic"]["median"], ".1e"),
                    _fmt(own["max_error_vs_reference"], ".1e"),
                    str(cmp.get("distinct_count_changed", "-")),
                    f"{_fmt(cmp.get('max_rel_diff_periodic'), '.1e')} / "
                    f"{_fmt(cmp.get('median_rel_diff_periodic'), '.1e')}"
                    if cmp
                    else "-",
                    str(own["failed"]),
                ]
            )
    lines += [common.table(res_header, body), ""]
    for model, mr in r["models"].items():
        for name, row in mr["methods"].items():
            c = row.get("against_plain")
            if c is None:
                continue
            desc = ", ".join(
                f"{d['hz']} Hz {d['plain']}->{d['this']}" for d in c["changed"]
            )
            phase = ", ".join(f"{h} Hz" for h in c["other_phase_hz"]) or "no speed"
            raw = _fmt(c["max_rel_diff_periodic_raw"], ".1e")
            lines.append(
                f"* {model}, {name}: distinct counts changed at {desc or 'no speed'}; "
                f"periodic in both (same period) {c['periodic_both_same_period']}, "
                f"worst at {c['worst_hz']} Hz; the same cycle at another phase "
                f"(raw difference > 1e-3, shifted <= 1e-3) at {phase} (largest "
                f"raw difference {raw}); bit-identical speeds "
                f"{c['identical_speeds']}; counts and samples repeatable over "
                f"calls: {row['repeatable']}"
            )
    lines += [
        "",
        "Speeds whose regime (period k <= 12 by the distinct count, or many "
        "values) differs between the methods, and the converged reference's "
        "count there (the highest speeds first, at most "
        f"{MAX_ARBITRATED} per model):",
        "",
    ]
    for model, mr in r["models"].items():
        a = mr["regime_changes"]
        names = list(mr["methods"])
        agree = ", ".join(f"{k} {a['agree_with_reference'][k]}" for k in names)
        detail = "; ".join(
            f"{d['hz']} Hz "
            + "/".join(str(d[k]) for k in names)
            + f" (ref {d['reference']})"
            for d in a["speeds"]
        )
        lines.append(
            f"* {model}: {a['speeds_changed']} speeds, {a['arbitrated']} run with "
            f"the reference; agreeing with it: {agree}. Counts "
            f"{'/'.join(names)}: {detail or '-'}"
        )
    lines += [
        "",
        "Gate speeds (reference `Reference(rtol=atol=1e-11)`, periodic there): "
        + "; ".join(
            f"{model}: "
            + ", ".join(
                f"{h} Hz (period {q})"
                for h, q in zip(
                    mr["gate_hz"], mr["gate_reference_periods"], strict=True
                )
            )
            for model, mr in r["models"].items()
        )
        + ". Periodic: `_common.period_of` to 1e-3 (or 1e-5) of the amplitude; "
        "repeat residual = max |u[k+p] - u[k]| / amplitude at the period p; "
        "differences = `_common.sample_error` (x, y over the plain run's "
        "amplitude), smallest over shifts of the samples by less than the period.",
    ]
    quick = (" --quick" if r["quick"] else "") + (
        "" if r.get("with_split", True) else " --no-split"
    )
    lines += [
        "",
        f"Command: `python -m benchmarks.bench_events --repeat {r['repeat']}{quick}`"
        f" ({r['total_s']:.0f} s in all)",
        "",
    ]
    return "\n".join(lines)


def _load(v) -> str:
    return "-" if v is None else ", ".join(f"{x:.1f}" for x in v)


def _write_atomically(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write(r: dict, out_dir: Path, name: str) -> Path:
    path = out_dir / f"{name}.json"
    _write_atomically(
        path, json.dumps(r, indent=2, default=common._json_default) + "\n"
    )
    _write_atomically(out_dir / f"{name}.md", markdown(r))
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1, help="timed calls after the first")
    ap.add_argument("--quick", action="store_true", help="every 10th Hz (smoke run)")
    ap.add_argument(
        "--no-split", action="store_true", help="skip the Switching(stop=False) variant"
    )
    ap.add_argument("--out", type=Path, default=common.RESULTS, help="results folder")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    r = run(args.repeat, args.quick, not args.no_split)
    path = write(r, args.out, "events_quick" if args.quick else "events")
    print(markdown(r))
    print(f"wrote {path} and {path.with_suffix('.md')}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
