"""The whole pipeline on small models the tests build: end to end (waypoints on the surface, every face
point ground, feed and acceleration limits, JSON round trip, a RAPID module that parses, the simulator
against the optimiser's own prediction), CAD exports as users bring them, and bad input."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import trimesh

from hubopt.cli import main
from hubopt.errors import InputError
from hubopt.export import load_plan, plan_to_dict, save_plan, write_rapid, write_waypoints_csv
from hubopt.hubgen import HubSpec, build_hub
from hubopt.passes import SurfaceLifter
from hubopt.plan import Config, PlanConfig, plan_hub, simulate_plan, summary
from hubopt.surface import surface_from_mesh
from hubopt.trajectory import acceleration

from .rapid_syntax import check_rapid

SMALL = HubSpec(outer_radius_mm=120, flange_width_mm=25, hub_radius_mm=50, bore_radius_mm=18, dish_depth_mm=8,
                thickness_mm=10, spokes=3, spoke_width_mm=30, window_inner_mm=55, window_outer_mm=90,
                window_corner_mm=6, lug_holes=0, lug_circle_mm=35, lug_radius_mm=5, sections=128)
FAST = Config(plan=PlanConfig(r_mm=2.0, station_mm=12.0, row_mm=3.0, sim_spacing_mm=2.5, sim_step_mm=1.0))


@pytest.fixture(scope="module")
def small_hub() -> trimesh.Trimesh:
    return build_hub(SMALL)


@pytest.fixture(scope="module")
def planned(small_hub):
    return plan_hub(surface=surface_from_mesh(small_hub, "small_hub"), config=FAST)


@pytest.fixture(scope="module")
def depth_map(planned):
    return simulate_plan(planned)


def plate(r_in: float = 40.0, r_out: float = 100.0, sections: int = 256, top_only: bool = False) -> trimesh.Trimesh:
    """An annular plate 10 mm thick with its front face at z = 0 (or only that face: an open mesh)."""
    m = trimesh.creation.annulus(r_min=r_in, r_max=r_out, height=10.0, sections=sections)
    m.apply_translation([0.0, 0.0, -5.0])
    if top_only:
        top = np.flatnonzero((m.face_normals[:, 2] > 0.99) & (m.triangles_center[:, 2] > -1e-6))
        m = m.submesh([top], append=True)
    return m


# ------------------------------------------------------------------------------------------ end to end

def test_every_contact_waypoint_lies_on_the_surface(planned):
    t = planned.plan.trajectory
    pts = t.points_mm[t.contact]
    z, _, hit = SurfaceLifter(planned.face.mesh).lift(pts[:, :2])
    assert hit.all()
    assert np.max(np.abs(z[:, 2] - pts[:, 2])) < 1e-6


def test_every_face_point_is_ground(depth_map):
    assert len(depth_map.cloud) > 1000
    assert depth_map.depth_um.min() > 0.0


def test_the_pad_never_bottoms_out(depth_map):
    """No simulated pose of the plan has h(F) above the pad's thickness.  (On this small hub h stays below
    3.6 mm and no waypoint is dropped; the drop itself is tested on a plate's edge in test_pass_ends.py, and
    on the default hub it removes the spoke passes' first waypoints, where h reached 22.8 mm.)"""
    assert depth_map.bottomed_poses == 0
    assert depth_map.h_range_mm[1] <= FAST.process.pad_thickness_mm


def test_feed_and_acceleration_within_limits(planned):
    p = planned.plan.config.process
    t, tm = planned.plan.trajectory, planned.timing
    c = t.contact
    assert np.all(tm.speed_mm_s[c] <= p.v_max_mm_s + 1e-9)
    assert np.all(tm.speed_mm_s[c] <= t.speed_mm_s[c] + 1e-9)
    assert np.max(np.abs(acceleration(t, tm))) <= p.a_max_mm_s2 * (1 + 1e-9)
    # Times add up: grinding + air = total.
    assert tm.contact_s + tm.air_s == pytest.approx(tm.total_s, rel=1e-12)


