"""The whole loop after grinding on simulated parts: grind, scan, measure, calibrate, rework, judged by the truth.

A part is planned (coarse planning settings with the feed refinement and two verify-and-tighten rounds, the
default verifier), then "ground": its program replayed by the verifier with a process that the plan did not
know (a lower Preston coefficient, paper wear, a force rise at touch-down) at a finer resolution and on other
points than the plan's.  The scan of that surface (noise, outliers, a rigid misalignment) is measured, the
process model calibrated on it, and the rework planned with the calibrated model from the measurement.  The
rework's program is then replayed with the true process on the truly ground surface: the figures a process
engineer would see after the second grind, which no optimiser saw.

    python benchmarks/rework.py --json results/rework.json
"""
from __future__ import annotations

import dataclasses
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import parser, write_json  # noqa: E402
from calibrate import TRUTH, _config, _part, ground  # noqa: E402

CASES = [
    # name, part, K factor, wear [1/s], rise [s], noise [um], outliers, rotation [deg], translation [mm], seed,
    # the rework's touch-downs ([process] touch_down; the first grind's hold)
    ("plate, K 15 % low, wear", "plate", 0.85, 2e-3, 0.0, 5.0, 0.01, (1.0, -2.0, 3.0), (4.0, 2.0, -3.0), 21, "hold"),
    ("plate, K 15 % low, wear, rise 0.25 s", "plate", 0.85, 2e-3, 0.25, 5.0, 0.01, (1.0, -2.0, 3.0), (4.0, 2.0, -3.0),
     21, "hold"),
    ("plate, K 15 % low, wear, rise 0.25 s, rework touching down moving", "plate", 0.85, 2e-3, 0.25, 5.0, 0.01,
     (1.0, -2.0, 3.0), (4.0, 2.0, -3.0), 21, "moving"),
    ("small hub, K 10 % low, wear", "hub", 0.90, 1e-3, 0.0, 5.0, 0.01, (-2.0, 1.0, 8.0), (-3.0, 5.0, 2.0), 22,
     "hold"),
]


def case(row) -> dict:
    from hubopt.measure.calibrate import calibrate
    from hubopt.measure.measurement import measure
    from hubopt.measure.prior import Prior
    from hubopt.measure.scan import Scan
    from hubopt.model.figures import depth_stats
    from hubopt.pipeline.measurement import rework
    from hubopt.pipeline.outcome import plan_and_verify
    from hubopt.pipeline.plan import verify_trajectory
    from hubopt.verify.verifier import Resolution, verify
    name, kind, kf, wear, rise, noise, outliers, rot, shift, seed, touch_down = row
    mesh, axis = _part(kind)
    cfg = _config(kind)
    cfg = dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, refine="face", tighten_rounds=2))
    model = Path(tempfile.mkdtemp()) / f"{kind}.stl"            # a rework plans on the plan's model file
    mesh.export(model)
    first = plan_and_verify(model, cfg, axis=(0.0, 0.0, 1.0) if axis == "z" else axis)
    planned, face = first.planned, first.planned.face
    replay = verify_trajectory(planned.plan.trajectory, face, cfg, cfg.plan.seed, basis_bin_s=2.0)
    truth_p, truth_pts, truth, scan = ground(planned, cfg, row[:10])
    m = measure(replay.points.points_mm, replay.points.area_mm2, replay.depth_um, face.part_mesh, cfg.process,
                Scan(scan, name), seed=0)
    cal = calibrate(replay.basis, m.depth_um, replay.points.points_mm, replay.points.area_mm2, cfg.process)
    calibrated = dataclasses.replace(cfg, process=dataclasses.replace(cal.process(cfg.process), touch_down=touch_down))
    t0 = time.perf_counter()
    fix = rework(planned.plan, Prior(m.points_mm, m.depth_um), calibrated)
    rework_s = time.perf_counter() - t0
    # The second grind: the rework's program with the true process (its wear clock from a fresh paper) at the
    # rework's force on the truly ground surface, at the truth's points and resolution.
    force = fix.planned.plan.config.process.force_n               # the rework's program runs at its own force
    second = verify(fix.planned.plan.trajectory, dataclasses.replace(truth_p, force_n=force, touch_down=touch_down),
                    face.part_mesh,
                    truth_pts, Resolution(**TRUTH), prior_um=truth.depth_um)
    p = cfg.process
    measured = depth_stats(m.depth_um[m.measured], p.target_depth_um, p.max_over_um,
                           weights=m.area_mm2[m.measured])
    f = fix.figures
    out = {"case": name, "true": {"preston_k": truth_p.preston_k, "wear_per_s": wear, "landing_rise_s": rise},
           "rework_touch_down": touch_down,
           "calibrated_preston_k": cal.preston_k, "first_grinding_s": first.figures["grinding_s"],
           "first_true_within_tol": truth.stats.within_tol, "first_true_mr_um": truth.stats.mr_um,
           "measured_within_tol": measured.within_tol,
           "rework_force_n": fix.planned.plan.config.process.force_n, "rework_passes": f["passes"],
           "rework_grinding_s": f["grinding_s"], "rework_planning_s": rework_s,
           "rework_verified_within_tol": f["within_tol"], "rework_verified_over_points": f["over_points"],
           "rework_gate_passed": f["gate"]["passed"], "rework_gate_reasons": f["gate"].get("reasons", []),
           "second_true_within_tol": second.stats.within_tol, "second_true_mr_um": second.stats.mr_um,
           "second_true_max_over_um": second.stats.max_over_um, "second_true_over_points": second.over_points,
           "first_true_over_points": truth.over_points}
    print(f"{name}: true first grind {100 * truth.stats.within_tol:.1f} % within tolerance (measured "
          f"{100 * measured.within_tol:.1f} %); rework {f['passes']} passes at {out['rework_force_n']:.3g} N, "
          f"{f['grinding_s']:.0f} s, verified {100 * f['within_tol']:.1f} %; true second grind "
          f"{100 * second.stats.within_tol:.1f} %, {second.over_points} points over (first {truth.over_points}), "
          f"up to {second.stats.max_over_um:.1f} um", flush=True)
    return out


def main() -> None:
    ap = parser(__doc__, "results/rework.json")
    args = ap.parse_args()
    import logging
    logging.basicConfig(level=logging.WARNING)
    cases = CASES[:1] if args.quick else CASES
    write_json(args.json, {"cases": [case(row) for row in cases]})


if __name__ == "__main__":
    main()
