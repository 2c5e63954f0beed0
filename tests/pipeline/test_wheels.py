"""Real-wheel behaviour: contact against the whole part, the tool's clearance, the reachable face, the quality
gate, and CAD exports as they come (open, many shells, metres, any axis)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import shapely
import trimesh

from hubopt.errors import InputError
from hubopt.geometry.cloud import face_cloud
from hubopt.geometry.hubgen import HubSpec, build_hub
from hubopt.geometry.passes import SurfaceLifter
from hubopt.geometry.surface import surface_from_mesh
from hubopt.model.contact import (
    DiscGrid,
    MeshSurface,
    Plane,
    approach_many,
    element_gaps,
    element_weights,
    force_exact,
    plane_frames,
    solve_contact,
    tool_frames,
)
from hubopt.model.feasibility import least_approach_mm
from hubopt.model.tool import Clearance, ToolShape
from hubopt.motion.refine import feed_model
from hubopt.motion.trajectory import (
    Trajectory,
    clear_trajectory,
    contact_runs,
    time_parameterise,
    turn_speed_caps,
)
from hubopt.params import MoveParams, ProcessParams
from hubopt.pipeline.plan import (
    Motion,
    _trim_unheld,
    fastest_feed,
    layout_face,
    plan_hub,
    refine_motion,
    trim_motion,
)
from hubopt.pipeline.reach import reach_map
from hubopt.pipeline.summary import quality_gate
from hubopt.pipeline.verification import verify_planned

from ..helpers import FAST, SMALL, plate, straight_pass

WALL_X = (60.0, 80.0)


def plate_with_wall(height: float = 50.0) -> trimesh.Trimesh:
    """A 400 x 400 mm plate, its top at z = 0, with a wall across it at x in WALL_X standing ``height`` mm."""
    plate = trimesh.creation.box((400.0, 400.0, 10.0))
    plate.apply_translation([0.0, 0.0, -5.0])
    wall = trimesh.creation.box((WALL_X[1] - WALL_X[0], 400.0, height))
    wall.apply_translation([np.mean(WALL_X), 0.0, height / 2])
    return trimesh.util.concatenate([plate, wall])


def test_a_wall_under_the_housing_is_a_collision_and_the_other_side_is_clear():
    p, tool = ProcessParams(), ToolShape()
    clear = Clearance(plate_with_wall(), tool, p)
    # the plate is lowered by the approach of the tilted disc on the plane it presses (force balance there)
    flat = solve_contact(plane_frames(p), Plane(np.zeros(3), np.array([0.0, 0.0, 1.0])), p)
    assert clear.h_mm == pytest.approx(flat.h_mm, rel=1e-2) and flat.force_n == pytest.approx(p.force_n)
    up = np.array([[0.0, 0.0, 1.0]])
    at = np.array([[0.0, 0.0, 0.0]])
    # feeding +x the disc lies behind the contact (x < 0), away from the wall: clear
    assert not clear.collides(at, up, np.array([[1.0, 0.0, 0.0]]), p)[0]
    # feeding -x the disc and the housing above it reach x = 2 R: over the wall
    assert clear.collides(at, up, np.array([[-1.0, 0.0, 0.0]]), p)[0]
    # a wall lower than the plate's bottom (the pad's top less the approach) is not struck
    low = Clearance(plate_with_wall(height=0.5 * (p.pad_thickness_mm - clear.h_mm) - tool.clearance_mm), tool, p)
    assert not low.collides(at, up, np.array([[-1.0, 0.0, 0.0]]), p)[0]


def test_clear_trajectory_turns_a_run_to_its_clear_side():
    p = ProcessParams()
    clear = Clearance(plate_with_wall(), ToolShape(), p)
    run = straight_pass(-50.0, 40.0, 0.0, 10.0)
    # the same pass fed towards -x: its disc, ahead of the wall-side end, strikes the wall
    back = dataclasses.replace(run, points_mm=run.points_mm[::-1].copy(), feed_dir=-run.feed_dir)
    assert clear.collides(back.points_mm, back.normals, back.feed_dir, p).any()
    out, counts = clear_trajectory(back, clear, p, MoveParams())
    assert counts["runs_turned"] == 1 and counts["waypoints_left_out"] == 0
    assert not clear.collides(out.points_mm, out.normals, out.feed_dir, p).any()
    np.testing.assert_array_equal(out.points_mm, back.points_mm)          # the path is the same, the tilt turned
    # walled in on both sides: the end near each wall is clear only tilted away from it, so the run is ground as
    # pieces tilted to either side, split by a lift where the side changes; what strikes either way is left out
    both = trimesh.util.concatenate([plate_with_wall(), plate_with_wall().apply_translation([-140.0, 0.0, 0.0])])
    boxed = Clearance(both, ToolShape(), p)
    fwd = boxed.collides(back.points_mm, back.normals, back.feed_dir, p)
    rev = boxed.collides(back.points_mm, back.normals, -back.feed_dir, p)
    assert (fwd & ~rev).any() and (rev & ~fwd).any() and (fwd & rev).any()
    out, counts = clear_trajectory(back, boxed, p, MoveParams())
    assert counts["waypoints_left_out"] == int(np.sum(fwd & rev))
    assert counts["waypoints_turned"] == min(int(np.sum(fwd & ~rev)), int(np.sum(rev & ~fwd)))
    c = out.contact
    assert c.sum() == len(back) - counts["waypoints_left_out"]
    assert not boxed.collides(out.points_mm[c], out.normals[c], out.feed_dir[c], p).any()
    runs = contact_runs(c)
    sides = {int(np.sign(out.feed_dir[a, 0])) for a, _ in runs}
    assert sides == {-1, 1}
    for a, b in runs:                       # one side per run, a lift off and a landing between runs
        assert len({int(np.sign(x)) for x in out.feed_dir[a:b + 1, 0]}) == 1
        if b + 1 < len(out):
            assert out.points_mm[b + 1, 2] == pytest.approx(MoveParams().lift_mm)


def test_the_pad_rests_on_a_ledge_beside_the_face():
    """Contact against the whole part: a ledge 2 mm high under the tilted disc's raised side, 10 mm behind the
    contact point (not part of the face), carries force, so the approach is smaller than on the face alone; the
    force balance holds on the part."""
    p = ProcessParams()
    face = trimesh.creation.box((400.0, 400.0, 10.0))
    face.apply_translation([0.0, 0.0, -5.0])
    ledge = trimesh.creation.box((140.0, 400.0, 2.0))
    ledge.apply_translation([-80.0, 0.0, 1.0])                            # x in [-150, -10], behind the contact
    part = trimesh.util.concatenate([face, ledge])
    fr = tool_frames(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), p)
    whole = MeshSurface(part, backoff_mm=p.pad_thickness_mm)
    alone = MeshSurface(face, backoff_mm=p.pad_thickness_mm)
    grid = DiscGrid(30, 180)
    h_whole, h_alone = approach_many([fr], whole, p, grid)[0], approach_many([fr], alone, p, grid)[0]
    assert h_whole < h_alone - 0.1
    g = element_gaps(fr, whole, p, grid)
    rho, th, area = grid.elements(p.disc_radius_mm)
    assert force_exact(h_whole, g, element_weights(area, p), p.beta) == pytest.approx(p.force_n, rel=1e-3)


DEEP = dataclasses.replace(SMALL, lip_height_mm=30.0)
"""The small hub with its rim's lip standing 30 mm above the flange: higher than the spokes (8 mm)."""


