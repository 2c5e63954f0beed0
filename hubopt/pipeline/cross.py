"""Cross passes: straight passes in another direction where the sweep family's passes cannot feed with the tool
clear of the part (:func:`cross_cells`).

The plan's passes follow the sweep curves (arcs about the axis by default).  Where a spoke meets the rim or the
hub ring, a tool feeding along the arc strikes a wall with its plate or housing on either tilt side, while a
tool feeding across (along the spoke, say) stays clear: the reachability map (:mod:`hubopt.pipeline.reach`)
finds these points as reachable, but not along the passes; the sweep's sub-regions then leave out their patches
as large as the disc or larger (:func:`sweep_where_along`).  Those points are grouped by the
sweep's sub-region and by squares of ``[plan] cross_tile_mm`` (across a ring, the lines of a square then run within
its turn of the radius, and each spacing NLP stays the size of a square), and joined into patches; each patch gets
the straight feed direction (every 45 degrees; the sense sets the disc's side) that keeps the tool clear at most of
its group's points, is segmented by lines in that direction and planned as sub-regions of their own
(:func:`~hubopt.pipeline.cells.plan_cells`), topping up what the sweep's passes grind there: the base depth is
the sweep's own prediction of its passes' stations where the map finds the tool posed there clear feeding along
them (at the others the sweep's passes strike the part and are left out,
:func:`~hubopt.motion.trajectory.clear_trajectory`).  The cross sub-regions are numbered after the sweep's; the
sequencing, the tool clearance, the feed refinement and the verifier treat them as any other.

With ``[plan] cross = "beside"`` a terrace between two walls (a rim's step) is first offered to passes along the
sweep curves with the disc tilted beside them: its body then hangs over the lower side of the step instead of
spanning the terrace.  The pose is the paper's turned about the face normal (an eighth of a turn, then a quarter
turn: :data:`BESIDE_RAD`), so its footprint is turned too (at a quarter turn, on a plane, 42.5 mm long along the
pass and 6.75 mm wide across it), and the spacing stage measures its profiles with it; the passes carry the
tilt direction, so a zig-zag keeps the disc on one side.
"""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import shapely
from scipy.spatial import cKDTree

from ..errors import InputError
from ..geometry.segmentation import Lines, Segmentation, segment
from ..measure.prior import Prior
from ..model.contact import tilt_direction
from .cells import CellPlans, plan_cells
from .config import Config
from .reach import DIRECTIONS, Reach

if TYPE_CHECKING:
    from .plan import Layout

log = logging.getLogger(__name__)

CROSS_ANGLES_DEG = tuple(360.0 * k / DIRECTIONS for k in range(DIRECTIONS))
"""The feed directions [deg from x] a patch may be ground along, the reachability map's: the sense counts, since
the tilted disc lies ahead of its contact edge or behind it, and the spacing stage's profiles are measured with
the disc where the direction puts it."""


BESIDE_RAD = ((np.pi / 4, -np.pi / 4), (np.pi / 2, -np.pi / 2))
"""The tilt azimuths [rad] of passes along the sweep curves with the disc beside them (``[plan] cross =
"beside"``), tried in turn: its tilt direction turned an eighth of a turn from the curves' direction (the disc
behind and beside; a footprint 30 mm wide, its cross profile smooth), then a quarter turn (the disc beside; 7 mm
wide, its profile ending in a step at the rim: an even depth needs passes close together), each to either side."""


@dataclass(frozen=True)
class CrossPatch:
    """A patch of the face ground by cross passes: region (shapely, wheel plane, mm); angle_deg: the lines'
    feed direction [deg from x, 0-315], or None for passes along the sweep curves; clear_share: the share of the
    patch's reach points still to cover where the tool posed so is clear; segmentation: the patch's sub-regions
    (numbered after the sweep's); azimuth_deg: the disc's tilt azimuth from the passes' direction [deg] (0: the
    paper's pose, +-45 or +-90: beside the passes, :func:`~hubopt.model.contact.tool_axes`)."""

    region: shapely.Geometry = field(repr=False)
    angle_deg: float | None
    clear_share: float
    segmentation: Segmentation = field(repr=False)
    azimuth_deg: float = 0.0


@dataclass(frozen=True)
class Cross:
    """The cross passes' result: cells, the sweep's and the patches' sub-regions' plans together; patches;
    reach: the map with ``along_cross`` true where a patch's direction keeps the tool clear."""

    cells: CellPlans
    patches: tuple[CrossPatch, ...]
    reach: Reach = field(repr=False)


