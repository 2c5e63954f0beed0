"""A 3-D scan of a part: a point cloud (PLY, PCD, XYZ) or a mesh (STL, OBJ, PLY with faces), in the scanner's own
frame and units, read as points in mm; and the parameters of the measurement (the ``[measure]`` table)."""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..params import _TomlMixin, spec

log = logging.getLogger(__name__)

SCAN_FORMATS = (".ply", ".pcd", ".xyz", ".pts", ".stl", ".obj")


@dataclass(frozen=True)
class MeasureParams(_TomlMixin):
    """How a scan is registered to the part and read as removal depth (the ``[measure]`` table)."""

    TABLE = "measure"

    voxel_mm: float = spec(3.0, "mm", "voxel of the global registration (features and their matching)", lo=0.2,
                           hi=50.0, lo_open=False)
    icp_mm: float = spec(0.5, "mm", "voxel of the fine registration (ICP)", lo=0.05, hi=10.0, lo_open=False)
    max_fit_rms_mm: float = spec(0.05, "mm", "largest RMS distance of the registered scan from the part's ungrounded "
                                 "areas: a worse fit is refused", lo=0.0, hi=10.0)
    min_overlap: float = spec(0.5, "1", "least share of the (downsampled) scan within 1 mm of the part after "
                              "registration: less is refused", lo=0.0, hi=1.0, hi_open=False)
    ground_um: float = spec(2.0, "um", "areas where the plan removes more than this are left out of the fine "
                            "registration (it fits the scan to the part where nothing was ground)", lo=0.0)
    radius_mm: float = spec(1.0, "mm", "radius about each face point in which scan points measure its depth",
                            lo=0.05, hi=20.0, lo_open=False)
    band_mm: float = spec(0.5, "mm", "scan points farther than this from the part's surface are not read as depth "
                          "(outliers, fixtures, other parts)", lo=0.001, hi=20.0, lo_open=False)
    min_points: int = spec(5, "1", "least scan points about a face point for its depth to be measured", lo=1,
                           hi=10_000, lo_open=False, hi_open=False)
    sample_mm: float = spec(0.3, "mm", "spacing of the points sampled on a scan given as a mesh", lo=0.02, hi=10.0,
                            lo_open=False)


@dataclass(frozen=True)
class Scan:
    """A scan as points: points_mm (n, 3) [mm] in the scanner's frame times the scale; source : the file;
    dropped : points with non-finite coordinates left out."""

    points_mm: np.ndarray = field(repr=False)
    source: str
    dropped: int = 0

    def __len__(self) -> int:
        return len(self.points_mm)


def load_scan(path: str | Path, scale: float = 1.0, params: MeasureParams = MeasureParams(), seed: int = 0) -> Scan:
    """Read a scan file as points in mm (its coordinates times ``scale``).  A mesh (STL, OBJ, or a PLY with faces)
    is sampled every ``params.sample_mm`` (seeded); its vertices are kept too.  Raises InputError for a missing,
    unreadable or empty file, or one in another format."""
    path = Path(path)
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(f"--scale {scale!r}: expected a positive number (the scan's units times it give mm)")
    if path.suffix.lower() not in SCAN_FORMATS:
        raise InputError(f"{path}: a scan must be one of {', '.join(SCAN_FORMATS)}, not {path.suffix or 'no suffix'}")
    if not path.is_file():
        raise InputError(f"scan not found: {path}")
    import trimesh
    try:
        loaded = trimesh.load(path, process=False, force=None)
    except Exception as exc:                                          # noqa: BLE001 - any reader error
        loaded = None
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    else:
        why = ""
    if isinstance(loaded, trimesh.Scene):
        loaded = loaded.to_geometry() if loaded.geometry else None
    if isinstance(loaded, trimesh.Trimesh) and len(loaded.faces):
        v = np.asarray(loaded.vertices, float)
        f = np.asarray(loaded.faces, int)
        good = np.isfinite(v).all(axis=1)
        keep = good[f].all(axis=1)
        mesh = trimesh.Trimesh(v, f[keep], process=False)
        count = int(min(max(mesh.area * scale ** 2 / params.sample_mm ** 2, 1), 5_000_000)) if keep.any() else 0
        sampled = trimesh.sample.sample_surface(mesh, count, seed=seed)[0] if count else np.zeros((0, 3))
        pts = np.vstack([v[good], sampled])
        dropped = int((~good).sum())
    elif loaded is not None and hasattr(loaded, "vertices") and len(loaded.vertices):
        pts = np.asarray(loaded.vertices, float)
        dropped = int((~np.isfinite(pts).all(axis=1)).sum())
        pts = pts[np.isfinite(pts).all(axis=1)]
    else:
        pts, dropped = _read_points_o3d(path, why)
    pts = pts * float(scale)
    if len(pts) < 100:
        raise InputError(f"{path}: the scan has {len(pts)} points with finite coordinates; a scan needs at least 100")
    if dropped:
        log.warning("%s: %d points with non-finite coordinates left out", path.name, dropped)
    return Scan(pts, str(path), dropped)


def _read_points_o3d(path: Path, why: str) -> tuple[np.ndarray, int]:
    """Points of a cloud file that trimesh does not read (PCD, XYZ, PTS), with open3d."""
    import open3d as o3d
    cloud = o3d.io.read_point_cloud(str(path))
    pts = np.asarray(cloud.points, float)
    if not len(pts):
        raise InputError(f"{path}: no points could be read from the scan" + (f" ({why})" if why else ""))
    good = np.isfinite(pts).all(axis=1)
    return pts[good], int((~good).sum())
