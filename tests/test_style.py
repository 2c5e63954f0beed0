"""The code passes ruff (pyproject's settings: no print in the library, no unused imports, line length)."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_passes():
    exe = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    assert exe, "ruff is in the dev extra: make test installs it"
    res = subprocess.run([exe, "check", "hubopt", "benchmarks", "tests", "models"], cwd=ROOT,
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
