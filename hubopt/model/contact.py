"""The disc-tool contact model (paper Eq. 1-3): frames, disc elements, gaps, F(h), h(F), pressure.

Frames (paper Fig. 1), all given in the world frame {w}:

* {c}: origin at the contact point c at zero force; ``z_c`` the outward surface normal n at c; ``x_c`` the unit
  vector in the tangent plane whose projection on the x_w-y_w plane is the feed direction P_f; ``y_c = z_c x x_c``.
* {d}: the disc frame, origin at the centre of the disc's bottom face, ``z_d`` the disc axis; {d} is {c}
  rotated by the tilt omega about ``y_c`` and placed so that the rim touches c, with ``x_d`` pointing at c:
  ``x_d = cos(w) x_c - sin(w) z_c``, ``z_d = sin(w) x_c + cos(w) z_c``, centre ``o_d = c - R_d x_d``.
  With a tilt azimuth a (the disc tilted about another axis of the tangent plane), ``x_c`` in these is replaced
  by the tilt direction ``t = cos(a) x_c + sin(a) y_c``: a = 0 is the paper's pose (the disc's body behind
  the contact point along the feed), a = +-pi/2 puts it beside the pass, to the right or the left of the
  feed (:func:`tilt_direction`).  {c} stays the feed's frame, so the footprint is still swept along ``x_c``.

The disc's bottom face is cut into N = rings x sectors polar area elements dS_i.  The *gap* g_i >= 0 is the
distance along ``-z_d`` from element i to the workpiece at zero force (the paper's h_i^0 = -g_i).  After the
tool approaches by h along its axis the element's penetration is h - g_i and

    F(h) = sum_i W_i max(0, h - g_i)^beta,   W_i = E dS_i / H^beta,   p_i = E (max(0, h - g_i) / H)^beta.

Smooth treatment of max(0, x)^beta: with beta < 1 the slope of x^beta is infinite at x = 0+, which gives
infinite derivatives at the rim of the contact patch.  The symbolic (CasADi) model uses

    pos_eps(x) = (x + sqrt(x^2 + eps^2)) / 2,

whose derivatives stay bounded; ``eps`` is ``SMOOTHING_MM`` (1e-4 mm, a tenth of a micrometre of pad
compression).  Elements out of contact then carry a tiny force, pos_eps(x) ~ eps^2 / (4 |x|);
``tests/test_contact.py`` measures how far this moves F and the footprint (below 1e-4 relative at the paper's
parameters).  The numeric fast paths (numpy) use the exact max(0, x).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import casadi as ca
import numpy as np
from scipy.optimize import brentq

from ..errors import InputError, SolveError
from ..params import ProcessParams

log = logging.getLogger(__name__)

SMOOTHING_MM = 1e-4
"""eps of the smooth max(0, x) [mm] in the symbolic model."""

JUMP_MM = 0.01
"""Along a sequence of poses, h is interpolated between two solved poses only where they differ by at most
this [mm]; elsewhere every pose between them is solved.  h jumps where a pass lands with its disc over a
window (from under 2 mm to over 20 mm between neighbouring poses): a pose interpolated across such a jump
would take an h that no pose has."""

RAY_BACKOFF_MM = 50.0
"""Rays for gaps start this far behind the disc along +z_d, so that a disc already cutting into a concave
surface at zero force gets a negative gap rather than a miss [mm]."""


def _unit(v: np.ndarray, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(3)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n < 1e-12:
        raise InputError(f"{what} = {v.tolist()} is not a usable direction (zero, inf or nan)")
    return v / n


@dataclass(frozen=True)
class ToolFrames:
    """The frames {c} and {d} of one tool pose, in world coordinates [mm].

    Attributes
    ----------
    contact : (3,) float [mm]     the contact point c at zero force
    c_axes : (3, 3) float         columns x_c, y_c, z_c
    d_axes : (3, 3) float         columns x_d, y_d, z_d
    disc_centre : (3,) float [mm] the centre o_d of the disc's bottom face
    """

    contact: np.ndarray
    c_axes: np.ndarray
    d_axes: np.ndarray
    disc_centre: np.ndarray

    @property
    def axis(self) -> np.ndarray:
        """The disc axis z_d (unit, pointing away from the workpiece)."""
        return self.d_axes[:, 2]

    def to_c(self, points: np.ndarray) -> np.ndarray:
        """World points (k, 3) [mm] -> coordinates in {c} (k, 3) [mm]."""
        return (np.asarray(points, float) - self.contact) @ self.c_axes

    def translated(self, offset_mm: np.ndarray) -> "ToolFrames":
        """The same pose moved by ``offset_mm`` (3,) [mm]."""
        off = np.asarray(offset_mm, float)
        return ToolFrames(self.contact + off, self.c_axes, self.d_axes, self.disc_centre + off)

    def from_c(self, local: np.ndarray) -> np.ndarray:
        """Coordinates in {c} (k, 3) [mm] -> world points (k, 3) [mm]."""
        return self.contact + np.asarray(local, float) @ self.c_axes.T


def tool_axes(contact: np.ndarray, normal: np.ndarray, feed: np.ndarray, params: ProcessParams,
              azimuth_rad: float | np.ndarray = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The axes of {c} and {d} of k poses: contact points, outward surface normals and feed directions (k, 3)
    -> c_axes (k, 3, 3) and d_axes (k, 3, 3) (columns x, y, z) and the disc centres (k, 3) [mm].

    ``x_c`` is the tangent vector whose projection on the x_w-y_w plane is the horizontal part of ``feed``
    (the paper's definition); where the normal is horizontal that projection is undefined and ``x_c`` is the
    orthogonal projection of ``feed`` on the tangent plane.  azimuth_rad (scalar or (k,)) [rad]: the disc's
    tilt direction from ``x_c`` towards ``y_c`` (0: the paper's pose; see the module).
    """
    c = np.asarray(contact, float).reshape(-1, 3)
    z_c = _units(normal, "surface normal")
    x_c = _feed_axis(z_c, feed)
    y_c = np.cross(z_c, x_c)
    t = _turned(x_c, y_c, azimuth_rad)
    w = params.tilt_rad
    x_d = np.cos(w) * t - np.sin(w) * z_c
    z_d = np.sin(w) * t + np.cos(w) * z_c
    y_d = np.cross(z_d, x_d)
    return (np.stack([x_c, y_c, z_c], axis=2), np.stack([x_d, y_d, z_d], axis=2),
            c - params.disc_radius_mm * x_d)


