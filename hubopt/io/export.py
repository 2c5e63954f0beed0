"""A plan as files: a versioned JSON plan that loads back into the same objects, a waypoint CSV, and an ABB
RAPID module.

JSON: ``{"format": "hubopt-plan", "version": 1, ...}``; arrays as lists, every number in the units of the
dataclass it came from.  :func:`load_plan` refuses another format or a newer version with a message.

CSV: one row per waypoint: index, x, y, z [mm], qw, qx, qy, qz (the tool frame of
:meth:`~hubopt.motion.trajectory.Trajectory.orientations`, tilt included), feed [mm/s] (speed of the move to the
waypoint), force [N] (0 in the air), sub-region (-1 between sub-regions), contact (1/0), time [s]
(executed, from the time parameterisation).

RAPID: robtargets in the work object ``wHub`` (the wheel frame: axis z, mm), one ``MoveL`` per waypoint at
a ``speeddata`` of its planned feed (rounded to 0.1 mm/s), fine points at the landings and lifts.  With
``force_control=True`` the contact moves are written as ABB Force Control pressure moves
(``FCPress1LStart`` / ``FCPressL`` / ``FCPressEnd``), in blocks marked ``! FORCE CONTROL``: check the
instructions and the calibration against the controller's Force Control option before running them.
"""
from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..model.figures import DepthStats
from ..motion.trajectory import Timing, Trajectory
from ..pipeline.cells import CellPlan
from ..pipeline.config import Config
from ..pipeline.plan import PLAN_FORMAT, PLAN_VERSION, Plan
from ..planning.profiles import ProfileTable

# ---------------------------------------------------------------------------------------------- JSON


def _arr(a) -> list:
    return np.asarray(a).tolist()


def _cell_to_dict(c: CellPlan) -> dict[str, Any]:
    return {"cell": c.cell, "levels_mm": _arr(c.levels_mm), "t_stations": _arr(c.t_stations), "t_ref": c.t_ref,
            "dwell_per_mm": _arr(c.dwell_per_mm), "t_extent": [[None if np.isnan(v) else v for v in row]
                                                              for row in np.asarray(c.t_extent).tolist()],
            "method": c.method, "status": c.status, "wall_s": c.wall_s,
            "model_stats": dataclasses.asdict(c.model_stats),
            "profile": {"levels_mm": _arr(c.profile.levels_mm), "v_mm": _arr(c.profile.v_mm), "P": _arr(c.profile.P),
                        "t": None if c.profile.t is None else _arr(c.profile.t), "period": c.profile.period}}


def _cell_from_dict(d: dict[str, Any]) -> CellPlan:
    na = len(d["t_stations"])
    ext = np.array([[np.nan if v is None else v for v in row] for row in d["t_extent"]], float).reshape(-1, 2)
    pr = d["profile"]
    profile = ProfileTable(np.array(pr["levels_mm"], float), np.array(pr["v_mm"], float), np.array(pr["P"], float),
                           None if pr.get("t") is None else np.array(pr["t"], float), float(pr.get("period", 0.0)))
    return CellPlan(cell=int(d["cell"]), levels_mm=np.array(d["levels_mm"], float),
                    t_stations=np.array(d["t_stations"], float), t_ref=float(d["t_ref"]),
                    dwell_per_mm=np.array(d["dwell_per_mm"], float).reshape(-1, na), t_extent=ext, method=d["method"],
                    status=d["status"], wall_s=float(d["wall_s"]), model_stats=DepthStats(**d["model_stats"]),
                    profile=profile)


def plan_to_dict(plan: Plan) -> dict[str, Any]:
    """The plan as JSON-ready data (arrays as lists, units those of the dataclasses)."""
    t = plan.trajectory
    return {"format": PLAN_FORMAT, "version": plan.version, "model": plan.model, "scale": plan.scale,
            "axis": list(plan.axis), "model_to_wheel": _arr(plan.model_to_wheel), "config": plan.config.to_dict(),
            "planning_s": plan.planning_s, "order": _arr(plan.order), "types": _arr(plan.types),
            "cells": [_cell_to_dict(c) for c in plan.cells],
            "trajectory": {"points_mm": _arr(t.points_mm), "normals": _arr(t.normals), "feed_dir": _arr(t.feed_dir),
                           "speed_mm_s": _arr(t.speed_mm_s), "contact": _arr(t.contact), "cell": _arr(t.cell)}}


