"""The layout the code promises in docs/architecture.md.

* every module under `rubjax/` is named on that page;
* the library's imports (module-level and deferred ones alike) have no cycles,
  and each goes to the module's own layer of that page's drawing or one below;
* there is exactly one lane loop and one door into it: every batched entry
  point reaches `rubjax._lanes` through a method, `rubjax._methods.run_method`
  (shown by making the loop's compiled program raise before anything is
  compiled, so the check costs no compilation, and refuse a call that did not
  come through the door); only `_methods.py` imports `run_lanes`; the devices
  and lanes of a run are chosen in one function; and no other
  module runs a `lax.while_loop` but the two single-problem loops documented
  there (`dopri_solve`'s steps of one ODE, the lanes' Newton);
* importing rubjax and its command line starts no JAX backend, so the
  command line can still make every core a device (`use_all_cores`).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rubjax as rj

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "rubjax"
DOC = (ROOT / "docs" / "architecture.md").read_text()


def _modules():
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG)
        yield path, rel


def _named(rel: Path) -> bool:
    if rel.name == "__init__.py":
        pkg = rel.parent.as_posix()
        return (pkg == "." and "rubjax/__init__.py" in DOC) or f"{pkg}/" in DOC
    return rel.as_posix() in DOC


def test_every_module_is_named_in_the_architecture_page():
    missing = [str(rel) for _, rel in _modules() if not _named(rel)]
    assert not missing, f"docs/architecture.md does not name: {missing}"


def _module_name(rel: Path) -> str:
    parts = ["rubjax", *rel.with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, name: str, known: set[str]) -> set[str]:
    """The rubjax modules `path` imports, anywhere in the file."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name in known}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - node.level + 1]
                base = ".".join(parts + ([node.module] if node.module else []))
            for a in node.names:
                sub = f"{base}.{a.name}"
                out.add(sub if sub in known else base)
    return {m for m in out if m in known and m != name}


def test_no_import_cycles():
    mods = {_module_name(rel): path for path, rel in _modules()}
    # A package's __init__ re-exports its modules; an import of a package
    # name from inside it is an import of the module it names (resolved above).
    inits = {m for m, p in mods.items() if p.name == "__init__.py"}
    graph = {m: _imports(p, m, set(mods)) - inits for m, p in mods.items()}
    state: dict[str, int] = {}

    def visit(m, trail):
        state[m] = 1
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                raise AssertionError(f"import cycle: {' -> '.join([*trail, m, d])}")
            if d not in state:
                visit(d, [*trail, m])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


def test_only_the_documented_loops_use_while_loop():
    found = {
        rel.as_posix()
        for path, rel in _modules()
        if "lax.while_loop(" in path.read_text()
    }
    assert found == {"_lanes.py", "_classic.py", "_attractors/lane_newton.py"}


def test_only_the_door_imports_the_lane_loop():
    """`run_lanes` is imported by `_methods.py` (the door, `run_method`) alone."""
    found = set()
    for path, rel in _modules():
        for node in ast.walk(ast.parse(path.read_text())):
            names = getattr(node, "names", ())
            if isinstance(node, ast.ImportFrom | ast.Import) and any(
                a.name == "run_lanes" for a in names
            ):
                found.add(rel.as_posix())
    assert found == {"_methods.py"}


def _calls(name: str) -> dict[str, set[str]]:
    """module -> the functions (by name) in which `name(...)` is called."""
    found: dict[str, set[str]] = {}
    for path, rel in _modules():
        for fn in ast.walk(ast.parse(path.read_text())):
            if not isinstance(fn, ast.FunctionDef):
                continue
            for node in ast.walk(fn):
                f = getattr(node, "func", None)
                if isinstance(node, ast.Call) and name in (
                    getattr(f, "id", None),
                    getattr(f, "attr", None),
                ):
                    found.setdefault(rel.as_posix(), set()).add(fn.name)
    return found


def test_devices_and_lanes_are_chosen_in_one_function():
    """How many devices and lanes a batched run takes is decided in
    `_schedule.devices_and_lanes` alone, and only the loop calls it."""
    assert _calls("lane_count") == {"_schedule.py": {"devices_and_lanes"}}
    assert _calls("devices_and_lanes") == {"_lanes.py": {"run_lanes"}}
    counts = {
        rel.as_posix()
        for path, rel in _modules()
        if "len(jax.devices())" in path.read_text()
    }
    assert counts == {"_schedule.py"}


class Reached(Exception):
    """Raised where the lane loop would be compiled, entered through the door."""


class NotThroughTheDoor(Exception):
    """Raised where the lane loop would be compiled, entered otherwise."""


@pytest.fixture
def lane_loop_raises(monkeypatch):
    """The loop raises `Reached` where it would compile if the call came
    through the door (`run_method`), else `NotThroughTheDoor`; the fixture's
    list holds the method each call through the door ran."""
    import rubjax._lanes as lanes
    import rubjax._methods as methods

    through: list[str] = []
    real_run_lanes = methods.run_lanes

    def run_lanes(*args, **kw):
        # The door's own reference to the loop is the only one patched: a
        # caller that imported `run_lanes` itself never gets here.
        door = sys._getframe(1)
        assert door.f_code is methods.run_method.__code__
        through.append(type(door.f_locals["method"]).__name__)
        return real_run_lanes(*args, **kw)

    def compiled(n_devices):
        raise Reached if through else NotThroughTheDoor

    monkeypatch.setattr(methods, "run_lanes", run_lanes)
    monkeypatch.setattr(lanes, "_compiled", compiled)
    return through


