"""Every command line the README and docs/*.md show runs, and every Python
block of the README.

What is collected: each line of a fenced code block (```bash, ```sh,
```console or a bare ```) of README.md and docs/*.md that begins with
`rubjax` or `.venv/bin/rubjax` (after `$ ` or a `cmd && ` before it),
backslash continuations joined, the trailing `# comment` dropped. docs/api/
holds the API reference, generated from the docstrings, and no commands.

How a line runs: in-process, through `rubjax.cli.main(argv)` (a subprocess
would pay JAX's start-up every time and share no compiled program), one
test per line, the lines of a page in their order in one folder of that
page, so that a later line finds what an earlier one wrote (`--resume` after
the sweep). Files a page takes as given (`rig.npz`, the recording of
`tests/rig_recording.py`, as docs/files.md says) are made there first. The
test fails on a non-zero exit status.

Shrinking (the one place it is defined, `SHRINK` and `ADD` below; README.md
says so): a line runs with its grids and revolution counts made small, so
that the quick subset stays quick: a value given for an option of `SHRINK`
is replaced, and the options of `ADD` are added for the subcommand where the
line does not give them. What the docs show a user is never changed to
make this easier. bifset follows its curves over `P2_FRACTION` of the
second parameter's range, about the seed. A line shown again (to another
`--out`) runs once. A line whose subcommand is in `SLOW` still runs that
way, but is marked `slow` (CI runs it).

A synopsis (`rubjax identify --data FILE [--free ...]`, `rubjax sweep ...
--scheduler tcp://...`) cannot run: its subcommand and every option it
names are checked against the parser instead.

The README's Python blocks run in order in one namespace (each block its own
test, in a folder of their own, with `rig.npz` given), their largest grids
shrunk by `PY_SHRINK`; those that compute much are marked slow.
"""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = ("README.md", *sorted(f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md")))

#: fence languages whose lines are shell lines
SHELL = {"", "bash", "sh", "shell", "console"}

#: option -> the small value it is given when a line sets it (grids, counts)
SHRINK = {
    "--num": "3",  # sweep, waterfall: 3 values of the range
    "--grid": "2",  # basins: 2 x 2 starts
    "--candidates": None,  # design: START:STOP:NUM -> START:STOP:3 (below)
}

#: subcommand -> options added where the line does not give them
ADD = {
    "simulate": {"--n-rev": "20", "--n-keep": "5"},
    "sweep": {"--n-rev": "20", "--n-keep": "5"},
    "figure3": {"--reduced": None, "--n-rev": "20", "--n-keep": "5"},
    "figure4": {"--reduced": None, "--n-rev": "20", "--n-keep": "5"},
    "figures": {"--reduced": None, "--n-rev": "20", "--n-keep": "5"},
    "analyse": {"--n-rev": "60", "--n-keep": "24"},  # --max-period 12 needs 24
    "basins": {"--n-rev": "20", "--n-keep": "5"},
    "waterfall": {"--n-rev": "20", "--n-keep": "8"},
    "runup": {"--rate": "100", "--n-settle": "5"},
    "branches": {"--max-points": "4", "--n-warmup": "50", "--brute": "0"},
    "bifset": {
        "--n-slices": "3",  # its least
        "--map": "3x2",
        "--n-rev": "40",
        "--n-keep": "25",  # the class map's --max-period 12 needs 25
        "--n-warmup": "50",
    },
    "identify": {"--quiet": None},
    "design": {"--quiet": None},
    # the fit behind the documented figure, wherever the line runs; 2 draws,
    "risk": {
        "--fit": str(ROOT / "docs" / "figures" / "risk_s2p59" / "fit.json"),
        "--samples": "2",
        # the configuration of tests/test_risk.py (its programs compiled)
        "--n-rev": "300",
        "--n-keep": "40",
        "--max-period": "8",
    },
}

#: options whose values ADD replaces even where the line gives them (a rate
#: the line sets is what makes a run-up long; a fit's file named relative to
#: the repository, and its draws)
REPLACE = {"--rate", "--fit", "--samples"}

#: subcommands that stay over ~10 s however small: marked slow
SLOW = {"figures", "figure3", "figure4", "branches", "bifset", "identify", "design"}
#: (sensitivity, redesign: second derivatives of the shooting map compile for
#: minutes)
SLOW |= {"sensitivity", "redesign"}

#: subcommands slow on the torsional model (the default): its shooting
#: programs compile for ~20 s of CPU
SLOW_TORSIONAL = {"analyse"}

#: words that make a line slow whatever its subcommand: a fit of the rig's
#: recording, a Dask cluster started, Lyapunov exponents (their tangent
#: program compiles for ~40 s of CPU)
SLOW_WORDS = ("--data", "--scheduler", "--lyapunov")


def shrink(argv: list[str]) -> list[str]:
    """`argv` (without the leading `rubjax`) with its grids made small."""
    out, i = [], 0
    command = argv[0]
    add = dict(ADD.get(command, {}))
    given = set()
    while i < len(argv):
        word = argv[i]
        name, eq, value = word.partition("=")
        if name.startswith("--"):
            given.add(name)
        takes = i + 1 < len(argv) and not eq and not argv[i + 1].startswith("--")
        if name in SHRINK or name in REPLACE:
            old = value if eq else (argv[i + 1] if takes else None)
            new = SHRINK.get(name) if name in SHRINK else add.get(name)
            if name == "--candidates":
                new = ":".join([*old.split(":")[:2], "3"])
            out += [name, new if new is not None else old]
            i += 1 if eq or not takes else 2
            continue
        out.append(word)
        i += 1
    for name, value in add.items():
        if name not in given:
            out += [name] if value is None else [name, value]
    return _narrow_second_range(out) if command == "bifset" else out


#: bifset: the fraction of the second parameter's range that is followed
#: (about its seed value). The curves are followed slice by slice, and where
#: a bifurcation moves far between slices the step is halved again and
#: again: over the whole documented range of beta that is ~2 minutes of CPU
#: however few the slices; a tenth of it runs every phase in a fraction.
P2_FRACTION = 0.1


def narrowed(lo: float, hi: float, seed: float) -> tuple[float, float]:
    """`P2_FRACTION` of [lo, hi] about `seed` (bifset's: the base value when
    inside the range, else the middle), kept inside the range."""
    half = 0.5 * P2_FRACTION * (hi - lo)
    seed = seed if lo <= seed <= hi else 0.5 * (lo + hi)
    centre = min(max(seed, lo + half), hi - half)
    return centre - half, centre + half


def _narrow_second_range(argv: list[str]) -> list[str]:
    """A bifset line with its second parameter's range made `narrowed`."""
    import rubjax as rj

    params = "s,mu"
    for i, word in enumerate(argv):
        if word == "--params":
            params = argv[i + 1]
        elif word.startswith("--params="):
            params = word.partition("=")[2]
    second = params.split(",")[1]
    flag = "--rts-range" if second == "rts" else f"--{second}"
    out = list(argv)
    for i, word in enumerate(out):
        if word == flag and ":" in out[i + 1]:
            lo, hi = (float(v) for v in out[i + 1].split(":"))
            a, b = narrowed(lo, hi, float(getattr(rj.Params(), second)))
            out[i + 1] = f"{a:.6g}:{b:.6g}"
    return out


def _shell_lines(text: str):
    """(line number, fence language, joined line) of every fenced line."""
    lang, buf, start = None, "", 0
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if line.startswith("```"):
            lang = line[3:].strip().lower() if lang is None else None
            continue
        if lang is None:
            continue
        if not buf:
            start = n
        if line.endswith("\\"):
            buf += line[:-1] + " "
            continue
        yield start, lang, buf + line
        buf = ""


def _command(line: str) -> str | None:
    """The `rubjax ...` part of a shell line (after `$ ` or `&&`), or None."""
    for part in re.split(r"&&|;", line.removeprefix("$ ")):
        part = part.strip()
        for prefix in ("rubjax ", ".venv/bin/rubjax "):
            if part.startswith(prefix):
                return "rubjax " + part[len(prefix) :]
    return None


def collect() -> list[tuple[str, int, list[str]]]:
    """(page, line number, argv after `rubjax`) of every documented command."""
    found = []
    for page in PAGES:
        for n, lang, line in _shell_lines((ROOT / page).read_text()):
            cmd = _command(line) if lang in SHELL else None
            if cmd is not None:
                found.append((page, n, shlex.split(cmd, comments=True)[1:]))
    return found


COMMANDS = collect()


def is_synopsis(argv: list[str]) -> bool:
    """A usage synopsis: `[--opt ...]`, `...`, or a placeholder like FILE."""
    return any(
        w.startswith("[") or w == "..." or re.fullmatch(r"[A-Z][A-Z_:.]*", w)
        for w in argv
    )


def _slow(argv: list[str]) -> bool:
    torsional = "lateral" not in argv
    return (
        argv[0] in SLOW
        or (argv[0] in SLOW_TORSIONAL and torsional)
        or any(w in argv for w in SLOW_WORDS)
    )


def _param(page: str, n: int, argv: list[str]):
    marks = [pytest.mark.slow] if _slow(argv) and not is_synopsis(argv) else []
    # Spread over processes (pytest-xdist) by page and subcommand: the lines
    # that read what another wrote (a sweep, then its --resume) stay together.
    marks.append(pytest.mark.xdist_group(f"{page}:{argv[0]}"))
    return pytest.param(page, argv, id=f"{page}:{n}:{argv[0]}", marks=marks)


def _without_out(argv: list[str]) -> list[str]:
    """`argv` without its `--out` (where a result goes is not what it is)."""
    out, skip = [], False
    for word in argv:
        if skip:
            skip = False
        elif word == "--out":
            skip = True
        elif not word.startswith("--out="):
            out.append(word)
    return out


def _once(commands):
    """The commands with a line shown again (to another `--out`) left out: it
    would compute the same thing again (minutes for a chart or a fit). A
    line that reads what an earlier line of its own page wrote (`--resume`)
    is kept, as are synopses."""
    seen, out = set(), []
    for page, n, argv in commands:
        key = tuple(_without_out(argv))
        if key in seen and "--resume" not in argv:
            continue
        seen.add(key)
        out.append((page, n, argv))
    return out


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """One folder per page (the lines of a page share it), made on first use,
    with the files the pages take as given."""
    made: dict[str, Path] = {}

    def folder(page: str) -> Path:
        if page not in made:
            path = tmp_path_factory.mktemp(page.replace("/", "_").replace(".", "_"))
            sys.path.insert(0, str(ROOT / "tests"))
            try:
                from rig_recording import rig_recording
            finally:
                sys.path.remove(str(ROOT / "tests"))
            from rubjax._identify import save_recording

            save_recording(path / "rig.npz", rig_recording())
            made[page] = path
        return made[page]

    return folder


@contextlib.contextmanager
def _in(folder: Path):
    before = os.getcwd()
    os.chdir(folder)
    try:
        yield
    finally:
        os.chdir(before)


def test_every_page_is_collected():
    """The collector finds the pages' commands (a fence or prefix it no
    longer reads would silently empty the test)."""
    pages = {page for page, _, _ in COMMANDS}
    assert {"README.md", "docs/attractors.md"} <= pages
    assert len(COMMANDS) >= 20


def test_shrink_rule():
    assert shrink(["basins", "--s", "2.5", "--grid", "50", "--out", "bs/"]) == [
        "basins", "--s", "2.5", "--grid", "2", "--out", "bs/",
        "--n-rev", "20", "--n-keep", "5",
    ]  # fmt: skip
    assert shrink(["runup", "--rate", "5", "--out", "ru/"]) == [
        "runup", "--rate", "100", "--out", "ru/", "--n-settle", "5",
    ]  # fmt: skip
    assert shrink(["design", "--candidates=60:160:21"])[:3] == [
        "design", "--candidates", "60:160:3",
    ]  # fmt: skip
    line = ["bifset", "--params", "s,beta", "--s", "2.4:2.7", "--beta", "0.02:0.08"]
    assert shrink(line)[:7] == [*line[:6], "0.037:0.043"]
    assert shrink(["bifset", "--mu", "0.3:0.7"])[:3] == ["bifset", "--mu", "0.48:0.52"]
    assert narrowed(0.3, 0.7, 0.5) == pytest.approx((0.48, 0.52))
    assert narrowed(0.3, 0.7, 0.3) == pytest.approx((0.3, 0.34))  # kept inside


@pytest.mark.parametrize(
    ("page", "argv"), [_param(p, n, a) for p, n, a in COMMANDS if is_synopsis(a)]
)
def test_synopsis_names_real_options(page, argv):
    from rubjax.cli import build_parser
    from rubjax.cli._main import _subcommands

    sub = dict(_subcommands(build_parser()))
    assert argv[0] in sub, f"{page}: no subcommand {argv[0]!r}"
    known = {o for a in sub[argv[0]]._actions for o in a.option_strings}
    options = [w.strip("[]|") for w in argv]
    named = {w.split("=")[0] for w in options if w.startswith("--")}
    assert named <= known, f"{page}: {argv[0]} has no {sorted(named - known)}"


@pytest.mark.parametrize(
    ("page", "argv"),
    [_param(p, n, a) for p, n, a in _once(COMMANDS) if not is_synopsis(a)],
)
def test_documented_command_runs(page, argv, folders, monkeypatch, capsys):
    # main() exports XLA_FLAGS for JAX; keep it from leaking into later tests.
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))
    run = shrink(argv)
    with _in(folders(page)):
        if "--resume" in run:  # "after a kill": make the kill first
            _killed_after_one_chunk([w for w in run if w != "--resume"], monkeypatch)
        code = _main(run)
    err = capsys.readouterr().err
    tail = "\n".join(err.replace("\r", "\n").splitlines()[-5:])
    assert code == 0, f"rubjax {shlex.join(run)} exited {code}:\n{tail}"


