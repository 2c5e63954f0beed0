"""Physics of the contact model: force balance, monotonicity, geometry of the patch, gaps on three surfaces."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate

from hubopt.errors import InputError
from hubopt.model.contact import (
    DiscGrid,
    MeshSurface,
    Plane,
    Quadric,
    approach_at_least,
    approach_function,
    approach_many,
    element_gaps,
    element_points,
    element_weights,
    fit_quadric,
    force_exact,
    force_function,
    plane_frames,
    solve_contact,
    solve_h,
    tilt_direction,
    tool_axes,
    tool_frames,
)
from hubopt.model.removal import footprint

from ..helpers import cylinder_mesh, heightfield

GRID = DiscGrid(60, 360)


def _model(frames, surface, params, grid=GRID):
    _, _, _, area = element_points(frames, params, grid)
    return element_gaps(frames, surface, params, grid), element_weights(area, params)


def test_frames_follow_the_paper(params, frames):
    x_c, y_c, z_c = frames.c_axes.T
    x_d, y_d, z_d = frames.d_axes.T
    assert np.allclose(z_c, [0, 0, 1]) and np.allclose(x_c, [1, 0, 0]) and np.allclose(y_c, [0, 1, 0])
    # {d} is {c} turned by the tilt about y_c, x_d points from the disc centre at c, the rim touches c.
    w = params.tilt_rad
    assert np.allclose(z_d, [np.sin(w), 0, np.cos(w)])
    assert np.allclose(frames.disc_centre + params.disc_radius_mm * x_d, frames.contact)
    assert np.allclose(y_d, y_c)
    assert np.allclose(frames.d_axes.T @ frames.d_axes, np.eye(3))


def test_frames_on_a_slope_project_feed_vertically(params):
    n = np.array([0.3, -0.2, 1.0])
    fr = tool_frames(np.array([5.0, 1.0, 2.0]), n, np.array([1.0, 1.0, 0.0]), params)
    x_c = fr.c_axes[:, 0]
    assert abs(x_c @ n) < 1e-12
    horiz = x_c[:2] / np.linalg.norm(x_c[:2])
    assert np.allclose(horiz, [2 ** -0.5, 2 ** -0.5])


unit3 = st.tuples(*[st.floats(-1.0, 1.0)] * 3).map(np.array).filter(lambda v: np.linalg.norm(v) > 0.2)


@settings(max_examples=40, deadline=None)
@given(normal=unit3.filter(lambda v: abs(v[2]) / np.linalg.norm(v) > 0.3), feed=unit3,
       azimuth=st.floats(-np.pi, np.pi))
def test_a_tilt_azimuth_turns_the_disc_about_the_normal(params, normal, feed, azimuth):
    """The disc tilted at azimuth a about the feed is the paper's pose about the feed turned by a about the
    normal: the same {c}, the tilt direction t the pose's own x_c (so a pose fed along t is the same pose), the
    disc frame rotated by a about z_c, the rim still on the contact point."""
    f = feed - (feed @ normal) * normal / (normal @ normal)
    if np.linalg.norm(f[:2]) < 0.2:
        return
    c = np.array([3.0, -2.0, 1.0])
    c0, d0, _ = tool_axes(c, normal, feed, params)
    c1, d1, centre = tool_axes(c, normal, feed, params, azimuth)
    assert np.allclose(c0, c1)
    t = tilt_direction(normal, feed, azimuth)[0]
    z = c0[0][:, 2]
    assert abs(t @ z) < 1e-9 and np.isclose(np.linalg.norm(t), 1.0)
    _, d_t, _ = tool_axes(c, normal, t, params)
    assert np.allclose(d_t, d1, atol=1e-9)
    cz, sz = np.cos(azimuth), np.sin(azimuth)
    turn = cz * np.eye(3) + sz * np.cross(np.eye(3), z) + (1 - cz) * np.outer(z, z)          # Rodrigues, about z_c
    assert np.allclose(turn @ d0[0], d1[0], atol=1e-9)
    assert np.allclose(centre[0] + params.disc_radius_mm * d1[0][:, 0], c)
    assert np.allclose(d1[0].T @ d1[0], np.eye(3))


def test_the_disc_beside_the_pass_swaps_the_footprint_s_length_and_width(params, plane):
    """On a plane the pose at azimuth pi/2 is the paper's turned a quarter turn: the same h(F) and the same
    removal rate over the footprint, its length along the feed and width across swapped, and so a pass's
    profile as narrow as the paper's footprint is short."""
    c0 = solve_contact(plane_frames(params), plane, params, GRID)
    c1 = solve_contact(plane_frames(params, np.pi / 2), plane, params, GRID)
    assert c1.h_mm == pytest.approx(c0.h_mm, rel=1e-9)
    f0, f1 = footprint(c0, params, 0.25), footprint(c1, params, 0.25)
    cell = 0.25 * (f0.v_mm[1] - f0.v_mm[0]), 0.25 * (f1.v_mm[1] - f1.v_mm[0])
    assert f1.rate_um_s.sum() * cell[1] == pytest.approx(f0.rate_um_s.sum() * cell[0], rel=2e-3)
    (l0, w0), (l1, w1) = f0.extent(), f1.extent()
    assert l1 == pytest.approx(w0, abs=0.5) and w1 == pytest.approx(l0, abs=0.5) and w1 < 0.25 * w0
    # the disc's body lies beside the pass, to the side opposite its tilt direction (+y_c at a = pi/2)
    assert c1.frames.disc_centre[1] < -0.9 * params.disc_radius_mm * np.cos(params.tilt_rad)