def _patch_regions(face_region: shapely.Geometry, points_xy: np.ndarray, spacing_mm: float, min_mm2: float
                   ) -> list[shapely.Geometry]:
    """The connected patches (polygons, mm) of the face covered by the squares of side ``spacing_mm`` around
    ``points_xy`` (k, 2), each at least ``min_mm2``, largest first."""
    if not len(points_xy):
        return []
    h = spacing_mm / 2
    boxes = shapely.box(points_xy[:, 0] - h, points_xy[:, 1] - h, points_xy[:, 0] + h, points_xy[:, 1] + h)
    # closed by half a square and simplified, so that the lines' segmentation does not cut the squares' steps
    # into slivers
    cover = shapely.unary_union(boxes).buffer(h).buffer(-h).simplify(spacing_mm)
    cover = shapely.intersection(cover, face_region)
    parts = [g for g in getattr(cover, "geoms", [cover]) if g.geom_type == "Polygon" and g.area >= min_mm2]
    return sorted(parts, key=lambda g: (-g.area, g.centroid.x, g.centroid.y))


def sweep_where_along(layout: Layout, config: Config, reach: Reach) -> Layout:
    """The layout with the sweep's sub-regions only where its passes can grind: the face less the patches of the
    reach map's points that no pose along the sweep's curves keeps clear and pressing (squares of the map's
    spacing, closed by half a square: :func:`_patch_regions`) of at least the disc's area, segmented by the
    sweep family.  Passes planned over such a patch would strike the part there and be left out (or rest their
    pad on the part around it), leaving their neighbours' depth short; the patch is the cross passes'.  A smaller
    patch (a window's corner) stays in the sweep's sub-regions: cut out, it would split them into slivers of
    passes, and the clearance turns or leaves out the few waypoints there.  The layout as it is when ``[plan]
    cross = "off"``, when the map was not tested along the passes, when no patch is that large, or when the rest
    cannot be segmented."""
    along = reach.along_passes
    if config.plan.cross == "off" or along is None or along.all() or not along.any():
        return layout
    cfg = config.plan
    least = np.pi * config.process.disc_radius_mm ** 2
    parts = _patch_regions(layout.face.region, reach.points_mm[~along, :2], reach.spacing_mm, least)
    if not parts:
        return layout
    region = shapely.difference(layout.face.region, shapely.unary_union(parts))
    if region.is_empty:
        return layout
    try:
        seg = segment(region, cfg.sweep_family(), cfg.r_mm, min_width_mm=2 * config.process.disc_radius_mm)
    except InputError as exc:
        log.info("sweep: its passes left over the whole face (%s)", exc)
        return layout
    log.info("sweep: %d sub-regions over %.0f of the face's %.0f mm^2, where a pose along its curves is clear and "
             "presses the face (%d over the whole face)", len(seg.cells), region.area, layout.face.region.area,
             len(layout.segmentation.cells))
    return dataclasses.replace(layout, segmentation=seg)


def _sub_regions(layout: Layout, points_xy: np.ndarray) -> tuple[np.ndarray, dict[int, shapely.Geometry]]:
    """For points (k, 2) [mm]: the index (k,) of the sweep's sub-region each lies in (the first in the
    segmentation's order, where two overlap; -1: none), and the outlines of those sub-regions by index."""
    seg = layout.segmentation
    polygons = [cell.polygon(seg.r_mm) for cell in seg.cells]
    cell_of = np.full(len(points_xy), -1)
    for j, polygon in enumerate(polygons):
        cell_of[(cell_of < 0) & shapely.contains_xy(polygon, points_xy[:, 0], points_xy[:, 1])] = j
    # the union of a sub-region's bands has pinholes where neighbouring curves' polylines part: closed by a sweep
    # spacing, so that the lines' segmentation does not cut them into slivers
    outlines = {j: polygons[j].buffer(seg.r_mm).buffer(-seg.r_mm).simplify(seg.r_mm / 2)
                for j in np.unique(cell_of[cell_of >= 0])}
    return cell_of, outlines


