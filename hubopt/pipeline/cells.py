"""The spacing and dwell plan of every sub-region (:func:`plan_cells`).

Sub-regions are planned one after another (inner levels first), each as a spacing :class:`~hubopt.planning.spacing.Run`
in its sweep family's strip coordinates (t along the sweep curves, phi across them): stations every
``station_mm`` along the passes, rows every ``row_mm`` across them, from the sub-region's lowest level minus
the footprint's reach to its highest plus the reach.  The shortfall (MR) counts on the sub-region's own points;
the over-grind limit holds on every face point of the run, and the depth that sub-regions planned before left
there (their footprints reach across the border) is the run's base depth.  So borders are neither skipped nor
ground twice: the later sub-region tops up what the earlier one left, and may not push it over the limit.
A closed (ring) sub-region's levels come from a discrete search over its cross profiles
(:func:`ring_levels`, ``level_search = "closed"``) instead of the greedy, in both modes (the global NLP plans
the open sub-regions; ``"polish"`` lets it move the searched ring levels too).  The passes then follow the planned
levels exactly, with the feed of every path point interpolated from the dwell at the stations.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import time
from dataclasses import dataclass, field

import numpy as np
import shapely

from ..errors import InputError, SolveError
from ..geometry.face import Face
from ..geometry.passes import Pass, SurfaceLifter, cell_levels, cell_passes
from ..geometry.segmentation import Cell, Segmentation
from ..measure.prior import Prior
from ..model.contact import Plane, plane_frames, solve_contact, tilt_direction
from ..model.figures import BELOW_TOL_UM, DepthStats
from ..model.removal import footprint
from ..params import ProcessParams
from ..planning.levels import Hold, search_levels
from ..planning.profiles import ProfileTable, cross_profile, profile_function, profile_table
from ..planning.spacing import Run, SpacingModel, SpacingPlan, plan_from_levels, plan_global, plan_greedy
from .config import Config, PlanConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CellPlan:
    """The spacing and dwell plan of one sub-region.

    levels_mm (k,): the passes' sweep levels; t_stations (na,): stations along them (rad for arcs, mm for
    lines); t_ref: the centre of the angle window the stations are unwrapped in; dwell_per_mm (k, na) [s/mm];
    t_extent (k, 2): each pass's range of t (nan for a closed pass); method, status, wall_s: the spacing
    planner's; model_stats: the optimiser's own figures over the sub-region (its profile model); profile:
    the cross profiles P(L, v) of the sub-region, measured on the face (see :func:`profile_table`).
    """

    cell: int
    levels_mm: np.ndarray
    t_stations: np.ndarray
    t_ref: float
    dwell_per_mm: np.ndarray
    t_extent: np.ndarray
    method: str
    status: str
    wall_s: float
    model_stats: DepthStats
    profile: ProfileTable

    @property
    def gaps_mm(self) -> np.ndarray:
        return np.diff(self.levels_mm)


class DepthPrediction:
    """The optimisers' own depth prediction (each sub-region's cross-profile model) of planned sub-regions,
    at any wheel-plane points; each sub-region in its own sweep family (``family``: that of those added)."""

    def __init__(self, family):
        self.family = family
        self.cells: list[CellPlan] = []
        self._fns: list = []

    def add(self, cp: CellPlan) -> None:
        self.cells.append(cp)
        v = cp.profile.v_mm
        # [mm] across the paths (0: a profile that grinds nothing anywhere)
        reach = float(np.max(np.abs(v[cp.profile.P.reshape(-1, len(v)).max(axis=0) > 0]), initial=0.0))
        self._fns.append((profile_function(cp.profile), reach, self.family))

    def joined(self, other: "DepthPrediction") -> "DepthPrediction":
        """A prediction of this one's sub-regions and ``other``'s (each keeps its family)."""
        out = DepthPrediction(self.family)
        out.cells = self.cells + other.cells
        out._fns = self._fns + other._fns
        return out

    def kept(self, keep_at) -> "DepthPrediction":
        """The prediction of the passes where they are ground only: each sub-region's dwell is 0 at the stations
        of its passes where ``keep_at(points (k, 2) [mm]) -> (k,) bool`` does not hold (those of a sweep pass
        that the tool clearance leaves out, say)."""
        out = DepthPrediction(self.family)
        out._fns = list(self._fns)
        for cp, (_, _, family) in zip(self.cells, self._fns):
            T, L = np.meshgrid(cp.t_stations, cp.levels_mm)
            keep = np.asarray(keep_at(family.strip_xy(T.ravel(), L.ravel())), bool).reshape(T.shape)
            out.cells.append(dataclasses.replace(cp, dwell_per_mm=np.where(keep, cp.dwell_per_mm, 0.0)))
        return out

    def depth(self, xy: np.ndarray) -> np.ndarray:
        """Predicted depth (k,) [um] at wheel-plane points (k, 2)."""
        xy = np.atleast_2d(np.asarray(xy, float))
        out = np.zeros(len(xy))
        for cp, (P, reach, family) in zip(self.cells, self._fns):
            t, phi = family.strip_coords(xy, cp.t_ref)
            for L, q, ext in zip(cp.levels_mm, cp.dwell_per_mm, cp.t_extent):
                near = np.abs(phi - L) < reach
                if not near.any():
                    continue
                tt = t[near]
                if np.isnan(ext[0]):
                    qq = np.interp(tt, cp.t_stations, q, period=family.period)
                else:
                    qq = np.where((tt >= ext[0]) & (tt <= ext[1]), np.interp(tt, cp.t_stations, q), 0.0)
                out[near] += qq * P(L, phi[near] - L, tt) * family.jacobian(L, phi[near])
        return out


def profile_stations(run: Run, cfg: PlanConfig) -> np.ndarray:
    """The stations of an open run at which its cross profiles are measured: about every
    ``profile_station_mm`` along the paths, both ends among them (every station at most, at least 2)."""
    n = len(run.t)
    step = max(cfg.profile_station_mm / cfg.station_mm, 1.0)
    k = min(max(int(np.ceil((n - 1) / step)) + 1, 2), n)
    return np.asarray(run.t, float)[np.unique(np.round(np.linspace(0, n - 1, k)).astype(int))]


def _cell_window(family, cell: Cell) -> tuple[float, float, float, bool]:
    """(t_ref, t_lo, t_hi, closed) of a cell's segments in strip coordinates."""
    closed = any(s.closed for s in cell.segments)
    mid = cell.segments[len(cell.segments) // 2]
    t_ref = float(family.strip_coords(mid.line[len(mid.line) // 2:len(mid.line) // 2 + 1])[0][0])
    if closed and family.period is not None:
        return t_ref, t_ref - family.period / 2, t_ref + family.period / 2, True
    ts = np.concatenate([family.strip_coords(s.line, t_ref)[0] for s in cell.segments])
    return t_ref, float(ts.min()), float(ts.max()), False


def cell_run(family, seg: Segmentation, cell: Cell, region: shapely.Geometry, prediction: DepthPrediction,
             params: ProcessParams, cfg: PlanConfig, reach_mm: float, prior: Prior | None = None
             ) -> tuple[Run, float, bool, float]:
    """The spacing run of a sub-region (aimed at ``params.target_depth_um``), its t_ref, whether it is closed,
    and its middle station (see the module's docstring).  prior : depth the face already has (a rework), added
    to the base depth that the run tops up."""
    lo, hi = cell_levels(seg, cell)
    width = hi - lo
    paths = max(1, int(round(width / cfg.pass_gap_mm)) + 1)
    while paths > 1 and (paths - 1) * cfg.gap_min_mm > width:
        paths -= 1
    t_ref, t_lo, t_hi, closed = _cell_window(family, cell)
    dt = cfg.station_mm / max(family.path_scale((lo + hi) / 2), 1e-9)
    if closed:
        na = max(int(np.ceil((t_hi - t_lo) / dt)), 8)
        t = t_lo + (t_hi - t_lo) * np.arange(na) / na
    else:
        na = max(int(np.ceil((t_hi - t_lo) / dt)) + 1, 2)
        t = np.linspace(t_lo, t_hi, na)
    phi = np.arange(lo - reach_mm, hi + reach_mm + 1e-9, cfg.row_mm)
    phi = phi[phi > family.min_level_mm]
    T, PH = np.meshgrid(t, phi, indexing="ij")
    xy = family.strip_xy(T.ravel(), PH.ravel())
    material = shapely.contains_xy(region, xy[:, 0], xy[:, 1]).reshape(T.shape)
    own = shapely.contains_xy(cell.polygon(seg.r_mm), xy[:, 0], xy[:, 1]).reshape(T.shape) & material
    base = prediction.depth(xy) + (0.0 if prior is None else prior.at_xy(xy))
    base = np.where(material, base.reshape(T.shape), 0.0)
    target = np.full(T.shape, params.target_depth_um)
    spare = max(width - (paths - 1) * cfg.gap_min_mm, 0.0)
    phi0 = lo + min(cfg.pass_gap_mm / 2, spare) if paths > 1 else (lo + hi) / 2
    run = Run(family=family, t=t, phi=phi, target_um=target, base_um=base, phi0_mm=phi0, paths=paths,
              gap_bounds_mm=(cfg.gap_min_mm, cfg.gap_max_mm), area=material, own=own, level_max_mm=hi,
              phi0_bounds_mm=(lo, hi), over_weight=cfg.over_weight, depth_weight=cfg.depth_weight,
              cover_mr_um=cfg.cover_mr_um, fit_weight=cfg.fit_weight)
    return run, t_ref, closed, (t_ref if closed else (t_lo + t_hi) / 2)


def plan_cell(family, seg: Segmentation, cell: Cell, face: Face, lifter: SurfaceLifter, prediction: DepthPrediction,
              params: ProcessParams, cfg: PlanConfig, plane_profile, reach_mm: float, prior: Prior | None = None,
              azimuth_rad: float = 0.0) -> tuple[CellPlan, bool]:
    """Spacing and dwell of one sub-region by the configured planner; and whether its passes are closed
    (prior: see :func:`cell_run`; azimuth_rad: the disc's tilt azimuth, :func:`plan_cells`)."""
    # The NLPs aim at wanted + aim; the over-grind limit stays at wanted + over-grind.
    aimed = dataclasses.replace(params, target_depth_um=params.target_depth_um + cfg.aim_um,
                                max_over_um=max(params.max_over_um - cfg.aim_um, 0.0))
    run, t_ref, closed, t_mid = cell_run(family, seg, cell, face.region, prediction, aimed, cfg, reach_mm, prior)
    lo, hi = cell_levels(seg, cell)
    # An open sub-region's passes end at the face's edges, where the patch overhangs a window or the rim: its
    # profiles are measured along the passes.  A closed one's at its middle station (the cost would be ~150
    # stations a ring, and the NLP's graph one B-spline per sample).
    stations = t_mid if closed else profile_stations(run, cfg)
    # the footprints' grid a quarter of the level step (1 mm for the paper's footprint, finer for a narrow one)
    table = profile_table(family, stations, lo, hi, lifter, face.contact_surface(params.pad_thickness_mm), params,
                          plane_profile, cfg.profile_step_mm, azimuth_rad=azimuth_rad,
                          spacing_mm=float(np.clip(cfg.profile_step_mm / 4.0, 0.25, 1.0)))
    model = SpacingModel(run, table, aimed)
    try:
        if closed and cfg.level_search != "off":
            sp: SpacingPlan = ring_levels(model, table, t_mid, (lo, hi), params, cfg)
        else:
            sp = plan_greedy(model, "paper" if cfg.spacing == "paper_greedy" else "gradient")
        if cfg.spacing == "global" and not (closed and cfg.level_search == "closed"):
            if len(sp.levels_mm) != run.paths:      # the greedy stopped early, or the level search chose another
                # count: plan that many paths globally
                run = dataclasses.replace(run, paths=len(sp.levels_mm))
                model = SpacingModel(run, table, aimed)
            sp = plan_global(model, sp)
    except SolveError as exc:
        # Not even one pass fits: at the largest feed it would push what the neighbours' footprints already
        # ground here above wanted + over-grind.  The sub-region keeps their depth and gets no passes.
        mat = run.own_points
        short = float(np.mean(np.maximum(run.target_um - run.base_um, 0.0)[mat])) if mat.any() else 0.0
        log.warning("sub-region %d: no pass fits (%s); its neighbours' footprints leave MR %.2f um there",
                    cell.index, exc.status, short)
        rms = float(np.sqrt(np.mean((run.base_um - run.target_um)[mat] ** 2))) if mat.any() else 0.0
        return CellPlan(cell=cell.index, levels_mm=np.zeros(0), t_stations=run.t, t_ref=t_ref,
                        dwell_per_mm=np.zeros((0, len(run.t))), t_extent=np.zeros((0, 2)), method="none",
                        status=f"no pass fits: {exc.status}", wall_s=0.0,
                        model_stats=DepthStats(short, rms, 0.0, 0.0, 0.0), profile=table), closed
    levels = np.clip(sp.levels_mm, lo, hi)
    log.info("sub-region %d: %d passes, gaps %s mm, MR %.2f um (model), %.1f s", cell.index, len(levels),
             np.round(np.diff(levels), 1).tolist(), sp.stats.mr_um, sp.wall_s)
    ext = np.full((len(levels), 2), np.nan)
    return CellPlan(cell=cell.index, levels_mm=levels, t_stations=run.t, t_ref=t_ref, dwell_per_mm=sp.dwell_per_mm,
                    t_extent=ext, method=sp.method, status=sp.status, wall_s=sp.wall_s, model_stats=sp.stats,
                    profile=table), closed


def ring_levels(model: SpacingModel, table: ProfileTable, t_mid: float, level_range: tuple[float, float],
                params: ProcessParams, cfg: PlanConfig) -> SpacingPlan:
    """The spacing plan of a closed sub-region by :func:`hubopt.planning.levels.search_levels`: levels every
    ``level_grid_mm`` over the sub-region's range, at most one pass more than its nominal count, each at a
    uniform feed, chosen on the cross-section at the profile's station (the base depth averaged along the
    ring); counted within tolerance against the wanted depth (``params``), aimed at the run's target; the
    chosen levels' feeds held under wanted + over-grind on every row of the run's material that they reach
    (:class:`~hubopt.planning.levels.Hold`)."""
    t0 = time.perf_counter()
    run = model.run
    P = profile_function(table)
    lo, hi = level_range
    grid = np.linspace(lo, hi, max(int(round((hi - lo) / cfg.level_grid_mm)) + 1, 2))
    own = run.own_points.any(axis=0)
    if not own.any():
        raise SolveError("level search: the sub-region has no own points", "no own points")
    phi_all = np.asarray(run.phi, float)

    def columns(rows: np.ndarray) -> np.ndarray:
        """(grid, rows) [um mm/s]: the depth at the rows of a pass at each grid level per unit feed rate."""
        phi = phi_all[rows]
        return np.array([P(L, phi - L, t_mid) * run.family.jacobian(L, phi) for L in grid])

    def ring_mean(points: np.ndarray) -> np.ndarray:
        """(nb,) [um]: the base depth of each row averaged over its ``points`` (na, nb) along the ring."""
        return np.where(points, run.base_um, 0.0).sum(axis=0) / np.maximum(points.sum(axis=0), 1)

    cols, base = columns(own), ring_mean(run.own_points)[own]
    band = (params.target_depth_um - BELOW_TOL_UM, params.target_depth_um + params.max_over_um)
    # The feeds keep the over-grind limit on every row of material the passes reach, the neighbours' too (a
    # pass on a dish or at a rim's lip grinds mostly outboard of its level), with the base averaged along the
    # ring as the own rows'; a row already past the limit is left to the feed refinement.
    base_h = ring_mean(run.material)
    rows = run.material.any(axis=0) & (base_h < band[1])
    hold = Hold(columns(rows), base_h[rows], band[1])
    choice = search_levels(cols, grid, run.target_um[0, own], band,
                           (1.0 / params.v_max_mm_s, 1.0 / params.v_min_mm_s), run.paths + 1,
                           (cfg.gap_min_mm, cfg.gap_max_mm), base, hold=hold)
    Q = np.tile(choice.dwell_per_mm[:, None], (1, len(run.t)))
    levels = choice.levels_mm
    status = (f"{choice.tried} level sets tried; the model of one cross-section (at the middle station, the base "
              f"averaged along the ring): {100 * choice.within_tol:.1f} % within tolerance, RMS {choice.rms_um:.1f} um"
              + (f", {choice.over_um:.1f} um over the limit at the fastest feed" if choice.over_um > 0 else "")
              + " (the feed refinement and the verifier judge the face)")
    log.info("level search: levels %s mm, feeds %s mm/s; %s", np.round(levels, 1).tolist(),
             np.round(1.0 / choice.dwell_per_mm, 1).tolist(), status)
    return plan_from_levels(model, levels, Q, "level_search", time.perf_counter() - t0, status)


def attach_feed(cp: CellPlan, passes: list[Pass], family, params: ProcessParams, closed: bool
                ) -> tuple[list[Pass], CellPlan]:
    """The passes with the feed of every point from the plan's dwell, and the plan with the passes' t ranges."""
    out, ext = [], []
    for pas, q in zip(passes, cp.dwell_per_mm):
        t, _ = family.strip_coords(pas.points_mm[:, :2], cp.t_ref)
        if closed:
            qq = np.interp(t, cp.t_stations, q, period=family.period)
            ext.append((np.nan, np.nan))
        else:
            qq = np.interp(t, cp.t_stations, q)
            ext.append((float(t.min()), float(t.max())))
        feed = np.clip(1.0 / qq, params.v_min_mm_s, params.v_max_mm_s)
        out.append(pas.with_feed(feed))
    return out, dataclasses.replace(cp, t_extent=np.array(ext, float).reshape(-1, 2))


@dataclass(frozen=True)
class CellPlans:
    """Every sub-region's plan (:func:`plan_cells`).

    plans : the plans by cell index (sub-regions under ``min_cell_mm2`` have none); passes : the passes, with
    their planned feed, of the sub-regions that have any, by cell index; prediction : the optimisers' own
    depth prediction of all of them.
    """

    plans: dict[int, CellPlan]
    passes: dict[int, list[Pass]] = field(repr=False)
    prediction: DepthPrediction = field(repr=False)


def plan_cells(seg: Segmentation, face: Face, lifter: SurfaceLifter, config: Config,
               progress: bool = False, prior: Prior | None = None, azimuth_rad: float = 0.0) -> CellPlans:
    """Plan the spacing and dwell of every sub-region, inner levels first: where the face curves across the
    feed the patch lies outward of the path (the dish of a hub), so a sub-region tops up what the one inside
    it left (see the module's docstring).  prior : the depth the face already has (a rework): each sub-region
    tops it up, and one where no face point of its own is short of wanted by more than the tolerance below
    (``BELOW_TOL_UM``) gets no passes.  azimuth_rad : the disc's tilt azimuth [rad] from the sweep curves'
    direction (:func:`~hubopt.model.contact.tool_axes`): 0, the paper's pose, or +-pi/2, the disc beside the
    passes; the profiles are measured with it and the passes carry its tilt direction (``Pass.tilt_dir``)."""
    from tqdm.auto import tqdm
    p, cfg = config.process, config.plan
    family = seg.family
    profile = _plane_profile(p, azimuth_rad)
    lo, hi = _grinding_span(profile)
    if azimuth_rad:
        lo0, hi0 = _grinding_span(_plane_profile(p, 0.0))
        cfg = scaled(cfg, (hi - lo) / (hi0 - lo0))
    reach = max(-lo, hi) + cfg.row_mm
    prediction = DepthPrediction(family)
    order = sorted(seg.cells, key=lambda c: (sum(cell_levels(seg, c)), c.index))
    plans: dict[int, CellPlan] = {}
    passes_of: dict[int, list[Pass]] = {}
    for cell in tqdm(order, desc=f"spacing ({cfg.spacing})", disable=not progress, leave=False):
        area = cell.polygon(seg.r_mm).area
        if area < cfg.min_cell_mm2:
            log.info("sub-region %d: %.0f mm^2, below min_cell_mm2: no passes", cell.index, area)
            continue
        if prior is not None and not _short(cell, seg, face, prior, p, cfg):
            log.info("sub-region %d: no face point of it is short of wanted by more than %g um: no passes", cell.index,
                     BELOW_TOL_UM)
            continue
        cp, closed = plan_cell(family, seg, cell, face, lifter, prediction, p, cfg, profile, reach, prior, azimuth_rad)
        if len(cp.levels_mm):
            passes = cell_passes(seg, cell, cp.levels_mm, lifter, p.ds_mm)
            if azimuth_rad:
                passes = [tilted(pas, family, azimuth_rad) for pas in passes]
            passes, cp = attach_feed(cp, passes, family, p, closed)
            prediction.add(cp)
            passes_of[cell.index] = passes
        plans[cell.index] = cp
    if not passes_of and prior is not None:
        raise InputError(f"nothing to rework: no sub-region has a face point short of wanted "
                         f"({p.target_depth_um:g} um) by more than {BELOW_TOL_UM:g} um")
    if not passes_of:
        largest = max((c.polygon(seg.r_mm).area for c in seg.cells), default=0.0)
        raise InputError(f"no sub-region of the face gets passes: the largest of the {len(seg.cells)} sub-regions is "
                         f"{largest:.0f} mm^2 ([plan] min_cell_mm2 = {cfg.min_cell_mm2:g} mm^2)")
    return CellPlans(plans, passes_of, prediction)


@functools.lru_cache(maxsize=8)
def _plane_profile(params: ProcessParams, azimuth_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """The cross profile (v [mm], P [um mm/s]) of one pass on a plane, the disc at ``azimuth_rad`` (kept for the
    next call with the same process and azimuth: a cross stage plans many patches at one azimuth)."""
    contact = solve_contact(plane_frames(params, azimuth_rad), Plane(np.zeros(3), np.array([0.0, 0.0, 1.0])), params)
    v, P = cross_profile(footprint(contact, params, 0.25))
    v.flags.writeable = P.flags.writeable = False
    return v, P


def _grinding_span(profile: tuple[np.ndarray, np.ndarray]) -> tuple[float, float]:
    """The least and greatest offsets v [mm] across the pass where a cross profile grinds."""
    v, P = profile
    v = v[P > 1e-9 * P.max()]
    return float(v.min()), float(v.max())


_SCALED = ("pass_gap_mm", "gap_min_mm", "gap_max_mm", "row_mm", "level_grid_mm", "profile_step_mm")
"""The lengths of ``[plan]`` that are set for the paper's footprint across the pass, and scale with its width."""


def scaled(cfg: PlanConfig, ratio: float) -> PlanConfig:
    """``cfg`` with the lengths of :data:`_SCALED` times ``ratio`` (a footprint ``ratio`` times as wide across the
    pass as the paper's pose's: the disc beside the passes), each held within its setting's bounds."""
    fields = {f.name: f for f in dataclasses.fields(cfg)}
    out = {}
    for name in _SCALED:
        meta = fields[name].metadata
        lo, hi = meta.get("lo"), meta.get("hi")
        value = getattr(cfg, name) * ratio
        out[name] = float(np.clip(value, lo if lo is not None else -np.inf, hi if hi is not None else np.inf))
    return dataclasses.replace(cfg, **out)


def tilted(pas: Pass, family, azimuth_rad: float) -> Pass:
    """The pass with the disc tilted at ``azimuth_rad`` [rad] from its sweep family's direction at each point
    (:func:`~hubopt.model.contact.tilt_direction`), whichever way the pass is run."""
    t, _ = family.strip_coords(pas.points_mm[:, :2])
    along, _ = family.directions(t)
    return pas.with_tilt(tilt_direction(pas.normals, np.column_stack([along, np.zeros(len(along))]), azimuth_rad))


def _short(cell: Cell, seg: Segmentation, face: Face, prior: Prior, params: ProcessParams, cfg: PlanConfig) -> bool:
    """Whether a face point of the sub-region, on a grid ``row_mm`` apart, is short of wanted by more than the
    tolerance below (``BELOW_TOL_UM``) under the ``prior`` depth."""
    poly = shapely.intersection(cell.polygon(seg.r_mm), face.region)
    if poly.is_empty:
        return False
    x0, y0, x1, y1 = poly.bounds
    gx, gy = np.meshgrid(np.arange(x0, x1 + cfg.row_mm, cfg.row_mm), np.arange(y0, y1 + cfg.row_mm, cfg.row_mm))
    xy = np.column_stack([gx.ravel(), gy.ravel()])
    xy = xy[shapely.contains_xy(poly, xy[:, 0], xy[:, 1])]
    if not len(xy):
        xy = np.array(poly.representative_point().coords)
    return bool(np.any(prior.at_xy(xy) < params.target_depth_um - BELOW_TOL_UM))
