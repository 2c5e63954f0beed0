"""Removal depth read off registered scans, and synthetic scans to try it on.

The depth at a face point is read against the part's mesh, not against a tangent plane (which would add the
face's curvature): every registered scan point has a signed offset from the mesh along the mesh's normal (turned
towards +z), and the offset at a face point is the median of the offsets of the scan points whose closest points
on the mesh lie within ``radius_mm`` of it (those farther than ``band_mm`` from the mesh left out as outliers).
The removal is minus the after scan's offset, or with a scan before grinding, the before scan's offset minus the
after scan's (so casting deviations from the CAD model cancel).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from .register import PartSurface, part_samples
from .scan import MeasureParams

SAME_SURFACE_DEG = 30.0
"""Scan points whose surface normal is turned more than this from the face's at a point are not read there (or,
in a synthetic scan, lowered by its depth) [deg]."""


@dataclass(frozen=True)
class Offsets:
    """Offsets (k,) [mm] of a scan from the part at face points, nan where fewer than ``min_points`` scan points
    lie about the point; count (k,) the scan points read."""

    offset_mm: np.ndarray = field(repr=False)
    count: np.ndarray = field(repr=False)


def offsets_at(face_mm: np.ndarray, scan_mm: np.ndarray, part: PartSurface, params: MeasureParams = MeasureParams()
               ) -> Offsets:
    """The registered scan's (n, 3) offsets from the part at face points (k, 3) (see the module); scan points on
    a surface turned more than ``SAME_SURFACE_DEG`` from the face's at the point (a wall beside the face) are not
    read."""
    closest, off, normals = part.closest_normals(scan_mm)
    keep = np.abs(off) <= params.band_mm
    closest, off, normals = closest[keep], off[keep], normals[keep]
    face_n = part.closest_normals(np.asarray(face_mm, float))[2]
    groups = cKDTree(closest).query_ball_point(np.asarray(face_mm, float), params.radius_mm, workers=-1)
    count = np.fromiter((len(g) for g in groups), int, len(groups))
    out = np.full(len(groups), np.nan)
    if not count.sum():
        return Offsets(out, count)
    idx = np.fromiter((i for g in groups for i in g), np.int64, int(count.sum()))
    grp = np.repeat(np.arange(len(groups)), count)
    same = np.einsum("ij,ij->i", normals[idx], face_n[grp]) >= np.cos(np.radians(SAME_SURFACE_DEG))
    idx, grp = idx[same], grp[same]
    count = np.bincount(grp, minlength=len(groups))
    vals = off[idx]
    order = np.lexsort((vals, grp))
    vals = vals[order]
    start = np.cumsum(count) - count
    ok = count >= params.min_points
    lo = start[ok] + (count[ok] - 1) // 2
    hi = start[ok] + count[ok] // 2
    out[ok] = 0.5 * (vals[lo] + vals[hi])
    return Offsets(out, count)


def synthetic_scan(mesh: trimesh.Trimesh, face_mm: np.ndarray, depth_um: np.ndarray, *, spacing_mm: float = 0.3,
                   noise_um: float = 5.0, outliers: float = 0.01, rotation_deg=(0.0, 0.0, 0.0),
                   translation_mm=(0.0, 0.0, 0.0), seed: int = 0, reach_mm: float = 2.0) -> np.ndarray:
    """A scan (n, 3) [mm] of the part after grinding, in a scanner's frame: the part's surface sampled every about
    ``spacing_mm`` (seeded), lowered along its normal by the depth at the face points (``face_mm`` (k, 3),
    ``depth_um`` (k,)), linear between the three nearest (inverse-distance weights; points farther than
    ``reach_mm`` from every face point, or on a surface turned more than ``SAME_SURFACE_DEG`` from the face's
    there, are not lowered), Gaussian noise of
    ``noise_um`` along the normal, a share ``outliers`` of the points moved up to 5 mm in any direction, then
    turned by ``rotation_deg`` (x, y, z Euler angles) about the part's centre and shifted by ``translation_mm``."""
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(seed)
    pts, n = part_samples(mesh, spacing_mm, seed)
    n = np.where((n[:, 2] < 0)[:, None], -n, n)
    face_n = PartSurface(mesh).closest_normals(np.asarray(face_mm, float))[2]
    dist, near = cKDTree(np.asarray(face_mm, float)).query(pts, k=3, distance_upper_bound=reach_mm)
    near = np.minimum(near, len(face_mm) - 1)
    ok = np.isfinite(dist) & (np.einsum("ij,ikj->ik", n, face_n[near]) >= np.cos(np.radians(SAME_SURFACE_DEG)))
    w = np.where(ok, 1.0 / np.maximum(dist, 1e-6), 0.0)
    d = np.asarray(depth_um, float)[near]
    lower = np.where(ok.any(axis=1), np.sum(w * d, axis=1) / np.maximum(w.sum(axis=1), 1e-12), 0.0)
    pts = pts - n * (lower * 1e-3)[:, None] + n * rng.normal(0.0, noise_um * 1e-3, len(pts))[:, None]
    bad = rng.random(len(pts)) < outliers
    pts[bad] += rng.uniform(-5.0, 5.0, (int(bad.sum()), 3))
    centre = mesh.bounds.mean(axis=0)
    R = Rotation.from_euler("xyz", rotation_deg, degrees=True).as_matrix()
    return (pts - centre) @ R.T + centre + np.asarray(translation_mm, float)