@pytest.fixture(scope="module")
def deep_planned():
    return plan_hub(surface=surface_from_mesh(build_hub(DEEP), "deep"), config=FAST)


def test_deep_dish_hub_is_planned_clear_of_its_lip(deep_planned):
    """On a hub whose lip stands above the spokes the planned program never strikes the part, in the verifier's
    replay (every 2 mm along every move); what the tool cannot reach is mapped and left out of the figures over
    the reachable face."""
    v = verify_planned(deep_planned).verification
    assert v.collision_poses > 1000
    assert v.collisions == 0
    assert 0.5 < v.reachable_share < 1.0                                   # next to the lip, the housing strikes
    assert v.reach_stats.within_tol >= v.stats.within_tol
    flat = layout_face(None, FAST, surface=surface_from_mesh(build_hub(SMALL), "flat"))
    assert reach_map(flat.face, flat.lifter, FAST).share > deep_planned.reach.share


def test_reach_along_the_passes_is_the_clear_feed_along_the_sweep_curves(deep_planned):
    """The map's points reachable along the passes are those where a tool pose feeding along the sweep arc
    through them, either way, is clear; they are a part of the reachable points."""
    rc, face = deep_planned.reach, deep_planned.face
    assert rc.along_passes is not None and not np.any(rc.along_passes & ~rc.reachable)
    p = FAST.process
    clear = face.clearance(FAST.tool, p)
    rng = np.random.default_rng(3)
    k = rng.choice(len(rc.points_mm), size=min(300, len(rc.points_mm)), replace=False)
    xy = rc.points_mm[k, :2]
    tangent = np.column_stack([-xy[:, 1], xy[:, 0], np.zeros(len(k))]) / np.hypot(xy[:, 0], xy[:, 1])[:, None]
    nrm = np.asarray(SurfaceLifter(face.mesh).lift(xy)[1])
    surface, least = face.contact_surface(p.pad_thickness_mm), least_approach_mm(p, FAST.plan.gap_min_mm)

    def posed(feed):
        """(k,) bool: the pose feeding along ``feed`` is clear and presses its point."""
        frames = [tool_frames(x, n, f, p) for x, n, f in zip(rc.points_mm[k], nrm, feed)]
        return ~clear.collides(rc.points_mm[k], nrm, feed, p) & (approach_many(frames, surface, p) >= least)
    assert np.array_equal(posed(tangent) | posed(-tangent), rc.along_passes[k])
    assert 0.0 < rc.along_share <= rc.share


def pocketed_plate(pocket_mm: float, outer_mm: float, ring_mm: float = 6.0) -> trimesh.Trimesh:
    """A round plate whose face is a pocket floor (z = 0, radius ``pocket_mm``) inside a ring standing
    ``ring_mm`` above it out to ``outer_mm``: lower than the tool's plate above the pad (8.6 mm at the default
    force), so a pose on the floor is clear, but higher than the tilted disc's bottom over the ring when the pocket
    is narrow."""
    floor = trimesh.creation.cylinder(radius=pocket_mm, height=10.0, sections=256)
    floor.apply_translation([0.0, 0.0, -5.0])
    ring = trimesh.creation.annulus(r_min=pocket_mm, r_max=outer_mm, height=ring_mm + 10.0, sections=256)
    ring.apply_translation([0.0, 0.0, ring_mm / 2 - 5.0])
    return trimesh.util.concatenate([floor, ring])


