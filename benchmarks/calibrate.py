"""Measurement and calibration on simulated ground parts, and what wear and landings do to a verified plan.

A part is planned (coarse planning settings, the default verifier), then "ground": its program replayed by the
verifier with a known process (Preston coefficient, paper wear, force rise at touch-down) at a finer resolution
and on other points than the plan's own replay.  The scan is that surface sampled every 0.3 mm with Gaussian noise
along the normal, outliers and a rigid misalignment.  ``hubopt.measure`` registers the scan and reads the depth;
the calibration fits K, the wear rate and the rise time.  For every case: the registration's errors, the measured
depth against the simulated (at the plan's points), and the fitted coefficients against the true ones.

With ``--plan DIR`` (a folder that ``hubopt plan`` wrote, e.g. ``out`` after ``make run``), the plan's verified
figures again with paper wear and with a force rise at touch-down that the plan ignored.

    python benchmarks/calibrate.py --plan out --json results/calibrate.json
"""
from __future__ import annotations

import dataclasses
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import parser, write_json  # noqa: E402

CASES = [
    # name, part, K factor, wear [1/s], rise [s], noise [um], outliers, rotation [deg], translation [mm], seed
    ("plate, 5 um", "plate", 1.10, 2e-3, 0.30, 5.0, 0.01, (1.0, 2.0, -4.0), (-5.0, 3.0, 2.0), 11),
    ("plate, 10 um, 2 % outliers", "plate", 0.92, 4e-3, 0.20, 10.0, 0.02, (-3.0, 1.0, 6.0), (8.0, -6.0, 5.0), 12),
    ("small hub, 5 um", "hub", 1.15, 1e-3, 0.30, 5.0, 0.01, (2.0, -1.0, 5.0), (4.0, 4.0, -3.0), 13),
    ("small hub, 20 deg turned", "hub", 1.05, 2e-3, 0.25, 5.0, 0.01, (0.0, 0.0, 20.0), (10.0, -5.0, 0.0), 14),
]


def _part(kind: str):
    import trimesh

    from hubopt.geometry.hubgen import HubSpec, build_hub
    if kind == "plate":
        box = trimesh.creation.box((200.0, 150.0, 12.0))
        box.apply_translation([0.0, 0.0, -6.0])
        hole = trimesh.creation.cylinder(radius=22.0, height=40.0, sections=128)
        hole.apply_translation([-35.0, 20.0, 0.0])
        return box.difference(hole), "z"
    spec = HubSpec(outer_radius_mm=120, flange_width_mm=25, hub_radius_mm=50, bore_radius_mm=18, dish_depth_mm=8,
                   thickness_mm=10, spokes=4, spoke_width_mm=28, window_inner_mm=55, window_outer_mm=90,
                   window_corner_mm=6, lug_holes=0, lug_circle_mm=35, lug_radius_mm=5, sections=128)
    return build_hub(spec), "auto"


def _config(kind: str):
    from hubopt.batch.example import SMALL_CONFIG
    from hubopt.pipeline.config import Config
    from hubopt.verify.verifier import Resolution
    cfg = Config.from_dict(tomllib.loads(SMALL_CONFIG)["config"])
    face = cfg.face if kind == "plate" else dataclasses.replace(cfg.face, part="wheel")
    return dataclasses.replace(cfg, face=face, verify=Resolution(),
                               process=dataclasses.replace(cfg.process, paper_change="never"))


TRUTH = {"elements": 3200, "step_mm": 1.0, "h_tol_mm": 0.001, "sub_mm": 0.25}
"""The resolution of the simulated truth (the verifier's, finer than the plans')."""


def ground(planned, cfg, row):
    """The part of ``planned`` ground by the case's true process and scanned: (true process, the truth's points,
    the truth's verification, the scan's points (n, 3) [mm])."""
    from hubopt.measure.depth import synthetic_scan
    from hubopt.verify.verifier import Resolution, verify, verify_points
    _, _, kf, wear, rise, noise, outliers, rot, shift, seed = row
    face = planned.face
    truth_p = dataclasses.replace(cfg.process, preston_k=kf * cfg.process.preston_k, wear_per_s=wear,
                                  landing_rise_s=rise)
    truth_pts = verify_points(face.region, face.mesh, Resolution(spacing_mm=0.8), seed=seed)
    truth = verify(planned.plan.trajectory, truth_p, face.part_mesh, truth_pts, Resolution(**TRUTH))
    scan = synthetic_scan(face.part_mesh, truth_pts.points_mm, truth.depth_um, noise_um=noise, outliers=outliers,
                          rotation_deg=rot, translation_mm=shift, seed=seed)
    return truth_p, truth_pts, truth, scan


