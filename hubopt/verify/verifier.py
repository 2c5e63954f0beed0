"""The verifier: an independent replay of a plan's robot program against the whole part.

The planner predicts its depth with its own fast model (:mod:`hubopt.verify.simulate`, the removal matrices of
the spacing and feed stages).  The verifier judges the plan.  It shares with the planner only the process
parameters, the part's mesh and the program itself (waypoints, tool orientations, speeds); everything else is
its own:

* **the motion**: the tool moves linearly between waypoints with its orientation interpolated by slerp of the
  program's quaternions (as a robot's linear move does); the executed speed is the largest profile at or below
  the program's speeds with |dv/dt| <= A_max, v^2 linear in the arc length between waypoints (constant
  acceleration), computed in closed form as the lower envelope of the acceleration cones of every waypoint of
  a contact run; the time over every integration step is exact for that profile.
* **the contact**: the disc's bottom face is cut into about ``elements`` equal-area elements (rings of equal
  area, staggered); each element's gap is ray cast along the disc axis against the **whole part mesh**
  (everything under the disc: a flange, a window's wall or the hub, not only the selected face), from the top
  of the pad; where the gap jumps between neighbouring elements next to the contact (the part's edge, a
  window's wall, a step), those elements are cut into 8 x 8 parts with their own gaps, so that an edge across
  the patch costs an error of a part's size, not an element's; h follows from its own force balance
  F = sum_i w_i max(0, h - g_i)^beta, solved by a safeguarded Newton iteration at stations every ``step_mm``
  along each contact move and, wherever h between two neighbouring stations differs by more than ``h_tol_mm``,
  at the midpoints, down to 1/32 of the step.
* **the removal**: at every integration step (``sub_mm`` along the move) the Preston rate K p |v| at the face
  points under the disc, with p = E (max(0, h - g) / H)^beta from the point's own gap to the disc and v the
  sliding speed of the disc over the point (spin plus feed, the feed's part neglected by the planner), times the
  step's time.
* **the points**: a seeded random sample of the face (uniform over its projection, ``spacing_mm`` apart on
  average), with a denser one in a band along the face's edges, each point weighted by the face area it stands
  for; no grid of the planner's.

* **time**: the Preston coefficient of every step is that of the paper's wear law at the step's time since the
  last paper change, and at every touch-down the force rises, the tool holding still or moving on
  (:mod:`hubopt.model.dynamics`; with the defaults, no wear and the set force at once).

What the verifier does not model: the force loop's dynamics beyond that rise at touch-down (the force is the set
force at every other pose), the disc's and pad's elastic deformation beyond the Winkler pad model, and the
robot's path deviations.  Its figures are a simulation, not a measurement.
"""
from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp
import shapely
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ..errors import InputError
from ..model import dynamics as dyn
from ..model.figures import DepthStats, depth_stats
from ..motion.trajectory import Trajectory
from ..params import ProcessParams, _TomlMixin, spec

log = logging.getLogger(__name__)

_REFINE_LEVELS = 5
"""The stations between which h is refined are halved at most this many times (to 1/32 of ``step_mm``)."""


@dataclass(frozen=True)
class Resolution(_TomlMixin):
    """How finely the verifier resolves a plan (the ``[verify]`` table of a config file)."""

    TABLE = "verify"

    elements: int = spec(1600, "1", "disc elements of the force balance (equal areas)", lo=20, hi=100_000,
                         lo_open=False, hi_open=False)
    step_mm: float = spec(2.0, "mm", "spacing of the stations along the contact runs where h is solved", lo=0.0,
                          hi=50.0)
    h_tol_mm: float = spec(0.002, "mm", "h is solved between two stations where it is not linear within this",
                           lo=0.0, hi=1.0)
    sub_mm: float = spec(0.5, "mm", "integration step along the moves", lo=0.05, hi=10.0, lo_open=False)
    spacing_mm: float = spec(1.0, "mm", "mean spacing of the verifier's random face points", lo=0.25, hi=20.0,
                             lo_open=False)
    edge_spacing_mm: float = spec(0.5, "mm", "mean spacing of the extra points along the face's edges", lo=0.1,
                                  hi=20.0, lo_open=False)
    edge_band_mm: float = spec(3.0, "mm", "width of the band along the face's edges with the extra points", lo=0.0,
                               hi=50.0)

    def __post_init__(self) -> None:
        if isinstance(self.elements, bool) or not isinstance(self.elements, (int, np.integer)):
            raise InputError(f"Resolution.elements = {self.elements!r}: expected a whole number >= 20")
        super().__post_init__()

    def finer(self) -> "Resolution":
        """Half the element size, the station and integration steps and the h tolerance (the points kept)."""
        return replace(self, elements=4 * self.elements, step_mm=self.step_mm / 2, h_tol_mm=self.h_tol_mm / 2,
                       sub_mm=self.sub_mm / 2)


@dataclass(frozen=True)
class VerifyPoints:
    """The verifier's face points: points_mm (k, 3) on the face, area_mm2 (k,) the face area (projected on the
    wheel plane) each stands for, edge_mm (k,) the distance to the face's edge in the wheel plane, seed."""

    points_mm: np.ndarray = field(repr=False)
    area_mm2: np.ndarray = field(repr=False)
    edge_mm: np.ndarray = field(repr=False)
    seed: int

    def __len__(self) -> int:
        return len(self.points_mm)

    def plus(self, other: "VerifyPoints") -> "VerifyPoints":
        """These points followed by ``other``'s (the seed is this sample's)."""
        return VerifyPoints(np.vstack([self.points_mm, other.points_mm]),
                            np.concatenate([self.area_mm2, other.area_mm2]),
                            np.concatenate([self.edge_mm, other.edge_mm]), self.seed)


def _random_in(geom: shapely.Geometry, density: float, rng: np.random.Generator) -> np.ndarray:
    """Uniform random points (k, 2) in a region with ``density`` points per mm^2 (a Poisson count)."""
    if geom.is_empty or geom.area <= 0:
        return np.zeros((0, 2))
    x0, y0, x1, y1 = geom.bounds
    n = rng.poisson(density * (x1 - x0) * (y1 - y0))
    xy = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)])
    return xy[shapely.contains_xy(geom, xy[:, 0], xy[:, 1])]