def plan_from_dict(d: dict[str, Any]) -> Plan:
    """The plan from :func:`plan_to_dict`'s data; InputError for another format or an unknown version."""
    if d.get("format") != PLAN_FORMAT:
        raise InputError(f"not a hubopt plan (format = {d.get('format')!r}, expected {PLAN_FORMAT!r})")
    v = d.get("version")
    if not isinstance(v, int) or v > PLAN_VERSION or v < 1:
        raise InputError(f"plan version {v!r} is not supported by this hubopt (it reads versions 1-{PLAN_VERSION})")
    cfg = json.loads(json.dumps(d["config"]))          # tuples as lists, as the TOML parser gives them
    tr = d["trajectory"]
    traj = Trajectory(np.array(tr["points_mm"], float).reshape(-1, 3), np.array(tr["normals"], float).reshape(-1, 3),
                      np.array(tr["feed_dir"], float).reshape(-1, 3), np.array(tr["speed_mm_s"], float),
                      np.array(tr["contact"], bool), np.array(tr["cell"], int))
    return Plan(d["model"], Config.from_dict(cfg), tuple(_cell_from_dict(c) for c in d["cells"]),
                np.array(d["order"], int), np.array(d["types"], int), traj, float(d["planning_s"]), v,
                float(d.get("scale", 1.0)), tuple(float(a) for a in d.get("axis", (0.0, 0.0, 1.0))),
                _frame(d))


def _frame(d: dict[str, Any]) -> np.ndarray:
    """The plan's model_to_wheel; for a plan without one, the rotation of its recorded axis to z."""
    if "model_to_wheel" in d:
        m = np.array(d["model_to_wheel"], float)
        if m.shape != (4, 4) or not np.isfinite(m).all():
            raise InputError(f"plan: model_to_wheel must be a finite 4 x 4 matrix, got shape {m.shape}")
        return m
    import trimesh
    a = np.array(d.get("axis", (0.0, 0.0, 1.0)), float)
    return np.eye(4) if np.allclose(a, [0, 0, 1]) else trimesh.geometry.align_vectors(a, [0.0, 0.0, 1.0])


def save_plan(plan: Plan, path: str | Path) -> None:
    """Write the plan as versioned JSON."""
    Path(path).write_text(json.dumps(plan_to_dict(plan)))


