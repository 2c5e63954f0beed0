"""The region to grind: the front face of the hub, chosen by a rule the user can change, and its projection
on the wheel plane (z = 0) as a 2-D region with holes, where the sweep curves are defined (paper Fig. 4)."""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import shapely
import trimesh
from shapely.geometry import Polygon

from ..errors import InputError
from ..model.contact import MeshSurface
from ..model.tool import Clearance, ToolShape
from ..params import ProcessParams, _TomlMixin, choice, spec
from .surface import Surface

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FaceRule(_TomlMixin):
    """Which triangles make the front face: normals within ``cone_deg`` of +z, seen from the front (no
    other part of the model above them), and radius in [r_min_mm, r_max_mm] from the axis."""

    TABLE = "face"

    cone_deg: float = spec(40.0, "deg", "largest angle between a face normal and the wheel axis", lo=0.0,
                           hi=90.0)
    r_min_mm: float = spec(0.0, "mm", "smallest radius from the axis", lo=0.0, lo_open=False)
    r_max_mm: float = spec(1e4, "mm", "largest radius from the axis", lo=0.0)
    visible_only: int = spec(1, "1", "1: only faces seen from the front (ray casting); 0: all", lo=0, hi=1,
                             lo_open=False, hi_open=False)
    min_hole_mm2: float = spec(1.0, "mm^2", "holes and islands of the projection smaller than this are "
                               "dropped", lo=0.0, lo_open=False)
    part: str = choice("wheel", ("wheel", "any"), "wheel: a model that is not round about its axis (outline radius "
                       "spread over 5 %) is refused; any: plates and test coupons too (the axis given with --axis)")


@dataclass(frozen=True)
class Face:
    """The selected front face.

    mesh : trimesh.Trimesh, the selected triangles only; faces : (k,) int, their indices in the surface mesh;
    region : shapely (Multi)Polygon [mm], its projection on the wheel plane.
    """

    surface: Surface = field(repr=False)
    mesh: trimesh.Trimesh = field(repr=False)
    faces: np.ndarray
    region: shapely.Geometry

    @property
    def area_mm2(self) -> float:
        return float(self.region.area)

    @cached_property
    def part_mesh(self) -> trimesh.Trimesh:
        """The whole part as the tool meets it: the part's mesh, with the selected face's triangles replaced by
        the face's mesh where it was smoothed (:func:`smooth_face`)."""
        surface_mesh = self.surface.mesh
        if len(self.mesh.faces) == len(self.faces):
            return surface_mesh
        rest = np.setdiff1d(np.arange(len(surface_mesh.faces)), self.faces)
        return trimesh.util.concatenate([surface_mesh.submesh([rest], append=True), self.mesh])

    def contact_surface(self, pad_thickness_mm: float) -> MeshSurface:
        """What the pad presses on: the whole part (:attr:`part_mesh`), each element's ray cast from the pad's
        top (``pad_thickness_mm`` behind it), so a flange, a window's wall or the hub under the disc is met
        where it stands."""
        cache = self.__dict__.setdefault("_contact", {})
        if pad_thickness_mm not in cache:
            cache[pad_thickness_mm] = MeshSurface(self.part_mesh, backoff_mm=float(pad_thickness_mm))
        return cache[pad_thickness_mm]

    def clearance(self, tool: ToolShape, params: ProcessParams) -> Clearance:
        """The collision tests of the tool's plate and housing against the whole part (built once per tool)."""
        cache = self.__dict__.setdefault("_clearance", {})
        key = (tool, params.pad_thickness_mm, params.disc_radius_mm, params.force_n, params.tilt_rad)
        if key not in cache:
            cache[key] = Clearance(self.part_mesh, tool, params)
        return cache[key]


def select_face(surface: Surface, rule: FaceRule = FaceRule()) -> Face:
    """Select the front face and project it; raise InputError when nothing is selected."""
    m = surface.mesh
    n = m.face_normals
    c = m.triangles_center
    r = np.hypot(c[:, 0], c[:, 1])
    keep = (n[:, 2] >= np.cos(np.radians(rule.cone_deg))) & (r >= rule.r_min_mm) & (r <= rule.r_max_mm)
    idx = np.flatnonzero(keep)
    if idx.size and rule.visible_only:
        origins = c[idx] + 1e-3 * n[idx]
        up = np.tile([0.0, 0.0, 1.0], (idx.size, 1))
        hidden = m.ray.intersects_any(origins, up)
        idx = idx[~hidden]
    if idx.size == 0:
        raise InputError(f"{surface.source}: no triangle faces the front (+z) within {rule.cone_deg:g} deg and "
                         f"radius {rule.r_min_mm:g}-{rule.r_max_mm:g} mm; is the wheel axis along z with the "
                         "face towards +z? (pass axis=... when loading)")
    sub = m.submesh([idx], append=True)
    region = project(sub, rule.min_hole_mm2)
    log.info("face: %d of %d triangles, projected area %.0f mm^2", idx.size, len(m.faces), region.area)
    return Face(surface, sub, idx, region)