def _entry_points():
    from rubjax._classic import classic_batch, classic_run

    p = rj.Params()
    kw = dict(n_rev=2, n_keep=1)
    s2 = {"s": [1.0, 1.4]}
    # name -> (the call, the method it must enter the loop with)
    return {
        "sweep fixed": (
            lambda: rj.sweep(p, s2, method=rj.FixedStep(), **kw),
            "FixedStep",
        ),
        "sweep adaptive": (
            lambda: rj.sweep(p, s2, progress=False, **kw),
            "AdaptiveStep",
        ),
        "sweep classic": (
            lambda: rj.sweep(p, s2, method=rj.Classic(), **kw),
            "Classic",
        ),
        "sweep continuation": (
            lambda: rj.sweep(p, s2, mode="continuation", **kw),
            "AdaptiveStep",
        ),
        "simulate adaptive": (
            lambda: rj.simulate(p, 1.0, method=rj.AdaptiveStep()),
            "AdaptiveStep",
        ),
        "simulate classic": (
            lambda: rj.simulate(p, 1.0, method=rj.Classic()),
            "Classic",
        ),
        "lyapunov": (
            lambda: rj.lyapunov(p, [1.0, 1.4], model="lateral", **kw),
            "TangentStep",
        ),
        "basins": (
            lambda: rj.basins(
                p, 2.5, grid=2, floquet=False, n_rev=3, n_keep=2, model="lateral"
            ),
            "FixedStep",
        ),
        "waterfall": (
            lambda: rj.waterfall(p, [1.0, 1.4], n_rev=8, n_keep=4, model="lateral"),
            "FixedStep",
        ),
        "classic batch": (
            lambda: classic_batch(
                rj.Torsional(), p.coefficients(np.array([1.0, 1.4])), 2, 1
            ),
            "Classic",
        ),
        "classic run": (
            lambda: classic_run(rj.Torsional(), p.coefficients(1.0), np.zeros(6), 2, 1),
            "Classic",
        ),
    }


@pytest.mark.parametrize("name", sorted(_entry_points()))
def test_every_batched_entry_point_reaches_the_lane_loop(lane_loop_raises, name):
    """Each entry reaches the loop, and through the door: a method named the
    plug-ins (`NotThroughTheDoor` otherwise)."""
    entry, method = _entry_points()[name]
    with pytest.raises(Reached):
        entry()
    assert lane_loop_raises == [method]


def test_importing_rubjax_starts_no_jax_backend():
    """A JAX computation at import (e.g. `jnp.asarray` in a default argument)
    would fix the device count at one before `rubjax` asks for one per core:
    every command would then run on a single core."""
    code = (
        "import jax._src.xla_bridge as xb\n"
        "import rubjax, rubjax.cli._main\n"
        "from rubjax.cli import _main\n"
        "_main.build_parser()\n"
        "assert not xb._backends, 'a JAX backend started at import'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]


def _drawn_layers() -> list[set[str]]:
    """The layers of the drawing at the top of docs/architecture.md, top
    first: each the names (`x.py` files, `pkg/` subpackages) at the start of
    the lines between two `│` lines."""
    block = DOC.split("```", 2)[1]
    layers, current = [], set()
    for line in block.splitlines():
        if line.strip() in ("│", "▼"):
            layers.append(current)
            current = set()
            continue
        names = line.split("   ")[0].split()  # the description follows 3 spaces
        current |= {n for n in names if n.endswith((".py", "/"))}
    layers.append(current)
    return [layer for layer in layers if layer]


def _layer_of(rel: Path, layers: list[set[str]]) -> int | None:
    """The index of the layer `rel` is drawn in: by its own name, else by its
    subpackage's."""
    for key in (rel.as_posix(), f"{rel.parts[0]}/" if len(rel.parts) > 1 else None):
        for i, layer in enumerate(layers):
            if key in layer:
                return i
    return None


def test_imports_follow_the_drawn_layers():
    """A module imports only from its own layer and those drawn below it."""
    layers = _drawn_layers()
    mods = {_module_name(rel): (path, rel) for path, rel in _modules()}
    inits = {m for m, (p, _) in mods.items() if p.name == "__init__.py"}
    level = {
        m: _layer_of(rel, layers) for m, (_, rel) in mods.items() if m not in inits
    }
    undrawn = sorted(m for m, i in level.items() if i is None)
    assert not undrawn, f"not in the drawing of docs/architecture.md: {undrawn}"
    upward = []
    for m, (path, _) in mods.items():
        if m in inits:
            continue
        for d in _imports(path, m, set(mods)) - inits:
            if level[d] < level[m]:
                upward.append(f"{m} (layer {level[m]}) imports {d} (layer {level[d]})")
    assert not upward, "imports against the drawn layers:\n" + "\n".join(upward)


def test_a_call_around_the_door_is_refused(lane_loop_raises):
    """The check above can fail: the loop entered without a method is caught."""
    from rubjax._lanes import run_lanes
    from rubjax._vector_field import point_coefficients

    model = rj.Lateral()
    parts = rj.FixedStep().lane_parts(model)
    c = point_coefficients(model, rj.Params(), np.array([1.0, 1.4]))
    with pytest.raises(NotThroughTheDoor):
        run_lanes(
            model, parts.stepper, parts.controller, c, n_steps=40, n_rev=2, n_keep=1
        )
    assert lane_loop_raises == []


def test_a_renamed_public_name_still_answers_with_a_warning():
    """`rubjax.Adaptive` (the diffrax reference, beside `AdaptiveStep`) is
    `rubjax.Reference` now; the old name still works, and says so."""
    with pytest.warns(DeprecationWarning, match="rubjax.Reference"):
        assert rj.Adaptive is rj.Reference
