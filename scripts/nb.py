"""Write a notebook from a list of (kind, source) cells: `python scripts/nb.py` is not needed by users;
the notebooks are committed.  Used as a library by the notebook sources in notebooks/src/."""
from __future__ import annotations

import sys
from pathlib import Path

import nbformat


def write(path: str | Path, cells: list[tuple[str, str]]) -> None:
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbformat.v4.new_markdown_cell(src) if kind == "md" else nbformat.v4.new_code_cell(src)
                for kind, src in cells]
    nbformat.write(nb, str(path))


if __name__ == "__main__":
    sys.exit("import this module from a notebook source script")
