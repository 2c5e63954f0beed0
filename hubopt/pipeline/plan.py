"""The whole plan of a hub, in one call (:func:`plan_hub`) or one command (``hubopt plan``), as a list of
stages, each with one typed result:

1. :func:`layout_face` -> :class:`Layout`: the part, its face and the face's sub-regions;
   :func:`~hubopt.pipeline.reach.reach_map`, then :func:`~hubopt.pipeline.cross.sweep_where_along`: the sweep's
   sub-regions less the patches, at least the disc's area, where no pose along its curves keeps the tool clear
   and presses the face;
2. :func:`~hubopt.pipeline.cells.plan_cells` -> :class:`~hubopt.pipeline.cells.CellPlans`: every
   sub-region's pass levels and dwell; :func:`~hubopt.pipeline.cross.cross_cells`: straight cross passes where
   the tool is clear of the part, but not along the sweep's passes;
3. :func:`sequence_cells` -> :class:`Sequenced`: the sub-regions' order and path types;
4. :func:`trajectory_of` -> :class:`Motion`: the waypoints and their timing; :func:`trim_motion`: less the moves
   that would grind a point past the limit even at the fastest feed (and, in a rework, those with nothing short);
5. :func:`refine_motion` -> :class:`Motion`: the feed planned again over the whole face;
   :func:`tighten_motion`: verified and refined again where the verifier finds excess (bounded rounds);
6. :func:`~hubopt.cell.reach.cell_reach` -> :class:`~hubopt.cell.reach.CellReach`: the cell's arm against the
   trajectory (inverse kinematics, joint limits, wrist, joint speeds, the wheel's rotation on the fixture);
7. :func:`assemble_plan` -> :class:`Plan`: what is saved; :func:`simulate_plan` replays it (the planner's
   prediction) and :func:`verify_trajectory` judges it (the verifier).
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ..cell.reach import CellReach, cell_reach, joint_limited_air
from ..errors import InputError
from ..geometry.cloud import edge_cloud, face_cloud
from ..geometry.face import Face, select_face, smooth_face
from ..geometry.passes import CellPath, Pass, SurfaceLifter, cell_ends, is_contact_move, zigzag
from ..geometry.segmentation import Segmentation, segment
from ..geometry.surface import Surface, load_surface
from ..measure.prior import Prior
from ..model import dynamics as dyn
from ..model.feasibility import check_force
from ..model.figures import BELOW_TOL_UM, depth_stats
from ..model.removal import plane_footprint_length_mm
from ..motion.refine import (
    FeedModel,
    FeedRefinement,
    feed_model,
    hold_matrix,
    mend_feed,
    process_terms,
    refine_feed,
)
from ..motion.trajectory import (
    Timing,
    Trajectory,
    build_trajectory,
    clear_trajectory,
    drop_bottomed,
    fly_ramps,
    leave_out,
    overrun_edges,
    safe_air_moves,
    time_parameterise,
    turn_limited,
    turn_speed_caps,
)
from ..params import MoveParams, ProcessParams
from ..planning.sequencing import MoveModel, Sequence, sequence
from ..verify.simulate import simulate
from ..verify.verifier import Verification, VerifyPoints, line_points, part_mesh, verify, verify_points
from .cells import CellPlan, CellPlans, DepthPrediction, plan_cells
from .config import Config
from .cross import cross_cells, sweep_where_along
from .reach import Reach, reach_map

log = logging.getLogger(__name__)


PLAN_FORMAT = "hubopt-plan"
PLAN_VERSION = 2
"""Version 2: the force is the config's alone (version 1 also held a copy in the trajectory, which is ignored)."""


@dataclass(frozen=True)
class Plan:
    """A whole plan, as saved (:mod:`hubopt.io.export`): what was planned, how, and the robot's trajectory.

    model : the model file; config : the configuration; cells : the sub-regions' plans (by cell index);
    order : the sub-regions with passes (indices into ``cells``) in visiting order; types (n,) : each one's path
    type 1-4 (indexed like ``cells``; 0 for a sub-region without passes); trajectory : the waypoints;
    planning_s : wall time of the planning [s]; scale, axis (3,) : how the model file was read into the wheel
    frame (:func:`~hubopt.geometry.surface.load_surface`; axis: the wheel's axis in the file, towards the face);
    model_to_wheel (4, 4) : the rigid transform from the file's coordinates times ``scale`` to the wheel frame,
    in which the waypoints are written; prior : the depth the face had before this program (a rework of a
    measured part, :func:`hubopt.pipeline.rework.rework`), counted in every verified figure; None: none.
    """

    model: str
    config: Config
    cells: tuple[CellPlan, ...]
    order: np.ndarray
    types: np.ndarray
    trajectory: Trajectory
    planning_s: float
    version: int = PLAN_VERSION
    scale: float = 1.0
    axis: tuple = (0.0, 0.0, 1.0)
    model_to_wheel: np.ndarray = field(default_factory=lambda: np.eye(4))
    prior: Prior | None = field(default=None, repr=False)


@dataclass(frozen=True)
class Planned:
    """A plan with the working objects it came from (for the simulator, the report and notebooks);
    tightening : the verify-and-tighten rounds (:func:`tighten_motion`), one dict each; reach : the reachability
    map (:func:`~hubopt.pipeline.reach.reach_map`); clearance : what the tool clearance changed in the
    trajectory (:func:`~hubopt.motion.trajectory.clear_trajectory`); robot : the cell's arm against the
    trajectory (:func:`~hubopt.cell.reach.cell_reach`); cross : see below."""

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
    tightening: tuple = ()
    reach: Reach | None = field(default=None, repr=False)
    clearance: dict = field(default_factory=dict)
    robot: CellReach | None = field(default=None, repr=False)
    cross: tuple = field(default=(), repr=False)
    """The patches ground by cross passes (:class:`~hubopt.pipeline.cross.CrossPatch`)."""


def progress_bar(enabled: bool, total: int | None, desc: str):
    """A tqdm bar for a stage (disabled: a silent one); total None: a counter (Ipopt's iterations)."""
    from tqdm.auto import tqdm
    return tqdm(total=total, desc=desc, disable=not enabled, leave=False)


