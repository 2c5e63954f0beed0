"""Preston removal: units against a hand calculation, footprint, the swept rate and the removal-rate matrix."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hubopt.model.contact import DiscGrid, Quadric, solve_contact, tool_frames
from hubopt.model.removal import (
    depth_map,
    footprint,
    preston_rate,
    rate_at,
    removal_matrix,
    swept_rate,
    to_casadi_sparse,
)


def test_preston_units_by_hand(params):
    # 0.1 MPa, a point 30 mm from the axis at 5000 r/min (15,708 mm/s), for 0.5 s:
    # 0.0408 um/(MPa mm) * 0.1 MPa * 15707.96 mm/s * 0.5 s = 32.04 um.
    v = 30.0 * 5000 * 2 * np.pi / 60
    assert v == pytest.approx(15707.963, rel=1e-6)
    assert preston_rate(0.1, v, params) * 0.5 == pytest.approx(32.044, rel=1e-4)


def test_rate_at_matches_element_pressure(params, frames, plane):
    c = solve_contact(frames, plane, params, DiscGrid(60, 360))
    # Workpiece points directly under the disc elements.
    idx = np.flatnonzero(c.in_contact)[::50]
    local = np.column_stack([c.rho_mm[idx] * np.cos(c.theta_rad[idx]), c.rho_mm[idx] * np.sin(c.theta_rad[idx]),
                             -c.gaps_mm[idx]])
    pts = frames.disc_centre + local @ frames.d_axes.T
    expect = params.preston_k * c.pressure_mpa[idx] * params.spindle_rad_s * c.rho_mm[idx]
    assert np.allclose(rate_at(pts, frames, c.h_mm, params), expect, rtol=1e-10)


def test_pass_depth_scales_inversely_with_feed(params, frames, plane):
    c = solve_contact(frames, plane, params)
    fp = footprint(c, params, spacing_mm=0.25)
    d10, d20 = fp.pass_profile(10.0), fp.pass_profile(20.0)
    assert np.allclose(d10, 2 * d20)
    assert 10 < d10.max() < 100     # "a few tens of micrometres per pass"


@pytest.mark.parametrize("curvature", [(0.0, 0.0), (0.0, -1 / 150), (1 / 120, 0.0)],
                         ids=["plane", "convex across", "concave along, far rim"])
def test_footprint_search_evaluates_every_cell_in_contact(params, frames, curvature):
    """The two-step footprint (search cells first) equals the footprint of every fine cell, also where a
    concave face holds the tilted disc on its far rim."""
    surface = Quadric(np.zeros(3), np.eye(3), np.diag(curvature))
    c = solve_contact(frames, surface, params, DiscGrid(40, 180))
    every = footprint(c, params, 0.5, surface, search_mm=0.0)
    searched = footprint(c, params, 0.5, surface, search_mm=2.0)
    assert (every.rate_um_s > 0).sum() > 100
    np.testing.assert_array_equal(searched.rate_um_s, every.rate_um_s)


def test_bspline_footprint_matches_grid(params, frames, plane):
    c = solve_contact(frames, plane, params)
    fp = footprint(c, params, spacing_mm=0.5)
    f = fp.casadi()
    i, j = 70, 60
    assert float(f([fp.u_mm[i], fp.v_mm[j]])) == pytest.approx(fp.rate_um_s[i, j], rel=1e-8, abs=1e-8)


def test_removal_matrix_on_a_line_equals_shifted_footprint(params, plane):
    n = 30
    xs = np.arange(n) * params.ds_mm
    frs = [tool_frames(np.array([x, 0, 0]), np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), params) for x in xs]
    c = solve_contact(frs[0], plane, params)
    gx, gy = np.meshgrid(np.arange(-60, 40, 1.0), np.arange(-40, 41, 2.0), indexing="ij")
    pts = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    W = removal_matrix(frs, np.full(n, c.h_mm), pts, params, substeps=1)
    assert W.shape == (n, len(pts))
    assert 0 < W.nnz < 0.2 * n * len(pts)
    dense = W.toarray()
    for i in (0, 7, 29):
        assert np.allclose(dense[i], rate_at(pts, frs[i], c.h_mm, params))
    # With substeps the dwell sweeps [s_i - ds/2, s_i + ds/2]: the mean of the translated poses.
    W4 = removal_matrix(frs, np.full(n, c.h_mm), pts, params, substeps=4).toarray()
    offs = (np.arange(4) + 0.5) / 4 - 0.5
    expect = np.mean([rate_at(pts, frs[7].translated([o * params.ds_mm, 0, 0]), c.h_mm, params) for o in offs],
                     axis=0)
    assert np.allclose(W4[7], expect)
    dt = np.full(n, 0.1)
    assert np.allclose(depth_map(W, dt), dense.T @ dt)
    D = to_casadi_sparse(W)
    assert D.nnz() == W.nnz
    assert np.allclose(np.array(D), dense)


@settings(max_examples=25, deadline=None)
@given(nx=st.floats(-0.6, 0.6), ny=st.floats(-0.6, 0.6), heading=st.floats(0.0, 2 * np.pi),
       h=st.floats(0.3, 4.0), length=st.floats(0.05, 4.0), seed=st.integers(0, 2 ** 16))
def test_swept_rate_is_the_limit_of_finer_and_finer_sweeps(params, nx, ny, heading, h, length, seed):
    """The swept rate (the rim's and the pressed region's crossings found exactly, Gauss between) equals the
    mean of the point rate over 4000 poses spread along the sweep, to 0.1 % of the peak rate (the 4000-pose
    mean's own error from the rim's jump is about 1 / 4000 of it), on random tilted poses, approaches and
    sweep lengths; a sweep of length 0 is the point rate."""
    n = np.array([nx, ny, 1.0]) / np.linalg.norm([nx, ny, 1.0])
    fr = tool_frames(np.zeros(3), n, np.array([np.cos(heading), np.sin(heading), 0.0]), params)
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-45.0, 45.0, size=(3000, 2))
    pts = uv @ fr.c_axes[:, :2].T + rng.normal(scale=0.3, size=(3000, 1)) * n
    got = swept_rate(pts, fr, h, params, length)
    offs = ((np.arange(4000) + 0.5) / 4000 - 0.5) * length
    fine = np.mean([rate_at(pts, fr.translated(o * fr.c_axes[:, 0]), h, params) for o in offs], axis=0)
    peak = rate_at(pts, fr, h, params).max()
    assert peak > 0
    assert np.abs(got - fine).max() <= 1e-3 * peak
    assert np.array_equal(swept_rate(pts, fr, h, params, 0.0), rate_at(pts, fr, h, params))
    # In the removal matrix, per pose.
    W = removal_matrix([fr, fr], np.array([h, h]), pts, params, sweep_mm=np.array([length, 0.0])).toarray()
    np.testing.assert_allclose(W[0], got, atol=1e-12)
    np.testing.assert_allclose(W[1], rate_at(pts, fr, h, params), atol=1e-12)