def _tiles(layout: Layout, points_xy: np.ndarray, tile_mm: float | None,
           sub_regions: tuple[np.ndarray, dict[int, shapely.Geometry]]) -> list[tuple[np.ndarray, shapely.Geometry]]:
    """The points (k, 2) [mm] grouped by the sweep's sub-region they lie in (``sub_regions``: from
    :func:`_sub_regions`) and by squares of side ``tile_mm`` (a grid from the origin; None: by sub-region alone):
    [(indices into the points, the group's region: the square, within the sub-region and the face)], in the order
    of (sub-region, square).  A point of no sub-region is grouped by its square alone."""
    cell_of, outlines = sub_regions
    square = np.zeros((len(points_xy), 2), int) if tile_mm is None else np.floor(points_xy / tile_mm).astype(int)
    keys = np.column_stack([cell_of, square])
    out = []
    for key in np.unique(keys, axis=0):
        group = np.flatnonzero(np.all(keys == key, axis=1))
        region = layout.face.region
        if tile_mm is not None:
            box = shapely.box(key[1] * tile_mm, key[2] * tile_mm, (key[1] + 1) * tile_mm, (key[2] + 1) * tile_mm)
            region = shapely.intersection(box, region)
        if key[0] >= 0:
            region = shapely.intersection(region, outlines[key[0]])
        out.append((group, region))
    return out


def cross_cells(layout: Layout, config: Config, first: CellPlans, reach: Reach, progress: bool = False,
                prior: Prior | None = None) -> Cross:
    """The sweep's sub-region plans ``first`` with cross passes added where the reachability map ``reach``
    finds the face reachable but not along the sweep's passes (see the module's docstring).  With ``[plan]
    cross = "beside"``, the points of each sweep sub-region are first offered to passes along the sweep curves
    with the disc tilted beside them (each azimuth of :data:`BESIDE_RAD` in turn, to the side that keeps the tool
    clear at most of them).  The points left are grouped by the sweep's sub-region they lie in and by squares of
    side ``[plan] cross_tile_mm`` (:func:`_tiles`); in each group the directions are taken greedily: the one that
    keeps the tool clear at most of the group's points still to cover first, its points joined into patches (each
    of at least ``min_cell_mm2``), then the next for the points left.  Each patch tops up the depth of the
    sweep's passes and the patches planned before it.  ``[plan] cross = "off"``, or no such patch: ``first`` as
    it is.  prior : the depth the face already has (a rework), counted in the patches' base depth."""
    cfg, p = config.plan, config.process
    if cfg.cross == "off" or reach.along_passes is None or reach.normals is None:
        return Cross(first, (), reach)
    todo = reach.reachable & ~reach.along_passes
    if not todo.any():
        return Cross(first, (), reach)
    clear = layout.face.clearance(config.tool, p)
    idx = np.flatnonzero(todo)
    pts, nrm = reach.points_mm[idx], reach.normals[idx]
    ok = {}                                     # angle -> (k,) the tool clear feeding that way
    for angle in CROSS_ANGLES_DEG:
        d = np.tile([np.cos(np.radians(angle)), np.sin(np.radians(angle)), 0.0], (len(idx), 1))
        ok[angle] = ~clear.collides(pts, nrm, d, p)
    family = layout.segmentation.family
    beside = {}                                 # azimuth -> (k,) the tool clear along the sweep, the disc beside
    if cfg.cross == "beside":
        along = np.column_stack([family.directions(family.strip_coords(pts[:, :2])[0])[0], np.zeros(len(idx))])
        for az in np.ravel(BESIDE_RAD):
            beside[az] = ~clear.collides(pts, nrm, tilt_direction(nrm, along, az), p)
    # The base depth at the map's points: the sweep's passes grind where the tool posed on them is clear feeding
    # along them (elsewhere they are left out), then each patch planned adds its own.
    tree = cKDTree(reach.points_mm[:, :2])
    base = first.prediction.kept(lambda xy: reach.along_passes[tree.query(xy)[1]]).depth(reach.points_mm[:, :2])
    if prior is not None:
        base = base + prior.at(reach.points_mm)
    state = _Growing(layout, config, first, reach, base, progress, idx)
    least = max(int(np.ceil(cfg.min_cell_mm2 / reach.spacing_mm ** 2)), 1)
    left = np.ones(len(idx), bool)              # the points no patch has taken yet

    def still_left(group: np.ndarray) -> np.ndarray:
        rest = np.zeros(len(idx), bool)
        rest[group] = True
        return rest & left

    subs = _sub_regions(layout, pts[:, :2])
    for group, region_of in (_tiles(layout, pts[:, :2], None, subs) if beside else ()):
        for sides in BESIDE_RAD:
            rest = still_left(group)
            az = max(sides, key=lambda a: (int(np.sum(beside[a] & rest)), a))
            mine = rest & beside[az]
            if mine.sum() < least:
                continue
            left &= ~mine
            state.add(mine, region_of, family, None, az)
    for group, region_of in _tiles(layout, pts[:, :2], cfg.cross_tile_mm, subs):
        rest = still_left(group)
        while True:
            angle = max(CROSS_ANGLES_DEG, key=lambda a: (int(np.sum(ok[a] & rest)), -a))
            mine = ok[angle] & rest
            if mine.sum() < least:
                break
            rest &= ~mine
            state.add(mine, region_of, Lines(float(np.radians(angle))), float(angle), 0.0)
    if not state.patches:
        return Cross(first, (), reach)
    out = dataclasses.replace(reach, along_cross=state.along)
    log.info("cross passes: %d patches; %.1f %% of the face reachable along the passes (%.1f %% along the sweep's "
             "alone)", len(state.patches), 100 * out.along_share, 100 * reach.sweep_share)
    return Cross(CellPlans(state.plans, state.passes, state.prediction), tuple(state.patches), out)


