"""Feed refinement over the whole face: the dwell plan of the executed trajectory, as one Ipopt NLP.

The spacing stage plans each sub-region in its own strip coordinates, from cross profiles measured at a few
stations.  What the tool removes is the sum, over the whole trajectory, of the Preston rate at its true
poses: neighbouring sub-regions overlap, the patch changes shape where it hangs over a window's edge, and the
curved face moves it away from the path.  This stage takes the trajectory as built (passes, hops, landings
and lifts fixed) and plans again the feed at every contact waypoint, so that the depth over the whole face
comes close to the aimed depth.  It is the paper's dwell-time planning (Eq. 5-7) applied to the whole
trajectory at once, on the face itself.

The model is linear in the slowness s_p [s/mm] of the poses sampled along the contact moves.  The executed
speed has v^2 linear along a move, so over a pose's share l of the move k -> k + 1, from fraction u_a to
u_b, the tool dwells l s_p [s] with s_p = 2 / (v(u_a) + v(u_b)) exactly, v(u)^2 = (1 - u) v_k^2 +
u v_{k+1}^2.  The Preston rate at the face points under each pose, averaged over its share of the move
(:func:`hubopt.model.removal.removal_matrix` with the exact sweep, h solved on the face mesh), gives
``depth = A s`` [um] with a sparse A (points x poses).  The feed is planned at knots, every 3rd contact
waypoint of a run and the run's ends, with v^2 linear in the arc length between (constant acceleration).
The NLP, in the squared speeds w at the knots::

    min  mean_i (depth_i - aim)^2 + time_weight * T
    s.t. depth = A s,  s_p = 2 / (sqrt(w(u_a)) + sqrt(w(u_b))),  w at the poses' shares' ends linear in w,
         V_min^2 <= w_j <= V_max^2,  |w_{j+1} - w_j| <= 2 A_max L_j  between neighbouring knots (the limit of
         :func:`hubopt.motion.trajectory.time_parameterise`)

where T is the grinding time ``sum_p l_p s_p`` plus that of the ramps flown at a run's first and last
speed.  The depth is convex in w.

The mean square leaves the face's edges over-ground: where the pad hangs over a window's or the rim's edge its
pressure rises, and the depth is steepest right at the edge, between the grid's points.  So the model also
holds points along the edges and on a 1 mm cloud, between the grid's points (``held_mm``, counted by no mean
square and no statistic), and a second solve, from the first one's optimum, adds ``over_weight`` times the
mean squared excess over wanted + over-grind - ``over_margin_um`` at the points (area and held) that the first
solve left within OVER_BAND_UM of that limit or above it.  One function builds the objective, of the NLP's
variables and of the squared speeds at the contact waypoints: the executed speeds (after the time
parameterisation) are compared with the start by the same objective.  Ipopt is given the exact Hessian of the
Lagrangian built from this structure (:func:`_hessian_of_lagrangian`: sparse products through ds/dw), which
automatic differentiation would get by sweeping the quadratic form once per colour of its pattern.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ..errors import IPOPT_SOLVED, InputError
from ..model import dynamics as dyn
from ..model.contact import DiscGrid, GapSurface, approach_along, approach_many, tool_frames
from ..model.figures import DepthStats, depth_stats
from ..model.removal import removal_matrix, to_casadi_sparse
from ..params import ProcessParams
from .trajectory import Timing, Trajectory, contact_poses, contact_runs, share_slowness, time_parameterise

log = logging.getLogger(__name__)

OVER_BAND_UM = 3.0
"""The over-grind stage penalises the points that the mean-square optimum leaves within this much of the
limit (less the margin) or above it, and those that each round brings there [um]."""


@dataclass(frozen=True)
class FeedModel:
    """The removal model of a trajectory's feed: ``depth = A @ s`` with s the slowness at the poses.

    A (m, q) sparse [um mm/s]: depth at m face points per unit slowness at q poses along the contact moves
    (the rate, averaged over each pose's share of its move, times that share); Wa, Wb (q, n) sparse: the
    squared speed at the start and end of each pose's share from that at the n contact waypoints,
    ``Wa @ v^2`` (v^2 linear along a move), so that the pose's mean slowness is exactly
    ``2 / (sqrt(Wa v^2) + sqrt(Wb v^2))``; pose_mm (q,): the poses' shares [mm] (the grinding time is
    ``pose_mm @ s`` [s]); waypoints (n,) int: the
    contact waypoints' indices in the trajectory; ramp_mm (n,): the length of the landing or lift ramp at a
    contact run's first or last waypoint, flown at its speed (0 elsewhere); points_mm (m, 3): the face
    points; in_area (m,) bool: the points of the area grid (the mean square and the statistics count these;
    the others, on the face's edges and between the grid's points, are held under the over-grind limit only);
    pose_move (q,) int: the move of each pose.
    """

    A: sp.csr_matrix = field(repr=False)
    Wa: sp.csr_matrix = field(repr=False)
    Wb: sp.csr_matrix = field(repr=False)
    pose_mm: np.ndarray = field(repr=False)
    waypoints: np.ndarray = field(repr=False)
    ramp_mm: np.ndarray = field(repr=False)
    points_mm: np.ndarray = field(repr=False)
    in_area: np.ndarray = field(repr=False)
    pose_move: np.ndarray = field(default=None, repr=False)

    @property
    def poses(self) -> int:
        """How many poses the model samples."""
        return len(self.pose_mm)

    def pose_slowness(self, sigma_s_mm: np.ndarray) -> np.ndarray:
        """Mean slowness (q,) [s/mm] over the poses' shares for slowness (n,) [s/mm] at the contact waypoints."""
        w = np.asarray(sigma_s_mm, float) ** -2.0
        return share_slowness(self.Wa @ w, self.Wb @ w)

    def depth(self, sigma_s_mm: np.ndarray) -> np.ndarray:
        """Depth (m,) [um] at the face points for slowness (n,) [s/mm] at the contact waypoints."""
        return np.asarray(self.A @ self.pose_slowness(sigma_s_mm)).ravel()

    def grinding_s(self, sigma_s_mm: np.ndarray) -> float:
        """Time [s] in contact for slowness (n,) [s/mm] at the contact waypoints (ramps not counted)."""
        return float(self.pose_mm @ self.pose_slowness(sigma_s_mm))

    def figures(self, sigma_s_mm: np.ndarray, params: ProcessParams, fixed_um: np.ndarray | None = None,
                target_um: np.ndarray | None = None) -> tuple[np.ndarray, DepthStats, DepthStats | None]:
        """For slowness (n,) [s/mm] at the contact waypoints: the depth (m,) [um] (with ``fixed_um`` (m,) [um]
        added), its figures over the area's points against ``target_um`` (m,) [um] (None: the process's
        wanted depth) with the grinding time, and its figures over the held points (None without any)."""
        area = np.asarray(self.in_area, bool)
        depth = self.depth(sigma_s_mm) + (0.0 if fixed_um is None else np.asarray(fixed_um, float))
        target = np.full(len(depth), params.target_depth_um) if target_um is None else np.asarray(target_um, float)
        stats = depth_stats(depth[area], target[area], params.max_over_um, self.grinding_s(sigma_s_mm))
        held = depth_stats(depth[~area], target[~area], params.max_over_um) if (~area).any() else None
        return depth, stats, held


