"""Loading a hub model: meshes (STL, OBJ, PLY) with trimesh, point clouds (PLY, PCD) with open3d; units
checked (mm); the wheel frame found (:mod:`hubopt.geometry.frame`); an oriented point cloud sampled from the
mesh (the paper's starting point)."""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from ..errors import InputError
from .frame import find_frame

log = logging.getLogger(__name__)

MESH_FORMATS = (".stl", ".obj", ".ply", ".off", ".glb")
CLOUD_FORMATS = (".pcd", ".ply", ".xyz", ".pts")
WHEEL_SIZE_MM = (150.0, 1200.0)
"""Largest extent of a plausible wheel model [mm]; outside it the units are probably not mm."""


@dataclass(frozen=True)
class Surface:
    """A hub model in mm, wheel axis along z, front towards +z.

    mesh : trimesh.Trimesh (for a loaded point cloud: the mesh reconstructed from it)
    source : str, the file it came from
    watertight : bool
    model_to_wheel : (4, 4) the rigid transform from the file's coordinates times the scale to the wheel frame
    frame_why : how the wheel frame was found
    """

    mesh: trimesh.Trimesh
    source: str
    watertight: bool
    model_to_wheel: np.ndarray = field(default_factory=lambda: np.eye(4), repr=False)
    frame_why: str = "the mesh is given in the wheel frame"

    @property
    def extent_mm(self) -> float:
        return float(np.max(self.mesh.extents))


def _finite_mesh(mesh: trimesh.Trimesh, source: Path) -> trimesh.Trimesh:
    """The mesh, processed (duplicate vertices merged), without vertices whose coordinates are not finite and the
    triangles that use them (a warning says how many); InputError when none is left."""
    v = np.asarray(mesh.vertices, float)
    f = np.asarray(mesh.faces, int)
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        drop = bad[f].any(axis=1)
        if drop.all():
            raise InputError(f"{source}: no triangle has finite coordinates ({int(bad.sum())} of {len(v)} vertices "
                             "are NaN or infinite)")
        log.warning("%s: %d vertices with non-finite coordinates (NaN or inf) dropped, with the %d triangles "
                    "(of %d) that use them", source.name, int(bad.sum()), int(drop.sum()), len(f))
        f = f[~drop]
    return trimesh.Trimesh(v, f, process=True)


def _check_units(mesh: trimesh.Trimesh, source: str, check: bool) -> None:
    ext = float(np.max(mesh.extents)) if len(mesh.vertices) else 0.0
    if ext <= 0:
        raise InputError(f"{source}: the model has no extent (no vertices or all at one point)")
    if not mesh.area > 1e-9 * ext ** 2:
        raise InputError(f"{source}: the model's triangles have no area (its {len(mesh.vertices)} vertices lie on a "
                         "line): not a surface")
    if check and not (WHEEL_SIZE_MM[0] <= ext <= WHEEL_SIZE_MM[1]):
        hint = (" It looks like metres: load it with scale=1000 (or --scale 1000)." if ext < 2.0 else
                " It looks like inches (scale=25.4) or cm (scale=10)." if ext < WHEEL_SIZE_MM[0] else
                " Check the units of the export.")
        raise InputError(f"{source}: the model is {ext:.4g} units across; hubopt works in mm and expects a "
                         f"wheel {WHEEL_SIZE_MM[0]:.0f}-{WHEEL_SIZE_MM[1]:.0f} mm across.{hint} "
                         "(check_units=False skips this check.)")


def _check_axis(mesh: trimesh.Trimesh, source: str) -> None:
    """A wheel is flatter along its axis (z) than across: refuse a model that is not, with what to do."""
    ex, ey, ez = (float(v) for v in mesh.extents)
    across = max(ex, ey)
    if min(ex, ey) < 0.3 * across or ez > 1.2 * across:
        raise InputError(f"{source}: the model is {ex:.0f} x {ey:.0f} x {ez:.0f} mm along x, y, z of the wheel frame; "
                         "a wheel is round about its axis and flatter along it: pass the direction of the wheel's "
                         "axis (towards the face) with --axis (axis=... in Python), or --axis auto to find it")