def _feed_axis(z_c: np.ndarray, feed: np.ndarray) -> np.ndarray:
    """``x_c`` (k, 3) for unit normals z_c (k, 3) and feed directions (k, 3) (see :func:`tool_axes`)."""
    f = np.asarray(feed, float).reshape(-1, 3)
    f_h = f * np.array([1.0, 1.0, 0.0])
    plain = (np.abs(z_c[:, 2]) > 1e-9) & (np.linalg.norm(f_h, axis=1) > 1e-12)
    # x_c = f_h + lam e_z with x_c . n = 0; else the projection of the feed on the tangent plane.
    lam = -np.einsum("ij,ij->i", f_h, z_c) / np.where(plain, z_c[:, 2], 1.0)
    x_c = np.where(plain[:, None], f_h + lam[:, None] * np.array([0.0, 0.0, 1.0]),
                   f - np.einsum("ij,ij->i", f, z_c)[:, None] * z_c)
    return _units(x_c, "feed direction projected on the tangent plane")


def tilt_direction(normal: np.ndarray, feed: np.ndarray, azimuth_rad: float | np.ndarray) -> np.ndarray:
    """The disc's tilt directions t (k, 3) (unit, in the tangent plane, from the disc's centre towards its contact
    edge) for outward normals and feed directions (k, 3) and the tilt azimuth [rad] (scalar or (k,)): the
    ``x_c`` of :func:`tool_axes` turned by the azimuth towards ``y_c``.  The pose of tilt azimuth a about
    ``feed`` is the pose of azimuth 0 about t: a tool posed with t as its feed is that pose."""
    z_c = _units(normal, "surface normal")
    x_c = _feed_axis(z_c, feed)
    return _turned(x_c, np.cross(z_c, x_c), azimuth_rad)