@contextmanager
def iteration_bar(enabled: bool, desc: str):
    """A counter of Ipopt's iterations for a feed refinement: yields the ``on_iteration`` tick of
    :func:`~hubopt.motion.refine.refine_feed` (None when disabled: no callback at all), and closes the bar."""
    bar = progress_bar(enabled, None, f"{desc} (Ipopt iterations)")
    try:
        yield (lambda: bar.update(1)) if enabled else None
    finally:
        bar.close()


@dataclass(frozen=True)
class Layout:
    """The face to grind and its sub-regions: the first stage of :func:`plan_hub` (:func:`layout_face`).

    model : the model file (or the surface's source); surface : the part in the wheel frame [mm]; face : the
    front face to grind; segmentation : its sub-regions by the configured sweep family; lifter : lifts
    wheel-plane points onto the face mesh; scale : how the model file was read (the frame is the surface's
    ``model_to_wheel``).
    """

    model: str
    surface: Surface = field(repr=False)
    face: Face = field(repr=False)
    segmentation: Segmentation = field(repr=False)
    lifter: SurfaceLifter = field(repr=False)
    scale: float = 1.0

    @property
    def axis(self) -> tuple:
        """The wheel's axis (3,) in the model file, towards the face."""
        return tuple(float(a) for a in self.surface.model_to_wheel[2, :3])


def layout_face(model: str | Path | None, config: Config, *, surface: Surface | None = None, scale: float = 1.0,
                axis="auto", model_to_wheel: np.ndarray | None = None) -> Layout:
    """Load the model (or take ``surface``), select its face, smooth a coarse one as the config says, and
    segment it.  ``model`` None: the shipped default hub.  scale : factor to mm; axis : "auto" (the wheel frame
    found from the mesh) or the wheel axis (3,) in the file, towards the face; model_to_wheel (4, 4) : a recorded
    frame, used instead of finding one."""
    cfg = config.plan
    model, surface, face = load_face(model, config, surface=surface, scale=scale, axis=axis,
                                     model_to_wheel=model_to_wheel)
    seg = segment(face.region, cfg.sweep_family(), cfg.r_mm, min_width_mm=2 * config.process.disc_radius_mm)
    return Layout(model, surface, face, seg, SurfaceLifter(face.mesh), float(scale))


def load_face(model: str | Path | None, config: Config, *, surface: Surface | None = None, scale: float = 1.0,
              axis="auto", model_to_wheel: np.ndarray | None = None) -> tuple[str, Surface, Face]:
    """The model file's path (absolute; ``model`` None: the shipped default hub), the part in the wheel frame
    and its front face, smoothed where coarse as the config says (see :func:`layout_face`; model_to_wheel : a
    recorded frame, used instead of finding one)."""
    from ..geometry.hubgen import DEFAULT_MODEL, shipped_model_path
    if surface is None:
        path = Path(model) if model is not None else Path(shipped_model_path(DEFAULT_MODEL))
        surface = load_surface(path, scale=scale, axis=axis, model_to_wheel=model_to_wheel, part=config.face.part)
        model = str(path.resolve())
    else:
        model = surface.source
    face = smooth_face(select_face(surface, config.face), config.plan.max_facet_deg, config.plan.coarse,
                       config.face.min_hole_mm2)
    return str(model), surface, face


@dataclass(frozen=True)
class Sequenced:
    """The sub-regions' visiting order and path types (:func:`sequence_cells`).

    cells (n,) : the cell indices with passes, increasing (the sequence numbers them 0 .. n - 1);
    sequence : order and types over them; paths : the zig-zag paths in visiting order.
    """

    cells: tuple[int, ...]
    sequence: Sequence
    paths: tuple[CellPath, ...] = field(repr=False)


def sequence_cells(passes: dict[int, list[Pass]], layout: Layout, config: Config) -> Sequenced:
    """Order the sub-regions with passes (``passes`` by cell index) and choose their path types so that the
    moves between them take the least time; contact moves are those that stay on the face and are at most a
    pass gap long."""
    cfg = config.plan
    idx = tuple(sorted(passes))
    grown = layout.face.region.buffer(1e-3)
    mm = MoveModel(config.moves, contact=lambda a, b: is_contact_move(a, b, grown, cfg.pass_gap_mm))
    seq = sequence(cell_ends([passes[i] for i in idx]), mm, cfg.sequencing, seed=cfg.seed)
    paths = tuple(zigzag(passes[idx[k]], int(seq.types[k])) for k in seq.order)
    return Sequenced(idx, seq, paths)


@dataclass(frozen=True)
class Motion:
    """The executed trajectory and its timing; the feed refinement's result when it ran; clearance: what
    :func:`~hubopt.motion.trajectory.clear_trajectory` changed (counts); removal: see below."""

    trajectory: Trajectory = field(repr=False)
    timing: Timing = field(repr=False)
    refinement: FeedRefinement | None = field(default=None, repr=False)
    clearance: dict = field(default_factory=dict)
    removal: FeedModel | None = field(default=None, repr=False)
    """The feed refinement's removal model of this trajectory (:func:`face_removal`), when already built."""


