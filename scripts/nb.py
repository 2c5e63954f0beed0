"""Build the notebooks from their sources in notebooks/src/, execute them and save them with their outputs
(figures visible on opening): ``.venv/bin/python scripts/nb.py`` rebuilds all of them,
``.venv/bin/python notebooks/src/06_full_hub.py`` one.  The tests execute the saved notebooks again."""
from __future__ import annotations

import runpy
import sys
from pathlib import Path

import nbformat
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]


def _figure_value(output: dict) -> bool:
    """Whether a cell output is the value of an expression that is a matplotlib Figure."""
    text = str(output.get("data", {}).get("text/plain", ""))
    return output.get("output_type") == "execute_result" and text.startswith("<Figure")


def write(path: str | Path, cells: list[tuple[str, str]], timeout_s: int = 1200) -> None:
    """Write the notebook of (kind, source) cells ("md" or "code") to ``path``, executed in a fresh kernel
    whose working folder is a temporary one (what a notebook writes does not land in the repository)."""
    import tempfile
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbformat.v4.new_markdown_cell(src) if kind == "md" else nbformat.v4.new_code_cell(src)
                for kind, src in cells]
    with tempfile.TemporaryDirectory() as tmp:
        NotebookClient(nb, timeout=timeout_s, kernel_name="python3", resources={"metadata": {"path": tmp}}).execute()
    for cell in nb.cells:                      # keep the outputs, drop what changes from run to run
        cell.get("metadata", {}).pop("execution", None)
        outs = cell.get("outputs", [])
        if any(o.get("output_type") == "display_data" and "image/png" in o.get("data", {}) for o in outs):
            # A cell ending in a plotting call shows its Figure twice (its value and the inline backend's).
            cell["outputs"] = [o for o in outs if not _figure_value(o)]
    nbformat.write(nb, str(path))


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "scripts"))
    names = sys.argv[1:] or sorted(p.name for p in (ROOT / "notebooks" / "src").glob("*.py"))
    for name in names:
        print(f"building {name}", flush=True)
        runpy.run_path(str(ROOT / "notebooks" / "src" / name), run_name="__main__")
