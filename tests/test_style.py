"""The code passes ruff (pyproject's settings: no print in the library, no unused imports, line length)."""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_passes():
    exe = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    assert exe, "ruff is in the dev extra: make test installs it"
    res = subprocess.run([exe, "check", "hubopt", "benchmarks", "tests", "models", "scripts"], cwd=ROOT,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr


# The layers of hubopt, bottom up: a module may import from its own layer and the layers below it only.
LAYERS = [("errors", "params"), ("model",), ("geometry",), ("planning", "paper"), ("motion",),
          ("verify", "cell", "measure"), ("pipeline",), ("io",), ("batch",), ("cli",)]


def _layer(module: str) -> int:
    top = module.split(".")[1] if module.startswith("hubopt.") else module
    for rank, names in enumerate(LAYERS):
        if top in names:
            return rank
    raise AssertionError(f"hubopt.{top} is in no layer of LAYERS")


def test_imports_run_downward():
    """Every import of a hubopt module (at the top or inside a function) is of its own layer or one below."""
    import ast
    wrong = []
    for path in sorted((ROOT / "hubopt").rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if len(parts) == 1:
            continue                                        # the package's own __init__
        here = ".".join(parts)
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.ImportFrom):
                continue
            if node.level:
                keep = len(parts) - node.level + (path.name == "__init__.py")
                base = parts[:keep]
                target = ".".join(base + ([node.module] if node.module else []))
            elif node.module and node.module.startswith("hubopt"):
                target = node.module
            else:
                continue
            if target == "hubopt":
                continue
            if _layer(target) > _layer(here):
                wrong.append(f"{here} imports {target}")
    assert wrong == []


HISTORY = re.compile(r"\bsession \d|\bsessions? [0-9]+|\b(January|February|March|April|May|June|July|August|September|"
                     r"October|November|December) 20\d\d\b|\buntil (session|\w+ 20\d\d)|\b(earlier|previous|"
                     r"superseded|older) (figures|results|versions? of the model)", re.IGNORECASE)


def test_project_text_has_no_development_history():
    """README, docs, the package and the notebook sources describe the software as it is: no numbered work
    sessions, no dated changes, no "until ..." (history lives in git)."""
    files = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md")), *sorted((ROOT / "hubopt").rglob("*.py")),
             *sorted((ROOT / "notebooks" / "src").rglob("*.py"))]
    hits = [f"{f.relative_to(ROOT)}:{k + 1}: {line.strip()}" for f in files
            for k, line in enumerate(f.read_text().splitlines()) if HISTORY.search(line)]
    assert len(files) > 40
    assert hits == []


def test_results_page_is_generated_from_the_results():
    """docs/results.md is what scripts/results_md.py makes of results/*.json: no figure in it goes stale."""
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import results_md
    finally:
        sys.path.remove(str(ROOT / "scripts"))
    assert (ROOT / "docs" / "results.md").read_text() == results_md.page()