def trajectory_of(sequenced: Sequenced, layout: Layout, config: Config) -> Motion:
    """The waypoints of the sequenced paths with landings, lifts and travel, with the tool kept clear of the
    part (each run's tilt side chosen, what still strikes left out; moves in the air that would strike it
    routed over the part's top + ``lift_mm``), the runs that leave the face at its edge continued past it
    (``[plan] overrun``, :func:`~hubopt.motion.trajectory.overrun_edges`), less the waypoints that would bottom
    out the pad, timed under the feed and acceleration limits.  A start position below the part's top +
    ``lift_mm`` is raised to it."""
    p, moves = config.process, config.moves
    safe_z = float(layout.face.part_mesh.bounds[1, 2]) + moves.lift_mm
    if moves.start_mm[2] < safe_z:
        log.info("trajectory: the start position's z = %.1f mm is below the part's top + lift_mm (%.1f mm): the tool "
                 "starts above it", moves.start_mm[2], safe_z)
        moves = replace(moves, start_mm=(moves.start_mm[0], moves.start_mm[1], safe_z))
    traj = build_trajectory(list(sequenced.paths), sequenced.sequence, p, moves, layout.lifter)
    clear = layout.face.clearance(config.tool, p)
    n_contact = int(np.count_nonzero(traj.contact))
    traj, counts = clear_trajectory(traj, clear, p, moves)
    if n_contact and not np.any(traj.contact):
        hint = 'set [plan] cross = "lines" or "beside" for passes in other directions, or '
        hint = hint if config.plan.cross == "off" else ""
        raise InputError(f"tool clearance: all {n_contact} contact waypoints of the passes would strike the part "
                         f"with the tool (disc radius {p.disc_radius_mm:g} mm, plate, housing) tilted to either side: "
                         f"nothing of this face can be ground with this tool; {hint}give a smaller tool in [tool] and "
                         f"[process], or check the wheel's axis (--axis)")
    surface = layout.face.contact_surface(p.pad_thickness_mm)
    if config.plan.overrun == "footprint":
        traj, counts["ends_overrun"] = overrun_edges(traj, layout.face.region, surface, clear, p,
                                                     plane_footprint_length_mm(p) / 2.0)
    traj, _ = drop_bottomed(traj, surface, p)
    traj, routing = safe_air_moves(traj, clear, p, moves, safe_z)
    counts.update(_routing_counts(routing))
    traj = turn_limited(traj, p, moves.max_turn_deg_s)
    return Motion(traj, time_parameterise(traj, p), clearance=counts)


def fly_landings(motion: Motion, layout: Layout, config: Config) -> Motion:
    """The motion with its landings and lifts flown at the landing speed until the pad is within
    ``[moves] approach_mm`` of the part (:func:`~hubopt.motion.trajectory.fly_ramps`, the gaps to the whole part
    under the disc), timed again; the contact moves, and so the depth, are unchanged."""
    p = config.process
    flown, split = fly_ramps(motion.trajectory, layout.face.contact_surface(p.pad_thickness_mm), p, config.moves)
    if not split:
        return motion
    timing = time_parameterise(flown, p)
    log.info("trajectory: %d landings and lifts flown at %.0f mm/s while the pad is over %.1f mm clear of the part "
             "(moves %.1f s -> %.1f s)", split, config.moves.landing_mm_s, config.moves.approach_mm,
             motion.timing.air_s, timing.air_s)
    return replace(motion, trajectory=flown, timing=timing, clearance={**motion.clearance, "ramps_split": split})


_TRIM_ROUNDS = 500
"""The most rounds in which :func:`trim_motion` leaves out the worst move at each point still past the limit."""