def _main(argv: list[str]) -> int:
    from rubjax.cli import main

    try:
        return main(argv)
    except SystemExit as exit_:  # argparse's errors
        return exit_.code


def _killed_after_one_chunk(argv: list[str], monkeypatch) -> None:
    """Run `argv` and stop it as Ctrl-C would once its first chunk is saved."""
    from rubjax._checkpoint import ChunkStore

    save = ChunkStore.save

    def save_then_stop(self, *args, **kwargs):
        save(self, *args, **kwargs)
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(ChunkStore, "save", save_then_stop)
        assert _main(argv) == 130, "the run to resume was not interrupted"


# ---------------------------------------------------------------------------
# the README's Python blocks


def _python_blocks(page: str = "README.md"):
    blocks, lang, buf, start = [], None, [], 0
    for n, raw in enumerate((ROOT / page).read_text().splitlines(), 1):
        if raw.strip().startswith("```"):
            if lang is None:
                lang, buf, start = raw.strip()[3:].strip().lower(), [], n + 1
            else:
                if lang == "python":
                    blocks.append((start, "\n".join(buf)))
                lang = None
            continue
        if lang is not None:
            buf.append(raw)
    return blocks


#: words that make a README block slow (fits, charts, basins, long sweeps)
SLOW_PYTHON = ("rj.identify", "rj.bifset", "rj.basins", "lyapunov=True", "rj.sweep")

