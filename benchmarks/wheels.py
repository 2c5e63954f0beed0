"""Every shipped model and every real wheel in ``../shared/wheels/`` planned as a new user would: ``hubopt plan``
with no flag but the units' scale (the wheel frame found by ``--axis auto``), and the verified figures.

For each model: whether it planned, the error line when it did not, the wheel frame found, the reachable share
of the face, the verified share within tolerance over the reachable face and over the whole face, the largest
verified over-grind, the poses where the tool strikes the part, the quality gate and the wall time.  Targets:
every wheel planned without ``--axis``; no collision; at least 90 % of the reachable face within tolerance and
no point over the limit.

The scale of each real wheel is the one its folder's README gives ("scale to mm" table); a wheel without one
is planned at scale 1.  The folder is optional: without it only the shipped models run.

    python benchmarks/wheels.py --json results/wheels.json [--models hub5 deepdish_12spoke_rcscale_mm]
    python benchmarks/wheels.py --merge a.json b.json --models --json results/wheels.json   # join runs
    python benchmarks/wheels.py --config cross.toml --json cross.json     # another configuration
    python benchmarks/wheels.py --merge results/wheels.json --models --bands OUT --json results/wheels.json

Each row also holds the verified reachable face by distance to the face's edge and to a joint between
sub-regions, over the reachable face and over its part away from the edge (``edge_bands``, ``joint_bands``,
``joint_bands_off_edge``, from the plan's ``verify.json``); ``--bands OUT`` attaches them to
rows planned before they were written, from their plans in ``OUT`` verified again by ``hubopt verify``, where
that verification gives the row's figure exactly.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import ROOT, commit, parser, write_json  # noqa: E402

from hubopt.verify.verifier import BAND_TABLES  # noqa: E402

WHEELS = ROOT.parent / "shared" / "wheels"
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb")
BANDS = tuple(key for key, _, _ in BAND_TABLES)
"""The band lists of a plan's verify.json that a row holds: by distance to the face's edge, to a joint, and to a
joint over the face away from its edge."""


def real_wheels(folder: Path = WHEELS) -> dict[str, tuple[Path, float]]:
    """The real wheels in ``folder`` by name: (file, scale to mm from the README's table, else 1)."""
    if not folder.is_dir():
        return {}
    scales = {}
    readme = folder / "README.md"
    if readme.is_file():
        for m in re.finditer(r"^\|\s*`?([^|`]+?\.(?:obj|stl|ply|off|glb))`?\s*\|\s*([0-9.]+)", readme.read_text(),
                             re.MULTILINE | re.IGNORECASE):
            scales[m.group(1).strip()] = float(m.group(2))
    return {p.stem: (p, scales.get(p.name, 1.0)) for p in sorted(folder.iterdir())
            if p.suffix.lower() in MESH_SUFFIXES}


def all_models() -> dict[str, tuple[Path, float]]:
    from hubopt.geometry.hubgen import MODELS, shipped_model_path
    out = {name: (Path(shipped_model_path(name)), 1.0) for name in MODELS}
    out.update(real_wheels())
    return out


def plan_one(name: str, path: Path, scale: float, out: Path, timeout_s: float, config: str | None = None) -> dict:
    """Plan one model with ``hubopt plan`` (its own process; ``config``: a TOML file for its ``--config``) and read
    what it wrote."""
    folder = out / f"wheels_{name}"
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "hubopt.cli", "--quiet", "plan", str(path), "--out", str(folder), "--overwrite"]
    if scale != 1.0:
        cmd += ["--scale", f"{scale:g}"]
    if config:
        cmd += ["--config", config]
    try:
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        code, err = run.returncode, run.stderr.strip().splitlines()
    except subprocess.TimeoutExpired:
        code, err = None, [f"timed out after {timeout_s:.0f} s"]
    settings = Path(config).read_text().strip() if config else None      # its text: a path says nothing later
    row = {"model": name, "commit": commit(), "file": path.name, "scale": scale, "config": settings, "exit": code,
           "planned": code in (0, 3),
           "error": err[-1] if (err and code not in (0,)) else None, "wall_s": time.perf_counter() - t0,
           "axis": None, "reachable_share": None, "within_tol_reachable": None, "within_tol_face": None,
           "max_over_um": None, "over_points": None, "collisions": None, "gate_passed": None}
    summary = folder / "summary.json"
    if row["planned"] and summary.is_file():
        s = json.loads(summary.read_text())
        row.update({"axis": s["frame"]["why"], "reachable_share": s["reachable_share"],
                    "within_tol_reachable": s["within_tol_reachable"], "within_tol_face": s["within_tol_face"],
                    "max_over_um": s["max_over_um"], "over_points": s["over_points"], "collisions": s["collisions"],
                    "gate_passed": s["gate"]["passed"], "clearance": s.get("clearance"),
                    "reachable_along_passes_share": s.get("reachable_along_passes_share"),
                    "reachable_held_off_share": s.get("reachable_held_off_share"),
                    "planning_s": s["planning_s"], "program_s": s.get("total_s"), "air_s": s.get("air_s")})
        v = _verified(folder)
        row.update({key: v.get(key) for key in BANDS})
    return row