def trim_motion(motion: Motion, layout: Layout, config: Config, prior: Prior | None = None,
                limit_um: np.ndarray | None = None) -> Motion:
    """The trajectory ground nowhere past the limit even at the fastest feed, and a rework's only where something
    is missing.  At the feed refinement's points (its grid, the face's edges and the dense cloud it holds under
    the limit), with the feed model's footprints of every move:

    * a plan's candidates are all its contact moves; in a rework a point is short when ``prior`` leaves it short
      of wanted by more than the tolerance below (``BELOW_TOL_UM``), and a contact move is a candidate when its
      poses grind a short point;
    * with the candidates' waypoints kept, the least depth at each point is what the kept moves grind at the
      fastest feed the tool can run (:func:`fastest_feed`); where prior + least exceeds wanted + over-grind -
      ``refine_over_margin_um`` (or where a point the prior already puts past it is touched at all), both
      waypoints of the kept move that grinds most there are left out, and the least depth is found again, until
      no point exceeds (over-grinding is never traded for depth; the feed can then hold every point under its
      limit).  With a landing transient, the least depth includes every kept piece's touch-down hold (at its
      first waypoint, by :func:`~hubopt.motion.refine.hold_matrix`, the feed refinement's own), so a touch-down
      moves on to where its spot has room.

    A pad that rests on an edge, a ridge or a wall beside the face presses so hard there that no feed holds
    the point under the limit; such a move is left out (the area is not ground, and the verifier counts it
    short), not traded for over-grinding.  The waypoints not kept are left out, each run split there by a lift
    (:func:`~hubopt.motion.trajectory.leave_out`); the air moves are routed clear again and the whole timed
    again.  A plan with nothing to leave out is returned as it is.  limit_um : (m,) [um] the limit at the trim's
    points (those of :func:`face_removal`) in place of wanted + over-grind - margin (the verify-and-tighten
    rounds': lower where the verifier found a point that no feed holds)."""
    p, cfg, moves = config.process, config.plan, config.moves
    face, traj = layout.face, motion.trajectory
    removal = face_removal(traj, layout, config)
    pts = removal.points_mm
    rework = prior is not None
    what = "rework" if rework else "plan"
    pre = prior.at(pts) if rework else np.zeros(len(pts))
    short = pre < p.target_depth_um - BELOW_TOL_UM
    plain = p.target_depth_um + p.max_over_um - cfg.refine_over_margin_um
    limit = plain if limit_um is None else np.minimum(np.asarray(limit_um, float), plain)
    A = sp.csc_matrix(removal.A)
    move = np.asarray(removal.pose_move, int)
    contact = np.asarray(traj.contact, bool)
    if rework:
        keep = np.zeros(len(traj), bool)
        grinds_short = move[np.asarray(A[short].getnnz(axis=0)) > 0]
        keep[grinds_short] = keep[grinds_short + 1] = True
    else:
        keep = contact.copy()
    surface = face.contact_surface(p.pad_thickness_mm)
    holds: dict[int, sp.csc_matrix] = {}              # a touch-down's hold depth at pts, by its waypoint
    # each pose's slowness at the fastest feed the arm can run (v_max, less on a tight curve and where it must
    # slow down for one under the acceleration limit)
    fastest = removal.pose_slowness(1.0 / fastest_feed(traj, p, moves)[removal.waypoints])
    rounds = 0
    while True:
        live = keep[move] & keep[move + 1] & contact[move] & contact[move + 1]          # (q,) poses still ground
        slow = np.where(live, fastest, 0.0)
        least = np.asarray(A @ slow).ravel()
        starts = np.zeros(0, int)
        if dyn.holds(p):                              # the hold at every touch-down: each kept piece's first waypoint
            kept = keep & contact
            starts = np.flatnonzero(kept & ~np.concatenate([[False], kept[:-1]]))
            new = [k for k in starts if k not in holds]
            if new:
                H = hold_matrix(traj, np.array(new, int), pts, surface, p)
                holds.update({k: H[:, [j]] for j, k in enumerate(new)})
            if len(starts):
                held = sp.csr_matrix(sp.hstack([holds[k] for k in starts]))
                least += np.asarray(held.sum(axis=1)).ravel()
        over = (least > 0) & ((pre + least > limit + 1e-9) | (pre > limit))
        if not over.any():
            break
        if rounds >= _TRIM_ROUNDS:
            log.warning("%s: after %d rounds of leaving out moves, %d points are still ground past wanted + "
                        "over-grind - refine_over_margin_um at the fastest feed (by up to %.1f um); the feed "
                        "refinement gives them up and the verifier counts them", what, rounds, int(over.sum()),
                        float(np.max(np.where(over, pre + least - limit, 0.0))))
            break
        # At each offending point only the move that grinds most there is left out (a touch-down's hold counts
        # as its piece's first move, so leaving it out moves the touch-down on); the least depth is found again.
        sub = sp.csr_matrix(A[over] @ sp.diags(slow))
        worst_move = move[np.asarray(sub.argmax(axis=1)).ravel()]
        worst = np.asarray(sub.max(axis=1).todense()).ravel()
        if len(starts):
            hs = held[over]
            by_hold = np.asarray(hs.max(axis=1).todense()).ravel() > worst
            worst_move = np.where(by_hold, starts[np.asarray(hs.argmax(axis=1)).ravel()], worst_move)
        worst_move = np.unique(worst_move)
        keep[worst_move] = keep[worst_move + 1] = False
        rounds += 1
    dropped = int((contact & ~keep).sum())
    if not rework and not dropped:
        return replace(motion, removal=removal)
    if not (keep & contact).any():
        if not rework:
            raise InputError(f"no move of the plan grinds the face without pushing a point past wanted + over-grind "
                             f"- refine_over_margin_um ({plain:g} um) even at the fastest feed (at most "
                             f"{p.v_max_mm_s:g} mm/s): lower [process] force_n ({p.force_n:g} N) or raise v_max_mm_s")
        why = ""
        if holds:
            peak = max(float(h.max()) for h in holds.values())
            why = (f"; each touch-down's hold alone grinds up to {peak:.0f} um at {p.force_n:.3g} N ([process] "
                   f"landing_rise_s = {p.landing_rise_s:g} s), more than the face has room for where it is short; "
                   f"touch-downs that meet the face moving grind no spot ([process] touch_down = \"moving\")")
        raise InputError("nothing to rework with this process: every move that grinds a short point would push a "
                         "point past wanted + over-grind - refine_over_margin_um even at the fastest feed" + why)
    traj, whole = leave_out(traj, keep, moves)
    clear = face.clearance(config.tool, p)
    safe_z = float(face.part_mesh.bounds[1, 2]) + moves.lift_mm
    traj, routing = safe_air_moves(traj, clear, p, moves, safe_z)
    raised = routing.rerouted
    if rework:
        log.info("rework: %d of %d contact waypoints left out (nothing short under them, or past the limit at %g "
                 "mm/s; %d rounds; %d runs whole), %d air stretches routed over the part", dropped,
                 int(contact.sum()), p.v_max_mm_s, rounds, whole, raised)
    else:
        log.warning("plan: %d of %d contact waypoints left out: there the pad grinds a point past %s even at "
                    "the fastest feed the tool can run there (at most %g mm/s; %d rounds; %d runs whole); that area "
                    "is not ground", dropped, int(contact.sum()),
                    "wanted + over-grind - refine_over_margin_um" if limit_um is None else
                    "the limit the verifier left there", p.v_max_mm_s, rounds, whole)
    counts = dict(motion.clearance)
    for k, v in [(f"{what}_waypoints_left_out", dropped), (f"{what}_runs_left_out", whole),
                 *_routing_counts(routing).items()]:
        counts[k] = counts.get(k, 0) + v
    return Motion(traj, time_parameterise(traj, p), clearance=counts)


def _routing_counts(routing) -> dict[str, int]:
    """The clearance counts of :func:`~hubopt.motion.trajectory.safe_air_moves`'s routing."""
    return {"air_stretches_raised": routing.rerouted, "air_stretches_crossed_high": routing.crossed_high,
            "no_clear_way_waypoints_left_out": routing.waypoints_left_out,
            "no_clear_way_runs_left_out": routing.runs_left_out}


def fastest_feed(traj: Trajectory, params: ProcessParams, moves: MoveParams) -> np.ndarray:
    """(n,) the fastest feed [mm/s] the tool can run at each waypoint: in contact V_max, less on a tight curve
    (``moves.max_turn_deg_s``) and, under the acceleration limit, before and after one (the largest profile
    under those caps, :func:`~hubopt.motion.trajectory.time_parameterise`); in the air the planned speed."""
    caps = turn_speed_caps(traj, params, moves.max_turn_deg_s)
    fast = replace(traj, speed_mm_s=np.where(traj.contact, caps, traj.speed_mm_s))
    return np.maximum(time_parameterise(fast, params).speed_mm_s, params.v_min_mm_s)


def face_removal(traj: Trajectory, layout: Layout, config: Config) -> FeedModel:
    """The feed refinement's removal model of ``traj`` (:func:`~hubopt.motion.refine.feed_model`): at the face
    points every ``refine_spacing_mm``, and held under the limit only, at points every half that along the
    face's edges and on the cloud every ``sim_spacing_mm``."""
    p, cfg = config.process, config.plan
    face, lifter = layout.face, layout.lifter
    cloud = face_cloud(face.region, lifter, cfg.refine_spacing_mm)
    edge = edge_cloud(face.region, lifter, cfg.refine_spacing_mm / 2)
    dense = face_cloud(face.region, lifter, cfg.sim_spacing_mm)
    return feed_model(traj, face.contact_surface(p.pad_thickness_mm), cloud.points_mm, p, cfg.refine_step_mm,
                      held_mm=np.vstack([edge.points_mm, dense.points_mm]))


