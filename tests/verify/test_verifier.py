"""The verifier: against converged references on a flat plate (h, contact area, patch width and length, peak
depth of a pass) and on convex and concave cylinders across the feed; its figures change little when its
resolution is halved; it catches a spot that a coarse cloud misses; ``hubopt verify`` re-verifies a folder."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.optimize import brentq

from hubopt.cli import main
from hubopt.errors import InputError
from hubopt.geometry.cloud import FaceCloud
from hubopt.model.contact import DiscGrid, MeshSurface
from hubopt.motion.trajectory import Trajectory, time_parameterise
from hubopt.params import ProcessParams
from hubopt.verify.simulate import simulate
from hubopt.verify.verifier import (
    EDGE_BANDS_MM,
    Resolution,
    VerifyPoints,
    _ForceBalance,
    _poses_at,
    executed_speed,
    joint_distance,
    line_points,
    verify,
    verify_points,
)

from ..helpers import cylinder_mesh, heightfield, straight_pass

P = ProcessParams()
PLATE = heightfield(lambda x, y: 0.0 * x, np.linspace(-150, 150, 61), np.linspace(-100, 100, 41))


def _across(x: float, half_mm: float = 45.0, n: int = 181, z=lambda y: 0.0 * y) -> VerifyPoints:
    """Points on a line across the feed (along y) at x [mm], on the surface z(y)."""
    y = np.linspace(-half_mm, half_mm, n)
    pts = np.column_stack([np.full(n, x), y, z(y)])
    return VerifyPoints(pts, np.ones(n), np.full(n, 100.0), 0)


def _plate_reference():
    """The plate's contact in closed form and by adaptive quadrature: the tilted disc's gap over the plane is
    g = (R - x) tan(w) at disc coordinate x (along x_d), so the patch is the disc's segment x > c0 =
    R - h / tan(w); F(h) = E / H^beta * int_c0^R ((x - c0) tan w)^beta 2 sqrt(R^2 - x^2) dx."""
    R, tw = P.disc_radius_mm, np.tan(P.tilt_rad)

    def force(h):
        c0 = R - h / tw
        return P.stiffness_mpa / P.pad_thickness_mm ** P.beta * quad(
            lambda x: ((x - c0) * tw) ** P.beta * 2 * np.sqrt(R * R - x * x), c0, R, epsabs=1e-12, limit=200)[0]
    h = brentq(lambda h: force(h) - P.force_n, 1e-3, 2 * R * tw, xtol=1e-13)
    c0 = R - h / tw
    area = R * R * np.arccos(c0 / R) - c0 * np.sqrt(R * R - c0 * c0)
    return h, area, 2 * np.sqrt(R * R - c0 * c0), (R - c0) * np.cos(P.tilt_rad)


def test_plate_contact_agrees_with_the_closed_form():
    """h within 0.1 %, the contact area within 1 %, the patch's width and length within one element's size."""
    h_ref, area_ref, width_ref, length_ref = _plate_reference()
    traj = straight_pass(-10.0, 10.0, 0.0, 10.0)
    q = traj.orientations(P)
    poses = _poses_at(traj, q, np.array([10]), np.array([0.0]), P.disc_radius_mm)
    fb = _ForceBalance(PLATE, P, Resolution().elements)
    g = fb.gaps(poses)[0]
    h = fb.solve(poses)[0]
    assert h == pytest.approx(h_ref, rel=1e-3)
    inside = g < h
    el_area = np.pi * P.disc_radius_mm ** 2 / len(g)
    assert inside.sum() * el_area == pytest.approx(area_ref, rel=0.01)
    # The elements in contact span the patch less one element: an arc of the rim's ring across the feed, a
    # ring's width along it.
    rings = int(round(np.sqrt(len(g) / 4.0)))
    arc = 2 * np.pi * P.disc_radius_mm / (len(g) // rings)
    ring = P.disc_radius_mm * (1 - np.sqrt(1 - 1 / rings))
    xy = fb.local[inside]
    assert abs(np.ptp(xy[:, 1]) + arc - width_ref) < arc
    assert abs((np.ptp(xy[:, 0]) + ring) * np.cos(P.tilt_rad) - length_ref) < 2 * ring


@pytest.mark.parametrize("edge_mm", np.linspace(-7.0, 9.0, 5).tolist())
def test_an_edge_across_the_patch_agrees_with_the_closed_form(edge_mm):
    """A plate that ends at y = edge_mm along the feed, its edge across the disc's patch: h within 0.3 % of the
    closed form (the plate's integral over the chord the part covers); without cutting the elements at the
    edge the point rule is off by up to 1.1 % there."""
    R, tw = P.disc_radius_mm, np.tan(P.tilt_rad)
    mesh = heightfield(lambda x, y: 0.0 * x, np.linspace(-150, 150, 61), np.linspace(-100, edge_mm, 41))
    traj = straight_pass(-10.0, 10.0, 0.0, 10.0)
    poses = _poses_at(traj, traj.orientations(P), np.array([10]), np.array([0.0]), R)

    def covered(x):         # the chord of the disc at x_d = x that lies over the part (y_d = +-y: the same)
        s = np.sqrt(max(R * R - x * x, 0.0))
        return s + np.clip(edge_mm, -s, s)

    def force(h):
        c0 = R - h / tw
        return P.stiffness_mpa / P.pad_thickness_mm ** P.beta * quad(
            lambda x: ((x - c0) * tw) ** P.beta * covered(x), c0, R, epsabs=1e-12, limit=200)[0]
    h_ref = brentq(lambda h: force(h) - P.force_n, 1e-3, 2 * R * tw, xtol=1e-13)
    h = _ForceBalance(mesh, P, Resolution().elements).solve(poses)[0]
    assert h == pytest.approx(h_ref, rel=3e-3)


def test_plate_pass_peak_depth_agrees_with_quadrature():
    """The depth across one straight pass at 10 mm/s: its peak against the adaptive quadrature of the Preston
    rate along the feed, K p (omega rho) / v, within 0.5 %; its width against the chord of the patch."""
    h_ref, _, width_ref, _ = _plate_reference()
    traj = straight_pass(-80.0, 80.0, 0.0, 10.0)
    pts = _across(0.0, n=361)
    v = verify(traj, P, PLATE, pts)
    fr = _poses_at(traj, traj.orientations(P), np.array([80]), np.array([0.0]), P.disc_radius_mm)
    c, ax = fr.centre[0], fr.axes[0]

    def depth(y):
        def rate(x):        # the tool at the origin + x along the feed, the point at (0, y, 0)
            rel = np.array([-x, y, 0.0]) - c
            a, b, gap = rel @ ax[:, 0], rel @ ax[:, 1], -(rel @ ax[:, 2])
            rho = np.hypot(a, b)
            if rho > P.disc_radius_mm or gap >= h_ref:
                return 0.0
            pressure = P.stiffness_mpa * ((h_ref - gap) / P.pad_thickness_mm) ** P.beta
            return P.preston_k * pressure * P.spindle_rad_s * rho
        return quad(rate, -20.0, 20.0, limit=400, points=[0.0])[0] / 10.0
    k = int(np.argmax(v.depth_um))
    assert v.depth_um[k] == pytest.approx(depth(pts.points_mm[k, 1]), rel=5e-3)
    ground = pts.points_mm[v.depth_um > 0.01, 1]
    assert abs(np.ptp(ground) - width_ref) < 1.0


def test_a_pass_with_the_disc_beside_it_grinds_the_turned_footprint_s_profile():
    """A straight pass whose waypoints tilt the disc across the travel (feed_dir along +y, the disc's body on -y):
    the verifier, replaying the program on the plate, and the simulator on the face cloud both give the depth
    across the pass of the planner's model, the plane footprint at azimuth pi/2 integrated along the feed, to
    1.5 % of its peak away from its ends and 2 % in total; it is narrow (under a quarter of the paper's pose's
    width) and lies on the body's side; the feed refinement's pose samples carry the azimuth."""
    from hubopt.model.contact import Plane, plane_frames, solve_contact
    from hubopt.model.removal import footprint
    from hubopt.motion.trajectory import contact_poses

    traj = straight_pass(-80.0, 80.0, 0.0, 10.0)
    traj = dataclasses.replace(traj, feed_dir=np.tile([0.0, 1.0, 0.0], (len(traj), 1)))
    assert np.allclose(contact_poses(traj, 1.0).azimuth_rad, np.pi / 2)
    pts = _across(0.0, half_mm=20.0, n=321)
    v = verify(traj, P, PLATE, pts)
    plane = Plane(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    fp = footprint(solve_contact(plane_frames(P, np.pi / 2), plane, P), P, 0.1)
    y = pts.points_mm[:, 1]
    model = np.interp(y, fp.v_mm, fp.pass_profile(10.0))
    peak = model.max()
    # away from the profile's ends, where the depth jumps (the rim leaves the pressed patch) within a grid cell
    profile = fp.pass_profile(10.0)
    inner = (np.interp(y - 0.3, fp.v_mm, profile) > 0) & (np.interp(y + 0.3, fp.v_mm, profile) > 0)
    cloud = FaceCloud(pts.points_mm, np.tile([0.0, 0.0, 1.0], (len(pts.points_mm), 1)), 0.125)
    sim = simulate(traj, time_parameterise(traj, P), cloud, P)
    for depth in (v.depth_um, sim.depth_um):
        assert np.max(np.abs(depth - model)[inner]) < 0.015 * peak
        assert depth.sum() == pytest.approx(model.sum(), rel=0.02)
    ground = pts.points_mm[v.depth_um > 0.01 * peak, 1]
    wide = footprint(solve_contact(plane_frames(P), plane, P), P, 0.25).extent()[1]
    assert np.ptp(ground) < 0.25 * wide and ground.max() < 0.5


@pytest.mark.parametrize("convex", [True, False])
def test_cylinders_across_the_feed_agree_with_the_converged_planner_model(convex):
    """On a cylinder of radius 150 mm curving along the feed, convex and concave, the verifier's depth across
    a pass agrees with the planner's contact model at a converged resolution (21,600 elements, h solved at
    every 0.2 mm pose, the exact swept rate) within 0.5 um RMS and its peak within 1 %."""
    mesh = cylinder_mesh(150.0, convex, axis="y")
    sign = -1.0 if convex else 1.0
    surface_z = lambda x: sign * (150.0 - np.sqrt(150.0 ** 2 - x ** 2))       # noqa: E731
    x = np.arange(-30.0, 30.0 + 1e-9, 1.0)
    pts_tr = np.column_stack([x, np.zeros_like(x), surface_z(x)])
    nrm = np.column_stack([-sign * x / 150.0, np.zeros_like(x), np.sqrt(1 - (x / 150.0) ** 2)])
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    fwd = np.column_stack([nrm[:, 2], np.zeros_like(x), -nrm[:, 0]])
    from hubopt.motion.trajectory import Trajectory
    traj = Trajectory(pts_tr, nrm, fwd, np.full(len(x), 10.0), np.ones(len(x), bool), np.zeros(len(x), int))
    # Points over the face where the patch passes (on the concave face it rests on the disc's raised side).
    gx, gy = np.meshgrid(np.arange(-100.0, 40.0, 2.0), np.arange(-45.0, 45.5, 1.0), indexing="ij")
    grid = np.column_stack([gx.ravel(), gy.ravel(), surface_z(gx.ravel())])
    pts = VerifyPoints(grid, np.ones(len(grid)), np.full(len(grid), 100.0), 0)
    v = verify(traj, P, mesh, pts)
    cloud = FaceCloud(pts.points_mm, np.tile([0.0, 0.0, 1.0], (len(pts), 1)), 0.5)
    ref = simulate(traj, time_parameterise(traj, P), cloud, P, MeshSurface(mesh), step_mm=0.2, grid=DiscGrid(60, 360),
                   h_every=1)
    assert v.depth_um.max() > 10.0
    assert np.sqrt(np.mean((v.depth_um - ref.depth_um) ** 2)) < 0.5
    assert v.depth_um.max() == pytest.approx(ref.depth_um.max(), rel=0.01)


@pytest.mark.parametrize("case", ["plate", "convex", "edge"])
def test_halving_the_resolution_changes_the_depth_little(case):
    """Half the element size, the station and integration steps and the h tolerance: the depth across a pass
    with a slowed stretch changes by less than 0.5 um RMS, also where the part's edge runs along the pass
    under the patch ("edge": the plate ends at y = 4.3 mm)."""
    meshes = {"plate": PLATE, "convex": cylinder_mesh(150.0, True, axis="x"),
              "edge": heightfield(lambda x, y: 0.0 * x, np.linspace(-150, 150, 61), np.linspace(-100, 4.3, 41))}
    mesh = meshes[case]
    speed = np.where(np.abs(np.arange(-60.0, 60.0 + 1e-9) - 5.0) < 4.0, 6.0, 12.0)
    traj = straight_pass(-60.0, 60.0, 0.0, speed)
    z = (lambda y: np.sqrt(150.0 ** 2 - y ** 2) - 150.0) if case == "convex" else (lambda y: 0.0 * y)
    pts = _across(0.0, z=z)
    if case == "edge":
        keep = pts.points_mm[:, 1] < 4.3
        pts = VerifyPoints(pts.points_mm[keep], pts.area_mm2[keep], pts.edge_mm[keep], 0)
    coarse, fine = verify(traj, P, mesh, pts), verify(traj, P, mesh, pts, Resolution().finer())
    assert coarse.depth_um.max() > 10.0
    assert np.sqrt(np.mean((coarse.depth_um - fine.depth_um) ** 2)) < 0.5


def test_executed_speed_is_the_acceleration_limited_profile():
    """The closed-form envelope equals the forward-backward time parameterisation of the planner, and keeps
    |d(v^2)/ds| <= 2 A_max along contact moves."""
    rng = np.random.default_rng(3)
    traj = straight_pass(0.0, 200.0, 0.0, rng.uniform(2.0, 60.0, 201))
    v = executed_speed(traj, P)
    assert np.allclose(v, time_parameterise(traj, P).speed_mm_s, rtol=1e-12)
    assert np.all(np.abs(np.diff(v ** 2)) <= 2 * P.a_max_mm_s2 * 1.0 + 1e-9)
    assert np.all(v <= P.v_max_mm_s + 1e-12)


def test_a_slowed_spot_is_caught_where_a_coarse_cloud_misses_it():
    """A pass planned under the limit, its feed halved over 1 mm: the verifier's own points find depth above
    wanted + over-grind near the spot; the planner's simulation on a 16 mm grid, whose lines miss the spot's
    band, finds none."""
    p = dataclasses.replace(P, target_depth_um=25.0, max_over_um=15.0)          # limit 40 um; the pass gives 39
    x = np.arange(-80.0, 80.0 + 1e-9, 1.0)
    speed = np.where((x > 10.0) & (x <= 11.0), 5.0, 10.0)
    traj = straight_pass(-80.0, 80.0, 0.0, speed)
    even = straight_pass(-80.0, 80.0, 0.0, 10.0)
    region = shapely.box(-60.0, -50.0, 60.0, 50.0)
    pts = verify_points(region, PLATE, Resolution(), seed=5)
    assert verify(even, p, PLATE, pts).over_points == 0
    v = verify(traj, p, PLATE, pts)
    assert v.over_points > 0 and v.stats.max_over_um > 1.0
    over = pts.points_mm[v.depth_um > 40.0]
    assert np.all((over[:, 0] > 0.0) & (over[:, 0] < 16.0))
    gx, gy = np.meshgrid(np.arange(-48.0, 49.0, 16.0), np.arange(-48.0, 49.0, 2.0), indexing="ij")
    grid = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    cloud = FaceCloud(grid, np.tile([0.0, 0.0, 1.0], (len(grid), 1)), 16.0)
    planner = simulate(traj, time_parameterise(traj, p), cloud, p, MeshSurface(PLATE))
    assert planner.stats.max_over_um == 0.0


def test_the_figures_by_distance_to_the_edge_add_up_to_the_face_s_and_find_what_no_pass_touches():
    """One pass along the middle of a 120 x 100 mm plate: the face's long edges lie 50 mm from it, beyond the
    footprint's reach (half its width), so part of the band along the edge is untouched, and no band has more
    untouched than out of tolerance.  Over the whole face and over a strip 10 mm each side of the pass (as the
    reachable face), the bands' area shares sum to 1 and their within-tolerance shares and mean depths, weighted
    by them, give the figures over that face; in the strip every band is touched."""
    region = shapely.box(-60.0, -50.0, 60.0, 50.0)
    pts = verify_points(region, PLATE, Resolution(), seed=3)
    traj = straight_pass(-80.0, 80.0, 0.0, 10.0)
    strip = np.abs(pts.points_mm[:, 1]) < 10.0
    for reachable in (None, strip):
        v = verify(traj, P, PLATE, pts, reachable=reachable)
        bands = v.edge_bands()
        keep = np.ones(len(pts), bool) if reachable is None else reachable
        a = pts.area_mm2[keep]
        share = np.array([b["area_share"] for b in bands])
        assert share.sum() == pytest.approx(1.0, abs=1e-12)
        assert share @ [b["within_tol"] for b in bands] == pytest.approx(v.reach_stats.within_tol, abs=1e-12)
        assert share @ [b["mean_um"] for b in bands] == pytest.approx(np.average(v.depth_um[keep], weights=a))
        lows = [b["lo_mm"] for b in bands]
        assert lows == sorted(lows) and all(b["hi_mm"] is None or b["hi_mm"] > b["lo_mm"] for b in bands)
        assert all(b["untouched"] <= 1.0 - b["within_tol"] + 1e-12 for b in bands)
        if reachable is None:
            assert bands[0]["lo_mm"] == 0.0 and bands[0]["untouched"] > 0.3
            assert v.to_dict()["edge_bands"] == bands
        else:
            assert all(b["untouched"] == 0.0 for b in bands)


def _two_cells(gap_mm: float, feed_mm_s: float = 10.0) -> Trajectory:
    """Two passes along +x, y = -gap/2 (sub-region 0) and y = +gap/2 (sub-region 1), with a travel waypoint
    between them that belongs to no sub-region."""
    a, b = straight_pass(-80.0, 80.0, -gap_mm / 2, feed_mm_s), straight_pass(-80.0, 80.0, gap_mm / 2, feed_mm_s)
    up = np.array([[0.0, 0.0, 1.0]])
    return Trajectory(np.vstack([a.points_mm, [[0.0, 0.0, 30.0]], b.points_mm]),
                      np.vstack([a.normals, up, b.normals]), np.vstack([a.feed_dir, [[1.0, 0.0, 0.0]], b.feed_dir]),
                      np.concatenate([a.speed_mm_s, [20.0], b.speed_mm_s]),
                      np.concatenate([a.contact, [False], b.contact]),
                      np.concatenate([a.cell, [-1], b.cell + 1]))


def test_the_joint_between_two_parallel_passes_lies_midway_and_further_than_the_bands_is_inf():
    """Between two sub-regions' parallel passes 20 mm apart the joint is the midline y = 0: a point between
    them (away from the passes' ends) lies |y| from it, to within the waypoints' 1 mm spacing; beyond the last
    band's start (8 mm) the distance is inf, and so it is everywhere when one sub-region grinds alone."""
    traj = _two_cells(20.0)
    y = np.linspace(-9.9, 9.9, 199)
    xy = np.column_stack([np.full_like(y, 3.3), y])
    d = joint_distance(traj, xy)
    near = np.abs(y) < EDGE_BANDS_MM[-2] - 0.1
    assert np.allclose(d[near], np.abs(y[near]), atol=0.02)
    assert np.all(np.isinf(d[np.abs(y) > EDGE_BANDS_MM[-2] + 0.1]))
    assert np.all(np.isinf(joint_distance(straight_pass(-80.0, 80.0, 0.0, 10.0), xy)))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2 ** 31 - 1), st.integers(2, 5))
