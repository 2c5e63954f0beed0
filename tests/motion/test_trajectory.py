"""The trajectory: its time parameterisation (the feed and acceleration limits, exact times), the feed on
tight curves held to the tool's turn rate, its waypoints on the surface, and its pass ends.  Where a pass meets
the face's edge the tilted disc lies behind its contact point, over the void, and only a sliver of the pad
touches, so h(F) jumps: h along poses must not be interpolated across the jump, and the trajectory must not
keep a waypoint where the pad would bottom out (h above its thickness)."""
from __future__ import annotations

import numpy as np
import pytest
import shapely
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from hubopt.errors import InputError
from hubopt.geometry.passes import SurfaceLifter
from hubopt.model.contact import (
    JUMP_MM,
    DiscGrid,
    MeshSurface,
    ToolFrames,
    approach_along,
    approach_many,
    least_gaps,
    tool_frames,
)
from hubopt.model.removal import plane_footprint_length_mm
from hubopt.motion.trajectory import (
    Trajectory,
    acceleration,
    contact_runs,
    drop_bottomed,
    fly_ramps,
    overrun_edges,
    share_slowness,
    time_parameterise,
    turn_limited,
)
from hubopt.params import MoveParams, ProcessParams
from hubopt.verify.verifier import Resolution, verify, verify_points

P = ProcessParams()
GRID = DiscGrid(20, 90)


@pytest.fixture(scope="module")
def plate() -> MeshSurface:
    """A plate 200 x 200 mm, 10 mm thick, top face z = 0 over x in [0, 200], y in [-100, 100]: its edge x = 0."""
    box = trimesh.creation.box(extents=(200.0, 200.0, 10.0))
    box.apply_translation([100.0, 0.0, -5.0])
    return MeshSurface(box)


def frames_along(x: np.ndarray, direction: float = 1.0):
    up, fwd = np.array([0.0, 0.0, 1.0]), np.array([direction, 0.0, 0.0])
    return [tool_frames(np.array([xi, 0.0, 0.0]), up, fwd, P) for xi in x]


def test_h_is_not_interpolated_across_the_edge_jump(plate):
    """Poses every 0.5 mm from the edge inwards: solved every second pose, h must agree with solving every
    pose; where two solved neighbours differ by more than JUMP_MM, the poses between are solved, and
    elsewhere a pose's h lies between its neighbours'."""
    x = np.arange(0.75, 60.0, 0.5)
    fr = frames_along(x)
    exact = approach_along(fr, plate, P, GRID, every=1)
    assert exact[0] > P.pad_thickness_mm > 3 * exact[-1]      # the case has the jump it is about
    h = approach_along(fr, plate, P, GRID, every=2)
    solved = np.isclose(h, exact, rtol=0, atol=1e-12)
    for i in np.flatnonzero(~solved):
        a, b = h[i - 1], h[i + 1]                            # every=2: the neighbours were solved
        assert abs(b - a) <= JUMP_MM
        assert min(a, b) - 1e-12 <= h[i] <= max(a, b) + 1e-12
    assert np.max(np.abs(h - exact)) <= JUMP_MM