def lift_onto(mesh: trimesh.Trimesh, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first hits (k, 3) [mm] from above, down the axis, of wheel-plane points (k, 2) on ``mesh``, and
    which points hit (k,) bool."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    top = float(mesh.bounds[1, 2]) + 10.0
    o = np.column_stack([xy, np.full(len(xy), top)])
    d = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
    t = _first_hit(mesh, o, d)
    ok = np.isfinite(t)
    return o + np.where(ok, t, 0.0)[:, None] * d, ok


def _first_hit(mesh: trimesh.Trimesh, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Distance (k,) [mm] along each ray to the nearest triangle (inf: none), recomputed in float64 on the
    triangle's plane (the ray engine works in float32)."""
    out = np.full(len(origins), np.inf)
    if not len(origins):
        return out
    tri, ray = mesh.ray.intersects_id(origins, dirs, multiple_hits=False)[:2]
    if len(ray):
        v0 = mesh.vertices[mesh.faces[tri, 0]]
        n = mesh.face_normals[tri]
        den = np.einsum("ij,ij->i", n, dirs[ray])
        ok = np.abs(den) > 1e-12
        t = np.einsum("ij,ij->i", v0 - origins[ray], n) / np.where(ok, den, 1.0)
        out[ray[ok]] = t[ok]
    return out


def verify_points(region: shapely.Geometry, face_mesh: trimesh.Trimesh, res: Resolution = Resolution(),
                  seed: int = 0) -> VerifyPoints:
    """The verifier's points on the face: uniform random over the projection ``region`` (mean spacing
    ``res.spacing_mm``) and denser (``res.edge_spacing_mm``) within ``res.edge_band_mm`` of its edges, lifted
    onto ``face_mesh``; each weighted by the projected area it stands for."""
    rng = np.random.default_rng(seed)
    d_in, d_edge = res.spacing_mm ** -2, res.edge_spacing_mm ** -2
    band = region.intersection(region.boundary.buffer(res.edge_band_mm))
    xy = np.vstack([_random_in(region, d_in, rng), _random_in(band, d_edge, rng)])
    if not len(xy):
        raise InputError("the face is too small for the verifier's points")
    edge = _edge_distance(region, xy)
    density = d_in + np.where(edge <= res.edge_band_mm, d_edge, 0.0)
    pts, ok = lift_onto(face_mesh, xy)
    return VerifyPoints(pts[ok], 1.0 / density[ok], edge[ok], int(seed))


def _edge_distance(region: shapely.Geometry, xy: np.ndarray) -> np.ndarray:
    """Distance (k,) [mm] in the wheel plane from points (k, 2) to the edges of ``region``: to points every
    0.05 mm along them (within 0.001 mm of the exact distance)."""
    edge_xy = shapely.get_coordinates(shapely.segmentize(region.boundary, 0.05))
    return cKDTree(edge_xy).query(xy)[0]


EDGE_BANDS_MM = (0.0, 1.0, 2.0, 4.0, 8.0, np.inf)
"""The bands of distance [mm] to the face's edge (:meth:`Verification.edge_bands`) and to a joint between
sub-regions (:meth:`Verification.joint_bands`) over which the figures are split."""

OFF_EDGE_MM = 4.0
"""The joint bands are also given over the reachable face at least this far [mm] from the face's edge, where
the edge does not count in them (joints often meet the edge: at a window, a spoke's root)."""

_JOINTS = (" A point belongs to the sub-region of its nearest contact waypoint (cross patches are sub-regions of "
           "their own); its distance to a joint is a lower bound, half the difference of its distances to the "
           "nearest waypoint of another sub-region and of its own.")
BAND_TABLES = (("edge_bands", "the face's edge", ""), ("joint_bands", "a joint between sub-regions", _JOINTS),
               ("joint_bands_off_edge", "a joint between sub-regions, away from the face's edge",
                _JOINTS + f" Only the points at least {OFF_EDGE_MM:g} mm from the face's edge."))
"""The band lists of :meth:`Verification.to_dict`: (key, what the distance is to, a note for the reader)."""

UNTOUCHED_SHARE = 0.01
"""A point whose depth from the program is below this share of the wanted depth counts as untouched."""

CREASE_DEG = 5.0
"""Convex creases of the face that bend more than this [deg] between neighbouring triangles are lines of
:func:`line_points` (a tessellated smooth face bends less from one triangle to the next)."""


def joint_distance(traj: Trajectory, xy: np.ndarray, reach_mm: float = EDGE_BANDS_MM[-2]) -> np.ndarray:
    """How far (k,) [mm] in the wheel plane points (k, 2) lie at least from a joint between sub-regions.

    A point belongs to the sub-region of its nearest contact waypoint (cross patches are sub-regions of their
    own; moves between sub-regions belong to none); a joint is where that changes.  With a the distance to that
    waypoint and b the distance to the nearest contact waypoint of any other sub-region, every point of a joint
    lies at least (b - a) / 2 away (triangle inequality); that bound is given (the distance itself for a point
    between two passes' waypoints on the line that joins them).  inf where b - a exceeds 2 ``reach_mm`` or the
    program grinds one sub-region only."""
    own = traj.contact & (traj.cell >= 0)
    wp, cell = np.asarray(traj.points_mm, float)[own, :2], np.asarray(traj.cell)[own]
    xy = np.asarray(xy, float).reshape(-1, 2)
    out = np.full(len(xy), np.inf)
    cells = np.unique(cell)
    if len(cells) < 2 or not len(xy):
        return out
    a, nearest = cKDTree(wp).query(xy)
    label = cell[nearest]
    b = np.full(len(xy), np.inf)
    for c in cells:
        mine = wp[cell == c]
        # only the points of other sub-regions within a + 2 reach of this one's bounding box can have b there
        gap = np.linalg.norm(np.maximum(np.maximum(mine.min(axis=0) - xy, xy - mine.max(axis=0)), 0.0), axis=1)
        ask = np.flatnonzero((label != c) & (gap <= a + 2.0 * reach_mm))
        if len(ask):
            bound = float(a[ask].max() + 2.0 * reach_mm)
            b[ask] = np.minimum(b[ask], cKDTree(mine).query(xy[ask], distance_upper_bound=bound)[0])
    d = 0.5 * (b - a)
    return np.where(d <= reach_mm, d, np.inf)


def line_points(region: shapely.Geometry, face_mesh: trimesh.Trimesh, spacing_mm: float,
                crease_deg: float = CREASE_DEG) -> VerifyPoints:
    """Points every ``spacing_mm`` along the lines where the depth peaks: the face's edges (0.01 mm inside
    ``region``) and the convex creases of ``face_mesh`` that bend more than ``crease_deg``, lifted onto it.
    Where the pad rests on an edge or a ridge, it presses hardest on that line, and the depth falls off within a
    fraction of a millimetre of it: a random sample finds such a peak only by chance.  Each point stands for no
    area (area_mm2 0: figures weighted by area are the random points'); seed -1."""
    if not (np.isfinite(spacing_mm) and spacing_mm > 0):
        raise InputError(f"line_points: spacing_mm = {spacing_mm!r} mm; expected a positive number of mm")
    inner = region.buffer(-0.01)
    xy = [shapely.get_coordinates(shapely.segmentize(inner.boundary, spacing_mm))]
    bend = face_mesh.face_adjacency_angles > np.radians(crease_deg)
    ends = face_mesh.vertices[face_mesh.face_adjacency_edges[bend & face_mesh.face_adjacency_convex]][:, :, :2]
    if len(ends):
        n = np.maximum(np.ceil(np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1) / spacing_mm).astype(int), 1)
        u = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n) + 0.5) / np.repeat(n, n)
        a, b = np.repeat(ends[:, 0], n, axis=0), np.repeat(ends[:, 1], n, axis=0)
        xy.append(a + u[:, None] * (b - a))
    xy = np.vstack(xy)
    xy = xy[shapely.contains_xy(region, xy[:, 0], xy[:, 1])]
    pts, ok = lift_onto(face_mesh, xy)
    return VerifyPoints(pts[ok], np.zeros(int(ok.sum())), _edge_distance(region, xy[ok]), -1)


