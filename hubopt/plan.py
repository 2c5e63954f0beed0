"""The whole plan of a hub: face, segmentation, spacing and dwell in every sub-region, sequencing and the
executed trajectory, in one call (:func:`plan_hub`) or one command (``hubopt plan``).

Sub-regions are planned one after another (inner levels first), each as a spacing :class:`~hubopt.spacing.Run`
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
import logging
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import trimesh

from .contact import MeshSurface, Plane, plane_frames, solve_contact
from .errors import InputError, SolveError
from .face import Face, FaceRule, select_face
from .params import MoveParams, ProcessParams, _TomlMixin, choice, spec
from .levels import search_levels
from .passes import CellPath, Pass, SurfaceLifter, cell_levels, cell_passes, is_contact_move, cell_ends, zigzag
from .refine import FeedRefinement, feed_model, refine_feed
from .removal import footprint
from .segmentation import Arcs, Cell, Lines, Segmentation, segment
from .sequencing import METHODS, MoveModel, Sequence, sequence
from .spacing import (BELOW_TOL_UM, SLOWEST_FEED_MM_S, DepthStats, ProfileTable, Run, SpacingModel, SpacingPlan,
                      cross_profile, plan_from_levels, plan_global, plan_greedy, profile_function, zero_tails)
from .simulate import edge_cloud, face_cloud, simulate
from .surface import Surface, load_surface
from .trajectory import Timing, Trajectory, build_trajectory, drop_bottomed, time_parameterise

log = logging.getLogger(__name__)

SPACING_METHODS = ("greedy", "paper_greedy", "global")


@dataclass(frozen=True)
class PlanConfig(_TomlMixin):
    """How the pipeline plans (the ``[plan]`` table of a config file)."""

    TABLE = "plan"

    sweep: str = choice("arcs", ("arcs", "lines"), "sweep family of the segmentation")
    sweep_angle_deg: float = spec(90.0, "deg", "direction of straight sweeps (lines only)", lo=-360.0, hi=360.0)
    r_mm: float = spec(1.0, "mm", "sweep spacing r of the segmentation", lo=0.0)
    spacing: str = choice("greedy", SPACING_METHODS, "spacing planner: exact-gradient greedy, the paper's "
                          "derivative-free greedy, or global (started from the greedy)")
    pass_gap_mm: float = spec(20.0, "mm", "nominal gap between passes: sets each sub-region's number of passes",
                              lo=0.0)
    gap_min_mm: float = spec(2.0, "mm", "smallest gap between passes", lo=0.0)
    gap_max_mm: float = spec(30.0, "mm", "largest gap between passes", lo=0.0)
    station_mm: float = spec(8.0, "mm", "spacing of the planning stations along the passes", lo=0.0)
    row_mm: float = spec(2.0, "mm", "spacing of the planning rows across the passes", lo=0.0)
    sequencing: str = choice("auto", METHODS, "sequencing method")
    over_weight: float = spec(10.0, "1", "penalty on over-grind in the spacing NLPs: um of MR per um over (a "
                              "neighbour's footprint can leave a sub-region's border above the limit before it "
                              "is planned, so the limit cannot be hard there)", lo=0.0)
    depth_weight: float = spec(0.0, "1", "pull of the spacing NLPs towards the aimed depth from above: um of MR "
                               "per um of mean depth", lo=0.0, lo_open=False)
    profile_station_mm: float = spec(8.0, "mm", "spacing along an open sub-region's passes of the stations at "
                                     "which its cross profiles are measured on the face", lo=0.0)
    profile_step_mm: float = spec(4.0, "mm", "spacing of the levels at which each sub-region's cross profiles are "
                                  "measured on the face", lo=0.0)
    fit_weight: float = spec(0.05, "1/um", "pull of the spacing NLPs towards an even depth: um of MR per um^2 of "
                             "mean squared deviation from the aimed depth", lo=0.0, lo_open=False)
    aim_um: float = spec(5.0, "um", "the spacing NLPs aim this far above the wanted depth (inside the tolerance "
                         "band, so that what the model misses stays in it)", lo=0.0, lo_open=False)
    cover_mr_um: float = spec(0.5, "um", "the greedy adds passes to a sub-region until its MR is at most this",
                              lo=0.0, lo_open=False)
    max_facet_deg: float = spec(2.0, "deg", "median angle between neighbouring facets of the face (creases over 30 "
                                "deg not counted) above which the mesh counts as coarse: faceted normals and "
                                "facets make the contact model jump", lo=0.0)
    coarse: str = choice("refuse", ("refuse", "smooth"), "a coarse face mesh: refuse it, or smooth it by Loop "
                         "subdivision until its facets meet max_facet_deg")
    min_cell_mm2: float = spec(50.0, "mm^2", "sub-regions smaller than this get no passes (their neighbours' "
                               "footprints cover them)", lo=0.0, lo_open=False)
    level_search: str = choice("closed", ("closed", "polish", "off"), "pass levels of a closed (ring) "
                               "sub-region: chosen by discrete search over its cross profiles (hubopt.levels) and "
                               "kept in every mode (the global NLP then plans the open sub-regions only); "
                               "'polish': searched, then moved by the global NLP when spacing = global (default "
                               "hub: 89.9 % of the face within tolerance against 93.8 % kept); or 'off': by the "
                               "spacing planner")
    level_grid_mm: float = spec(2.0, "mm", "spacing of the candidate levels of the level search", lo=0.0)
    refine: str = choice("face", ("face", "off"), "feed refinement: plan the feed of every contact waypoint of "
                         "the built trajectory again for an even depth over the whole face (hubopt.refine), or off")
    refine_spacing_mm: float = spec(2.0, "mm", "spacing of the face points of the feed refinement", lo=0.0)
    refine_step_mm: float = spec(1.5, "mm", "pose step along the trajectory of the feed refinement's model (1.5: "
                                 "one pose per 1 mm move)", lo=0.0)
    refine_time_weight: float = spec(0.01, "um^2/s", "weight of the grinding time in the feed refinement, against "
                                     "the mean squared depth error", lo=0.0, lo_open=False)
    refine_knot_mm: float = spec(3.0, "mm", "the feed refinement plans the feed at contact waypoints this far "
                                 "apart (the nearest whole number of path steps; v^2 linear between)", lo=0.0)
    refine_over_weight: float = spec(100.0, "1", "weight of the squared depth above wanted + over-grind - "
                                     "refine_over_margin_um in the feed refinement, against the mean squared "
                                     "error (0: the mean square alone)", lo=0.0, lo_open=False)
    refine_over_margin_um: float = spec(6.0, "um", "the feed refinement holds the depth this far under wanted + "
                                        "over-grind (its model differs from the simulation by up to 6 um at a "
                                        "few points of the default hub)", lo=0.0, lo_open=False)
    sim_spacing_mm: float = spec(1.0, "mm", "spacing of the simulation's point cloud on the face", lo=0.0)
    sim_step_mm: float = spec(0.5, "mm", "pose step of the simulated trajectory", lo=0.0)
    seed: int = spec(0, "1", "seed of every random choice", lo=0, lo_open=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.gap_min_mm > self.gap_max_mm:
            raise InputError(f"PlanConfig.gap_min_mm = {self.gap_min_mm} mm is above gap_max_mm = "
                             f"{self.gap_max_mm} mm")


_TABLES = {"process": ProcessParams, "moves": MoveParams, "face": FaceRule, "plan": PlanConfig}


@dataclass(frozen=True)
class Config:
    """Everything a plan depends on: one table each in a TOML file ([process], [moves], [face], [plan])."""

    process: ProcessParams = ProcessParams()
    moves: MoveParams = MoveParams()
    face: FaceRule = FaceRule()
    plan: PlanConfig = PlanConfig()

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Config":
        unknown = sorted(set(data) - set(_TABLES))
        if unknown:
            raise InputError(f"config: unknown table(s) {unknown}; valid tables are {sorted(_TABLES)}")
        parts = {}
        for name, kind in _TABLES.items():
            table = data.get(name, {})
            if not isinstance(table, dict):
                raise InputError(f"config: [{name}] must be a table of keys, not {table!r}")
            parts[name] = kind.from_dict(table)
        return cls(**parts)

    @classmethod
    def from_toml(cls, path: str | Path) -> "Config":
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise InputError(f"config file not found: {path}") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"config file {path} cannot be read ({exc})") from None
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"{path}: not valid TOML ({exc})") from None
        return cls.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        return {name: dataclasses.asdict(getattr(self, name)) for name in _TABLES}

    def to_toml(self, path: str | Path) -> None:
        from .params import to_toml_text
        Path(path).write_text("\n".join(to_toml_text(getattr(self, n), n) for n in _TABLES))


# ----------------------------------------------------------------------------------- strip coordinates

def sweep_family(cfg: PlanConfig):
    """The sweep family of a config: concentric arcs about the axis, or lines at ``sweep_angle_deg``."""
    return Arcs() if cfg.sweep == "arcs" else Lines(float(np.radians(cfg.sweep_angle_deg)))


def strip_coords(family, xy: np.ndarray, t_ref: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(t, phi) of wheel-plane points (k, 2): arcs: angle in [t_ref - pi, t_ref + pi) [rad] and radius [mm];
    lines: along and across the lines [mm]."""
    xy = np.atleast_2d(np.asarray(xy, float))
    if isinstance(family, Arcs):
        rel = xy - np.asarray(family.centre, float)
        t = np.arctan2(rel[:, 1], rel[:, 0])
        t = t_ref + np.mod(t - t_ref + np.pi, 2 * np.pi) - np.pi
        return t, np.hypot(rel[:, 0], rel[:, 1])
    return xy @ family.direction, xy @ family.normal