def test_bottomed_waypoints_are_dropped_at_run_ends_only(plate):
    """A run landing at the edge loses exactly its leading waypoints with h > H (the first kept one has
    h <= H, the one before it h > H); a run wholly on the plate, and the run's inner end, are kept."""
    n1 = np.arange(0.0, 60.1, 1.0)                            # lands at the edge, feeds inwards
    n2 = np.arange(120.0, 180.1, 1.0)                         # wholly on the plate
    def on_plate(x):
        return np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    pts = np.vstack([[[-5.0, 0.0, 5.0]], on_plate(n1), [[65.0, 0.0, 5.0]], [[115.0, 0.0, 5.0]], on_plate(n2),
                     [[185.0, 0.0, 5.0]]])                    # in the air 5 mm above, between the runs
    k = len(pts)
    contact = np.r_[False, np.ones(len(n1), bool), False, False, np.ones(len(n2), bool), False]
    traj = Trajectory(pts, np.tile([0.0, 0.0, 1.0], (k, 1)), np.tile([1.0, 0.0, 0.0], (k, 1)), np.full(k, 10.0),
                      contact, np.zeros(k, int))
    h_run1 = approach_many(frames_along(n1), plate, P, GRID)
    first_ok = int(np.argmax(h_run1 <= P.pad_thickness_mm))
    assert first_ok >= 1                                     # the edge waypoint bottoms out
    out, dropped = drop_bottomed(traj, plate, P, GRID, batch=2)
    assert dropped == first_ok
    np.testing.assert_array_equal(out.points_mm, np.delete(pts, np.arange(1, 1 + first_ok), axis=0))
    kept = out.points_mm[out.contact]
    h_kept = approach_many(frames_along(kept[:, 0]), plate, P, GRID)
    assert np.all(h_kept <= P.pad_thickness_mm)
    # Nothing to drop: the same trajectory back.
    again, none = drop_bottomed(out, plate, P, GRID)
    assert none == 0 and len(again) == len(out)


@pytest.mark.parametrize("approach", [1.0, 3.0, 6.0])
def test_landings_and_lifts_fly_fast_only_where_the_pad_is_clear(plate, approach):
    """Runs on the plate at 0.5 mm/s: two joined by a 2 mm hop, landed on from 10 mm up and 10 mm behind and
    lifted off 10 mm up and ahead (both ramps at the feed), and a third landed on the same way and lifted off at
    12 mm/s, faster than landing.  On a plane the pad's least gap along the tilted axis is the rise over
    cos(tilt): each slow ramp is split where it first exceeds ``approach`` on the way to the air (within the
    1 mm sampling), the part below at the feed, the part above at the landing speed; a hop whose top is not
    that clear and the fast lift stay whole; the contact moves are unchanged and the program is only faster."""
    moves = MoveParams(approach_mm=approach)
    feed = 0.5
    def on_plate(x):
        return np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    r1, r2, r3 = np.arange(120.0, 140.1, 1.0), np.arange(142.0, 160.1, 1.0), np.arange(165.0, 170.1, 1.0)
    pts = np.vstack([[[110.0, 0.0, 10.0]], on_plate(r1), [[142.0, 0.0, 2.0]], [[140.0, 0.0, 2.0]], on_plate(r2),
                     [[170.0, 0.0, 10.0]], [[155.0, 0.0, 10.0]], on_plate(r3), [[170.0, 0.0, 10.0]]])
    k = len(pts)
    contact = np.r_[False, np.ones(len(r1), bool), False, False, np.ones(len(r2), bool), False, False,
                    np.ones(len(r3), bool), False]
    speed = np.where(contact, feed, 20.0)
    speed[1] = feed                                          # the landing at the run's first feed
    speed[len(r1) + 1] = feed                                # the hop: off at the feed, across, on at the feed
    speed[len(r1) + len(r2) + 3] = feed                      # the lift at the run's last feed
    speed[-1] = 12.0                                         # a lift faster than landing
    normals = np.tile([0.0, 0.0, 1.0], (k, 1))
    normals[0] = [np.sin(np.radians(3.0)), 0.0, np.cos(np.radians(3.0))]    # the tool turns 3 deg as it lands
    traj = Trajectory(pts.copy(), normals, np.tile([1.0, 0.0, 0.0], (k, 1)), speed, contact, np.zeros(k, int))
    out, split = fly_ramps(traj, plate, P, moves)
    hop_clear = 2.0 / np.cos(P.tilt_rad) > approach
    assert split == 3 + 2 * hop_clear
    new = np.ones(len(out), bool)
    i = 0
    for j, q in enumerate(out.points_mm):                    # the original waypoints, in order
        if i < k and np.allclose(q, pts[i]):
            new[j], i = False, i + 1
    np.testing.assert_array_equal(out.points_mm[~new], pts)                    # every waypoint kept, in order
    np.testing.assert_array_equal(out.contact[~new], contact)
    np.testing.assert_array_equal(out.speed_mm_s[out.contact], speed[contact])  # the feed is the plan's
    assert not out.contact[new].any()
    rise_per_mm = 1.0 / np.sqrt(2.0)                         # the ramps climb at 45 degrees
    for q in np.flatnonzero(new):
        a, b = out.points_mm[q - 1], out.points_mm[q + 1]
        assert np.linalg.norm(np.cross(b - a, out.points_mm[q] - a)) < 1e-9           # on the move it splits
        gap = out.points_mm[q, 2] / np.cos(P.tilt_rad)
        assert approach < gap <= approach + rise_per_mm / np.cos(P.tilt_rad) + 0.05
        landing = out.contact[q + 1]
        assert out.speed_mm_s[q] == (moves.landing_mm_s if landing else feed)   # the upper part fast
        assert out.speed_mm_s[q + 1] == (feed if landing else moves.landing_mm_s)
        # the orientation the robot has there on the move: the slerp between the move's ends
        quat = Rotation.from_quat(out.orientations(P)[q - 1:q + 2][:, [1, 2, 3, 0]])
        u = np.linalg.norm(out.points_mm[q] - a) / np.linalg.norm(b - a)
        assert (Slerp([0.0, 1.0], quat[[0, 2]])(u) * quat[1].inv()).magnitude() < np.radians(0.01)
    before, after = time_parameterise(traj, P), time_parameterise(out, P)
    assert after.contact_s == pytest.approx(before.contact_s, rel=1e-12)
    assert after.air_s < before.air_s
    # nothing slow to split: the same trajectory back
    fast = Trajectory(traj.points_mm, traj.normals, traj.feed_dir, np.maximum(speed, moves.landing_mm_s), contact,
                      traj.cell)
    assert fly_ramps(fast, plate, P, moves) == (fast, 0)