def test_two_points_of_different_sub_regions_lie_at_least_their_two_joint_distances_apart(seed, n_cells):
    """The distance is the brute-force (b - a) / 2 where that is within the bands' reach (inf beyond); and any two
    points whose nearest contact waypoints belong to different sub-regions have a joint between them, so they
    lie at least the sum of their distances to a joint apart (each capped at the reach)."""
    rng = np.random.default_rng(seed)
    wp = rng.uniform(-40.0, 40.0, (60, 2))
    cell = rng.integers(0, n_cells, 60)
    traj = Trajectory(np.column_stack([wp, np.zeros(60)]), np.tile([0.0, 0.0, 1.0], (60, 1)),
                      np.tile([1.0, 0.0, 0.0], (60, 1)), np.full(60, 10.0), np.ones(60, bool), cell)
    xy = rng.uniform(-50.0, 50.0, (300, 2))
    exact = joint_distance(traj, xy)
    dist = np.linalg.norm(xy[:, None, :] - wp[None, :, :], axis=2)          # (points, waypoints), brute force
    label = cell[np.argmin(dist, axis=1)]
    a = dist.min(axis=1)
    b = np.where(cell[None, :] != label[:, None], dist, np.inf).min(axis=1)
    bound = 0.5 * (b - a)
    assert np.array_equal(np.isinf(exact), bound > EDGE_BANDS_MM[-2])
    assert np.allclose(exact[np.isfinite(exact)], bound[np.isfinite(exact)], rtol=0, atol=1e-9)
    d = np.minimum(exact, EDGE_BANDS_MM[-2])
    assert np.all(d >= 0.0)
    i, j = np.triu_indices(len(xy), 1)
    other = label[i] != label[j]
    gap = np.linalg.norm(xy[i] - xy[j], axis=1)
    assert other.any() and np.all(gap[other] >= d[i][other] + d[j][other] - 1e-9)