def test_a_pocket_narrower_than_the_disc_is_held_off_and_a_wide_one_is_reached():
    """Reach asks that a clear pose press its point.  In a pocket 24 mm across inside a ring 6 mm high, the
    disc posed at any floor point, in any direction, lies over the ring within 24 mm of its contact edge, where
    the tilted disc (12 deg) is at most 24 sin(12 deg) = 5 mm above the floor: the pad rests on the ring and the
    floor is not pressed (held off), though the tool is clear.  In a pocket 200 mm across, a pose whose disc
    lies towards the centre (one of the eight directions is within 22.5 deg of it) keeps the disc over the floor
    for every point within 90 mm of the centre: they are all reached.  The ring's top is reached in both."""
    cfg = dataclasses.replace(FAST, plan=dataclasses.replace(FAST.plan, reach_spacing_mm=5.0))
    for pocket, outer, floor_reached in ((12.0, 80.0, False), (100.0, 120.0, True)):
        lay = layout_face(None, cfg, surface=surface_from_mesh(pocketed_plate(pocket, outer), "pocket"))
        rc = reach_map(lay.face, lay.lifter, cfg)
        r, z = np.hypot(rc.points_mm[:, 0], rc.points_mm[:, 1]), rc.points_mm[:, 2]
        floor = (np.abs(z) < 0.5) & (r < min(pocket - 1.0, 90.0))
        top = (z > 5.5) & (r > pocket + 1.0) & (r < outer - 1.0)
        assert floor.sum() >= 10 and top.sum() >= 100
        assert rc.reachable[top].all()
        if floor_reached:
            assert rc.reachable[floor].all()
        else:
            assert not rc.reachable[floor].any() and rc.held_off[floor].all()
        assert not np.any(rc.held_off & rc.reachable)
        assert rc.held_off_share == pytest.approx(rc.held_off.mean())


def rimmed_plate(r_in: float = 40.0) -> trimesh.Trimesh:
    """An annular plate (radii r_in-120 mm, its face at z = 0) with a rim wall at radii 110-120 mm standing 30 mm
    above it: next to the wall, a tool feeding along the arcs meets the wall with its plate or housing on either
    tilt side, while one feeding across the wall, its disc away from it, is clear."""
    rim = trimesh.creation.annulus(r_min=110.0, r_max=120.0, height=30.0, sections=256)
    rim.apply_translation([0.0, 0.0, 15.0])
    return trimesh.util.concatenate([plate(r_in, 120.0, sections=256), rim])


def test_cross_passes_grind_what_the_sweep_s_passes_cannot_reach_clear():
    """Where the tool is clear feeding across the arcs but not along them, straight cross passes grind the face:
    the share of the reachable face within tolerance rises by more than 30 points from what the sweep's passes
    alone feed along, no pose strikes the part, each cross pass runs straight in its patch's direction, and its
    cells are numbered after the sweep's.  The sweep's own sub-regions then leave out the ring where no pose
    along the arcs is clear and presses the face (patches smaller than the disc stay in them), so the tool
    clearance leaves out a tenth of the waypoints or fewer of those it leaves out of the sweep planned over the
    whole face."""
    face_rule = dataclasses.replace(FAST.face, r_max_mm=108.0, part="any")          # not the rim's top
    cfg = dataclasses.replace(FAST, face=face_rule, plan=dataclasses.replace(
        FAST.plan, cross="lines", profile_station_mm=16.0, profile_step_mm=6.0))
    surface = surface_from_mesh(rimmed_plate(), "rimmed")
    off = plan_hub(surface=surface, config=dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, cross="off")))
    crossed = plan_hub(surface=surface, config=cfg)
    assert off.cross == () and off.reach.along_cross is None
    rc = crossed.reach
    assert rc.sweep_share == pytest.approx(off.reach.sweep_share) and rc.sweep_share < 0.3 < 0.6 < rc.share
    # the cross patches feed the tool clear at points the sweep's passes do not
    assert not np.any(rc.along_cross & (rc.along_passes | ~rc.reachable))
    assert rc.along_share > rc.sweep_share + 0.3
    angles = {pa.angle_deg for pa in crossed.cross}
    assert len(angles) >= 2                               # a ring round the wall needs more than one direction
    sweep_cells = {c.index for c in crossed.segmentation.cells}
    cross_cells = [c.index for pa in crossed.cross for c in pa.segmentation.cells]
    seg = crossed.segmentation
    inside = np.zeros(len(rc.points_mm), bool)
    for cell in seg.cells:
        inside |= shapely.contains_xy(cell.polygon(seg.r_mm), rc.points_mm[:, 0], rc.points_mm[:, 1])
    assert inside.any() and rc.along_passes[inside].mean() > 0.8
    assert off.clearance["waypoints_left_out"] > 200
    assert crossed.clearance["waypoints_left_out"] <= 0.1 * off.clearance["waypoints_left_out"]
    assert len(set(cross_cells)) == len(cross_cells) and min(cross_cells) > max(sweep_cells)
    tile = cfg.plan.cross_tile_mm
    for pa in crossed.cross:
        # each patch lies in one square of the tile grid, and is not shattered into sub-regions too small to grind
        x0, y0, x1, y1 = pa.region.bounds
        assert np.array_equal(np.floor(np.array([x0, y0]) / tile), np.floor((np.array([x1, y1]) - 1e-6) / tile))
        big = sum(a for a in (c.polygon(pa.segmentation.r_mm).area for c in pa.segmentation.cells)
                  if a >= cfg.plan.min_cell_mm2)
        assert big > 0.9 * pa.region.area
        d = np.array([np.cos(np.radians(pa.angle_deg)), np.sin(np.radians(pa.angle_deg))])
        mine = {c.index for c in pa.segmentation.cells}
        for path in crossed.paths:
            for pas in path.passes:
                if pas.cell in mine:
                    step = np.diff(pas.points_mm[:, :2], axis=0)
                    along = np.abs(step @ d) / np.linalg.norm(step, axis=1)
                    assert along.min() > 0.999
    v_off, v = verify_planned(off).verification, verify_planned(crossed).verification
    assert v_off.collisions == 0 and v.collisions == 0
    # without them, no more of the reachable face than the sweep's passes feed along is within tolerance
    assert v_off.reach_stats.within_tol < rc.sweep_share / rc.share + 0.05
    assert v.reach_stats.within_tol > v_off.reach_stats.within_tol + 0.3, (v_off.reach_stats, v.reach_stats)
    # nothing gross: FAST has no verify-and-tighten rounds, which hold the last micrometres
    assert v.stats.max_over_um < cfg.process.max_over_um


