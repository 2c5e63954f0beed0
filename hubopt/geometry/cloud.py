"""Point samples of the face: an even cloud over its 2-D projection lifted onto the mesh, and points along
its edges."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from ..errors import InputError
from .passes import SurfaceLifter


@dataclass(frozen=True)
class FaceCloud:
    """Points on the face on a regular grid of the wheel plane: points (k, 3) [mm], normals (k, 3), and the
    spacing [mm] (each point stands for spacing^2 of projected area)."""

    points_mm: np.ndarray = field(repr=False)
    normals: np.ndarray = field(repr=False)
    spacing_mm: float

    def __len__(self) -> int:
        return len(self.points_mm)


def face_cloud(region: shapely.Geometry, lifter: SurfaceLifter, spacing_mm: float) -> FaceCloud:
    """A regular grid of ``spacing_mm`` over the face's projection, lifted onto the face mesh."""
    if not spacing_mm > 0:
        raise InputError(f"cloud spacing = {spacing_mm!r} mm: expected a positive spacing")
    x0, y0, x1, y1 = region.bounds
    count = (x1 - x0) * (y1 - y0) / spacing_mm ** 2
    if count > 2e7:
        raise InputError(f"cloud spacing {spacing_mm} mm gives about {count:.0f} grid points: use a larger one")
    xs = np.arange(x0 + spacing_mm / 2, x1, spacing_mm)
    ys = np.arange(y0 + spacing_mm / 2, y1, spacing_mm)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    xy = np.column_stack([X.ravel(), Y.ravel()])
    xy = xy[shapely.contains_xy(region, xy[:, 0], xy[:, 1])]
    pts, nrm, hit = lifter.lift(xy)
    return FaceCloud(pts[hit], nrm[hit], float(spacing_mm))


def edge_cloud(region: shapely.Geometry, lifter: SurfaceLifter, spacing_mm: float, inset_mm: float = 0.1
               ) -> FaceCloud:
    """Points every ``spacing_mm`` (at most) along the edges of the face's projection, ``inset_mm`` inside
    them, lifted onto the face mesh: where the pad's pressure rises over a window's or the rim's edge, the
    depth is steepest right at the edge, between the points of a grid.  A :class:`FaceCloud` of e points:
    points (e, 3) [mm] and normals (e, 3), in the order of the edges' rings; ``spacing_mm`` its spacing."""
    if not spacing_mm > 0 or not inset_mm > 0:
        raise InputError(f"edge cloud spacing = {spacing_mm!r} mm, inset = {inset_mm!r} mm: expected positive values")
    rings = shapely.segmentize(region.buffer(-inset_mm).boundary, spacing_mm)
    xy = shapely.get_coordinates(rings)
    pts, nrm, hit = lifter.lift(xy)
    return FaceCloud(pts[hit], nrm[hit], float(spacing_mm))