def test_the_joint_bands_split_the_reachable_face_as_the_edge_bands_do():
    """Two sub-regions' passes 24 mm apart on the plate: the joint bands' area shares sum to 1, their
    within-tolerance shares and mean depths weighted by them give the figures over the face, every band is
    there, and verify.json holds them; the points far from the joint (the last band) lie beyond 8 mm."""
    region = shapely.box(-60.0, -30.0, 60.0, 30.0)
    pts = verify_points(region, PLATE, Resolution(), seed=5)
    v = verify(_two_cells(24.0), P, PLATE, pts)
    bands = v.joint_bands()
    share = np.array([b["area_share"] for b in bands])
    assert [b["lo_mm"] for b in bands] == list(EDGE_BANDS_MM[:-1])
    assert share.sum() == pytest.approx(1.0, abs=1e-12)
    assert share @ [b["within_tol"] for b in bands] == pytest.approx(v.reach_stats.within_tol, abs=1e-12)
    assert share @ [b["mean_um"] for b in bands] == pytest.approx(np.average(v.depth_um, weights=pts.area_mm2))
    assert v.to_dict()["joint_bands"] == bands
    inner = pts.points_mm[:, 0] > 0.0                     # any subset: here the half at x > 0
    half = v.bands(v.joint_mm, inner)
    share = np.array([b["area_share"] for b in half])
    assert share.sum() == pytest.approx(1.0, abs=1e-12)
    assert share @ [b["within_tol"] for b in half] == pytest.approx(
        np.average((v.depth_um[inner] >= P.target_depth_um - 10.0)
                   & (v.depth_um[inner] <= P.target_depth_um + P.max_over_um), weights=pts.area_mm2[inner]))
    off = v.to_dict()
    assert off["joint_bands_off_edge"] == v.joint_bands(off["off_edge_mm"]) != bands    # the edge bands left out
    assert v.bands(v.joint_mm, np.zeros(len(pts), bool)) == []
    far = ~(v.joint_mm < EDGE_BANDS_MM[-2])
    assert far.any() and np.all(np.abs(pts.points_mm[far, 1]) >= EDGE_BANDS_MM[-2] - 0.5)


