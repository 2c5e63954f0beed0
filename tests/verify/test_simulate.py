"""The removal simulator: against the optimiser's own prediction on a flat plate, over the whole patch on a
curved face, converged in its pose step; every face point of a plan ground, no pose bottomed out."""
from __future__ import annotations

import dataclasses

import numpy as np

from hubopt.geometry.cloud import FaceCloud
from hubopt.geometry.surface import surface_from_mesh
from hubopt.model.contact import DiscGrid, MeshSurface, Plane, approach_along, approach_many
from hubopt.model.removal import rate_at, swept_rate
from hubopt.motion.trajectory import Trajectory, time_parameterise
from hubopt.params import ProcessParams
from hubopt.pipeline.plan import plan_hub, simulate_plan
from hubopt.verify.simulate import _poses, simulate

from ..helpers import FAST, heightfield, plate, straight_pass

P = ProcessParams()
PLANE = Plane(np.zeros(3), np.array([0.0, 0.0, 1.0]))


def test_every_face_point_is_ground(depth_map):
    assert len(depth_map.cloud) > 1000
    assert depth_map.depth_um.min() > 0.0


def test_the_pad_never_bottoms_out(depth_map):
    """No simulated pose of the plan has h(F) above the pad's thickness (the drop of bottomed waypoints at a
    pass's end is tested on a plate's edge in tests/motion/test_trajectory.py)."""
    assert depth_map.bottomed_poses == 0
    assert depth_map.h_range_mm[1] <= FAST.process.pad_thickness_mm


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


def test_simulator_counts_the_whole_patch_on_a_curved_face():
    """On a face that curves up along the feed (a trough, radius 150 mm) the tilted disc presses on it far
    from the contact point (here more than 30 mm); the simulator's depth equals the sum of the swept rate over every
    face point at every pose (no reach cut-off)."""
    rc = 150.0

    def z(x, y):
        return x ** 2 / (2 * rc)

    surf = MeshSurface(heightfield(z, np.arange(-150.0, 150.1, 2.0), np.arange(-100.0, 100.1, 2.0)))
    x = np.arange(-20.0, 20.1, 1.0)
    n = len(x)
    pts = np.column_stack([x, np.zeros(n), z(x, 0)])
    nrm = np.column_stack([-x / rc, np.zeros(n), np.ones(n)])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    fwd = np.column_stack([np.ones(n), np.zeros(n), x / rc])
    traj = Trajectory(pts, nrm, fwd / np.linalg.norm(fwd, axis=1, keepdims=True), np.full(n, 10.0),
                      np.ones(n, bool), np.zeros(n, int))
    X, Y = np.meshgrid(np.arange(-100.0, 100.1, 2.0), np.arange(-40.0, 40.1, 2.0))
    cx, cy = X.ravel(), Y.ravel()
    cn = np.column_stack([-cx / rc, np.zeros_like(cx), np.ones_like(cx)])
    cloud = FaceCloud(np.column_stack([cx, cy, z(cx, cy)]), cn / np.linalg.norm(cn, axis=1, keepdims=True), 2.0)
    timing = time_parameterise(traj, P)
    dm = simulate(traj, timing, cloud, P, surf, step_mm=0.5, h_every=1)
    ps, dt = _poses(traj, timing, 0.5)
    Pp, L, frames = ps.points_mm, ps.length_mm, ps.frames(P)
    h = approach_along(frames, surf, P, DiscGrid(20, 90), 1)
    rates = np.array([swept_rate(cloud.points_mm, fr, hh, P, ll) for fr, hh, ll in zip(frames, h, L)])
    full = dt @ rates
    assert full.max() > 5.0
    j, k = np.nonzero(rates > 0)
    assert np.max(np.linalg.norm(cloud.points_mm[k, :2] - Pp[j, :2], axis=1)) > 30.0
    np.testing.assert_allclose(dm.depth_um, full, rtol=1e-9, atol=1e-9)


def test_simulator_depth_does_not_depend_on_its_pose_step():
    """One straight pass at 10 mm/s, depth at face points spread over one pose step along the feed: the
    simulator sweeps each pose over its share of the move, so its depth with poses every 1 mm is that with
    poses every 0.0625 mm to 0.2 % of the peak (measured 0.001 %).  Point samples of the rate every 0.5 mm
    are more than 2 % off (measured 7.1 %), from the rate's jump where the disc's rim passes a point."""
    traj = straight_pass(-60.0, 60.0, 0.0, 10.0)
    timing = time_parameterise(traj, P)
    X, Y = np.meshgrid(np.linspace(0.0, 1.0, 11), np.linspace(-36.0, 36.0, 37))
    pts = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    cloud = FaceCloud(pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)), 1.0)
    coarse, fine = (simulate(traj, timing, cloud, P, None, s).depth_um for s in (1.0, 0.0625))
    peak = fine.max()
    assert peak > 10.0
    np.testing.assert_allclose(coarse, fine, atol=0.002 * peak)
    ps, dt = _poses(traj, timing, 0.5)
    frames = ps.frames(P)
    h = approach_many(frames[:1], PLANE, P)[0]
    sampled = dt @ np.array([rate_at(pts, fr, h, P) for fr in frames])
    assert np.abs(sampled - fine).max() > 0.02 * peak
