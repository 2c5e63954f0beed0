"""A plan as files: a versioned JSON plan that loads back into the same objects, a waypoint CSV, and an ABB
RAPID module.

JSON: ``{"format": "hubopt-plan", "version": 1, ...}``; arrays as lists, every number in the units of the
dataclass it came from.  :func:`load_plan` refuses another format or a newer version with a message.

CSV: one row per waypoint: index, x, y, z [mm], qw, qx, qy, qz (the tool frame of
:meth:`~hubopt.motion.trajectory.Trajectory.orientations`, tilt included), feed [mm/s] (speed of the move to the
waypoint), force [N] (0 in the air), sub-region (-1 between sub-regions), contact (1/0), time [s]
(executed, from the time parameterisation).

RAPID: robtargets in the work object ``wHub`` (the wheel frame: axis z, mm; its user frame at the cell's wheel
position, its object frame turned by the wheel's rotation), with the arm configuration (``robconf``) of the cell's
inverse kinematics; the tool data (TCP at the disc's contact point, mass, centre of gravity, inertia) from the
tool's dimensions (:func:`~hubopt.cell.robots.tool_data`).  One ``MoveL`` per waypoint at a ``speeddata`` of its
planned feed (rounded to 0.1 mm/s), fine points at the landings and lifts, a ``MoveJ`` where the arm
reconfigures or unwinds a joint at the top of a lift.  With ``force_control=True``: ``FCCalib`` with the tool's
load once, in the air; for each contact run the force and position supervision (``FCSupvForce``,
``FCSupvPos``), ``FCPress1LStart`` at the contact force (its force threshold the share of the force at which
the model's touch-down moves on: 95 % with ``touch_down = "hold"``, 0 with ``"moving"``), ``FCPressL`` along the
run, ``FCPressEnd`` to the lift and ``FCDeact``.  The instructions follow ABB's Force Control option as used
in public programs; check them on the controller before running them.  A program the arm cannot run
(:attr:`~hubopt.cell.reach.CellReach.runnable` false) says why in its header and stops at its first instruction.
"""
from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..cell.reach import CellReach
from ..cell.robots import tool_data
from ..errors import InputError
from ..measure.prior import Prior
from ..model.dynamics import SETTLED, hold_s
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


def plan_to_dict(plan: Plan) -> dict[str, Any]:
    """The plan as JSON-ready data (arrays as lists, units those of the dataclasses)."""
    t = plan.trajectory
    return {"format": PLAN_FORMAT, "version": plan.version, "model": plan.model, "scale": plan.scale,
            "axis": list(plan.axis), "model_to_wheel": _arr(plan.model_to_wheel), "config": plan.config.to_dict(),
            "planning_s": plan.planning_s, "order": _arr(plan.order), "types": _arr(plan.types),
            "cells": [_cell_to_dict(c) for c in plan.cells],
            "trajectory": {"points_mm": _arr(t.points_mm), "normals": _arr(t.normals), "feed_dir": _arr(t.feed_dir),
                           "speed_mm_s": _arr(t.speed_mm_s), "contact": _arr(t.contact), "cell": _arr(t.cell)},
            **({} if plan.prior is None else {"prior": plan.prior.to_dict()})}


def _get(d: Any, key: str, where: str) -> Any:
    if not isinstance(d, dict):
        raise InputError(f"{where or 'the plan'} must be a JSON object, not {type(d).__name__}")
    if key not in d:
        raise InputError(f"{where + '.' if where else ''}{key} is missing")
    return d[key]


