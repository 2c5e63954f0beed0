"""Which parts of the face the tool can reach: at every point of a grid over the face, the tool is posed with
its contact edge there, feeding in each of eight directions (every 45 degrees in the wheel plane, so either
tilt side of a pass in any direction) and along the sweep family's curve through the point (either way); the
point is reachable when one of these poses keeps the plate and the housing clear of the part
(:class:`~hubopt.model.tool.Clearance`) and, under the force, presses the point itself: its approach h against
the whole part (:func:`~hubopt.model.contact.approach_at_least`) is at least the least that grinds the wanted depth
there (:func:`~hubopt.model.feasibility.least_approach_mm`); a pad resting on a ring that stands above a recess
narrower than the disc holds off the recess (h < 0).  A point is reachable along the passes when one of the
last two poses does: the plan's passes feed along those curves, so the rest of the reachable face needs passes
in another direction (:mod:`hubopt.pipeline.cross`)."""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from ..geometry.cloud import face_cloud
from ..geometry.face import Face
from ..geometry.passes import SurfaceLifter
from ..model.contact import ToolFrames, approach_at_least, tool_axes
from ..model.feasibility import least_approach_mm
from .config import Config

log = logging.getLogger(__name__)

DIRECTIONS = 8


@dataclass(frozen=True)
class Reach:
    """The reachability map: grid points (m, 3) [mm] on the face, reachable (m,) bool, the grid's spacing [mm]
    (each point stands for spacing^2 of projected area); along_passes (m,) bool: reachable feeding along the
    sweep family's curves (a subset of reachable; None: not tested); normals (m, 3): the face's outward normals
    at the points (None: not kept); along_cross (m,) bool: reachable feeding along the lines of a cross patch
    that the plan grinds (:mod:`hubopt.pipeline.cross`; None: no cross passes); held_off (m,) bool: not
    reachable, though a pose keeps the tool clear there, since no clear pose presses the point (None: not
    tested)."""

    points_mm: np.ndarray = field(repr=False)
    reachable: np.ndarray = field(repr=False)
    spacing_mm: float
    along_passes: np.ndarray | None = field(default=None, repr=False)
    normals: np.ndarray | None = field(default=None, repr=False)
    along_cross: np.ndarray | None = field(default=None, repr=False)
    held_off: np.ndarray | None = field(default=None, repr=False)

    @property
    def held_off_share(self) -> float | None:
        """Share of the face's projected area where a pose keeps the tool clear but none of them presses the
        point: the pad rests on geometry standing above it (None: not tested)."""
        return _area_share(self.held_off)

    @property
    def fed(self) -> np.ndarray | None:
        """(m,) bool: reachable feeding along the plan's passes, the sweep's or a cross patch's (None: not
        tested)."""
        if self.along_passes is None or self.along_cross is None:
            return self.along_passes
        return self.along_passes | self.along_cross

    @property
    def along_share(self) -> float | None:
        """Share of the face's projected area reachable feeding along the plan's passes, the sweep's and the
        cross patches' (None: not tested)."""
        return _area_share(self.fed)

    @property
    def sweep_share(self) -> float | None:
        """Share of the face's projected area reachable feeding along the sweep family's curves (None: not
        tested)."""
        return _area_share(self.along_passes)

    @property
    def share(self) -> float:
        """Reachable share of the face's projected area."""
        return _area_share(self.reachable)

    def at(self, points_mm: np.ndarray) -> np.ndarray:
        """(k,) bool: reachable at the grid point nearest each point (k, 3) in the wheel plane."""
        from scipy.spatial import cKDTree
        if not len(self.points_mm):
            return np.ones(len(points_mm), bool)
        _, j = cKDTree(self.points_mm[:, :2]).query(np.asarray(points_mm, float)[:, :2])
        return self.reachable[j]


def _area_share(points: np.ndarray | None) -> float | None:
    """The share of the map's points (each the same area) where ``points`` (m,) bool holds; 1 on an empty map;
    None for None."""
    if points is None:
        return None
    return float(points.mean()) if len(points) else 1.0


def reach_map(face: Face, lifter: SurfaceLifter, config: Config) -> Reach:
    """The reachability map of ``face`` for the config's tool, on a grid ``[plan] reach_spacing_mm`` apart."""
    p = config.process
    cloud = face_cloud(face.region, lifter, config.plan.reach_spacing_mm)
    clear = face.clearance(config.tool, p)
    surface = face.contact_surface(p.pad_thickness_mm)
    least_h = least_approach_mm(p, config.plan.gap_min_mm)
    family = config.plan.sweep_family()
    m = len(cloud)
    held = np.zeros(m, bool)

    def posed_in_turn(found: np.ndarray, feeds) -> None:
        """Mark in ``found`` (m,) the points not yet found that a pose feeding along one of ``feeds`` ((m, 3)
        each, tried in turn) keeps clear and presses (and in ``held`` those a clear pose does not press).  A
        feed along a point's normal has no tangent direction: it is tilted off (such a point is a wall, not
        face)."""
        for feed in feeds:
            todo = np.flatnonzero(~found)
            if not todo.size:
                break
            f, nrm = feed[todo], cloud.normals[todo]
            f = np.where((np.abs(np.einsum("ij,ij->i", f, nrm)) > 0.999)[:, None], [0.0, 0.0, 1.0], f)
            c_axes, d_axes, centres = tool_axes(cloud.points_mm[todo], nrm, f, p)
            ok = ~clear.collides_frames(d_axes, centres)
            k = np.flatnonzero(ok)
            if len(k):
                frames = [ToolFrames(cloud.points_mm[todo[i]], c_axes[i], d_axes[i], centres[i]) for i in k]
                pressed = approach_at_least(frames, surface, p, least_h)
                held[todo[k[~pressed]]] = True
                ok[k] = pressed
            found[todo] = ok

    along = np.zeros(m, bool)
    if m:
        tangent = family.directions(family.strip_coords(cloud.points_mm[:, :2])[0])[0]
        tangent = np.column_stack([tangent, np.zeros(m)])
        posed_in_turn(along, (tangent, -tangent))
    reachable = along.copy()
    angles = 2 * np.pi * np.arange(DIRECTIONS) / DIRECTIONS
    posed_in_turn(reachable, (np.tile([np.cos(a), np.sin(a), 0.0], (m, 1)) for a in angles))
    held &= ~reachable
    out = Reach(cloud.points_mm, reachable, cloud.spacing_mm, along, cloud.normals, held_off=held)
    log.info("reach: %.1f %% of the face reachable with the tool clear of the part and pressing it, %.1f %% "
             "feeding along the %s; %.1f %% clear but held off by the part around it (%d grid points, %g mm)",
             100 * out.share, 100 * out.along_share, family.name, 100 * out.held_off_share, len(cloud),
             cloud.spacing_mm)
    return out