@pytest.fixture(scope="module")
def ledge() -> MeshSurface:
    """The plate with a ledge 12 mm high on it over x in [20, 60]: under the tilted disc's far rim (75 mm behind
    its contact point, 15.6 mm above it) when the tool lands at x = 120."""
    box = trimesh.creation.box(extents=(200.0, 200.0, 10.0))
    box.apply_translation([100.0, 0.0, -5.0])
    block = trimesh.creation.box(extents=(40.0, 200.0, 12.0))
    block.apply_translation([40.0, 0.0, 6.0])
    return MeshSurface(trimesh.util.concatenate([box, block]))


@pytest.mark.parametrize("turn_deg", [-8.0, -5.0, 5.0])
def test_ramps_are_split_where_the_pad_as_the_robot_turns_it_is_clear(ledge, turn_deg):
    """A landing at x = 120 and a lift at x = 160, each from 10 mm up, whose air ends have the tool turned
    ``turn_deg`` about y (negative: less tilted).  Along the move the robot turns the disc with it (slerp), so
    on the landing its far rim dips towards the ledge.  Posed as the robot has it, the pad is more than
    ``approach_mm`` clear everywhere on the fast part of a split move (checked every 0.25 mm, from the program's
    quaternions), and 1 mm nearer the contact it is not.  (Posed as at the contact end, the landing at -5 deg
    would fly fast down to 1.7 mm from the ledge.)"""
    moves = MoveParams()
    run = np.arange(120.0, 160.1, 1.0)
    pts = np.vstack([[[110.0, 0.0, 10.0]], np.column_stack([run, np.zeros((len(run), 2))]), [[170.0, 0.0, 10.0]]])
    k = len(pts)
    contact = np.r_[False, np.ones(len(run), bool), False]
    turned = Rotation.from_rotvec([0.0, np.radians(turn_deg), 0.0]).apply([0.0, 0.0, 1.0])
    normals = np.tile([0.0, 0.0, 1.0], (k, 1))
    normals[[0, -1]] = turned
    traj = Trajectory(pts, normals, np.tile([1.0, 0.0, 0.0], (k, 1)), np.full(k, 0.5), contact, np.zeros(k, int))
    out, split = fly_ramps(traj, ledge, P, moves)
    assert split >= 1 and out.contact[-3] and not out.contact[-2]    # the lift, at least, is split
    quat = out.orientations(P)[:, [1, 2, 3, 0]]
    flip = np.array([1.0, -1.0, -1.0])

    def gaps(q: int, u: np.ndarray) -> np.ndarray:
        """The pad's least gaps at fractions u of the move q -> q + 1, posed as the robot has it there."""
        d = Slerp([0.0, 1.0], Rotation.from_quat(quat[[q, q + 1]]))(u).as_matrix() * flip
        x = out.points_mm[q] + u[:, None] * (out.points_mm[q + 1] - out.points_mm[q])
        return least_gaps([ToolFrames(p, a, a, p - P.disc_radius_mm * a[:, 0]) for p, a in zip(x, d)], ledge, P)

    for q in np.flatnonzero(~out.contact[1:-1]) + 1:         # the waypoints added, one on each ramp
        landing = out.contact[q + 1]
        fast = (q - 1, q) if landing else (q, q + 1)           # the move flown at the landing speed
        length = np.linalg.norm(out.points_mm[fast[1]] - out.points_mm[fast[0]])
        g = gaps(fast[0], np.linspace(0.0, 1.0, int(length / 0.25) + 1))
        assert g.min() > moves.approach_mm
        slow = (q, q + 1) if landing else (q - 1, q)
        step = 1.0 / np.linalg.norm(out.points_mm[slow[1]] - out.points_mm[slow[0]])   # one sample, 1 mm
        before = gaps(slow[0], np.array([1.0 - step if landing else step]))
        assert before[0] <= moves.approach_mm