def _turned(x_c: np.ndarray, y_c: np.ndarray, azimuth_rad: float | np.ndarray) -> np.ndarray:
    """The tilt directions t = cos a x_c + sin a y_c (k, 3) for the axes x_c, y_c (k, 3) and the azimuth a [rad]
    (scalar or (k,)); x_c itself where every a is 0."""
    a = np.asarray(azimuth_rad, float).reshape(-1, 1)
    return x_c if not np.any(a) else np.cos(a) * x_c + np.sin(a) * y_c


def _units(v: np.ndarray, what: str) -> np.ndarray:
    """Rows (k, 3) scaled to unit length; InputError naming the first that has no direction."""
    v = np.asarray(v, dtype=float).reshape(-1, 3)
    n = np.linalg.norm(v, axis=1)
    bad = ~np.isfinite(n) | (n < 1e-12)
    if bad.any():
        raise InputError(f"{what} = {v[np.flatnonzero(bad)[0]].tolist()} is not a usable direction (zero, inf or nan)")
    return v / n[:, None]


def tool_frames(contact: np.ndarray, normal: np.ndarray, feed: np.ndarray, params: ProcessParams,
                azimuth_rad: float = 0.0) -> ToolFrames:
    """The frames {c} and {d} for a contact point, its outward surface normal and a feed direction (each (3,))
    and the disc's tilt azimuth [rad] (see :func:`tool_axes`)."""
    c_axes, d_axes, centre = tool_axes(contact, normal, feed, params, azimuth_rad)
    return ToolFrames(np.asarray(contact, float).reshape(3), c_axes[0], d_axes[0], centre[0])


def plane_frames(params: ProcessParams, azimuth_rad: float = 0.0) -> ToolFrames:
    """The frames for a contact at the origin of the plane z = 0, feeding along +x, the disc tilted at
    ``azimuth_rad`` [rad] (see :func:`tool_axes`)."""
    return tool_frames(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), params, azimuth_rad)