@dataclass(frozen=True)
class Verification:
    """The verifier's depth at its points and what it found.

    points : the points; depth_um (k,) [um]; stats : over the face area (area-weighted); over_points : points
    above wanted + over-grind; stations : the poses where h was solved; steps : integration steps;
    h_range_mm : the range of h; bottomed_steps : steps where h exceeds the pad's thickness (the pad bottoms
    out: a collision of the disc with the part); untouched_steps : contact steps at which the disc meets
    nothing; edge : the figures within ``edge_band_mm`` of the face's edges; resolution; wall_s [s];
    collisions / collision_poses : the poses where the tool's plate or housing meets the part, of those tested;
    reachable (k,) bool : which points a clear tool pose touches (None: no map); params : the process; holds :
    the touch-downs whose holds were replayed (with a landing transient); basis : the depth split by the wear
    clock (:class:`RemovalBasis`, when asked for); prior_um (k,) [um] : the depth the points had before the
    program (a rework), counted in depth_um and the figures (None: none); program : the trajectory replayed (for
    :attr:`joint_mm`; None: not kept).
    """

    points: VerifyPoints = field(repr=False)
    depth_um: np.ndarray = field(repr=False)
    stats: DepthStats
    over_points: int
    stations: int
    steps: int
    h_range_mm: tuple[float, float]
    bottomed_steps: int
    untouched_steps: int
    edge: DepthStats
    resolution: Resolution
    wall_s: float
    collisions: int = 0
    collision_poses: int = 0
    reachable: np.ndarray | None = field(default=None, repr=False)
    params: ProcessParams | None = field(default=None, repr=False)
    holds: int = 0
    basis: "RemovalBasis | None" = field(default=None, repr=False)
    prior_um: np.ndarray | None = field(default=None, repr=False)
    program: Trajectory | None = field(default=None, repr=False)

    @functools.cached_property
    def joint_mm(self) -> np.ndarray | None:
        """(k,) [mm]: how far each point lies at least from a joint between sub-regions (:func:`joint_distance`),
        computed when first asked for (the verify-and-tighten rounds do not); None without the program."""
        return None if self.program is None else joint_distance(self.program, self.points.points_mm[:, :2])

    @property
    def reached(self) -> np.ndarray:
        """(k,) bool: the points of the figures over the reachable face: those that a clear tool pose touches
        (all without a map, or where the map reaches none)."""
        if self.reachable is None or not self.reachable.any():
            return np.ones(len(self.depth_um), bool)
        return np.asarray(self.reachable, bool)

    @property
    def program_depth_um(self) -> np.ndarray:
        """(k,) [um]: the depth that the program removes (the verified depth less a prior)."""
        return self.depth_um if self.prior_um is None else self.depth_um - self.prior_um

    @property
    def reach_stats(self) -> DepthStats:
        """The figures over the reachable face (the points that a clear tool pose touches; all without a map)."""
        r, p = self.reached, self.params
        if r.all():
            return self.stats
        return depth_stats(self.depth_um[r], p.target_depth_um, p.max_over_um, weights=self.points.area_mm2[r])

    @property
    def reachable_share(self) -> float:
        """Share of the face's area that a clear tool pose touches (1 without a reachability map)."""
        if self.reachable is None:
            return 1.0
        a = self.points.area_mm2
        return float(a[self.reachable].sum() / a.sum())

    def edge_bands(self) -> list[dict]:
        """The verified depth over the reachable face (the whole face without a map) by the distance to the
        face's edge in the wheel plane (:meth:`bands`)."""
        return self.bands(self.points.edge_mm)

    def joint_bands(self, off_edge_mm: float = 0.0) -> list[dict]:
        """The verified depth over the reachable face, its points at least ``off_edge_mm`` [mm] from the face's
        edge, by the distance to a joint between sub-regions (:func:`joint_distance`, :meth:`bands`); [] without
        the distances or such points."""
        if self.joint_mm is None:
            return []
        return self.bands(self.joint_mm, self.points.edge_mm >= off_edge_mm)

    def bands(self, distance_mm: np.ndarray, among: np.ndarray | None = None) -> list[dict]:
        """The verified depth over the reachable face (the whole face without a map), or over those of its
        points that ``among`` (k,) bool keeps, by ``distance_mm`` (k,) [mm] of the points.

        For each band [lo_mm, hi_mm) of :data:`EDGE_BANDS_MM` [mm] that holds points (inf in the last): its
        share of that area (``area_share``), the share of the band within tolerance (``within_tol``), the share
        that the program leaves untouched (``untouched``: its own depth below ``UNTOUCHED_SHARE`` of the wanted,
        a prior not counted) and the mean depth ``mean_um`` [um].  The bands' area shares sum to 1, and their
        within-tolerance shares, weighted by them, give the figure over the reachable face (:attr:`reach_stats`;
        over the points kept, with ``among``); [] when no point is kept."""
        p, e, keep, a, own = self.params, np.asarray(distance_mm, float), self.reached, self.points.area_mm2, \
            self.program_depth_um
        if among is not None:
            keep = keep & np.asarray(among, bool)
        if not (keep & (a > 0)).any():
            return []
        out = []
        for b0, b1 in zip(EDGE_BANDS_MM[:-1], EDGE_BANDS_MM[1:]):
            m = keep & (e >= b0) & ((e < b1) | np.isinf(b1)) & (a > 0)
            if not m.any():
                continue
            w = a[m]
            st = depth_stats(self.depth_um[m], p.target_depth_um, p.max_over_um, weights=w)
            out.append({"lo_mm": b0, "hi_mm": None if np.isinf(b1) else b1,
                        "area_share": float(w.sum() / a[keep].sum()), "within_tol": st.within_tol,
                        "untouched": float(np.average(own[m] < UNTOUCHED_SHARE * p.target_depth_um, weights=w)),
                        "mean_um": float(np.average(self.depth_um[m], weights=w))})
        return out

    def to_dict(self) -> dict:
        """The figures as JSON-ready data."""
        s, e = self.stats, self.edge
        return {"within_tol": s.within_tol, "mr_um": s.mr_um, "rms_um": s.rms_um, "max_over_um": s.max_over_um,
                "max_depth_um": float(self.depth_um.max()), "over_points": self.over_points, "points": len(self.points),
                "edge_within_tol": e.within_tol, "edge_max_over_um": e.max_over_um, "stations": self.stations,
                "steps": self.steps, "h_min_mm": self.h_range_mm[0], "h_max_mm": self.h_range_mm[1],
                "bottomed_steps": self.bottomed_steps, "untouched_steps": self.untouched_steps,
                "seed": self.points.seed, "resolution": self.resolution.to_dict(), "wall_s": self.wall_s,
                "collisions": self.collisions, "collision_poses": self.collision_poses, "holds": self.holds,
                "reachable_share": self.reachable_share, "within_tol_reachable": self.reach_stats.within_tol,
                "within_tol_face": s.within_tol,
                "program_max_depth_um": float(np.max(self.program_depth_um)),
                "prior": self.prior_um is not None, "edge_bands": self.edge_bands(),
                "joint_bands": self.joint_bands(), "joint_bands_off_edge": self.joint_bands(OFF_EDGE_MM),
                "off_edge_mm": OFF_EDGE_MM, **self.prior_figures()}

    def prior_figures(self) -> dict:
        """With a prior (a rework): the points the prior alone puts over the limit (``over_points_before``), those
        that only the program puts over it (``over_points_new``, the largest such excess ``max_new_over_um``),
        and the most the program deepens a point that was over before (``max_deepened_over_um``) [um]; {}
        without a prior."""
        if self.prior_um is None or self.params is None:
            return {}
        p = self.params
        lim = p.target_depth_um + p.max_over_um + 1e-9
        before = self.prior_um > lim
        new = (self.depth_um > lim) & ~before
        return {"over_points_before": int(before.sum()), "over_points_new": int(new.sum()),
                "max_new_over_um": float(np.max(self.depth_um[new] - lim, initial=0.0)),
                "max_deepened_over_um": float(np.max(self.program_depth_um[before], initial=0.0))}