def refinement_model(motion: Motion, layout: Layout, config: Config) -> tuple[FeedModel, np.ndarray | None]:
    """The feed refinement's removal model of ``motion`` (its ``removal``, else :func:`face_removal`) and its
    fixed depth (m,) [um] (None without one): with paper wear, each pose's footprint scaled by the K it has at
    the wear clock of the motion's timing; with a force rise at touch-down, the depth of the touch-downs' holds
    (:func:`hubopt.motion.refine.process_terms`)."""
    p = config.process
    removal = motion.removal if motion.removal is not None else face_removal(motion.trajectory, layout, config)
    if p.wear_per_s <= 0 and p.landing_rise_s <= 0:
        return removal, None
    pose_k, fixed = process_terms(motion.trajectory, motion.timing, removal,
                                  layout.face.contact_surface(p.pad_thickness_mm), p)
    return replace(removal, A=sp.csr_matrix(removal.A @ sp.diags(pose_k))), fixed


def refine_settings(config: Config) -> dict:
    """The keywords of :func:`~hubopt.motion.refine.refine_feed` that come from the config's ``[plan]`` table (the
    aim [um], the time and over-grind weights, the over-grind margin [um], the knots' spacing in path steps and
    Ipopt's iteration cap)."""
    cfg = config.plan
    return {"aim_um": cfg.aim_um, "time_weight": cfg.refine_time_weight, "over_weight": cfg.refine_over_weight,
            "over_margin_um": cfg.refine_over_margin_um,
            "knot_every": max(1, round(cfg.refine_knot_mm / config.process.ds_mm)), "max_iter": cfg.refine_max_iter}


def refine_motion(motion: Motion, layout: Layout, config: Config, prior: Prior | None = None,
                  on_iteration: Callable[[], None] | None = None) -> Motion:
    """The trajectory with its feed planned again for an even depth over the whole face
    (:func:`hubopt.motion.refine.refine_feed`), timed again.  With paper wear or a force rise at touch-down in the
    process, the refinement plans with the K that each pose has at the wear clock of the spacing stage's feed and
    with the depth of the touch-downs' holds (:func:`hubopt.motion.refine.process_terms`); with paper wear it is
    solved again ``[plan] wear_rounds`` times, each with the wear clock of the feed the previous solve refined.
    prior : the depth the face already has (a rework): the wanted depth and the limit at each point are what it
    leaves (:func:`prior_terms`); on_iteration: called after every Ipopt iteration (a progress bar's tick)."""
    p, cfg = config.process, config.plan
    if motion.removal is None:
        motion = replace(motion, removal=face_removal(motion.trajectory, layout, config))
    removal, fixed = refinement_model(motion, layout, config)
    target, limit = prior_terms(removal.points_mm, prior, config)
    caps = turn_speed_caps(motion.trajectory, p, config.moves.max_turn_deg_s)[removal.waypoints]

    def solve(model: FeedModel, fixed_um: np.ndarray | None) -> tuple[Trajectory, FeedRefinement]:
        return refine_feed(motion.trajectory, motion.timing, model, p, fixed_um=fixed_um, target_um=target,
                           limit_um=limit, v_max_mm_s=caps, on_iteration=on_iteration, **refine_settings(config))
    traj, refinement = solve(removal, fixed)
    for k in range(cfg.wear_rounds if p.wear_per_s > 0 else 0):
        # the wear clock of the feed just refined, not of the spacing stage's: each pose's K as it will be
        clocked = replace(motion, timing=time_parameterise(traj, p))
        traj, again = solve(*refinement_model(clocked, layout, config))
        log.info("feed refinement with the wear clock of the refined feed, round %d: model RMS %.2f um, %.1f %% "
                 "within tolerance", k + 1, again.after.rms_um, 100 * again.after.within_tol)
        # "before" stays the spacing stage's feed (under the first solve's clock)
        refinement = replace(again, depth_before_um=refinement.depth_before_um, before=refinement.before,
                             iterations=refinement.iterations + again.iterations,
                             wall_s=refinement.wall_s + again.wall_s)
    return Motion(traj, time_parameterise(traj, p), refinement, motion.clearance)


