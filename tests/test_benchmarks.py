"""The benchmark scripts' own bookkeeping (their figures come from the pipeline and are checked by its tests)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_bands_are_attached_only_to_the_rows_whose_figures_a_new_verification_gives(tmp_path, capsys):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import wheels
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    bands = [{"lo_mm": 0.0, "hi_mm": 1.0, "area_share": 0.2, "within_tol": 0.3, "untouched": 0.1, "mean_um": 50.0},
             {"lo_mm": 1.0, "hi_mm": None, "area_share": 0.8, "within_tol": 0.7, "untouched": 0.0, "mean_um": 78.0}]
    joints = [{**bands[0], "within_tol": 0.9}]
    rows = [{"model": "same", "within_tol_reachable": 0.62}, {"model": "other", "within_tol_reachable": 0.62},
            {"model": "gone", "within_tol_reachable": 0.5, "edge_bands": bands[:1]},
            {"model": "older", "within_tol_reachable": 0.4, "joint_bands": joints}]
    for name, within, extra in (("same", 0.62, {"joint_bands": joints}), ("other", 0.6200001, {"joint_bands": joints}),
                                ("older", 0.4, {})):
        (tmp_path / f"wheels_{name}").mkdir()
        (tmp_path / f"wheels_{name}" / "verify.json").write_text(
            json.dumps({"within_tol_reachable": within, "edge_bands": bands, **extra}))
    wheels.attach_bands(rows, tmp_path)
    assert rows[0]["edge_bands"] == bands and rows[0]["joint_bands"] == joints
    assert "edge_bands" not in rows[1] and "joint_bands" not in rows[1]   # another plan's figures: not this row's
    assert rows[2]["edge_bands"] == bands[:1]             # no plan to verify: the row keeps what it had
    assert rows[3]["edge_bands"] == bands and rows[3]["joint_bands"] == joints   # a verify.json without joint bands
    said = capsys.readouterr().out
    assert "other:" in said and "gone:" in said and "same:" not in said and "older:" not in said
    assert wheels._verified(tmp_path / "wheels_same")["edge_bands"] == bands and wheels._verified(tmp_path) == {}


def test_the_band_table_puts_each_band_in_its_own_column_when_a_row_has_fewer(tmp_path):
    """A plan's verify.json leaves out a band that holds none of its points; its row's other bands stay under their
    own heads and the missing one reads "-"."""
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import results_md
    finally:
        sys.path.remove(str(ROOT / "scripts"))

    def band(lo, hi, within):
        return {"lo_mm": lo, "hi_mm": hi, "area_share": 0.5, "within_tol": within, "untouched": 0.0, "mean_um": 80.0}
    blank = {k: None for k in ("commit", "scale", "exit", "reachable_share", "within_tol_reachable",
                               "within_tol_face", "max_over_um", "over_points", "collisions", "wall_s", "error")}
    rows = [{**blank, "model": "wide", "planned": True, "axis": "",
             "edge_bands": [band(0.0, 1.0, 0.1), band(1.0, 8.0, 0.2), band(8.0, None, 0.3)]},
            {**blank, "model": "narrow", "planned": True, "axis": "",
             "edge_bands": [band(0.0, 1.0, 0.4), band(1.0, 8.0, 0.5)], "joint_bands": [band(8.0, None, 0.6)]}]
    lines = results_md.wheels({"rows": rows})
    joints = [line for line in lines if "`joint_bands`" in line]
    assert len(joints) == 1 and lines[lines.index(joints[0]) + 2] == "| model | 8+ mm |"
    assert lines[lines.index(joints[0]) + 4] == "| narrow | 50.0 % / 60.0 % / 0.0 % |"
    table = [line for line in lines if line.startswith("| model | 0-1 mm")]
    assert table == ["| model | 0-1 mm | 1-8 mm | 8+ mm |"]
    at = lines.index(table[0])
    assert lines[at + 2] == "| wide | 50.0 % / 10.0 % / 0.0 % | 50.0 % / 20.0 % / 0.0 % | 50.0 % / 30.0 % / 0.0 % |"
    assert lines[at + 3] == "| narrow | 50.0 % / 40.0 % / 0.0 % | 50.0 % / 50.0 % / 0.0 % | - |"