# ------------------------------------------------------------------------------------------ the motion

def executed_speed(traj: Trajectory, params: ProcessParams) -> np.ndarray:
    """The executed speed (n,) [mm/s] at the waypoints: in contact runs the lower envelope of the cones
    v^2 <= v_j^2 + 2 A_max |s - s_j| of every waypoint j of the run (v_j the program's speed, at most V_max),
    which is the largest profile under the program's speeds within the acceleration limit; in the air the
    program's speed."""
    v = np.asarray(traj.speed_mm_s, float).copy()
    if not np.all(np.isfinite(v) & (v > 0)):
        raise InputError("the program has a waypoint without a positive finite speed")
    c = np.where(traj.contact, np.minimum(v, params.v_max_mm_s), v)
    runs = _Runs.of(traj)
    s = runs.s_mm
    a2 = 2.0 * params.a_max_mm_s2
    for a, b in zip(runs.first, runs.last):
        idx = np.arange(a, b + 1)
        c2 = c[idx] ** 2
        for lo in range(0, len(idx), 512):
            rows = idx[lo:lo + 512]
            v[rows] = np.sqrt(np.min(c2[None, :] + a2 * np.abs(s[rows, None] - s[None, idx]), axis=1))
    return v


@dataclass(frozen=True)
class _Poses:
    """Tool poses: contact points c (k, 3), disc axes (k, 3, 3) columns x_d, y_d, z_d, disc centres (k, 3)."""

    contact: np.ndarray
    axes: np.ndarray
    centre: np.ndarray


def _poses_at(traj: Trajectory, quats: np.ndarray, move: np.ndarray, u: np.ndarray, radius_mm: float) -> _Poses:
    """The tool poses at fractions u along moves ``move`` (k,): position linear, orientation slerped.  The
    program's tool frame is x_t = x_d, y_t = -y_d, z_t = -z_d with the TCP at the disc's rim contact point."""
    p = traj.points_mm
    c = p[move] + u[:, None] * (p[move + 1] - p[move])
    # Slerp: the first orientation turned by the fraction u of the shortest rotation to the second.
    r0, r1 = (Rotation.from_quat(q[:, [1, 2, 3, 0]]) for q in (quats[move], quats[move + 1]))
    R = (r0 * Rotation.from_rotvec((r0.inv() * r1).as_rotvec() * u[:, None])).as_matrix() * np.array([1.0, -1.0, -1.0])
    return _Poses(c, R, c - radius_mm * R[:, :, 0])


# ----------------------------------------------------------------------------------------- the contact