def prior_terms(points_mm: np.ndarray, prior: Prior | None, config: Config
                ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The feed refinement's wanted depth and over-grind limit (m,) [um] at its points (m, 3) [mm] on a face that
    already has the ``prior`` depth (None, None without one): wanted is what the prior leaves short of the
    process's wanted depth (less the aim where the prior is already there, so that no removal is aimed at), the
    limit what it leaves below wanted + over-grind - ``refine_over_margin_um``.  Points the prior already puts
    past that limit are held at the limit of a fresh face: no program can mend them, and the verifier counts
    them over."""
    if prior is None:
        return None, None
    p, cfg = config.process, config.plan
    pre = prior.at(points_mm)
    target = np.maximum(p.target_depth_um - pre, -cfg.aim_um)
    plain = p.target_depth_um + p.max_over_um - cfg.refine_over_margin_um
    room = plain - pre
    return target, np.where(room > 0, room, plain)


def verify_trajectory(traj: Trajectory, face: Face, config: Config, seed: int, progress: bool = False,
                      desc: str = "verification", reach=None, basis_bin_s: float | None = None,
                      prior: Prior | None = None, lines: VerifyPoints | None = None) -> Verification:
    """The verifier's replay of ``traj`` on the part of ``face`` (:func:`hubopt.verify.verifier.verify`), at its
    points drawn with ``seed`` and the resolution of the config's ``[verify]`` table, followed by ``lines`` when
    given (:func:`face_lines`; they stand for no area, so the figures over the face are the random points').
    reach : a
    :class:`~hubopt.pipeline.reach.Reach` map; with it the verifier also counts the poses where the tool strikes
    the part and gives the figures over the reachable face; basis_bin_s : the result also holds the depth split
    by the wear clock in bins this wide [s] (for calibration); prior : the depth the face had before (a
    rework), counted in the verified depth and figures."""
    res = config.verify
    points = verify_points(face.region, face.mesh, res, seed=seed)
    if lines is not None:
        points = points.plus(lines)
    bar = progress_bar(progress, 100, desc)

    def tick(fraction: float) -> None:
        bar.n = int(round(100 * fraction))
        bar.refresh()
    extra = {}
    if reach is not None:
        extra = {"clearance": face.clearance(config.tool, config.process), "reachable": reach.at(points.points_mm)}
    try:
        return verify(traj, config.process, part_mesh(face), points, res, progress=tick, basis_bin_s=basis_bin_s,
                      prior_um=None if prior is None else prior.at(points.points_mm), **extra)
    finally:
        bar.close()


def face_lines(face: Face, config: Config) -> VerifyPoints:
    """The verifier's points along ``face``'s edges and creases, every half the config's ``[verify]
    edge_spacing_mm`` (:func:`~hubopt.verify.verifier.line_points`)."""
    return line_points(face.region, face.mesh, config.verify.edge_spacing_mm / 2)


def tighten_motion(motion: Motion, layout: Layout, config: Config, progress: bool = False,
                   prior: Prior | None = None) -> tuple[Motion, tuple[dict, ...]]:
    """With ``[plan] tighten = "solve"``, verify and tighten, at most ``tighten_rounds`` times: the verifier
    replays the refined trajectory on its own points (seed ``seed + 1 + round``, never those of the final
    verification, and points along the face's edges and creases, where a pad resting on them grinds deepest in a
    band narrower than the random points' spacing: :func:`face_lines`, drawn once); where its depth
    exceeds wanted + over-grind - ``verify_guard_um`` by e, the refinement's limit at each of its own points
    within ``refine_spacing_mm`` of the spot is lowered to its model's depth there less e, and the feed is
    refined again from the last one; the current feed is also mended to those limits (see
    below), and of the two the one whose model puts more of the face within tolerance is kept.  Stops when no
    verified point exceeds.  When the last round solved again (with ``tighten = "mend"``: the refined feed; with
    no tighten round, nothing), its feed is verified and mended, at most ``mend_rounds`` times: the limit is
    lowered the same way and the feed only sped up where it grinds the model's points past it
    (:func:`~hubopt.motion.refine.mend_feed`), so that no other point is ground deeper.  Where a lowered limit is
    below what the fastest feed grinds there (no feed holds it), the moves that grind most there are left out
    first (:func:`trim_motion` with the lowered limits; the kept moves keep their feed, so without paper wear or
    a landing transient no point is ground deeper) before the round solves or mends.
    prior : the depth the face already has (a rework): counted in the verified depth; points that it alone puts
    past the guard are not tightened for (no feed mends them).  Returns the motion and one dict per round
    (verified within tolerance, points over and of them those on the lines, largest excess [um], model points
    tightened, contact waypoints left out; a tighten round the model's share within tolerance of the solve and
    of the mend (None when the mend cannot beat the solve, as it only lowers the depth, or no feed that only
    speeds up holds the limits), and which was kept; a mend round has ``"mend": True`` and whether a feed held
    the model's points)."""
    cfg, p = config.plan, config.process
    if cfg.tighten == "mend":                   # mend rounds on the refined feed
        solves, most = 0, cfg.mend_rounds
    else:                                       # tighten rounds, then mend rounds after the last solve
        solves = cfg.tighten_rounds
        most = solves + cfg.mend_rounds if solves else 0
    if motion.refinement is None or most == 0:
        return motion, ()
    from scipy.spatial import cKDTree
    tree = cKDTree(motion.refinement.model.points_mm)     # the model's points: the same for every trajectory
    _, limit = prior_terms(motion.refinement.model.points_mm, prior, config)
    if limit is None:
        limit = np.full(tree.n, p.target_depth_um + p.max_over_um - cfg.refine_over_margin_um)
    untightened = limit.copy()
    floor = np.full(tree.n, np.inf)               # lowered limits that no feed holds: the trim's
    bound = p.target_depth_um + p.max_over_um - cfg.verify_guard_um

    def bounds(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
        """The turn caps at the refinement model's waypoints and its least depth (the fastest feed's) [um]."""
        model, fixed = motion.refinement.model, motion.refinement.fixed_um
        caps = turn_speed_caps(motion.trajectory, p, config.moves.max_turn_deg_s)[model.waypoints]
        least = model.depth(1.0 / fastest_feed(motion.trajectory, p, config.moves)[model.waypoints])
        return caps, least + (0.0 if fixed is None else fixed)
    caps, least = bounds(motion)

    def mended_now() -> tuple[Trajectory, FeedRefinement] | None:
        """The current motion's feed mended to the tightened limits: only those are held, as the refinement holds
        them hard (the rest it holds by a penalty); None where no feed that only speeds up holds them."""
        return mend_feed(motion.trajectory, motion.refinement, p, np.where(limit < untightened, limit, np.inf), caps)
    rounds = []
    lines = face_lines(layout.face, config)     # the same every round: the face's edges and creases
    mend = cfg.tighten == "mend"                # the refined feed is verified and mended at once
    for r in range(most):
        if r >= solves and not mend:
            break
        v = verify_trajectory(motion.trajectory, layout.face, config, cfg.seed + 1 + r, progress,
                              f"verify and {'mend' if mend else 'tighten'} {r + 1}", prior=prior, lines=lines)
        excess = v.depth_um - bound
        mendable = excess > 0
        if prior is not None:
            mendable &= prior.at(v.points.points_mm) < bound
        bad = np.flatnonzero(mendable)
        row = {"round": r + 1, "within_tol": v.stats.within_tol, "points_over_guard": int(bad.size),
               "line_points_over_guard": int(mendable[len(mendable) - len(lines):].sum()),
               "largest_excess_um": float(max(excess[mendable].max(initial=0.0), 0.0)),
               "over_points": v.over_points}
        if mend:
            row["mend"] = True
        rounds.append(row)
        if not bad.size:
            break
        depth = motion.refinement.depth_after_um
        near = tree.query_ball_point(v.points.points_mm[bad], cfg.refine_spacing_mm)
        before, floor_before = limit.copy(), floor.copy()
        for i, js in zip(bad, near):
            js = np.asarray(js if js else [tree.query(v.points.points_mm[i])[1]], int)
            new = depth[js] - excess[i]
            ok = new >= least[js]                   # below what the fastest feed removes, no feed holds it
            limit[js[ok]] = np.minimum(limit[js[ok]], new[ok])
            floor[js[~ok]] = np.minimum(floor[js[~ok]], new[~ok])
        row["model_points_tightened"] = int(np.sum(limit < before))
        row["waypoints_left_out"] = 0
        if np.any(floor < floor_before):
            motion, row["waypoints_left_out"] = _trim_unheld(motion, layout, config, prior, np.minimum(limit, floor))
            caps, least = bounds(motion)
            held = floor >= least                   # held by a feed now that the moves past it are left out
            limit[held] = np.minimum(limit[held], floor[held])
        if mend:
            mended = mended_now()
            row["mended"] = mended is not None
            log.info("verify and mend, round %d: %d verified points over wanted + over-grind - %g um (largest excess "
                     "%.2f um); %d model points tightened, %d contact waypoints left out; %s", r + 1, bad.size,
                     cfg.verify_guard_um, row["largest_excess_um"], row["model_points_tightened"],
                     row["waypoints_left_out"],
                     "the feed sped up where it grinds them" if mended else "no feed that only speeds up holds them")
            if mended is None:
                break
            traj, refinement = mended
            motion = Motion(traj, time_parameterise(traj, p), refinement, motion.clearance)
            continue
        model = motion.refinement.model
        with iteration_bar(progress, f"tighten {r + 1}: feed refinement") as tick:
            traj, refinement = refine_feed(motion.trajectory, motion.timing, model, p, limit_um=limit,
                                           fixed_um=motion.refinement.fixed_um, target_um=motion.refinement.target_um,
                                           v_max_mm_s=caps, on_iteration=tick, **refine_settings(config))
        # "before" stays the spacing stage's feed: the refinement's figures compare the executed feed with it.
        first = motion.refinement
        row["retried_solves"], row["retried_solved"] = refinement.retried, refinement.retried_solved
        refinement = replace(refinement, depth_before_um=first.depth_before_um, before=first.before,
                             iterations=first.iterations + refinement.iterations,
                             wall_s=first.wall_s + refinement.wall_s, retried=first.retried + refinement.retried,
                             retried_solved=first.retried_solved + refinement.retried_solved)
        # The solve moves the feed everywhere, the mend only at the moves that grind the points past the lowered
        # limits; both hold those limits at the model's points.  The one whose model puts more of the face within
        # tolerance is kept: a solve that gives up much of the face to hold a few points is not.  A mend only
        # lowers the depth, so it brings into tolerance at most the points now above it: when the solve's share
        # is at least the current one plus theirs, the mend cannot win and is not built.
        mended = None
        if refinement.after.within_tol < motion.refinement.after.within_tol + _share_above(motion.refinement, p):
            mended = mended_now()
        row["solved_model_within_tol"] = refinement.after.within_tol
        row["mended_model_within_tol"] = None if mended is None else mended[1].after.within_tol
        row["kept"] = "solve"
        if mended is not None and mended[1].after.within_tol > refinement.after.within_tol:
            row["kept"] = "mend"
            traj, refinement = mended[0], replace(mended[1], retried=refinement.retried,
                                                  retried_solved=refinement.retried_solved)
        motion = Motion(traj, time_parameterise(traj, p), refinement, motion.clearance)
        mend = r + 1 >= solves                              # the last solve: no tighten round verifies it
        log.info("verify and tighten, round %d: %d verified points over wanted + over-grind - %g um (largest excess "
                 "%.2f um); %d model points tightened, %d contact waypoints left out; the %s kept (model within "
                 "tolerance: solved %.1f %%, mended %s)", r + 1, bad.size, cfg.verify_guard_um,
                 row["largest_excess_um"], row["model_points_tightened"], row["waypoints_left_out"],
                 row["kept"], 100 * row["solved_model_within_tol"],
                 "-" if mended is None else f"{100 * row['mended_model_within_tol']:.1f} %")
    return motion, tuple(rounds)


def _share_above(refinement: FeedRefinement, params: ProcessParams) -> float:
    """The share of the refinement model's area points whose depth after it is above wanted + over-grind."""
    area = np.asarray(refinement.model.in_area, bool)
    wanted = params.target_depth_um if refinement.target_um is None else np.asarray(refinement.target_um)[area]
    return float(np.mean(refinement.depth_after_um[area] - wanted > params.max_over_um + 1e-9))


def _trim_unheld(motion: Motion, layout: Layout, config: Config, prior: Prior | None, limit_um: np.ndarray
                 ) -> tuple[Motion, int]:
    """The refined ``motion`` trimmed to ``limit_um`` (m,) [um] at the refinement model's points (the program's
    depth, without the ``prior``'s; :func:`trim_motion`), its kept moves at the feed they had, and its
    refinement's figures for the trimmed trajectory (its model built again: with paper wear the K of the later
    poses, with a landing transient the new touch-downs' holds); with how many contact waypoints were left out."""
    if prior is not None:                       # the trim limits the depth with the prior's, the rounds without
        limit_um = limit_um + prior.at(motion.refinement.model.points_mm)
    trimmed = trim_motion(motion, layout, config, prior, limit_um=limit_um)
    dropped = int(np.sum(motion.trajectory.contact)) - int(np.sum(trimmed.trajectory.contact))
    if trimmed.trajectory is motion.trajectory:
        return motion, 0
    model, fixed = refinement_model(trimmed, layout, config)
    slowness = 1.0 / trimmed.timing.speed_mm_s[model.waypoints]
    refinement = replace(motion.refinement, model=model, fixed_um=fixed).with_feed(slowness, config.process)
    return replace(trimmed, refinement=refinement, removal=None), dropped


def assemble_plan(layout: Layout, config: Config, cells: CellPlans, sequenced: Sequenced, motion: Motion,
                  planning_s: float, prior: Prior | None = None) -> Plan:
    """The :class:`Plan` of the stages' results: the sub-regions' plans by cell index, the visiting order and
    the path types indexed like them."""
    planned_cells = sorted(cells.plans)
    pos = {c: k for k, c in enumerate(planned_cells)}          # cell index -> position in Plan.cells
    seq = sequenced.sequence
    order = np.array([pos[sequenced.cells[k]] for k in seq.order], int)
    types = np.zeros(len(planned_cells), int)
    types[[pos[i] for i in sequenced.cells]] = seq.types
    return Plan(layout.model, config, tuple(cells.plans[i] for i in planned_cells), order, types, motion.trajectory,
                planning_s, scale=layout.scale, axis=layout.axis,
                model_to_wheel=np.array(layout.surface.model_to_wheel, float), prior=prior)


def plan_hub(model: str | Path | None = None, config: Config = Config(), *, surface: Surface | None = None,
             scale: float = 1.0, axis="auto", progress: bool = False, model_to_wheel: np.ndarray | None = None,
             prior: Prior | None = None) -> Planned:
    """Plan a hub: the face and its sub-regions, every sub-region's spacing and dwell, their sequence, the
    trajectory and (``[plan] refine = "face"``) its feed refinement.  ``model`` None: the shipped default hub;
    scale, axis, model_to_wheel: see :func:`layout_face`; progress: tqdm bars; prior : the depth the face already
    has (a rework of a measured part): every stage tops it up, sub-regions with nothing short get no passes, and
    the verification counts it.  A force outside the window in which the process
    can grind the wanted depth (:func:`~hubopt.model.feasibility.check_force`) is refused before anything else."""
    t_all = time.perf_counter()
    stage: dict[str, float] = {}
    # A rework's force must grind the most that its prior leaves short, not the whole wanted depth.
    short_um = None if prior is None else config.process.target_depth_um - float(prior.depth_um.min())
    check_force(config.process if short_um is None or short_um <= 0 else
                replace(config.process, target_depth_um=short_um), config.plan.gap_min_mm, config.plan.gap_max_mm)

    def timed(key, fn, *args, **kwargs):
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        stage[key] = stage.get(key, 0.0) + time.perf_counter() - t0
        return out

    layout = timed("face_and_segmentation_s", layout_face, model, config, surface=surface, scale=scale, axis=axis,
                   model_to_wheel=model_to_wheel)
    reach = timed("reach_s", reach_map, layout.face, layout.lifter, config)
    layout = timed("face_and_segmentation_s", sweep_where_along, layout, config, reach)
    cells = timed("spacing_s", plan_cells, layout.segmentation, layout.face, layout.lifter, config, progress, prior)
    cross = timed("cross_s", cross_cells, layout, config, cells, reach, progress, prior)
    cells, reach = cross.cells, cross.reach
    sequenced = timed("sequencing_and_trajectory_s", sequence_cells, cells.passes, layout, config)
    motion = timed("sequencing_and_trajectory_s", trajectory_of, sequenced, layout, config)
    motion = timed("sequencing_and_trajectory_s", trim_motion, motion, layout, config, prior)
    rounds: tuple[dict, ...] = ()
    if config.plan.refine == "face":
        with iteration_bar(progress, "feed refinement") as tick:
            motion = timed("refine_s", refine_motion, motion, layout, config, prior, on_iteration=tick)
        motion, rounds = timed("tighten_s", tighten_motion, motion, layout, config, progress, prior)
    motion = timed("sequencing_and_trajectory_s", fly_landings, motion, layout, config)
    robot = timed("cell_s", cell_reach, motion.trajectory, motion.timing, config.process, config.tool, config.cell)
    traj, timing, robot, slowed = joint_limited_air(motion.trajectory, motion.timing, robot, config.process,
                                                    config.cell)
    if slowed:
        log.info("cell: %d moves in the air slowed so that no joint of the %s turns faster than its limit "
                 "(moves %.1f s -> %.1f s)", slowed, robot.title, motion.timing.air_s, timing.air_s)
        motion = replace(motion, trajectory=traj, timing=timing,
                         clearance={**motion.clearance, "air_moves_slowed_for_joints": slowed})
    plan = assemble_plan(layout, config, cells, sequenced, motion, time.perf_counter() - t_all, prior)
    log.info("plan: %d sub-regions, %d passes, %d lifts, %.0f s grinding + %.0f s moves", len(sequenced.cells),
             sum(len(c.levels_mm) for c in plan.cells), sequenced.sequence.lifts, motion.timing.contact_s,
             motion.timing.air_s)
    return Planned(plan, layout.surface, layout.face, layout.segmentation, sequenced.paths, sequenced.sequence,
                   motion.timing, cells.prediction, stage, motion.refinement, rounds, reach, motion.clearance, robot,
                   cross.patches)


def simulate_plan(planned: Planned, progress: bool = False, spacing_mm: float | None = None,
                  step_mm: float | None = None):
    """The simulated depth map of a plan over the whole face (:func:`hubopt.verify.simulate.simulate`)."""
    cfg = planned.plan.config.plan
    cloud = face_cloud(planned.face.region, SurfaceLifter(planned.face.mesh), spacing_mm or cfg.sim_spacing_mm)
    bar = progress_bar(progress, 1, "simulation")

    def tick(k, n):
        bar.total = n
        bar.n = k
        bar.refresh()
    dm = simulate(planned.plan.trajectory, planned.timing, cloud, planned.plan.config.process,
                  planned.face.contact_surface(planned.plan.config.process.pad_thickness_mm),
                  step_mm or cfg.sim_step_mm, progress=tick)
    bar.close()
    prior = planned.plan.prior
    if prior is not None:
        depth = dm.depth_um + prior.at(cloud.points_mm)
        p = planned.plan.config.process
        dm = replace(dm, depth_um=depth, stats=depth_stats(depth, p.target_depth_um, p.max_over_um, dm.stats.time_s))
        log.info("simulation with the measured depth before the rework: MR %.2f um, %.1f %% within tolerance, largest "
                 "over-grind %.2f um", dm.stats.mr_um, 100 * dm.stats.within_tol, dm.stats.max_over_um)
    return dm