def test_the_progress_moves_while_the_stations_are_solved_and_leaves_the_depth_as_it_is():
    """The stations' force balances (the verifier's first 40 %) report their progress as they go, chunk by
    chunk: the reported share never falls, takes several values below 0.4 and ends at 1; the depth is the same,
    bit for bit, as without a progress callback."""
    region = shapely.box(-60.0, -50.0, 60.0, 50.0)
    pts = verify_points(region, PLATE, Resolution(), seed=4)
    traj = straight_pass(-80.0, 80.0, 0.0, 10.0)
    res = Resolution(step_mm=0.05)                              # 3,201 stations: 13 chunks of 256
    seen = []
    v = verify(traj, P, PLATE, pts, res, progress=seen.append)
    assert np.all(np.diff(seen) >= 0) and seen[-1] == 1.0
    assert len({f for f in seen if 0.0 < f < 0.4}) >= 10
    assert np.array_equal(v.depth_um, verify(traj, P, PLATE, pts, res).depth_um)


def test_the_depth_peaks_on_the_lines_along_the_face_s_edges_and_creases():
    """A pass along the top of a roof (two planes at 8 deg each side of a ridge along x): the pad presses
    hardest on the ridge, so the deepest point is on it.  The line points lie on the region's edges (0.01 mm
    inside) and on the ridge (the convex crease), and on no other line of the mesh (its flat diagonals do not
    bend); their deepest point is at least as deep as any of the random points'; they stand for no area, so the
    random points' figures are the same with them."""
    slope = np.tan(np.radians(8.0))
    roof = heightfield(lambda x, y: -slope * np.abs(y), np.linspace(-150, 150, 61), np.linspace(-100, 100, 41))
    region = shapely.box(-60.0, -30.0, 60.0, 30.0)
    lines = line_points(region, roof, 0.25)
    edge, ridge = lines.edge_mm < 0.02, lines.edge_mm >= 0.02
    assert np.all(lines.area_mm2 == 0.0) and lines.seed == -1
    assert abs(edge.sum() * 0.25 - region.length) < 0.01 * region.length
    assert np.allclose(lines.points_mm[ridge, 1], 0.0) and abs(ridge.sum() * 0.25 - 120.0) <= 2.5
    assert np.allclose(lines.points_mm[:, 2], -slope * np.abs(lines.points_mm[:, 1]), atol=1e-9)
    pts = verify_points(region, roof, Resolution(), seed=2)
    traj = straight_pass(-80.0, 80.0, 0.0, 10.0)
    alone = verify(traj, P, roof, pts)
    both = verify(traj, P, roof, pts.plus(lines))
    assert np.array_equal(both.depth_um[:len(pts)], alone.depth_um)
    assert np.isclose(both.stats.within_tol, alone.stats.within_tol)
    assert np.isclose(both.stats.rms_um, alone.stats.rms_um)
    on_lines = both.depth_um[len(pts):]
    assert on_lines[ridge].max() >= alone.depth_um.max() > 0.0
    assert on_lines[ridge].max() > 1.05 * np.median(alone.depth_um[np.abs(pts.points_mm[:, 1]) < 10.0])
    for bad in (0.0, -0.25, float("nan"), float("inf")):
        with pytest.raises(InputError, match="spacing_mm"):
            line_points(region, roof, bad)