def test_bad_directions_are_refused(params):
    with pytest.raises(InputError, match="normal"):
        tool_frames(np.zeros(3), np.zeros(3), np.array([1.0, 0, 0]), params)
    with pytest.raises(InputError, match="feed"):
        tool_frames(np.zeros(3), np.array([0, 0, 1.0]), np.array([0, 0, 1.0]), params)


@settings(max_examples=30, deadline=None)
@given(F=st.floats(0.2, 60.0))
def test_force_balance(params, frames, plane, F):
    g, W = _model(frames, plane, params)
    h = solve_h(F, g, W, params.beta)
    assert abs(force_exact(h, g, W, params.beta) - F) < 1e-9
    # The smooth symbolic model through the CasADi Newton rootfinder.
    hs = float(approach_function(g, W, params.beta)(h, F))
    assert abs(float(force_function(g, W, params.beta)(hs)) - F) < 1e-9


@settings(max_examples=30, deadline=None)
@given(k1=st.floats(-0.02, 0.02), k2=st.floats(-0.02, 0.02), dh=st.floats(-2.0, 2.0).filter(lambda d: abs(d) > 1e-6))
def test_approach_at_least_agrees_with_the_solved_approach(params, frames, k1, k2, dh):
    """On a curved surface (z = (k1 x^2 + k2 y^2) / 2, curvatures [1/mm], under the pose), whether the approach
    is at least h is whether the approach solved from the force balance (approach_many, the same disc grid) is
    at least h, on either side of it."""
    x = np.linspace(-90.0, 90.0, 91)
    surface = MeshSurface(heightfield(lambda X, Y: 0.5 * (k1 * X * X + k2 * Y * Y), x, x))
    grid = DiscGrid(20, 90)
    h = float(approach_many([frames], surface, params, grid)[0])
    assert bool(approach_at_least([frames], surface, params, h + dh, grid)[0]) == (dh < 0)


@settings(max_examples=30, deadline=None)
@given(h1=st.floats(-1.0, 4.0), dh=st.floats(1e-4, 2.0))
def test_force_increases_with_approach(params, frames, plane, h1, dh):
    g, W = _model(frames, plane, params)
    F = force_function(g, W, params.beta)
    assert force_exact(h1 + dh, g, W, params.beta) >= force_exact(h1, g, W, params.beta)
    assert float(F(h1 + dh)) > float(F(h1))


def test_no_force_before_contact(params, frames, plane):
    g, W = _model(frames, plane, params)
    assert g.min() >= 0.0
    for h in (-1.0, -1e-3, 0.0, g.min()):
        assert force_exact(h, g, W, params.beta) == 0.0
    # The smooth model's force there is below 1e-5 N, a millionth of the working force.
    assert float(force_function(g, W, params.beta)(-1e-3)) < 1e-5