class _Growing:
    """The cross stage's plans as its patches are added: the plans and passes by cell index, the prediction,
    the base depth at the reach map's points, which of them a patch grinds clear, the patches.  ``idx``: the map's
    indices of the points to cover, which :meth:`add` selects from."""

    def __init__(self, layout: Layout, config: Config, first: CellPlans, reach: Reach, base: np.ndarray,
                 progress: bool, idx: np.ndarray):
        self.layout, self.config, self.reach, self.base, self.progress = layout, config, reach, base, progress
        self.idx, self.pts = idx, reach.points_mm[idx]
        self.plans, self.passes = dict(first.plans), dict(first.passes)
        self.prediction = first.prediction
        self.offset = 1 + max((c.index for c in layout.segmentation.cells), default=-1)
        self.along = np.zeros(len(reach.points_mm), bool)
        self.patches: list[CrossPatch] = []

    def add(self, mine: np.ndarray, region_of: shapely.Geometry, family, angle_deg: float | None,
            azimuth_rad: float) -> None:
        """Plan the patches of the points ``mine`` (a mask over ``idx``) within ``region_of``: passes of
        ``family`` (lines at ``angle_deg``, or the sweep's curves for None), the disc at ``azimuth_rad``."""
        cfg, reach, idx, pts = self.config.plan, self.reach, self.idx, self.pts
        way = f"lines at {angle_deg:g} deg" if angle_deg is not None else \
            f"the sweep curves, the disc beside them ({np.degrees(azimuth_rad):+.0f} deg)"
        for region in _patch_regions(region_of, pts[mine, :2], reach.spacing_mm, cfg.min_cell_mm2):
            in_region = shapely.contains_xy(region, pts[:, 0], pts[:, 1])
            inside = mine & in_region
            try:
                seg = segment(region, family, cfg.r_mm)
            except InputError as exc:
                log.info("cross passes: a patch of %.0f mm^2 is not segmented (%s)", region.area, exc)
                continue
            seg = dataclasses.replace(seg, cells=tuple(dataclasses.replace(c, index=c.index + self.offset)
                                                       for c in seg.cells))
            self.offset += len(seg.cells)
            try:
                planned = plan_cells(seg, self.layout.face, self.layout.lifter, self.config, self.progress,
                                     prior=Prior(reach.points_mm, self.base), azimuth_rad=azimuth_rad)
            except InputError as exc:       # nothing short in the patch, or no sub-region big enough
                log.info("cross passes: a patch of %.0f mm^2 along %s gets none (%s)", region.area, way, exc)
                continue
            self.plans.update(planned.plans)
            self.passes.update(planned.passes)
            self.prediction = self.prediction.joined(planned.prediction)
            self.base = self.base + planned.prediction.depth(reach.points_mm[:, :2])
            self.along[idx[inside]] = True
            self.patches.append(CrossPatch(region, angle_deg, float(inside.sum() / max(in_region.sum(), 1)), seg,
                                           float(np.degrees(azimuth_rad))))
            log.info("cross passes: a patch of %.0f mm^2 along %s: %d sub-regions, %d passes", region.area, way,
                     len(planned.passes), sum(len(v) for v in planned.passes.values()))