def test_passes_beside_the_arcs_grind_a_ring_that_no_pose_along_them_reaches():
    """A ring beside a wall where no pose along the arcs is clear: with cross = "beside" it is ground by passes
    along the arcs with the disc turned beside them.  Every such pass runs along its arc, each waypoint's tilt
    direction makes the patch's azimuth with the travel and points to one side of the arcs throughout a
    sub-region (a zig-zag runs passes both ways), no pose strikes the part, and more than half of the reachable
    face is within tolerance (the sweep's own passes grind none of it)."""
    face_rule = dataclasses.replace(FAST.face, r_max_mm=108.0, part="any")
    cfg = dataclasses.replace(FAST, face=face_rule, plan=dataclasses.replace(
        FAST.plan, cross="beside", profile_station_mm=30.0, profile_step_mm=10.0))
    planned = plan_hub(surface=surface_from_mesh(rimmed_plate(70.0), "rimmed"), config=cfg)
    assert planned.reach.sweep_share == 0.0 and planned.reach.share > 0.4
    beside = [pa for pa in planned.cross if pa.angle_deg is None]
    assert beside and all(abs(pa.azimuth_deg) in (45.0, 90.0) for pa in beside)
    azimuth = {c.index: np.radians(pa.azimuth_deg) for pa in beside for c in pa.segmentation.cells}
    tr = planned.plan.trajectory
    both_ways = False
    for cell, a in azimuth.items():
        ks = np.flatnonzero(tr.contact & (tr.cell == cell))[:-1]
        ks = ks[tr.contact[ks + 1] & (tr.cell[ks + 1] == cell)]
        if not len(ks):
            continue
        travel = tr.points_mm[ks + 1] - tr.points_mm[ks]
        travel /= np.linalg.norm(travel, axis=1, keepdims=True)
        radial = tr.points_mm[ks, :2] / np.linalg.norm(tr.points_mm[ks, :2], axis=1, keepdims=True)
        assert np.abs(np.einsum("ij,ij->i", travel[:, :2], radial)).max() < 0.2           # along the arcs
        t = tr.feed_dir[ks]
        assert np.allclose(np.abs(np.einsum("ij,ij->i", t, travel)), abs(np.cos(a)), atol=0.05)
        side = np.sign(np.einsum("ij,ij->i", t[:, :2], radial))
        assert len(set(side)) == 1
        ccw = np.sign(travel[:, 1] * radial[:, 0] - travel[:, 0] * radial[:, 1])
        both_ways |= len(set(ccw)) == 2
    assert both_ways
    v = verify_planned(planned).verification
    assert v.collisions == 0
    assert v.reach_stats.within_tol > 0.5, v.reach_stats


def test_a_face_no_pass_can_grind_clear_is_one_line_that_says_why():
    """The same ring with cross passes off: every pose along the arcs strikes the wall, so nothing can be
    ground; the plan stops with one line that says so and names the settings to change, not a solver's error."""
    face_rule = dataclasses.replace(FAST.face, r_max_mm=108.0, part="any")
    cfg = dataclasses.replace(FAST, face=face_rule, plan=dataclasses.replace(FAST.plan, cross="off"))
    with pytest.raises(InputError) as err:
        plan_hub(surface=surface_from_mesh(rimmed_plate(70.0), "rimmed"), config=cfg)
    msg = str(err.value)
    assert "\n" not in msg and "strike the part" in msg and 'cross = "lines"' in msg and "[tool]" in msg