def strip_xy(family, t: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Wheel-plane points (k, 2) [mm] at strip coordinates (t, phi)."""
    t, phi = np.asarray(t, float), np.asarray(phi, float)
    if isinstance(family, Arcs):
        return np.asarray(family.centre, float) + np.column_stack([phi * np.cos(t), phi * np.sin(t)])
    return np.outer(t, family.direction) + np.outer(phi, family.normal)


# ----------------------------------------------------------------------------------- per sub-region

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
    at any wheel-plane points."""

    def __init__(self, family):
        self.family = family
        self.cells: list[CellPlan] = []
        self._fns: list = []

    def add(self, cp: CellPlan) -> None:
        self.cells.append(cp)
        v = cp.profile.v_mm
        reach = float(np.max(np.abs(v[cp.profile.P.reshape(-1, len(v)).max(axis=0) > 0])))   # [mm] across the paths
        self._fns.append((profile_function(cp.profile), reach))

    def depth(self, xy: np.ndarray) -> np.ndarray:
        """Predicted depth (k,) [um] at wheel-plane points (k, 2)."""
        xy = np.atleast_2d(np.asarray(xy, float))
        out = np.zeros(len(xy))
        arcs = isinstance(self.family, Arcs)
        for cp, (P, reach) in zip(self.cells, self._fns):
            t, phi = strip_coords(self.family, xy, cp.t_ref)
            for L, q, ext in zip(cp.levels_mm, cp.dwell_per_mm, cp.t_extent):
                near = np.abs(phi - L) < reach
                if not near.any():
                    continue
                tt = t[near]
                if np.isnan(ext[0]):
                    qq = np.interp(tt, cp.t_stations, q, period=2 * np.pi)
                else:
                    qq = np.where((tt >= ext[0]) & (tt <= ext[1]), np.interp(tt, cp.t_stations, q), 0.0)
                J = L / phi[near] if arcs else 1.0
                out[near] += qq * P(L, phi[near] - L, tt) * J
        return out


def profile_table(family, t_samples, lo: float, hi: float, lifter: SurfaceLifter, surface, params: ProcessParams,
                  plane_profile: tuple[np.ndarray, np.ndarray], step_mm: float = 4.0, period: float = 0.0
                  ) -> ProfileTable:
    """Cross profiles P(t, L, v) [um mm/s] measured on the face: at levels every ``step_mm`` from lo - 2 to
    hi + 2 mm and at each station of ``t_samples`` (a number: one station, and a table without t), the tool
    is posed (lifted point, face normal, feed along the sweep curve), h solved against ``surface`` and the
    footprint integrated along the feed on the surface; v is the offset across the sweep curves in the
    wheel plane.  So curvature across the feed (which shifts the tilted disc's patch: 20 mm measured on the
    default hub's dish), and a rim, window or bore under part of the patch (which raises the pressure on
    what is left), enter the plan where they are.  Where the tool cannot be posed, the plane's profile
    stands in.  ``period``: 2 pi for the stations of a closed arc."""
    from .contact import DiscGrid, tool_frames
    v_pl, P_pl = plane_profile
    inner = v_pl[np.abs(v_pl) < 60]
    v = np.arange(np.floor(inner.min()) - 20.0, np.ceil(inner.max()) + 20.0 + 1e-9, 0.5)
    levels = np.linspace(lo - 2.0, hi + 2.0, max(int(np.ceil((hi - lo + 4.0) / step_mm)) + 1, 4))
    arcs = isinstance(family, Arcs)
    ts = np.atleast_1d(np.asarray(t_samples, float))
    T, LV = np.meshgrid(ts, levels, indexing="ij")
    pts, nrm, hit = lifter.lift(strip_xy(family, T.ravel(), LV.ravel()))
    plane_row = np.interp(v, v_pl, P_pl)
    rows = np.tile(plane_row, (T.size, 1))
    for k, (t, L) in enumerate(zip(T.ravel(), LV.ravel())):
        if (arcs and L <= 1.0) or not hit[k]:
            continue
        if arcs:
            along, across = np.array([-np.sin(t), np.cos(t)]), np.array([np.cos(t), np.sin(t)])
        else:
            along, across = family.direction, family.normal
        try:
            fr = tool_frames(pts[k], nrm[k], np.array([along[0], along[1], 0.0]), params)
            c = solve_contact(fr, surface, params, DiscGrid(30, 180))
            fp = footprint(c, params, 1.0, surface, oversample=2)
        except (InputError, SolveError):
            continue
        dphi = fp.v_mm * float(fr.c_axes[:2, 1] @ across)
        o = np.argsort(dphi)
        rows[k] = np.interp(v, dphi[o], fp.pass_profile(1.0)[o], left=0.0, right=0.0)
    vv, P = zero_tails(v, rows.reshape(len(ts), len(levels), len(v)))
    if np.ndim(t_samples) == 0:
        return ProfileTable(levels, vv, P[0])
    return ProfileTable(levels, vv, P, ts, period)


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
    t_ref = float(strip_coords(family, mid.line[len(mid.line) // 2:len(mid.line) // 2 + 1])[0][0])
    if closed and isinstance(family, Arcs):
        return t_ref, t_ref - np.pi, t_ref + np.pi, True
    ts = np.concatenate([strip_coords(family, s.line, t_ref)[0] for s in cell.segments])
    return t_ref, float(ts.min()), float(ts.max()), False


def cell_run(family, seg: Segmentation, cell: Cell, region: shapely.Geometry, prediction: DepthPrediction,
             params: ProcessParams, cfg: PlanConfig, reach_mm: float) -> tuple[Run, float, bool, float]:
    """The spacing run of a sub-region (aimed at ``params.target_depth_um``), its t_ref, whether it is closed,
    and its middle station (see the module's docstring)."""
    lo, hi = cell_levels(seg, cell)
    width = hi - lo
    paths = max(1, int(round(width / cfg.pass_gap_mm)) + 1)
    while paths > 1 and (paths - 1) * cfg.gap_min_mm > width:
        paths -= 1
    t_ref, t_lo, t_hi, closed = _cell_window(family, cell)
    arcs = isinstance(family, Arcs)
    scale = (lo + hi) / 2 if arcs else 1.0                      # mm of path per unit of t
    dt = cfg.station_mm / max(scale, 1e-9)
    if closed:
        na = max(int(np.ceil((t_hi - t_lo) / dt)), 8)
        t = t_lo + (t_hi - t_lo) * np.arange(na) / na
    else:
        na = max(int(np.ceil((t_hi - t_lo) / dt)) + 1, 2)
        t = np.linspace(t_lo, t_hi, na)
    phi = np.arange(lo - reach_mm, hi + reach_mm + 1e-9, cfg.row_mm)
    if arcs:
        phi = phi[phi > 1.0]
    T, PH = np.meshgrid(t, phi, indexing="ij")
    xy = strip_xy(family, T.ravel(), PH.ravel())
    material = shapely.contains_xy(region, xy[:, 0], xy[:, 1]).reshape(T.shape)
    own = shapely.contains_xy(cell.polygon(seg.r_mm), xy[:, 0], xy[:, 1]).reshape(T.shape) & material
    base = np.where(material, prediction.depth(xy).reshape(T.shape), 0.0)
    target = np.full(T.shape, params.target_depth_um)
    spare = max(width - (paths - 1) * cfg.gap_min_mm, 0.0)
    phi0 = lo + min(cfg.pass_gap_mm / 2, spare) if paths > 1 else (lo + hi) / 2
    run = Run("arcs" if arcs else "lines", t, phi, target, base, phi0, paths, (cfg.gap_min_mm, cfg.gap_max_mm),
              material, own, hi, (lo, hi), cfg.over_weight, cfg.depth_weight, cfg.cover_mr_um, cfg.fit_weight)
    return run, t_ref, closed, (t_ref if closed else (t_lo + t_hi) / 2)


def plan_cell(family, seg: Segmentation, cell: Cell, face: Face, lifter: SurfaceLifter, prediction: DepthPrediction,
              params: ProcessParams, cfg: PlanConfig, plane_profile, reach_mm: float) -> tuple[CellPlan, bool]:
    """Spacing and dwell of one sub-region by the configured planner; and whether its passes are closed."""
    # The NLPs aim at wanted + aim; the over-grind limit stays at wanted + over-grind.
    aimed = dataclasses.replace(params, target_depth_um=params.target_depth_um + cfg.aim_um,
                                max_over_um=max(params.max_over_um - cfg.aim_um, 0.0))
    run, t_ref, closed, t_mid = cell_run(family, seg, cell, face.region, prediction, aimed, cfg, reach_mm)
    lo, hi = cell_levels(seg, cell)
    # An open sub-region's passes end at the face's edges, where the patch overhangs a window or the rim: its
    # profiles are measured along the passes.  A closed one's at its middle station (the cost would be ~150
    # stations a ring, and the NLP's graph one B-spline per sample).
    stations = t_mid if closed else profile_stations(run, cfg)
    table = profile_table(family, stations, lo, hi, lifter, MeshSurface(face.mesh), params, plane_profile,
                          cfg.profile_step_mm)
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
        empty = DepthStats(short, float(np.sqrt(np.mean((run.base_um - run.target_um)[mat] ** 2))) if mat.any()
                           else 0.0, 0.0, 0.0, 0.0)
        return CellPlan(cell.index, np.zeros(0), run.t, t_ref, np.zeros((0, len(run.t))), np.zeros((0, 2)),
                        "none", f"no pass fits: {exc.status}", 0.0, empty, table), closed
    levels = np.clip(sp.levels_mm, lo, hi)
    log.info("sub-region %d: %d passes, gaps %s mm, MR %.2f um (model), %.1f s", cell.index, len(levels),
             np.round(np.diff(levels), 1).tolist(), sp.stats.mr_um, sp.wall_s)
    ext = np.full((len(levels), 2), np.nan)
    return CellPlan(cell.index, levels, run.t, t_ref, sp.dwell_per_mm, ext, sp.method, sp.status, sp.wall_s,
                    sp.stats, table), closed


def ring_levels(model: SpacingModel, table: ProfileTable, t_mid: float, level_range: tuple[float, float],
                params: ProcessParams, cfg: PlanConfig) -> SpacingPlan:
    """The spacing plan of a closed sub-region by :func:`hubopt.levels.search_levels`: levels every
    ``level_grid_mm`` over the sub-region's range, at most one pass more than its nominal count, each at a
    uniform feed, chosen on the cross-section at the profile's station (the base depth averaged along the
    ring); counted within tolerance against the wanted depth (``params``), aimed at the run's target."""
    t0 = time.perf_counter()
    run = model.run
    P = profile_function(table)
    lo, hi = level_range
    grid = np.linspace(lo, hi, max(int(round((hi - lo) / cfg.level_grid_mm)) + 1, 2))
    own = run.own_points.any(axis=0)
    if not own.any():
        raise SolveError("level search: the sub-region has no own points", "no own points")
    phi = np.asarray(run.phi, float)[own]
    arcs = run.family == "arcs"
    cols = np.array([P(L, phi - L, t_mid) * (L / phi if arcs else 1.0) for L in grid])
    mat = run.own_points[:, own]
    base = np.where(mat, run.base_um[:, own], 0.0).sum(axis=0) / np.maximum(mat.sum(axis=0), 1)
    band = (params.target_depth_um - BELOW_TOL_UM, params.target_depth_um + params.max_over_um)
    choice = search_levels(cols, grid, run.target_um[0, own], band,
                           (1.0 / params.v_max_mm_s, 1.0 / SLOWEST_FEED_MM_S), run.paths + 1,
                           (cfg.gap_min_mm, cfg.gap_max_mm), base)
    Q = np.tile(choice.dwell_per_mm[:, None], (1, len(run.t)))
    levels = choice.levels_mm
    status = (f"{choice.tried} level sets tried; cross-section {100 * choice.within_tol:.1f} % within tolerance, "
              f"RMS {choice.rms_um:.1f} um")
    log.info("level search: levels %s mm, feeds %s mm/s; %s", np.round(levels, 1).tolist(),
             np.round(1.0 / choice.dwell_per_mm, 1).tolist(), status)
    return plan_from_levels(model, levels, Q, "level_search", time.perf_counter() - t0, status)


def attach_feed(cp: CellPlan, passes: list[Pass], family, params: ProcessParams, closed: bool
                ) -> tuple[list[Pass], CellPlan]:
    """The passes with the feed of every point from the plan's dwell, and the plan with the passes' t ranges."""
    out, ext = [], []
    for pas, q in zip(passes, cp.dwell_per_mm):
        t, _ = strip_coords(family, pas.points_mm[:, :2], cp.t_ref)
        if closed:
            qq = np.interp(t, cp.t_stations, q, period=2 * np.pi)
            ext.append((np.nan, np.nan))
        else:
            qq = np.interp(t, cp.t_stations, q)
            ext.append((float(t.min()), float(t.max())))
        feed = np.clip(1.0 / qq, SLOWEST_FEED_MM_S, params.v_max_mm_s)
        out.append(pas.with_feed(feed))
    return out, dataclasses.replace(cp, t_extent=np.array(ext, float).reshape(-1, 2))


# ----------------------------------------------------------------------------------- the whole plan

PLAN_FORMAT = "hubopt-plan"
PLAN_VERSION = 1


@dataclass(frozen=True)
class Plan:
    """A whole plan, as saved (:mod:`hubopt.export`): what was planned, how, and the robot's trajectory.

    model : the model file; config : the configuration; cells : the sub-regions' plans (by cell index);
    order : the sub-regions with passes (indices into ``cells``) in visiting order; types (n,) : each one's path
    type 1-4 (indexed like ``cells``; 0 for a sub-region without passes); trajectory : the waypoints;
    planning_s : wall time of the planning [s].
    """

    model: str
    config: Config
    cells: tuple[CellPlan, ...]
    order: np.ndarray
    types: np.ndarray
    trajectory: Trajectory
    planning_s: float
    version: int = PLAN_VERSION


@dataclass(frozen=True)
class Planned:
    """A plan with the working objects it came from (for the simulator, the report and notebooks)."""

    plan: Plan
    surface: Surface = field(repr=False)
    face: Face = field(repr=False)
    segmentation: Segmentation = field(repr=False)
    paths: tuple[CellPath, ...] = field(repr=False)
    sequence: Sequence = field(repr=False)
    timing: Timing = field(repr=False)
    prediction: DepthPrediction = field(repr=False)
    stage_s: dict = field(default_factory=dict)
    refinement: FeedRefinement | None = field(default=None, repr=False)


def facet_angle_deg(mesh: trimesh.Trimesh) -> float:
    """Median angle [deg] between neighbouring facets that are neither coplanar (under 0.05 deg) nor a crease
    (over 30 deg): how coarsely a smooth surface is faceted (0 for a mesh of flat parts)."""
    a = np.degrees(mesh.face_adjacency_angles)
    a = a[(a > 0.05) & (a < 30.0)]
    return float(np.median(a)) if a.size else 0.0


def refine_face(face: Face, cfg: PlanConfig) -> Face:
    """The face as it is, or (``coarse = "smooth"``) Loop-subdivided until its facets meet ``max_facet_deg``;
    a coarse face is refused by default with what to do."""
    angle = facet_angle_deg(face.mesh)
    if angle <= cfg.max_facet_deg:
        return face
    if cfg.coarse == "refuse":
        raise InputError(f"{face.surface.source}: the face mesh is coarse (neighbouring facets {angle:.1f} deg apart, "
                         f"more than max_facet_deg = {cfg.max_facet_deg:g}): its faceted normals make the contact "
                         "model jump; export it finer, or set coarse = \"smooth\" in the [plan] table to refine it")
    mesh = face.mesh
    for _ in range(4):
        mesh = mesh.subdivide_loop(iterations=1)
        if facet_angle_deg(mesh) <= cfg.max_facet_deg:
            break
    log.info("coarse face: facets %.1f deg apart; Loop-subdivided to %.1f deg (%d triangles)", angle,
             facet_angle_deg(mesh), len(mesh.faces))
    return dataclasses.replace(face, mesh=mesh)


def _progress(enabled: bool, total: int, desc: str):
    from tqdm.auto import tqdm
    return tqdm(total=total, desc=desc, disable=not enabled, leave=False)


def plan_hub(model: str | Path | None = None, config: Config = Config(), *, surface: Surface | None = None,
             scale: float = 1.0, axis=(0.0, 0.0, 1.0), progress: bool = False) -> Planned:
    """Plan a hub: load (or take ``surface``), select the face, segment, plan every sub-region, sequence,
    build and time the trajectory.  ``model`` None: the shipped default hub."""
    from .hubgen import DEFAULT_MODEL, shipped_model_path
    t_all = time.perf_counter()
    stage: dict[str, float] = {}
    p, cfg = config.process, config.plan
    t0 = time.perf_counter()
    if surface is None:
        model = str(model) if model is not None else str(shipped_model_path(DEFAULT_MODEL))
        surface = load_surface(model, scale=scale, axis=axis)
    else:
        model = surface.source
    face = refine_face(select_face(surface, config.face), cfg)
    family = sweep_family(cfg)
    seg = segment(face.region, family, cfg.r_mm, min_width_mm=2 * p.disc_radius_mm)
    lifter = SurfaceLifter(face.mesh)
    stage["face_and_segmentation_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    contact = solve_contact(plane_frames(p), Plane(np.zeros(3), np.array([0.0, 0.0, 1.0])), p)
    profile = cross_profile(footprint(contact, p, 0.25))
    v, P = profile
    reach = float(np.max(np.abs(v[P > 1e-9 * P.max()]))) + cfg.row_mm
    prediction = DepthPrediction(family)
    # Inner levels first: where the face curves across the feed, the patch lies outward of the path (the dish
    # of a hub), so a sub-region tops up what the one inside it left.
    order_plan = sorted(seg.cells, key=lambda c: (sum(cell_levels(seg, c)), c.index))
    cell_plans: dict[int, CellPlan] = {}
    cell_passes_: dict[int, list[Pass]] = {}
    bar = _progress(progress, len(order_plan), f"spacing ({cfg.spacing})")
    for cell in order_plan:
        if cell.polygon(seg.r_mm).area < cfg.min_cell_mm2:
            log.info("sub-region %d: %.0f mm^2, below min_cell_mm2: no passes", cell.index,
                     cell.polygon(seg.r_mm).area)
            bar.update(1)
            continue
        cp, closed = plan_cell(family, seg, cell, face, lifter, prediction, p, cfg, profile, reach)
        bar.update(1)
        if len(cp.levels_mm):
            passes = cell_passes(seg, cell, cp.levels_mm, lifter, p.ds_mm)
            passes, cp = attach_feed(cp, passes, family, p, closed)
            prediction.add(cp)
            cell_passes_[cell.index] = passes
        cell_plans[cell.index] = cp
    bar.close()
    stage["spacing_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    idx = sorted(cell_passes_)
    grown = face.region.buffer(1e-3)
    mm = MoveModel(config.moves, contact=lambda a, b: is_contact_move(a, b, grown, cfg.pass_gap_mm))
    ends = cell_ends([cell_passes_[i] for i in idx])
    seq = sequence(ends, mm, cfg.sequencing, seed=cfg.seed)
    paths = tuple(zigzag(cell_passes_[idx[k]], int(seq.types[k])) for k in seq.order)
    traj = build_trajectory(list(paths), seq, p, config.moves, lifter)
    traj, _ = drop_bottomed(traj, MeshSurface(face.mesh), p)
    timing = time_parameterise(traj, p)
    stage["sequencing_and_trajectory_s"] = time.perf_counter() - t0
    refinement = None
    if cfg.refine == "face":
        t0 = time.perf_counter()
        bar = _progress(progress, 1, "feed refinement")
        cloud = face_cloud(face.region, lifter, cfg.refine_spacing_mm)
        edge = edge_cloud(face.region, lifter, cfg.refine_spacing_mm / 2)
        dense = face_cloud(face.region, lifter, cfg.sim_spacing_mm)
        removal = feed_model(traj, MeshSurface(face.mesh), cloud.points_mm, p, cfg.refine_step_mm,
                             held_mm=np.vstack([edge.points_mm, dense.points_mm]))
        traj, refinement = refine_feed(traj, timing, removal, p, cfg.aim_um, cfg.refine_time_weight,
                                       over_weight=cfg.refine_over_weight, over_margin_um=cfg.refine_over_margin_um,
                                       knot_every=max(1, round(cfg.refine_knot_mm / p.ds_mm)))
        timing = time_parameterise(traj, p)
        bar.update(1)
        bar.close()
        stage["refine_s"] = time.perf_counter() - t0
    planned_cells = sorted(cell_plans)
    pos = {c: k for k, c in enumerate(planned_cells)}          # cell index -> position in Plan.cells
    order = np.array([pos[idx[k]] for k in seq.order], int)
    types = np.zeros(len(planned_cells), int)
    types[[pos[i] for i in idx]] = seq.types
    plan = Plan(model, config, tuple(cell_plans[i] for i in planned_cells), order, types, traj,
                time.perf_counter() - t_all)
    log.info("plan: %d sub-regions, %d passes, %d lifts, %.0f s grinding + %.0f s moves", len(idx),
             sum(len(c.levels_mm) for c in plan.cells), seq.lifts, timing.contact_s, timing.air_s)
    return Planned(plan, surface, face, seg, paths, seq, timing, prediction, stage, refinement)


def simulate_plan(planned: Planned, progress: bool = False, spacing_mm: float | None = None,
                  step_mm: float | None = None):
    """The simulated depth map of a plan over the whole face (:func:`hubopt.simulate.simulate`)."""
    cfg = planned.plan.config.plan
    cloud = face_cloud(planned.face.region, SurfaceLifter(planned.face.mesh), spacing_mm or cfg.sim_spacing_mm)
    bar = _progress(progress, 1, "simulation")

    def tick(k, n):
        bar.total = n
        bar.n = k
        bar.refresh()
    dm = simulate(planned.plan.trajectory, planned.timing, cloud, planned.plan.config.process,
                  MeshSurface(planned.face.mesh), step_mm or cfg.sim_step_mm, progress=tick)
    bar.close()
    return dm


def summary(planned: Planned, depth_map=None) -> dict[str, Any]:
    """The figures of a plan (and of its simulation): sub-regions, passes, lifts, interval length, times,
    and the simulated MR, RMS, share within tolerance and largest over-grind."""
    plan, seq, tm = planned.plan, planned.sequence, planned.timing
    traj = plan.trajectory
    seg_len = np.linalg.norm(np.diff(traj.points_mm, axis=0), axis=1)
    out: dict[str, Any] = {
        "model": plan.model, "spacing": plan.config.plan.spacing, "sweep": plan.config.plan.sweep,
        "sub_regions": len(plan.cells), "passes": int(sum(len(c.levels_mm) for c in plan.cells)),
        "lifts": int(seq.lifts), "interval_mm": float(seq.interval_mm),
        "contact_length_mm": float(seg_len[traj.contact_moves].sum()),
        "grinding_s": tm.contact_s, "air_s": tm.air_s, "total_s": tm.total_s,
        "waypoints": len(traj), "planning_s": plan.planning_s, **planned.stage_s,
    }
    ref = planned.refinement
    if ref is not None:
        out["refine"] = {"status": ref.status, "iterations": ref.iterations, "wall_s": ref.wall_s,
                         "model_points": int(ref.model.in_area.sum()),
                         "model_held_points": int((~ref.model.in_area).sum()), "model_poses": ref.model.poses,
                         "model_max_over_um_after": ref.after.max_over_um,
                         "model_max_over_um_held_after": (ref.held_after.max_over_um
                                                           if ref.held_after is not None else 0.0),
                         "model_within_tol_before": ref.before.within_tol,
                         "model_within_tol_after": ref.after.within_tol,
                         "model_rms_um_before": ref.before.rms_um, "model_rms_um_after": ref.after.rms_um,
                         "model_grinding_s_before": ref.before.time_s, "model_grinding_s_after": ref.after.time_s}
    if depth_map is not None:
        s = depth_map.stats
        out.update({"mr_um": s.mr_um, "rms_um": s.rms_um, "within_tol": s.within_tol, "max_over_um": s.max_over_um,
                    "cloud_points": len(depth_map.cloud), "poses": depth_map.poses,
                    "h_min_mm": depth_map.h_range_mm[0], "h_max_mm": depth_map.h_range_mm[1],
                    "bottomed_poses": depth_map.bottomed_poses})
    return out