def test_json_round_trip(planned, tmp_path):
    save_plan(planned.plan, tmp_path / "plan.json")
    back = load_plan(tmp_path / "plan.json")
    assert plan_to_dict(back) == plan_to_dict(planned.plan)
    assert back.config == planned.plan.config
    for a, b in zip(back.cells, planned.plan.cells):
        np.testing.assert_array_equal(a.dwell_per_mm, b.dwell_per_mm)
        np.testing.assert_array_equal(a.profile.P, b.profile.P)
    np.testing.assert_array_equal(back.trajectory.points_mm, planned.plan.trajectory.points_mm)
    data = json.loads((tmp_path / "plan.json").read_text())
    data["version"] = 99
    (tmp_path / "new.json").write_text(json.dumps(data))
    with pytest.raises(InputError, match="version 99"):
        load_plan(tmp_path / "new.json")


@pytest.mark.parametrize("force_control", [False, True])
def test_rapid_module_parses(planned, tmp_path, force_control):
    path = tmp_path / "program.mod"
    write_rapid(planned.plan, path, force_control=force_control)
    text = path.read_text()
    assert check_rapid(text) == []
    n = len(planned.plan.trajectory)
    assert text.count("CONST robtarget") == n
    assert ("FCPressL" in text) == force_control


def test_rapid_checker_finds_errors(planned, tmp_path):
    path = tmp_path / "program.mod"
    write_rapid(planned.plan, path)
    text = path.read_text()
    assert check_rapid(text.replace("ENDPROC", "")) != []
    assert check_rapid(text.replace("MoveL p5,", "MoveL p999999,", 1)) != []
    assert check_rapid(text.replace("CONST robtarget p3 := [[", "CONST robtarget p3 := [[[", 1)) != []


def test_waypoint_csv(planned, tmp_path):
    write_waypoints_csv(planned.plan, planned.timing, tmp_path / "w.csv")
    rows = (tmp_path / "w.csv").read_text().splitlines()
    assert len(rows) == len(planned.plan.trajectory) + 1
    q = np.loadtxt(tmp_path / "w.csv", delimiter=",", skiprows=1, usecols=(4, 5, 6, 7))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
    # The quaternion carries the tilt: the tool's z is the tilted disc axis, at omega from the normal.
    from scipy.spatial.transform import Rotation
    t = planned.plan.trajectory
    k = int(np.flatnonzero(t.contact)[10])
    z_t = Rotation.from_quat(q[k, [1, 2, 3, 0]]).as_matrix()[:, 2]
    angle = np.arccos(np.clip(-z_t @ t.normals[k], -1, 1))
    assert angle == pytest.approx(planned.plan.config.process.tilt_rad, abs=1e-5)


def test_simulator_agrees_with_the_optimiser_on_a_flat_plate():
    """Where both apply (a flat face, 30 mm in from its edges and 30 mm from where the tool lands or lifts,
    which the optimiser's profile model leaves out), the simulator's depth and the optimiser's own prediction
    agree within 8 um RMS with a mean difference under 2 um.  (The feed refinement is off: it replans the feed
    on the whole face, and its own model is checked against the simulator below.)"""
    from scipy.spatial import cKDTree
    cfg = dataclasses.replace(FAST, plan=dataclasses.replace(FAST.plan, sim_spacing_mm=2.0, refine="off"))
    pl = plan_hub(surface=surface_from_mesh(plate(40.0, 130.0), "plate"), config=cfg)
    dm = simulate_plan(pl)
    pts = dm.cloud.points_mm
    r = np.hypot(pts[:, 0], pts[:, 1])
    t = pl.plan.trajectory
    change = np.flatnonzero(np.diff(t.contact.astype(int)) != 0)
    ends = t.points_mm[np.concatenate([change, change + 1])]
    far = cKDTree(ends[:, :2]).query(pts[:, :2])[0] > 30.0
    both = (r > 40.0 + 30.0) & (r < 130.0 - 30.0) & far
    assert both.sum() > 1000
    err = dm.depth_um[both] - pl.prediction.depth(pts[both, :2])
    assert np.sqrt(np.mean(err ** 2)) < 8.0
    assert abs(np.mean(err)) < 2.0