def _verified(folder: Path) -> dict:
    """The figures of the plan's ``verify.json`` in ``folder`` (empty without one); its :data:`BANDS`: the verified
    reachable face by distance to the face's edge and to a joint (absent from a hubopt that did not write them)."""
    verify = folder / "verify.json"
    return json.loads(verify.read_text()) if verify.is_file() else {}


def attach_bands(rows: list[dict], out: Path) -> None:
    """Attach to each row the band tables (:data:`BANDS`) of ``out/wheels_<model>/verify.json`` (``hubopt verify``
    run again on the row's own plan) when that verification reproduces the row's share within tolerance over the
    reachable face exactly; a row whose plan is missing or whose figure differs keeps what it had, and is named."""
    for row in rows:
        folder = out / f"wheels_{row['model']}"
        v = _verified(folder)
        within = v.get("within_tol_reachable")
        if within is not None and within == row.get("within_tol_reachable"):
            row.update({key: v[key] for key in BANDS if v.get(key) is not None})
        else:
            print(f"{row['model']}: no bands attached ({folder / 'verify.json'} is missing, or gives "
                  f"{v.get('within_tol_reachable')!r} within tolerance against the row's "
                  f"{row.get('within_tol_reachable')!r})")


def main() -> None:
    ap = parser(__doc__.splitlines()[0], "results/wheels.json")
    ap.add_argument("--models", nargs="*", help="names to run (default: all; none with --merge alone)")
    ap.add_argument("--out", default="results", help="where the plans are written")
    ap.add_argument("--timeout", type=float, default=5400.0, help="wall-time limit of one plan [s]")
    ap.add_argument("--merge", nargs="*", default=[], help="JSON files of other runs whose rows to add")
    ap.add_argument("--config", help="TOML file passed to every plan's --config (default: none, the defaults)")
    ap.add_argument("--bands", help="a folder of the rows' plans verified again (hubopt verify): attach their edge "
                                    "and joint bands to the rows whose figures they reproduce")
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    models = all_models()
    names = list(models) if args.models is None else args.models
    unknown = sorted(set(names) - set(models))
    if unknown:
        sys.exit(f"wheels.py: unknown model(s) {unknown}; known: {sorted(models)}")
    rows = []
    for other in args.merge:                  # a model's row from a later file replaces an earlier one
        new = json.loads(Path(other).read_text())["rows"]
        rows = [r for r in rows if r["model"] not in {n["model"] for n in new}] + new
    for name in names:
        path, scale = models[name]
        row = plan_one(name, path, scale, Path(args.out), args.timeout, args.config)
        rows = [r for r in rows if r["model"] != name] + [row]
        write_json(args.json, {"rows": rows, "partial": True})
        if row["planned"] and row["within_tol_reachable"] is not None:
            print(f"{name}: {row['reachable_share']:.1%} reachable, {row['within_tol_reachable']:.1%} of it within "
                  f"tolerance ({row['within_tol_face']:.1%} of the face), largest over-grind {row['max_over_um']:.1f} "
                  f"um, {row['collisions']} collisions, {row['wall_s']:.0f} s; {row['axis']}")
        else:
            print(f"{name}: not planned: {row['error']}")
    if args.bands:
        attach_bands(rows, Path(args.bands))
    rows = sorted(rows, key=lambda r: r["model"])        # the table by name, however the runs were joined
    real = [r for r in rows if r["model"] in real_wheels()]
    not_run = sorted(set(models) - {r["model"] for r in rows})
    write_json(args.json, {"rows": rows, "not_run": not_run, "targets": {
        # unknown (None) while a real wheel has not been run
        "every_wheel_planned": (all(r["planned"] for r in real) if real else None)
        if not set(real_wheels()) & set(not_run) else None,
        "no_collision": all(r["collisions"] == 0 for r in rows if r["planned"]),
        "reachable_within_tol_90_pct": all((r["within_tol_reachable"] or 0) >= 0.90 for r in rows if r["planned"]),
        "no_point_over": all(r["over_points"] == 0 for r in rows if r["planned"])}})


if __name__ == "__main__":
    main()