def project(mesh: trimesh.Trimesh, min_hole_mm2: float = 1.0) -> shapely.Geometry:
    """The union of the triangles' projections on z = 0, cleaned of holes and islands under min_hole_mm2."""
    tris = mesh.triangles[:, :, :2]
    e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    polys = shapely.polygons(tris[area > 1e-12])
    region = shapely.union_all(polys, grid_size=1e-6)
    # Close hairline cracks between triangles, then restore the outline.
    region = region.buffer(1e-4, quad_segs=2).buffer(-1e-4, quad_segs=2)
    parts = []
    for poly in getattr(region, "geoms", [region]):
        if poly.area < min_hole_mm2:
            continue
        holes = [h for h in poly.interiors if Polygon(h).area >= min_hole_mm2]
        parts.append(Polygon(poly.exterior, holes))
    if not parts:
        raise InputError("the selected face projects to nothing larger than min_hole_mm2")
    out = shapely.union_all(parts)
    return out if out.is_valid else out.buffer(0)


def facet_angle_deg(mesh: trimesh.Trimesh) -> float:
    """Median angle [deg] between neighbouring facets that are neither coplanar (under 0.05 deg) nor a crease
    (over 30 deg): how coarsely a smooth surface is faceted (0 for a mesh of flat parts)."""
    a = np.degrees(mesh.face_adjacency_angles)
    a = a[(a > 0.05) & (a < 30.0)]
    return float(np.median(a)) if a.size else 0.0


def loop_subdivided(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """``mesh`` after one step of Loop subdivision, by Open3D: each triangle cut in four and the vertices moved
    towards their neighbours' average.  Open3D's boundary rule keeps open edges, and vertices where two pieces
    of a face touch, within a fraction of a facet of the mesh (trimesh's ``subdivide_loop`` can move such
    vertices by more than the facets' size)."""
    import open3d as o3d
    om = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(mesh.vertices, float)),
                                   o3d.utility.Vector3iVector(np.asarray(mesh.faces, np.int32)))
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):      # its non-manifold notes
        om = om.subdivide_loop(number_of_iterations=1)
    return trimesh.Trimesh(np.asarray(om.vertices), np.asarray(om.triangles), process=False)


def smooth_face(face: Face, max_facet_deg: float, coarse: str = "smooth", min_hole_mm2: float = 1.0) -> Face:
    """The face as it is when its facets are at most ``max_facet_deg`` [deg] apart (:func:`facet_angle_deg`);
    otherwise refused (``coarse = "refuse"``, with what to do) or Loop-subdivided until they meet it
    (``coarse = "smooth"``)."""
    angle = facet_angle_deg(face.mesh)
    if angle <= max_facet_deg:
        return face
    if coarse == "refuse":
        raise InputError(f"{face.surface.source}: the face mesh is coarse (neighbouring facets {angle:.1f} deg apart, "
                         f"more than max_facet_deg = {max_facet_deg:g}): its faceted normals make the contact "
                         "model jump; export it finer, or set coarse = \"smooth\" in the [plan] table (the default) "
                         "to refine it")
    mesh = face.mesh
    for _ in range(4):
        mesh = loop_subdivided(mesh)
        if facet_angle_deg(mesh) <= max_facet_deg:
            break
    log.info("coarse face: facets %.1f deg apart; Loop-subdivided to %.1f deg (%d triangles)", angle,
             facet_angle_deg(mesh), len(mesh.faces))
    # Loop subdivision pulls the mesh's open edges in: the region is the smoothed mesh's own projection, so every
    # pass over it has the face under it.
    region = project(mesh, min_hole_mm2).intersection(face.region)
    return dataclasses.replace(face, mesh=mesh, region=region if region.is_valid else region.buffer(0))