@dataclass(frozen=True)
class DiscGrid:
    """Polar discretisation of the disc's bottom face: ``rings`` x ``sectors`` midpoint elements (N = product)."""

    rings: int = 60
    sectors: int = 360

    def __post_init__(self) -> None:
        for name in ("rings", "sectors"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"DiscGrid.{name} = {v!r}: expected a whole number >= 1")

    def elements(self, radius_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Element centres and areas: rho (N,) [mm], theta (N,) [rad] from x_d, area (N,) [mm^2]."""
        d_rho = radius_mm / self.rings
        d_th = 2.0 * np.pi / self.sectors
        rho = (np.arange(self.rings) + 0.5) * d_rho
        th = (np.arange(self.sectors) + 0.5) * d_th - np.pi
        R, T = np.meshgrid(rho, th, indexing="ij")
        return R.ravel(), T.ravel(), (R * d_rho * d_th).ravel()


class GapSurface(Protocol):
    """A workpiece surface that answers: how far along ``direction`` from each origin is the surface?"""

    def distances(self, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """origins (k, 3) [mm], direction (3,) unit -> distance (k,) [mm], inf where the ray misses."""
        ...


@dataclass(frozen=True)
class Plane:
    """The plane through ``point`` [mm] with unit ``normal``."""

    point: np.ndarray
    normal: np.ndarray

    def distances(self, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
        n = _unit(self.normal, "plane normal")
        denom = np.broadcast_to(np.asarray(direction, float) @ n, (len(origins),))
        ok = np.abs(denom) >= 1e-12
        return np.where(ok, ((np.asarray(self.point, float) - origins) @ n) / np.where(ok, denom, 1.0), np.inf)


@dataclass(frozen=True)
class Quadric:
    """The local quadric z = x^T Q x / 2 in a frame at ``origin`` with columns ``axes`` (x, y, z = normal).

    ``hessian`` (2, 2) [1/mm] is Q; its eigenvalues are the principal curvatures, positive where the surface
    bends towards +z (concave seen from the tool), negative where it falls away (convex).
    """

    origin: np.ndarray
    axes: np.ndarray
    hessian: np.ndarray

    @property
    def principal_curvatures(self) -> np.ndarray:
        """(2,) [1/mm], ascending."""
        return np.linalg.eigvalsh(np.asarray(self.hessian, float))

    def distances(self, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
        Q = np.asarray(self.hessian, float)
        P = (np.asarray(origins, float) - self.origin) @ self.axes
        u = np.asarray(direction, float) @ self.axes
        Pxy, uxy = P[:, :2], u[:2]
        a = -0.5 * uxy @ Q @ uxy
        b = u[2] - Pxy @ (Q @ uxy)
        c = P[:, 2] - 0.5 * np.einsum("ki,ij,kj->k", Pxy, Q, Pxy)
        if abs(a) < 1e-15:
            return np.where(np.abs(b) > 1e-15, -c / np.where(b == 0, 1.0, b), np.inf)
        disc = b * b - 4 * a * c
        out = np.full(len(P), np.inf)
        ok = disc >= 0
        sq = np.sqrt(np.where(ok, disc, 0.0))
        t1 = (-b - sq) / (2 * a)
        t2 = (-b + sq) / (2 * a)
        lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
        # First crossing beyond the back-off window (gaps can be slightly negative).
        first = np.where(lo > -RAY_BACKOFF_MM, lo, np.where(hi > -RAY_BACKOFF_MM, hi, np.inf))
        out[ok] = first[ok]
        return out


def fit_quadric(points: np.ndarray, origin: np.ndarray, normal: np.ndarray, x_dir: np.ndarray | None = None
                ) -> Quadric:
    """Least-squares quadric z = a + b.x + x^T Q x / 2 of surface points around ``origin`` (normal = z).

    points : (k, 3) [mm], k >= 6, around the origin; the linear terms absorb a slightly wrong normal.
    """
    pts = np.asarray(points, float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 6:
        raise InputError(f"fit_quadric needs at least 6 points of shape (k, 3), got {pts.shape}")
    z = _unit(normal, "quadric normal")
    x = np.array([1.0, 0.0, 0.0]) if x_dir is None else np.asarray(x_dir, float)
    x = x - (x @ z) * z
    if np.linalg.norm(x) < 1e-9:
        x = np.array([0.0, 1.0, 0.0]) - z[1] * z
    x = _unit(x, "quadric x direction")
    axes = np.column_stack([x, np.cross(z, x), z])
    L = (pts - origin) @ axes
    X, Y, Z = L[:, 0], L[:, 1], L[:, 2]
    A = np.column_stack([np.ones_like(X), X, Y, 0.5 * X * X, X * Y, 0.5 * Y * Y])
    coef, *_ = np.linalg.lstsq(A, Z, rcond=None)
    Q = np.array([[coef[3], coef[4]], [coef[4], coef[5]]])
    return Quadric(np.asarray(origin, float), axes, Q)


@dataclass(frozen=True)
class MeshSurface:
    """A triangle mesh (trimesh.Trimesh) in mm; gaps by ray casting (embree when installed), each ray from
    ``backoff_mm`` behind its origin: for the whole part, the pad's thickness (what lies higher than the pad's
    top is not pressed on but struck, a matter for :mod:`hubopt.geometry.clearance`); for the face alone, far
    enough to find it from anywhere near it."""

    mesh: object
    backoff_mm: float = RAY_BACKOFF_MM

    @cached_property
    def _planes(self) -> tuple[np.ndarray, np.ndarray]:
        """(first vertex, unit normal) (m, 3) of every triangle, read once: trimesh hashes the whole mesh to
        check its cache on every ``face_normals`` access (5 s of the default hub's spacing stage)."""
        m = self.mesh
        return np.asarray(m.vertices[m.faces[:, 0]], float), np.asarray(m.face_normals, float)

    def distances(self, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """Distances along ``direction`` (3,), or one direction per origin (k, 3), to the first hit [mm]."""
        o = np.asarray(origins, float)
        d = np.broadcast_to(np.asarray(direction, float), o.shape)
        o = o - self.backoff_mm * d
        # The first hit only: from 50 mm behind, it is the nearest one (on 2e5 random rays over the default face,
        # identical to the least of all hits, and 3.2 times faster).
        tri, idx_ray = self.mesh.ray.intersects_id(o, np.ascontiguousarray(d), multiple_hits=False)[:2]
        out = np.full(len(o), np.inf)
        if len(idx_ray):
            # Embree hits are float32: recompute each hit on its triangle's plane in float64.
            v0, n = self._planes[0][tri], self._planes[1][tri]
            t = np.einsum("ij,ij->i", v0 - o[idx_ray], n) / np.einsum("ij,ij->i", n, d[idx_ray])
            np.minimum.at(out, idx_ray, np.where(t > 0, t, np.inf))
        return out - self.backoff_mm


def element_points(frames: ToolFrames, params: ProcessParams, grid: DiscGrid
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """World positions (N, 3) [mm] of the disc elements, with rho (N,), theta (N,) and area (N,)."""
    rho, th, area = grid.elements(params.disc_radius_mm)
    local = np.column_stack([rho * np.cos(th), rho * np.sin(th), np.zeros_like(rho)])
    return frames.disc_centre + local @ frames.d_axes.T, rho, th, area


def element_gaps(frames: ToolFrames, surface: GapSurface, params: ProcessParams, grid: DiscGrid
                 ) -> np.ndarray:
    """The gap g_i (N,) [mm] along -z_d from each disc element to ``surface`` at zero force (inf: no surface)."""
    pts, *_ = element_points(frames, params, grid)
    return surface.distances(pts, -frames.axis)


def element_weights(area_mm2: np.ndarray, params: ProcessParams) -> np.ndarray:
    """W_i = E dS_i / H^beta (N,) [N / mm^beta]."""
    return params.stiffness_mpa * area_mm2 / params.pad_thickness_mm ** params.beta


# ---------------------------------------------------------------- exact numeric model (numpy)

def force_exact(h_mm: float | np.ndarray, gaps_mm: np.ndarray, weights: np.ndarray, beta: float) -> np.ndarray:
    """F(h) [N] with the exact max(0, h - g)^beta, for a scalar or array of approaches h [mm]."""
    h = np.atleast_1d(np.asarray(h_mm, float))
    pen = np.maximum(h[:, None] - gaps_mm[None, :], 0.0)
    out = (pen ** beta) @ weights
    return out if np.ndim(h_mm) else float(out[0])


def pressure_exact(h_mm: float, gaps_mm: np.ndarray, params: ProcessParams) -> np.ndarray:
    """p_i = E (max(0, h - g_i) / H)^beta (N,) [MPa]."""
    pen = np.maximum(h_mm - gaps_mm, 0.0)
    return params.stiffness_mpa * (pen / params.pad_thickness_mm) ** params.beta


def solve_h(force_n: float, gaps_mm: np.ndarray, weights: np.ndarray, beta: float,
            force_fn=None, tol_n: float = 1e-12) -> float:
    """h(F) [mm]: the approach at which F(h) = ``force_n``, by bracketing and Brent's method.

    ``force_fn(h)`` defaults to the exact model; F(h) is increasing, so the root is unique.
    """
    if not force_n > 0:
        raise InputError(f"force = {force_n!r} N: expected a positive force")
    fn = force_fn or (lambda h: force_exact(h, gaps_mm, weights, beta))
    finite = gaps_mm[np.isfinite(gaps_mm)]
    if finite.size == 0:
        raise InputError("no disc element faces the surface: the tool cannot touch it at this pose")
    lo = float(finite.min())
    hi = lo + 1.0
    while fn(hi) < force_n:
        hi = lo + 2.0 * (hi - lo)
        if hi - lo > 1e4:
            raise SolveError(f"no approach below 1e4 mm gives {force_n} N", "bracket failed")
    return float(brentq(lambda h: fn(h) - force_n, lo, hi, xtol=1e-14, rtol=1e-15, maxiter=200))


# ---------------------------------------------------------------- symbolic model (CasADi)

def pos_smooth(x, eps: float = SMOOTHING_MM):
    """Smooth max(0, x) with bounded derivatives: (x + sqrt(x^2 + eps^2)) / 2 (CasADi or numpy)."""
    sqrt = ca.sqrt if isinstance(x, (ca.SX, ca.MX, ca.DM)) else np.sqrt
    return 0.5 * (x + sqrt(x * x + eps * eps))


def force_function(gaps_mm: np.ndarray, weights: np.ndarray, beta: float, eps: float = SMOOTHING_MM
                   ) -> ca.Function:
    """The CasADi Function F(h) [N] of the smooth model, h [mm] scalar."""
    keep = np.isfinite(gaps_mm)
    g = ca.DM(gaps_mm[keep])
    w = ca.DM(weights[keep])
    h = ca.MX.sym("h")
    F = ca.dot(w, pos_smooth(h - g, eps) ** beta)
    return ca.Function("F_of_h", [h], [F], ["h_mm"], ["F_n"])


def approach_function(gaps_mm: np.ndarray, weights: np.ndarray, beta: float, eps: float = SMOOTHING_MM
                      ) -> ca.Function:
    """The CasADi Function h(h_guess, F) [mm]: a Newton rootfinder on F(h) - F with exact implicit derivatives.

    Give a guess from :func:`solve_h` (the safeguard: Newton alone can overshoot on F's kinks); dh/dF and
    higher derivatives come from the implicit function theorem.
    """
    Fh = force_function(gaps_mm, weights, beta, eps)
    h = ca.MX.sym("h")
    F = ca.MX.sym("F")
    res = ca.Function("res", [h, F], [Fh(h) - F])
    rf = ca.rootfinder("h_of_F", "newton", res, {"abstol": 1e-12, "max_iter": 100})
    return rf


# ---------------------------------------------------------------- the contact result

@dataclass(frozen=True)
class Contact:
    """The tool at one pose under force: approach h and the pressure over the disc.

    Attributes
    ----------
    frames : ToolFrames
    h_mm : float [mm]           the approach along -z_d from the zero-force pose
    force_n : float [N]         the force F(h) of the model at h
    rho_mm, theta_rad : (N,)    element centres in {d} (polar)
    area_mm2 : (N,) [mm^2]      element areas dS_i
    gaps_mm : (N,) [mm]         zero-force gaps g_i (inf: nothing under the element)
    pressure_mpa : (N,) [MPa]   p_i
    smooth : bool               whether F, h and p are of the smooth model
    """

    frames: ToolFrames
    h_mm: float
    force_n: float
    rho_mm: np.ndarray
    theta_rad: np.ndarray
    area_mm2: np.ndarray
    gaps_mm: np.ndarray
    pressure_mpa: np.ndarray
    smooth: bool

    @property
    def in_contact(self) -> np.ndarray:
        """(N,) bool: elements that press on the workpiece."""
        return self.h_mm - self.gaps_mm > 0

    @property
    def contact_area_mm2(self) -> float:
        return float(self.area_mm2[self.in_contact].sum())


def solve_contact(frames: ToolFrames, surface: GapSurface, params: ProcessParams, grid: DiscGrid = DiscGrid(),
                  force_n: float | None = None, smooth: bool = False) -> Contact:
    """Solve h(F) for the tool at ``frames`` on ``surface`` and give the pressure over the disc.

    ``force_n`` defaults to ``params.force_n``.  ``smooth=True`` uses the smooth model of the symbolic NLPs
    (solved by the CasADi Newton rootfinder, started from the exact root) instead of the exact one.
    """
    F = params.force_n if force_n is None else force_n
    _, rho, th, area = element_points(frames, params, grid)
    gaps = element_gaps(frames, surface, params, grid)
    W = element_weights(area, params)
    h = solve_h(F, gaps, W, params.beta)
    if smooth:
        rf = approach_function(gaps, W, params.beta)
        h = float(rf(h, F))
        keep = np.isfinite(gaps)
        pen = np.full(len(gaps), 0.0)
        pen[keep] = pos_smooth(h - gaps[keep])
        p = params.stiffness_mpa * (pen / params.pad_thickness_mm) ** params.beta
        F_at = float(force_function(gaps, W, params.beta)(h))
    else:
        p = pressure_exact(h, gaps, params)
        F_at = force_exact(h, gaps, W, params.beta)
    return Contact(frames, h, F_at, rho, th, area, gaps, p, smooth)


def _batched_gaps(frames: list[ToolFrames], surface: GapSurface, local: np.ndarray, batch: int):
    """Yield (first, gaps) for the poses in batches of ``batch``: the gaps (b, N) [mm] along -z_d of the disc
    elements at ``local`` (N, 3) [mm] in {d} of poses ``first``..``first + b - 1``, ray cast at once."""
    for s in range(0, len(frames), batch):
        fr = frames[s:s + batch]
        pts = np.concatenate([f.disc_centre + local @ f.d_axes.T for f in fr])
        dirs = np.repeat(np.array([-f.axis for f in fr]), len(local), axis=0)
        yield s, surface.distances(pts, dirs).reshape(len(fr), len(local))


def _disc_local(grid: DiscGrid, params: ProcessParams) -> tuple[np.ndarray, np.ndarray]:
    """The grid's disc elements in {d}: positions (N, 3) [mm] and weights W_i (N,) [N / mm^beta]."""
    rho, th, area = grid.elements(params.disc_radius_mm)
    return np.column_stack([rho * np.cos(th), rho * np.sin(th), np.zeros_like(rho)]), element_weights(area, params)


def approach_many(frames: list[ToolFrames], surface: GapSurface, params: ProcessParams,
                  grid: DiscGrid = DiscGrid(20, 90), force_n: float | np.ndarray | None = None,
                  batch: int = 256) -> np.ndarray:
    """h(F) (k,) [mm] for many poses: the disc elements of ``batch`` poses are ray cast at once.  With several
    forces ``force_n`` (f,) [N], h (k, f): each pose's gaps are cast once for all of them.

    The default grid (1,800 elements) puts h within 0.5 % of the 21,600-element default on the hub face.
    Where no element of ``grid`` finds the surface (a pose whose patch hangs almost wholly over a hole, the
    sliver in contact thinner than the grid), the pose is solved again on the default fine grid; where even
    that finds nothing, h is nan (the tool touches nothing there).
    """
    F = np.atleast_1d(np.asarray(params.force_n if force_n is None else force_n, float))
    local, W = _disc_local(grid, params)
    out = np.empty((len(frames), len(F)))
    for s, gaps in _batched_gaps(frames, surface, local, batch):
        for k, g in enumerate(gaps):
            w = W
            if not np.isfinite(g).any():
                fine = DiscGrid()
                g = element_gaps(frames[s + k], surface, params, fine)
                w = element_weights(fine.elements(params.disc_radius_mm)[2], params)
            out[s + k] = ([solve_h(f, g, w, params.beta) for f in F] if np.isfinite(g).any() else np.nan)
    return out if np.ndim(force_n) else out[:, 0]


def least_gaps(frames: list[ToolFrames], surface: GapSurface, params: ProcessParams,
               grid: DiscGrid = DiscGrid(20, 90), batch: int = 256) -> np.ndarray:
    """The least gap (k,) [mm] along -z_d from the unloaded pad to ``surface`` at each pose: how far the pad is
    clear of it (negative: pressed into it; inf: nothing below it), over ``grid``'s elements and as many points
    on the disc's rim (where the tilted pad is lowest)."""
    local, _ = _disc_local(grid, params)
    th = 2.0 * np.pi * np.arange(grid.sectors) / grid.sectors
    rim = params.disc_radius_mm * np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)])
    local = np.vstack([rim, local])
    out = np.empty(len(frames))
    for s, gaps in _batched_gaps(frames, surface, local, batch):
        out[s:s + len(gaps)] = gaps.min(axis=1)
    return out


