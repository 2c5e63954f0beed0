"""The report of a plan: the figures of the paper's Fig. 4 and Fig. 6 for our plan (projection with
sub-regions, passes and lifted moves; the verified depth on the face and its histogram against the tolerance;
the planner's own prediction), the headline figures (verifier, planner, difference), what the verifier does not
model, and the summary table, as PNG files and one HTML page."""
from __future__ import annotations

import html
from pathlib import Path
from typing import Any

import numpy as np

from ..pipeline.plan import Planned
from ..verify.simulate import DepthMap
from ..verify.verifier import BAND_TABLES, UNTOUCHED_SHARE
from .plot import plot_depth_histogram, plot_face_depth, plot_reach, plot_robot, plot_segmentation

SUMMARY_ROWS = (("sub_regions", "sub-regions", "{:d}"), ("passes", "passes", "{:d}"), ("lifts", "lifts", "{:d}"),
                ("interval_mm", "interval moves [mm]", "{:.0f}"), ("grinding_s", "grinding time [s]", "{:.0f}"),
                ("total_s", "total time [s]", "{:.0f}"), ("bottomed_poses", "poses with the pad bottomed out", "{:d}"),
                ("planning_s", "planning wall time [s]", "{:.1f}"))

FIGURE_ROWS = (("within_tol_reachable", "share of the reachable face within tolerance", "{:.1%}"),
               ("within_tol", "share of the whole face within tolerance", "{:.1%}"),
               ("reachable_share", "share of the face the tool reaches clear of the part and presses", "{:.1%}"),
               ("collisions", "poses where the tool strikes the part", "{:d}"),
               ("max_over_um", "largest over-grind [um]", "{:.2f}"), ("mr_um", "MR [um]", "{:.2f}"),
               ("rms_um", "RMS [um]", "{:.2f}"))
"""The headline figures: the verifier's, the planner's own prediction beside them and the difference."""


def _figures_table(summary: dict[str, Any]) -> str:
    """The headline figures as an HTML table: verifier, planner, planner - verifier."""
    ver, plan = summary.get("verify"), summary.get("planner")
    head = "<tr><th></th><th>verifier</th><th>planner's prediction</th><th>planner - verifier</th></tr>"
    rows = []
    for key, label, fmt in FIGURE_ROWS:
        v = ver.get(key) if ver else None
        p = plan.get(key) if plan else None
        cells = [fmt.format(x) if x is not None else "-" for x in (v, p)]
        d = (fmt.format(p - v) if (v is not None and p is not None) else "-")
        rows.append(f"<tr><td>{html.escape(label)}</td><td><b>{cells[0]}</b></td><td>{cells[1]}</td><td>{d}</td></tr>")
    return "<table>" + head + "".join(rows) + "</table>"


def _band_tables(summary: dict[str, Any]) -> str:
    """The verified depth by the distance to the face's edge and to a joint between sub-regions, the latter also
    away from the edge (:meth:`~hubopt.verify.verifier.Verification.edge_bands`, ``joint_bands``; the tables of
    :data:`~hubopt.verify.verifier.BAND_TABLES`) as HTML tables (none without a verification, or for a key it
    lacks)."""
    out, verify = [], summary.get("verify") or {}
    for key, what, note in BAND_TABLES:
        bands = verify.get(key)
        if not bands:
            continue
        head = (f"<tr><th>distance to {html.escape(what)} [mm]</th><th>share of the area</th><th>within tolerance"
                "</th><th>untouched</th><th>mean depth [um]</th></tr>")
        rows = "".join(f"<tr><td>{b['lo_mm']:g} - {'' if b['hi_mm'] is None else format(b['hi_mm'], 'g')}</td>"
                       f"<td>{b['area_share']:.1%}</td><td>{b['within_tol']:.1%}</td><td>{b['untouched']:.1%}</td>"
                       f"<td>{b['mean_um']:.1f}</td></tr>" for b in bands)
        out.append(f"<h2>Verified depth by the distance to {html.escape(what)}</h2><p>Over the reachable face; "
                   f"untouched: the program removes less than {UNTOUCHED_SHARE:.0%} of the wanted depth."
                   f"{html.escape(note)}</p><table>{head}{rows}</table>")
    return "".join(out)


def _rework_line(summary: dict[str, Any]) -> str:
    """For a rework: what its program adds to the points that the measurement put over the limit, and how many
    others it pushes over (empty otherwise)."""
    v = summary.get("verify") or {}
    if "over_points_new" not in v:
        return ""
    return (f"<p>Rework: {v['over_points_before']} verified points were over the limit before it (the measured "
            f"depth); its program deepens them by up to {v['max_deepened_over_um']:.2f} um and pushes "
            f"{v['over_points_new']} other points over the limit (up to {v['max_new_over_um']:.2f} um).</p>")