def test_quality_gate_reasons():
    ok = {"within_tol_reachable": 0.9, "over_points": 0, "max_over_um": 0.0, "collisions": 0, "collision_poses": 9,
          "max_depth_um": 95.0}
    assert quality_gate(ok, 0.85)["passed"]
    # a program that grinds nothing fails even with the gate's share set to 0
    idle = quality_gate(dict(ok, within_tol_reachable=0.0, max_depth_um=0.0), 0.0)
    assert not idle["passed"] and "grinds nothing" in idle["reasons"][0]
    low = quality_gate(dict(ok, within_tol_reachable=0.8), 0.85)
    assert not low["passed"] and "min_within" in low["reasons"][0]
    assert not quality_gate(dict(ok, over_points=2, max_over_um=3.0), 0.85)["passed"]
    assert len(quality_gate(dict(ok, collisions=4, over_points=1), 0.85)["reasons"]) == 2


def test_open_multishell_export_in_metres_with_another_axis(tmp_path):
    """An OBJ in metres of several open shells, its axis along y: planned with the scale alone."""
    from hubopt.cli import main
    hub = build_hub(HubSpec(**{**dataclasses.asdict(SMALL), "sections": 96}))
    keep = np.flatnonzero(hub.face_normals[:, 2] > -0.5)                   # no underside: open
    hub = hub.submesh([keep], append=True)
    ang = np.arctan2(hub.triangles_center[:, 1], hub.triangles_center[:, 0])
    shells = [hub.submesh([np.flatnonzero((ang >= a) & (ang < a + np.pi / 2))], append=True)
              for a in np.arange(-np.pi, np.pi - 1e-9, np.pi / 2)]
    scene = trimesh.Scene()
    for k, s in enumerate(shells):
        s = s.copy()
        s.apply_scale(1e-3)
        s.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))      # z -> y
        scene.add_geometry(s, geom_name=f"shell{k}")
    path = tmp_path / "wheel_m.obj"
    scene.export(path)
    out = tmp_path / "plan"
    cfg = tmp_path / "fast.toml"
    FAST.to_toml(cfg)
    code = main(["--quiet", "plan", str(path), "--scale", "1000", "--config", str(cfg), "--out", str(out)])
    assert code in (0, 3)
    import json
    s = json.loads((out / "summary.json").read_text())
    assert s["frame"]["axis"] == pytest.approx([0.0, 1.0, 0.0], abs=1e-9)
    assert s["collisions"] == 0
    assert s["within_tol_face"] > 0.5
    assert "model_to_wheel row 3: 0 1 0 0" in (out / "program.mod").read_text()      # the file's y is the axis


def test_a_start_position_inside_the_part_is_raised_above_it():
    from hubopt.geometry.passes import layout_cells
    from hubopt.pipeline.plan import layout_face, sequence_cells, trajectory_of
    config = dataclasses.replace(FAST, moves=dataclasses.replace(FAST.moves, start_mm=(0.0, 0.0, -5.0)))
    layout = layout_face(None, config, surface=surface_from_mesh(build_hub(SMALL), "small"))
    cells = layout_cells(layout.segmentation, layout.lifter, 20.0, 1.0)
    sequenced = sequence_cells(dict(enumerate(cells)), layout, config)
    motion = trajectory_of(sequenced, layout, config)
    top = layout.face.part_mesh.bounds[1, 2]
    first = motion.trajectory.points_mm[0]
    assert first[2] == pytest.approx(top + config.moves.lift_mm)
    clear = layout.face.clearance(config.tool, config.process)
    t = motion.trajectory
    assert not clear.collides(t.points_mm[:1], t.normals[:1], t.feed_dir[:1], config.process)[0]


def test_air_moves_that_strike_are_routed_back_along_the_tool_axis_and_over_the_part():
    from hubopt.model.contact import tool_axes
    from hubopt.motion.trajectory import Trajectory, move_poses, safe_air_moves
    p, moves = ProcessParams(), MoveParams()
    part = plate_with_wall()
    clear = Clearance(part, ToolShape(), p)
    a, b = straight_pass(-50.0, 0.0, 0.0, 10.0), straight_pass(170.0, 220.0, 0.0, 10.0)
    hop = np.array([[0.0, 0.0, 10.0], [170.0, 0.0, 10.0]])          # straight through the wall
    traj = Trajectory(np.vstack([a.points_mm, hop, b.points_mm]), np.tile([0.0, 0.0, 1.0], (len(a) + len(b) + 2, 1)),
                      np.tile([1.0, 0.0, 0.0], (len(a) + len(b) + 2, 1)), np.full(len(a) + len(b) + 2, 10.0),
                      np.r_[np.ones(len(a), bool), [False, False], np.ones(len(b), bool)],
                      np.zeros(len(a) + len(b) + 2, int))
    safe_z = float(part.bounds[1, 2]) + moves.lift_mm
    assert clear.collides_frames(*move_poses(traj, len(a) - 1, len(a) + 2, p)).any()
    out, routing = safe_air_moves(traj, clear, p, moves, safe_z)
    assert routing.rerouted == 1 and routing.waypoints_left_out == 0
    air = np.flatnonzero(~out.contact)
    first, last = air[0] - 1, air[-1] + 1
    assert not clear.collides_frames(*move_poses(out, first, last, p)).any()      # clear every 2 mm
    _, d_axes, _ = tool_axes(a.points_mm[-1:], a.normals[-1:], a.feed_dir[-1:], p)
    np.testing.assert_allclose(out.points_mm[air[0]], a.points_mm[-1] + moves.lift_mm * d_axes[0][:, 2])
    assert out.points_mm[air, 2].max() == pytest.approx(safe_z)
    assert len(air) == 4                                   # off, over, over, on: the wall crossed above its top