def approach_at_least(frames: list[ToolFrames], surface: GapSurface, params: ProcessParams, h_mm: float,
                      grid: DiscGrid = DiscGrid(20, 90), batch: int = 256) -> np.ndarray:
    """(k,) bool: the approach h(F) at each pose is at least ``h_mm`` [mm], without solving for it: F(h) grows
    with h, so h(F) >= h_mm exactly where F(h_mm) <= F (the exact model, ``grid``'s elements).  False where no
    element finds the surface (the tool touches nothing)."""
    local, W = _disc_local(grid, params)
    out = np.zeros(len(frames), bool)
    for s, gaps in _batched_gaps(frames, surface, local, batch):
        force = (np.maximum(h_mm - gaps, 0.0) ** params.beta) @ W          # inf gaps: no element, no force
        out[s:s + len(gaps)] = np.isfinite(gaps).any(axis=1) & (force <= params.force_n)
    return out


def approach_along(frames: list[ToolFrames], surface: GapSurface, params: ProcessParams,
                   grid: DiscGrid = DiscGrid(20, 90), every: int = 1, what: str = "poses",
                   jump_mm: float = JUMP_MM) -> np.ndarray:
    """h(F) (k,) [mm] along a sequence of poses: solved (:func:`approach_many`) at every ``every``-th pose and
    the last, linearly interpolated between where the two solved neighbours agree within ``jump_mm``; where
    they do not (a pass landing at the face's edge, a patch reaching over a hole, the jump from one pass to
    the next in the sequence), or where one touches nothing, every pose between them is solved.  nan where a
    solved pose touches nothing (logged, with ``what``)."""
    k = len(frames)
    if k == 0:
        return np.zeros(0)
    idx = np.unique(np.concatenate([np.arange(0, k, max(int(every), 1)), [k - 1]]))
    h = np.full(k, np.nan)
    h[idx] = approach_many([frames[i] for i in idx], surface, params, grid)
    a, b = idx[:-1], idx[1:]
    smooth = np.abs(h[b] - h[a]) <= jump_mm                 # False where either is nan
    rest = np.concatenate([np.arange(i + 1, j) for i, j in zip(a[~smooth], b[~smooth])] + [np.zeros(0, int)])
    if len(rest):
        h[rest] = approach_many([frames[i] for i in rest], surface, params, grid)
    solved = np.union1d(idx, rest)
    fin = solved[np.isfinite(h[solved])]
    if len(fin):              # the poses left are inside smooth intervals, whose ends are solved and finite
        between = np.setdiff1d(np.arange(k), solved)
        h[between] = np.interp(between, fin, h[fin])
    miss = int(np.isnan(h[solved]).sum())
    if miss:
        log.warning("%s: %d of %d solved poses touch nothing (patch over a hole); they remove nothing", what,
                    miss, len(solved))
    return h