def disc_elements(n: int, radius_mm: float, split: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Centres (N, 2) [mm] in the disc plane of about n equal-area elements: rings of equal area (denser
    towards the rim, where a tilted disc's patch is a thin crescent), each ring's elements staggered by half an
    element from its neighbours'; and the centres (N, split^2, 2) [mm] of each element cut into split x split
    equal-area parts (split across its ring's width, equal arcs along it)."""
    rings = max(int(round(np.sqrt(n / 4.0))), 1)
    per = max(int(round(n / rings)), 1)
    i = np.arange(rings)
    r = radius_mm * np.sqrt((i + 0.5) / rings)
    th = (np.arange(per)[None, :] + 0.5 + 0.5 * (i[:, None] % 2)) * 2.0 * np.pi / per
    rr = np.repeat(r, per)
    centres = np.column_stack([rr * np.cos(th.ravel()), rr * np.sin(th.ravel())])
    f = (np.arange(split) + 0.5) / split
    sub_r = radius_mm * np.sqrt((i[:, None] + f[None, :]) / rings)                   # (rings, split)
    sub_th = th.ravel()[:, None] + (f - 0.5)[None, :] * 2.0 * np.pi / per           # (N, split)
    sr = np.repeat(sub_r, per, axis=0)[:, :, None]                                  # (N, split, 1)
    st = sub_th[:, None, :]                                                         # (N, 1, split)
    parts = np.stack([sr * np.cos(st), sr * np.sin(st)], axis=-1).reshape(len(centres), split * split, 2)
    return centres, parts


_BALANCE: list = [None, None]
"""The last verification's force balance: (its key, the :class:`_ForceBalance`)."""


def forget_force_balance() -> None:
    """Drop the force balance kept from the last verification, with its solved poses: the next verification
    solves every station (for timing a first verification)."""
    _BALANCE[:] = [None, None]


class _ForceBalance:
    """h(F) of the disc at many poses on the whole part mesh.

    Each element's force is its area's stiffness times max(0, h - g)^beta at its centre's gap g.  Where the
    gap jumps between neighbouring elements (the part's edge, a window's wall or a step under the patch: the
    gap changes by more than ``JUMP_SLOPE`` times their distance, or one of them meets nothing) and the lower
    of the two is within ``JUMP_MARGIN_MM`` of h, a centre's gap stands for a share of the element that is not
    at that gap, and the error in the contact force is of the order of the element's size.  Those elements are
    cut into ``split`` x ``split`` equal-area parts, each with its own gap, and h is solved again.
    """

    JUMP_SLOPE = 0.5
    JUMP_MARGIN_MM = 0.05
    NEIGHBOURS = 6

    def __init__(self, mesh: trimesh.Trimesh, params: ProcessParams, elements: int, split: int = 8):
        self.mesh, self.p = mesh, params
        self.local, self.parts = disc_elements(int(elements), params.disc_radius_mm, int(split))
        area = np.pi * params.disc_radius_mm ** 2 / len(self.local)
        self.w = params.stiffness_mpa * area / params.pad_thickness_mm ** params.beta   # [N / mm^beta]
        # Each element with its nearest neighbours, every pair once (a neighbour's neighbours need not hold it).
        d, j = cKDTree(self.local).query(self.local, self.NEIGHBOURS + 1)
        i = np.repeat(np.arange(len(self.local)), self.NEIGHBOURS)
        pairs, first = np.unique(np.sort(np.column_stack([i, j[:, 1:].ravel()]), axis=1), axis=0, return_index=True)
        self._pairs = (pairs[:, 0], pairs[:, 1], d[:, 1:].ravel()[first])
        self._memo: dict[bytes, float] = {}

    @classmethod
    def of(cls, mesh: trimesh.Trimesh, params: ProcessParams, elements: int) -> "_ForceBalance":
        """The force balance on ``mesh``, kept for the next verification of the same part (the same vertices and
        faces, in this object or another), disc and pad (its memo of solved poses with it)."""
        p = params
        # trimesh's arrays hash their content (and notice a change in place)
        key = (hash(mesh.vertices), hash(mesh.faces), p.disc_radius_mm, p.pad_thickness_mm, p.stiffness_mpa,
               p.beta, int(elements))
        if _BALANCE[0] != key:
            _BALANCE[:] = [key, cls(mesh, p, elements)]
        fb = _BALANCE[1]
        fb.p = p                                   # the set force may differ; the memo is keyed by it
        return fb

    def _cast(self, poses: _Poses, local: np.ndarray, pose: np.ndarray | None = None) -> np.ndarray:
        """Gaps [mm] along -z_d from disc-plane points to the part (inf: nothing), from the pad's top: of the
        points local (N, 2) at every pose (-> (k, N)), or of local (m, 2) each at its own pose (m,) (-> (m,))."""
        ax = poses.axes if pose is None else poses.axes[pose]
        c = poses.centre if pose is None else poses.centre[pose]
        if pose is None:
            el = (c[:, None, :] + local[None, :, 0, None] * ax[:, None, :, 0]
                  + local[None, :, 1, None] * ax[:, None, :, 1])
            down = np.repeat(-ax[:, :, 2], len(local), axis=0)
        else:
            el = c + local[:, 0, None] * ax[:, :, 0] + local[:, 1, None] * ax[:, :, 1]
            down = -ax[:, :, 2]
        back = self.p.pad_thickness_mm
        el = el.reshape(-1, 3)
        return _first_hit(self.mesh, el - back * down, down) - back

    def gaps(self, poses: _Poses) -> np.ndarray:
        """Gaps (k, N) [mm] along -z_d from the elements' centres to the part (inf: nothing), from the pad's top."""
        return self._cast(poses, self.local).reshape(len(poses.axes), len(self.local))

    MEMO_POSES = 500_000
    """Solved poses kept (:meth:`solve`), some 100 MB; beyond it the memo starts again."""

    def solve(self, poses: _Poses, chunk: int = 256, force_n: np.ndarray | None = None,
              progress: Callable[[float], None] | None = None) -> np.ndarray:
        """h (k,) [mm] with F(h) = the force (k,) [N] (None: the set force), nan where no element meets the
        part.  Each pose's h depends on its frame and force alone, so a pose solved before (the same frame and
        force, bit for bit: a verify round that changes only the feed) is taken from the memo.  progress : called
        with the share of the poses to solve done, after every ``chunk`` of them."""
        k = len(poses.contact)
        F = np.broadcast_to(self.p.force_n if force_n is None else np.asarray(force_n, float), (k,))
        rows = np.ascontiguousarray(np.column_stack([poses.axes.reshape(k, 9), poses.centre, F]))
        keys = [r.tobytes() for r in rows]
        out = np.array([self._memo.get(key, np.inf) for key in keys], float)
        todo = np.flatnonzero(np.isinf(out))
        for s in range(0, len(todo), chunk):
            sl = todo[s:s + chunk]
            part = _Poses(poses.contact[sl], poses.axes[sl], poses.centre[sl])
            g = self.gaps(part)
            h = self._newton(g, np.full(g.shape, self.w), F[sl])
            cut, g_cut, w_cut = self._split_jumps(part, g, h)
            if len(cut):
                h[cut] = self._newton(g_cut, w_cut, F[sl][cut])
            out[sl] = h
            if progress is not None:
                progress(min(s + chunk, len(todo)) / len(todo))
        if len(self._memo) + len(todo) > self.MEMO_POSES:
            self._memo.clear()
        self._memo.update((keys[i], out[i]) for i in todo)
        return out

    def _split_jumps(self, poses: _Poses, g: np.ndarray, h: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The poses (r,) with an element at a jump next to the contact (see the class), and their gaps (r, M)
        [mm] and weights (r, M) [N / mm^beta] with those elements cut into their parts; gaps g (k, N) and h (k,)
        of all the poses."""
        a, b, d = self._pairs
        ga, gb = g[:, a], g[:, b]
        with np.errstate(invalid="ignore"):
            jump = ~(np.abs(ga - gb) <= self.JUMP_SLOPE * d)                 # inf against finite, or steep
        near = np.minimum(ga, gb) < (h + self.JUMP_MARGIN_MM)[:, None]      # False where h is nan
        pose_of, pair = np.nonzero(jump & near)
        rows = np.unique(pose_of)
        if not len(rows):
            return rows, np.zeros((0, g.shape[1])), np.zeros((0, g.shape[1]))
        mark = np.zeros(g.shape, bool)
        mark[pose_of, a[pair]] = True
        mark[pose_of, b[pair]] = True
        mark, g = mark[rows], g[rows]
        pose, el = np.nonzero(mark)
        s2 = self.parts.shape[1]
        sub = self._cast(poses, self.parts[el].reshape(-1, 2), np.repeat(rows[pose], s2)).reshape(len(pose), s2)
        # The parts go after the row's elements, rows padded with inf (weight 0).
        count = mark.sum(axis=1)
        width = int(count.max()) * s2
        gs = np.full((len(rows), width), np.inf)
        ws = np.zeros((len(rows), width))
        slot = (np.arange(len(pose)) - np.repeat(np.cumsum(count) - count, count))
        cols = slot[:, None] * s2 + np.arange(s2)[None, :]
        gs[pose[:, None], cols] = sub
        ws[pose[:, None], cols] = self.w / s2
        return rows, np.hstack([np.where(mark, np.inf, g), gs]), np.hstack([np.where(mark, 0.0, self.w), ws])

    def _newton(self, g: np.ndarray, w: np.ndarray, force_n: np.ndarray) -> np.ndarray:
        """h (k,) of F(h) = sum_i w_i max(0, h - g_i)^beta = force_n (k,) for gaps g (k, M) [mm] with weights w
        (k, M) [N / mm^beta]: safeguarded Newton steps (bisection where a step leaves the bracket), on each row's
        elements below the bracket's top only."""
        beta = self.p.beta
        g = np.where(np.isfinite(g), g, np.inf)
        order = np.argsort(g, axis=1, kind="stable")
        g = np.take_along_axis(g, order, axis=1)
        w = np.where(np.isfinite(g), np.take_along_axis(w, order, axis=1), 0.0)
        h = np.full(len(g), np.nan)
        rows = np.flatnonzero(np.isfinite(g[:, 0]))
        F = np.asarray(force_n, float)[rows]
        lo = g[rows, 0] + (F / w[rows].sum(axis=1)) ** (1.0 / beta)     # every element at the nearest gap
        hi = g[rows, 0] + (F / w[rows, 0]) ** (1.0 / beta)              # the nearest element alone carries F
        x = lo.copy()
        for _ in range(100):
            if not len(rows):
                break
            cols = max(int(np.max(np.sum(g[rows] < hi[:, None], axis=1))), 1)
            pen = np.maximum(x[:, None] - g[rows, :cols], 0.0)
            pb = pen ** beta
            wr = w[rows, :cols]
            f = (wr * pb).sum(axis=1) - F
            df = beta * (wr * pb / np.where(pen > 0, pen, np.inf)).sum(axis=1)
            lo = np.where(f < 0, x, lo)
            hi = np.where(f > 0, x, hi)
            step = x - f / np.where(df > 0, df, np.nan)
            nxt = np.where((step > lo) & (step < hi), step, 0.5 * (lo + hi))
            done = (np.abs(f) <= 1e-10 * F) | (hi - lo <= 1e-12)
            h[rows[done]] = x[done]
            keep = ~done
            rows, x, lo, hi, F = rows[keep], nxt[keep], lo[keep], hi[keep], F[keep]
        h[rows] = x
        return h


@dataclass(frozen=True)
class _Runs:
    """The contact runs of a program by arc length: s_mm (n,) the arc position of every waypoint (along the
    whole program), first (r,), last (r,) each run's first and last waypoint."""

    s_mm: np.ndarray
    first: np.ndarray
    last: np.ndarray

    @classmethod
    def of(cls, traj: Trajectory) -> "_Runs":
        cm = traj.contact_moves
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(traj.points_mm, axis=0), axis=1))])
        first = np.flatnonzero(cm & ~np.concatenate([[False], cm[:-1]]))
        last = np.flatnonzero(cm & ~np.concatenate([cm[1:], [False]])) + 1
        return cls(s, first, last)

    def locate(self, run: np.ndarray, s_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The move (k,) and the fraction along it (k,) of arc positions in the given runs."""
        lo, hi = self.first[run], self.last[run] - 1
        move = np.clip(np.searchsorted(self.s_mm, s_mm, side="right") - 1, lo, hi)
        length = self.s_mm[move + 1] - self.s_mm[move]
        u = np.where(length > 0, (s_mm - self.s_mm[move]) / np.where(length > 0, length, 1.0), 0.0)
        return move, np.clip(u, 0.0, 1.0)


def _stations(traj: Trajectory, runs: _Runs, fb: _ForceBalance, quats: np.ndarray, res: Resolution,
              progress: Callable[[float], None] | None = None):
    """h solved at stations along the contact runs: every ``step_mm`` of arc and at the runs' ends, and
    between two stations where h is not linear within ``h_tol_mm`` (the second difference at either end, or a
    midpoint off the chord, or contact at one end only), down to 1/32 of the step.  Returns the stations'
    arc positions (m,) and h (m,) (nan: the disc meets nothing), sorted by arc position (the runs are disjoint
    in arc).  progress : called with the share done (the regular stations' chunks, then each level of
    midpoints)."""
    R = fb.p.disc_radius_mm
    sa, sb = runs.s_mm[runs.first], runs.s_mm[runs.last]
    n = np.maximum(np.ceil((sb - sa) / res.step_mm).astype(int), 1)
    run = np.repeat(np.arange(len(sa)), n + 1)
    j = np.arange(len(run)) - np.repeat(np.cumsum(n + 1) - (n + 1), n + 1)
    s = np.repeat(sa, n + 1) + j * np.repeat((sb - sa) / n, n + 1)

    def solve(run_, s_, tick=None):
        move, u = runs.locate(run_, s_)
        return fb.solve(_poses_at(traj, quats, move, u, R), progress=tick)

    h = solve(run, s, None if progress is None else (lambda f: progress(0.75 * f)))
    # Intervals (i, i + 1) of one run; the first level flags them by the second difference at their ends.
    same = run[1:] == run[:-1]
    d2 = np.zeros(len(h))
    mid = np.flatnonzero(same[1:] & same[:-1]) + 1
    d2[mid] = np.abs(h[mid - 1] - 2 * h[mid] + h[mid + 1]) / 2
    d2 = np.where(np.isnan(d2), np.inf, d2)
    ia = np.flatnonzero(same)
    bad = (np.maximum(d2[ia], d2[ia + 1]) > res.h_tol_mm) | (np.isnan(h[ia]) != np.isnan(h[ia + 1]))
    a_run, a_s, b_s, a_h, b_h = run[ia][bad], s[ia][bad], s[ia + 1][bad], h[ia][bad], h[ia + 1][bad]
    runs_, ss, hs = [run], [s], [h]
    for level in range(_REFINE_LEVELS):
        if not len(a_s):
            break
        ms = 0.5 * (a_s + b_s)
        mh = solve(a_run, ms)
        if progress is not None:
            progress(0.75 + 0.25 * (level + 1) / _REFINE_LEVELS)
        runs_.append(a_run)
        ss.append(ms)
        hs.append(mh)
        off = np.abs(mh - 0.5 * (a_h + b_h))
        again = ~(off <= res.h_tol_mm) & ~(np.isnan(a_h) & np.isnan(b_h) & np.isnan(mh))
        a_run, a_s, b_s, a_h, b_h = (np.concatenate([a_run[again]] * 2), np.concatenate([a_s[again], ms[again]]),
                                     np.concatenate([ms[again], b_s[again]]), np.concatenate([a_h[again], mh[again]]),
                                     np.concatenate([mh[again], b_h[again]]))
    run, s, h = np.concatenate(runs_), np.concatenate(ss), np.concatenate(hs)
    order = np.lexsort((s, run))
    return s[order], h[order]


# ----------------------------------------------------------------------------------------- the removal

class _Bins:
    """The points sorted into square bins of the wheel plane, for the points near a disc."""

    def __init__(self, xy: np.ndarray, size_mm: float):
        self.size = float(size_mm)
        self.x0 = xy.min(axis=0) - 1e-6
        ij = np.floor((xy - self.x0) / self.size).astype(int)
        self.nx, self.ny = ij.max(axis=0) + 1
        code = ij[:, 0] * self.ny + ij[:, 1]
        self.order = np.argsort(code, kind="stable")
        self.start = np.searchsorted(code[self.order], np.arange(self.nx * self.ny + 1))

    def near(self, centres_xy: np.ndarray, reach_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(pose (c,), slot (c,)) index pairs of the points in the bins within ``reach_mm`` (k,) of each
        centre (k, 2) (columns of bins over the reach's square); a slot indexes the points in bin order
        (point ``order[slot]``), so the points of one column are consecutive slots."""
        lo = np.floor((centres_xy - reach_mm[:, None] - self.x0) / self.size).astype(int)
        hi = np.floor((centres_xy + reach_mm[:, None] - self.x0) / self.size).astype(int)
        lo = np.clip(lo, 0, [self.nx - 1, self.ny - 1])
        hi = np.clip(hi, -1, [self.nx - 1, self.ny - 1])
        ncol = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0)
        pose = np.repeat(np.arange(len(centres_xy)), ncol)
        col = lo[pose, 0] + (np.arange(len(pose)) - np.repeat(np.cumsum(ncol) - ncol, ncol))
        a = self.start[col * self.ny + lo[pose, 1]]
        b = self.start[col * self.ny + np.maximum(hi[pose, 1], lo[pose, 1] - 1) + 1]
        ln = np.maximum(b - a, 0)
        total = int(ln.sum())
        idx = np.arange(total) - np.repeat(np.cumsum(ln) - ln - a, ln)
        return np.repeat(pose, ln), idx