def _run(points: np.ndarray, normal, feed) -> Trajectory:
    """One contact run through ``points`` (k, 3) with one normal and feed direction."""
    n = len(points)
    return Trajectory(points, np.tile(normal, (n, 1)), np.tile(feed, (n, 1)), np.full(n, 10.0), np.ones(n, bool),
                      np.zeros(n, int))


def _joined(first: Trajectory, then: Trajectory) -> Trajectory:
    """Two runs, the second reached by one straight move in the air to 10 mm above its first waypoint."""
    hop = Trajectory(then.points_mm[:1] + [0.0, 0.0, 10.0], then.normals[:1], then.feed_dir[:1], np.full(1, 20.0),
                     np.zeros(1, bool), np.zeros(1, int))
    return Trajectory(*(np.concatenate([getattr(r, k) for r in (first, hop, then)]) for k in
                        ("points_mm", "normals", "feed_dir", "speed_mm_s", "contact", "cell")))


def _strikes(traj: Trajectory, clear: Clearance, p: ProcessParams) -> int:
    """The verifier's count of poses where the tool strikes the part."""
    from hubopt.verify.verifier import collisions
    return collisions(traj, traj.orientations(p), clear, p.disc_radius_mm)[0]


def test_a_tool_backed_off_a_steep_wall_along_its_axis_climbs_straight_up_instead_of_striking_the_far_wall():
    """On a wall 75 deg steep the tool's axis lies 15 deg over the horizontal: backed off along it up to the
    part's top, the tool would reach the opposite wall of the channel. The way off backs off lift_mm and climbs
    straight up, and the verifier finds no strike anywhere."""
    from hubopt.motion.trajectory import safe_air_moves
    p, moves = ProcessParams(), MoveParams()
    floor = trimesh.creation.box((1200.0, 400.0, 10.0))
    floor.apply_translation([0.0, 0.0, -5.0])
    far = trimesh.creation.box((20.0, 400.0, 160.0))              # the channel's far wall, 330 mm across
    far.apply_translation([340.0, 0.0, 80.0])
    th = np.deg2rad(75.0)                                         # the steep wall: its face through x = 0
    n = np.array([np.sin(th), 0.0, np.cos(th)])
    wall = trimesh.Trimesh([[0, -200, 0], [0, 200, 0], [-150 / np.tan(th), 200, 150],
                            [-150 / np.tan(th), -200, 150], [-100, -200, 0], [-100, 200, 0], [-100, 200, 150],
                            [-100, -200, 150]],
                           [[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6], [0, 4, 5], [0, 5, 1], [3, 2, 6], [3, 6, 7],
                            [0, 3, 7], [0, 7, 4], [1, 5, 6], [1, 6, 2]])
    part = trimesh.util.concatenate([floor, far, wall])
    clear = Clearance(part, ToolShape(), p)
    y = np.arange(-60.0, 60.0 + 1e-9, 2.0)
    z0 = 80.0
    on_wall = _run(np.column_stack([np.full(len(y), -z0 / np.tan(th)), y, np.full(len(y), z0)]), n, [0, 1, 0])
    beyond = _run(np.column_stack([np.arange(460.0, 520.0, 2.0), np.zeros(30), np.zeros(30)]), [0, 0, 1], [1, 0, 0])
    traj = _joined(on_wall, beyond)
    for run in (on_wall, beyond):                                 # the tool fits at every contact waypoint
        assert not clear.collides(run.points_mm, run.normals, run.feed_dir, p).any()
    safe_z = float(part.bounds[1, 2]) + moves.lift_mm
    out, routing = safe_air_moves(traj, clear, p, moves, safe_z)
    assert routing.rerouted == 1 and routing.waypoints_left_out == 0
    assert _strikes(traj, clear, p) > 0 and _strikes(out, clear, p) == 0
    np.testing.assert_array_equal(out.points_mm[out.contact], traj.points_mm[traj.contact])


