"""The figures a process engineer reads off a depth map: mean residual, RMS, the share within the tolerance
band and the largest over-grind.  One definition of the band for every stage that counts it (the planners,
the feed refinement, the simulator and the files).

The band of a point with wanted depth Re [um] is [Re - BELOW_TOL_UM, Re + over-grind]."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class DepthStats:
    """What a process engineer reads off a depth map (all over the area's points).

    mr_um : mean residual (shortfall below wanted) [um]; rms_um : RMS of depth - wanted [um];
    within_tol : share of points within [wanted - 10 um, wanted + over-grind]; max_over_um : largest depth
    above wanted + over-grind (0 when none) [um]; time_s : grinding time [s].
    """

    mr_um: float
    rms_um: float
    within_tol: float
    max_over_um: float
    time_s: float


BELOW_TOL_UM = 10.0
"""The tolerance band's lower side: a point counts as within tolerance down to this far below wanted [um]."""


def depth_stats(depth_um: np.ndarray, target_um: np.ndarray, over_um: float, time_s: float = 0.0,
                below_um: float = BELOW_TOL_UM, weights: np.ndarray | None = None) -> DepthStats:
    """The figures of :class:`DepthStats` for depth and wanted depth arrays of the same shape [um].

    weights : optional, of the same shape: the face area [mm^2] each point stands for (the mean residual,
    RMS and share within tolerance are then shares of the area; None: every point alike)."""
    d = np.asarray(depth_um, float).ravel()
    t = np.broadcast_to(np.asarray(target_um, float), np.shape(depth_um)).ravel()
    if d.size == 0:
        raise InputError("depth_stats needs at least one point")
    w = np.ones_like(d) if weights is None else np.broadcast_to(np.asarray(weights, float), d.shape)
    if not (np.all(np.isfinite(w)) and np.all(w >= 0) and w.sum() > 0):
        raise InputError("depth_stats: the weights must be finite, >= 0 and not all 0")
    err = d - t
    inside = (err >= -below_um) & (err <= over_um + 1e-9)
    return DepthStats(float(np.average(np.maximum(-err, 0.0), weights=w)),
                      float(np.sqrt(np.average(err ** 2, weights=w))), float(np.average(inside, weights=w)),
                      float(max(np.max(err - over_um), 0.0)), float(time_s))