def test_verify_command_reverifies_a_written_plan(planned, small_hub, tmp_path, capsys):
    """``hubopt verify OUTDIR`` loads the plan and its model, writes verify.json and the depth map; a folder
    whose model is gone is refused in one line, nothing written."""
    from hubopt.io.export import save_plan
    model = tmp_path / "small_hub.ply"
    small_hub.export(model)
    folder = tmp_path / "plan"
    folder.mkdir()
    save_plan(dataclasses.replace(planned.plan, model=str(model)), folder / "plan.json")
    code = main(["--quiet", "verify", str(folder)])
    data = json.loads((folder / "verify.json").read_text())
    assert 0.0 < data["within_tol"] <= 1.0 and data["points"] > 1000 and data["max_over_um"] >= 0.0
    assert data["not_modelled"] and (folder / "depth_map.png").stat().st_size > 10_000
    # the exit status is the quality gate's over the figures it wrote: 0, or 3 with a warning as the last line
    from hubopt.pipeline.summary import quality_gate
    gate = quality_gate(data, planned.plan.config.plan.min_within)
    assert code == (0 if gate["passed"] else 3)
    out = capsys.readouterr()
    assert "verified:" in out.out
    if not gate["passed"]:
        assert out.err.strip().splitlines()[-1].startswith("hubopt: warning: the plan fails the quality gate")
    model.unlink()
    (folder / "verify.json").unlink()
    assert main(["--quiet", "verify", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "is not there" in err and len(err.strip().splitlines()) == 1
    assert not (folder / "verify.json").exists()


def test_verify_and_tighten_leaves_no_point_over_at_points_it_never_saw(planned):
    """The small hub, planned with up to 3 verify-and-tighten rounds and 2 verify-and-mend rounds (their verifier
    points drawn with seeds 1-5): the final verification, on the points of seed 0, finds no point above wanted +
    over-grind; the rounds are bounded and reported."""
    from hubopt.pipeline.verification import verify_planned
    rounds = planned.tightening
    cfg = planned.plan.config.plan
    assert 1 <= len(rounds) <= cfg.tighten_rounds + cfg.mend_rounds
    assert all(r.get("mend", False) == (r["round"] > cfg.tighten_rounds) for r in rounds)
    assert rounds[0]["points_over_guard"] > 0            # the refinement alone leaves spots over (a real check)
    v = verify_planned(planned).verification
    assert v.points.seed == planned.plan.config.plan.seed == 0
    assert v.over_points == 0 and v.stats.max_over_um == 0.0
    # the rounds also checked the lines along the face's edges and creases: none of their points is over either
    from hubopt.pipeline.plan import face_lines, verify_trajectory
    lines = verify_trajectory(planned.plan.trajectory, planned.face, planned.plan.config, 0,
                              lines=face_lines(planned.face, planned.plan.config))
    assert all(r["line_points_over_guard"] <= r["points_over_guard"] for r in rounds)
    assert len(lines.points) > len(v.points) and lines.over_points == 0


def test_a_pose_solved_before_is_taken_from_the_memo_with_the_same_result():
    """The verifier keeps the part's force balance and its solved poses for the next verification: a program
    that differs only in its feed meets every station again (no new solve) and gives the depth that a fresh
    force balance gives, bit for bit; another force is solved anew."""
    from hubopt.verify import verifier
    wavy = heightfield(lambda x, y: 1.5 * np.sin(x / 17.0) * np.cos(y / 23.0), np.linspace(-150, 150, 151),
                       np.linspace(-100, 100, 101))
    pts = _across(5.0)
    first = straight_pass(-80.0, 80.0, 0.0, 10.0)
    other = straight_pass(-80.0, 80.0, 0.0, np.linspace(6.0, 30.0, 161))
    verifier.forget_force_balance()
    verify(first, P, wavy, pts)
    fb = verifier._BALANCE[1]
    solved = len(fb._memo)
    again = verify(other, P, wavy, pts)
    assert verifier._BALANCE[1] is fb and len(fb._memo) == solved and solved > 161
    verifier.forget_force_balance()
    fresh = verify(other, P, wavy, pts)
    np.testing.assert_array_equal(again.depth_um, fresh.depth_um)
    assert again.h_range_mm == fresh.h_range_mm and fresh.depth_um.max() > 1.0
    pressed = verify(other, dataclasses.replace(P, force_n=1.5 * P.force_n), wavy, pts)
    assert len(verifier._BALANCE[1]._memo) > solved and pressed.h_range_mm[1] > fresh.h_range_mm[1]
