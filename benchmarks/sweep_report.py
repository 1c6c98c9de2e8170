"""The Figure 3 sweep benchmark's report: the Markdown section of RESULTS.md.

`markdown(result)` renders a result dict (as `bench_sweep` writes it to
`benchmarks/results/sweep.json`). Every table is data: a list of row dicts
and a list of column specs `(header, cell)`, where `cell` is a row key or a
function of the row; `render(columns, rows)` turns them into Markdown.
Contenders absent from a result (older files) are left out of the tables.

Rebuild the Markdown from a JSON file (the analysis is redone from the raw
parts, so older files get the newer derived fields too):

    python -m benchmarks.sweep_report benchmarks/results/sweep.json [OUT.md]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from benchmarks import _common as common
from benchmarks.sweep_analysis import analyse, is_full_protocol
from benchmarks.sweep_workload import (
    ACCURACY_BAR,
    MODELS,
    PAPER_N_KEEP,
    PAPER_N_REV,
    RTOL_LADDER,
    total_steps,
)

VERDICTS = {True: "yes", False: "**NO**", None: "not judged"}

#: the numba adaptive contenders, with their labels
DP5_VARIANTS = (
    ("numba_dp5", "numba DP5 adaptive"),
    ("numba_dp5_prange", "numba DP5 adaptive, prange"),
)


def render(columns, rows) -> str:
    """A Markdown table from column specs `(header, key or row -> str)` and rows."""

    def cell(get, row):
        return get(row) if callable(get) else row.get(get, "")

    return common.table(
        [h for h, _ in columns], [[cell(g, r) for _, g in columns] for r in rows]
    )


def fmt_s(x) -> str:
    """Seconds, 3 significant digits below 100 s."""
    return f"{x:.3g} s" if x < 100 else f"{x:.0f} s"


def _e(x) -> str:
    return "" if x is None else f"{x:.1e}"


# ---------------------------------------------------------------------------
# per try, against the machine's peak


def _try_rows(r: dict) -> list[dict]:
    """(contender, model, tries, wall s, threads, flops per try) of each run
    whose tries are known."""
    parts, rows = r["parts"], []
    sw = parts.get("rubjax_sweep", {}).get("result", {})
    flops = sw.get("flops")
    if not flops:
        return rows
    adaptive = sw.get("method") == "adaptive"
    for m in MODELS:
        d = sw["models"][m]
        if "tries" in d:
            rows.append(
                dict(
                    contender="rubjax.sweep (run only)", model=m, tries=d["tries"],
                    wall=d["second"]["wall_s"], threads=len(sw["devices"]),
                    flops=flops[m]["tsit5_try" if adaptive else "rk4_step"],
                )
            )  # fmt: skip
    nb = parts.get("numba", {}).get("result")
    for m in MODELS if nb else ():
        rows.append(
            dict(
                contender="numba RK4", model=m, tries=total_steps(r["spec"]),
                wall=nb["models"][m]["run_s"], threads=1, flops=flops[m]["rk4_step"],
            )
        )  # fmt: skip
    for name, label in DP5_VARIANTS:
        res = parts.get(name, {}).get("result")
        for m in MODELS if res else ():
            d = res["models"][m]
            rows.append(
                dict(
                    contender=label, model=m, tries=d["accepted"] + d["rejected"],
                    wall=d["run_s"], threads=res["threads"],
                    flops=flops[m]["dopri5_try"],
                )
            )  # fmt: skip
    return rows


def section_per_try(r: dict) -> list[str]:
    rows = _try_rows(r)
    peak = r.get("machine", {}).get("peak") or {}
    if not rows or not peak.get("gflops"):
        return []
    out = []
    for row in rows:
        rate = row["tries"] * row["flops"] / row["wall"] / 1e9
        core_peak = peak["gflops"] / peak["cores"]
        out.append(
            dict(
                row,
                tries=f"{row['tries']:,}",
                wall=f"{row['wall']:.2f}",
                ns=f"{1e9 * row['wall'] / row['tries']:.0f}",
                core_ns=f"{1e9 * row['wall'] * row['threads'] / row['tries']:.0f}",
                flops=f"{row['flops']:.0f}",
                rate=f"{rate:.2f}",
                machine=f"{100 * rate / peak['gflops']:.2f} %",
                cores=f"{100 * rate / (core_peak * row['threads']):.2f} %",
            )
        )
    columns = [
        ("contender", "contender"), ("model", "model"), ("tries", "tries"),
        ("run s", "wall"), ("threads", "threads"), ("ns / try", "ns"),
        ("core-ns / try", "core_ns"), ("flops / try", "flops"),
        ("GFLOP/s", "rate"), ("of the machine's peak", "machine"),
        ("of the cores used", "cores"),
    ]  # fmt: skip
    return [
        "",
        "### Per try, against the machine's peak",
        "",
        f"Peak: {peak['cores']} cores x {peak['mhz']:.0f} MHz x "
        f"{peak['flops_per_cycle']} float64 flops per cycle = "
        f"{peak['gflops']:.0f} GFLOP/s (`benchmarks._common.peak_gflops`: the "
        "listed clock, two FMA units; an estimate). Flops per try: XLA's count "
        "for rubjax's vector field (`sweep_contenders.try_flops`: a Tsit5 or "
        "Dopri5 try, or an RK4 step), used for every contender, since all of "
        "them evaluate the same equations. A try is an accepted step or a "
        "rejected one; an RK4 step is one try.",
        "",
        render(columns, out),
    ]


# ---------------------------------------------------------------------------
# workload and accuracy


def section_workload(r: dict) -> list[str]:
    cfg, spec = r["config"], r["spec"]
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
    return lines


def _accuracy_rows(r: dict, names: list[str], has_ivp: bool) -> list[dict]:
    spec, an = r["spec"], r["analysis"]
    ref = r["parts"]["reference"]["result"]
    rows = []
    for m in MODELS:
        for i in spec["acc_idx"]:
            k = f"{m}/{i}"
            mark = "" if i in spec["gate"] else "*"
            row = dict(
                model=m,
                s=f"{spec['s'][i]:.4f}",
                period=str(ref[k]["period"] or "-") + mark,
                ivp=_e(ref[k].get("ivp_1e-12_error")),
            )
            row.update({c: f"{an['accuracy'][c]['errors'][k]:.1e}" for c in names})
            rows.append(row)
    acc = an["accuracy"]
    rows.append(
        dict(model="worst gated", **{c: f"{acc[c]['worst']:.1e}" for c in names})
    )
    rows.append(
        dict(model="meets the bar", **{c: VERDICTS[acc[c]["ok"]] for c in names})
    )
    return rows


def _tolerances_note(r: dict) -> str:
    parts = r["parts"]
    chosen = [
        f"solve_ivp DOP853 rtol {parts['ivp']['result']['rtol']:.0e}",
        f"diffrax Tsit5 rtol {parts['diffrax']['result']['rtol']:.0e}",
    ]
    if "numba_dp5" in parts:
        chosen.append(f"numba DP5 rtol {parts['numba_dp5']['result']['rtol']:.0e}")
    if "numba_dp5_prange" in parts:
        rt = parts["numba_dp5_prange"]["result"]["rtol"]
        chosen.append(f"numba DP5 prange rtol {rt:.0e}")
    return (
        "`*`: not gated (reference not periodic there; `-`: no period <= 12). "
        "Tolerances chosen by the "
        f"ladder {', '.join(f'{x:.0e}' for x in RTOL_LADDER)} (loosest passing): "
        + ", ".join(chosen)
        + " (atol = rtol x typical size of each state component)."
    )


def section_accuracy(r: dict) -> list[str]:
    spec, an = r["spec"], r["analysis"]
    ref = r["parts"]["reference"]["result"]
    keys = [f"{m}/{i}" for m in MODELS for i in spec["acc_idx"]]
    names = list(an["accuracy"])
    has_ivp = any("ivp_1e-12_error" in ref[k] for k in keys)
    columns = [("model", "model"), ("s", "s"), ("ref. period", "period")]
    if has_ivp:
        columns.append(("ref. vs solve_ivp 1e-12", "ivp"))
    columns += [(c, c) for c in names]
    intro = (
        "Reference: rubjax `Reference(Dopri8, rtol=atol=1e-11)`. Error = max |(x, y) - "
        "reference| over the kept samples / max radius of the reference samples. "
        f"Bar: {ACCURACY_BAR:g} at the periodic points (period marked)."
    )
    if not spec["gate_periodic"]:
        intro += (
            " No accuracy point was verified periodic at this n_rev, so the "
            "accuracy is reported but not judged (the tolerance ladder compared the "
            "same transient trajectory at every point)."
        )
    return [
        "",
        "### Accuracy (timings count only where the bar is met)",
        "",
        intro,
        "",
        render(columns, _accuracy_rows(r, names, has_ivp)),
        "",
        _tolerances_note(r),
    ]


# ---------------------------------------------------------------------------
# wall time


def _wall_rows_rubjax(r: dict) -> list[dict]:
    h, parts = r["analysis"]["headline"], r["parts"]
    sweep_note = f"compile {h['rubjax_sweep_compile_s']:.1f} s (JAX compile events)"
    method = parts["rubjax_sweep"]["result"].get("method")
    if method:
        sweep_note += f"; method {method!r}"
    return [
        dict(
            contender="rubjax figure3 (whole process)",
            time=fmt_s(h["rubjax_figure3_wall_s"]),
            rss=f"{h['rubjax_figure3_peak_rss_mib']:.0f}",
            how="measured",
            notes=f"`{parts['cli']['command']}` (also writes figure3.npz, 2 PNGs, 8 "
            "dense orbit runs), empty compilation cache",
        ),
        dict(
            contender="rubjax figure3, repeated (warm compilation cache)",
            time=fmt_s(h["rubjax_figure3_warm_wall_s"]),
            how="measured",
            notes="the same command again: compiled programs come from the "
            "persistent cache",
        ),
        dict(
            contender="rubjax.sweep, first calls (compile + run)",
            time=fmt_s(h["rubjax_sweep_first_calls_s"]),
            rss=f"{parts['rubjax_sweep']['peak_rss_mib']:.0f}",
            how="measured",
            notes=sweep_note,
        ),
        dict(
            contender="rubjax.sweep, second calls (run only)",
            time=fmt_s(h["rubjax_sweep_second_calls_s"]),
            how="measured",
            notes="same sweeps, compiled program reused",
        ),
    ]


def _wall_rows_numba(r: dict) -> list[dict]:
    h = r["analysis"]["headline"]
    rows = [
        dict(
            contender="numba RK4, 1 thread (compile + run)",
            time=fmt_s(h["numba_compile_plus_run_s"]),
            rss=f"{h['numba_peak_rss_mib']:.0f}",
            how="measured",
            notes=f"compile {h['numba_compile_s']:.2f} s, run {h['numba_run_s']:.1f} "
            f"s; process {h['numba_process_wall_s']:.1f} s",
        )
    ]
    for name, label in DP5_VARIANTS:
        if f"{name}_run_s" not in h:
            continue
        threads = h[f"{name}_threads"]
        rows.append(
            dict(
                contender=f"{label} ({threads} thread{'s' * (threads > 1)}, "
                "compile + run)",
                time=fmt_s(h[f"{name}_compile_plus_run_s"]),
                rss=f"{h[f'{name}_peak_rss_mib']:.0f}",
                how="measured",
                notes=f"compile {h[f'{name}_compile_s']:.2f} s, run "
                f"{h[f'{name}_run_s']:.1f} s; rtol {h[f'{name}_rtol']:.0e}; process "
                f"{h[f'{name}_process_wall_s']:.1f} s",
            )
        )
    return rows


def _wall_rows_others(r: dict) -> list[dict]:
    h, parts = r["analysis"]["headline"], r["parts"]
    return [
        dict(
            contender="diffrax Tsit5 vmap (compile + run)",
            time=fmt_s(h["diffrax_total_s"]),
            rss=f"{parts['diffrax']['peak_rss_mib']:.0f}",
            how="measured" if "measured" in h["diffrax_how"] else "extrapolated",
            notes=h["diffrax_how"],
        ),
        dict(
            contender="solve_ivp DOP853 loop",
            time=fmt_s(h["solve_ivp_total_s"]),
            rss=f"{parts['ivp']['peak_rss_mib']:.0f}",
            how="**extrapolated**",
            notes=h["solve_ivp_how"],
        ),
    ]


WALL_COLUMNS = [
    ("contender", "contender"),
    ("time", "time"),
    ("peak RSS MiB", "rss"),
    ("how", "how"),
    ("notes", "notes"),
]


def _per_model_rows(r: dict) -> list[dict]:
    spec, parts, h = r["spec"], r["parts"], r["analysis"]["headline"]
    sw = parts["rubjax_sweep"]["result"]["models"]
    nb = parts["numba"]["result"]["models"]
    dx = parts["diffrax"]["result"]["runs"]
    rows = []
    for m in MODELS:
        dxm = dx.get(f"full/{m}") or dx[f"subset/{m}"]
        first = sw[m]["first"]
        rows.append(
            dict(
                model=m,
                first=f"{first['wall_s']:.2f} ({first['compile_s']:.2f} compile)",
                second=f"{sw[m]['second']['wall_s']:.2f}",
                ns=f"{1e9 * sw[m]['second']['run_s'] / total_steps(spec):.0f}",
                numba=f"{nb[m]['run_s']:.2f}",
                numba_ns=f"{nb[m]['ns_per_point_step']:.0f}",
                diffrax=f"{dxm['wall_s']:.1f} ({dxm['points']} speeds, "
                f"{dxm['compile_s']:.1f} compile, max {dxm['max_steps']:,} steps/lane)",
                ivp=f"{h['solve_ivp_per_model_s'][m]:.0f} (extrap.)",
            )
        )
    return rows


PER_MODEL_COLUMNS = [
    ("model", "model"),
    ("rubjax.sweep 1st s", "first"),
    ("2nd s", "second"),
    ("ns/point-step", "ns"),
    ("numba s", "numba"),
    ("numba ns/point-step", "numba_ns"),
    ("diffrax s", "diffrax"),
    ("solve_ivp s", "ivp"),
]


def _dp5_rows(r: dict) -> list[dict]:
    rows = []
    for name, label in DP5_VARIANTS:
        if name not in r["parts"]:
            continue
        res = r["parts"][name]["result"]
        for m in MODELS:
            d = res["models"][m]
            c = d["costliest"]
            tries = d["accepted"] + d["rejected"]
            rows.append(
                dict(
                    variant=label,
                    threads=str(res["threads"]),
                    model=m,
                    rtol=f"{res['rtol']:.0e}",
                    run=f"{d['run_s']:.2f}",
                    accepted=f"{d['accepted']:,}",
                    rejected=f"{d['rejected']:,} ({100 * d['rejected'] / tries:.0f} %)",
                    costliest=f"s = {c['s']:.4f}: "
                    f"{c['accepted']:,} + {c['rejected']:,}",
                    ns=f"{d['ns_per_try']:.0f}",
                    failed=str(d["n_failed"]),
                )
            )
    return rows


DP5_COLUMNS = [
    ("variant", "variant"),
    ("threads", "threads"),
    ("model", "model"),
    ("rtol", "rtol"),
    ("run s", "run"),
    ("accepted steps", "accepted"),
    ("rejected tries", "rejected"),
    ("costliest point: accepted + rejected", "costliest"),
    ("ns / try", "ns"),
    ("failed points", "failed"),
]


def _dp5_section(r: dict) -> list[str]:
    rows = _dp5_rows(r)
    if not rows:
        return []
    res = next(r["parts"][n]["result"] for n, _ in DP5_VARIANTS if n in r["parts"])
    ctl = res["controller"]
    return [
        "",
        "Numba adaptive Dormand-Prince 5(4) (`baselines.poincare_numba_dp5_grid`): "
        "FSAL, every step clipped to end exactly on t = mT (no interpolation), "
        f"controller {ctl['kind']}, safety {ctl['safety']:g}, factor "
        f"{ctl['factor_min']:g}..{ctl['factor_max']:g}; error norm {ctl['norm']}. "
        "Steps over the whole grid, per model:",
        "",
        render(DP5_COLUMNS, rows),
    ]


def section_wall(r: dict) -> list[str]:
    rows = _wall_rows_rubjax(r) + _wall_rows_numba(r) + _wall_rows_others(r)
    return [
        "",
        "### Wall time, both models, whole grid",
        "",
        render(WALL_COLUMNS, rows),
        "",
        "Per model:",
        "",
        render(PER_MODEL_COLUMNS, _per_model_rows(r)),
        *_dp5_section(r),
    ]


# ---------------------------------------------------------------------------
# targets and ratios


def _verdict(t: dict) -> str:
    if t["met"]:
        v = "met"
    elif t["valid"] is False:
        v = "**does not count** (accuracy bar failed)"
    else:
        v = "**not met**"
    return v + (" (accuracy not judged)" if t["valid"] is None else "")


TARGET_COLUMNS = [
    ("target", "name"),
    ("measured", lambda t: f"{t['value']:.3g} {t['unit']}"),
    ("bar", lambda t: f"{t['op']} {t['bar']:g}"),
    ("verdict", _verdict),
    ("value / bar", lambda t: f"{t['margin']:.3g}x the bar"),
    ("notes", "note"),
]


def _other_ratios(r: dict) -> list[str]:
    h, parts = r["analysis"]["headline"], r["parts"]
    n_dev = len(parts["rubjax_sweep"]["result"]["devices"])
    out = [
        f"rubjax.sweep (both models, first calls) / numba compile + run: "
        f"{h['rubjax_sweep_first_calls_s'] / h['numba_compile_plus_run_s']:.2f}x",
        f"rubjax.sweep run only / numba run only: "
        f"{h['rubjax_sweep_second_calls_s'] / h['numba_run_s']:.2f}x "
        f"(rubjax on {n_dev} XLA host devices, numba on one thread)",
        f"rubjax figure3 process / numba process: "
        f"{h['rubjax_figure3_wall_s'] / h['numba_process_wall_s']:.2f}x",
        f"rubjax figure3 repeated (warm cache) / numba compile + run: "
        f"{h['rubjax_figure3_warm_wall_s'] / h['numba_compile_plus_run_s']:.2f}x",
    ]
    if "numba_dp5_run_s" in h:
        out.append(
            "rubjax.sweep run only / numba DP5 1 thread run only: "
            f"{h['rubjax_sweep_second_calls_s'] / h['numba_dp5_run_s']:.2f}x"
        )
        out.append(
            "rubjax figure3 process / numba DP5 1 thread compile + run: "
            f"{h['rubjax_figure3_wall_s'] / h['numba_dp5_compile_plus_run_s']:.2f}x"
        )
    if "numba_dp5_prange_run_s" in h:
        total = h["numba_dp5_prange_compile_plus_run_s"]
        out.append(
            "rubjax figure3 process / numba DP5 prange compile + run: "
            f"{h['rubjax_figure3_wall_s'] / total:.2f}x"
        )
    return out


def section_targets(r: dict) -> list[str]:
    return [
        "",
        "### Targets (ratios from this one run)",
        "",
        render(TARGET_COLUMNS, r["analysis"]["targets"]),
        "",
        "Other ratios: " + "; ".join(_other_ratios(r)) + ".",
    ]


# ---------------------------------------------------------------------------
# scaling and the 2-D map


def _opt2(x) -> str:
    return "" if x is None else f"{x:.2f}"


SCALING_COLUMNS = [
    ("speeds", "points"),
    ("n_rev", "n_rev"),
    ("point-steps", lambda row: f"{row['steps']:,}"),
    ("compile s", lambda row: _opt2(row["compile_s"])),
    ("run s", lambda row: f"{row['run_s']:.2f}"),
    ("ms / point-rev", lambda row: f"{row['ms_per_point_rev']:.3f}"),
    ("ns / point-step", lambda row: f"{row['ns_per_point_step']:.0f}"),
]


def section_scaling(r: dict) -> list[str]:
    rows = sorted(
        r["parts"]["rubjax_sweep"]["result"]["scaling"],
        key=lambda x: (x["n_rev"], x["points"]),
    )
    return [
        "",
        "### Compile vs run, and scaling (torsional, rubjax.sweep)",
        "",
        render(SCALING_COLUMNS, rows),
        "",
        "Linear scaling shows as a constant ns / point-step down the table (ms / "
        "point-rev also depends on the mix of speeds: low speeds need more steps per "
        "revolution). The full-grid row's run time is the second call above "
        "(compile already done).",
    ]


def _map_protocol_text(mp: dict) -> tuple[str, str]:
    """(how it was run, the closing sentence) of the map section."""
    mr = mp["result"]
    if is_full_protocol(mr):
        return (
            f"**run at the full protocol, {mr['n_rev']} revolutions** (last "
            f"{mr['n_keep']} kept), measured",
            "",
        )
    full_est = mr["compile_s"] + mr["run_s"] * PAPER_N_REV / mr["n_rev"]
    return (
        f"**run at a reduced {mr['n_rev']} revolutions** (last {mr['n_keep']} "
        f"kept), not the {PAPER_N_REV} of the paper's protocol",
        f" Full protocol ({PAPER_N_REV} revolutions, {PAPER_N_KEEP} kept) "
        "estimated from the measured cost per revolution: "
        f"{full_est:.0f} s ({full_est / 60:.1f} min); its samples array would be "
        f"{mr['samples_mib'] * PAPER_N_KEEP / mr['n_keep']:.0f} MiB.",
    )


def section_map(r: dict) -> list[str]:
    mp = r["parts"]["map"]
    mr = mp["result"]
    pts = mr["shape"][0] * mr["shape"][1]
    how, closing = _map_protocol_text(mp)
    return [
        "",
        "### 2-D map: speeds x RTS (torsional)",
        "",
        f"{mr['shape'][0]} speeds (s = {mr['s_range'][0]:.3f}.."
        f"{mr['s_range'][1]:.3f}) x {mr['shape'][1]} RTS values "
        f"({mr['rts_range'][0]}..{mr['rts_range'][1]}) = {pts:,} points, "
        f"{how}. Command: `{mp['command']}` (progress printed while it runs).",
        "",
        f"Wall {mr['wall_s']:.1f} s (compile {mr['compile_s']:.1f} s, run "
        f"{mr['run_s']:.1f} s); {pts / mr['wall_s']:.0f} points/s at {mr['n_rev']} "
        f"revolutions; {1e9 * mr['run_s'] / mr['steps']:.0f} ns per point-step; "
        f"peak RSS {mp['peak_rss_mib']:.0f} MiB (samples array "
        f"{mr['samples_mib']:.1f} MiB); {mr['n_failed']} failed points." + closing,
    ]


SECTIONS = (
    section_workload,
    section_accuracy,
    section_wall,
    section_per_try,
    section_targets,
    section_scaling,
    section_map,
)


def markdown(r: dict) -> str:
    """The Markdown section of RESULTS.md for this bench."""
    lines = []
    for section in SECTIONS:
        lines += section(r)
    return "\n".join(lines) + "\n"


def rebuild(path, out=None, reanalyse: bool = True) -> str:
    """Markdown from a saved result JSON (redoing the analysis by default)."""
    r = json.loads(Path(path).read_text())
    if reanalyse:
        r["analysis"] = analyse(r["config"], r["spec"], r["parts"])
    md = markdown(r)
    if out is not None:
        Path(out).write_text(md)
    return md


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or len(argv) > 2:
        print(__doc__.strip().splitlines()[-1].strip(), file=sys.stderr)
        return 2
    md = rebuild(argv[0], argv[1] if len(argv) > 1 else None)
    if len(argv) == 1:
        print(md, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
