"""The documentation site builds with `mkdocs build --strict`, and its API
reference covers the public API.

The build renders the notebooks from the copies that tests/test_notebooks.py
executed in this session (`executed_notebook`; a notebook not yet run is run
here), with mkdocs-jupyter's own execution turned off, so each notebook runs
once per test session. A plain `mkdocs build` executes them itself.

Needs the `docs` extra (mkdocs, mkdocs-material, mkdocstrings-python,
mkdocs-jupyter); without it the build test is skipped. Cost on a 2-core CPU:
the build itself about 10 s (30-40 s on a shared machine), plus the notebooks
if test_notebooks.py has not run them.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
from test_notebooks import NAMES, ROOT, executed_notebook

import rubjax

#: the documentation site, built from the executed notebooks
pytestmark = pytest.mark.slow

API = ROOT / "docs" / "api"
DOCS_PACKAGES = (
    "mkdocs",
    "material",
    "mkdocstrings",
    "mkdocstrings_handlers.python",
    "mkdocs_jupyter",
)
#: modules documented as a whole page (docs/api/NAME.md), each member of their
#: `__all__` rendered from its docstring
MODULES = ("plot", "figures", "examples")


def _missing_docs_packages() -> list[str]:
    out = []
    for name in DOCS_PACKAGES:
        try:
            found = importlib.util.find_spec(name) is not None
        except ModuleNotFoundError:
            found = False
        if not found:
            out.append(name)
    return out


def _documented() -> set[str]:
    """The names given to mkdocstrings in docs/api/ (`::: rubjax.NAME`)."""
    names: set[str] = set()
    for page in sorted(API.glob("*.md")):
        names |= set(re.findall(r"^::: rubjax\.(\w+)", page.read_text(), re.M))
    return names


def test_api_reference_covers_public_api():
    """Every name in rubjax.__all__ has an entry in docs/api/ (a new name needs one)."""
    names = _documented()
    missing = sorted(set(rubjax.__all__) - names)
    assert not missing, f"add `::: rubjax.NAME` for {missing} to a page in docs/api/"
    unknown = sorted(names - set(rubjax.__all__) - set(MODULES))
    assert not unknown, f"docs/api/ documents names not in rubjax.__all__: {unknown}"


def test_site_builds_strictly(tmp_path):
    missing = _missing_docs_packages()
    if missing:
        pytest.skip(
            f"the documentation packages are not installed ({', '.join(missing)}): "
            "pip install -e '.[docs]'"
        )
    notebooks = tmp_path / "notebooks"
    notebooks.mkdir()
    for name in NAMES:
        nbformat.write(executed_notebook(name), notebooks / name)
    site = tmp_path / "site"
    env = {
        **os.environ,
        "RUBJAX_DOCS_EXECUTE": "false",
        "RUBJAX_DOCS_CACHE": "false",
        "RUBJAX_DOCS_NOTEBOOKS": str(notebooks),
        "NO_MKDOCS_2_WARNING": "1",
    }
    before = {p.name for p in ROOT.iterdir()}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mkdocs",
            "build",
            "--strict",
            "--clean",
            "-f",
            str(ROOT / "mkdocs.yml"),
            "-d",
            str(site),
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    # Only new entries count: others may remove files meanwhile in a shared checkout.
    new = {p.name for p in ROOT.iterdir()} - before
    assert not new, f"the build wrote into the repository: {sorted(new)}"

    for page in ("index.html", "files/index.html", "api/simulation/index.html"):
        assert (site / page).is_file(), page
    api = (site / "api" / "simulation" / "index.html").read_text()
    assert "rubjax.simulate" in api and "n_keep" in api
    for name in NAMES:
        html = (site / "notebooks" / Path(name).stem / "index.html").read_text()
        assert "data:image/png" in html, f"{name}: rendered without its figures"
    for module in MODULES:
        html = (site / "api" / module / "index.html").read_text()
        shown = set(re.findall(rf'id="rubjax\.{module}\.(\w+)"', html))
        public = set(importlib.import_module(f"rubjax.{module}").__all__)
        assert public <= shown, f"docs/api/{module}.md does not show {public - shown}"