def test_dh_dF_is_exact(params, frames, plane):
    import casadi as ca
    g, W = _model(frames, plane, params)
    rf = approach_function(g, W, params.beta)
    F = ca.MX.sym("F")
    h0 = solve_h(12.0, g, W, params.beta)
    dh = ca.Function("dh", [F], [ca.jacobian(rf(h0, F), F)])
    eps = 1e-4
    fd = (float(rf(h0, 12 + eps)) - float(rf(h0, 12 - eps))) / (2 * eps)
    assert float(dh(12.0)) == pytest.approx(fd, rel=1e-7)
    # ... and close to the exact (unsmoothed) model's slope.
    fd_exact = (solve_h(12 + eps, g, W, params.beta) - solve_h(12 - eps, g, W, params.beta)) / (2 * eps)
    assert float(dh(12.0)) == pytest.approx(fd_exact, rel=1e-3)
    assert float(dh(12.0)) > 0


def _plane_force_integral(h, params):
    """F(h) on a plane by adaptive quadrature of the exact pressure over the disc."""
    R, w, E, H, b = (params.disc_radius_mm, params.tilt_rad, params.stiffness_mpa, params.pad_thickness_mm,
                     params.beta)
    x0 = R - h / np.tan(w)          # the contact is the disc segment x_d > x0
    def strip(x):
        half = np.sqrt(max(R * R - x * x, 0.0))
        return 2 * half * E * (max(h - (R - x) * np.tan(w), 0.0) / H) ** b
    val, _ = integrate.quad(strip, x0, R, epsabs=1e-12, epsrel=1e-12, limit=200)
    return val


def test_element_force_converges_to_the_integral(params, frames, plane):
    h = 1.4
    exact = _plane_force_integral(h, params)
    errs = []
    for grid in (DiscGrid(15, 90), DiscGrid(30, 180), DiscGrid(60, 360), DiscGrid(120, 720)):
        g, W = _model(frames, plane, params, grid)
        errs.append(abs(force_exact(h, g, W, params.beta) - exact) / exact)
    assert errs[-1] < 2e-3
    assert all(b < a for a, b in zip(errs, errs[1:]))


def test_plane_patch_matches_geometry(params, frames, plane):
    c = solve_contact(frames, plane, params, GRID)
    w, R, h = params.tilt_rad, params.disc_radius_mm, c.h_mm
    fp = footprint(c, params, spacing_mm=0.05)
    length, width = fp.extent()
    assert length == pytest.approx(h / np.sin(w), abs=0.1)
    assert width == pytest.approx(2 * np.sqrt(R * R - (R - h / np.tan(w)) ** 2), abs=0.1)
    # The paper's sanity figure: about 40 mm across the feed, about 6 mm along it.
    assert 35 < width < 46 and 5 < length < 8


def test_plane_footprint_symmetric_about_feed_axis(params, frames, plane):
    c = solve_contact(frames, plane, params, GRID)
    fp = footprint(c, params, spacing_mm=0.25)
    assert np.allclose(fp.v_mm, -fp.v_mm[::-1])
    assert np.allclose(fp.rate_um_s, fp.rate_um_s[:, ::-1], rtol=1e-12, atol=1e-9)


def test_smoothing_moves_force_and_footprint_little(params, frames, plane):
    exact = solve_contact(frames, plane, params, GRID)
    smooth = solve_contact(frames, plane, params, GRID, smooth=True)
    assert abs(smooth.h_mm - exact.h_mm) / exact.h_mm < 1e-4
    assert np.abs(smooth.pressure_mpa - exact.pressure_mpa).max() < 1e-4 * exact.pressure_mpa.max()


def test_gaps_agree_on_a_plane(params, frames, plane):
    import trimesh
    quad = Quadric(np.zeros(3), np.eye(3), np.zeros((2, 2)))
    box = trimesh.creation.box((400.0, 400.0, 10.0))
    box.apply_translation([0, 0, -5.0])
    g_plane = element_gaps(frames, plane, params, GRID)
    g_quad = element_gaps(frames, quad, params, GRID)
    g_mesh = element_gaps(frames, MeshSurface(box), params, GRID)
    assert np.abs(g_plane - g_quad).max() < 1e-6
    assert np.abs(g_plane - g_mesh).max() < 1e-6