def test_every_contact_waypoint_lies_on_the_surface(planned):
    """Every contact waypoint lies on the face, except a run's overrun past the face's edge: a few waypoints at
    the run's end (or start), off the face, in the tangent plane of its last waypoint on the face, at most half
    the plane footprint's length from it."""
    t = planned.plan.trajectory
    reach = plane_footprint_length_mm(planned.plan.config.process) / 2.0 + 1e-6
    lifter = SurfaceLifter(planned.face.mesh)
    overrun = 0
    for a, b in contact_runs(t.contact):
        ks = np.arange(a, b + 1)
        z, _, hit = lifter.lift(t.points_mm[ks, :2])
        on = hit & (np.abs(z[:, 2] - t.points_mm[ks, 2]) < 1e-6)
        assert on.any()
        first, last = np.flatnonzero(on)[[0, -1]]
        assert on[first:last + 1].all()                       # off the face only at the ends
        for end, off in ((ks[first], ks[:first]), (ks[last], ks[last + 1:])):
            if len(off):
                step = t.points_mm[off] - t.points_mm[end]
                assert np.linalg.norm(step, axis=1).max() <= reach
                assert np.abs(step @ t.normals[end]).max() < 1e-9
                overrun += len(off)
    assert overrun > 0                                        # the small hub's spokes have edges to leave


@pytest.fixture(scope="module")
def edge_points(plate):
    """The verifier's points on the plate within 40 mm of its edge x = 0, |y| < 10 mm (0.5 mm apart)."""
    pts = verify_points(shapely.box(0.0, -10.0, 40.0, 10.0), plate.mesh, Resolution(spacing_mm=0.5))
    return pts


