"""The verifier on every shipped model, greedy and global: its figures, the planner's own prediction beside
them, their RMS difference at the verifier's points, the verifier's wall time, and its change when its
resolution is halved.

Each (model, mode) is planned by ``hubopt plan`` into ``DIR/verify_<model>_<mode>/`` (or read from a folder
given with ``--plans``), then verified again, cold (no pose kept from the plan's own rounds), at the default
resolution and, with ``--converge``, at the finer one (half the element size, station and integration steps).
Each case records the checkout's commit (plan folders given with ``--plans`` should come from the same one).
Targets: no verified point above wanted + over-grind; on the default hub, planned with the default spacing, at
least 92 % of the face within tolerance, verified; the verifier under 60 s on the default hub; halving its
resolution changes the depth by under 0.5 um RMS (None: not measured in the run).

    python benchmarks/verify.py --json results/verify.json [--models hub5 hub10_twin] [--modes greedy global]
    python benchmarks/verify.py --plans out/ other/ --json results/verify.json   # folders already planned
    python benchmarks/verify.py --plans --merge a.json b.json --json results/verify.json  # join runs
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import commit, parser, write_json  # noqa: E402


def verify_folder(folder: Path, converge: bool) -> dict:
    """The verifier's figures of the plan in ``folder`` (and of the finer resolution)."""
    import numpy as np

    from hubopt.geometry.passes import SurfaceLifter
    from hubopt.io.export import load_plan
    from hubopt.pipeline.plan import load_face
    from hubopt.pipeline.reach import reach_map
    from hubopt.pipeline.verification import verify_face
    from hubopt.verify.verifier import forget_force_balance, part_mesh, verify
    plan = load_plan(folder / "plan.json")
    _, _, face = load_face(plan.model, plan.config, scale=plan.scale, model_to_wheel=plan.model_to_wheel)
    summary = json.loads((folder / "summary.json").read_text()) if (folder / "summary.json").is_file() else {}
    # The plan verified again, cold: the verifier keeps the part's solved poses for the next verification
    # (a plan's last round finds most of them solved), so its wall time here is that of a first verification.
    reach = reach_map(face, SurfaceLifter(face.mesh), plan.config)
    forget_force_balance()
    t0 = time.perf_counter()
    v = verify_face(plan, face, reach=reach)
    ver = dict(v.to_dict(), wall_s=time.perf_counter() - t0)
    points = v.points
    row = {"model": Path(plan.model).stem, "spacing": plan.config.plan.spacing, "commit": commit(),
           "within_tol": ver["within_tol"],
           "max_over_um": ver["max_over_um"], "over_points": ver["over_points"],
           "planner_vs_verifier_rms_um": summary.get("planner_vs_verifier_rms_um"),
           "planner_within_tol": summary.get("planner", {}).get("within_tol", summary.get("within_tol")),
           "planner_max_over_um": summary.get("planner", {}).get("max_over_um", summary.get("max_over_um")),
           "verify_wall_s": ver["wall_s"], "points": ver["points"], "steps": ver["steps"], "stations": ver["stations"],
           "tighten_rounds": summary.get("tighten_rounds", []), "planning_s": summary.get("planning_s"),
           "gate_passed": summary.get("gate", {}).get("passed")}
    if converge:
        t0 = time.perf_counter()
        fine = verify(plan.trajectory, plan.config.process, part_mesh(face), points, plan.config.verify.finer())
        d = fine.depth_um - v.depth_um
        edge = points.edge_mm <= plan.config.verify.edge_band_mm
        row["finer"] = {"within_tol": fine.stats.within_tol, "max_over_um": fine.stats.max_over_um,
                        "over_points": fine.over_points, "depth_change_rms_um": float(np.sqrt(np.mean(d ** 2))),
                        "depth_change_rms_edge_um": float(np.sqrt(np.mean(d[edge] ** 2))),
                        "depth_change_max_um": float(np.abs(d).max()), "wall_s": time.perf_counter() - t0}
    return row


def main() -> None:
    ap = parser(__doc__.splitlines()[0], "results/verify.json")
    ap.add_argument("--models", nargs="+", default=["hub5", "half_hub5", "hub6_swept", "hub10_twin"])
    ap.add_argument("--modes", nargs="+", default=["greedy", "global"])
    ap.add_argument("--plans", nargs="*", help="plan folders to verify instead of planning")
    ap.add_argument("--out", default="results", help="where the plans are written")
    ap.add_argument("--converge", action="store_true", help="also verify at the finer resolution")
    ap.add_argument("--merge", nargs="*", default=[], help="JSON files of other runs whose cases to add")
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    folders = [Path(p) for p in args.plans] if args.plans is not None else []
    if args.plans is None:
        from hubopt.geometry.hubgen import shipped_model_path
        for model in args.models:
            for mode in args.modes:
                folder = Path(args.out) / f"verify_{model}_{mode}"
                run = subprocess.run([sys.executable, "-m", "hubopt.cli", "--quiet", "plan",
                                      str(shipped_model_path(model)), "--spacing", mode, "--out", str(folder),
                                      "--overwrite"])
                if run.returncode not in (0, 3):          # 3: written, but it fails the quality gate
                    sys.exit(f"verify.py: planning {model} ({mode}) failed with exit status {run.returncode}")
                folders.append(folder)
    rows = []
    for folder in folders:
        row = verify_folder(folder, args.converge)
        rows.append(row)
        write_json(args.json, {"cases": rows, "partial": True})
        print(f"{row['model']} {row['spacing']}: verified {row['within_tol']:.1%} within tolerance, largest over-grind "
              f"{row['max_over_um']:.2f} um at {row['over_points']} points (planner {row['planner_within_tol']:.1%}, "
              f"{row['planner_max_over_um']:.2f} um); verifier {row['verify_wall_s']:.0f} s"
              + (f"; finer: depth change {row['finer']['depth_change_rms_um']:.2f} um RMS" if "finer" in row else ""))
    for other in args.merge:
        rows += json.loads(Path(other).read_text())["cases"]
    from hubopt.pipeline.config import PlanConfig
    default = [r for r in rows if r["model"] == "hub5" and r["spacing"] == PlanConfig().spacing]
    finer = [r["finer"]["depth_change_rms_um"] for r in rows if "finer" in r]
    # None: not measured in this run
    write_json(args.json, {"cases": rows,
                           "targets": {"no_verified_over_grind": all(r["over_points"] == 0 for r in rows),
                                       "default_hub_within_tol_92_pct": (all(r["within_tol"] >= 0.92 for r in default)
                                                                         if default else None),
                                       "verify_under_60_s_default_hub": all(r["verify_wall_s"] < 60 for r in rows
                                                                            if r["model"] == "hub5"),
                                       "converged_under_0_5_um_rms": all(f < 0.5 for f in finer) if finer else None}})


if __name__ == "__main__":
    main()