def _array(value: Any, where: str, shape: tuple, kind: str = "float", lo: float | None = None,
           nan: bool = False) -> np.ndarray:
    """``value`` as an array of ``shape`` (None: any length); kind "float", "int" or "bool"; every value finite
    (``nan``: or NaN/null) and at least ``lo``; InputError naming ``where`` otherwise."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{where} must be an array of numbers") from None
    if a.size == 0 and 0 in shape:                  # an empty list for an array with no rows (a cell with no pass)
        a = a.reshape(tuple(0 if n is None else n for n in shape))
    if a.ndim != len(shape) or any(n is not None and a.shape[i] != n for i, n in enumerate(shape)):
        want = " x ".join("n" if n is None else str(n) for n in shape) or "a number"
        raise InputError(f"{where} has shape {a.shape}, expected {want}")
    bad = ~np.isfinite(a) & ~(np.isnan(a) if nan else False)
    if bad.any():
        raise InputError(f"{where} holds {int(bad.sum())} non-finite value(s), the first at index "
                         f"{tuple(int(i) for i in np.unravel_index(int(np.argmax(bad)), a.shape))}")
    if lo is not None and (a[np.isfinite(a)] < lo).any():
        raise InputError(f"{where} holds a value {float(np.nanmin(a)):g} below {lo:g}")
    if kind == "int" or kind == "bool":
        if (a != np.round(a)).any():
            raise InputError(f"{where} must hold whole numbers")
        if (np.abs(a) > 2.0 ** 53).any():             # past it a float no longer holds every whole number
            raise InputError(f"{where} holds {float(a.flat[np.argmax(np.abs(a))]):g}, beyond the whole numbers "
                             f"a plan can hold (|n| <= 2^53)")
        if kind == "bool":
            if ((a != 0) & (a != 1)).any():
                raise InputError(f"{where} must hold true/false (or 1/0)")
            return a.astype(bool)
        return a.astype(int)
    return a


def _number(value: Any, where: str, lo: float | None = None) -> float:
    if isinstance(value, bool):
        raise InputError(f"{where} must be a number, not {value!r}")
    return float(_array(value, where, (), lo=lo))


def _text(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise InputError(f"{where} must be a text, not {type(value).__name__}")
    return value


def _cell_from_dict(d: Any, where: str) -> CellPlan:
    levels = _array(_get(d, "levels_mm", where), f"{where}.levels_mm", (None,))
    k = len(levels)
    stations = _array(_get(d, "t_stations", where), f"{where}.t_stations", (None,))
    na = len(stations)
    dwell = _array(_get(d, "dwell_per_mm", where), f"{where}.dwell_per_mm", (k, na))
    if (dwell <= 0).any():
        raise InputError(f"{where}.dwell_per_mm holds a dwell that is not positive")
    ext = _array(_get(d, "t_extent", where), f"{where}.t_extent", (k, 2), nan=True)    # null: a closed pass
    pr = _get(d, "profile", where)
    pw = f"{where}.profile"
    pl = _array(_get(pr, "levels_mm", pw), f"{pw}.levels_mm", (None,))
    pv = _array(_get(pr, "v_mm", pw), f"{pw}.v_mm", (None,))
    pt = None if pr.get("t") is None else _array(pr["t"], f"{pw}.t", (None,))
    P = _array(_get(pr, "P", pw), f"{pw}.P", ((len(pl), len(pv)) if pt is None else (len(pt), len(pl), len(pv))))
    profile = ProfileTable(pl, pv, P, pt, _number(pr.get("period", 0.0), f"{pw}.period", lo=0.0))
    ms = _get(d, "model_stats", where)
    stats = DepthStats(**{f.name: _number(_get(ms, f.name, f"{where}.model_stats"), f"{where}.model_stats.{f.name}")
                          for f in dataclasses.fields(DepthStats)})
    return CellPlan(cell=int(_array(_get(d, "cell", where), f"{where}.cell", (), "int", lo=0)), levels_mm=levels,
                    t_stations=stations, t_ref=_number(_get(d, "t_ref", where), f"{where}.t_ref"), dwell_per_mm=dwell,
                    t_extent=ext, method=_text(_get(d, "method", where), f"{where}.method"),
                    status=_text(_get(d, "status", where), f"{where}.status"),
                    wall_s=_number(_get(d, "wall_s", where), f"{where}.wall_s", lo=0.0), model_stats=stats,
                    profile=profile)


MAX_COORDINATE_MM = 1e6
"""The farthest a plan's waypoint may lie from the wheel frame's origin [mm] (1 km: no cell is larger; beyond it the
moves' lengths and times overflow)."""


def _trajectory_from_dict(tr: Any) -> Trajectory:
    pts = _array(_get(tr, "points_mm", "trajectory"), "trajectory.points_mm", (None, 3))
    far = np.abs(pts) > MAX_COORDINATE_MM
    if far.any():
        i, j = (int(k) for k in np.argwhere(far)[0])
        raise InputError(f"trajectory.points_mm[{i}][{j}] = {pts[i, j]:g} mm: expected a waypoint within "
                         f"{MAX_COORDINATE_MM:g} mm of the wheel's origin")
    n = len(pts)
    if n < 2:
        raise InputError(f"trajectory.points_mm holds {n} waypoint(s), at least 2 are needed")
    dirs = {}
    for key in ("normals", "feed_dir"):
        a = _array(_get(tr, key, "trajectory"), f"trajectory.{key}", (n, 3))
        with np.errstate(over="ignore"):            # a huge component gives an inf length: refused below
            norm = np.linalg.norm(a, axis=1)
        if (np.abs(norm - 1.0) > 1e-3).any():
            i = int(np.argmax(np.abs(norm - 1.0)))
            raise InputError(f"trajectory.{key}[{i}] has length {norm[i]:.4g}, expected unit vectors")
        dirs[key] = a
    speed = _array(_get(tr, "speed_mm_s", "trajectory"), "trajectory.speed_mm_s", (n,))
    if (speed <= 0).any():
        raise InputError(f"trajectory.speed_mm_s[{int(np.argmax(speed <= 0))}] = {speed[speed <= 0][0]:g}: expected "
                         "a positive speed [mm/s]")
    contact = _array(_get(tr, "contact", "trajectory"), "trajectory.contact", (n,), "bool")
    cell = _array(_get(tr, "cell", "trajectory"), "trajectory.cell", (n,), "int", lo=-1)
    return Trajectory(pts, dirs["normals"], dirs["feed_dir"], speed, contact, cell)


def plan_from_dict(d: Any) -> Plan:
    """The plan from :func:`plan_to_dict`'s data, every field checked (kind, shape, finite numbers, ranges, the
    indices between its parts); InputError naming the first bad field, another format or an unknown version."""
    if not isinstance(d, dict):
        raise InputError(f"not a hubopt plan (a JSON {type(d).__name__}, expected an object)")
    if d.get("format") != PLAN_FORMAT:
        raise InputError(f"not a hubopt plan (format = {d.get('format')!r}, expected {PLAN_FORMAT!r})")
    v = d.get("version")
    if isinstance(v, bool) or not isinstance(v, int) or v > PLAN_VERSION or v < 1:
        raise InputError(f"plan version {v!r} is not supported by this hubopt (it reads versions 1-{PLAN_VERSION})")
    cfg = _get(d, "config", "")
    if not isinstance(cfg, dict):
        raise InputError(f"config must be a JSON object, not {type(cfg).__name__}")
    config = Config.from_dict(json.loads(json.dumps(cfg)))       # tuples as lists, as the TOML parser gives them
    traj = _trajectory_from_dict(_get(d, "trajectory", ""))
    raw_cells = _get(d, "cells", "")
    if not isinstance(raw_cells, list):
        raise InputError("cells must be a list")
    cells = tuple(_cell_from_dict(c, f"cells[{i}]") for i, c in enumerate(raw_cells))
    ids = [c.cell for c in cells]
    if len(set(ids)) != len(ids):
        raise InputError("cells: a sub-region appears twice")
    stray = sorted(set(np.unique(traj.cell).tolist()) - set(ids) - {-1})
    if stray:
        raise InputError(f"trajectory.cell names sub-region(s) {stray[:5]} that the plan's cells do not hold")
    order = _array(_get(d, "order", ""), "order", (None,), "int", lo=0)
    if (order >= len(cells)).any() or len(set(order.tolist())) != len(order):
        raise InputError(f"order must list distinct positions in cells (0-{len(cells) - 1})")
    types = _array(_get(d, "types", ""), "types", (len(cells),), "int", lo=0)
    if (types > 4).any():
        raise InputError("types must hold path types 0-4")
    model = _text(_get(d, "model", ""), "model")
    scale = _number(d.get("scale", 1.0), "scale")
    if not scale > 0:
        raise InputError(f"scale = {scale:g}: expected a positive factor to mm")
    axis = _array(d.get("axis", (0.0, 0.0, 1.0)), "axis", (3,))
    if np.linalg.norm(axis) == 0:
        raise InputError("axis must not be zero")
    planning_s = _number(_get(d, "planning_s", ""), "planning_s", lo=0.0)
    return Plan(model, config, cells, order, types, traj, planning_s, v, scale, tuple(float(a) for a in axis),
                _frame(d), _prior(d))


def _prior(d: dict[str, Any]) -> Prior | None:
    """A rework plan's prior depth (points and depths), checked; None for a plan of an unground face."""
    if "prior" not in d:
        return None
    pr = d["prior"]
    pts = _array(_get(pr, "points_mm", "prior"), "prior.points_mm", (None, 3))
    if not len(pts):
        raise InputError("prior.points_mm has no point")
    depth = _array(_get(pr, "depth_um", "prior"), "prior.depth_um", (len(pts),))
    return Prior(pts, depth)


def _frame(d: dict[str, Any]) -> np.ndarray:
    """The plan's model_to_wheel (a rigid transform); for a plan without one, the rotation of its recorded axis
    to z."""
    if "model_to_wheel" in d:
        m = _array(d["model_to_wheel"], "model_to_wheel", (4, 4))
        R = m[:3, :3]
        # a rotation's entries lie in [-1, 1]: checked first, so that R'R cannot overflow to a NaN that passes
        rigid = (np.abs(R).max() <= 1.0 + 1e-6 and np.allclose(R.T @ R, np.eye(3), rtol=0.0, atol=1e-6)
                 and np.linalg.det(R) > 0 and np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]))
        if not rigid:
            raise InputError("model_to_wheel must be a rigid transform (a rotation and a translation)")
        far = np.abs(m[:3, 3]).max()
        if far > MAX_COORDINATE_MM:
            raise InputError(f"model_to_wheel's translation reaches {far:g} mm: expected one within "
                             f"{MAX_COORDINATE_MM:g} mm")
        return m
    import trimesh
    a = np.array(d.get("axis", (0.0, 0.0, 1.0)), float)
    return np.eye(4) if np.allclose(a, [0, 0, 1]) else trimesh.geometry.align_vectors(a, [0.0, 0.0, 1.0])