def test_a_run_whose_end_lies_under_an_overhang_is_cut_back_to_where_the_tool_can_climb_off():
    """A pass runs from the open under a slab 240 mm over the floor, and the next pass lies beyond a wall: the
    tool cannot climb off the end under the slab. The run is cut back to a waypoint off which it can; what is
    left out is counted, and the verifier finds no strike anywhere."""
    from hubopt.motion.trajectory import safe_air_moves
    p, moves = ProcessParams(), MoveParams()
    floor = trimesh.creation.box((1000.0, 400.0, 10.0))
    floor.apply_translation([0.0, 0.0, -5.0])
    slab = trimesh.creation.box((400.0, 400.0, 10.0))
    slab.apply_translation([200.0, 0.0, 245.0])
    wall = trimesh.creation.box((20.0, 400.0, 60.0))
    wall.apply_translation([-200.0, 0.0, 30.0])
    part = trimesh.util.concatenate([floor, slab, wall])
    clear = Clearance(part, ToolShape(), p)
    x = np.arange(-100.0, 100.0 + 1e-9, 1.0)
    under = _run(np.column_stack([x, np.zeros(len(x)), np.zeros(len(x))]), [0, 0, 1], [1, 0, 0])
    beyond = _run(np.column_stack([np.arange(-320.0, -260.0, 2.0), np.zeros(30), np.zeros(30)]), [0, 0, 1],
                  [1, 0, 0])
    traj = _joined(under, beyond)
    for run in (under, beyond):                                   # the tool fits at every contact waypoint
        assert not clear.collides(run.points_mm, run.normals, run.feed_dir, p).any()
    safe_z = float(part.bounds[1, 2]) + moves.lift_mm
    out, routing = safe_air_moves(traj, clear, p, moves, safe_z)
    kept = out.points_mm[out.contact]
    assert routing.waypoints_left_out == int(traj.contact.sum()) - len(kept) > 0 and routing.runs_left_out == 0
    assert _strikes(out, clear, p) == 0
    end = kept[kept[:, 0] > -200.0, 0].max()              # the first run's new end, still in the open
    assert end < 0.0
    assert set(map(tuple, kept)) <= set(map(tuple, traj.points_mm))
    # the run is cut no shorter than it must be: one waypoint further, backed off up to 100 mm along the tool's
    # axis and climbing straight up, the tool strikes the slab
    from hubopt.model.contact import tool_axes
    from hubopt.motion.trajectory import frames_along
    nxt = np.array([[end + 1.0, 0.0, 0.0]])
    _, ax, _ = tool_axes(nxt, under.normals[:1], under.feed_dir[:1], p)
    for d in (10.0, 100.0):
        q = nxt[0] + d * ax[0][:, 2]
        way = np.array([nxt[0], q, [q[0], q[1], safe_z + clear.reach_mm]])
        assert clear.collides_frames(*frames_along(way, np.repeat(ax, 3, 0), p.disc_radius_mm)).any()


def _rings_trajectory(radius_mm: float, times: int, ds_mm: float = 1.0) -> Trajectory:
    """``times`` closed passes, one over the other, on the circle of ``radius_mm`` in the plane z = 0, fed
    counter-clockwise, each from the air (20 mm above its start) and back to it."""
    n = int(round(2 * np.pi * radius_mm / ds_mm))
    a = 2 * np.pi * np.arange(n + 1) / n
    ring = np.column_stack([radius_mm * np.cos(a), radius_mm * np.sin(a), np.zeros(n + 1)])
    along = np.column_stack([-np.sin(a), np.cos(a), np.zeros(n + 1)])
    air = ring[:1] + [0.0, 0.0, 20.0]
    pts = np.vstack([air] + [np.vstack([ring, air]) for _ in range(times)])
    c = np.concatenate([[False]] + [np.r_[np.ones(n + 1, bool), False] for _ in range(times)])
    dirs = np.vstack([along[:1]] + [np.vstack([along, along[:1]]) for _ in range(times)])
    up = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    return Trajectory(pts, up, dirs, np.full(len(pts), 50.0), c, np.where(c, 0, -1))


def test_moves_that_over_grind_at_the_fastest_feed_are_left_out():
    """A pad that would grind a point past the limit at any feed is lifted there, not traded for over-grind: 16
    passes over one circle of an annular plate grind its line past wanted + over-grind - margin even at V_max;
    the trim leaves out moves until the fastest feed holds every point (also on points it never saw), keeps as
    much as that allows, and leaves a plan with nothing past the limit as it is."""
    config = FAST
    p, cfg = config.process, config.plan
    layout = layout_face(None, config, surface=surface_from_mesh(plate(top_only=True), "plate"))
    surface = layout.face.contact_surface(p.pad_thickness_mm)
    limit = p.target_depth_um + p.max_over_um - cfg.refine_over_margin_um
    # the depth of all moves at V_max, on a grid offset from every cloud the trim holds
    probe = face_cloud(layout.face.region.buffer(-0.5), layout.lifter, 1.3).points_mm + [0.4, 0.3, 0.0]
    probe[:, 2] = 0.0

    def at_v_max(traj):
        m = feed_model(traj, surface, probe, p, cfg.refine_step_mm)
        return m.depth(np.full(len(m.waypoints), 1.0 / p.v_max_mm_s))

    ring = _rings_trajectory(70.0, 1)
    one = Motion(ring, time_parameterise(ring, p))
    d1 = at_v_max(one.trajectory).max()
    assert 16 * d1 > limit > 2 * d1                       # 16 passes over-grind; fewer fit
    same = trim_motion(one, layout, config)               # nothing past the limit: the plan as it is
    assert same.trajectory is one.trajectory and same.removal is not None
    many = _rings_trajectory(70.0, 16)
    out = trim_motion(Motion(many, time_parameterise(many, p)), layout, config)
    kept = int(out.trajectory.contact.sum())
    assert 0 < kept < int(many.contact.sum())
    d = at_v_max(out.trajectory)
    assert d.max() <= limit + 0.05 * d1                   # a probe between the trim's points may see a little more
    # only what must go: at the fastest feed the line keeps more than the limit less two passes' peak
    line = np.abs(np.hypot(probe[:, 0], probe[:, 1]) - 70.0) < 1.0
    assert np.median(d[line]) > limit - 2 * d1
    assert out.clearance["plan_waypoints_left_out"] == int(many.contact.sum()) - kept