def _edge_runs(sense: float, overrun: bool, plate, clearance=None) -> tuple[Trajectory, int]:
    """Five runs on the plate 20 mm apart in y, at 10 mm/s between x = 60 and its edge x = 0, feeding -x
    (``sense`` -1: they leave the plate at its edge) or +x (1: they start there), each landed on and lifted off
    10 mm up; with their ends at the edge continued (:func:`overrun_edges`) when ``overrun``."""
    pts, con = [], []
    for y in (-40.0, -20.0, 0.0, 20.0, 40.0):
        x = np.arange(60.0, -1e-9, -1.0)[::-1 if sense > 0 else 1]
        run = np.column_stack([x, np.full_like(x, y), np.zeros_like(x)])
        pts += [run[0] + [-sense * 10.0, 0.0, 10.0], *run, run[-1] + [sense * 10.0, 0.0, 10.0]]
        con += [False, *[True] * len(run), False]
    k = len(pts)
    traj = Trajectory(np.array(pts), np.tile([0.0, 0.0, 1.0], (k, 1)), np.tile([sense, 0.0, 0.0], (k, 1)),
                      np.where(con, 10.0, 20.0), np.array(con), np.zeros(k, int))
    if not overrun:
        return traj, 0
    clear = clearance if clearance is not None else _NoStrike()
    return overrun_edges(traj, shapely.box(0.0, -100.0, 200.0, 100.0), plate, clear, P,
                         plane_footprint_length_mm(P) / 2.0)


class _NoStrike:
    def collides(self, contact, normal, feed, params):
        return np.zeros(len(contact), bool)


