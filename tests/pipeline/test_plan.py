"""The whole pipeline on small models the tests build: end to end (waypoints on the surface, every face
point ground, feed and acceleration limits, JSON round trip, a RAPID module that parses, the simulator
against the optimiser's own prediction), CAD exports as users bring them, and bad input."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

from hubopt.cli import main
from hubopt.errors import InputError
from hubopt.geometry.surface import surface_from_mesh
from hubopt.io.export import plan_to_dict
from hubopt.pipeline.plan import plan_hub, simulate_plan

from ..helpers import FAST, dish, heightfield, plate

# ------------------------------------------------------------------------------------------ end to end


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
    """The fixture's plan again (with its verify-and-tighten rounds): the same plan, the rounds' too."""
    again = plan_hub(surface=surface_from_mesh(small_hub, "small_hub"), config=planned.plan.config)
    assert again.tightening == planned.tightening
    d1, d2 = plan_to_dict(planned.plan), plan_to_dict(again.plan)
    d1.pop("planning_s"), d2.pop("planning_s")
    for c in d1["cells"] + d2["cells"]:
        c.pop("wall_s")
    assert d1 == d2


# ----------------------------------------------------------------------------------------- CAD exports


def test_coarse_mesh_is_smoothed_or_refused():
    from hubopt.geometry.face import facet_angle_deg, select_face
    surf = surface_from_mesh(dish(24, 4), "coarse")
    refuse = dataclasses.replace(FAST, plan=dataclasses.replace(FAST.plan, coarse="refuse"))
    with pytest.raises(InputError, match="coarse.*smooth"):
        plan_hub(surface=surf, config=refuse)
    cfg = FAST
    assert cfg.plan.coarse == "smooth"                                        # the default
    pl = plan_hub(surface=surf, config=cfg)
    assert facet_angle_deg(pl.face.mesh) <= cfg.plan.max_facet_deg
    assert len(pl.face.mesh.faces) > len(select_face(surf).mesh.faces)        # subdivided
    assert simulate_plan(pl).depth_um.min() > 0.0                             # and the whole face ground
    # A fine export of the same dish passes as it is: not subdivided.
    fine = surface_from_mesh(dish(256, 60), "fine")
    pf = plan_hub(surface=fine, config=FAST)
    assert len(pf.face.mesh.faces) == len(select_face(fine).mesh.faces)
    assert sum(len(c.levels_mm) for c in pf.plan.cells) >= 2


def test_smoothing_keeps_a_coarse_face_where_it_is_at_open_edges_and_where_pieces_touch():
    """One step of the smoothing on a coarse face (a paraboloid z = -r^2 / 400 mm in 20 mm facets, half its
    quads left out in a checkerboard, so that pieces of it touch at single vertices as a face selected from a
    part does): every vertex stays within 0.15 of a facet's size of the face it came from."""
    import open3d as o3d

    from hubopt.geometry.face import loop_subdivided
    x = np.arange(-100.0, 100.1, 20.0)
    grid = heightfield(lambda X, Y: -(X ** 2 + Y ** 2) / 400.0, x, x)
    nq = len(x) - 1
    quads = [i * nq + j for i in range(nq) for j in range(nq) if (i + j) % 2 == 0 or i < 3]
    face = grid.submesh([np.r_[quads, np.add(quads, nq * nq)]], append=True)
    smooth = loop_subdivided(face)
    assert len(smooth.faces) == 4 * len(face.faces)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(face.vertices, np.float32)),
                        o3d.core.Tensor(np.asarray(face.faces, np.uint32)))
    off = scene.compute_distance(o3d.core.Tensor(np.asarray(smooth.vertices, np.float32))).numpy()
    assert off.max() < 0.15 * 20.0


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
    assert pl.face.region.area == pytest.approx(np.pi * (100.0 ** 2 - 40.0 ** 2), rel=0.02)
    dm = simulate_plan(pl)
    assert dm.depth_um.min() > 0.0                                  # every face point ground
    assert dm.stats.max_over_um < FAST.process.max_over_um          # and none twice as far over as allowed


def test_axis_not_z_is_refused_then_planned(tmp_path):
    m = plate(40.0, 100.0)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))   # axis now along +x
    path = tmp_path / "sideways.stl"
    m.export(path)
    # round about x, but both sides alike: the styled side is not clear, and both flags are named
    with pytest.raises(InputError, match="--axis x or --axis -x"):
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
        "face out of reach": ([str(steep), "--axis", "z"], "no triangle faces the front"),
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


