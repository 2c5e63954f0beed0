"""The measured removal of a ground part: scans registered to the part and read as depth at the verifier's face
points, with the figures in the form of the plan's and the difference from the plan's verified prediction."""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from ..errors import InputError
from ..model.figures import DepthStats, depth_stats
from ..params import ProcessParams
from .depth import offsets_at
from .register import PartSurface, Registration, register_scan
from .scan import MeasureParams, Scan

log = logging.getLogger(__name__)

MEASURED_FILE = "measured.npz"
"""The arrays of a measurement in its folder (points, areas, measured and predicted depth, counts)."""


@dataclass(frozen=True)
class Measurement:
    """Measured removal at the face points.

    points_mm (k, 3), area_mm2 (k,) : the verifier's face points and the areas they stand for; depth_um (k,) :
    the measured removal [um] (nan where the scan has too few points); count (k,) : the after scan's points read
    at each; predicted_um (k,) : the plan's verified depth there; after, before : the registrations (before:
    None without a scan before grinding); stats : the figures over the measured points (area-weighted);
    measured_share : share of the face's area measured; minus_predicted_rms_um, minus_predicted_mean_um : RMS and
    mean of measured - predicted [um].
    """

    points_mm: np.ndarray = field(repr=False)
    area_mm2: np.ndarray = field(repr=False)
    depth_um: np.ndarray = field(repr=False)
    count: np.ndarray = field(repr=False)
    predicted_um: np.ndarray = field(repr=False)
    after: Registration
    before: Registration | None
    stats: DepthStats
    predicted: DepthStats
    measured_share: float
    minus_predicted_rms_um: float
    minus_predicted_mean_um: float

    @property
    def measured(self) -> np.ndarray:
        """(k,) bool: the points with a measured depth."""
        return np.isfinite(self.depth_um)

    def to_dict(self) -> dict:
        s, p = self.stats, self.predicted
        return {"within_tol": s.within_tol, "mr_um": s.mr_um, "rms_um": s.rms_um, "max_over_um": s.max_over_um,
                "max_depth_um": float(np.nanmax(self.depth_um)), "mean_depth_um": float(np.nanmean(self.depth_um)),
                "points": len(self.depth_um), "measured_points": int(self.measured.sum()),
                "measured_share": self.measured_share,
                "predicted": {"within_tol": p.within_tol, "mr_um": p.mr_um, "rms_um": p.rms_um,
                              "max_over_um": p.max_over_um},
                "measured_minus_predicted_rms_um": self.minus_predicted_rms_um,
                "measured_minus_predicted_mean_um": self.minus_predicted_mean_um,
                "registration_after": self.after.to_dict(),
                "registration_before": None if self.before is None else self.before.to_dict()}

    def save(self, folder: str | Path) -> None:
        """The arrays as ``measured.npz`` in ``folder``."""
        np.savez_compressed(Path(folder) / MEASURED_FILE, points_mm=self.points_mm, area_mm2=self.area_mm2,
                            depth_um=self.depth_um, count=self.count, predicted_um=self.predicted_um)


def load_measured(folder: str | Path) -> dict[str, np.ndarray]:
    """The arrays a measurement saved in ``folder`` (``measured.npz``); InputError when there are none."""
    path = Path(folder) / MEASURED_FILE
    if not path.is_file():
        raise InputError(f"{folder}: no {MEASURED_FILE} in it; give the folder that hubopt measure wrote, or a scan "
                         "file")
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def measure(points_mm: np.ndarray, area_mm2: np.ndarray, predicted_um: np.ndarray, part_mesh: trimesh.Trimesh,
            process: ProcessParams, after: Scan, before: Scan | None = None, params: MeasureParams = MeasureParams(),
            seed: int = 0) -> Measurement:
    """The removal that the scans show at the face points (k, 3) (areas (k,) [mm^2]), against the plan's
    predicted depth (k,) [um] there: each scan registered to ``part_mesh`` on the areas where the prediction is
    below ``params.ground_um``, then its offsets from the part read at the points (:mod:`.depth`)."""
    pts = np.asarray(points_mm, float)
    ground = pts[np.asarray(predicted_um) > params.ground_um]
    part = PartSurface(part_mesh)
    # The ground area: within twice the points' mean spacing of a point where the prediction grinds.
    spacing = float(np.sqrt(np.sum(area_mm2) / len(pts)))
    reg_after = register_scan(after, part_mesh, ground, params, seed, ground_radius_mm=max(1.5, 2.0 * spacing))
    off_after = offsets_at(pts, reg_after.apply(after.points_mm), part, params)
    depth = -off_after.offset_mm * 1e3
    reg_before = None
    if before is not None:
        reg_before = register_scan(before, part_mesh, np.zeros((0, 3)), params, seed)
        off_before = offsets_at(pts, reg_before.apply(before.points_mm), part, params)
        depth = (off_before.offset_mm - off_after.offset_mm) * 1e3
    ok = np.isfinite(depth)
    if ok.sum() < 10:
        raise InputError(f"{after.source}: the scan covers {int(ok.sum())} of the {len(pts)} face points; "
                         f"the face is not in the scan (or [measure] radius_mm = {params.radius_mm:g} mm is too "
                         "small for its point spacing)")
    a = np.asarray(area_mm2, float)
    stats = depth_stats(depth[ok], process.target_depth_um, process.max_over_um, weights=a[ok])
    predicted = depth_stats(np.asarray(predicted_um)[ok], process.target_depth_um, process.max_over_um, weights=a[ok])
    diff = depth[ok] - np.asarray(predicted_um)[ok]
    share = float(a[ok].sum() / a.sum())
    out = Measurement(pts, a, depth, off_after.count, np.asarray(predicted_um, float), reg_after, reg_before, stats,
                      predicted, share, float(np.sqrt(np.average(diff ** 2, weights=a[ok]))),
                      float(np.average(diff, weights=a[ok])))
    log.info("measured: %.1f %% of the face; %.1f %% within tolerance (predicted %.1f %%), measured - predicted "
             "%.2f +- %.2f um", 100 * share, 100 * stats.within_tol, 100 * predicted.within_tol,
             out.minus_predicted_mean_um, out.minus_predicted_rms_um)
    return out