def save_plan(plan: Plan, path: str | Path) -> None:
    """Write the plan as versioned JSON."""
    Path(path).write_text(json.dumps(plan_to_dict(plan)))


def load_plan(path: str | Path) -> Plan:
    """Read a JSON plan; InputError naming the file and the first bad field (see :func:`plan_from_dict`)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"plan file not found: {path}") from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise InputError(f"{path}: not a JSON plan ({type(exc).__name__}: {exc})") from None
    try:
        return plan_from_dict(data)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None


# ----------------------------------------------------------------------------------------------- CSV

def _checked(plan: Plan) -> tuple[Trajectory, np.ndarray]:
    """The plan's trajectory, checked as :func:`load_plan` checks a file's, and its orientations (k, 4); InputError
    when a writer would write something that is not a finite number."""
    t = plan.trajectory
    keys = ("points_mm", "normals", "feed_dir", "speed_mm_s", "contact", "cell")
    try:
        t = _trajectory_from_dict({k: np.asarray(getattr(t, k)) for k in keys})
    except InputError as exc:
        raise InputError(f"cannot write the plan: {exc}") from None
    q = t.orientations(plan.config.process)
    if not np.isfinite(q).all():
        raise InputError("cannot write the plan: an orientation is not finite")
    return t, q


CSV_COLUMNS = ("index", "x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz", "feed_mm_s", "force_n", "sub_region",
               "contact", "time_s")


def write_waypoints_csv(plan: Plan, timing: Timing, path: str | Path) -> None:
    """One row per waypoint (columns ``CSV_COLUMNS``: mm, unit quaternion, mm/s, N, s; see the module)."""
    t, q = _checked(plan)
    force = plan.config.process.force_n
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


def _aggregate(values, fmt: str = "{:.6g}") -> str:
    return ",".join(fmt.format(float(v) + 0.0) for v in values)


def write_rapid(plan: Plan, path: str | Path, force_control: bool = False, robot: CellReach | None = None,
                tool: str = "tGrinder", wobj: str = "wHub") -> None:
    """Write the plan as an ABB RAPID module (see the module docstring); with ``robot`` (the cell's arm against
    the trajectory, :func:`~hubopt.cell.reach.cell_reach`) the tool, load and work object data and every
    target's arm configuration come from the cell, and a program the arm cannot run stops at its first line."""
    t, q = _checked(plan)
    force = plan.config.process.force_n
    feeds = np.round(np.asarray(t.speed_mm_s, float), 1)
    if (feeds <= 0).any():
        raise InputError("a waypoint has no positive speed: cannot write RAPID speeddata")
    if robot is not None and len(robot.reached) != len(t):
        raise InputError(f"the robot's figures are for {len(robot.reached)} waypoints, the plan has {len(t)}")
    lines = [f"MODULE {RAPID_MODULE}",
             f"  ! hubopt plan of {Path(plan.model).name}: {len(t)} waypoints, force {force:g} N.",
             "  ! Positions in mm in the work object (the wheel frame, axis z); orientations include the tilt.",
             "  ! The wheel frame from the CAD model's frame (model coordinates x scale " f"{plan.scale:g} to mm):",
             *[f"  !   model_to_wheel row {i + 1}: " + " ".join(f"{v:.6g}" for v in row)
               for i, row in enumerate(np.round(np.asarray(plan.model_to_wheel, float), 9) + 0.0)]]
    cell = plan.config.cell
    td = robot.tool if robot is not None else tool_data(cell, plan.config.tool, plan.config.process)
    rotation = robot.wheel_rotation_deg if robot is not None else cell.rotation_deg
    position = robot.wheel_position_mm if robot is not None else cell.wheel_position_mm
    load = f"[{td.mass_kg:.6g},[{_aggregate(td.cog_mm)}],[1,0,0,0],{_aggregate(td.inertia_kgm2)}]"
    half = np.radians(((rotation + 180.0) % 360.0) - 180.0) / 2.0           # the quaternion with w >= 0
    lines += [f"  ! Cell: {cell.arm.title}; the wheel at {_aggregate(position)} mm in the base frame, "
              f"turned {rotation:g} deg about its axis ([cell] of config.toml).",
              "  ! Tool: TCP at the disc's contact point; mass, centre of gravity and inertia from the tool's "
              "dimensions.",
              f"  PERS tooldata {tool} := [TRUE,[[{_aggregate(td.tcp_mm)}],[1,0,0,0]],{load}];",
              f"  PERS loaddata lGrinder := {load};",
              f"  PERS wobjdata {wobj} := [FALSE,TRUE,\"\",[[{_aggregate(position)}],[1,0,0,0]],"
              f"[[0,0,0],[{np.cos(half):.9f},0,0,{np.sin(half):.9f}]]];"]
    joint_moves: set[int] = set()
    conf = np.zeros((len(t), 4), int)
    if robot is None:
        lines.append("  ! The arm's configurations are not computed (no robot check): ConfL and ConfJ are off.")
    else:
        joint_moves = set(int(k) for k in robot.joint_moves)
        conf = robot.confdata
        if not robot.runnable:
            lines += [f"  ! NOT RUNNABLE: {reason}." for reason in robot.reasons()]
    if force_control:
        lo = t.points_mm.min(axis=0) - cell.supervision_box_mm
        hi = t.points_mm.max(axis=0) + cell.supervision_box_mm
        lines.append("  ! Force control supervision: the TCP inside this box of the work object "
                     f"([cell] supervision_box_mm = {cell.supervision_box_mm:g}).")
        lines.append("  VAR fcboxvol bxSupv := [" + ",".join(f"{v:.1f}" for v in np.column_stack([lo, hi]).ravel())
                     + "];")
        f_max = cell.supervision_force_factor * force
        supervise = [f"    FCSupvForce \\Xmin:={-f_max:g} \\Xmax:={f_max:g} \\Ymin:={-f_max:g} \\Ymax:={f_max:g} "
                     f"\\Zmax:={f_max:g};", "    FCSupvPos \\Box:=bxSupv;"]
    for v in sorted(set(feeds.tolist())):
        lines.append(f"  CONST speeddata {_speed_name(v)} := [{v:.1f},500,5000,1000];")
    for k in range(len(t)):
        p = t.points_mm[k]
        cf = ",".join(str(int(c)) for c in conf[k])
        lines.append(f"  CONST robtarget p{k} := [[{p[0]:.3f},{p[1]:.3f},{p[2]:.3f}],"
                     f"[{q[k, 0]:.6f},{q[k, 1]:.6f},{q[k, 2]:.6f},{q[k, 3]:.6f}],[{cf}],[9E9,9E9,9E9,9E9,9E9,9E9]];")
    lines += ["", "  PROC main()"]
    if robot is not None and not robot.runnable:
        lines += ['    TPWrite "hubopt: the arm cannot run this program (summary.json, robot)";', "    EXIT;"]
    on = "On" if robot is not None else "Off"
    lines += [f"    ConfJ\\{on};", f"    ConfL\\{on};"]
    lines.append(f"    MoveJ p0, v200, fine, {tool}\\WObj:={wobj};")
    if force_control:
        lines += ["    ! FORCE CONTROL: calibrate the force sensor with the tool's load, in the air, standing still",
                  "    WaitTime \\InPos, 1;", "    FCCalib lGrinder;"]
    in_fc = False
    # the force threshold [%] at which a press start moves on: the model's hold ends at SETTLED of the force; a
    # touch-down that meets the face moving moves on at once
    threshold = 0.0 if plan.config.process.touch_down == "moving" else round(100 * SETTLED)
    for k in range(1, len(t)):
        sp = _speed_name(feeds[k])
        contact_move = bool(t.contact[k - 1] and t.contact[k])
        zone = "fine" if (t.contact[k] != t.contact[k - 1] or k == len(t) - 1) else "z1"
        if force_control and contact_move and not in_fc:
            lines += ["    ! FORCE CONTROL: pressure along the tool's z, supervised", *supervise,
                      f"    FCPress1LStart p{k}, {sp}, \\Fz:={force:g}, {threshold:g}, z1, {tool}\\WObj:={wobj};"]
            in_fc = True
            continue
        if force_control and in_fc and not contact_move:
            lines += [f"    FCPressEnd p{k}, {sp}, {tool}\\WObj:={wobj};", "    FCDeact;", "    ! END FORCE CONTROL"]
            in_fc = False
            continue
        if in_fc:
            lines.append(f"    FCPressL p{k}, {sp}, {force:g}, z1, {tool}\\WObj:={wobj};")
        elif k in joint_moves:
            lines += ["    ! joint move: the arm changes configuration or unwinds a joint, above the part",
                      f"    MoveJ p{k}, {sp}, fine, {tool}\\WObj:={wobj};"]
        else:
            if not t.contact[k] and t.contact[k - 1]:
                lines.append("    ! lift")
            lines.append(f"    MoveL p{k}, {sp}, {zone}, {tool}\\WObj:={wobj};")
    if in_fc:
        lines += [f"    FCPressEnd p{len(t) - 1}, {_speed_name(feeds[-1])}, {tool}\\WObj:={wobj};", "    FCDeact;",
                  "    ! END FORCE CONTROL"]
    lines += ["  ENDPROC", "ENDMODULE", ""]
    Path(path).write_text("\n".join(lines))