def collisions(traj: Trajectory, quats: np.ndarray, clearance, radius_mm: float, step_mm: float = 2.0
               ) -> tuple[int, int]:
    """(poses where the tool's plate or housing meets the part, poses tested): the program's poses at every
    waypoint and every ``step_mm`` along every move, contact and air (``clearance``: a
    :class:`~hubopt.model.tool.Clearance`)."""
    P = traj.points_mm
    L = np.linalg.norm(np.diff(P, axis=0), axis=1)
    m = np.maximum(np.ceil(L / step_mm).astype(int), 1)
    move = np.repeat(np.arange(len(L)), m)
    u = (np.arange(len(move)) - np.repeat(np.cumsum(m) - m, m)) / np.repeat(m, m)
    move = np.concatenate([move, [len(P) - 2]])
    u = np.concatenate([u, [1.0]])
    poses = _poses_at(traj, quats, move, u, radius_mm)
    hit = clearance.collides_frames(poses.axes, poses.centre)
    return int(hit.sum()), len(hit)


@dataclass(frozen=True)
class RemovalBasis:
    """The verifier's depth split by the paper's wear clock, for fitting the process model to a measurement.

    moves (k, b) : the depth [um] that the moving contact removes at each point while the wear clock is in bin
    b, per unit Preston coefficient [um / (um/(MPa mm))]; holds (k, b) : the depth that the touch-downs' holds
    remove per unit K and per second of the force's rise time; clock_s (b,) : the bins' middles [s].  With a
    Preston coefficient K, a wear rate a [1/s] and a rise time tau [s] the depth is
    ``K * (moves + tau * holds) @ exp(-a * clock_s)`` (:meth:`depth_um`).  The clock counts the moves' contact
    time (the holds' own time is not in it: it is small beside the sub-regions' grinding times).
    """

    moves: sp.csr_matrix = field(repr=False)
    holds: sp.csr_matrix = field(repr=False)
    clock_s: np.ndarray = field(repr=False)
    bin_s: float

    def depth_um(self, preston_k: float, wear_per_s: float = 0.0, landing_rise_s: float = 0.0) -> np.ndarray:
        """Depth (k,) [um] for the given process coefficients."""
        e = np.exp(-wear_per_s * self.clock_s)
        return preston_k * (self.moves @ e + landing_rise_s * (self.holds @ e))