def feed_model(traj: Trajectory, surface: GapSurface, points_mm: np.ndarray, params: ProcessParams,
               step_mm: float = 1.0, grid: DiscGrid = DiscGrid(20, 90), h_every: int = 2,
               jump_mm: float = 0.05, held_mm: np.ndarray | None = None) -> FeedModel:
    """The :class:`FeedModel` of ``traj`` at face points (m, 3) [mm] (and at ``held_mm`` (e, 3), points held
    under the over-grind limit only: on the face's edges, between the grid's points): poses every ``step_mm``
    along the contact moves, h solved on ``surface`` at every ``h_every``-th pose and interpolated between
    where its solved neighbours differ by at most ``jump_mm`` [mm]
    (:func:`~hubopt.model.contact.approach_along`)."""
    ps = contact_poses(traj, step_mm)
    frames = ps.frames(params)
    h = approach_along(frames, surface, params, grid, h_every, what="feed model", jump_mm=jump_mm)
    ok = np.isfinite(h)
    area = np.asarray(points_mm, float).reshape(-1, 3)
    held = np.zeros((0, 3)) if held_mm is None else np.asarray(held_mm, float).reshape(-1, 3)
    points_mm = np.vstack([area, held])
    R = removal_matrix([f for f, k in zip(frames, ok) if k], h[ok], points_mm, params, sweep_mm=ps.length_mm[ok])
    # The poses without contact (h not found) grind nothing: zero columns.
    keep = np.flatnonzero(ok)
    S = sp.csr_matrix((ps.length_mm[ok], (keep, np.arange(len(keep)))), shape=(len(ps), len(keep)))
    A = sp.csr_matrix((S @ R).T)
    waypoints = np.flatnonzero(traj.contact)
    col = np.full(len(traj), -1)
    col[waypoints] = np.arange(len(waypoints))
    rows = np.tile(np.arange(len(ps)), 2)
    cols = np.concatenate([col[ps.move], col[ps.move + 1]])
    Wa, Wb = (sp.csr_matrix((np.concatenate([1 - u, u]), (rows, cols)), shape=(len(ps), len(waypoints)))
              for u in ps.ends(traj))
    step = np.linalg.norm(np.diff(traj.points_mm, axis=0), axis=1)
    c = traj.contact
    ramp = np.zeros(len(traj))
    ramp[1:] += np.where(c[1:] & ~c[:-1], step, 0.0)          # the landing arrives at the run's first speed
    ramp[:-1] += np.where(c[:-1] & ~c[1:], step, 0.0)         # the lift leaves at its last
    in_area = np.concatenate([np.ones(len(area), bool), np.zeros(len(held), bool)])
    return FeedModel(A, Wa, Wb, np.asarray(ps.length_mm, float), waypoints, ramp[waypoints], points_mm, in_area,
                     np.asarray(ps.move, int))


def hold_matrix(traj: Trajectory, waypoints: np.ndarray, points_mm: np.ndarray, surface: GapSurface,
                params: ProcessParams, grid: DiscGrid = DiscGrid(20, 90)) -> sp.csc_matrix:
    """The depth [um] (m, k) that a touch-down's hold (:mod:`hubopt.model.dynamics`) at each of the k
    ``waypoints`` removes at the m ``points_mm`` with a fresh paper: the tool still at the waypoint, its force
    rising through the hold quadrature's shares of F, h solved on ``surface`` at each share.  Zero without a
    hold (:func:`hubopt.model.dynamics.holds`)."""
    p = params
    waypoints = np.asarray(waypoints, int)
    out = sp.csc_matrix((len(points_mm), len(waypoints)))
    if not dyn.holds(p) or not len(waypoints):
        return out
    frames = [tool_frames(traj.points_mm[k], traj.normals[k], traj.feed_dir[k], p) for k in waypoints]
    shares, weights = dyn.hold_quadrature()
    # The gaps do not depend on the force: each touch-down's are cast once, h solved at every share of F.
    h = approach_many(frames, surface, p, grid, force_n=np.asarray(shares, float) * p.force_n)     # (k, shares)
    miss = int(np.isnan(h[:, -1]).sum())
    if miss:
        log.warning("touch-downs: %d of %d touch nothing; they remove nothing", miss, len(frames))
    at, share = np.nonzero(np.isfinite(h))                        # (touch-down, share) pairs in contact
    if not at.size:
        return out
    rate = removal_matrix([frames[i] for i in at], h[at, share], points_mm, p, substeps=1)     # (pairs, m) [um/s]
    pick = sp.csr_matrix((p.landing_rise_s * np.asarray(weights, float)[share], (np.arange(at.size), at)),
                         shape=(at.size, len(waypoints)))
    return sp.csc_matrix(rate.T @ pick)


