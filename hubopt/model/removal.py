"""Preston removal (paper Eq. 4): depth rate, footprint, removal-rate matrix and depth maps.

Unit convention: with p in MPa, sliding speed v in mm/s and time t in s, ``depth = K p v t`` is in
micrometres for K = 0.0408 (the paper's Table 1), i.e. K is in um / (MPa mm).  The sliding speed of a point
under the spinning disc is the spindle's angular speed times its radius rho from the disc axis (the feed,
at most 50 mm/s against some 20,000 mm/s at the rim, is neglected).

A workpiece point q is under disc point P = q + g z_d, with gap g = (o_d - q) . z_d and radius
rho = |(q - o_d) projected on the disc plane|; it is ground while rho <= R_d and h - g > 0.  So the depth rate
at any surface point follows from the tool pose and h alone: this is how the footprint and the removal-rate
matrix are computed, on the true positions of the workpiece points.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..errors import InputError
from ..params import ProcessParams
from .contact import Contact, DiscGrid, GapSurface, Plane, ToolFrames, plane_frames, solve_contact, tool_frames


def preston_rate(pressure_mpa: np.ndarray, speed_mm_s: np.ndarray, params: ProcessParams) -> np.ndarray:
    """Depth rate K p v [um/s] for pressure [MPa] and sliding speed [mm/s]."""
    return params.preston_k * np.asarray(pressure_mpa) * np.asarray(speed_mm_s)


def disc_coordinates(points: np.ndarray, frames: ToolFrames) -> tuple[np.ndarray, np.ndarray]:
    """For world points (k, 3) [mm]: gap to the disc plane along z_d (k,) [mm] and radius rho (k,) [mm]."""
    rel = np.asarray(points, float) - frames.disc_centre
    gap = -(rel @ frames.axis)
    inplane = rel @ frames.d_axes[:, :2]
    return gap, np.hypot(inplane[:, 0], inplane[:, 1])


def rate_at(points: np.ndarray, frames: ToolFrames, h_mm: float, params: ProcessParams) -> np.ndarray:
    """Depth rate (k,) [um/s] at world surface points (k, 3) [mm] with the tool at ``frames``, approach h."""
    gap, rho = disc_coordinates(points, frames)
    pen = np.maximum(h_mm - gap, 0.0)
    p = params.stiffness_mpa * (pen / params.pad_thickness_mm) ** params.beta
    v = params.spindle_rad_s * rho
    return np.where(rho <= params.disc_radius_mm, preston_rate(p, v, params), 0.0)


_GAUSS_U, _GAUSS_W = np.polynomial.legendre.leggauss(3)


def swept_rate(points: np.ndarray, frames: ToolFrames, h_mm: float, params: ProcessParams,
               length_mm: float) -> np.ndarray:
    """Mean depth rate (k,) [um/s] at world surface points (k, 3) [mm] while the pose ``frames`` (approach h)
    sweeps ``length_mm`` along x_c, from -length/2 to +length/2 about it.

    A point is ground while it lies under the disc (rho <= R_d) and pressed (gap < h).  Along the sweep the
    gap is linear and rho^2 quadratic in the offset, so the part of the sweep where both hold is found
    exactly; the rate, smooth there, is integrated by 3-point Gauss-Legendre.  (Point samples of
    :func:`rate_at` along the sweep miss the jump of the rate where the rim passes the point.)
    """
    pts = np.asarray(points, float)
    if not length_mm > 0:
        return rate_at(pts, frames, h_mm, params)
    x = frames.c_axes[:, 0]
    rel = pts - frames.disc_centre
    gap0 = -(rel @ frames.axis)
    q0 = rel @ frames.d_axes[:, :2]                      # in-plane offset at zero sweep
    e = x @ frames.d_axes[:, :2]                         # its change per mm of sweep is -e
    gz = -(x @ frames.axis)                              # the gap's change per mm of sweep is -gz
    half = 0.5 * float(length_mm)
    lo, hi = np.full(len(pts), -half), np.full(len(pts), half)
    # under the disc: |q0 - t e|^2 <= R^2
    ee = float(e @ e)
    qe = q0 @ e
    c = np.einsum("ij,ij->i", q0, q0) - params.disc_radius_mm ** 2
    if ee > 1e-12:
        disc = qe ** 2 - ee * c
        root = np.sqrt(np.maximum(disc, 0.0))
        lo = np.maximum(lo, (qe - root) / ee)
        hi = np.where(disc >= 0, np.minimum(hi, (qe + root) / ee), lo)
    else:
        hi = np.where(c <= 0, hi, lo)
    # pressed: h - (gap0 - t gz) > 0
    slack = h_mm - gap0
    if abs(gz) > 1e-12:
        t0 = -slack / gz
        lo = np.where(gz > 0, np.maximum(lo, t0), lo)
        hi = np.where(gz < 0, np.minimum(hi, t0), hi)
    else:
        hi = np.where(slack > 0, hi, lo)
    span = np.maximum(hi - lo, 0.0)
    mid = 0.5 * (lo + hi)
    total = np.zeros(len(pts))
    for u, w in zip(_GAUSS_U, _GAUSS_W):
        t = mid + 0.5 * span * u
        pen = np.maximum(slack + t * gz, 0.0)
        q = q0 - t[:, None] * e
        rho = np.hypot(q[:, 0], q[:, 1])
        p = params.stiffness_mpa * (pen / params.pad_thickness_mm) ** params.beta
        total += 0.5 * w * preston_rate(p, params.spindle_rad_s * rho, params)
    return total * span / float(length_mm)


def patch_reach_mm(h_mm, params: ProcessParams):
    """How far from the disc centre [mm] a ground point can be: under the disc (rho <= R_d) and pressed
    (gap < h); a point above the disc plane (gap < 0, the pad squeezed by more than h) counts up to the pad's
    thickness.  On a curved face the patch can lie far from the contact point; this bound holds anyway."""
    return np.sqrt(params.disc_radius_mm ** 2 + (np.maximum(h_mm, 0.0) + params.pad_thickness_mm) ** 2)


@dataclass(frozen=True)
class Footprint:
    """The depth rate around one tool position, on a grid in the tangent plane of {c}.

    Attributes
    ----------
    u_mm : (nu,) float [mm]   offsets along the feed (x_c)
    v_mm : (nv,) float [mm]   offsets across the feed (y_c)
    rate_um_s : (nu, nv) float [um/s]
    """

    u_mm: np.ndarray
    v_mm: np.ndarray
    rate_um_s: np.ndarray

    def pass_profile(self, feed_mm_s: float) -> np.ndarray:
        """Cross-feed depth (nv,) [um] left by one straight pass at constant feed [mm/s]."""
        if not feed_mm_s > 0:
            raise InputError(f"feed = {feed_mm_s!r} mm/s: expected a positive feed")
        # Cell averages: the midpoint sum is the integral of the cell-averaged rate.
        return self.rate_um_s.sum(axis=0) * (self.u_mm[1] - self.u_mm[0]) / feed_mm_s

    def extent(self, threshold_um_s: float = 0.0) -> tuple[float, float]:
        """(length along feed, width across feed) [mm] of the region with rate > threshold.

        Cells partly in contact count by the share of their area in contact (``rate / full rate`` is not
        known, so the share is estimated from the cells' count: accurate to about one grid spacing).
        """
        mask = self.rate_um_s > threshold_um_s
        if not mask.any():
            return 0.0, 0.0
        us = self.u_mm[mask.any(axis=1)]
        vs = self.v_mm[mask.any(axis=0)]
        return float(us.max() - us.min()), float(vs.max() - vs.min())

    def casadi(self, name: str = "footprint") -> ca.Function:
        """A cubic B-spline interpolant rate(u, v) [um/s] with exact gradient and Hessian (CasADi)."""
        data = np.asarray(self.rate_um_s, float).ravel(order="F")
        return ca.interpolant(name, "bspline", [self.u_mm.tolist(), self.v_mm.tolist()], data.tolist())


def footprint(contact: Contact, params: ProcessParams, spacing_mm: float = 0.25,
              surface: GapSurface | None = None, oversample: int = 4, search_mm: float = 0.5) -> Footprint:
    """The footprint of ``contact``: cell-averaged depth rate on a grid of the given spacing [mm].

    Each grid value is the mean over ``oversample`` x ``oversample`` points of its cell, so that the jump of
    the rate at the disc's rim is averaged, not aliased (a pass profile summed from the grid is then free of
    the staircase that point samples give).  Points of the tangent plane of {c} are projected along -z_c
    onto ``surface`` (default: the tangent plane itself, exact for a plane) before the rate is evaluated.

    A grid finer than ``search_mm`` [mm] is evaluated in two steps: cells of ``search_mm`` (the same
    oversampling) find where the rate is positive, and only the fine cells within one such cell of them are
    evaluated; the others are 0.  So a contact area that falls between the search samples (narrower than
    ``search_mm / oversample`` both along and across the feed) is left out; ``search_mm = 0`` evaluates every
    fine cell.  The grid spans u in [-2 R_d, 0], v in [-R_d, R_d] (the disc's shadow on the tangent plane in the
    paper's pose), widened to the shadow where the tilt azimuth puts the disc beside the pass.
    """
    if not spacing_mm > 0 or oversample < 1 or not search_mm >= 0:
        raise InputError(f"footprint spacing = {spacing_mm!r} mm, oversample = {oversample!r}, search = "
                         f"{search_mm!r} mm: expected spacing > 0, oversample >= 1 and search >= 0")
    (u0, u1), (v0, v1) = _shadow(contact.frames, params.disc_radius_mm)
    u = np.arange(u0, u1 + spacing_mm + 1e-9, spacing_mm)
    v = np.linspace(v0, v1, int(np.ceil((v1 - v0) / spacing_mm)) + 1)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    rate = np.zeros(uu.shape)
    todo = np.ones(uu.shape, bool)
    if search_mm > spacing_mm:
        from scipy.ndimage import binary_dilation
        us = np.arange(u0, u1 + search_mm + 1e-9, search_mm)
        vs = np.linspace(v0, v1, int(np.ceil((v1 - v0) / search_mm)) + 1)
        hit = _cell_rates(contact, params, *np.meshgrid(us, vs, indexing="ij"), search_mm, oversample,
                          surface) > 0
        near = binary_dilation(hit, np.ones((3, 3), bool))
        iu = np.clip(np.rint((uu - us[0]) / search_mm).astype(int), 0, len(us) - 1)
        iv = np.clip(np.rint((vv - vs[0]) / (vs[1] - vs[0])).astype(int), 0, len(vs) - 1)
        todo = near[iu, iv]
    if todo.any():
        rate[todo] = _cell_rates(contact, params, uu[todo], vv[todo], spacing_mm, oversample, surface)
    return Footprint(u, v, rate)


@lru_cache(maxsize=16)
def plane_footprint_length_mm(params: ProcessParams) -> float:
    """The length [mm] along the feed of the footprint on a plane in the paper's pose (the tilted disc's patch
    behind its contact edge): 6.75 mm for the default process."""
    plane = Plane(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    return footprint(solve_contact(plane_frames(params), plane, params), params).extent()[0]


def _shadow(frames: ToolFrames, radius_mm: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """((u0, u1), (v0, v1)) [mm]: the range in {c} of the footprint grid, [-2 R, 0] x [-R, R] widened to hold
    the disc's shadow (its bottom face projected along z_c), each end a whole number of R / 2 [mm]."""
    centre = frames.to_c(frames.disc_centre[None])[0]
    z_d = frames.d_axes[:, 2] @ frames.c_axes                   # the disc axis in {c}
    half = radius_mm * np.sqrt(np.clip(1.0 - z_d[:2] ** 2, 0.0, 1.0))
    step = radius_mm / 2
    lo = np.minimum([-2 * radius_mm, -radius_mm], np.floor((centre[:2] - half) / step + 1e-9) * step)
    hi = np.maximum([0.0, radius_mm], np.ceil((centre[:2] + half) / step - 1e-9) * step)
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def _cell_rates(contact: Contact, params: ProcessParams, uc: np.ndarray, vc: np.ndarray, spacing_mm: float,
                oversample: int, surface: GapSurface | None) -> np.ndarray:
    """The depth rate [um/s] averaged over square cells of side ``spacing_mm`` [mm] centred at (uc, vc) in the
    tangent plane of {c} (any shape; the result has it): ``oversample`` x ``oversample`` points a cell, in one
    batch of rays onto ``surface``."""
    sub = ((np.arange(oversample) + 0.5) / oversample - 0.5) * spacing_mm
    su, sv = np.meshgrid(sub, sub, indexing="ij")
    uc, vc = np.asarray(uc, float), np.asarray(vc, float)
    U = uc.ravel()[:, None] + su.ravel()[None, :]
    V = vc.ravel()[:, None] + sv.ravel()[None, :]
    world = contact.frames.from_c(np.column_stack([U.ravel(), V.ravel(), np.zeros(U.size)]))
    if surface is not None:
        down = -contact.frames.c_axes[:, 2]
        t = surface.distances(world, down)
        world = world + np.where(np.isfinite(t), t, np.nan)[:, None] * down
    r = np.nan_to_num(rate_at(world, contact.frames, contact.h_mm, params), nan=0.0)
    return r.reshape(U.shape).mean(axis=1).reshape(uc.shape)


