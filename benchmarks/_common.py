"""Shared helpers of the benchmark scripts: argument parsing, timing, the commit and JSON output."""
from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parent.parent


def commit() -> str | None:
    """The repository's commit the benchmark runs at (None outside a git checkout)."""
    try:
        run = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    except OSError:
        return None
    return run.stdout.strip() or None


def parser(description: str, default_json: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--json", default=default_json, help="where to write the figures (JSON)")
    ap.add_argument("--quick", action="store_true", help="a reduced size, for the tests")
    return ap


def timed(fn: Callable[[], Any], repeat: int = 1) -> tuple[Any, float]:
    """(result of the last call, best wall time [s] over ``repeat`` calls)."""
    best = float("inf")
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def write_json(path: str, data: dict) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(data, indent=2))
    print(f"wrote {p}")