def process_terms(traj: Trajectory, timing: Timing, model: FeedModel, surface: GapSurface, params: ProcessParams,
                  grid: DiscGrid = DiscGrid(20, 90)) -> tuple[np.ndarray, np.ndarray]:
    """What the paper's wear and the force's rise at touch-down (:mod:`hubopt.model.dynamics`) do to the feed
    model of ``traj`` at the speeds of ``timing``: the factor K(t) / K (q,) of every pose at its wear clock, and the
    depth (m,) [um] that the touch-downs' holds remove at the model's points whatever the feed
    (:func:`hold_matrix` at each contact run's first waypoint, at the wear of its hold).  A touch-down that meets
    the face moving is taken at the set force at once: its rise only grinds less, over a stretch whose length
    the refined feed itself sets (a factor of the rise at the spacing stage's feed over-corrects where the
    refinement slows down); the verifier replays it."""
    p = params
    runs = contact_runs(traj.contact)
    first = np.array([a for a, _ in runs], int)
    hold = np.full(len(first), dyn.hold_s(p))
    pose_s = model.pose_mm * model.pose_slowness(1.0 / timing.speed_mm_s[model.waypoints])
    pose_run = np.searchsorted(first, model.pose_move, side="right") - 1
    order = np.argsort(model.pose_move, kind="stable")
    clock = np.empty(len(pose_s))
    clock[order], hold_clock = dyn.wear_clock(pose_s[order], pose_run[order], traj.cell[first], p, hold)
    hold_clock = hold_clock + 0.5 * hold
    fixed = np.zeros(len(model.points_mm))
    if dyn.holds(p) and len(first):
        H = hold_matrix(traj, first, model.points_mm, surface, p, grid)
        fixed = np.asarray(H @ dyn.wear_factor(hold_clock, p)).ravel()
    return dyn.wear_factor(clock, p), fixed


@dataclass(frozen=True)
class FeedRefinement:
    """What the refinement did: the refined speeds (n,) [mm/s] at the contact waypoints ``model.waypoints``,
    the model's depth (m,) [um] at its points before and after, their statistics over the area's points and
    (None without held points) after over the held points (the model's own figures, not the simulator's),
    and Ipopt's status, iterations and wall time [s]; fixed_um, target_um (m,) [um]: the fixed depth and the
    wanted depth it planned with (None: none, the process's); retried: the solves that the monotone barrier
    stopped unsolved and that ran again with the adaptive one, retried_solved: how many of those it solved."""

    model: FeedModel = field(repr=False)
    speed_mm_s: np.ndarray = field(repr=False)
    depth_before_um: np.ndarray = field(repr=False)
    depth_after_um: np.ndarray = field(repr=False)
    before: DepthStats
    after: DepthStats
    status: str
    iterations: int
    wall_s: float
    held_after: DepthStats | None = None
    fixed_um: np.ndarray | None = field(default=None, repr=False)
    target_um: np.ndarray | None = field(default=None, repr=False)
    retried: int = 0
    retried_solved: int = 0

    def with_feed(self, slowness: np.ndarray, params: ProcessParams) -> FeedRefinement:
        """The refinement with the executed slowness (n,) [s/mm] at the model's waypoints as its feed: the
        depth after and its figures for that feed (the start's, the status and the iterations as they were)."""
        after, stats, held = self.model.figures(slowness, params, self.fixed_um, self.target_um)
        return replace(self, speed_mm_s=1.0 / slowness, depth_after_um=after, after=stats, held_after=held)

    def depth_at(self, xy_mm: np.ndarray) -> np.ndarray:
        """The refined model's depth [um] at points (k, 2) of the wheel plane: linear between its points,
        nearest beyond them."""
        from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator
        pts = self.model.points_mm[:, :2]
        xy = np.asarray(xy_mm, float)
        d = LinearNDInterpolator(pts, self.depth_after_um)(xy)
        bad = ~np.isfinite(d)
        if bad.any():
            d[bad] = NearestNDInterpolator(pts, self.depth_after_um)(xy[bad])
        return d


def _knots(traj: Trajectory, model: "FeedModel", every: int):
    """Knots of the feed: every ``every``-th contact waypoint of each contact run and the runs' ends.

    Returns the knots (k,) as indices into ``model.waypoints``, K (n, k) sparse: the squared speed at the
    waypoints from that at the knots (linear in the arc length between two knots, so the acceleration is
    constant there), and L (k - 1,): the arc length [mm] from each knot to the next (0 across two runs)."""
    wp = model.waypoints
    n = len(wp)
    linked = traj.contact_moves[wp[:-1]] & (np.diff(wp) == 1)          # waypoint j -> j + 1 is a contact move
    step = np.where(linked, np.linalg.norm(traj.points_mm[wp[1:]] - traj.points_mm[wp[:-1]], axis=1), 0.0)
    s = np.concatenate([[0.0], np.cumsum(step)])                        # arc position [mm]
    first = np.concatenate([[True], ~linked])
    last = np.concatenate([~linked, [True]])
    run = np.cumsum(first) - 1
    place = np.arange(n) - np.flatnonzero(first)[run]
    knots = np.flatnonzero(first | last | (place % every == 0))
    a = knots[np.searchsorted(knots, np.arange(n), side="right") - 1]
    b = knots[np.minimum(np.searchsorted(knots, np.arange(n), side="left"), len(knots) - 1)]
    span = s[b] - s[a]
    t = np.where(span > 0, (s - s[a]) / np.where(span > 0, span, 1.0), 0.0)
    ka, kb = np.searchsorted(knots, a), np.searchsorted(knots, b)
    K = sp.csr_matrix((np.concatenate([1 - t, t]), (np.tile(np.arange(n), 2), np.concatenate([ka, kb]))),
                      shape=(n, len(knots)))
    L = np.where(run[knots[1:]] == run[knots[:-1]], s[knots[1:]] - s[knots[:-1]], 0.0)
    return knots, K, L


def _times(stats: dict) -> str:
    """Ipopt's iterations and wall times [s] by part, from a casadi solver's stats."""
    parts = {k[7:]: round(v, 1) for k, v in stats.items() if k.startswith("t_wall_") and v >= 0.05}
    return f"{stats['return_status']}, {stats['iter_count']} iterations, wall {parts}"