def test_with_paper_wear_the_refinement_plans_with_the_clock_of_its_own_feed(tmp_path):
    """A plate planned with paper wear (0.3 % per second, changed at every sub-region): refined once, each pose's
    K is that of the spacing stage's wear clock; with the wear rounds, that of the refined feed's own clock.  The
    refinement's own depth then agrees with the verifier's replay (which times the executed feed) at least 30 %
    better in RMS, and no less of the face is within tolerance."""
    import tomllib

    from hubopt.batch.example import SMALL_CONFIG, write_plate
    from hubopt.pipeline.config import Config
    from hubopt.pipeline.plan import verify_trajectory
    model = write_plate(tmp_path / "plate.stl")
    cfg = Config.from_dict(tomllib.loads(SMALL_CONFIG)["config"])
    cfg = dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, refine="face", tighten_rounds=0),
                              process=dataclasses.replace(cfg.process, wear_per_s=3e-3, paper_change="sub-region"))
    agree, within = [], []
    for rounds in (0, 2):
        c = dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, wear_rounds=rounds))
        planned = plan_hub(model, c, axis=(0.0, 0.0, 1.0))
        v = verify_trajectory(planned.plan.trajectory, planned.face, c, 5)
        err = v.depth_um - planned.refinement.depth_at(v.points.points_mm[:, :2])
        agree.append(float(np.sqrt(np.mean(err ** 2))))
        within.append(v.stats.within_tol)
        assert v.over_points == 0
    assert agree[1] < 0.7 * agree[0], agree
    assert within[1] >= within[0], within


def test_a_prediction_kept_where_its_passes_are_ground_drops_the_rest(planned):
    """``DepthPrediction.kept``: all stations kept is the prediction itself, none is no depth, and keeping the
    passes' stations on one side of a line keeps the depth far on that side and none far on the other."""
    pred = planned.prediction
    rng = np.random.default_rng(3)
    x0, y0, x1, y1 = planned.face.region.bounds
    xy = rng.uniform([x0, y0], [x1, y1], (4000, 2))
    full = pred.depth(xy)
    assert full.max() > FAST.process.target_depth_um / 2
    assert np.allclose(pred.kept(lambda q: np.ones(len(q), bool)).depth(xy), full)
    assert not np.any(pred.kept(lambda q: np.zeros(len(q), bool)).depth(xy))
    left = pred.kept(lambda q: q[:, 0] < 0.0).depth(xy)
    # beyond the disc's diameter and a station's spacing from the line, the stations of the other side do not reach
    far = 2 * FAST.process.disc_radius_mm + FAST.plan.station_mm
    assert np.allclose(left[xy[:, 0] < -far], full[xy[:, 0] < -far])
    assert not np.any(left[xy[:, 0] > far]) and np.any(full[xy[:, 0] > far] > 0)


def test_a_tighten_solve_that_gives_up_the_face_is_not_kept(tmp_path, monkeypatch):
    """A verify-and-tighten round whose solve holds the lowered limits by grinding everything at the fastest feed
    (the face given up) is not kept: the round's mend of the current feed, which also holds them, puts more of
    the model's face within tolerance, and the plan goes on with it.  The mend only speeds the feed up."""
    import tomllib

    from hubopt.batch.example import SMALL_CONFIG, write_plate
    from hubopt.motion.trajectory import time_parameterise
    from hubopt.pipeline import plan as stages
    from hubopt.pipeline.config import Config
    model = write_plate(tmp_path / "plate.stl")
    cfg = Config.from_dict(tomllib.loads(SMALL_CONFIG)["config"])
    # a guard of 15 um: the round finds points to hold on a plate too
    cfg = dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, refine="face", tighten_rounds=1,
                                                            mend_rounds=0, verify_guard_um=15.0))
    real, solves = stages.refine_feed, []

    def refine_feed(traj, timing, model, params, **kw):
        got = real(traj, timing, model, params, **kw)
        solves.append(got)
        if len(solves) == 1:                        # the refinement itself
            return got
        fast = dataclasses.replace(got[0], speed_mm_s=np.where(got[0].contact, params.v_max_mm_s,
                                                                got[0].speed_mm_s))
        return fast, got[1].with_feed(1.0 / time_parameterise(fast, params).speed_mm_s[model.waypoints], params)
    monkeypatch.setattr(stages, "refine_feed", refine_feed)
    planned = plan_hub(model, cfg, axis=(0.0, 0.0, 1.0))
    assert len(solves) == 2
    (row,) = planned.tightening
    assert row["points_over_guard"] > 0
    assert row["kept"] == "mend"
    assert row["mended_model_within_tol"] > row["solved_model_within_tol"] + 0.1, row
    assert planned.refinement.after.within_tol == row["mended_model_within_tol"]
    first = solves[0][0]
    v0 = time_parameterise(first, cfg.process).speed_mm_s[first.contact]
    v1 = planned.timing.speed_mm_s[planned.plan.trajectory.contact]
    assert len(v0) == len(v1) and np.all(v1 >= v0 - 1e-9) and np.any(v1 > v0 + 1e-6)
