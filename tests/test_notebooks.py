"""The notebooks in notebooks/ execute top to bottom, as stored, without errors.

Each notebook runs in a fresh kernel of the interpreter running the tests
(nbclient's "python3" kernel: jupyter_client replaces the kernel spec's
`python` by `sys.executable`; a probe cell checks it), with its working
directory and `$RUBJAX_NOTEBOOK_OUT` set to a temporary folder, so anything a
notebook writes lands there. The notebooks are stored without outputs; a cell
that raises fails the test with the cell's traceback.

Cost on a 2-core CPU, mostly JIT compilation: about 20-25 s for the
quickstart and 45-50 s for the paper-figures notebook on its reduced grids.
"""

from __future__ import annotations

import sys
from pathlib import Path

import nbclient
import nbformat
import pytest

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
NAMES = ("01_quickstart.ipynb", "02_paper_figures.ipynb")

#: per-cell limit, s: generous against the ~20 s the slowest cell takes on a
#: loaded 2-core CPU, tight enough that a hung kernel fails the run
CELL_TIMEOUT = 300


def _code_cells(nb):
    return [c for c in nb.cells if c.cell_type == "code"]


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


def _tree(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.iterdir()}


@pytest.mark.parametrize("name", NAMES)
def test_notebook_executes(name, tmp_path, monkeypatch):
    monkeypatch.setenv("RUBJAX_NOTEBOOK_OUT", str(tmp_path))
    # Let each notebook choose its device count, as it would for a user.
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    before = _tree(ROOT), _tree(NOTEBOOKS)
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    probe = nbformat.v4.new_code_cell("import sys; print(sys.executable)")
    nb.cells.append(probe)
    client = nbclient.NotebookClient(
        nb,
        timeout=CELL_TIMEOUT,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()  # raises CellExecutionError with the traceback on failure

    assert all(c.execution_count for c in _code_cells(nb))
    printed = "".join(o.get("text", "") for o in probe.outputs).strip()
    assert Path(printed).resolve() == Path(sys.executable).resolve(), printed
    # Nothing new next to the notebooks or at the repository root.
    assert (_tree(ROOT), _tree(NOTEBOOKS)) == before
    if name.startswith("01"):
        assert (tmp_path / "quickstart_sweep.npz").is_file()