def _edge_profile(traj: Trajectory, mesh: trimesh.Trimesh, points, dist_mm: np.ndarray | None = None,
                  keep: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """The verified mean depth [um] in the bands 0-1, 1-2, 2-4, 4-8 mm from the edge, and inside (20-40 mm).
    dist_mm (k,) [mm]: each point's distance from the edge (default its x, the edge x = 0); keep (k,) bool: the
    points counted (default all)."""
    d = verify(traj, P, mesh, points).depth_um
    x = points.points_mm[:, 0] if dist_mm is None else np.asarray(dist_mm, float)
    k = np.ones(len(x), bool) if keep is None else np.asarray(keep, bool)
    bands = np.array([d[k & (x >= a) & (x < b)].mean() for a, b in ((0, 1), (1, 2), (2, 4), (4, 8))])
    return bands, float(d[k & (x >= 20) & (x < 40)].mean())


def test_runs_that_leave_the_face_at_its_edge_run_on_past_it(plate, edge_points):
    """Runs leaving the plate's edge with the disc's body behind them: ended at the edge, the last mm are
    under the footprint (6.75 mm long, behind the contact edge) for a fraction of its length, so the band
    0-1 mm gets under a tenth of the depth inside; continued by half the footprint's length over the void,
    it gets at least 70 % of it, and no band within 8 mm exceeds 125 %.  The continued waypoints are contact
    waypoints in the run's line past the edge, the ramps off moved with them; runs that start at the edge
    (the body over the void) are not continued."""
    ended, _ = _edge_runs(-1.0, False, plate)
    bands0, inside0 = _edge_profile(ended, plate.mesh, edge_points)
    assert bands0[0] < 0.1 * inside0
    run_on, ends = _edge_runs(-1.0, True, plate)
    assert ends == 5 and len(run_on) == len(ended) + 5 * 4           # 1, 2, 3 and 3.375 mm past the edge
    past = run_on.points_mm[:, 0] < 0
    assert run_on.contact[past & (run_on.points_mm[:, 2] == 0.0)].all()
    assert np.allclose(run_on.points_mm[past & run_on.contact, 1:] % 20.0, 0.0)
    lifts = run_on.points_mm[~run_on.contact & (run_on.points_mm[:, 0] < -5)]
    assert np.allclose(lifts[:, 0], -10.0 - plane_footprint_length_mm(P) / 2.0)
    bands, inside = _edge_profile(run_on, plate.mesh, edge_points)
    assert inside == pytest.approx(inside0, rel=0.02)
    assert bands[0] >= 0.7 * inside and bands.max() <= 1.25 * inside
    entering, _ = _edge_runs(1.0, False, plate)
    same, none = _edge_runs(1.0, True, plate)
    assert none == 0 and np.array_equal(same.points_mm, entering.points_mm)


def test_runs_that_leave_an_oblique_edge_run_on_past_it():
    """An edge whose normal lies 30 deg off the runs (the plate's face x >= y tan 30 deg): runs ended where they
    cross it leave the band 0-1 mm from the edge (square to it) under half the depth inside; continued by half
    the footprint's length along the run, it gets at least 70 % of it, and no band within 8 mm over 125 %
    (the verifier on the plate's mesh)."""
    tan = np.tan(np.radians(30.0))
    mesh = trimesh.creation.extrude_polygon(shapely.Polygon([(-80 * tan, -80), (150, -80), (150, 80), (80 * tan, 80)]),
                                            10.0)
    mesh.apply_translation([0.0, 0.0, -10.0])
    region = shapely.Polygon([(-60 * tan, -60), (120, -60), (120, 60), (60 * tan, 60)])
    points = verify_points(region, mesh, Resolution(spacing_mm=0.5))
    pts, con = [], []
    for y in (-40.0, -20.0, 0.0, 20.0, 40.0):
        x = y * tan + np.arange(80.0, -1e-9, -1.0)
        run = np.column_stack([x, np.full_like(x, y), np.zeros_like(x)])
        pts += [run[0] + [10.0, 0.0, 10.0], *run, run[-1] + [-10.0, 0.0, 10.0]]
        con += [False, *[True] * len(run), False]
    k = len(pts)
    ended = Trajectory(np.array(pts), np.tile([0.0, 0.0, 1.0], (k, 1)), np.tile([-1.0, 0.0, 0.0], (k, 1)),
                       np.where(con, 10.0, 20.0), np.array(con), np.zeros(k, int))
    run_on, ends = overrun_edges(ended, region, MeshSurface(mesh), _NoStrike(), P, plane_footprint_length_mm(P) / 2.0)
    assert ends == 5

    q = points.points_mm
    dist = (q[:, 0] - q[:, 1] * tan) * np.cos(np.radians(30.0))              # from the edge [mm]
    mid = np.abs(q[:, 1]) < 30.0
    bands0, inside0 = _edge_profile(ended, mesh, points, dist, mid)
    assert bands0[0] < 0.5 * inside0
    bands, inside = _edge_profile(run_on, mesh, points, dist, mid)
    assert bands[0] >= 0.7 * inside and bands.max() <= 1.25 * inside


def test_overrun_stops_where_the_tool_would_strike(plate):
    """A clearance that reports a strike from 2 mm past the edge on: each run keeps the 1 mm waypoint only."""
    class StrikesPast2:
        def collides(self, contact, normal, feed, params):
            return contact[:, 0] < -1.5
    out, ends = _edge_runs(-1.0, True, plate, StrikesPast2())
    assert ends == 5
    assert np.sort(np.unique(out.points_mm[out.contact & (out.points_mm[:, 0] < 0), 0])).tolist() == [-1.0]


def test_feed_and_acceleration_within_limits(planned):
    p = planned.plan.config.process
    t, tm = planned.plan.trajectory, planned.timing
    c = t.contact
    assert np.all(tm.speed_mm_s[c] <= p.v_max_mm_s + 1e-9)
    assert np.all(tm.speed_mm_s[c] <= t.speed_mm_s[c] + 1e-9)
    assert np.max(np.abs(acceleration(t, tm))) <= p.a_max_mm_s2 * (1 + 1e-9)
    # Times add up: grinding + air = total.
    assert tm.contact_s + tm.air_s == pytest.approx(tm.total_s, rel=1e-12)


def _line(speeds: np.ndarray, contact: np.ndarray, step_mm: float = 1.0) -> Trajectory:
    n = len(speeds)
    pts = np.column_stack([np.arange(n) * step_mm, np.zeros(n), np.zeros(n)])
    return Trajectory(pts, np.tile([0.0, 0.0, 1.0], (n, 1)), np.tile([1.0, 0.0, 0.0], (n, 1)),
                      np.asarray(speeds, float), np.asarray(contact, bool), np.zeros(n, int))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.2, 40.0), min_size=3, max_size=60), st.integers(0, 2 ** 16))
