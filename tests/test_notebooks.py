"""The notebooks in notebooks/ execute top to bottom, as stored, without errors.

Each notebook runs in a fresh kernel of the interpreter running the tests
(nbclient's "python3" kernel: jupyter_client replaces the kernel spec's
`python` by `sys.executable`; a probe cell checks it), with its working
directory and `$RUBJAX_NOTEBOOK_OUT` set to a temporary folder, so anything a
notebook writes lands there. The notebooks are stored without outputs; a cell
that raises fails the test with the cell's traceback.

Every notebook runs once per test session: `executed_notebook(name)` keeps the
executed copy (outputs included, probe cell removed), and tests/test_site.py
renders the documentation site from those copies instead of running the
notebooks a second time.

Cost on a 2-core CPU, mostly JIT compilation (measured with the machine to
itself; several times longer when it is shared): about 20-25 s for the
quickstart, 45-50 s for the paper figures on their reduced grids, 20 s for the
parameter maps, 35-40 s for identification (with an empty compilation
cache) and 10 s for the explorer.
"""

from __future__ import annotations

import copy
import os
import sys
import tempfile
from pathlib import Path

import nbclient
import nbformat
import pytest

#: every notebook, top to bottom: minutes on 2 cores
pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
NAMES = tuple(sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")))

#: per-cell limit, s: generous against the slowest cells (the paper figures'
#: sweeps, the fit in 04_identification: tens of seconds on a loaded 2-core
#: CPU), tight enough that a hung kernel fails the run
CELL_TIMEOUT = 300

#: executed copies, name -> notebook (outputs included, probe cell removed)
EXECUTED: dict[str, nbformat.NotebookNode] = {}


def _code_cells(nb):
    return [c for c in nb.cells if c.cell_type == "code"]


def _tree(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.iterdir()}


def _execute(name: str, workdir: Path) -> nbformat.NotebookNode:
    """Run notebook `name` in `workdir`, check it, and keep the executed copy.

    `$RUBJAX_NOTEBOOK_OUT` is `workdir` and `XLA_FLAGS` is unset while it runs
    (each notebook chooses its device count, as it would for a user).
    """
    saved = {k: os.environ.get(k) for k in ("RUBJAX_NOTEBOOK_OUT", "XLA_FLAGS")}
    os.environ["RUBJAX_NOTEBOOK_OUT"] = str(workdir)
    os.environ.pop("XLA_FLAGS", None)
    try:
        before = _tree(ROOT), _tree(NOTEBOOKS)
        nb = nbformat.read(NOTEBOOKS / name, as_version=4)
        probe = nbformat.v4.new_code_cell("import sys; print(sys.executable)")
        nb.cells.append(probe)
        client = nbclient.NotebookClient(
            nb,
            timeout=CELL_TIMEOUT,
            kernel_name="python3",
            resources={"metadata": {"path": str(workdir)}},
        )
        client.execute()  # raises CellExecutionError with the traceback on failure
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value

    assert all(c.execution_count for c in _code_cells(nb))
    printed = "".join(o.get("text", "") for o in probe.outputs).strip()
    assert Path(printed).resolve() == Path(sys.executable).resolve(), printed
    # Nothing new next to the notebooks or at the repository root (only new
    # entries count: in a shared checkout others may remove files meanwhile).
    new = (_tree(ROOT) - before[0]) | (_tree(NOTEBOOKS) - before[1])
    assert not new, f"{name} wrote into the repository: {sorted(new)}"
    executed = copy.deepcopy(nb)
    executed.cells.pop()  # the probe
    EXECUTED[name] = executed
    return executed


def executed_notebook(name: str) -> nbformat.NotebookNode:
    """The executed copy of notebook `name`, running it only if not yet run."""
    if name not in EXECUTED:
        with tempfile.TemporaryDirectory(prefix="rubjax-nb-") as workdir:
            _execute(name, Path(workdir))
    return EXECUTED[name]


def test_notebooks_found():
    assert {"01_quickstart.ipynb", "02_paper_figures.ipynb"} <= set(NAMES), NAMES


@pytest.mark.parametrize("name", NAMES)
def test_stored_without_outputs(name):
    """Notebooks are committed clean, so the repository stays small."""
    cells = _code_cells(nbformat.read(NOTEBOOKS / name, as_version=4))
    assert cells, f"{name} has no code cells"
    for cell in cells:
        assert cell.outputs == [], f"{name}: a cell was stored with outputs"
        assert cell.execution_count is None, f"{name}: a cell has an execution count"


def test_paper_figures_defaults_to_reduced_grid():
    """The notebook's one switch, `FULL`, is off as stored (CI runs the small grid)."""
    nb = nbformat.read(NOTEBOOKS / "02_paper_figures.ipynb", as_version=4)
    flags = [c.source for c in _code_cells(nb) if c.source.startswith("FULL =")]
    assert len(flags) == 1, "expected exactly one cell that sets FULL"
    assert flags[0].startswith("FULL = False")


@pytest.mark.parametrize("name", NAMES)
def test_ipywidgets_optional(name):
    """ipywidgets is imported only inside a guard (the notebooks run without it)."""
    for cell in _code_cells(nbformat.read(NOTEBOOKS / name, as_version=4)):
        lines = cell.source.splitlines()
        for i, line in enumerate(lines):
            if "import ipywidgets" in line:
                assert line.startswith("    ") and lines[i - 1].strip() == "try:", (
                    f"{name}: import ipywidgets only inside try/except ImportError"
                )


@pytest.mark.parametrize("name", NAMES)
def test_notebook_executes(name, tmp_path):
    _execute(name, tmp_path)
    if name.startswith("01"):
        assert (tmp_path / "quickstart_sweep.npz").is_file()