def removal_matrix(frames: list[ToolFrames], h_mm: np.ndarray, points: np.ndarray, params: ProcessParams,
                   substeps: int = 4, sweep_mm: float | np.ndarray | None = None) -> sp.csr_matrix:
    """The removal-rate matrix w (n, m) [um/s]: rate at workpiece point j while the tool dwells at path point i.

    frames : n tool poses; h_mm : (n,) their approaches; points : (m, 3) [mm] workpiece points on the surface.
    The dwell at point i is spent sweeping the path from s_i - ds/2 to s_i + ds/2, so w_ij is the mean rate
    over ``substeps`` poses spread over that interval along x_c (the pose translated; 1 = the point alone).
    With ``sweep_mm`` (a length [mm] per pose, or one for all), the dwell sweeps that length instead and the
    mean is exact (:func:`swept_rate`; ``substeps`` unused).  Either way the jump of the rate at the disc's rim
    is integrated instead of sampled.  Sparse: only points within reach of the disc are evaluated.
    """
    if substeps < 1:
        raise InputError(f"substeps = {substeps!r}: expected a whole number >= 1")
    pts = np.asarray(points, float)
    h = np.broadcast_to(np.asarray(h_mm, float), (len(frames),))
    sweep = None if sweep_mm is None else np.broadcast_to(np.asarray(sweep_mm, float), (len(frames),))
    offsets = ((np.arange(substeps) + 0.5) / substeps - 0.5) * params.ds_mm if substeps > 1 else np.zeros(1)
    tree = cKDTree(pts)
    rows, cols, vals = [], [], []
    for i, fr in enumerate(frames):
        extra = 0.5 * (params.ds_mm if sweep is None else sweep[i])
        idx = np.asarray(tree.query_ball_point(fr.disc_centre, patch_reach_mm(float(h[i]), params) + extra + 1e-6),
                         dtype=int)
        if idx.size == 0:
            continue
        if sweep is not None:
            r = swept_rate(pts[idx], fr, float(h[i]), params, sweep[i])
        else:
            r = np.zeros(idx.size)
            for off in offsets:
                r += rate_at(pts[idx], fr.translated(off * fr.c_axes[:, 0]), float(h[i]), params)
            r /= len(offsets)
        nz = r > 0
        rows.append(np.full(nz.sum(), i))
        cols.append(idx[nz])
        vals.append(r[nz])
    if rows:
        rows_a, cols_a, vals_a = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    else:
        rows_a = cols_a = np.zeros(0, int)
        vals_a = np.zeros(0)
    return sp.csr_matrix((vals_a, (rows_a, cols_a)), shape=(len(frames), len(pts)))