def write_report(planned: Planned, depth_map: DepthMap, summary: dict[str, Any], out: Path,
                 verified=None) -> list[str]:
    """Write layout.png, depth_map.png, depth_histogram.png and report.html into ``out``; return the names.
    With ``verified`` (:class:`~hubopt.pipeline.verification.Verified`) the maps and the headline figures are
    the verifier's, the planner's prediction beside them."""
    import matplotlib.pyplot as plt
    p = planned.plan.config.process
    seq = planned.sequence
    fig = plot_segmentation(planned.segmentation, list(planned.paths), [(m.a, m.b) for m in seq.moves[1:] if m.lifted],
                            title=f"{len(planned.plan.cells)} sub-regions, {summary['passes']} passes, "
                                  f"{summary['lifts']} lifts" + (f"; {len(planned.cross)} patches of cross passes "
                                                                 "(hatched)" if planned.cross else ""),
                            cross=[c.segmentation for c in planned.cross])
    fig.savefig(out / "layout.png", dpi=100)
    plt.close(fig)
    names = ["layout.png"]
    if verified is not None:
        v = verified.verification
        names += write_verify_figures(v, p, out)
        source = (f"The headline figures are the verifier's: the program replayed against the whole part, with its own "
                  f"disc elements, motion and {len(v.points)} random face points (denser along the edges), none of "
                  "which the optimiser saw. The planner's own prediction (its simulation on a regular cloud with "
                  "the planning model) stands beside them.")
    else:
        source = ("The figures are the planner's own simulation (the planning model replayed over a regular cloud "
                  f"of {summary.get('planner', {}).get('cloud_points', 0)} face points); no verification ran.")
    fig = plot_face_depth(depth_map.cloud.points_mm, depth_map.depth_um, p.target_depth_um, p.max_over_um,
                          title=f"planner's prediction: {depth_map.stats.within_tol:.1%} within tolerance")
    fig.savefig(out / "planner_depth_map.png", dpi=100)
    plt.close(fig)
    names.append("planner_depth_map.png")
    reach = ""
    if planned.reach is not None:
        rc = planned.reach
        along = "" if rc.along_share is None else f" ({rc.along_share:.1%} feeding along the passes)"
        fig = plot_reach(rc.points_mm, rc.reachable, along_passes=rc.fed, held_off=rc.held_off,
                         title=f"{rc.share:.1%} of the face reachable, the tool clear and pressing{along}")
        fig.savefig(out / "reach_map.png", dpi=100)
        plt.close(fig)
        names.append("reach_map.png")
        reach = '<h2>What the tool reaches</h2><img src="reach_map.png">'
    robot = ""
    if planned.robot is not None:
        names.append(_write_robot(planned, summary["robot"], out))
        robot = _robot_section(summary["robot"])
    gate = summary.get("gate")
    banner = ("" if gate is None or gate["passed"] else
              '<p style="background:#fdd;padding:8px"><b>Quality gate failed:</b> '
              + html.escape("; ".join(gate["reasons"])) + ". The program is written; check it before running it.</p>")
    frame = summary.get("frame", {})
    rows = "\n".join(f"<tr><td>{html.escape(label)}</td><td>{fmt.format(summary[key])}</td></tr>"
                     for key, label, fmt in SUMMARY_ROWS if key in summary)
    rounds = summary.get("tighten_rounds", [])
    tighten = (f"<p>Verify and tighten: {len(rounds)} round(s) on the verifier's points of other seeds; verified "
               "points over wanted + over-grind less the guard, by round: "
               + ", ".join(str(r["points_over_guard"]) for r in rounds) + "." + "".join(
                   f" Round {r['round']} kept its mend over its solve (the model's share within tolerance "
                   f"{100 * r['mended_model_within_tol']:.1f} % against {100 * r['solved_model_within_tol']:.1f} %)."
                   for r in rounds if r.get("kept") == "mend") + "</p>") if rounds else ""
    from ..pipeline.verification import WHAT_IS_NOT_MODELLED
    missing = "".join(f"<li>{html.escape(t)}</li>" for t in WHAT_IS_NOT_MODELLED)
    maps = ('<h2>Verified depth on the face</h2><img src="depth_map.png">'
            '<h2>Verified depth against the tolerance</h2><img src="depth_histogram.png">' if verified is not None
            else "")
    page = f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>hubopt plan</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto}}td,th{{padding:2px 12px}}
