"""Builders of small test parts and trajectories, shared by the tests (units: mm, s)."""
from __future__ import annotations

import numpy as np
import trimesh

from hubopt.geometry.hubgen import HubSpec
from hubopt.motion.trajectory import Trajectory
from hubopt.pipeline.config import Config, PlanConfig
from hubopt.verify.verifier import Resolution

SMALL = HubSpec(outer_radius_mm=120, flange_width_mm=25, hub_radius_mm=50, bore_radius_mm=18, dish_depth_mm=8,
                thickness_mm=10, spokes=3, spoke_width_mm=30, window_inner_mm=55, window_outer_mm=90,
                window_corner_mm=6, lug_holes=0, lug_circle_mm=35, lug_radius_mm=5, sections=128)


FAST = Config(plan=PlanConfig(r_mm=2.0, station_mm=12.0, row_mm=3.0, sim_spacing_mm=2.5, sim_step_mm=1.0,
                              reach_spacing_mm=6.0, tighten_rounds=0, spacing="greedy"),
              verify=Resolution(elements=400, spacing_mm=2.0, edge_spacing_mm=1.0))
"""The tests' fast configuration: coarse planning grids (the reachability map's points 6 mm apart), the greedy
spacing, no verify-and-tighten rounds (the ``planned`` fixture runs them), a coarse verifier (400 disc
elements, face points 2 mm apart)."""


def plate(r_in: float = 40.0, r_out: float = 100.0, sections: int = 256, top_only: bool = False) -> trimesh.Trimesh:
    """An annular plate 10 mm thick with its front face at z = 0 (or only that face: an open mesh)."""
    m = trimesh.creation.annulus(r_min=r_in, r_max=r_out, height=10.0, sections=sections)
    m.apply_translation([0.0, 0.0, -5.0])
    if top_only:
        top = np.flatnonzero((m.face_normals[:, 2] > 0.99) & (m.triangles_center[:, 2] > -1e-6))
        m = m.submesh([top], append=True)
    return m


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


def straight_pass(x0: float, x1: float, y: float, feed_mm_s, ds: float = 1.0) -> Trajectory:
    """One straight pass along +x on the plane z = 0 at the given feed(s) [mm/s], in contact throughout."""
    x = np.arange(x0, x1 + 1e-9, ds)
    n = len(x)
    pts = np.column_stack([x, np.full(n, y), np.zeros(n)])
    up = np.tile([0.0, 0.0, 1.0], (n, 1))
    fwd = np.tile([1.0, 0.0, 0.0], (n, 1))
    return Trajectory(pts, up, fwd, np.broadcast_to(np.asarray(feed_mm_s, float), (n,)).copy(),
                      np.ones(n, bool), np.zeros(n, int))


def heightfield(f, x: np.ndarray, y: np.ndarray) -> trimesh.Trimesh:
    """The surface z = f(x, y) [mm] as a triangle mesh on the grid x (nx,) by y (ny,)."""
    X, Y = np.meshgrid(x, y, indexing="ij")
    v = np.column_stack([X.ravel(), Y.ravel(), f(X.ravel(), Y.ravel())])
    i = np.arange(len(x) - 1)[:, None] * len(y) + np.arange(len(y) - 1)[None, :]
    i = i.ravel()
    faces = np.vstack([np.column_stack([i, i + len(y), i + 1]), np.column_stack([i + 1, i + len(y), i + len(y) + 1])])
    return trimesh.Trimesh(v, faces, process=False)


def cylinder_mesh(radius: float, convex: bool, axis: str = "x", sections: int = 2048) -> trimesh.Trimesh:
    """A cylinder of ``radius`` [mm] whose top (convex) or bottom (concave) line touches z = 0 at the origin."""
    m = trimesh.creation.cylinder(radius=radius, height=400.0, sections=sections)
    # trimesh's cylinder is along z; turn its axis to x or y.
    if axis == "x":
        m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    else:
        m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    m.apply_translation([0.0, 0.0, -radius if convex else radius])
    return m