# ------------------------------------------------------------------------------------------- URScript

def _rotvec(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (k, 4) (w, x, y, z) -> rotation vectors (k, 3) [rad] (URScript's pose orientation)."""
    from scipy.spatial.transform import Rotation
    return Rotation.from_quat(q, scalar_first=True).as_rotvec()


def write_urscript(plan: Plan, path: str | Path, force_control: bool = False, robot: CellReach | None = None,
                   ) -> None:
    """Write the plan as a URScript program for a Universal Robots arm: the TCP and payload from the tool's
    dimensions, the wheel frame as a pose in the base frame, a ``movej`` to the first waypoint in the joint
    configuration of the inverse kinematics (and at every reconfiguration above the part), then one ``movel``
    per waypoint (m, m/s, rotation vectors) in the wheel frame.  With ``force_control``: the force-torque sensor
    zeroed once in the air, and each contact run inside ``force_mode`` (compliant along the tool's z, the
    contact force, the other axes held within ``[cell] supervision_box_mm``) ended by ``end_force_mode``.  A
    program the arm cannot run says why and halts at its first instruction."""
    t, q = _checked(plan)
    cfg = plan.config
    force = cfg.process.force_n
    if robot is not None and len(robot.reached) != len(t):
        raise InputError(f"the robot's figures are for {len(robot.reached)} waypoints, the plan has {len(t)}")
    td = robot.tool if robot is not None else tool_data(cfg.cell, cfg.tool, cfg.process)
    rotation = robot.wheel_rotation_deg if robot is not None else cfg.cell.rotation_deg
    position = np.asarray(robot.wheel_position_mm if robot is not None else cfg.cell.wheel_position_mm, float)
    rv = _rotvec(q)
    acc = cfg.process.a_max_mm_s2 / 1000.0

    def pose(k: int) -> str:
        p = t.points_mm[k] / 1000.0
        return "p[" + ",".join(f"{v:.6f}" for v in (*p, *rv[k])) + "]"

    def joints(k: int) -> str:
        return "[" + ",".join(f"{np.radians(v):.6f}" for v in robot.joints_deg[k]) + "]"

    lines = ["def hubopt_plan():",
             f"  # hubopt plan of {Path(plan.model).name}: {len(t)} waypoints, force {force:g} N.",
             f"  # Cell: {cfg.cell.arm.title}; the wheel at {_aggregate(position)} mm in the base frame, turned "
             f"{rotation:g} deg about its axis ([cell] of config.toml). Poses in the wheel frame, in m.",
             *[f"  # NOT RUNNABLE: {reason}." for reason in (robot.reasons() if robot is not None else [])]]
    if robot is not None and not robot.runnable:
        lines += ['  textmsg("hubopt: the arm cannot run this program (summary.json, robot)")', "  halt"]
    lines += [f"  set_tcp(p[{_aggregate(np.asarray(td.tcp_mm) / 1000.0)},0,0,0])",
              f"  set_payload({td.mass_kg:.6g}, [{_aggregate(np.asarray(td.cog_mm) / 1000.0)}])",
              f"  wheel = p[{_aggregate(position / 1000.0)},0,0,{np.radians((rotation + 180.0) % 360.0 - 180.0):.9f}]"]
    joint_moves = set(int(k) for k in robot.joint_moves) if robot is not None else set()
    first = f"movej({joints(0)}, a=1.0, v=0.5)" if robot is not None else (
        f"movej(get_inverse_kin(pose_trans(wheel, {pose(0)})), a=1.0, v=0.5)")
    lines.append("  " + first)
    box = cfg.cell.supervision_box_mm / 1000.0
    limits = f"[{box:g},{box:g},{cfg.moves.landing_mm_s / 1000.0:g},0.17,0.17,0.17]"
    if force_control:
        lines += ["  # FORCE CONTROL: zero the force-torque sensor in the air, standing still", "  sleep(1.0)",
                  "  zero_ftsensor()"]
    in_fc = False
    hold = hold_s(cfg.process)
    for k in range(1, len(t)):
        v = float(t.speed_mm_s[k]) / 1000.0
        contact_move = bool(t.contact[k - 1] and t.contact[k])
        if force_control and contact_move and not in_fc:
            lines += ["  # FORCE CONTROL: compliant along the tool's z at the contact force",
                      f"  force_mode(pose_trans(wheel, {pose(k - 1)}), [0,0,1,0,0,0], [0,0,{force:g},0,0,0], 2, "
                      f"{limits})"]
            if hold > 0:
                lines.append(f"  sleep({hold:.3g})  # the touch-down's hold while the force rises")
            in_fc = True
        if force_control and in_fc and not contact_move:
            lines += ["  end_force_mode()", "  # END FORCE CONTROL"]
            in_fc = False
        if k in joint_moves:
            lines += ["  # joint move: the arm changes configuration or unwinds a joint, above the part",
                      f"  movej({joints(k)}, a=1.0, v=0.5)"]
            continue
        blend = 0.0 if (t.contact[k] != t.contact[k - 1] or k == len(t) - 1) else 0.0005
        lines.append(f"  movel(pose_trans(wheel, {pose(k)}), a={acc:g}, v={v:.5f}, r={blend:g})")
    if in_fc:
        lines += ["  end_force_mode()", "  # END FORCE CONTROL"]
    lines += ["end", ""]
    Path(path).write_text("\n".join(lines))


PROGRAMS = {"abb": ("program.mod", write_rapid), "ur": ("program.script", write_urscript)}
"""The robot program's file and writer for each controller of :data:`hubopt.cell.robots.ARMS`."""


def write_program(plan: Plan, folder: str | Path, force_control: bool = False, robot: CellReach | None = None
                  ) -> str:
    """Write the robot program for the controller of the plan's cell (RAPID for ABB, URScript for Universal
    Robots) into ``folder``; return the file's name."""
    name, writer = PROGRAMS[plan.config.cell.arm.controller]
    writer(plan, Path(folder) / name, force_control=force_control, robot=robot)
    return name