def _cylinder_gaps_exact(frames, params, Rc, convex):
    """Gaps along -z_d to the cylinder y^2 + (z -+ Rc)^2 = Rc^2 (axis along x), by the quadratic formula."""
    pts, *_ = element_points(frames, params, GRID)
    d = -frames.axis
    zc = -Rc if convex else Rc
    oy, oz = pts[:, 1], pts[:, 2] - zc
    a = d[1] ** 2 + d[2] ** 2
    b = 2 * (oy * d[1] + oz * d[2])
    c = oy ** 2 + oz ** 2 - Rc ** 2
    sq = np.sqrt(np.maximum(b * b - 4 * a * c, 0.0))
    return np.where(b * b - 4 * a * c >= 0, ((-b - sq) if convex else (-b + sq)) / (2 * a), np.inf), pts


@pytest.mark.parametrize("convex", [True, False])
def test_gaps_agree_on_a_cylinder(params, frames, convex):
    """A 200 mm cylinder across the feed as exact geometry, a 2048-sided mesh and a quadric.

    Mesh against exact: within the chordal error 1e-3 mm.  Quadric against exact: within its truncation
    error, y^4 / (8 Rc^3) of height, over cos(tilt) along the ray, where the gap is under 3 mm.
    """
    Rc = 200.0
    quad = Quadric(np.zeros(3), np.eye(3), np.diag([0.0, -1.0 / Rc if convex else 1.0 / Rc]))
    mesh = MeshSurface(cylinder_mesh(Rc, convex, axis="x"))
    exact, pts = _cylinder_gaps_exact(frames, params, Rc, convex)
    gq = element_gaps(frames, quad, params, GRID)
    gm = element_gaps(frames, mesh, params, GRID)
    near = exact < 3.0
    assert near.sum() > 100
    assert np.abs(gm[near] - exact[near]).max() < 1e-3
    bound = 1.2 * pts[near, 1] ** 4 / (8 * Rc ** 3) / np.cos(params.tilt_rad) + 1e-6
    assert np.all(np.abs(gq[near] - exact[near]) <= bound)


def test_cylinders_change_the_patch_as_geometry_demands(params, frames, plane):
    """Curvature across the feed: convex narrows the patch, concave widens it; along the feed: convex
    shortens it, concave lengthens it.  Same force throughout."""
    def extent(surface):
        c = solve_contact(frames, surface, params, GRID)
        return footprint(c, params, spacing_mm=0.1, surface=surface).extent(), c
    (L0, W0), c0 = extent(plane)
    Rc = 150.0
    (_, Wvex), cvex = extent(Quadric(np.zeros(3), np.eye(3), np.diag([0.0, -1 / Rc])))
    (_, Wcave), ccave = extent(Quadric(np.zeros(3), np.eye(3), np.diag([0.0, 1 / Rc])))
    assert Wvex < W0 < Wcave
    # Along the feed (curvature about y_c): convex gives a shorter, concave a longer patch.  (A concave
    # radius below R_d cos(w) / tan(w) ~ 172 mm would meet the far rim of the tilted disc first.)
    Rx = 400.0
    (Lvex, _), _ = extent(Quadric(np.zeros(3), np.eye(3), np.diag([-1 / Rx, 0.0])))
    (Lcave, _), _ = extent(Quadric(np.zeros(3), np.eye(3), np.diag([1 / Rx, 0.0])))
    assert Lvex < L0 < Lcave
    # Less area under the same force means higher peak pressure.
    assert cvex.pressure_mpa.max() > c0.pressure_mpa.max() > ccave.pressure_mpa.max()


def test_quadric_fit_recovers_curvature():
    rng = np.random.default_rng(0)
    R = 120.0
    xy = rng.uniform(-8, 8, size=(200, 2))
    z = np.sqrt(R * R - (xy ** 2).sum(1)) - R      # sphere cap touching z = 0, convex
    q = fit_quadric(np.column_stack([xy, z]), np.zeros(3), np.array([0, 0, 1.0]))
    assert np.allclose(q.principal_curvatures, [-1 / R, -1 / R], rtol=2e-3)


def test_unreachable_surface_refused(params, frames):
    # A plane parallel to the disc axis through the contact: no element faces it.
    wall = Plane(np.array([0.0, 500.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    g = element_gaps(frames, wall, params, DiscGrid(10, 36))
    assert np.isinf(g).all()
    with pytest.raises(InputError, match="cannot touch"):
        solve_h(12.0, g, np.ones(g.size), 0.89)
    with pytest.raises(InputError, match="positive force"):
        solve_h(0.0, np.zeros(10), np.ones(10), 0.89)
