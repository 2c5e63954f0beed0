import sys
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
from nb import write  # noqa: E402

write(Path(__file__).resolve().parents[1] / "06_full_hub.ipynb", [
("md", """# 06 · The whole plan: from a hub model to a robot program

A process engineer's walk-through of `hubopt.pipeline.plan`: load a model, choose the face, segment it, plan the
spacing and dwell of every sub-region, sequence them, replay the executed trajectory in the simulator, and
write the robot program. The tests run this notebook on a small generated hub (radius 120 mm) at a coarse
planning grid with one verify-and-tighten round (the default is 3); for the shipped default hub, `hubopt plan
--out out` does the same (several minutes on 2 cores)."""),
("code", """import dataclasses, tempfile
from pathlib import Path
import numpy as np
from hubopt.geometry.hubgen import HubSpec, build_hub
from hubopt.geometry.surface import surface_from_mesh
from hubopt.pipeline.config import Config, PlanConfig
from hubopt.pipeline.plan import plan_hub, simulate_plan
from hubopt.pipeline.summary import summary
from hubopt.io.export import save_plan, load_plan, write_waypoints_csv, write_rapid
from hubopt.io.plot import plot_segmentation, plot_face_depth, plot_depth_histogram

spec = HubSpec(outer_radius_mm=120, flange_width_mm=25, hub_radius_mm=50, bore_radius_mm=18, dish_depth_mm=8,
               thickness_mm=10, spokes=3, spoke_width_mm=30, window_inner_mm=55, window_outer_mm=90,
               window_corner_mm=6, lug_holes=0, lug_circle_mm=35, lug_radius_mm=5, sections=128)
surface = surface_from_mesh(build_hub(spec), "small hub")
config = Config(plan=PlanConfig(r_mm=2.0, station_mm=12.0, row_mm=3.0, sim_spacing_mm=2.5, sim_step_mm=1.0,
                                spacing="greedy", tighten_rounds=1))
p = config.process
print(p)"""),
("md", """## Plan
`plan_hub` selects the face, segments it by arcs, plans every sub-region (exact-gradient greedy here, for
speed; the default, `PlanConfig(spacing="global")`, polishes it with the global NLP), sequences the sub-regions
and times the trajectory."""),
("code", """planned = plan_hub(surface=surface, config=config)
seq = planned.sequence
plot_segmentation(planned.segmentation, list(planned.paths), [(m.a, m.b) for m in seq.moves[1:] if m.lifted],
                  title=f"{len(planned.plan.cells)} sub-regions, {seq.lifts} lifts")"""),
("code", """for c in planned.plan.cells:
    feed = 1 / c.dwell_per_mm if len(c.levels_mm) else np.zeros((0, 1))
    print(f"sub-region {c.cell}: {len(c.levels_mm)} passes at {np.round(c.levels_mm, 1)} mm, "
          f"feed {feed.min() if feed.size else 0:.1f}-{feed.max() if feed.size else 0:.1f} mm/s, {c.status}")"""),
("md", """## Feed refinement over the whole face
The sub-regions are planned one by one in their own strip coordinates. Once the trajectory is built, the
feed refinement (`hubopt.motion.refine`, on by default: `PlanConfig(refine="face")`) plans the feed of every
contact waypoint again, for an even depth over the whole face: one Ipopt NLP on the true poses (h solved on
the face mesh), under the feed and acceleration limits. Its own model's depth before and after:"""),
("code", """ref = planned.refinement
print(f"{ref.status} in {ref.iterations} iterations; within tolerance {ref.before.within_tol:.1%} -> "
      f"{ref.after.within_tol:.1%}, RMS {ref.before.rms_um:.1f} -> {ref.after.rms_um:.1f} um (the model's own)")
plot_face_depth(ref.model.points_mm, ref.depth_before_um, p.target_depth_um, p.max_over_um, \"model, before\")
plot_face_depth(ref.model.points_mm, ref.depth_after_um, p.target_depth_um, p.max_over_um, \"model, refined\")"""),
("md", """## Simulated result
The simulator replays the executed trajectory (feed and acceleration limits, ramps into and out of contact)
over a point cloud of the whole face, solving the contact against the face mesh at every pose. Its figures,
not the optimiser's own, are the ones to trust."""),
("code", """depth_map = simulate_plan(planned)
plot_face_depth(depth_map.cloud.points_mm, depth_map.depth_um, p.target_depth_um, p.max_over_um)"""),
("code", """plot_depth_histogram(depth_map.depth_um, p.target_depth_um, p.max_over_um)"""),
("code", """s = summary(planned, depth_map)
for k in ("sub_regions", "passes", "lifts", "interval_mm", "grinding_s", "total_s", "mr_um", "rms_um",
          "within_tol", "max_over_um"):
    print(f"{k:14s} {s[k]:.3f}" if isinstance(s[k], float) else f"{k:14s} {s[k]}")"""),
("md", """## The robot cell
`plan_hub` ends by solving every waypoint for the cell's arm (`[cell]`: the paper's ABB IRB 4400/60 by default,
the wheel face up in front of it): one arm configuration per contact run, every joint 5 deg inside its limits,
axis 5 at least 5 deg from the wrist singularity, joint speeds at the planned feeds, and the wheel's rotation
on the fixture chosen for the largest worst margin. The map shows each waypoint's worst margin over the
required one; beside it, the search over the rotation."""),
("code", """from hubopt.cell.reach import cell_reach
from hubopt.io.plot import plot_robot
r = planned.robot
d = r.to_dict()
print(f"{d['title']}: {d['waypoints'] - d['unreachable_waypoints']} of {d['waypoints']} waypoints reached, "
      f"wheel turned {d['wheel_rotation_deg']:g} deg; least joint margin {d['min_joint_margin_deg']:.1f} deg, "
      f"|axis 5| >= {d['min_wrist_deg']:.1f} deg, joint speeds up to {d['max_joint_speed_ratio']:.0%} of their limits")
margin = np.minimum(r.joint_margin_deg - config.cell.joint_margin_deg, r.wrist_deg - config.cell.wrist_margin_deg)
plot_robot(planned.plan.trajectory.points_mm, margin, r.reached, r.rotations_deg, r.rotation_unreached,
           r.wheel_rotation_deg, base_xy=r.base_in_wheel_mm())"""),
("md", """The same program with the wheel 1.9 m from the robot's base: the waypoints out of reach are reported, the
quality gate fails and the RAPID program would stop at its first instruction."""),
("code", """far = cell_reach(planned.plan.trajectory, planned.timing, p, config.tool,
                 dataclasses.replace(config.cell, wheel_position_mm=(1900.0, 0.0, 300.0)))
print("\\n".join(far.reasons()))"""),
("md", """## Files for the robot and for later
A versioned JSON plan (loads back into the same objects), a waypoint CSV (position, tool quaternion with the
tilt, feed, force, sub-region, contact) and an ABB RAPID module for the cell, with Force Control: the sensor
calibrated with the tool's load, each contact run supervised, pressed, ended and deactivated."""),
("code", """out = Path(tempfile.mkdtemp())
save_plan(planned.plan, out / "plan.json")
again = load_plan(out / "plan.json")
print("round trip:", np.array_equal(again.trajectory.points_mm, planned.plan.trajectory.points_mm))
write_waypoints_csv(planned.plan, planned.timing, out / "waypoints.csv")
write_rapid(planned.plan, out / "program.mod", force_control=True, robot=planned.robot)
print((out / "waypoints.csv").read_text().splitlines()[:3])
text = (out / "program.mod").read_text().splitlines()
print("\\n".join([l for l in text if "tooldata" in l or "wobjdata" in l]
                + [l for l in text[text.index("  PROC main()"):] if not l.strip().startswith(("FCPressL", "MoveL"))][:16]))"""),
])