def depth_map(w: sp.spmatrix, dwell_s: np.ndarray) -> np.ndarray:
    """Depth (m,) [um] left at the workpiece points by dwell times (n,) [s]: w^T dt."""
    dt = np.asarray(dwell_s, float)
    if dt.shape != (w.shape[0],):
        raise InputError(f"dwell has shape {dt.shape}, expected ({w.shape[0]},) for this removal matrix")
    return np.asarray(w.T @ dt).ravel()


def to_casadi_sparse(w: sp.spmatrix) -> ca.DM:
    """A scipy sparse matrix as a structurally sparse casadi.DM (no explicit zeros)."""
    csc = sp.csc_matrix(w)
    csc.eliminate_zeros()
    csc.sort_indices()
    sparsity = ca.Sparsity(csc.shape[0], csc.shape[1], csc.indptr.tolist(), csc.indices.tolist())
    return ca.DM(sparsity, csc.data.tolist())


def path_frames(path_mm: np.ndarray, normals: np.ndarray, params: ProcessParams) -> list[ToolFrames]:
    """Tool frames along a polyline path (n, 3) [mm] with outward surface normals (n, 3), feeding forwards."""
    path = np.asarray(path_mm, float)
    if path.ndim != 2 or path.shape[1] != 3 or len(path) < 2:
        raise InputError(f"path of shape {path.shape}: expected (n >= 2, 3) points in mm")
    feed = np.gradient(path, axis=0)
    return [tool_frames(p, nrm, f, params) for p, nrm, f in zip(path, np.asarray(normals, float), feed)]


def path_removal_matrix(path_mm: np.ndarray, normals: np.ndarray, surface: GapSurface, points: np.ndarray,
                        params: ProcessParams, grid: DiscGrid = DiscGrid(), substeps: int = 4
                        ) -> tuple[list[ToolFrames], np.ndarray, sp.csr_matrix]:
    """Frames, approach h (n,) [mm] under ``params.force_n`` at every path point, and the removal matrix to
    the workpiece points (m, 3) [mm] on ``surface``: the contact is solved on the surface at each point."""
    frames = path_frames(path_mm, normals, params)
    h = np.array([solve_contact(fr, surface, params, grid).h_mm for fr in frames])
    return frames, h, removal_matrix(frames, h, points, params, substeps)