def _hessian_of_lagrangian(Ma: ca.DM, Mb: ca.DM, scale: float, H2: ca.DM, grad_s,
                           over: tuple[ca.DM, np.ndarray, float] | None, ramp: tuple[np.ndarray, np.ndarray],
                           linear_rows: int, hard: ca.DM | None) -> ca.Function:
    """The exact Hessian of the refinement NLP's Lagrangian, built from its structure: Ipopt's ``hess_lag``.

    The objective is a function of the poses' mean slowness s (q,) = 2 / sqrt(scale) / (sqrt(Ma w) +
    sqrt(Mb w)) (Ma, Mb (q, k) sparse, w (k,) the scaled squared speeds at the knots), quadratic in s
    (its Hessian in s ``H2`` (q, q), its gradient ``grad_s(s)``) but for the over-grind term, ``over`` =
    (rows (r, q), limits (r,) [um], weight): weight * sum max(0, rows s - limits)^2, plus the ramps' time
    ``ramp`` = (knot indices, weights): sum weight * (scale w)^-1/2.  The constraints are ``linear_rows`` rows
    linear in w, then (``hard``, (h, q)) hard s - limits.  So the Hessian is J' (H2 + the over-grind term's
    2 rows' D rows) J + the curvature of s weighted by c = lam_f grad_s + hard' lam_g (banded over the knots)
    + the ramps' diagonal, with J = ds/dw: sparse products, where automatic differentiation would sweep the
    dense H2 once per colour of the Hessian's pattern (a few hundred times).  The matrices are structurally
    sparse casadi.DM (:func:`~hubopt.model.removal.to_casadi_sparse`), as the NLP itself holds them.  Returns a
    Function (w, p, lam_f, lam_g) -> upper triangle of the Hessian."""
    k = Ma.shape[1]
    nh = 0 if hard is None else hard.shape[0]
    w, p = ca.MX.sym("w", k), ca.MX.sym("p", 0)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", linear_rows + nh)
    a, b = ca.mtimes(Ma, w), ca.mtimes(Mb, w)
    ua, ub = ca.sqrt(a), ca.sqrt(b)
    C = 2.0 / np.sqrt(scale)
    q = ua + ub
    s = C / q
    sa, sb = -C / (2 * q ** 2 * ua), -C / (2 * q ** 2 * ub)
    saa = C / (2 * q ** 3 * a) + C / (4 * q ** 2 * a * ua)
    sbb = C / (2 * q ** 3 * b) + C / (4 * q ** 2 * b * ub)
    sab = C / (2 * q ** 3 * ua * ub)
    J = ca.mtimes(ca.diag(sa), Ma) + ca.mtimes(ca.diag(sb), Mb)
    gs = grad_s(s)
    curv = ca.mtimes(H2, J)
    out = ca.mtimes(J.T, curv)
    if over is not None:
        rows, lim, weight = over
        e = ca.mtimes(rows, s) - ca.DM(lim)
        gs = gs + 2 * weight * ca.mtimes(rows.T, ca.fmax(e, 0.0))
        B = ca.mtimes(rows, J)
        out = out + 2 * weight * ca.mtimes(B.T, ca.mtimes(ca.diag(e > 0), B))
    c = lam_f * gs
    if nh:
        c = c + ca.mtimes(hard.T, lam_g[linear_rows:])
    out = lam_f * out + ca.mtimes(Ma.T, ca.mtimes(ca.diag(c * saa), Ma)) \
        + ca.mtimes(Mb.T, ca.mtimes(ca.diag(c * sbb), Mb)) \
        + ca.mtimes(Ma.T, ca.mtimes(ca.diag(c * sab), Mb)) + ca.mtimes(Mb.T, ca.mtimes(ca.diag(c * sab), Ma))
    at, weight = ramp
    if len(at):
        S = to_casadi_sparse(sp.csr_matrix((np.ones(len(at)), (np.arange(len(at)), at)), shape=(len(at), k)))
        curve = 0.75 * lam_f * ca.DM(weight) * scale ** -0.5 * ca.mtimes(S, w) ** -2.5
        out = out + ca.mtimes(S.T, ca.mtimes(ca.diag(curve), S))
    return ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [ca.triu(out)],
                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])


HELD_UM = 1e-3
"""An excess over a hard limit up to this [um] counts as held: Ipopt's constraint tolerance leaves some 1e-5 um
(a candidate that breaks the limits by less is not better for it)."""


_MEND_REACH_MM = (0.0, 10.0, 25.0, 50.0, 100.0, 200.0)
"""How far along its contact run, beyond the moves that grind a spot past its limit, a local speed-up may reach
(the acceleration limit lets a short stretch gain little speed); after these, the whole runs."""


def _local_speedup(sig0: np.ndarray, v_top: np.ndarray, A_hard: sp.csr_matrix, lim: np.ndarray, model: FeedModel,
                   executed_at, tries: int = 3) -> tuple[Trajectory, np.ndarray] | None:
    """The feed of slowness ``sig0`` (n,) [s/mm] at the model's waypoints sped up towards the fastest ``v_top``
    (n,) [mm/s] only around the spots it grinds past their hard limits (rows of ``A_hard``, limits ``lim``
    [um]), spot by spot (the points over that share a pose, worst first).  Each spot's speed-up covers the
    waypoints of the moves that grind it and those within a reach of them along their runs (``_MEND_REACH_MM``,
    then the whole runs), v^2 moved the least share lambda of the way for which the executed feed holds the
    spot's limits (to ``HELD_UM``; bisection: the depth is convex in v^2 along that segment); of the first
    ``tries`` reaches that hold it, the one that removes the least depth over all the model's points is taken.
    A speed-up only lowers the depth, so a spot held stays held.  ``executed_at(v) -> (trajectory, executed
    slowness)``.  None when no point is over; a spot that even its whole runs at the fastest feed do not hold is
    left as it is."""
    from scipy.sparse.csgraph import connected_components

    def excess(sig, rows=slice(None)):
        return A_hard[rows] @ model.pose_slowness(sig) - lim[rows]
    over = np.flatnonzero(excess(sig0) > HELD_UM)
    if not over.size:
        return None
    wp = np.asarray(model.waypoints)
    run = np.cumsum(np.concatenate([[True], np.diff(wp) > 1]))        # contact runs of the model's waypoints
    traj0, sig = executed_at(1.0 / sig0)
    P = traj0.points_mm[wp]
    step = np.concatenate([[0.0], np.linalg.norm(np.diff(P, axis=0), axis=1)])
    arc = np.cumsum(np.where(np.diff(run, prepend=run[0]) > 0, 1e9, step))   # runs 1e9 mm apart
    total = np.asarray(model.A.sum(axis=0)).ravel()                  # depth over all points per unit slowness
    touches = (sp.csr_matrix(A_hard[over]) != 0).astype(float)
    n_spots, spot = connected_components(touches @ touches.T, directed=False)
    worst = np.argsort([-excess(sig0, over[spot == c]).max() for c in range(n_spots)], kind="stable")
    out, changed = traj0, False
    for c in worst:
        rows = over[spot == c]
        if excess(sig, rows).max() <= HELD_UM:
            continue
        poses = np.unique(sp.csr_matrix(A_hard[rows]).indices)
        moves = np.unique(np.asarray(model.pose_move)[poses])
        near = np.zeros(len(wp), bool)
        near[np.searchsorted(wp, moves)] = True
        near[np.minimum(np.searchsorted(wp, moves + 1), len(wp) - 1)] = True
        a_near = arc[near]
        i = np.clip(np.searchsorted(a_near, arc), 1, len(a_near) - 1) if len(a_near) > 1 else np.zeros(len(arc), int)
        gap = np.minimum(np.abs(arc - a_near[i]), np.abs(arc - a_near[i - 1]))
        masks = [gap <= d for d in _MEND_REACH_MM] + [np.isin(run, np.unique(run[near]))]
        w0, w1 = sig ** -2.0, v_top ** 2
        best, held = None, 0
        for mask in masks:
            def at(lam):
                return executed_at(np.sqrt(w0 + lam * mask * (w1 - w0)))
            trial = at(1.0)
            if excess(trial[1], rows).max() > HELD_UM:
                continue
            lo, hi = 0.0, 1.0
            for _ in range(20):
                mid = 0.5 * (lo + hi)
                t_mid = at(mid)
                if excess(t_mid[1], rows).max() > HELD_UM:
                    lo = mid
                else:
                    hi, trial = mid, t_mid
            loss = float(total @ (model.pose_slowness(sig) - model.pose_slowness(trial[1])))
            if best is None or loss < best[0]:
                best = (loss, trial)
            held += 1
            if held == tries:
                break
        if best is not None:
            out, sig = best[1]
            changed = True
    return (out, sig) if changed else None