def load_surface(path: str | Path, scale: float = 1.0, axis="auto", check_units: bool = True,
                 model_to_wheel: np.ndarray | None = None, part: str = "wheel") -> Surface:
    """Load a mesh or point cloud as a :class:`Surface` in mm in the wheel frame (axis z, towards the face;
    origin on the axis).

    scale : factor to mm (1000 for a file in metres); axis : "auto" (found by
    :func:`~hubopt.geometry.frame.find_frame`) or the wheel axis (3,) in the file's frame, pointing to the face
    (the centre is then still found); model_to_wheel : (4, 4) a transform recorded by an earlier load, applied
    as it is (``axis`` is then not used); part : "wheel" (a model that is not round about its axis is refused)
    or "any" (plates and test coupons: the axis must then be given unless the model is round).

    Vertices with non-finite coordinates (NaN, inf) are dropped with the triangles that use them, with a warning
    that says how many; a model whose triangles have no area (all on a line or a point) is refused.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"model file not found: {p}")
    if not p.is_file():
        raise InputError(f"model path is not a file: {p}")
    ext = p.suffix.lower()
    if ext not in MESH_FORMATS + CLOUD_FORMATS:
        raise InputError(f"{p}: unknown model format {ext!r}; use a mesh ({', '.join(MESH_FORMATS)}) or a "
                         f"point cloud ({', '.join(CLOUD_FORMATS)})")
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(f"scale = {scale!r}: expected a positive factor to mm")
    mesh = None
    if ext in MESH_FORMATS:
        try:
            with np.errstate(all="ignore"):
                loaded = trimesh.load(str(p), force="mesh", process=False)
        except Exception as exc:  # trimesh raises many kinds on a broken file
            raise InputError(f"{p}: cannot read the file as a mesh ({type(exc).__name__}: {exc})") from None
        if isinstance(loaded, trimesh.Trimesh) and len(loaded.faces) > 0:
            mesh = _finite_mesh(loaded, p)
        elif ext != ".ply":
            raise InputError(f"{p}: the file holds no triangles")
    if mesh is None:
        mesh = _mesh_from_cloud(p)
    mesh = mesh.copy()
    if scale != 1.0:
        mesh.apply_scale(scale)
    _check_units(mesh, str(p), check_units)
    if model_to_wheel is None:
        frame = find_frame(mesh, axis, str(p), round_only=(part == "wheel"))
        model_to_wheel, why = frame.model_to_wheel, frame.why
    else:
        model_to_wheel = np.asarray(model_to_wheel, float)
        if model_to_wheel.shape != (4, 4) or not np.isfinite(model_to_wheel).all():
            raise InputError(f"model_to_wheel: expected a finite 4 x 4 matrix, got shape {model_to_wheel.shape}")
        why = "the recorded model_to_wheel"
    mesh.apply_transform(model_to_wheel)
    log.info("%s: wheel frame: %s", p.name, why)
    if check_units:
        _check_axis(mesh, str(p))
    watertight = bool(mesh.is_watertight)
    if not watertight:
        log.warning("%s: the mesh is not watertight; the face is selected by normals and visibility, which "
                    "works on open meshes too", p)
    return Surface(mesh, str(p), watertight, model_to_wheel, why)


def surface_from_mesh(mesh: trimesh.Trimesh, source: str = "<mesh>") -> Surface:
    """Wrap a mesh already in mm, axis along z."""
    _check_units(mesh, source, True)
    _check_axis(mesh, source)
    return Surface(mesh, source, bool(mesh.is_watertight))


def _mesh_from_cloud(path: Path) -> trimesh.Trimesh:
    """A mesh from an oriented point cloud (open3d): normals estimated where missing and turned towards the
    front (+z), then ball-pivoting at multiples of the mean point spacing."""
    import open3d as o3d
    pcd = o3d.io.read_point_cloud(str(path), remove_nan_points=False, remove_infinite_points=False)
    total = len(pcd.points)
    pcd = pcd.remove_non_finite_points()
    if len(pcd.points) < total:
        log.warning("%s: %d points with non-finite coordinates (NaN or inf) dropped, of %d", path.name,
                    total - len(pcd.points), total)
    if len(pcd.points) < 100:
        raise InputError(f"{path}: the file holds {len(pcd.points)} points, no mesh and too few points for a "
                         "surface (need at least 100)")
    if not pcd.has_normals():
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(20))
    pcd.orient_normals_to_align_with_direction(np.array([0.0, 0.0, 1.0]))
    d = float(np.mean(pcd.compute_nearest_neighbor_distance()))
    radii = o3d.utility.DoubleVector([1.5 * d, 3 * d, 6 * d])
    tri = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(pcd, radii)
    if len(tri.triangles) == 0:
        raise InputError(f"{path}: no surface could be reconstructed from the point cloud")
    return trimesh.Trimesh(np.asarray(tri.vertices), np.asarray(tri.triangles), process=True)


def sample_cloud(surface: Surface, spacing_mm: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """An even point cloud on the mesh: points (k, 3) [mm] about ``spacing_mm`` apart and their outward
    normals (k, 3); deterministic for a seed."""
    if not spacing_mm > 0:
        raise InputError(f"spacing = {spacing_mm!r} mm: expected a positive spacing")
    count = int(np.ceil(surface.mesh.area / spacing_mm ** 2))
    if count > 5_000_000:
        raise InputError(f"spacing {spacing_mm} mm gives {count} points: use a larger spacing")
    pts, faces = trimesh.sample.sample_surface_even(surface.mesh, count, radius=spacing_mm * 0.7, seed=seed)
    normals = surface.mesh.face_normals[faces]
    if not surface.watertight:
        # Open meshes have no inside: orient against the wheel's front (+z) instead.
        normals = np.where((normals[:, 2] < 0)[:, None], -normals, normals)
    return pts, normals


def save_cloud(path: str | Path, points: np.ndarray, normals: np.ndarray) -> None:
    """Write an oriented point cloud (PLY or PCD) with open3d."""
    import open3d as o3d
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float)))
    pcd.normals = o3d.utility.Vector3dVector(np.asarray(normals, float))
    o3d.io.write_point_cloud(str(path), pcd)