img{{max-width:100%}}</style></head><body>
<h1>hubopt plan: {html.escape(Path(planned.plan.model).name)}</h1>
{banner}
<p>Wheel frame: {html.escape(frame.get("why", ""))}.</p>
<p>Spacing: {html.escape(summary['spacing'])}; wanted depth {p.target_depth_um:g} um, over-grind limit
{p.max_over_um:g} um, force {p.force_n:g} N. {html.escape(source)}</p>
{_figures_table(summary)}
{_band_tables(summary)}
{_rework_line(summary)}
{tighten}
<p>The verifier does not model: </p><ul>{missing}</ul>
<p>Its figures are a simulation, not a measurement of a ground part.</p>
<table>{rows}</table>
<h2>Sub-regions, passes and lifted moves</h2><img src="layout.png">
{maps}
{reach}
{robot}
<h2>The planner's prediction on the face</h2><img src="planner_depth_map.png">
</body></html>
"""
    (out / "report.html").write_text(page)
    return names + ["report.html"]


def _write_robot(planned: Planned, robot: dict[str, Any], out: Path) -> str:
    import matplotlib.pyplot as plt
    r = planned.robot
    margin = np.minimum(r.joint_margin_deg - planned.plan.config.cell.joint_margin_deg,
                        r.wrist_deg - planned.plan.config.cell.wrist_margin_deg)
    reached = robot["waypoints"] - robot["unreachable_waypoints"]
    fig = plot_robot(planned.plan.trajectory.points_mm, margin, r.reached, r.rotations_deg, r.rotation_unreached,
                     r.wheel_rotation_deg, title=f"{robot['title']}: {reached} of {robot['waypoints']} waypoints "
                     "reached", base_xy=r.base_in_wheel_mm())
    fig.savefig(out / "robot.png", dpi=100)
    plt.close(fig)
    return "robot.png"


def _robot_section(robot: dict[str, Any]) -> str:
    def fmt(v, f):
        return "-" if v is None else f.format(v)
    rows = [("robot", html.escape(robot["title"])), ("wheel rotation on the fixture [deg]",
                                                       fmt(robot["wheel_rotation_deg"], "{:g}")),
            ("waypoints out of reach", f"{robot['unreachable_waypoints']} of {robot['waypoints']}"),
            ("contact runs with a waypoint out of reach", str(robot["contact_runs_unreachable"])),
            ("least joint margin [deg]", fmt(robot["min_joint_margin_deg"], "{:.1f}")),
            ("least |axis 5| (wrist singularity at 0) [deg]", fmt(robot["min_wrist_deg"], "{:.1f}")),
            ("largest joint speed / its limit", fmt(robot["max_joint_speed_ratio"], "{:.0%}")),
            ("joint moves in the air (reconfigure or unwind)", str(robot["air_joint_moves"]))]
    table = "".join(f"<tr><td>{html.escape(a)}</td><td>{b}</td></tr>" for a, b in rows)
    return ("<h2>The robot</h2><p>Inverse kinematics of every waypoint in the cell of [cell]; the arm's links "
            "are not checked for collisions, nor its torques.</p><table>" + table + '</table><img src="robot.png">')


def write_verify_figures(v, params, out: Path) -> list[str]:
    """depth_map.png and depth_histogram.png of a verification (:class:`~hubopt.verify.verifier.Verification`)
    into ``out``; return the names."""
    import matplotlib.pyplot as plt
    p = params
    pts = v.points
    fig = plot_face_depth(pts.points_mm, v.depth_um, p.target_depth_um, p.max_over_um,
                          title=f"verified depth: {v.stats.within_tol:.1%} of the face within tolerance, "
                                f"{v.over_points} points over")
    fig.savefig(out / "depth_map.png", dpi=100)
    plt.close(fig)
    fig = plot_depth_histogram(v.depth_um, p.target_depth_um, p.max_over_um, area_mm2=pts.area_mm2,
                               title="verified depth over the face")
    fig.savefig(out / "depth_histogram.png", dpi=100)
    plt.close(fig)
    return ["depth_map.png", "depth_histogram.png"]


def write_measure_figures(m, params, out: Path) -> list[str]:
    """measured_depth.png, measured_histogram.png and measured_minus_predicted.png of a measurement
    (:class:`~hubopt.measure.measurement.Measurement`) into ``out``; return the names."""
    import matplotlib.pyplot as plt

    from .plot import plot_face_difference
    p = params
    ok = m.measured
    fig = plot_face_depth(m.points_mm[ok], m.depth_um[ok], p.target_depth_um, p.max_over_um,
                          title=f"measured depth: {m.stats.within_tol:.1%} within tolerance "
                                f"({m.predicted.within_tol:.1%} predicted)")
    fig.savefig(out / "measured_depth.png", dpi=100)
    plt.close(fig)
    fig = plot_depth_histogram(m.depth_um[ok], p.target_depth_um, p.max_over_um, area_mm2=m.area_mm2[ok],
                               title="measured depth over the face")
    fig.savefig(out / "measured_histogram.png", dpi=100)
    plt.close(fig)
    fig = plot_face_difference(m.points_mm, m.depth_um - m.predicted_um,
                               title=f"measured - predicted: mean {m.minus_predicted_mean_um:+.1f} um, "
                                     f"RMS {m.minus_predicted_rms_um:.1f} um")
    fig.savefig(out / "measured_minus_predicted.png", dpi=100)
    plt.close(fig)
    return ["measured_depth.png", "measured_histogram.png", "measured_minus_predicted.png"]
