"""Passes on the surface, zig-zag path types and the raster; loading models and selecting the face."""
from __future__ import annotations

import numpy as np
import pytest
import shapely
import trimesh

from hubopt.errors import InputError
from hubopt.geometry.face import FaceRule, select_face
from hubopt.geometry.hubgen import MODELS, HubSpec, build_hub, front_region_exact, shipped_model_path
from hubopt.geometry.passes import (
    PATH_TYPES,
    SurfaceLifter,
    cell_passes,
    count_lifts,
    evenly_spaced_levels,
    path_ends,
    raster,
    zigzag,
)
from hubopt.geometry.segmentation import Arcs, Lines, segment
from hubopt.geometry.surface import load_surface, sample_cloud, save_cloud


@pytest.fixture(scope="module")
def arc_seg(half_face):
    return segment(half_face.region, Arcs(), 1.0)


@pytest.fixture(scope="module")
def lifter(half_face):
    return SurfaceLifter(half_face.mesh)


def test_face_projection_matches_the_design(half_face):
    exact = front_region_exact(*MODELS["half_hub5"])
    # The mesh is faceted (256 sections), so the projection differs from the exact circles by a thin rim.
    assert half_face.region.symmetric_difference(exact).area < 0.01 * exact.area


def test_passes_lie_on_the_surface_and_in_their_cell(half_face, arc_seg, lifter):
    for cell in arc_seg.cells:
        passes = cell_passes(arc_seg, cell, evenly_spaced_levels(arc_seg, cell, 10.0), lifter, 1.0)
        poly = cell.polygon(arc_seg.r_mm).buffer(arc_seg.r_mm)
        for p in passes:
            _, dist, _ = trimesh.proximity.closest_point(half_face.mesh, p.points_mm[::7])
            assert dist.max() < 1e-6
            assert shapely.contains_xy(poly, p.points_mm[:, 0], p.points_mm[:, 1]).all()
            steps = np.linalg.norm(np.diff(p.points_mm, axis=0), axis=1)
            assert np.all(np.abs(steps - 1.0) < 0.05)              # spaced ds (on a faceted mesh)
            assert np.allclose(np.linalg.norm(p.normals, axis=1), 1.0)
            assert (p.normals[:, 2] > 0.8).all()


@pytest.mark.parametrize("k_passes", [1, 2, 3, 4])
def test_zigzag_types_start_and_end_where_path_ends_says(arc_seg, lifter, k_passes):
    cell = max(arc_seg.cells, key=lambda c: len(c.segments))
    lo, hi = cell.segments[0].level, cell.segments[-1].level
    passes = cell_passes(arc_seg, cell, np.linspace(lo, hi, k_passes), lifter, 1.0)
    ends = path_ends(passes)
    starts = set()
    for t in PATH_TYPES:
        cp = zigzag(passes, t)
        assert np.allclose(cp.start, ends[t - 1, 0]) and np.allclose(cp.end, ends[t - 1, 1])
        # Consecutive passes run in opposite directions and the connectors join them.
        for a, b, con in zip(cp.passes[:-1], cp.passes[1:], cp.connectors):
            assert np.allclose(con[0], a.end) and np.allclose(con[1], b.start)
        starts.add(tuple(np.round(cp.start, 6)))
    assert len(starts) == (2 if k_passes == 1 else 4)
    with pytest.raises(InputError, match="path type"):
        zigzag(passes, 5)


def test_raster_lifts_far_more_than_segmented(half_face, lifter):
    lines = Lines(np.pi / 2)
    seg = segment(half_face.region, lines, 1.0)
    paths = [zigzag(cell_passes(seg, c, evenly_spaced_levels(seg, c, 10.0), lifter, 1.0), 1) for c in seg.cells]
    ras = raster(lines, half_face.region, 10.0, lifter, 1.0)
    assert ras.lifts > 2 * count_lifts(paths, half_face.region, 10.0)
    assert len(ras.lifted) == len(ras.pieces) - 1


def test_metres_refused_with_advice(tmp_path):
    m = trimesh.creation.cylinder(radius=0.21, height=0.05)
    path = tmp_path / "wheel_m.stl"
    m.export(path)
    with pytest.raises(InputError, match="metres.*scale=1000"):
        load_surface(path)
    s = load_surface(path, scale=1000.0, axis=(0.0, 0.0, 1.0))       # a plain cylinder has no styled side
    assert s.extent_mm == pytest.approx(420.0, rel=1e-6)


