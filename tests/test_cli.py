"""The command line: the demo writes its files; bad input is a one-line error, exit 2, nothing written."""
from __future__ import annotations

import json

from hubopt.cli import main


def test_footprint_demo_writes_its_files(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["--quiet", "footprint", "--force", "12", "--out", str(out)]) == 0
    data = json.loads((out / "footprint.json").read_text())
    f = data["forces"]["12N"]
    assert 35 < f["patch_width_mm"] < 46 and 5 < f["patch_length_mm"] < 8
    assert (out / "footprint_12N.png").stat().st_size > 10_000


def test_bad_input_is_refused_and_nothing_is_written(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["--quiet", "layout", str(tmp_path / "missing.stl"), "--out", str(out)]) == 2
    assert "not found" in capsys.readouterr().err
    assert not out.exists()
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[process]\nforce = 12\n")
    assert main(["--quiet", "footprint", "--config", str(cfg), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "unknown key" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