class _BasisSum:
    """Sums (point, clock bin, depth) triples into a sparse (points, bins) matrix, chunk by chunk."""

    def __init__(self, points: int, bins: int):
        self.shape = (points, bins)
        self.total = sp.csr_matrix(self.shape)
        self.parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.size = 0

    def add(self, q: np.ndarray, b: int, c: np.ndarray) -> None:
        self.parts.append((q, np.full(len(q), b), c))
        self.size += len(q)
        if self.size > 2_000_000:
            self.flush()

    def flush(self) -> sp.csr_matrix:
        if self.parts:
            q, b, c = (np.concatenate(x) for x in zip(*self.parts))
            self.total = self.total + sp.csr_matrix((c, (q, b)), shape=self.shape)
            self.parts, self.size = [], 0
        return self.total


def _removal(pts: np.ndarray, bins: _Bins, poses: _Poses, h: np.ndarray, length: np.ndarray, dirs: np.ndarray,
             feed: np.ndarray, dt: np.ndarray, p: ProcessParams, progress=None):
    """The depth [um] that each integration step removes at the points under the disc, at the process's K:
    yields (step, point indices, depth) for every step with h finite.  Steps are poses (k) with h (k,) [mm], the
    step's length (k,) [mm] and direction (k, 3), the feed velocity (k, 3) [mm/s] and the time (k,) [s]; a step
    of length 0 is a pose held still."""
    R, H, E, beta = p.disc_radius_mm, p.pad_thickness_mm, p.stiffness_mpa, p.beta
    om = p.spindle_rad_s
    E_k = p.preston_k * E / H ** beta
    steps = np.flatnonzero(np.isfinite(h))
    hz = np.where(np.isfinite(h), h, 0.0)
    tilt_xy = np.linalg.norm(poses.axes[:, :2, 2], axis=1)
    reach = R + np.maximum(hz, 0.0) * tilt_xy / np.maximum(np.abs(poses.axes[:, 2, 2]), 0.2) + 0.5
    chunk = 256
    binned = pts[bins.order]                  # the points in bin order: a column of bins is one slice
    for s in range(0, len(steps), chunk):
        st = steps[s:s + chunk]
        pose, slot_all = bins.near(poses.centre[st, :2], reach[st])
        bounds = np.searchsorted(pose, np.arange(len(st) + 1))
        for j, i in enumerate(st):
            slot = slot_all[bounds[j]:bounds[j + 1]]
            if not len(slot):
                continue
            rel = binned[slot] - poses.centre[i]
            pen = hz[i] + rel @ poses.axes[i][:, 2]                  # h - gap; the pressed points first
            pressed = pen > 0
            if not pressed.any():
                continue
            q, pen = bins.order[slot[pressed]], pen[pressed]
            ab = rel[pressed] @ poses.axes[i][:, :2]                 # (a, b) in {d}
            a, b = ab[:, 0], ab[:, 1]
            rho2 = a * a + b * b
            under = rho2 <= (R + 0.5 * length[i]) ** 2
            if not under.any():
                continue
            q, a, b, pen = q[under], a[under], b[under], pen[under]
            rho = np.sqrt(rho2[under])
            # The rate jumps where the disc's rim passes a point: the share of the step for which the point is
            # under the disc, its radius linear along the step (the point moves by -dirs in {d}), weights it.
            e = dirs[i] @ poses.axes[i][:, :2]
            slope = np.abs(a * e[0] + b * e[1]) / np.maximum(rho, 1e-9) * length[i]
            share = np.clip((R - rho) / np.maximum(slope, 1e-12) + 0.5, 0.0, 1.0)
            # Sliding speed of the disc over the point: spin about z_d plus the tool's feed (in {d}).
            fd = feed[i] @ poses.axes[i]
            slide = np.hypot(fd[0] - om * b, fd[1] + om * a)
            yield i, q, share * E_k * pen ** beta * slide * dt[i]
        if progress is not None:
            progress(min(s + chunk, len(steps)) / len(steps))


