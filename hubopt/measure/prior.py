"""The depth a face already has before a program runs: a measurement of the ground part, as the starting depth of a
rework plan (:func:`hubopt.pipeline.rework.rework`)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class Prior:
    """Removal depth [um] already at points of the face, read at any other point as that of the nearest one.

    points_mm (k, 3) : face points in the wheel frame [mm]; depth_um (k,) : the depth removed there [um]; only
    finite depths are kept (a scan's unmeasured points take their nearest measured neighbour's depth).
    """

    points_mm: np.ndarray = field(repr=False)
    depth_um: np.ndarray = field(repr=False)

    def __post_init__(self):
        pts = np.asarray(self.points_mm, float)
        d = np.asarray(self.depth_um, float)
        if pts.ndim != 2 or pts.shape[1] != 3 or d.shape != (len(pts),):
            raise InputError(f"prior: expected points (k, 3) and depths (k,), got {pts.shape} and {d.shape}")
        keep = np.isfinite(d) & np.all(np.isfinite(pts), axis=1)
        if not keep.any():
            raise InputError("prior: no point has a finite measured depth")
        object.__setattr__(self, "points_mm", pts[keep])
        object.__setattr__(self, "depth_um", d[keep])

    @property
    def _tree3(self):
        from scipy.spatial import cKDTree
        if "_t3" not in self.__dict__:
            object.__setattr__(self, "_t3", cKDTree(self.points_mm))
        return self.__dict__["_t3"]

    @property
    def _tree2(self):
        from scipy.spatial import cKDTree
        if "_t2" not in self.__dict__:
            object.__setattr__(self, "_t2", cKDTree(self.points_mm[:, :2]))
        return self.__dict__["_t2"]

    def at(self, points_mm: np.ndarray) -> np.ndarray:
        """The depth (m,) [um] at face points (m, 3) [mm]."""
        pts = np.atleast_2d(np.asarray(points_mm, float))
        return self.depth_um[self._tree3.query(pts)[1]] if len(pts) else np.zeros(0)

    def at_xy(self, xy: np.ndarray) -> np.ndarray:
        """The depth (m,) [um] at wheel-plane points (m, 2) [mm] (the face seen along the wheel's axis)."""
        xy = np.atleast_2d(np.asarray(xy, float))
        return self.depth_um[self._tree2.query(xy)[1]] if len(xy) else np.zeros(0)

    def to_dict(self) -> dict:
        return {"points_mm": np.round(self.points_mm, 4).tolist(), "depth_um": np.round(self.depth_um, 4).tolist()}
