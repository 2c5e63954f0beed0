"""Passes on the 3-D surface: per cell, unbroken polylines along sweep curves at chosen levels (points
spaced ds, with surface normals), the four zig-zag path types of the paper's Fig. 2, and the plain raster
without segmentation (the paper's case A) for comparison."""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field

import numpy as np
import shapely
import trimesh

from ..errors import InputError
from .segmentation import Cell, Segmentation, SweepSegment, _overlap, level_segments, region_edges

log = logging.getLogger(__name__)

PATH_TYPES = (1, 2, 3, 4)
"""1: start at the start of the first pass; 2: at the end of the first pass; 3: at the start of the last
pass; 4: at the end of the last pass (passes ordered by level; start/end in the family's direction)."""


@dataclass(frozen=True)
class Pass:
    """One pass: points (n, 3) [mm] on the surface spaced ds along it, outward unit normals (n, 3), the
    planned feed at each point (n,) [mm/s] once a dwell plan is attached (None before), and the disc's tilt
    direction at each point (n, 3) (unit, in the tangent plane, from the disc's centre towards its contact
    edge: :func:`hubopt.model.contact.tilt_direction`), or None where the disc tilts along the travel (the
    paper's pose).  A tilt direction is the pass's own: run backwards, the disc stays on the same side."""

    cell: int
    level: float
    points_mm: np.ndarray
    normals: np.ndarray
    closed: bool = False
    feed_mm_s: np.ndarray | None = None
    tilt_dir: np.ndarray | None = None

    def with_feed(self, feed_mm_s: np.ndarray) -> "Pass":
        """The pass with a planned feed (n,) [mm/s] at its points; InputError unless n positive numbers."""
        f = np.asarray(feed_mm_s, float)
        if f.shape != (len(self.points_mm),) or not (np.isfinite(f).all() and (f > 0).all()):
            raise InputError(f"pass at level {self.level:.3f}: feed must be {len(self.points_mm)} positive numbers")
        return dataclasses.replace(self, feed_mm_s=f)

    def with_tilt(self, tilt_dir: np.ndarray) -> "Pass":
        """The pass with the disc's tilt direction (n, 3) at its points."""
        t = np.asarray(tilt_dir, float)
        if t.shape != self.points_mm.shape or not np.isfinite(t).all():
            raise InputError(f"pass at level {self.level:.3f}: tilt directions must be {len(self.points_mm)} "
                             "finite 3-vectors")
        return dataclasses.replace(self, tilt_dir=t)

    @property
    def start(self) -> np.ndarray:
        return self.points_mm[0]

    @property
    def end(self) -> np.ndarray:
        return self.points_mm[-1]

    @property
    def length_mm(self) -> float:
        return float(np.linalg.norm(np.diff(self.points_mm, axis=0), axis=1).sum())

    def reversed(self) -> "Pass":
        def back(a):
            return None if a is None else a[::-1].copy()
        return dataclasses.replace(self, points_mm=back(self.points_mm), normals=back(self.normals),
                                   feed_mm_s=back(self.feed_mm_s), tilt_dir=back(self.tilt_dir))


