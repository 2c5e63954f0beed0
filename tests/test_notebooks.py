"""The notebooks: each saved with its figures and built from its source in notebooks/src/ (scripts/nb.py), and
each runs headless from top to bottom (an error in any cell fails the test)."""
from __future__ import annotations

import runpy
import sys
import types
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def _source_cells(notebook: Path) -> list[tuple[str, str]]:
    """The (kind, source) cells that notebooks/src/<name>.py writes, captured without executing them."""
    captured = []
    fake = types.ModuleType("nb")
    fake.write = lambda path, cells, **kw: captured.extend(cells)
    saved, path = sys.modules.get("nb"), list(sys.path)
    sys.modules["nb"] = fake
    try:
        runpy.run_path(str(ROOT / "notebooks" / "src" / f"{notebook.stem}.py"), run_name="__main__")
    finally:
        sys.path[:] = path
        if saved is None:
            sys.modules.pop("nb", None)
        else:
            sys.modules["nb"] = saved
    return captured


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_its_source_with_figures_saved(path):
    nb = nbformat.read(str(path), as_version=4)
    cells = [("md" if c.cell_type == "markdown" else "code", c.source) for c in nb.cells]
    assert cells == _source_cells(path), "rebuild it: .venv/bin/python scripts/nb.py " + f"{path.stem}.py"
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if "image/png" in o.get("data", {})]
    assert images, "saved without its figures"
    assert all(c.get("execution_count") for c in nb.cells if c.cell_type == "code")


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path, monkeypatch):
    """Executed again, with figures drawn by Agg and not rendered (the saved notebook holds them)."""
    monkeypatch.setenv("MPLBACKEND", "agg")
    nb = nbformat.read(str(path), as_version=4)
    client = NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors


def test_there_are_notebooks():
    assert len(NOTEBOOKS) >= 6
