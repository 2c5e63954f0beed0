"""Sweep-line segmentation of the face's 2-D projection (paper section 1): a numerical boustrophedon split.

A *sweep family* is a family of curves, the level sets phi(x) = c of a scalar function on the wheel plane:
parallel straight lines (phi = x . n), concentric arcs about the hub axis (phi = |x - centre|, the paper's
best), or any user function (level curves traced by contourpy).  With sweep spacing r the levels are
c_k = phi_min - m + (k + 1/2) r, centred by m in [0, r/2) so that the first and
last curves lie equally far inside the region.  The paper's steps:

1. each sweep curve cut by the region gives its *segments*, each an interval [a, b] of the family's
   coordinate t along the curve (lines: mm along the line; arcs: the angle in rad; user families: arc
   length along a traced level curve);
2. segment p of curve k+1 *overlaps* segment q of curve k when projecting p onto curve k along the
   family's normal gives a common part of positive length with q.  For lines and arcs that projection keeps
   t, so it is an interval test (periodic for arcs); for a user family p is projected onto q's traced curve
   by nearest points (the first-order version of the same);
3. every segment of the first curve starts a sub-region (a *cell*);
4. p joins the cell of q only if p overlaps q alone among curve k and q overlaps p alone among curve k+1;
   otherwise p starts a new cell.

Every cell is a stack of unbroken segments, one per consecutive curve, so parallel passes inside it never
break.  For lines and arcs the crossings of each level with the region's edges are computed in closed form
(vectorised numpy), so a whole hub face segments in well under a second at r = 1 mm.  2-D units: mm.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Callable, ClassVar, Protocol

import numpy as np
import shapely
from shapely.geometry import LineString, Point

from ..errors import InputError

log = logging.getLogger(__name__)

TOL_MM = 1e-6


def region_edges(region: shapely.Geometry) -> tuple[np.ndarray, np.ndarray]:
    """All boundary edges of a (Multi)Polygon: start points (E, 2) and end points (E, 2) [mm]."""
    rings = []
    for poly in getattr(region, "geoms", [region]):
        rings.append(np.asarray(poly.exterior.coords))
        rings.extend(np.asarray(r.coords) for r in poly.interiors)
    A = np.vstack([r[:-1] for r in rings])
    B = np.vstack([r[1:] for r in rings])
    return A[:, :2], B[:, :2]


@dataclass(frozen=True)
class Piece:
    """A segment of one level before it is numbered: interval [a, b] of t on component ``component``."""

    component: int
    a: float
    b: float
    closed: bool


class SweepFamily(Protocol):
    """A family of sweep curves: the level sets of ``phi`` on the wheel plane."""

    name: str
    period: float | None     # period of t (arcs: 2 pi), None when t is not periodic
    min_level_mm: float      # levels at or below this carry no pass (arcs: the axis)
    t_unit: str              # unit of t: "mm" or "rad"
    varying_scale: ClassVar[bool]   # path_scale depends on the level (arcs)

    def phi(self, xy: np.ndarray) -> np.ndarray:
        """Level value (k,) of points (k, 2) [mm]."""
        ...

    def level_range(self, region: shapely.Geometry) -> tuple[float, float]:
        ...

    def edge_range(self, A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) of phi over each boundary edge from A (E, 2) to B (E, 2)."""
        ...

    def pieces(self, level: float, region: shapely.Geometry, edges) -> list[Piece]:
        """Step 1 for one level: its intervals inside the region."""
        ...

    def polyline(self, level: float, piece: Piece, step_mm: float) -> np.ndarray:
        """Points (k, 2) [mm] of a piece, at most ``step_mm`` apart, in the family's direction."""
        ...

    def length(self, level: float, piece: Piece) -> float:
        """Length of a piece [mm]."""
        ...

    # The strip frame (t along the curves, phi across them) that the spacing planners work in.
    def strip_coords(self, xy: np.ndarray, t_ref: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(t (k,), phi (k,)) of wheel-plane points (k, 2) [mm]; a periodic t lies in [t_ref - period/2,
        t_ref + period/2)."""
        ...

    def strip_xy(self, t: np.ndarray, phi: np.ndarray) -> np.ndarray:
        """Wheel-plane points (k, 2) [mm] at strip coordinates t (k,), phi (k,): the inverse of strip_coords."""
        ...

    def path_scale(self, level):
        """Path length per unit of t at ``level`` [mm per t unit] (numpy or CasADi)."""
        ...

    def jacobian(self, level, phi):
        """J (k,): a point at row phi (k,) sees a pass at ``level`` sweep past it J times as fast as the tool
        moves (arcs: L / phi; lines: 1); numpy or CasADi."""
        ...

    def directions(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(along (k, 2), across (k, 2)): unit vectors along the curves and towards larger phi at stations t."""
        ...


def _pairs(ts: np.ndarray) -> list[tuple[float, float]]:
    ts = np.sort(ts)
    return [(float(ts[i]), float(ts[i + 1])) for i in range(0, len(ts) - 1, 2)]


@dataclass(frozen=True)
class Lines:
    """Parallel straight lines at ``angle_rad`` from x; phi = x . n (n the left normal), t = x . d."""

    angle_rad: float = 0.0
    name: str = "lines"
    period: float | None = None
    min_level_mm: float = -np.inf
    t_unit: str = "mm"
    varying_scale: ClassVar[bool] = False

    @property
    def direction(self) -> np.ndarray:
        return np.array([np.cos(self.angle_rad), np.sin(self.angle_rad)])

    @property
    def normal(self) -> np.ndarray:
        return np.array([-np.sin(self.angle_rad), np.cos(self.angle_rad)])

    def phi(self, xy):
        return np.asarray(xy, float) @ self.normal

    def level_range(self, region):
        v = region_edges(region)[0] @ self.normal
        return float(v.min()), float(v.max())

    def edge_range(self, A, B):
        """(min, max) of phi (E,) over each boundary edge."""
        pa, pb = A @ self.normal, B @ self.normal
        return np.minimum(pa, pb), np.maximum(pa, pb)

    def pieces(self, level, region, edges):
        A, B = edges
        pa, pb = A @ self.normal - level, B @ self.normal - level
        # Half-open rule at vertices: an edge crosses when its ends are on opposite sides, one end may be on.
        hit = (pa <= 0) != (pb <= 0)
        s = pa[hit] / (pa[hit] - pb[hit])
        x = A[hit] + s[:, None] * (B[hit] - A[hit])
        return [Piece(0, a, b, False) for a, b in _pairs(x @ self.direction) if b - a > TOL_MM]

    def polyline(self, level, piece, step_mm):
        k = max(2, int(np.ceil((piece.b - piece.a) / step_mm)) + 1)
        t = np.linspace(piece.a, piece.b, k)
        return level * self.normal + t[:, None] * self.direction

    def length(self, level, piece):
        return piece.b - piece.a

    def strip_coords(self, xy, t_ref=0.0):
        xy = np.atleast_2d(np.asarray(xy, float))
        return xy @ self.direction, xy @ self.normal

    def strip_xy(self, t, phi):
        t, phi = np.asarray(t, float), np.asarray(phi, float)
        return np.outer(t, self.direction) + np.outer(phi, self.normal)

    def path_scale(self, level):
        return 1.0

    def jacobian(self, level, phi):
        return phi * 0.0 + 1.0        # ones shaped like phi (numpy or CasADi)

    def directions(self, t):
        k = np.size(t)
        return np.tile(self.direction, (k, 1)), np.tile(self.normal, (k, 1))


@dataclass(frozen=True)
class Arcs:
    """Concentric circles about ``centre`` (the hub axis); phi = |x - centre|, t = the angle (CCW) [rad]."""

    centre: tuple[float, float] = (0.0, 0.0)
    name: str = "arcs"
    period: float | None = 2 * np.pi
    min_level_mm: float = 1.0
    t_unit: str = "rad"
    varying_scale: ClassVar[bool] = True

    def phi(self, xy):
        return np.hypot(*(np.asarray(xy, float) - self.centre).T)

    def level_range(self, region):
        c = Point(self.centre)
        lo = 0.0 if region.contains(c) else float(region.distance(c))
        return lo, float(self.phi(region_edges(region)[0]).max())

    def edge_range(self, A, B):
        """(min, max) of phi (E,) over each boundary edge: the distance to the segment, the far end."""
        c0 = np.asarray(self.centre, float)
        A, B = A - c0, B - c0
        D = B - A
        s = np.clip(-(A * D).sum(1) / np.maximum((D * D).sum(1), 1e-300), 0.0, 1.0)
        near = np.hypot(*(A + s[:, None] * D).T)
        return near, np.maximum(np.hypot(*A.T), np.hypot(*B.T))

    def pieces(self, level, region, edges):
        if level <= 0:
            return []
        c0 = np.asarray(self.centre, float)
        A, B = edges[0] - c0, edges[1] - c0
        D = B - A
        qa = (D * D).sum(1)
        qb = 2 * (A * D).sum(1)
        qc = (A * A).sum(1) - level * level
        disc = qb * qb - 4 * qa * qc
        ok = (disc > 0) & (qa > 0)
        sq = np.sqrt(np.where(ok, disc, 0.0))
        roots = []
        for sgn in (-1.0, 1.0):
            s = (-qb + sgn * sq) / (2 * np.where(qa > 0, qa, 1.0))
            m = ok & (s >= 0) & (s < 1)
            roots.append(A[m] + s[m, None] * D[m])
        pts = np.vstack(roots)
        ang = np.sort(np.arctan2(pts[:, 1], pts[:, 0]))
        seam = (c0[0] - level, c0[1])            # the point at angle pi
        seam_in = bool(shapely.contains_xy(region, *seam))
        if len(ang) == 0:
            return [Piece(0, -np.pi, np.pi, True)] if seam_in else []
        if len(ang) % 2:
            log.warning("arc at r = %.4f mm: odd number of crossings (tangency); skipped", level)
            return []
        if seam_in:   # the first crossing leaves the region: pair the last with the first, across the seam
            ang = np.concatenate([ang[1:], [ang[0] + 2 * np.pi]])
        return [Piece(0, a, b, False) for a, b in _pairs(ang) if (b - a) * level > TOL_MM]

    def polyline(self, level, piece, step_mm):
        k = max(2, int(np.ceil(level * (piece.b - piece.a) / step_mm)) + 1)
        t = np.linspace(piece.a, piece.b, k)
        return np.asarray(self.centre) + level * np.column_stack([np.cos(t), np.sin(t)])

    def length(self, level, piece):
        return level * (piece.b - piece.a)

    def strip_coords(self, xy, t_ref=0.0):
        rel = np.atleast_2d(np.asarray(xy, float)) - np.asarray(self.centre, float)
        t = np.arctan2(rel[:, 1], rel[:, 0])
        t = t_ref + np.mod(t - t_ref + np.pi, 2 * np.pi) - np.pi
        return t, np.hypot(rel[:, 0], rel[:, 1])

    def strip_xy(self, t, phi):
        t, phi = np.asarray(t, float), np.asarray(phi, float)
        return np.asarray(self.centre, float) + np.column_stack([phi * np.cos(t), phi * np.sin(t)])

    def path_scale(self, level):
        return level

    def jacobian(self, level, phi):
        return level / phi

    def directions(self, t):
        t = np.atleast_1d(np.asarray(t, float))
        return np.column_stack([-np.sin(t), np.cos(t)]), np.column_stack([np.cos(t), np.sin(t)])


@dataclass(frozen=True)
class LevelSet:
    """Any family: the level curves of a user function ``fn(x, y) -> phi`` (vectorised; mm in), traced on a
    grid of ``grid_mm`` by contourpy; t is the arc length along each traced curve.  Give ``fn`` a unit
    gradient (a distance-like function) so that the sweep spacing r is a distance."""

    fn: Callable[[np.ndarray, np.ndarray], np.ndarray]
    grid_mm: float = 0.5
    name: str = "levelset"
    period: float | None = None
    min_level_mm: float = -np.inf
    t_unit: str = "mm"

    @property
    def trace_error_mm(self) -> float:
        """A bound on how far the traced curves stray from the true level sets [mm]."""
        return 0.05 * self.grid_mm

    def phi(self, xy):
        xy = np.asarray(xy, float)
        return np.asarray(self.fn(xy[:, 0], xy[:, 1]), float)

    def _grid(self, region):
        minx, miny, maxx, maxy = region.bounds
        pad = 2 * self.grid_mm
        xs = np.arange(minx - pad, maxx + pad + self.grid_mm, self.grid_mm)
        ys = np.arange(miny - pad, maxy + pad + self.grid_mm, self.grid_mm)
        return xs, ys, np.asarray(self.fn(*np.meshgrid(xs, ys)), float)

    def level_range(self, region):
        xs, ys, Z = self._grid(region)
        inside = shapely.contains_xy(region, *np.meshgrid(xs, ys))
        vals = np.concatenate([self.phi(region_edges(region)[0]), Z[inside]])
        return float(vals.min()), float(vals.max())

    def edge_range(self, A, B):
        """(min, max) of phi over each edge, from its ends (a first-order estimate)."""
        pa, pb = self.phi(A), self.phi(B)
        return np.minimum(pa, pb), np.maximum(pa, pb)

    def curves(self, level, region) -> list[LineString]:
        import contourpy
        xs, ys, Z = self._grid(region)
        gen = contourpy.contour_generator(xs, ys, Z, line_type="Separate")
        return [LineString(seg) for seg in gen.lines(level) if len(seg) >= 2]

    def pieces(self, level, region, edges):
        out = []
        for ci, comp in enumerate(self.curves(level, region)):
            inter = comp.intersection(region)
            lines = [g for g in getattr(inter, "geoms", [inter]) if isinstance(g, LineString) and g.length > TOL_MM]
            if len(lines) > 1:
                merged = shapely.line_merge(shapely.MultiLineString(lines))
                lines = list(getattr(merged, "geoms", [merged]))
            for piece in lines:
                if comp.is_closed and abs(piece.length - comp.length) < 1e-6 * comp.length:
                    out.append(Piece(ci, 0.0, comp.length, True))
                    continue
                a, b = covering_interval(comp, np.asarray(piece.coords))
                out.append(Piece(ci, a, b, False))
        return out

    def polyline(self, level, piece, step_mm):
        raise NotImplementedError("LevelSet segments carry the traced polylines: see level_segments()")

    def length(self, level, piece):
        return piece.b - piece.a

    def _no_strip_frame(self, *args, **kwargs):
        raise InputError("a LevelSet sweep family segments a face, but its level curves have no strip frame "
                         "(t, phi) for the spacing planners; plan with arcs or lines (the [plan] sweep key)")

    strip_coords = strip_xy = path_scale = jacobian = directions = _no_strip_frame


@dataclass(frozen=True)
class SweepSegment:
    """One unbroken piece of sweep curve ``curve`` (level ``level``) inside the region.

    interval : (a, b), the piece's range of the family's coordinate t along its curve component;
    line : (k, 2) float [mm], its points in the family's direction; closed : the whole closed curve.
    """

    curve: int
    level: float
    component: int
    interval: tuple[float, float]
    closed: bool
    length_mm: float
    line: np.ndarray = field(repr=False, compare=False)

    @property
    def key(self) -> tuple[int, int, float]:
        """An identity independent of input order: (curve, component, start of t rounded)."""
        return (self.curve, self.component, round(self.interval[0], 9))


@dataclass(frozen=True)
class Cell:
    """A sub-region: segments of consecutive curves, one each, neighbours overlapping."""

    index: int
    segments: tuple[SweepSegment, ...]

    @property
    def first_curve(self) -> int:
        return self.segments[0].curve

    @property
    def last_curve(self) -> int:
        return self.segments[-1].curve

    def polygon(self, r_mm: float) -> shapely.Geometry:
        """The cell's area: each segment widened to a band of the sweep spacing (flat ends) [mm].

        Computed once per r_mm and kept on the cell (the planner, its log and the layout plot all ask), as
        one buffer of the segments' multi-line (a ring of 42 circles takes seconds)."""
        cache = self.__dict__.setdefault("_polygons", {})      # a frozen dataclass: its fields stay as they are
        if r_mm not in cache:
            cache[r_mm] = shapely.MultiLineString([s.line for s in self.segments]).buffer(r_mm / 2, cap_style="flat")
        return cache[r_mm]


@dataclass(frozen=True)
class Segmentation:
    """The decomposition of a region by a sweep family at spacing r_mm."""

    family: object
    r_mm: float
    levels: np.ndarray
    segments: tuple[SweepSegment, ...]
    cells: tuple[Cell, ...]
    region: shapely.Geometry = field(repr=False)

    def cell_of(self) -> dict[tuple, int]:
        """Segment key -> cell index."""
        return {s.key: c.index for c in self.cells for s in c.segments}


def covering_interval(curve: LineString, points: np.ndarray) -> tuple[float, float]:
    """The shortest interval of arc length along ``curve`` that covers the projections of ``points``
    (periodic for a closed curve: the complement of the largest gap), independent of orientation."""
    t = np.sort(shapely.line_locate_point(curve, shapely.points(points)))
    if not curve.is_closed or len(t) < 2:
        return float(t[0]), float(t[-1])
    gaps = np.diff(np.concatenate([t, [t[0] + curve.length]]))
    g = int(np.argmax(gaps))
    start = t[(g + 1) % len(t)]
    return float(start), float(start + curve.length - gaps[g])


def _overlap(a: tuple[float, float], b: tuple[float, float], period: float | None) -> bool:
    shifts = (0.0,) if period is None else (-period, 0.0, period)
    return any(min(a[1], b[1] + s) - max(a[0], b[0] + s) > TOL_MM for s in shifts)


def overlaps(p: SweepSegment, q: SweepSegment, family, q_curve: LineString | None = None) -> bool:
    """Step 2: does p (curve k+1), projected along the family's normal onto curve k, share a part with q?"""
    if p.closed or q.closed:
        return True if (p.component == q.component or q_curve is None) else bool(
            LineString(p.line).distance(LineString(q.line)) < 4 * abs(p.level - q.level) + TOL_MM)
    if q_curve is None:
        return _overlap(p.interval, q.interval, family.period)
    step = max(1, len(p.line) // 64)
    a, b = covering_interval(q_curve, p.line[::step] if len(p.line[::step]) > 1 else p.line)
    return _overlap((a, b), q.interval, q_curve.length if q_curve.is_closed else None)


def decompose(per_level: list[list[SweepSegment]], family, curves: list[list[LineString]] | None = None
              ) -> list[Cell]:
    """Steps 3-4: cells from the segments of consecutive curves (independent of the order within a curve).

    ``curves[k]``: the traced curve components of level k, for families whose t does not survive the
    projection (user level sets); None for lines and arcs."""
    cell_of: dict[tuple, int] = {}
    members: list[list[SweepSegment]] = []
    prev: list[SweepSegment] = []
    for k, segs in enumerate(per_level):
        segs = sorted(segs, key=lambda s: s.key)
        ov = [(i, j) for j, p in enumerate(segs) for i, q in enumerate(prev)
              if overlaps(p, q, family, None if curves is None else curves[k - 1][q.component])]
        partners_of_p = [[i for i, jj in ov if jj == j] for j in range(len(segs))]
        count_of_q = np.bincount([i for i, _ in ov], minlength=len(prev))
        for j, p in enumerate(segs):
            ps = partners_of_p[j]
            if len(ps) == 1 and count_of_q[ps[0]] == 1:
                c = cell_of[prev[ps[0]].key]
            else:
                c = len(members)
                members.append([])
            cell_of[p.key] = c
            members[c].append(p)
        prev = segs
    order = sorted(range(len(members)), key=lambda c: members[c][0].key)
    return [Cell(new, tuple(members[old])) for new, old in enumerate(order)]


def level_segments(family, level: float, curve: int, region, edges, step_mm: float = 0.5) -> list[SweepSegment]:
    """Step 1 for one level: its segments with polylines (points at most ``step_mm`` apart)."""
    out = []
    if isinstance(family, LevelSet):
        comps = family.curves(level, region)
        for pc in family.pieces(level, region, edges):
            comp = comps[pc.component]
            if pc.closed:
                pts = np.asarray(comp.coords)
            else:
                sub = shapely.ops.substring(comp, pc.a % comp.length if comp.is_closed else pc.a,
                                            pc.b % comp.length if comp.is_closed else pc.b)
                pts = np.asarray(sub.coords) if not sub.is_empty else np.zeros((0, 2))
                if comp.is_closed and pc.b > comp.length:
                    pts = np.vstack([np.asarray(shapely.ops.substring(comp, pc.a, comp.length).coords),
                                     np.asarray(shapely.ops.substring(comp, 0.0, pc.b - comp.length).coords)])
            if len(pts) >= 2:
                out.append(SweepSegment(curve, level, pc.component, (pc.a, pc.b), pc.closed, pc.b - pc.a, pts))
        return out
    for pc in family.pieces(level, region, edges):
        out.append(SweepSegment(curve, level, pc.component, (pc.a, pc.b), pc.closed, family.length(level, pc),
                                family.polyline(level, pc, step_mm)))
    return out


def _off_tangents(levels: np.ndarray, emin: np.ndarray, emax: np.ndarray, lengths: np.ndarray, r_mm: float,
                  margin: float = 0.0) -> np.ndarray:
    """Levels moved off the boundary's *tangential* edges: edges that run within about 1 deg of the sweep
    curves (phi varies along them by under 2 % of their length, and under r / 2): the facets of a circle
    concentric with arcs, a wall parallel to lines.  A curve between such a facet's lowest and highest phi
    would cut the faceted boundary into slivers; it is moved just above the facet (by under r / 2 +
    margin; ``margin`` covers a traced curve's own error)."""
    eps = max(1e-4 * r_mm, margin)
    rng = emax - emin
    tang = (rng < 0.02 * lengths) & (rng < 0.5 * r_mm)
    if not tang.any():
        return levels
    # Merge the tiny intervals into disjoint ones.
    order = np.argsort(emin[tang])
    lo, hi = (emin[tang] - eps)[order], (emax[tang] + eps)[order]
    merged = []
    for a, b in zip(lo, hi):
        if merged and a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    out = levels.copy()
    for a, b in merged:
        inside = (out > a) & (out < b)
        out[inside] = b
    return out


def segment(region: shapely.Geometry, family, r_mm: float, min_width_mm: float = 0.0,
            step_mm: float = 0.5, min_segment_mm: float | None = None) -> Segmentation:
    """Decompose ``region`` (a shapely (Multi)Polygon in the wheel plane, mm) by ``family`` at spacing r.

    min_width_mm : refuse a region whose bounds are narrower than this both ways (e.g. the tool's width).
    step_mm : largest spacing of the points of each segment's polyline.
    min_segment_mm : segments shorter than this are dropped before the decomposition (default r / 2): a
        curve grazing the boundary of a faceted region would otherwise leave slivers that no pass can use.
    """
    import shapely.ops  # noqa: F401  (substring for user families)
    if region is None or region.is_empty or region.area <= 0:
        raise InputError("the region to grind is empty: no face was selected (check the face rule, the "
                         "model's units and that its front faces +z)")
    if not (np.isfinite(r_mm) and r_mm > 0):
        raise InputError(f"sweep spacing r = {r_mm!r} mm: expected a positive number")
    if not region.is_valid:
        region = region.buffer(0)
    minx, miny, maxx, maxy = region.bounds
    if min_width_mm > 0 and max(maxx - minx, maxy - miny) < min_width_mm:
        raise InputError(f"the region is {maxx - minx:.1f} x {maxy - miny:.1f} mm, smaller than the tool "
                         f"({min_width_mm:.1f} mm): it cannot be ground with this disc; check the model's units "
                         "(hubopt works in mm) or use a smaller tool")
    lo, hi = family.level_range(region)
    n = max(int(np.ceil((hi - lo) / r_mm)), 1)
    if n > 200000:
        raise InputError(f"sweep spacing r = {r_mm} mm gives {n} sweep curves: use a larger r")
    # Centred: the first and last curves lie equally far (0 to r/2) inside the extreme levels.
    margin = (n * r_mm - (hi - lo)) / 2
    levels = lo - margin + (np.arange(n) + 0.5) * r_mm
    edges = region_edges(region)
    lengths = np.linalg.norm(edges[1] - edges[0], axis=1)
    levels = _off_tangents(levels, *family.edge_range(*edges), lengths, r_mm, getattr(family, "trace_error_mm", 0.0))
    shortest = r_mm / 2 if min_segment_mm is None else min_segment_mm
    per_level = [[s for s in level_segments(family, float(c), k, region, edges, step_mm) if s.length_mm >= shortest]
                 for k, c in enumerate(levels)]
    curves = [family.curves(float(c), region) for c in levels] if isinstance(family, LevelSet) else None
    cells = decompose(per_level, family, curves)
    segs = tuple(s for lv in per_level for s in lv)
    log.info("segmentation (%s, r = %g mm): %d curves, %d segments, %d cells", family.name, r_mm, n,
             len(segs), len(cells))
    return Segmentation(family, r_mm, levels, segs, tuple(cells), region)