class SurfaceLifter:
    """Maps wheel-plane points onto the face mesh by casting rays down the axis (first hit from above).

    Normals come from a normal map: the facet normals of the first hits on a regular grid of ``grid_mm``,
    Gaussian-smoothed over ``normal_sigma_mm`` (weighted by where the face is) and interpolated.  The tool
    rests on the surface over its patch, so its normal is the surface's at that scale; interpolated vertex
    normals are not: on a mesh of long triangles (a CAD export, a solid of revolution) they blend a crease
    into the flat facets beside it (several degrees a few mm beside a window's edge), which rolls the tilted
    disc and moves its patch by some 20 mm across the feed.
    """

    def __init__(self, mesh: trimesh.Trimesh, normal_sigma_mm: float = 2.0, grid_mm: float = 1.0):
        self.mesh = mesh
        self.top = float(mesh.bounds[1, 2]) + 10.0
        self.normal_sigma_mm = float(normal_sigma_mm)
        self.grid_mm = float(grid_mm)
        self._map = None

    def _first_hits(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(points (k, 3), facet normals (k, 3), hit (k,)) of the first hits from above."""
        xy = np.asarray(xy, float)
        o = np.column_stack([xy, np.full(len(xy), self.top)])
        d = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
        tri, ray = self.mesh.ray.intersects_id(o, d, multiple_hits=True)[:2]
        pts = np.full((len(xy), 3), np.nan)
        nrm = np.full((len(xy), 3), np.nan)
        if len(ray):
            v0 = self.mesh.vertices[self.mesh.faces[tri, 0]]
            fn = self.mesh.face_normals[tri]
            denom = fn[:, 2]
            ok = np.abs(denom) > 1e-12
            # o + t (0, 0, -1) on the triangle's plane: t = n . (v0 - o) / (-n_z), in float64.
            t = np.where(ok, np.einsum("ij,ij->i", v0 - o[ray], fn) / np.where(ok, -denom, 1.0), np.inf)
            best = np.full(len(xy), np.inf)
            np.minimum.at(best, ray, t)
            first = ok & (t == best[ray])
            ray_f = ray[first]
            pts[ray_f] = o[ray_f] + best[ray_f, None] * np.array([0.0, 0.0, -1.0])
            n = fn[first]
            nrm[ray_f] = np.where((n[:, 2] < 0)[:, None], -n, n)
        return pts, nrm, np.isfinite(pts[:, 0])

    def _normal_map(self):
        if self._map is None:
            from scipy.ndimage import gaussian_filter
            g = self.grid_mm
            (x0, y0, _), (x1, y1, _) = self.mesh.bounds
            xs = np.arange(x0 - 2 * g, x1 + 2 * g, g)
            ys = np.arange(y0 - 2 * g, y1 + 2 * g, g)
            X, Y = np.meshgrid(xs, ys, indexing="ij")
            _, n, hit = self._first_hits(np.column_stack([X.ravel(), Y.ravel()]))
            n = np.where(hit[:, None], n, 0.0).reshape(X.shape + (3,))
            w = hit.astype(float).reshape(X.shape)
            sig = self.normal_sigma_mm / g
            sm = np.stack([gaussian_filter(n[..., k], sig, mode="constant") for k in range(3)], axis=-1)
            ws = gaussian_filter(w, sig, mode="constant")
            self._map = (xs, ys, sm / np.maximum(ws, 1e-12)[..., None])
        return self._map

    def smooth_normals(self, xy: np.ndarray) -> np.ndarray:
        """Normals (k, 3) of the normal map at wheel-plane points (k, 2) (bilinear)."""
        from scipy.ndimage import map_coordinates
        xs, ys, field_ = self._normal_map()
        xy = np.asarray(xy, float)
        coords = np.vstack([(xy[:, 0] - xs[0]) / self.grid_mm, (xy[:, 1] - ys[0]) / self.grid_mm])
        n = np.column_stack([map_coordinates(field_[..., k], coords, order=1, mode="nearest") for k in range(3)])
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)

    def lift(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """xy (k, 2) -> points (k, 3) [mm], normals (k, 3), hit (k,) bool (False: no surface under xy)."""
        xy = np.asarray(xy, float)
        pts, facet, hit = self._first_hits(xy)
        nrm = np.full_like(pts, np.nan)
        if hit.any():
            nrm[hit] = facet[hit] if self.normal_sigma_mm <= 0 else self.smooth_normals(xy[hit])
        return pts, nrm, hit


def polyline_on_surface(xy: np.ndarray, lifter: SurfaceLifter, ds_mm: float, cell: int = -1, level: float = 0.0,
                        closed: bool = False) -> Pass:
    """Lift a 2-D polyline (k, 2) onto the surface and resample it at ``ds_mm`` of 3-D arc length; every
    point is lifted again, so every point lies on the mesh."""
    fine = _densify(np.asarray(xy, float), min(ds_mm / 4, 0.25))
    p3, _, hit = lifter.lift(fine)
    if not hit.all():
        fine, p3 = fine[hit], p3[hit]
    if len(fine) < 2:
        raise InputError(f"a pass at level {level:.3f} does not lie on the face mesh")
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p3, axis=0), axis=1))])
    n = max(int(np.round(s[-1] / ds_mm)), 1)
    targets = np.linspace(0.0, s[-1], n + 1)
    xy_s = np.column_stack([np.interp(targets, s, fine[:, 0]), np.interp(targets, s, fine[:, 1])])
    pts, nrm, hit = lifter.lift(xy_s)
    return Pass(cell, level, pts[hit], nrm[hit], closed)


def _densify(xy: np.ndarray, step: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    out = [xy[:1]]
    for a, b, L in zip(xy[:-1], xy[1:], seg):
        k = max(int(np.ceil(L / step)), 1)
        out.append(a + (b - a) * (np.arange(1, k + 1) / k)[:, None])
    return np.vstack(out)


def cell_levels(seg: Segmentation, cell: Cell) -> tuple[float, float]:
    """(lowest, highest) sweep level [mm of phi] of a cell's segments."""
    return cell.segments[0].level, cell.segments[-1].level


def pass_segment(seg: Segmentation, cell: Cell, level: float, step_mm: float = 0.5) -> SweepSegment:
    """The piece of the sweep curve at ``level`` (inside the cell's level range) that belongs to the cell:
    the one overlapping the cell's segment at the nearest sampled level."""
    lo, hi = cell_levels(seg, cell)
    if not (lo - 1e-9 <= level <= hi + 1e-9):
        raise InputError(f"pass level {level:.4f} is outside cell {cell.index}'s levels [{lo:.4f}, {hi:.4f}]")
    near = min(cell.segments, key=lambda s: abs(s.level - level))
    if abs(near.level - level) < 1e-12:
        return near
    family = seg.family
    cands = level_segments(family, level, near.curve, seg.region, region_edges(seg.region), step_mm)
    for c in cands:
        if c.component == near.component and (c.closed or near.closed or
                                               _overlap(c.interval, near.interval, family.period)):
            return c
    return near


def cell_passes(seg: Segmentation, cell: Cell, levels: np.ndarray, lifter: SurfaceLifter, ds_mm: float
                ) -> list[Pass]:
    """The passes of a cell at the given sweep levels (ascending), each unbroken, on the surface.  A pass whose
    curve finds no surface under it (the projection covers a crack or a sliver of the mesh that the face's
    triangles do not) is moved to the nearest level within 2 mm and the cell's range that does; failing that,
    InputError says what is wrong with the model."""
    out = []
    lo, hi = cell_levels(seg, cell)
    for lv in np.asarray(levels, float):
        tries = [float(lv)] + [float(np.clip(lv + d, lo, hi)) for d in (0.5, -0.5, 1.0, -1.0, 2.0, -2.0)]
        for level in tries:
            s = pass_segment(seg, cell, level)
            try:
                out.append(polyline_on_surface(s.line, lifter, ds_mm, cell.index, level, s.closed))
                break
            except InputError:
                continue
        else:
            raise InputError(f"sub-region {cell.index}: no surface of the face under its pass at level {lv:.3f} mm "
                             "(nor within 2 mm of it): the face's projection there covers a gap between its "
                             "triangles, so the mesh has holes or shells that do not meet; repair the export, or "
                             "raise [face] min_hole_mm2 to leave such slivers out of the face")
        if level != lv:
            log.info("sub-region %d: its pass at level %.3f mm moved to %.3f mm, where the face's mesh lies under it",
                     cell.index, lv, level)
    return out


def centred_levels(lo: float, hi: float, gap_mm: float) -> np.ndarray:
    """Levels ``gap_mm`` apart centred in [lo, hi]: ceil((hi - lo) / gap) of them, at least one."""
    if not gap_mm > 0:
        raise InputError(f"pass gap = {gap_mm!r} mm: expected a positive gap")
    k = max(int(np.ceil((hi - lo) / gap_mm - 1e-9)), 1)
    return (lo + hi) / 2 - (k - 1) * gap_mm / 2 + gap_mm * np.arange(k)


def evenly_spaced_levels(seg: Segmentation, cell: Cell, gap_mm: float) -> np.ndarray:
    """Levels for passes ``gap_mm`` apart, centred in the cell's level range (see :func:`centred_levels`)."""
    return centred_levels(*cell_levels(seg, cell), gap_mm)


@dataclass(frozen=True)
class CellPath:
    """A cell's zig-zag: its passes in grinding order and direction, and the in-contact connecting moves.

    path_type : 1-4 (see PATH_TYPES); connectors : list of (2, 3) [mm] moves from one pass's end to the next
    pass's start (on the surface, in contact).
    """

    cell: int
    path_type: int
    passes: tuple[Pass, ...]
    connectors: tuple[np.ndarray, ...] = field(repr=False)

    @property
    def start(self) -> np.ndarray:
        return self.passes[0].start

    @property
    def end(self) -> np.ndarray:
        return self.passes[-1].end

    @property
    def contact_length_mm(self) -> float:
        return (sum(p.length_mm for p in self.passes)
                + sum(float(np.linalg.norm(c[1] - c[0])) for c in self.connectors))


def zigzag(passes: list[Pass], path_type: int) -> CellPath:
    """Join a cell's passes (ordered by level) into one zig-zag of the given type (paper Fig. 2)."""
    if path_type not in PATH_TYPES:
        raise InputError(f"path type = {path_type!r}: expected one of {PATH_TYPES}")
    if not passes:
        raise InputError("a cell path needs at least one pass")
    order = list(passes) if path_type in (1, 2) else list(passes)[::-1]
    forward = path_type in (1, 3)
    out = []
    for k, p in enumerate(order):
        out.append(p if (forward == (k % 2 == 0)) else p.reversed())
    conn = tuple(np.vstack([a.end, b.start]) for a, b in zip(out[:-1], out[1:]))
    return CellPath(passes[0].cell, path_type, tuple(out), conn)


def path_ends(passes: list[Pass]) -> np.ndarray:
    """Start and end (4, 2, 3) [mm] of each of the four path types of a cell (row t - 1 for type t)."""
    first, last = passes[0], passes[-1]
    return ends_from_corners(first.start, first.end, last.start, last.end, len(passes))


def cell_ends(cells: list[list[Pass]]) -> np.ndarray:
    """The ends (n, 4, 2, 3) [mm] of the four path types of every cell (see :func:`path_ends`): what
    :func:`hubopt.planning.sequencing.sequence` takes."""
    return np.array([path_ends(p) for p in cells]).reshape(-1, 4, 2, 3)


@dataclass(frozen=True)
class Raster:
    """The plain raster over the whole face (no segmentation): pieces in grinding order and the lifts.

    pieces : passes in order (zig-zag over levels); lifted : (len(pieces) - 1,) bool, whether the move from
    piece k to k + 1 leaves the face (a lift) or stays in contact (a short move inside the region).
    """

    pieces: tuple[Pass, ...]
    lifted: np.ndarray

    @property
    def lifts(self) -> int:
        return int(self.lifted.sum())


def raster(seg_family, region: shapely.Geometry, gap_mm: float, lifter: SurfaceLifter, ds_mm: float,
           min_piece_mm: float = 1.0) -> Raster:
    """Passes ``gap_mm`` apart across the whole region; the tool lifts wherever a pass crosses a hole."""
    lo, hi = seg_family.level_range(region)
    levels = centred_levels(lo, hi, gap_mm)
    edges = region_edges(region)
    pieces: list[Pass] = []
    for i, lv in enumerate(levels):
        segs = sorted(level_segments(seg_family, float(lv), i, region, edges),
                      key=lambda s: s.interval[0])
        segs = [s for s in segs if s.length_mm >= min_piece_mm]
        if i % 2:
            segs = segs[::-1]
        for s in segs:
            p = polyline_on_surface(s.line, lifter, ds_mm, -1, float(lv), s.closed)
            pieces.append(p.reversed() if i % 2 else p)
    grown = region.buffer(1e-3)
    lifted = np.array([not is_contact_move(a.end, b.start, grown, gap_mm) for a, b in zip(pieces[:-1], pieces[1:])],
                      dtype=bool)
    return Raster(tuple(pieces), lifted)


def is_contact_move(a: np.ndarray, b: np.ndarray, region: shapely.Geometry, gap_mm: float) -> bool:
    """Whether the tool can go from a to b [mm] without lifting: at most 1.5 pass gaps apart in the wheel
    plane and the straight move stays on the face (``region``, slightly grown)."""
    if np.linalg.norm(np.asarray(b)[:2] - np.asarray(a)[:2]) > 1.5 * gap_mm:
        return False
    return bool(region.contains(shapely.LineString([np.asarray(a)[:2], np.asarray(b)[:2]])))


def count_lifts(paths: list[CellPath], region: shapely.Geometry, gap_mm: float) -> int:
    """Lifts of a sequence of cell paths: every move between consecutive cells that is not a contact move."""
    grown = region.buffer(1e-3)
    return int(sum(not is_contact_move(p.end, q.start, grown, gap_mm) for p, q in zip(paths[:-1], paths[1:])))


def layout_cells(seg: Segmentation, lifter: SurfaceLifter, gap_mm: float, ds_mm: float) -> list[list[Pass]]:
    """Evenly spaced passes (``gap_mm`` apart) in every cell of a segmentation: one list per cell."""
    return [cell_passes(seg, c, evenly_spaced_levels(seg, c, gap_mm), lifter, ds_mm) for c in seg.cells]


def ends_from_corners(first_start, first_end, last_start, last_end, k_passes: int, z: float | None = None
                      ) -> np.ndarray:
    """(4, 2, 3) start/end of the four path types of a cell with ``k_passes`` passes (type t = row t - 1: 1
    starts at the first pass's start, 2 at its end, 3 at the last pass's start, 4 at its end; see
    :func:`zigzag`); ``z`` appended to 2-D corners."""
    pts = [np.append(np.asarray(p, float), z) if z is not None else np.asarray(p, float)
           for p in (first_start, first_end, last_start, last_end)]
    fs, fe, ls, le = pts
    odd = k_passes % 2 == 1
    return np.array([
        [fs, le if odd else ls],     # 1: start of first; after k passes forward again iff k odd
        [fe, ls if odd else le],     # 2: end of first
        [ls, fe if odd else fs],     # 3: start of last
        [le, fs if odd else fe],     # 4: end of last
    ])