def test_refined_feed_agrees_with_the_simulator_and_improves_the_face(planned, depth_map):
    """The feed refinement's own model (2 mm points, 1.5 mm poses, slowness linear along a move) against the
    simulator (its cloud and pose step) over the whole small hub: mean within 2 um, RMS within 10 um (on the
    default hub the measured figures are -0.7 um and 5.1 um standard deviation).  And the refined feed puts
    more of the simulated face within tolerance than the spacing stage's own feed, with a smaller RMS."""
    ref = planned.refinement
    assert ref is not None and ref.after.rms_um < ref.before.rms_um
    err = depth_map.depth_um - ref.depth_at(depth_map.cloud.points_mm[:, :2])
    assert abs(np.mean(err)) < 2.0
    assert np.sqrt(np.mean(err ** 2)) < 10.0
    off = dataclasses.replace(FAST, plan=dataclasses.replace(FAST.plan, refine="off"))
    unrefined = simulate_plan(plan_hub(surface=planned.surface, config=off))
    assert depth_map.stats.within_tol > unrefined.stats.within_tol
    assert depth_map.stats.rms_um < unrefined.stats.rms_um


def test_summary_and_report(planned, depth_map, tmp_path):
    from hubopt.report import write_report
    s = summary(planned, depth_map)
    for key in ("sub_regions", "lifts", "interval_mm", "grinding_s", "total_s", "mr_um", "rms_um", "within_tol",
                "max_over_um"):
        assert key in s
    assert s["total_s"] > s["grinding_s"] > 0
    names = write_report(planned, depth_map, s, tmp_path)
    for n in names:
        assert (tmp_path / n).stat().st_size > 500
    assert "share within tolerance" in (tmp_path / "report.html").read_text()


@pytest.mark.parametrize("level_search", ["closed", "polish"])
def test_global_mode_plans_rings_by_the_level_search(planned, level_search):
    """spacing = "global": the open sub-regions' passes come from the global NLP; the closed ones' from the
    level search, kept with "closed" and moved by the global NLP with "polish"."""
    cfg = dataclasses.replace(FAST, plan=dataclasses.replace(FAST.plan, spacing="global", refine="off",
                                                             level_search=level_search))
    g = plan_hub(surface=planned.surface, config=cfg)
    rings = {c.cell for c in planned.plan.cells if c.method == "level_search"}
    spokes = {c.cell for c in planned.plan.cells if len(c.levels_mm) and c.method != "level_search"}
    assert rings and spokes                              # the small hub has both kinds
    method = {c.cell: c.method for c in g.plan.cells}
    assert all(method[i] == ("level_search" if level_search == "closed" else "global") for i in rings)
    assert all(method[i] == "global" for i in spokes)


def test_same_input_and_seed_give_the_same_plan(small_hub, planned):
    again = plan_hub(surface=surface_from_mesh(small_hub, "small_hub"), config=FAST)
    d1, d2 = plan_to_dict(planned.plan), plan_to_dict(again.plan)
    d1.pop("planning_s"), d2.pop("planning_s")
    for c in d1["cells"] + d2["cells"]:
        c.pop("wall_s")
    assert d1 == d2


# ----------------------------------------------------------------------------------------- CAD exports

def dish(sections: int, rings: int) -> trimesh.Trimesh:
    """A dished annulus (z = -r^2 / 400 mm, radii 40-100 mm, 10 mm thick) with ``sections`` facets round the
    axis and ``rings`` across: 24 x 4 gives the edges of 15-26 mm of a coarse CAD export."""
    r = np.linspace(40.0, 100.0, rings + 1)
    top = np.column_stack([r, -r ** 2 / 400.0])
    prof = np.vstack([top, (top - [0.0, 10.0])[::-1]])
    m = trimesh.creation.revolve(np.vstack([prof, prof[:1]]), sections=sections)
    if m.volume < 0:
        m.invert()
    return m