def load_plan(path: str | Path) -> Plan:
    """Read a JSON plan; InputError for a missing file, text that is not JSON, or not a hubopt plan."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"plan file not found: {path}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a JSON plan ({exc})") from None
    return plan_from_dict(data)


# ----------------------------------------------------------------------------------------------- CSV

CSV_COLUMNS = ("index", "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz", "feed_mm_s", "force_n", "sub_region",
               "contact", "time_s")


def write_waypoints_csv(plan: Plan, timing: Timing, path: str | Path) -> None:
    """One row per waypoint (columns ``CSV_COLUMNS``: mm, unit quaternion, mm/s, N, s; see the module)."""
    t = plan.trajectory
    force = plan.config.process.force_n
    q = t.orientations(plan.config.process)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for k in range(len(t)):
            p = t.points_mm[k]
            w.writerow([k, f"{p[0]:.4f}", f"{p[1]:.4f}", f"{p[2]:.4f}", *(f"{v:.7f}" for v in q[k]),
                        f"{t.speed_mm_s[k]:.3f}", f"{force if t.contact[k] else 0.0:g}", int(t.cell[k]),
                        int(t.contact[k]), f"{timing.time_s[k]:.3f}"])


# --------------------------------------------------------------------------------------------- RAPID

RAPID_MODULE = "HubPlan"


def _speed_name(v: float) -> str:
    return "vF" + f"{v:.1f}".replace(".", "_")


def write_rapid(plan: Plan, path: str | Path, force_control: bool = False, tool: str = "tGrinder",
                wobj: str = "wHub") -> None:
    """Write the plan as an ABB RAPID module (see the module docstring)."""
    t = plan.trajectory
    force = plan.config.process.force_n
    q = t.orientations(plan.config.process)
    feeds = np.round(np.asarray(t.speed_mm_s, float), 1)
    if (feeds <= 0).any():
        raise InputError("a waypoint has no positive speed: cannot write RAPID speeddata")
    lines = [f"MODULE {RAPID_MODULE}",
             f"  ! hubopt plan of {Path(plan.model).name}: {len(t)} waypoints, force {force:g} N.",
             "  ! Positions in mm in the work object (the wheel frame, axis z); orientations include the tilt.",
             "  ! The wheel frame from the CAD model's frame (model coordinates x scale " f"{plan.scale:g} to mm):",
             *[f"  !   model_to_wheel row {i + 1}: " + " ".join(f"{v:.6g}" for v in row)
               for i, row in enumerate(np.round(np.asarray(plan.model_to_wheel, float), 9) + 0.0)],
             "  ! Set the tool data (TCP at the disc's contact point) and the work object to your cell.",
             f"  PERS tooldata {tool} := [TRUE,[[0,0,200],[1,0,0,0]],[5,[0,0,80],[1,0,0,0],0,0,0]];",
             f"  PERS wobjdata {wobj} := [FALSE,TRUE,\"\",[[0,0,0],[1,0,0,0]],[[0,0,0],[1,0,0,0]]];"]
    for v in sorted(set(feeds.tolist())):
        lines.append(f"  CONST speeddata {_speed_name(v)} := [{v:.1f},500,5000,1000];")
    for k in range(len(t)):
        p = t.points_mm[k]
        lines.append(f"  CONST robtarget p{k} := [[{p[0]:.3f},{p[1]:.3f},{p[2]:.3f}],"
                     f"[{q[k, 0]:.6f},{q[k, 1]:.6f},{q[k, 2]:.6f},{q[k, 3]:.6f}],[0,0,0,0],"
                     "[9E9,9E9,9E9,9E9,9E9,9E9]];")
    lines += ["", "  PROC main()", f"    MoveJ p0, v200, fine, {tool}\\WObj:={wobj};"]
    in_fc = False
    for k in range(1, len(t)):
        sp = _speed_name(feeds[k])
        contact_move = bool(t.contact[k - 1] and t.contact[k])
        zone = "fine" if (t.contact[k] != t.contact[k - 1] or k == len(t) - 1) else "z1"
        if force_control and contact_move and not in_fc:
            lines += ["    ! FORCE CONTROL: pressure along the tool's z (check against the Force Control manual)",
                      f"    FCPress1LStart p{k}, {sp}, \\Fz:={force:g}, 100, z1, {tool}\\WObj:={wobj};"]
            in_fc = True
            continue
        if force_control and in_fc and not contact_move:
            lines += [f"    FCPressEnd p{k}, {sp}, {tool}\\WObj:={wobj};", "    ! END FORCE CONTROL"]
            in_fc = False
            continue
        if in_fc:
            lines.append(f"    FCPressL p{k}, {sp}, {force:g}, z1, {tool}\\WObj:={wobj};")
        else:
            if not t.contact[k] and t.contact[k - 1]:
                lines.append("    ! lift")
            lines.append(f"    MoveL p{k}, {sp}, {zone}, {tool}\\WObj:={wobj};")
    if in_fc:
        lines += [f"    FCPressEnd p{len(t) - 1}, {_speed_name(feeds[-1])}, {tool}\\WObj:={wobj};",
                  "    ! END FORCE CONTROL"]
    lines += ["  ENDPROC", "ENDMODULE", ""]
    Path(path).write_text("\n".join(lines))
