"""Registration of a scan to the part (open3d): a coarse registration (ICP from local starts, a global
registration on features when they fail), then ICP on the part's areas that the plan did not grind, so that the
removal itself does not pull the fit.

1. The part's mesh (mm, wheel frame) is sampled every ``icp_mm`` (seeded) with its triangles' normals; the
   samples near the face points where the plan removes more than ``ground_um`` are marked as ground.
2. Coarse: scan and part downsampled to ``voxel_mm``; ICP, point to plane with a Tukey loss, on the whole part
   with a shrinking correspondence distance, from the scan as given and from its centroid moved onto the
   part's.  When neither puts ``GLOBAL_BELOW`` of the scan within 1 mm of the part, also from its principal axes
   put on the part's (the least-spread axis, a wheel's, either way round, turned about it every 30 deg); when
   none of those does, from a global registration too: FPFH features and fast global registration (FGR) of the
   scan's to the part's.  The start whose result has the most scan points within 1 mm of the part wins.
3. Fine: ICP of ``FINE_POINTS`` of the scan's points on the part's ungrounded samples (``icp_mm`` apart).
4. The fit: the distances of (a random 50,000 of) the registered scan's points to the part's mesh where the part
   was not ground; the RMS of those within ``band_mm`` and within 5 robust standard deviations (1.4826 times the
   median distance) is ``fit_rms_mm``.  A fit worse than ``max_fit_rms_mm``, or with less than
   ``min_overlap`` of the scan on the part, is refused.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ..errors import InputError
from .scan import MeasureParams, Scan

log = logging.getLogger(__name__)

GLOBAL_BELOW = 0.95
"""Further starts are tried while no start has put this share of the scan within 1 mm of the part."""

FINE_POINTS = 150_000
"""Scan points (a seeded random subset) in the fine ICP."""


@dataclass(frozen=True)
class Registration:
    """A scan registered to the part.

    transform (4, 4) : from the scan's frame (mm) to the wheel frame; fit_rms_mm : RMS distance of the registered
    scan from the part where it was not ground (inliers within ``band_mm``); overlap : share of the scan within
    1 mm of the part; inliers : scan points in the fit; start : which start won ("given", "centroid" or
    "global").
    """

    transform: np.ndarray = field(repr=False)
    fit_rms_mm: float
    overlap: float
    inliers: int
    start: str

    def apply(self, points_mm: np.ndarray) -> np.ndarray:
        """Points (n, 3) of the scan's frame in the wheel frame."""
        T = self.transform
        return np.asarray(points_mm, float) @ T[:3, :3].T + T[:3, 3]

    def to_dict(self) -> dict:
        T = self.transform
        angle = float(np.degrees(np.arccos(np.clip((np.trace(T[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))))
        return {"transform": T.tolist(), "fit_rms_mm": self.fit_rms_mm, "overlap": self.overlap,
                "inliers": self.inliers, "start": self.start, "rotation_deg": angle,
                "translation_mm": float(np.linalg.norm(T[:3, 3]))}


class PartSurface:
    """The part's mesh for distances (open3d ray casting scene): closest points, their normals turned towards +z
    (the face is seen from above), and signed offsets along them."""

    def __init__(self, mesh: trimesh.Trimesh):
        import open3d as o3d
        self.mesh = mesh
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(np.asarray(mesh.vertices, np.float32)),
                                 o3d.core.Tensor(np.asarray(mesh.faces, np.uint32)))

    def closest(self, points_mm: np.ndarray, chunk: int = 500_000) -> tuple[np.ndarray, np.ndarray]:
        """Closest points (n, 3) on the part and the signed offsets (n,) [mm] of the points from the closest
        triangle's plane along its normal (turned towards +z; positive above the surface)."""
        c, off, _ = self.closest_normals(points_mm, chunk)
        return c, off

    def closest_normals(self, points_mm: np.ndarray, chunk: int = 500_000
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`closest` and the normals (n, 3) there (turned towards +z)."""
        import open3d as o3d
        pts = np.asarray(points_mm, float)
        c = np.zeros_like(pts)
        off = np.zeros(len(pts))
        normals = np.zeros_like(pts)
        for s in range(0, len(pts), chunk):
            q = pts[s:s + chunk]
            ans = self.scene.compute_closest_points(o3d.core.Tensor(q.astype(np.float32)))
            tri = ans["primitive_ids"].numpy().astype(np.int64)
            n = self.mesh.face_normals[tri]
            n = np.where((n[:, 2] < 0)[:, None], -n, n)
            # The offset in float64 from the triangle's plane (the scene works in float32).
            v0 = self.mesh.vertices[self.mesh.faces[tri, 0]]
            c[s:s + chunk] = ans["points"].numpy().astype(float)
            off[s:s + chunk] = np.einsum("ij,ij->i", q - v0, n)
            normals[s:s + chunk] = n
        return c, off, normals


def _cloud(points: np.ndarray, normals: np.ndarray | None = None):
    import open3d as o3d
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float)))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(np.asarray(normals, float))
    return pc


def part_samples(mesh: trimesh.Trimesh, spacing_mm: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Points (n, 3) every about ``spacing_mm`` on the part (seeded) and their triangles' normals (n, 3)."""
    count = int(min(max(mesh.area / spacing_mm ** 2, 1000), 2_000_000))
    pts, tri = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(pts, float), np.asarray(mesh.face_normals[tri], float)


def register_scan(scan: Scan, mesh: trimesh.Trimesh, ground_mm: np.ndarray, params: MeasureParams = MeasureParams(),
                  seed: int = 0, ground_radius_mm: float = 1.5) -> Registration:
    """Register ``scan`` to the part ``mesh`` (see the module).  ground_mm (g, 3) : the face points where the plan
    removes more than ``params.ground_um`` (left out of the fine ICP within ``ground_radius_mm``)."""
    pr = params
    target_pts, target_n = part_samples(mesh, pr.icp_mm, seed)
    ground_tree = cKDTree(np.asarray(ground_mm, float)) if len(ground_mm) else None

    def ungrounded(points: np.ndarray) -> np.ndarray:
        """(n,) bool: points farther than ground_radius_mm from every ground point."""
        if ground_tree is None:
            return np.ones(len(points), bool)
        return ~np.isfinite(ground_tree.query(points, distance_upper_bound=ground_radius_mm)[0])

    free = ungrounded(target_pts)
    if free.sum() < 100:
        raise InputError("the plan grinds nearly all of the part: no ungrounded area is left to register the scan on")
    target = _cloud(target_pts, target_n)
    target_free = _cloud(target_pts[free], target_n[free])
    source = _cloud(scan.points_mm)
    v = pr.voxel_mm
    s_down, t_down = source.voxel_down_sample(v), target.voxel_down_sample(v)
    centre = np.eye(4)
    centre[:3, 3] = np.asarray(t_down.get_center()) - np.asarray(s_down.get_center())
    part = PartSurface(mesh)
    rng = np.random.default_rng(seed)
    probe = scan.points_mm[rng.choice(len(scan), min(len(scan), 50_000), replace=False)]
    best = None

    def start(name: str, T0: np.ndarray) -> None:
        nonlocal best
        T = _icp(s_down, t_down, T0, (4.0 * v, 2.0 * v, v))
        moved = probe @ T[:3, :3].T + T[:3, 3]
        overlap = float(np.mean(np.linalg.norm(moved - part.closest(moved)[0], axis=1) <= 1.0))
        log.info("registration from the %s start: %.1f %% of the scan within 1 mm of the part", name, 100 * overlap)
        if best is None or overlap > best[1] + 1e-9:
            best = (name, overlap, T)

    start("given", np.eye(4))
    start("centroid", centre)
    if best[1] < GLOBAL_BELOW:
        for k, T0 in enumerate(_principal_starts(np.asarray(s_down.points), np.asarray(t_down.points))):
            start(f"principal axes {k + 1}", T0)
    if best[1] < GLOBAL_BELOW:
        start("global", _global(s_down, t_down, v, seed))
    name, _, T = best
    fine = scan.points_mm[rng.choice(len(scan), min(len(scan), FINE_POINTS), replace=False)]
    T = _icp(_cloud(fine), target_free, T, tuple(f * pr.icp_mm for f in (4.0, 2.0, 1.0, 0.5)))
    moved = probe @ T[:3, :3].T + T[:3, 3]
    c, off = part.closest(moved)
    overlap = float(np.mean(np.linalg.norm(moved - c, axis=1) <= 1.0))
    free_pts = ungrounded(c)
    # Inliers: within band_mm of the part and within 5 robust standard deviations (scan outliers left out).
    near = free_pts & (np.abs(off) <= pr.band_mm)
    spread = 1.4826 * np.median(np.abs(off[near])) if near.any() else 0.0
    inl = near & (np.abs(off) <= 5.0 * spread)
    rms = float(np.sqrt(np.mean(off[inl] ** 2))) if inl.any() else float("inf")
    out = Registration(T, rms, overlap, int(inl.sum()), name)
    log.info("scan registered (%s start): fit RMS %.4f mm over %d points, %.1f %% of the scan on the part", name, rms,
             out.inliers, 100 * overlap)
    if overlap < pr.min_overlap or not rms <= pr.max_fit_rms_mm:
        raise InputError(f"{scan.source}: the scan does not fit the part: RMS {rms:.4g} mm over its ungrounded areas "
                         f"(largest allowed [measure] max_fit_rms_mm = {pr.max_fit_rms_mm:g}), {100 * overlap:.1f} % "
                         f"of it within 1 mm of the part (least [measure] min_overlap = {100 * pr.min_overlap:g} %); "
                         "check the scan's units (--scale) and that it is of this part")
    return out


def _principal_starts(source: np.ndarray, target: np.ndarray, turns: int = 12) -> list[np.ndarray]:
    """Starts that put the scan's principal axes on the part's: the least-spread axes (a wheel's axis) on each
    other either way round, turned about it in ``turns`` steps (centroids on each other)."""
    def axes(x):
        c = x.mean(axis=0)
        w, e = np.linalg.eigh(np.cov((x - c).T))
        e = e[:, np.argsort(w)[::-1]]
        return c, e * np.sign(np.linalg.det(e))
    cs, es = axes(source)
    ct, et = axes(target)
    out = []
    for flip in (np.diag([1.0, 1.0, 1.0]), np.diag([1.0, -1.0, -1.0])):
        for th in 2.0 * np.pi * np.arange(turns) / turns:
            rz = np.array([[np.cos(th), -np.sin(th), 0.0], [np.sin(th), np.cos(th), 0.0], [0.0, 0.0, 1.0]])
            R = et @ rz @ flip @ es.T
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, ct - R @ cs
            out.append(T)
    return out


def _global(s_down, t_down, voxel: float, seed: int) -> np.ndarray:
    """Fast global registration of FPFH features of the downsampled scan and part (``voxel`` [mm])."""
    import open3d as o3d
    reg = o3d.pipelines.registration
    s_down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * voxel, max_nn=30))
    s_down.orient_normals_consistent_tangent_plane(12)
    t_down.normalize_normals()
    feat = o3d.geometry.KDTreeSearchParamHybrid(radius=5.0 * voxel, max_nn=100)
    s_f, t_f = reg.compute_fpfh_feature(s_down, feat), reg.compute_fpfh_feature(t_down, feat)
    o3d.utility.random.seed(int(seed))
    fgr = reg.registration_fgr_based_on_feature_matching(
        s_down, t_down, s_f, t_f, reg.FastGlobalRegistrationOption(maximum_correspondence_distance=1.5 * voxel))
    return np.asarray(fgr.transformation, float)


def _icp(source, target, T0: np.ndarray, distances_mm: tuple[float, ...]) -> np.ndarray:
    """Point-to-plane ICP with a Tukey loss, one round per correspondence distance (shrinking)."""
    import open3d as o3d
    reg = o3d.pipelines.registration
    T = np.asarray(T0, float)
    crit = reg.ICPConvergenceCriteria(relative_fitness=1e-9, relative_rmse=1e-9, max_iteration=40)
    for d in distances_mm:
        T = reg.registration_icp(source, target, d, T, reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=d)),
                                 crit).transformation
    return np.asarray(T, float)