def test_time_parameterisation_keeps_the_limits_and_its_times_are_exact(speeds, seed):
    """On random planned speeds along a line with random contact runs: the executed speed is at most the
    planned one and V_max in contact (equal to the planned one in the air), the acceleration of every contact
    move is within A_max, the largest such profile is taken (at each contact waypoint either the planned
    speed or an acceleration limit binds), and the time of a contact move is exact for v^2 linear in the arc
    length: 2 ds / (v_a + v_b)."""
    rng = np.random.default_rng(seed)
    contact = rng.random(len(speeds)) < 0.8
    traj = _line(np.array(speeds), contact)
    tm = time_parameterise(traj, P)
    v = tm.speed_mm_s
    planned = np.where(contact, np.minimum(speeds, P.v_max_mm_s), speeds)
    assert np.all(v <= planned + 1e-12)
    assert np.all(v[~contact] == np.asarray(speeds)[~contact])
    assert np.all(np.abs(acceleration(traj, tm)) <= P.a_max_mm_s2 * (1 + 1e-9))
    cm = traj.contact_moves
    a = (v[1:] ** 2 - v[:-1] ** 2) / 2.0
    for k in np.flatnonzero(contact):
        limits = [abs(v[k] - planned[k]) < 1e-9]
        if k > 0 and cm[k - 1]:
            limits.append(abs(a[k - 1] - P.a_max_mm_s2) < 1e-6)
        if k < len(v) - 1 and cm[k]:
            limits.append(abs(a[k] + P.a_max_mm_s2) < 1e-6)
        assert any(limits), k
    dt = np.diff(tm.time_s)
    np.testing.assert_allclose(dt[cm], 2.0 / (v[:-1] + v[1:])[cm], rtol=1e-12)
    np.testing.assert_allclose(dt[cm], share_slowness(v[:-1][cm] ** 2, v[1:][cm] ** 2), rtol=1e-12)
    assert tm.contact_s + tm.air_s == pytest.approx(tm.total_s, rel=1e-12)


def test_a_planned_speed_that_is_not_positive_is_refused():
    with pytest.raises(InputError, match="waypoint 2"):
        time_parameterise(_line(np.array([5.0, 5.0, 0.0, 5.0]), np.ones(4, bool)), P)


@settings(max_examples=40, deadline=None)
@given(radius=st.floats(1.0, 300.0), speed=st.floats(1.0, 50.0), turn=st.floats(10.0, 720.0))
def test_the_feed_on_a_tight_arc_turns_the_tool_no_faster_than_its_limit(radius, speed, turn):
    """An arc pass of any radius at any feed: after :func:`turn_limited` the tool frame turns at most the
    limit along every contact move (its angle over the move's time at the mean of its ends' speeds), and a
    waypoint's feed is lowered only where the arc at that feed would turn it faster."""
    from scipy.spatial.transform import Rotation
    p = ProcessParams()
    a = np.linspace(0.0, np.pi, 181)
    pts = np.column_stack([radius * np.cos(a), radius * np.sin(a), np.zeros_like(a)])
    feed = np.column_stack([-np.sin(a), np.cos(a), np.zeros_like(a)])
    n = len(a)
    traj = Trajectory(pts, np.tile([0.0, 0.0, 1.0], (n, 1)), feed, np.full(n, speed), np.ones(n, bool),
                      np.zeros(n, int))
    out = turn_limited(traj, p, turn)
    rot = Rotation.from_quat(out.orientations(p), scalar_first=True)
    angle = np.degrees((rot[:-1].inv() * rot[1:]).magnitude())
    length = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    rate = angle / (length / np.maximum(out.speed_mm_s[:-1], out.speed_mm_s[1:]))
    floor = np.maximum(out.speed_mm_s[:-1], out.speed_mm_s[1:]) <= p.v_min_mm_s + 1e-12
    assert np.all((rate <= turn * (1 + 1e-9)) | floor)
    free = np.degrees(speed / radius) <= turn          # the arc turns the tool at v / r
    assert (np.allclose(out.speed_mm_s, speed) if free else np.all(out.speed_mm_s < speed))
