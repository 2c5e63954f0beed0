"""The benchmark scripts' own bookkeeping (their figures come from the pipeline and are checked by its tests)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_edge_bands_are_attached_only_to_the_rows_whose_figures_a_new_verification_gives(tmp_path, capsys):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import wheels
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    bands = [{"lo_mm": 0.0, "hi_mm": 1.0, "area_share": 0.2, "within_tol": 0.3, "untouched": 0.1, "mean_um": 50.0},
             {"lo_mm": 1.0, "hi_mm": None, "area_share": 0.8, "within_tol": 0.7, "untouched": 0.0, "mean_um": 78.0}]
    rows = [{"model": "same", "within_tol_reachable": 0.62}, {"model": "other", "within_tol_reachable": 0.62},
            {"model": "gone", "within_tol_reachable": 0.5, "edge_bands": bands[:1]}]
    for name, within in (("same", 0.62), ("other", 0.6200001)):
        (tmp_path / f"wheels_{name}").mkdir()
        (tmp_path / f"wheels_{name}" / "verify.json").write_text(
            json.dumps({"within_tol_reachable": within, "edge_bands": bands}))
    wheels.attach_bands(rows, tmp_path)
    assert rows[0]["edge_bands"] == bands
    assert "edge_bands" not in rows[1]                    # another plan's figures: not this row's bands
    assert rows[2]["edge_bands"] == bands[:1]             # no plan to verify: the row keeps what it had
    said = capsys.readouterr().out
    assert "other:" in said and "gone:" in said and "same:" not in said
    assert wheels._verified(tmp_path / "wheels_same")["edge_bands"] == bands and wheels._verified(tmp_path) == {}
