"""Wall time of the documented long commands, as a user runs them.

Every time the README and docs/ give for a command comes from here: each
command below is copied from a page (the page is named beside it), run as a
fresh `rubjax` process in an empty temporary folder (JAX's start-up, tracing
and compiling included, with the persistent compilation cache as the user's
machine has it: `~/.cache/rubjax/xla` or `$RUBJAX_CACHE_DIR`), one after the
other. The machine, its CPU count, the load average before and after each
command (`os.getloadavg`), the date and the rubjax commit are written with
the times: on a 2-core machine beside other work a command can take several
times as long as on a quiet one, so a time is quoted only with its load.

A command that runs past `--timeout` seconds is killed and recorded as such
(its time is then a lower bound).

    python -m benchmarks.bench_commands                     # every command
    python -m benchmarks.bench_commands --only bifset_s_mu,basins_lateral
    # writes results/commands.json, results/commands.md (after each command)
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import tempfile
from pathlib import Path

from benchmarks import _common as common

#: name -> (page, the command line as the page shows it)
COMMANDS = {
    "figures": ("README.md, docs/index.md", "rubjax figures --out out/"),
    "bifset_s_mu": (
        "README.md, docs/attractors.md",
        "rubjax bifset --params s,mu --s 2.4:2.7 --mu 0.3:0.7 --out chart_mu/",
    ),
    "basins_lateral": (
        "docs/attractors.md",
        "rubjax basins --s 2.5 --grid 25 --model lateral --out out/basins",
    ),
    "branches_lateral": (
        "docs/attractors.md",
        "rubjax branches --param s --start 1.4 --stop 1.49 --model lateral "
        "--out out/br",
    ),
    "bifset_s_beta": (
        "docs/attractors.md",
        "rubjax bifset --params s,beta --s 2.4:2.7 --beta 0.02:0.08 --out chart_beta/",
    ),
    "branches_torsional": (
        "README.md",
        "rubjax branches --param s --start 2.3 --stop 2.7 --period 2 "
        "--model torsional --out br/",
    ),
    "basins_torsional": (
        "README.md",
        "rubjax basins --s 2.5 --x0 -1e-5,1e-5 --y0 -1e-5,1e-5 --grid 50 --out bs/",
    ),
}


def _load() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def _rubjax() -> str:
    """The `rubjax` console script beside this interpreter."""
    script = Path(common.PYTHON).with_name("rubjax")
    return str(script) if script.exists() else "rubjax"


def run(name: str, timeout: float) -> dict:
    page, line = COMMANDS[name]
    argv = shlex.split(line)
    with tempfile.TemporaryDirectory(prefix=f"bench_{name}_") as cwd:
        before = _load()
        m = common.measure_process(
            [_rubjax(), *argv[1:]], timeout=timeout, label=name, cwd=cwd
        )
        after = _load()
    return dict(
        name=name,
        page=page,
        command=line,
        wall_s=round(m["wall_s"], 1),
        cpu_s=round(m["cpu_s"], 1),
        peak_rss_mib=round(m["peak_rss_mib"]),
        returncode=m["returncode"],
        timed_out=m["returncode"] is None,
        load_before=before,
        load_after=after,
        finished=common.now(),
        commit=(common.versions().get("git") or {}).get("commit"),
    )


def markdown(data: dict) -> str:
    mach, ver = data["machine"], data["versions"]
    git = ver.get("git") or {}
    rows = []
    for r in data["runs"]:
        if r["timed_out"]:
            wall = f"> {r['wall_s']:.0f} (killed)"
        elif r["returncode"] != 0:
            wall = f"{r['wall_s']:.1f} (exit {r['returncode']})"
        else:
            wall = f"{r['wall_s']:.1f}"
        rows.append(
            [
                f"`{r['command']}`",
                r["page"],
                wall,
                "?" if r.get("cpu_s") is None else f"{r['cpu_s']:.1f}",
                r["peak_rss_mib"],
                " / ".join(map(str, r["load_before"] or [])),
                " / ".join(map(str, r["load_after"] or [])),
                r["finished"],
                (r.get("commit") or "?")[:7],
            ]
        )
    return "\n".join(
        [
            "### Documented commands, wall time",
            "",
            f"Last run {data['date']}; command `{data['command']}` (rows of "
            "commands it did not run are kept from earlier runs); machine: "
            f"{mach['cpu']}, {mach['cpus']} CPUs, {mach['memory_gib']:.1f} GiB; "
            f"rubjax commit {git.get('commit')}"
            f"{' (with uncommitted changes)' if git.get('dirty') else ''}; "
            f"jax {ver.get('jax')}.",
            "",
            "Each command a fresh `rubjax` process in an empty folder, one after "
            "the other, with the persistent compilation cache as found. CPU s: "
            "user plus system time of the process (less sensitive to other "
            "work than the wall time; up to 2x the wall time on 2 CPUs). Load: "
            "the 1, 5 and 15 minute load averages before and after the command "
            "(on this 2-CPU machine a load above 2 means other work shares the "
            "cores, and the times grow with it). A killed command ran past "
            "its run's timeout, the wall time shown: a lower bound.",
            "",
            common.table(
                [
                    "command",
                    "page",
                    "wall s",
                    "CPU s",
                    "peak RSS MiB",
                    "load before",
                    "load after",
                    "finished",
                    "commit",
                ],
                rows,
            ),
            "",
        ]
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help=f"comma-separated names from: {', '.join(COMMANDS)}")
    ap.add_argument(
        "--timeout", type=float, default=600.0, help="seconds per command (600)"
    )
    ap.add_argument("--name", default="commands", help="results file name")
    args = ap.parse_args(argv)
    names = args.only.split(",") if args.only else list(COMMANDS)
    unknown = [n for n in names if n not in COMMANDS]
    if unknown:
        ap.error(f"unknown command name(s): {', '.join(unknown)}")
    cmd = "python -m benchmarks.bench_commands " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
    )
    data = dict(common.header(cmd.strip()), timeout_s=args.timeout, runs=[])
    # an earlier file's runs of commands not run now are kept (each run
    # carries its own date, load and commit)
    path = common.RESULTS / f"{args.name}.json"
    if path.exists():
        old = json.loads(path.read_text())
        commit = ((old.get("versions") or {}).get("git") or {}).get("commit")
        kept = [{"commit": commit, **r} for r in old.get("runs", [])]
        data["runs"] = [r for r in kept if r["name"] not in names]
    for name in names:
        data["runs"].append(run(name, args.timeout))
        data["runs"].sort(key=lambda r: list(COMMANDS).index(r["name"]))
        r = next(r for r in data["runs"] if r["name"] == name)
        print(
            f"[{name}] {r['wall_s']} s, exit {r['returncode']}, "
            f"load {r['load_before']} -> {r['load_after']}",
            file=sys.stderr,
            flush=True,
        )
        common.write_results(args.name, data, markdown(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