def case(row) -> dict:
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    from hubopt.geometry.surface import surface_from_mesh
    from hubopt.measure.calibrate import calibrate
    from hubopt.measure.measurement import measure
    from hubopt.measure.scan import Scan
    from hubopt.pipeline.plan import plan_hub, verify_trajectory
    name, kind, kf, wear, rise, noise, outliers, rot, shift, seed = row
    mesh, axis = _part(kind)
    cfg = _config(kind)
    planned = plan_hub(surface=surface_from_mesh(mesh, kind), config=cfg, axis=axis)
    face = planned.face
    t0 = time.perf_counter()
    replay = verify_trajectory(planned.plan.trajectory, face, cfg, 0, basis_bin_s=2.0)
    replay_s = time.perf_counter() - t0
    truth_p, truth_pts, truth, scan = ground(planned, cfg, row)
    t0 = time.perf_counter()
    m = measure(replay.points.points_mm, replay.points.area_mm2, replay.depth_um, face.part_mesh, cfg.process,
                Scan(scan, name), seed=0)
    measure_s = time.perf_counter() - t0
    true_at = truth.depth_um[cKDTree(truth_pts.points_mm).query(replay.points.points_mm)[1]]
    err = (m.depth_um - true_at)[m.measured]
    t0 = time.perf_counter()
    cal = calibrate(replay.basis, m.depth_um, replay.points.points_mm, replay.points.area_mm2, cfg.process)
    calibrate_s = time.perf_counter() - t0
    R = Rotation.from_euler("xyz", rot, degrees=True).as_matrix()
    rot_err = float(np.degrees(Rotation.from_matrix(m.after.transform[:3, :3] @ R).magnitude()))
    out = {"case": name, "scan_points": len(scan), "noise_um": noise, "outliers": outliers, "rotation_deg": list(rot),
           "translation_mm": list(shift), "registration_start": m.after.start, "fit_rms_um": 1e3 * m.after.fit_rms_mm,
           "rotation_error_deg": rot_err, "measured_share": m.measured_share,
           "depth_error_p50_um": float(np.percentile(np.abs(err), 50)),
           "depth_error_p90_um": float(np.percentile(np.abs(err), 90)),
           "depth_error_rms_um": float(np.sqrt(np.mean(err ** 2))), "depth_error_mean_um": float(np.mean(err)),
           "true": {"preston_k": truth_p.preston_k, "wear_per_s": wear, "landing_rise_s": rise},
           "fitted": cal.to_dict(),
           "preston_k_error": cal.preston_k / truth_p.preston_k - 1.0,
           "wear_per_s_error": cal.wear_per_s / wear - 1.0,
           "landing_rise_s_error": cal.landing_rise_s / rise - 1.0,
           "replay_s": replay_s, "measure_s": measure_s, "calibrate_s": calibrate_s}
    print(f"{name}: K {100 * out['preston_k_error']:+.2f} %, wear {100 * out['wear_per_s_error']:+.1f} %, rise "
          f"{100 * out['landing_rise_s_error']:+.1f} %; depth error p90 {out['depth_error_p90_um']:.2f} um; "
          f"registration {rot_err:.4f} deg ({m.after.start} start); measure {measure_s:.1f} s", flush=True)
    return out


def ignored(plan_dir: str, wear: float, rise: float) -> dict:
    """The plan's verified figures, again with paper wear and with a force rise at touch-down (the tool holding
    still while it rises, or meeting the face moving)."""
    from hubopt.io.export import load_plan
    from hubopt.pipeline.plan import load_face, verify_trajectory
    plan = load_plan(Path(plan_dir) / "plan.json")
    _, _, face = load_face(plan.model, plan.config, scale=plan.scale, model_to_wheel=plan.model_to_wheel)
    rows = []
    for label, kw in (("as planned", {}), (f"paper wear {wear:g} /s", {"wear_per_s": wear}),
                      (f"force rise {rise:g} s at touch-down", {"landing_rise_s": rise}),
                      (f"force rise {rise:g} s, touching down moving",
                       {"landing_rise_s": rise, "touch_down": "moving"}),
                      ("both", {"wear_per_s": wear, "landing_rise_s": rise})):
        cfg = dataclasses.replace(plan.config, process=dataclasses.replace(plan.config.process, **kw))
        t0 = time.perf_counter()
        v = verify_trajectory(plan.trajectory, face, cfg, cfg.plan.seed)
        rows.append({"case": label, "within_tol": v.stats.within_tol, "mr_um": v.stats.mr_um,
                     "max_over_um": v.stats.max_over_um, "over_points": v.over_points, "holds": v.holds,
                     "wall_s": time.perf_counter() - t0})
        print(f"{plan_dir}, {label}: {100 * v.stats.within_tol:.1f} % within tolerance, MR {v.stats.mr_um:.2f} um, "
              f"{v.over_points} points over (up to {v.stats.max_over_um:.1f} um)", flush=True)
    return {"plan": str(plan.model), "paper_change": plan.config.process.paper_change, "rows": rows}


def main() -> None:
    ap = parser(__doc__, "results/calibrate.json")
    ap.add_argument("--plan", help="a folder that hubopt plan wrote: its verified figures with wear and landings")
    ap.add_argument("--wear", type=float, default=1e-3, help="paper wear rate for --plan [1/s]")
    ap.add_argument("--rise", type=float, default=0.3, help="force rise time at touch-down for --plan [s]")
    args = ap.parse_args()
    import logging
    logging.basicConfig(level=logging.WARNING)
    cases = CASES[:1] if args.quick else CASES
    data = {"cases": [case(row) for row in cases],
            "targets": {"preston_k_within": 0.03, "wear_per_s_within": 0.10}}
    if args.plan:
        data["ignored"] = ignored(args.plan, args.wear, args.rise)
    write_json(args.json, data)


if __name__ == "__main__":
    main()