def _executed_at(traj: Trajectory, model: FeedModel, p: ProcessParams, v_top: np.ndarray, v_wp: np.ndarray
                 ) -> tuple[Trajectory, np.ndarray]:
    """The trajectory with the speeds ``v_wp`` (n,) [mm/s] at the model's waypoints (held under ``v_top``; a ramp
    leaving a contact run, a lift or a hop, starts at its speed) and the executed slowness there [s/mm] (the
    time parameterisation, which keeps the acceleration limit)."""
    ends = np.flatnonzero(traj.contact[:-1] & ~traj.contact[1:])
    speed = np.array(traj.speed_mm_s, float, copy=True)
    speed[model.waypoints] = np.minimum(v_wp, v_top)
    speed[ends + 1] = speed[ends]
    out = replace(traj, speed_mm_s=speed)
    return out, 1.0 / time_parameterise(out, p).speed_mm_s[model.waypoints]


def mend_feed(traj: Trajectory, refinement: FeedRefinement, params: ProcessParams, limit_um: np.ndarray,
              v_max_mm_s: np.ndarray | None = None) -> tuple[Trajectory, FeedRefinement] | None:
    """The refined trajectory ``traj`` with its feed sped up only at the moves that grind the refinement model's
    points past ``limit_um`` (m,) [um] (the depth counting the refinement's fixed depth), the least that holds
    them (:func:`_local_speedup`), and the refinement's figures for that feed.  The feed elsewhere stays as it
    is, so no point's depth grows.  Points that even the fastest feed (``v_max_mm_s`` (n,) [mm/s] at the model's
    waypoints; None: the process's) grinds past their limit are given up, and so is a spot that even the whole
    runs that grind it at the fastest feed do not hold.  None when no point is over or no spot could be held."""
    p, model = params, refinement.model
    n = len(model.waypoints)
    v_top = np.full(n, p.v_max_mm_s) if v_max_mm_s is None else np.minimum(np.asarray(v_max_mm_s, float),
                                                                             p.v_max_mm_s)
    fixed = np.zeros(model.A.shape[0]) if refinement.fixed_um is None else refinement.fixed_um
    hit = np.asarray(model.A.getnnz(axis=1)) > 0
    A_hit = sp.csr_matrix(model.A[hit])
    lim = (np.asarray(limit_um, float) - fixed)[hit]
    least = A_hit @ model.pose_slowness(1.0 / v_top)
    lim = np.where(least > lim, np.inf, lim)
    sig0 = 1.0 / time_parameterise(traj, p).speed_mm_s[model.waypoints]
    got = _local_speedup(sig0, v_top, A_hit, lim, model, lambda v: _executed_at(traj, model, p, v_top, v))
    if got is None:
        return None
    out, sig = got
    return out, refinement.with_feed(sig, p)