def test_missing_unknown_and_broken_files(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_surface(tmp_path / "nope.stl")
    (tmp_path / "wheel.step").write_text("ISO-10303-21;")
    with pytest.raises(InputError, match="unknown model format"):
        load_surface(tmp_path / "wheel.step")
    (tmp_path / "broken.stl").write_bytes(b"\x00\x01garbage")
    with pytest.raises(InputError):
        load_surface(tmp_path / "broken.stl")


def test_open_mesh_is_handled(tmp_path):
    mesh = trimesh.load(shipped_model_path("half_hub5"))
    down = np.flatnonzero(mesh.face_normals[:, 2] < -0.5)
    mesh.update_faces(np.setdiff1d(np.arange(len(mesh.faces)), down))     # drop the underside: open
    path = tmp_path / "open.stl"
    mesh.export(path)
    s = load_surface(path)
    assert not s.watertight
    face = select_face(s)
    assert face.region.area > 0.9 * front_region_exact(*MODELS["half_hub5"]).area


@pytest.mark.parametrize("to", ["x", "-x", "y", "-y", "-z", "tilted"])
def test_wheel_frame_found_in_any_orientation(tmp_path, to):
    """A hub written with its axis along each direction (and once tilted and moved off the origin) is brought
    back to the wheel frame: the same heights along the axis and radii (to 0.25 mm, an axis within about 0.03 deg
    when tilted; exact along a coordinate axis), and the same face."""
    mesh = trimesh.load(shipped_model_path("half_hub5"))
    turn = {"x": ([0, 1, 0], np.pi / 2), "-x": ([0, 1, 0], -np.pi / 2), "y": ([1, 0, 0], -np.pi / 2),
            "-y": ([1, 0, 0], np.pi / 2), "-z": ([1, 0, 0], np.pi), "tilted": ([1, 2, 0.5], 0.7)}[to]
    M = trimesh.transformations.rotation_matrix(turn[1], turn[0])
    if to == "tilted":
        M[:3, 3] = [35.0, -12.0, 60.0]
    moved = mesh.copy()
    moved.apply_transform(M)
    path = tmp_path / "wheel.ply"
    moved.export(path)
    s = load_surface(path)
    back = trimesh.transformations.transform_points(moved.vertices, s.model_to_wheel)
    r0, r1 = np.hypot(*mesh.vertices[:, :2].T), np.hypot(*back[:, :2].T)
    tol = 0.25 if to == "tilted" else 1e-6
    assert np.abs(r1 - r0).max() < tol
    dz = back[:, 2] - mesh.vertices[:, 2]
    assert np.ptp(dz) < tol                               # the axial coordinate up to a shift
    true_area = front_region_exact(*MODELS["half_hub5"]).area
    assert select_face(s).region.area == pytest.approx(true_area, rel=0.01)
    assert s.frame_why.startswith("axis")


def test_wheel_frame_refuses_what_is_not_a_wheel(tmp_path):
    box = trimesh.creation.box((400.0, 400.0, 60.0))
    path = tmp_path / "box.stl"
    box.export(path)
    with pytest.raises(InputError, match="round.*--axis"):
        load_surface(path)
    # A round part with its disc mid-width on a closed mesh: the side is not clear, both flags named.
    tube = trimesh.creation.annulus(r_min=150.0, r_max=200.0, height=120.0)
    disc = trimesh.creation.cylinder(radius=160.0, height=10.0)
    trimesh.util.concatenate([tube, disc]).export(tmp_path / "mid.stl")
    with pytest.raises(InputError, match="--axis z or --axis -z"):
        load_surface(tmp_path / "mid.stl")
    # an explicit axis wins
    assert load_surface(tmp_path / "mid.stl", axis=(0.0, 0.0, -1.0)).model_to_wheel[2, 2] == pytest.approx(-1.0)


def test_point_cloud_round_trip(tmp_path):
    """A cloud sampled from a small flat-faced model is written (PCD), read back and meshed."""
    spec = HubSpec(outer_radius_mm=120, flange_width_mm=10, hub_radius_mm=50, bore_radius_mm=15,
                   lug_circle_mm=30, lug_radius_mm=4, window_inner_mm=60, window_outer_mm=95,
                   dish_depth_mm=0.0, spoke_width_mm=25, sections=96)
    from hubopt.geometry.surface import surface_from_mesh
    s = surface_from_mesh(build_hub(spec), "small")
    pts, nrm = sample_cloud(s, 3.0, seed=1)
    pts2, _ = sample_cloud(s, 3.0, seed=1)
    assert np.array_equal(pts, pts2)
    # Outward: a step along the normal leaves the solid, a step against it enters it.
    sub = slice(0, None, max(len(pts) // 300, 1))
    assert not s.mesh.contains(pts[sub] + 0.05 * nrm[sub]).any()
    assert s.mesh.contains(pts[sub] - 0.05 * nrm[sub]).mean() > 0.99
    front = nrm[:, 2] > 0.9
    path = tmp_path / "cloud.pcd"
    save_cloud(path, pts[front], nrm[front])
    cloud = load_surface(path)
    assert len(cloud.mesh.faces) > 100
    assert cloud.extent_mm == pytest.approx(240.0, rel=0.05)


def test_face_rule_from_toml(tmp_path):
    p = tmp_path / "face.toml"
    p.write_text("[face]\ncone_deg = 30\nr_max_mm = 180\n")
    rule = FaceRule.from_toml(p)
    assert rule.cone_deg == 30 and rule.r_max_mm == 180