def verify(traj: Trajectory, params: ProcessParams, part_mesh: trimesh.Trimesh, points: VerifyPoints,
           res: Resolution = Resolution(), progress=None, clearance=None, reachable: np.ndarray | None = None,
           basis_bin_s: float | None = None, prior_um: np.ndarray | None = None) -> Verification:
    """Replay the program ``traj`` on ``part_mesh`` (the whole part, mm, wheel frame) and give the depth at
    ``points`` (see the module).  progress : optional callable(fraction done); clearance : a
    :class:`~hubopt.model.tool.Clearance` to count the poses where the tool strikes the part; reachable (k,)
    bool : which points a clear pose touches (for the figures over the reachable face); basis_bin_s : with a
    bin width [s] of the wear clock, the result also holds the :class:`RemovalBasis` (for calibration); prior_um
    (k,) [um] : depth the points had before the program (a rework of a measured part), counted in the depth and
    the figures (the basis holds the program's removal only)."""
    t0 = time.perf_counter()
    p = params
    if len(traj) < 2 or not traj.contact_moves.any():
        raise InputError("the program has no contact move: it grinds nothing")
    quats = traj.orientations(p)
    speed = executed_speed(traj, p)
    fb = _ForceBalance.of(part_mesh, p, res.elements)
    runs = _Runs.of(traj)
    st_s, st_h = _stations(traj, runs, fb, quats, res, None if progress is None else (lambda f: progress(0.4 * f)))
    # Integration steps: every contact move cut into equal parts at most sub_mm long; h at a step's middle
    # linear in the arc between the stations of its run (nan next to a station that meets nothing).
    P = traj.points_mm
    moves = np.flatnonzero(traj.contact_moves)
    seg_all = np.linalg.norm(P[moves + 1] - P[moves], axis=1)
    moves, seg_all = moves[seg_all > 0], seg_all[seg_all > 0]
    m = np.maximum(np.ceil(seg_all / res.sub_mm).astype(int), 1)
    smv = np.repeat(moves, m)
    k = np.arange(len(smv)) - np.repeat(np.cumsum(m) - m, m)
    mm = np.repeat(m, m)
    u_a, u_b = k / mm, (k + 1) / mm
    u_mid = 0.5 * (u_a + u_b)
    seg = np.repeat(seg_all, m)
    s_mid = runs.s_mm[smv] + u_mid * seg
    h = np.interp(s_mid, st_s, st_h)          # runs are disjoint in arc, so one interpolation serves them all
    length = seg * (u_b - u_a)
    v0, v1 = speed[smv] ** 2, speed[smv + 1] ** 2
    va, vb = np.sqrt(v0 + (v1 - v0) * u_a), np.sqrt(v0 + (v1 - v0) * u_b)
    dt = 2.0 * length / (va + vb)
    vmid = np.sqrt(v0 + (v1 - v0) * u_mid)
    dirs = (P[smv + 1] - P[smv]) / seg[:, None]
    feed = dirs * vmid[:, None]
    poses = _poses_at(traj, quats, smv, u_mid, p.disc_radius_mm)
    solved = len(st_s)

    # The wear clock and the touch-downs' holds (see hubopt.model.dynamics).
    step_run = np.searchsorted(runs.first, smv, side="right") - 1
    hold = np.full(len(runs.first), dyn.hold_s(p))
    clock, hold_start = dyn.wear_clock(dt, step_run, traj.cell[runs.first], p, hold)
    wear = dyn.wear_factor(clock, p)
    rising = 0
    if dyn.rises_moving(p):
        # Touch-downs that meet the face moving: h at each step still in its run's force rise solved again at
        # the force F (1 - exp(-t / tau)) of its middle, t the contact time since the run's touch-down.
        share = dyn.rise_share(dyn.contact_since_touch_down(dt, step_run), p)
        sel = np.flatnonzero((share < 1.0) & np.isfinite(h))
        if len(sel):
            h[sel] = fb.solve(_Poses(poses.contact[sel], poses.axes[sel], poses.centre[sel]),
                              force_n=share[sel] * p.force_n)
        rising = len(sel)

    pts = points.points_mm
    if prior_um is not None and (np.shape(prior_um) != (len(pts),) or not np.all(np.isfinite(prior_um))):
        raise InputError(f"verify prior_um: expected {len(pts)} finite depths [um], got shape {np.shape(prior_um)}")
    depth = np.zeros(len(pts)) if prior_um is None else np.array(prior_um, float)
    bins = _Bins(pts[:, :2], 4.0)
    n_bins = int(np.floor(clock.max() / basis_bin_s)) + 1 if basis_bin_s else 0
    moves_sum, holds_sum = _BasisSum(len(pts), n_bins), _BasisSum(len(pts), n_bins)
    step_bin = np.floor(clock / basis_bin_s).astype(int) if basis_bin_s else None
    tick = None if progress is None else (lambda f: progress(0.4 + 0.5 * f))
    for i, q, c in _removal(pts, bins, poses, h, length, dirs, feed, dt, p, tick):
        depth[q] += wear[i] * c
        if basis_bin_s:
            moves_sum.add(q, step_bin[i], c / p.preston_k)
    live = np.isfinite(h)
    # Holds: at every run's first waypoint, still, the force rising through the quadrature's shares of F.
    holds = 0
    if dyn.holds(p) or (basis_bin_s and not dyn.rises_moving(p)):
        shares, weights = dyn.hold_quadrature()
        r_k = np.repeat(np.arange(len(runs.first)), len(shares))
        at = _poses_at(traj, quats, runs.first[r_k], np.zeros(len(r_k)), p.disc_radius_mm)
        h_hold = fb.solve(at, force_n=np.tile(shares, len(runs.first)) * p.force_n)
        w_t = np.tile(weights, len(runs.first))                   # [rise times]
        zero = np.zeros((len(r_k), 3))
        hold_wear = dyn.wear_factor(hold_start + 0.5 * hold, p)
        hold_bin = (np.minimum(np.floor((hold_start + 0.5 * hold) / basis_bin_s).astype(int), n_bins - 1)
                    if basis_bin_s else None)
        for i, q, c in _removal(pts, bins, at, h_hold, np.zeros(len(r_k)), zero, zero, w_t, p):
            if dyn.holds(p):
                depth[q] += hold_wear[r_k[i]] * p.landing_rise_s * c
            if basis_bin_s:
                holds_sum.add(q, hold_bin[r_k[i]], c / p.preston_k)
        holds = len(runs.first) if dyn.holds(p) else 0
    basis = (RemovalBasis(moves_sum.flush(), holds_sum.flush(), (np.arange(n_bins) + 0.5) * basis_bin_s,
                          float(basis_bin_s)) if basis_bin_s else None)
    time_s = float(dt.sum() + holds * dyn.hold_s(p))
    stats = depth_stats(depth, p.target_depth_um, p.max_over_um, time_s, weights=points.area_mm2)
    near_edge = points.edge_mm <= res.edge_band_mm
    edge = (depth_stats(depth[near_edge], p.target_depth_um, p.max_over_um, weights=points.area_mm2[near_edge])
            if near_edge.any() else stats)
    over = int(np.sum(depth > p.target_depth_um + p.max_over_um + 1e-9))
    hr = (float(np.nanmin(h)), float(np.nanmax(h))) if live.any() else (0.0, 0.0)
    H = p.pad_thickness_mm
    bottomed = int(np.sum(np.where(live, h, 0.0) > H))
    hits, tested = collisions(traj, quats, clearance, p.disc_radius_mm) if clearance is not None else (0, 0)
    if progress is not None:
        progress(1.0)
    out = Verification(points, depth, stats, over, solved, len(h), hr, bottomed, int((~live).sum()), edge, res,
                       time.perf_counter() - t0, hits, tested, reachable, p, holds, basis,
                       None if prior_um is None else np.asarray(prior_um, float), traj)
    rise = f" ({rising} in a moving touch-down's force rise)" if rising else ""
    log.info("verifier: %d stations, %d steps%s, %d points; %.1f %% within tolerance, largest over-grind %.2f um "
             "(%d points), %.1f s", solved, len(h), rise, len(pts), 100 * stats.within_tol, stats.max_over_um, over,
             out.wall_s)
    if hits:
        log.warning("verifier: at %d of %d poses the tool's plate or housing meets the part", hits, tested)
    if bottomed:
        log.warning("verifier: at %d of %d steps the pad bottoms out (h up to %.1f mm, above its thickness %.1f mm)",
                    bottomed, len(h), hr[1], H)
    return out


def part_mesh(face) -> trimesh.Trimesh:
    """The whole part as the verifier meets it (:attr:`hubopt.geometry.face.Face.part_mesh`)."""
    return face.part_mesh
