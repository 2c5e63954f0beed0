"""The figures of a plan and of its simulation, as the ``summary.json`` that ``hubopt plan`` writes."""
from __future__ import annotations

from typing import Any

import numpy as np

from ..model.figures import BELOW_TOL_UM, depth_stats
from .plan import Planned


def summary(planned: Planned, depth_map=None, verified=None) -> dict[str, Any]:
    """The figures of a plan: sub-regions, passes, lifts, interval length, times; the MR, RMS, share within
    tolerance and largest over-grind of the verifier (``verified``, :class:`~hubopt.pipeline.verification.Verified`)
    as the headline, with the planner's own simulation (``depth_map``) under ``"planner"``; without a
    verification, the planner's as the headline (``"figures": "planner"``)."""
    plan, seq, tm = planned.plan, planned.sequence, planned.timing
    traj = plan.trajectory
    seg_len = np.linalg.norm(np.diff(traj.points_mm, axis=0), axis=1)
    out: dict[str, Any] = {
        "model": plan.model, "spacing": plan.config.plan.spacing, "sweep": plan.config.plan.sweep,
        "sub_regions": len(plan.cells), "passes": int(sum(len(c.levels_mm) for c in plan.cells)),
        "lifts": int(seq.lifts), "interval_mm": float(seq.interval_mm),
        "contact_length_mm": float(seg_len[traj.contact_moves].sum()),
        "grinding_s": tm.contact_s, "air_s": tm.air_s, "total_s": tm.total_s,
        "waypoints": len(traj), "planning_s": plan.planning_s, **planned.stage_s,
    }
    ref = planned.refinement
    if ref is not None:
        out["refine"] = {"status": ref.status, "iterations": ref.iterations, "wall_s": ref.wall_s,
                         "retried_solves": ref.retried, "retried_solved": ref.retried_solved,
                         "model_points": int(ref.model.in_area.sum()),
                         "model_held_points": int((~ref.model.in_area).sum()), "model_poses": ref.model.poses,
                         "model_max_over_um_after": ref.after.max_over_um,
                         "model_max_over_um_held_after": (ref.held_after.max_over_um
                                                           if ref.held_after is not None else 0.0),
                         "model_within_tol_before": ref.before.within_tol,
                         "model_within_tol_after": ref.after.within_tol,
                         "model_rms_um_before": ref.before.rms_um, "model_rms_um_after": ref.after.rms_um,
                         "model_grinding_s_before": ref.before.time_s, "model_grinding_s_after": ref.after.time_s}
    if planned.tightening:
        out["tighten_rounds"] = list(planned.tightening)
    if depth_map is not None:
        s = depth_map.stats
        out["planner"] = {"mr_um": s.mr_um, "rms_um": s.rms_um, "within_tol": s.within_tol,
                          "max_over_um": s.max_over_um, "cloud_points": len(depth_map.cloud), "poses": depth_map.poses,
                          "h_min_mm": depth_map.h_range_mm[0], "h_max_mm": depth_map.h_range_mm[1],
                          "bottomed_poses": depth_map.bottomed_poses}
        out.update({k: out["planner"][k] for k in ("mr_um", "rms_um", "within_tol", "max_over_um", "bottomed_poses")})
        out["figures"] = "planner"
    out["frame"] = {"axis": list(plan.axis), "model_to_wheel": np.asarray(plan.model_to_wheel, float).tolist(),
                    "why": planned.surface.frame_why}
    out["clearance"] = dict(planned.clearance)
    if plan.prior is not None:
        pr, p = plan.prior, plan.config.process
        s = depth_stats(pr.depth_um, p.target_depth_um, p.max_over_um)
        out["rework_of"] = {"measured_points": len(pr.depth_um), "within_tol": s.within_tol, "mr_um": s.mr_um,
                            "max_over_um": s.max_over_um,
                            "short_points": int(np.sum(pr.depth_um < p.target_depth_um - BELOW_TOL_UM))}
    robot = planned.robot.to_dict() if planned.robot is not None else None
    if robot is not None:
        out["robot"] = robot
    if planned.reach is not None:
        out["reachable_share"] = planned.reach.share
        out["reachable_along_passes_share"] = planned.reach.along_share
        out["reachable_along_sweep_share"] = planned.reach.sweep_share
        out["reachable_held_off_share"] = planned.reach.held_off_share
    out["cross_patches"] = [{"angle_deg": c.angle_deg, "azimuth_deg": c.azimuth_deg, "area_mm2": float(c.region.area),
                             "sub_regions": len(c.segmentation.cells), "clear_share": c.clear_share}
                            for c in planned.cross]
    if verified is not None:
        v = verified.to_dict()
        out["verify"] = v
        out.update({k: v[k] for k in ("mr_um", "rms_um", "within_tol", "max_over_um", "over_points", "collisions",
                                      "reachable_share", "within_tol_reachable", "within_tol_face")})
        out["bottomed_poses"] = v["bottomed_steps"]
        out["figures"] = "verifier"
        out["planner_vs_verifier_rms_um"] = v["planner_vs_verifier_rms_um"]
        out["gate"] = quality_gate(v, plan.config.plan.min_within, robot, plan.config.plan.verify_guard_um)
    return out


def quality_gate(verify: dict, min_within: float, robot: dict | None = None, guard_um: float = 0.0
                 ) -> dict[str, Any]:
    """The quality gate over the verifier's figures (``verify.json``'s keys) and the arm's (``robot``,
    :meth:`~hubopt.cell.reach.CellReach.to_dict`): it passes when the verified share of the reachable face within
    tolerance is at least ``min_within``, no verified point is over the limit, the tool strikes the part nowhere
    and the arm reaches every waypoint within its margins and speeds; a program that grinds nothing fails
    whatever ``min_within`` is.  For a rework (figures with ``over_points_new``) the over-grind is the
    program's own: no point that the measured depth left at or under the limit is over it, and no point that was
    already over is deepened by more than ``guard_um`` [um] (``[plan] verify_guard_um``, the verifier's own
    resolution); the points over before are counted as not within tolerance.
    {"passed": bool, "reasons": [one line each]}."""
    reasons = []
    if not verify.get("program_max_depth_um", verify.get("max_depth_um", 0.0)) > 0.0:
        reasons.append("the program grinds nothing (the verified depth it removes is 0 um everywhere)")
    if verify["within_tol_reachable"] < min_within:
        reasons.append(f"{verify['within_tol_reachable']:.1%} of the reachable face within tolerance, below "
                       f"[plan] min_within = {min_within:.0%}")
    if "over_points_new" in verify:                   # a rework: judged on what its own program adds
        if verify["over_points_new"] > 0:
            reasons.append(f"{verify['over_points_new']} verified points pushed over the limit by the rework (up to "
                           f"{verify['max_new_over_um']:.1f} um over)")
        if verify["max_deepened_over_um"] > guard_um:
            reasons.append(f"the rework deepens points that were over the limit before it by up to "
                           f"{verify['max_deepened_over_um']:.1f} um")
    elif verify["over_points"] > 0:
        reasons.append(f"{verify['over_points']} verified points over the limit (up to {verify['max_over_um']:.1f} um "
                       "over)")
    if verify.get("collisions", 0) > 0:
        reasons.append(f"the tool strikes the part at {verify['collisions']} of {verify['collision_poses']} poses")
    if robot is not None:
        reasons.extend(robot["reasons"])
    return {"passed": not reasons, "min_within": min_within, "reasons": reasons}