def test_a_verified_limit_that_no_feed_holds_leaves_out_moves_and_grinds_no_point_deeper():
    """Where a verify round lowers the limit below what the fastest feed grinds (a sector of 6 refined passes
    over one circle, held to half of it), the moves that grind most there are left out until the fastest feed
    holds it; the kept moves keep their feed, so no point of an offset probe grid is ground deeper, the rest of
    the circle keeps its passes, and the refinement's figures are the trimmed trajectory's."""
    config = FAST
    p, cfg = config.process, config.plan
    layout = layout_face(None, config, surface=surface_from_mesh(plate(top_only=True), "plate"))
    surface = layout.face.contact_surface(p.pad_thickness_mm)
    rings = _rings_trajectory(70.0, 6)
    motion = refine_motion(Motion(rings, time_parameterise(rings, p)), layout, config)

    def least(m: Motion) -> np.ndarray:
        model = m.refinement.model
        return model.depth(1.0 / fastest_feed(m.trajectory, p, config.moves)[model.waypoints])
    x, y = motion.refinement.model.points_mm[:, :2].T
    spot = (np.abs(np.hypot(x, y) - 70.0) < 3.0) & (x > 0) & (np.abs(y) < 20.0)
    limit = np.full(len(x), np.inf)
    limit[spot] = 0.5 * least(motion)[spot]
    assert spot.sum() > 10 and (limit[spot] > 1.0).all()
    out, dropped = _trim_unheld(motion, layout, config, None, limit)
    assert dropped == int(rings.contact.sum()) - int(out.trajectory.contact.sum())
    assert 0 < dropped < 0.2 * rings.contact.sum()                  # the sector's moves, not the circle
    assert (least(out)[spot] <= limit[spot] + 1e-9).all()
    sig = 1.0 / out.timing.speed_mm_s[out.refinement.model.waypoints]
    np.testing.assert_allclose(out.refinement.depth_after_um, out.refinement.model.depth(sig), atol=1e-9)

    probe = face_cloud(layout.face.region.buffer(-0.5), layout.lifter, 1.3).points_mm + [0.4, 0.3, 0.0]
    probe[:, 2] = 0.0

    def executed(m: Motion) -> np.ndarray:
        fm = feed_model(m.trajectory, surface, probe, p, cfg.refine_step_mm)
        return fm.depth(1.0 / m.timing.speed_mm_s[fm.waypoints])
    before, after = executed(motion), executed(out)
    assert np.all(after <= before + 1e-6)
    far = np.abs(np.hypot(probe[:, 0], probe[:, 1]) - 70.0) < 1.0
    far &= probe[:, 0] < -30.0                                       # across the circle from the sector
    np.testing.assert_allclose(after[far], before[far], atol=1e-6)
    assert after[far].min() > 0.5 * cfg.aim_um


def test_the_fastest_feed_slows_for_a_tight_turn_within_the_acceleration_limit():
    """On a straight pass the fastest feed is V_max; before a right-angle corner of radius 2 mm it falls to the
    turn's cap and comes back no faster than the acceleration limit allows (v^2 <= v_c^2 + 2 A d), reaching
    V_max again on legs long enough for it."""
    p, moves = ProcessParams(), MoveParams()
    line = straight_pass(-100.0, 100.0, 0.0, 10.0)
    np.testing.assert_allclose(fastest_feed(line, p, moves), p.v_max_mm_s)
    a = np.linspace(0.0, np.pi / 2, 8)
    corner = np.column_stack([2.0 * np.sin(a), 2.0 - 2.0 * np.cos(a), np.zeros(8)])      # from (0, 0) to (2, 2)
    legs = 2.0 * p.v_max_mm_s ** 2 / (2 * p.a_max_mm_s2)          # twice the way from rest to V_max [mm]
    m = int(legs)
    pts = np.vstack([np.column_stack([np.arange(-m, 0.0, 1.0), np.zeros(m), np.zeros(m)]), corner,
                     np.column_stack([np.full(m, 2.0), np.arange(3.0, m + 3.0, 1.0), np.zeros(m)])])
    n = len(pts)
    d = np.gradient(pts, axis=0)
    traj = Trajectory(pts, np.tile([0.0, 0.0, 1.0], (n, 1)), d / np.linalg.norm(d, axis=1, keepdims=True),
                      np.full(n, 10.0), np.ones(n, bool), np.zeros(n, int))
    v = fastest_feed(traj, p, moves)
    caps = turn_speed_caps(traj, p, moves.max_turn_deg_s)
    assert np.all(v <= caps + 1e-9) and v.min() < 0.5 * p.v_max_mm_s
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    k = int(np.argmin(v))
    assert np.all(v ** 2 <= v[k] ** 2 + 2 * p.a_max_mm_s2 * np.abs(s - s[k]) + 1e-6)
    assert v[0] == pytest.approx(p.v_max_mm_s) and v[-1] == pytest.approx(p.v_max_mm_s)