def test_coarse_mesh_is_refused_then_smoothed():
    from hubopt.plan import facet_angle_deg
    surf = surface_from_mesh(dish(24, 4), "coarse")
    with pytest.raises(InputError, match="coarse.*smooth"):
        plan_hub(surface=surf, config=FAST)
    cfg = dataclasses.replace(FAST, plan=dataclasses.replace(FAST.plan, coarse="smooth"))
    pl = plan_hub(surface=surf, config=cfg)
    assert len(pl.plan.trajectory) > 100
    assert facet_angle_deg(pl.face.mesh) <= cfg.plan.max_facet_deg
    # A fine export of the same dish passes as it is.
    plan_hub(surface=surface_from_mesh(dish(256, 60), "fine"), config=FAST)


def test_overlapping_shells_are_planned():
    a = plate(40.0, 100.0)
    b = plate(70.0, 110.0)                            # a second shell overlapping the first, same front plane
    both = trimesh.util.concatenate([a, b])
    pl = plan_hub(surface=surface_from_mesh(both, "shells"), config=FAST)
    assert pl.face.region.area == pytest.approx(np.pi * (110.0 ** 2 - 40.0 ** 2), rel=0.02)
    dm = simulate_plan(pl)
    assert dm.depth_um.min() > 0


def test_open_mesh_is_planned():
    m = plate(40.0, 100.0, top_only=True)
    assert not m.is_watertight
    pl = plan_hub(surface=surface_from_mesh(m, "open"), config=FAST)
    assert len(pl.plan.cells) >= 1 and len(pl.plan.trajectory) > 100


def test_axis_not_z_is_refused_then_planned(tmp_path):
    m = plate(40.0, 100.0)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))   # axis now along +x
    path = tmp_path / "sideways.stl"
    m.export(path)
    with pytest.raises(InputError, match="axis"):
        plan_hub(path, FAST)
    pl = plan_hub(path, FAST, axis=(1.0, 0.0, 0.0))
    assert len(pl.plan.trajectory) > 100


# ------------------------------------------------------------------------------------------- bad input

def _run(argv, capsys):
    code = main(["--quiet", *argv])
    err = capsys.readouterr().err.strip()
    return code, err


def _bad_inputs(tmp_path):
    good = tmp_path / "plate.stl"
    plate().export(good)
    metres = tmp_path / "metres.stl"
    m = plate()
    m.apply_scale(1e-3)
    m.export(metres)
    garbage = tmp_path / "broken.stl"
    garbage.write_bytes(b"solid x\n facet nonsense\n")
    unknown = tmp_path / "hub.step"
    unknown.write_text("ISO-10303-21;")
    steep = tmp_path / "funnel.stl"
    cone = trimesh.creation.cone(radius=100.0, height=150.0, sections=128)     # faces 56 deg off the axis
    cone.export(steep)
    bad_key = tmp_path / "bad_key.toml"
    bad_key.write_text("[plan]\nspacing = \"global\"\nfoo = 1\n")
    bad_unit = tmp_path / "bad_unit.toml"
    bad_unit.write_text("[process]\nforce_n = \"12 kg\"\n")
    return {
        "missing file": ([str(tmp_path / "nope.stl")], "not found"),
        "unreadable file": ([str(garbage)], "cannot read|no triangles"),
        "unknown format": ([str(unknown)], "unknown model format"),
        "mesh in metres": ([str(metres)], "metres"),
        "face out of reach": ([str(steep)], "no triangle faces the front"),
        "unknown config key": ([str(good), "--config", str(bad_key)], "unknown key.*foo"),
        "wrong unit": ([str(good), "--config", str(bad_unit)], "unit 'kg'"),
    }


def test_bad_input_gives_one_line_and_writes_nothing(tmp_path, capsys):
    import re
    for name, (argv, pattern) in _bad_inputs(tmp_path).items():
        out = tmp_path / f"out_{name.replace(' ', '_')}"
        code, err = _run(["plan", *argv, "--out", str(out)], capsys)
        assert code == 2, name
        assert len(err.splitlines()) == 1, (name, err)
        assert re.search(pattern, err), (name, err)
        assert not out.exists(), name
    leftovers = [p for p in tmp_path.iterdir() if p.name.startswith("tmp")]
    assert leftovers == []