#: the shrink rule of the Python blocks (as `SHRINK`/`ADD` for the lines):
#: text of a call -> the same call with small grids; unshrunk, the attractors
#: block alone costs ~190 s of CPU (the full bifset chart and a 25 x 25 basin
#: map) and the fit with profiles ~100 s
PY_SHRINK = {
    "period=2)\n": "period=2,\n                 n_slices=3, n_warmup=50,"
    " class_map=dict(nx=3, ny=2, n_rev=40, n_keep=25))\n",
    "grid=25)": "grid=2, n_rev=40, n_keep=25)",
    # the second range narrowed as for the command lines (`narrowed`)
    '"mu": (0.3, 0.7)}': '"mu": (0.48, 0.52)}',
    "range(60, 161, 5)": "range(60, 161, 50)",
    "profile_points=5)": "profile_points=2)",
}


def shrink_python(code: str) -> str:
    """`code` with the calls of `PY_SHRINK` made small."""
    for old, new in PY_SHRINK.items():
        code = code.replace(old, new)
    return code


@pytest.fixture(scope="module")
def namespace(folders):
    return {"__name__": "readme"}, folders("README_python")


@pytest.mark.parametrize(
    "code",
    [
        pytest.param(
            code,
            id=f"README.md:{n}",
            marks=[pytest.mark.slow] if any(w in code for w in SLOW_PYTHON) else [],
        )
        for n, code in _python_blocks()
    ],
)
def test_readme_python_block_runs(code, namespace):
    names, folder = namespace
    if "rj" not in names:  # a block run alone: the quickstart's imports
        exec("import numpy as np\nimport rubjax as rj\np = rj.Params()", names)
    with _in(folder):
        exec(compile(shrink_python(code), "README.md", "exec"), names)


def test_python_shrink_finds_its_calls():
    """Every call `PY_SHRINK` shrinks is in a README block (an edited call
    would otherwise run at full size, minutes of CI)."""
    code = "\n".join(c for _, c in _python_blocks())
    assert [k for k in PY_SHRINK if k not in code] == []