class IterationTick(ca.Callback):
    """An Ipopt iteration callback (CasADi's ``iteration_callback``) that calls ``tick()`` after every iteration,
    iteration 0 (the start) included, and lets Ipopt go on: it only observes.  nx, ng: the NLP's variables and
    constraints."""

    def __init__(self, name: str, nx: int, ng: int, tick: Callable[[], None]):
        ca.Callback.__init__(self)
        self.nx, self.ng, self.tick = int(nx), int(ng), tick
        self.construct(name, {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        self.tick()
        return [0]


def refine_feed(traj: Trajectory, timing: Timing, model: FeedModel, params: ProcessParams, aim_um: float = 5.0,
                time_weight: float = 0.01, max_iter: int = 300, over_weight: float = 0.0,
                over_margin_um: float = 0.0, over_rounds: int = 1, knot_every: int = 3,
                limit_um: np.ndarray | None = None, target_um: np.ndarray | None = None,
                fixed_um: np.ndarray | None = None, v_max_mm_s: np.ndarray | None = None,
                hessian: str = "structured", on_iteration: Callable[[], None] | None = None
                ) -> tuple[Trajectory, FeedRefinement]:
    """Plan the feed of every contact waypoint of ``traj`` for an even depth ``target + aim_um`` [um] over
    the face points of ``model`` (see the module's NLP); ``timing`` gives the start.

    time_weight [um^2/s]: weight of the grinding time against the mean square depth error; max_iter: Ipopt's
    iteration limit (hub5 greedy: 50 iterations); over_weight, over_margin_um [um]: the over-grind stage
    (see the module; 0: none), over_rounds: how many times it adds the points that the last solve brought
    near the limit; knot_every: the feed is planned at every knot_every-th contact waypoint of each run (and
    its ends), v^2 linear in the arc length between (see the module); limit_um (m,) [um]: a limit of the
    over-grind stage at each of the model's points below wanted + over-grind - over_margin_um (the
    verify-and-tighten rounds of :func:`hubopt.pipeline.plan.tighten_motion`; held as hard constraints); target_um
    (m,) [um]: the wanted depth at each of the model's points (None: the process's everywhere); fixed_um (m,) [um]:
    depth removed at the points whatever the feed (the touch-downs' holds, :func:`process_terms`), counted in the
    depth, the mean square and the limits; v_max_mm_s (n,) [mm/s]: the fastest feed at each of the model's
    waypoints (a tight curve's turn limit, :func:`~hubopt.motion.trajectory.turn_speed_caps`; None: the
    process's ``v_max_mm_s`` everywhere), held at the knots; hessian: "structured" (Ipopt gets
    :func:`_hessian_of_lagrangian`) or "automatic" (CasADi's own, the same matrix; ``benchmarks/refine.py``
    compares their times); on_iteration: called after every Ipopt iteration of every solve (a progress bar's
    tick; :class:`IterationTick`).  Returns the
    trajectory with the refined speeds (a lift or hop ramp leaving a contact run takes the run's last speed)
    and what was done; the figures are those of the executed speeds (the time parameterisation of the
    result).  A solve that stops unsolved short of ``max_iter`` is run again from its start with Ipopt's
    adaptive barrier (the monotone one can declare a feasible problem locally infeasible).  Where Ipopt stops
    early or with hard limits still broken, Ipopt's feed and the start's, each sped
    up only where it grinds the points over them, the least that holds them (:func:`_local_speedup`), are
    candidates, taken when they break them less (or as little, at a lower objective); when the over-grind stage
    stops unsolved, its points are held so too (the mean square's feed alone ignores them), and its last iterate,
    so sped up, is another candidate.  Where the result is no
    better than the start, the feed is left as it was.
    """
    if not (np.isfinite(time_weight) and time_weight >= 0):
        raise InputError(f"refine time_weight = {time_weight!r} um^2/s: expected a finite number >= 0")
    if hessian not in ("structured", "automatic"):
        raise InputError(f"refine hessian = {hessian!r}: expected 'structured' or 'automatic'")
    if not (np.isfinite(over_weight) and over_weight >= 0):
        raise InputError(f"refine over_weight = {over_weight!r}: expected a finite number >= 0")
    if not (np.isfinite(over_margin_um) and 0 <= over_margin_um <= params.max_over_um):
        raise InputError(f"refine over_margin_um = {over_margin_um!r} um: expected 0 .. the over-grind limit "
                         f"{params.max_over_um:g} um")
    p = params
    A, n = model.A, len(model.waypoints)
    hit = np.asarray(A.getnnz(axis=1)) > 0
    area = np.asarray(model.in_area, bool)
    reached = np.flatnonzero(hit & area)
    Ar = sp.csr_matrix(A[reached])
    hit_rows = np.flatnonzero(hit)
    Ao = sp.csr_matrix(A[hit_rows])                     # all reached points: the over-grind limit's rows
    k = len(reached)
    if n == 0 or k == 0:
        raise InputError("feed refinement: the trajectory reaches no face point")
    sig0 = 1.0 / timing.speed_mm_s[model.waypoints]
    m_pts = A.shape[0]
    for name, arr in (("target_um", target_um), ("fixed_um", fixed_um)):
        if arr is not None and (np.shape(arr) != (m_pts,) or not np.all(np.isfinite(arr))):
            raise InputError(f"refine {name}: expected {m_pts} finite depths [um], got shape {np.shape(arr)}")
    target = np.full(m_pts, p.target_depth_um) if target_um is None else np.asarray(target_um, float)
    fixed = np.zeros(m_pts) if fixed_um is None else np.asarray(fixed_um, float)
    before = model.depth(sig0) + fixed
    aim_v = target + aim_um - fixed                     # what the feed must remove, on top of the fixed depth
    v_lo = p.v_min_mm_s
    if v_max_mm_s is None:
        v_top = np.full(n, p.v_max_mm_s)
    else:
        v_top = np.asarray(v_max_mm_s, float)
        if v_top.shape != (n,) or not np.all(np.isfinite(v_top) & (v_top >= v_lo)):
            raise InputError(f"refine v_max_mm_s: expected {n} feeds >= v_min_mm_s [mm/s], got shape {v_top.shape}")
        v_top = np.minimum(v_top, p.v_max_mm_s)
    lim_v = target + p.max_over_um - over_margin_um - fixed
    lim_base = lim_v[hit_rows]
    if limit_um is None:
        lim_o = lim_base.copy()
    else:
        limit_um = np.asarray(limit_um, float)
        if limit_um.shape != (A.shape[0],) or not np.all(np.isfinite(limit_um)):
            raise InputError(f"refine limit_um: expected {A.shape[0]} finite limits [um], got shape {limit_um.shape}")
        lim_o = np.minimum(limit_um[hit_rows] - fixed[hit_rows], lim_base)
    # No feed removes less than the fastest: where even that exceeds a limit (a touch-down's hold beside a spot
    # that is already at the limit), no feed holds it; such points are given up (no limit: pulling the feed
    # towards the fastest around them would not save them and would cost the rest), and the verifier counts them.
    least = np.asarray(Ao @ model.pose_slowness(1.0 / v_top)).ravel()
    floor = least > lim_o
    if floor.any():
        log.info("feed refinement: at %d points even the fastest feed (%g mm/s, less on tight curves) removes more "
                 "than the limit (by up to %.2f um): no feed holds them", int(floor.sum()), p.v_max_mm_s,
                 float((least - lim_o)[floor].max()))
        lim_o = np.where(floor, np.inf, lim_o)
    rows = np.flatnonzero(lim_o < lim_base)             # tightened points: held from the first solve
    if int(knot_every) != knot_every or knot_every < 1:
        raise InputError(f"refine knot_every = {knot_every!r}: expected a whole number >= 1")
    knots, K, L = _knots(traj, model, int(knot_every))
    nk = len(knots)
    v_hi = v_top[knots]                                         # (nk,) the fastest feed at each knot
    v0 = np.clip(1.0 / sig0[knots], v_lo, v_hi)
    # The variables are the squared speeds w = v^2 = 1 / sigma^2 at the knots: the acceleration limit
    # |w1 - w0| <= 2 A_max L is then linear, the squared speeds at the poses' shares' ends too, and the depth
    # convex in w (with sigma as the variables the limit is a nonconvex row).
    w_ref = float(np.median(v0 ** 2))                           # variables w / w_ref, of order 1
    # The objective is built by one function for two variables: the scaled squared speeds w at the knots (the
    # NLP: v^2 = w_ref K w) and the squared speeds u at the contact waypoints (to compare the executed speeds).
    # The mean square (A s - aim)^2 / k is a quadratic form in the poses' slowness s, A^T A / k sparse over the
    # poses (cheaper than the depths as variables, same optimum).
    H = to_casadi_sparse(sp.csc_matrix(Ar.T @ Ar) / k)
    b = ca.DM(np.asarray(Ar.T @ aim_v[reached]).ravel() / k)
    aim2 = float(np.sum(aim_v[reached] ** 2) / k)
    ramp = np.asarray(model.ramp_mm, float)
    ramped = np.flatnonzero(ramp > 0)           # the ramps are at the runs' ends, which are knots
    knot_of = np.full(n, -1)
    knot_of[knots] = np.arange(nk)
    if np.any(knot_of[ramped] < 0):
        raise ValueError("feed refinement: a landing or lift ramp at a waypoint that is no knot")

    def pose_slowness(x, Ma, Mb, scale: float):
        """The poses' mean slowness [s/mm] for squared speeds scale Ma x and scale Mb x at their shares' ends."""
        return 2.0 / np.sqrt(scale) / (ca.sqrt(ca.mtimes(Ma, x)) + ca.sqrt(ca.mtimes(Mb, x)))

    def objective(x, Ma, Mb, scale: float, ramp_at: np.ndarray, rows: np.ndarray):
        """The objective [um^2] of x, whose squared speeds [mm^2/s^2] at the poses' shares' ends are
        scale Ma x and scale Mb x and at the ramps' ends scale x[ramp_at], with the over-grind term at
        ``rows`` of Ao."""
        sig_p = pose_slowness(x, Ma, Mb, scale)
        f = (ca.bilin(H, sig_p, sig_p) - 2 * ca.dot(b, sig_p) + aim2
             + time_weight * (ca.dot(ca.DM(model.pose_mm), sig_p)
                              + ca.dot(ca.DM(ramp[ramped]), (x[ramp_at.tolist()] * scale) ** -0.5)))
        if rows.size:
            # The squared excess, max(0, d - lim)^2: once differentiable, which Ipopt takes (its second
            # derivative jumps at the limit).
            excess = ca.fmax(ca.mtimes(to_casadi_sparse(sp.csr_matrix(Ao[rows])), sig_p) - ca.DM(lim_o[rows]), 0.0)
            f = f + over_weight * ca.sumsqr(excess) / k
        return f

    w = ca.MX.sym("w", nk)
    WaK, WbK = (to_casadi_sparse(sp.csr_matrix(W @ K)) for W in (model.Wa, model.Wb))
    u = ca.MX.sym("u", n)
    Wa, Wb = to_casadi_sparse(model.Wa), to_casadi_sparse(model.Wb)
    seg = np.flatnonzero(L > 0)
    g = (w[seg + 1] - w[seg]) * w_ref / ca.DM(2 * p.a_max_mm_s2 * L[seg])
    # The start (the spacing stage's feed) is close: a monotone barrier from mu = 1e-3 (the adaptive barrier
    # wanders far from it first).  Where the monotone barrier stops unsolved short of the iteration cap (it can
    # declare the problem locally infeasible from a feasible start, when hard limits are held), the solve runs
    # again from the same start with the adaptive barrier, and its result is taken when it solves.
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.linear_solver": "mumps",
            "ipopt.mumps_pivot_order": 0, "ipopt.mu_strategy": "monotone", "ipopt.mu_init": 1e-3, "ipopt.tol": 1e-3,
            "ipopt.max_iter": int(max_iter), "ipopt.jac_c_constant": "yes", "ipopt.jac_d_constant": "yes"}

    def at_waypoints(sig_k):
        """sigma [s/mm] at the waypoints from sigma at the knots (v^2 linear between)."""
        return 1.0 / np.sqrt(K @ np.asarray(sig_k, float) ** -2.0)

    # The tightened points' limits are hard constraints (convex: the depth is convex in w): the penalty alone
    # trades them against the mean square.
    hard = np.flatnonzero(lim_o < lim_base)
    A_hard = to_casadi_sparse(sp.csr_matrix(Ao[hard])) if hard.size else None
    retried = {"runs": 0, "solved": 0}          # the solves run again with the adaptive barrier

    def solve(name, rows_, x0):
        f = objective(w, WaK, WbK, w_ref, knot_of[ramped], rows_)
        gg, lbg, ubg, o = g, -1.0, 1.0, opts
        if hard.size:
            cut = ca.mtimes(A_hard, pose_slowness(w, WaK, WbK, w_ref)) - \
                ca.DM(lim_o[hard])
            gg = ca.vertcat(g, cut)
            lbg = np.concatenate([np.full(g.shape[0], -1.0), np.full(hard.size, -np.inf)])
            ubg = np.concatenate([np.full(g.shape[0], 1.0), np.zeros(hard.size)])
            o = {**opts, "ipopt.jac_d_constant": "no"}
        if hessian == "structured":
            over = ((to_casadi_sparse(sp.csr_matrix(Ao[rows_])), lim_o[rows_], over_weight / k)
                    if rows_.size and over_weight else None)
            o = {**o, "hess_lag": _hessian_of_lagrangian(
                WaK, WbK, w_ref, 2 * H, lambda s: 2 * ca.mtimes(H, s) - 2 * b + time_weight * ca.DM(model.pose_mm),
                over, (knot_of[ramped], time_weight * ramp[ramped]), g.shape[0], A_hard)}
        if on_iteration is not None:            # the options hold the callback for as long as the solver lives
            o = {**o, "iteration_callback": IterationTick(f"{name}_tick", w.shape[0], gg.shape[0], on_iteration)}

        def run(barrier: str):
            """Ipopt's status, iterations and last iterate with the barrier ``barrier`` from x0."""
            solver = ca.nlpsol(name, "ipopt", {"x": w, "f": f, "g": gg}, {**o, "ipopt.mu_strategy": barrier})
            sol = solver(x0=x0, lbx=v_lo ** 2 / w_ref, ubx=v_hi ** 2 / w_ref, lbg=lbg, ubg=ubg)
            st = solver.stats()
            log.debug("feed refinement: %s (%s barrier) %s", name, barrier, _times(st))
            return st["return_status"], int(st["iter_count"]), np.asarray(sol["x"]).ravel()
        status, iters, x = run("monotone")
        if status in IPOPT_SOLVED or status == "Maximum_Iterations_Exceeded":
            return status, iters, x
        log.info("feed refinement: %s stopped (%s) with the monotone barrier after %d iterations; solved again "
                 "from the same start with the adaptive one", name, status, iters)
        again, more, y = run("adaptive")
        retried["runs"] += 1
        retried["solved"] += again in IPOPT_SOLVED
        return (again, iters + more, y) if again in IPOPT_SOLVED else (status, iters + more, x)


    def slowness(w_scaled):
        """sigma [s/mm] at the knots of the scaled squared speeds w / w_ref, held within the feed limits."""
        return 1.0 / np.sqrt(np.clip(w_scaled * w_ref, v_lo ** 2, v_hi ** 2))

    t0 = time.perf_counter()
    status, iters, w1 = solve("refine", rows, v0 ** 2 / w_ref)
    held_rows = hard                            # the points the result must hold (beyond HELD_UM)
    w_over = None                               # the over-grind stage's last iterate, when it stopped unsolved
    for _ in range(over_rounds if over_weight > 0 else 0):
        d1 = Ao @ model.pose_slowness(at_waypoints(slowness(w1)))
        new = np.setdiff1d(np.flatnonzero(d1 > lim_o - OVER_BAND_UM), rows)
        if not new.size:
            break
        rows = np.union1d(rows, new).astype(int)
        st_, it_, w2 = solve("refine_over", rows, w1)
        iters += it_
        if st_ not in IPOPT_SOLVED:
            # its points are then held as the hard ones are: by the least speed-up of the feed that holds them
            held_rows, w_over = np.union1d(hard, rows).astype(int), w2
            log.warning("feed refinement: the over-grind stage stopped (%s); its %d points are held under their "
                        "limits by speeding up, where it grinds them, the mean square's feed or the stage's last "
                        "iterate", st_, len(rows))
            break
        status, w1 = st_, w2
        log.info("feed refinement: over-grind rows %d, %s, %d iterations in all", len(rows), status, iters)
    sig1 = at_waypoints(slowness(w1))
    wall = time.perf_counter() - t0
    if status not in IPOPT_SOLVED:
        log.warning("feed refinement: Ipopt stopped (%s) after %d iterations", status, iters)

    def executed_at(v_wp):
        return _executed_at(traj, model, p, v_top, v_wp)

    refined, sig1 = executed_at(1.0 / sig1)
    executed = ca.Function("refine_objective", [u], [objective(u, Wa, Wb, 1.0, ramped, rows)])

    def violation(sig):
        """Total excess [um] of the held limits (the hard ones; the over-grind stage's too when it stopped
        unsolved), beyond ``HELD_UM`` a point, for slowness (n,) [s/mm] at the contact waypoints."""
        if not held_rows.size:
            return 0.0
        return float(np.sum(np.maximum(Ao[held_rows] @ model.pose_slowness(sig) - lim_o[held_rows] - HELD_UM,
                                       0.0)))
    # Better: less excess over the hard limits, or as little and a lower objective.
    v0_, v1_ = violation(sig0), violation(sig1)
    # Where Ipopt left hard limits broken (or stopped early), a feed sped up only where it grinds the points over
    # their limits, the least that holds them, is a candidate: Ipopt's own feed so mended, and the start's.
    # An over-grind stage stopped unsolved leaves its last iterate, often nearer the held limits, as another.
    starts = [("Ipopt's feed", (refined, sig1))] if v1_ > 1e-6 else []
    if w_over is not None:
        starts.append(("the over-grind stage's last iterate", executed_at(1.0 / at_waypoints(slowness(w_over)))))
    if v0_ > 1e-6 and (v1_ > 1e-6 or status not in IPOPT_SOLVED):
        starts.append(("the start's feed", (traj, sig0)))
    left = v1_
    for name, (path, origin) in starts:
        local = _local_speedup(origin, v_top, Ao[held_rows], lim_o[held_rows], model, executed_at)
        if local is None:
            if violation(origin) > 1e-6:
                continue
            local = (path, origin)
        v_l = violation(local[1])
        if v_l < v1_ - 1e-6 or (v_l <= v1_ + 1e-6 and float(executed(local[1] ** -2.0))
                                < float(executed(sig1 ** -2.0))):
            log.info("feed refinement: Ipopt left %.2f um over the held limits (%s); %s sped up where it grinds "
                     "them leaves %.2f um", left, status, name, v_l)
            refined, sig1, v1_ = local[0], local[1], v_l
    if v1_ > v0_ + 1e-6 or (v1_ >= v0_ - 1e-6 and float(executed(sig1 ** -2.0)) >= float(executed(sig0 ** -2.0))):
        log.warning("feed refinement: no better feed found (%s); the feed is left as planned", status)
        sig1, refined = sig0, traj
    _, stats_before, _ = model.figures(sig0, p, fixed_um, target_um)
    after, stats_after, held = model.figures(sig1, p, fixed_um, target_um)
    stats = [stats_before, stats_after]
    log.info("feed refinement: %d waypoints, %d face points, %s in %d iterations, %.1f s; model within "
             "tolerance %.1f %% -> %.1f %%, grinding %.0f s -> %.0f s", n, k, status, iters, wall,
             100 * stats[0].within_tol, 100 * stats[1].within_tol, stats[0].time_s, stats[1].time_s)
    return refined, FeedRefinement(model, 1.0 / sig1, before, after, stats[0], stats[1], status, iters, wall,
                                   held, fixed_um, target_um, retried["runs"], retried["solved"])
