"""Where the first call's time goes: import, tracing, lowering, compiling, running.

Every CLI call and every new notebook kernel is a fresh process. This bench
times, in fresh processes, a bare `import rubjax`, a `rubjax.sweep` of 10
speeds (first call against a second, run-only call in the same process, with
JAX's own compile events splitting the difference into tracing, lowering,
XLA compilation and persistent-cache retrieval), and the whole
`rubjax identify --synthetic --json` process — each with an empty and then a
filled persistent compilation cache.

Bars (issue 14): a warm-cache `rubjax identify --synthetic --json` process
takes at most twice a bare `import rubjax`; a cold-process `rubjax.sweep` of
10 speeds adds at most 3 s beyond its run time.

    python -m benchmarks.bench_first_call     # writes results/first_call.json, .md
    python -m benchmarks.bench_first_call --before /tmp/before   # and an older rubjax
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time

from benchmarks import _common as common

SWEEP_SPEEDS = 10


def _sweep_call():
    import numpy as np

    import rubjax as rj

    s = np.linspace(0.5, 3.5, SWEEP_SPEEDS)
    rj.sweep(over={"s": s}, n_rev=100, n_keep=10, progress=False)


def _figure3_call():
    from rubjax import figures

    with tempfile.TemporaryDirectory() as out:
        figures.figure3(out, reduced=True, progress=False)


#: what a worker process times: its call, made twice
WORKERS = {"sweep": _sweep_call, "figure3": _figure3_call}


def worker(kind: str) -> dict:
    """Run in a fresh process: import, first call, second call, compile events."""
    t0 = time.perf_counter()
    totals = common.compile_event_totals()
    import rubjax  # noqa: F401

    t1 = time.perf_counter()
    WORKERS[kind]()
    t2 = time.perf_counter()
    first_events = dict(totals)
    WORKERS[kind]()
    t3 = time.perf_counter()
    return dict(
        import_s=t1 - t0,
        first_s=t2 - t1,
        second_s=t3 - t2,
        overhead_s=(t2 - t1) - (t3 - t2),
        events=first_events,
    )


IDENTIFY = ["-m", "rubjax", "identify", "--synthetic", "--json", "--quiet"]


def _fresh(args: list[str], cache: str, source: str | None = None) -> dict:
    """A fresh process; `source`: run it in another checkout of rubjax."""
    return common.measure_process(
        [common.PYTHON, *args],
        env={"RUBJAX_CACHE_DIR": cache},
        timeout=600,
        cwd=source,
    )


def _revision(source: str) -> str:
    done = subprocess.run(
        ["git", "-C", source, "rev-parse", "--short", "HEAD"],
        capture_output=True,
        text=True,
    )
    return done.stdout.strip() or source


def run(before: str | None = None) -> dict:
    out = {"machine": common.machine(), "versions": common.versions()}
    out["date"] = common.now()
    out["before"] = _revision(before) if before else None
    rows = []
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as old:
        for state in ("empty", "filled", "filled"):
            bare = _fresh(["-c", "import rubjax"], cache)
            sweep, fig3 = (
                _fresh(["-m", "benchmarks.bench_first_call", "--worker", kind], cache)
                for kind in ("sweep", "figure3")
            )
            ident = _fresh(IDENTIFY, cache)
            row = dict(
                cache=state,
                import_s=bare["wall_s"],
                sweep=json.loads(sweep["stdout"].strip().splitlines()[-1]),
                sweep_process_s=sweep["wall_s"],
                figure3=json.loads(fig3["stdout"].strip().splitlines()[-1]),
                figure3_process_s=fig3["wall_s"],
                identify_process_s=ident["wall_s"],
                identify_rc=ident["returncode"],
                identify_fit=json.loads(ident["stdout"]),
            )
            if before:
                # The same command on the earlier checkout, with a cache of
                # its own that fills the same way.
                earlier = _fresh(IDENTIFY, old, before)
                row["identify_before_s"] = earlier["wall_s"]
                row["identify_before_fit"] = json.loads(earlier["stdout"])
            rows.append(row)
    out["rows"] = rows
    warm = rows[-1]
    out["bars"] = dict(
        identify_over_import=warm["identify_process_s"] / warm["import_s"],
        identify_bar=2.0,
        sweep_overhead_s=warm["sweep"]["overhead_s"],
        sweep_overhead_bar_s=3.0,
    )
    return out


def _figure3_table(rows) -> str:
    """The reduced figure3 call, first against second, split like the sweep's."""
    lines = [
        "",
        "`rubjax.figures.figure3(reduced=True)` (41 speeds per model, both "
        "models, PNGs), first and second call in one fresh process:",
        "",
        "| cache | first s | second s | overhead s | trace s | lower s "
        "| XLA compile s | cache read s | programs | process s |",
        "| --- " * 10 + "|",
    ]
    for row in rows:
        f, ev = row["figure3"], row["figure3"]["events"]
        cells = [
            row["cache"],
            *(f"{f[k]:.2f}" for k in ("first_s", "second_s", "overhead_s")),
            *(
                f"{ev[k]:.2f}"
                for k in ("trace_s", "lower_s", "compile_s", "cache_read_s")
            ),
            str(ev["programs"]),
            f"{row['figure3_process_s']:.2f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def markdown(r: dict) -> str:
    head = (
        "| cache | import rubjax s | sweep first s | sweep second s | overhead s "
        "| trace s | lower s | XLA compile s | cache read s | programs "
        "| identify process s |"
        + (f" identify process s, {r['before']} |" if r.get("before") else "")
        + "\n"
        + "| --- " * (12 if r.get("before") else 11)
        + "|\n"
    )
    lines = []
    for row in r["rows"]:
        sw, ev = row["sweep"], row["sweep"]["events"]
        cells = [
            row["cache"],
            f"{row['import_s']:.2f}",
            f"{sw['first_s']:.2f}",
            f"{sw['second_s']:.2f}",
            f"{sw['overhead_s']:.2f}",
            f"{ev['trace_s']:.2f}",
            f"{ev['lower_s']:.2f}",
            f"{ev['compile_s']:.2f}",
            f"{ev['cache_read_s']:.2f}",
            str(ev["programs"]),
            f"{row['identify_process_s']:.2f}",
        ]
        if "identify_before_s" in row:
            cells.append(f"{row['identify_before_s']:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    b = r["bars"]
    verdict = (
        f"\nBars, from the last (filled-cache) row: identify process / bare import = "
        f"{b['identify_over_import']:.2f} (bar <= {b['identify_bar']:g}); sweep of "
        f"{SWEEP_SPEEDS} speeds adds {b['sweep_overhead_s']:.2f} s to its run time "
        f"(bar <= {b['sweep_overhead_bar_s']:g} s).\n"
    )
    last = r["rows"][-1]
    if "identify_before_s" in last:
        now, then = last["identify_fit"], last["identify_before_fit"]
        diff = max(abs(now[k] - then[k]) / abs(then[k]) for k in ("mu", "beta"))
        verdict += (
            f"The same command on {r['before']}: {last['identify_before_s']:.2f} s "
            f"({last['identify_before_s'] / last['import_s']:.2f}x the bare import); "
            f"fitted mu and beta agree to {diff:.1e} relative, "
            f"in {now['iterations']} and {then['iterations']} iterations.\n"
        )
    if all("figure3" in row for row in r["rows"]):
        verdict += _figure3_table(r["rows"])
    m = r["machine"]
    return (
        f"### First-call cost\n\nDate {r['date']}; command "
        "`python -m benchmarks.bench_first_call"
        + (" --before CHECKOUT" if r.get("before") else "")
        + "`; machine: "
        f"{m.get('cpu', '?')}, {m.get('cpus', '?')} CPUs.\n\n"
        "Fresh processes, one after another, sharing one persistent compilation "
        "cache that starts empty. The sweep worker runs `rubjax.sweep` of "
        f"{SWEEP_SPEEDS} speeds (100 revolutions) twice in one process; "
        "'overhead' is first minus second call; the event columns split the first "
        "call's compilation work by JAX's own monitoring events."
        + (
            f" The last column runs the identify command on {r['before']}, with "
            "a compilation cache of its own that fills the same way."
            if r.get("before")
            else ""
        )
        + "\n\n"
        + head
        + "\n".join(lines)
        + "\n"
        + verdict
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker", choices=sorted(WORKERS), help=argparse.SUPPRESS)
    ap.add_argument(
        "--before",
        metavar="CHECKOUT",
        help="also time `rubjax identify` from an earlier checkout of rubjax "
        "(e.g. `git worktree add /tmp/before REV`), side by side",
    )
    args = ap.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.worker)))
        return 0
    r = run(args.before)
    md = markdown(r)
    common.write_results("first_call", r, md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
