"""Feed refinement over the whole face: the dwell plan of the executed trajectory, as one Ipopt NLP.

The spacing stage plans each sub-region in its own strip coordinates, from cross profiles measured at a few
stations.  What the tool removes is the sum, over the whole trajectory, of the Preston rate at its true
poses: neighbouring sub-regions overlap, the patch changes shape where it hangs over a window's edge, and the
curved face moves it away from the path.  This stage takes the trajectory as built (passes, hops, landings
and lifts fixed) and plans again the feed at every contact waypoint, so that the depth over the whole face
comes close to the aimed depth.  It is the paper's dwell-time planning (Eq. 5-7) applied to the whole
trajectory at once, on the face itself.

The model is linear in the slowness sigma_k = 1 / v_k [s/mm] at the contact waypoints: a pose at fraction u
of the move k -> k + 1 stands for its share l of the move's length and dwells l ((1 - u) sigma_k +
u sigma_{k+1}) [s] (the executed speed has v^2 linear along a move; the two differ in the second order of the
speed change over one move, under 1 mm).  The Preston rate at the face points under each pose
(:func:`hubopt.removal.removal_matrix`, h solved on the face mesh) gives ``depth = A sigma`` [um] with a sparse A
(points x waypoints).  The NLP::

    min  mean_i (depth_i - aim)^2 + time_weight * T(sigma)
    s.t. depth = A sigma,  1 / V_max <= sigma_k <= 1 / (0.2 mm/s),
         |1 / sigma_{k+1}^2 - 1 / sigma_k^2| <= 2 A_max l_k   on every contact move (the limit of
         :func:`hubopt.trajectory.time_parameterise`)

where T is the grinding time plus that of the ramps flown at a run's first and last speed.  It is solved in
the squared speeds w = 1 / sigma^2, in which the acceleration rows are linear.
Penalties on the depth outside the tolerance band were tried on the default hub: with weight 10 on the squared
excess each side the share of the face within tolerance was 81.2 % against 86.0 % with the mean square alone
(it spends the feed on a few points that cannot be mended), so the objective is the mean square.

The mean square leaves the face's edges over-ground: where the pad hangs over a window's or the rim's edge its
pressure rises, and the depth is steepest right at the edge, between the grid's points (on the default hub,
at the mean square's optimum, 38 % of points 0.1 mm inside the edges lay above wanted + over-grind, up to 131
um).  So the model also holds points along the edges (``edge_mm``, counted by no mean square and no
statistic), and a second solve, from the first one's optimum, adds ``over_weight`` times the mean squared
excess over wanted + over-grind - ``over_margin_um`` at the points (grid and edge) that the first solve left
within OVER_BAND_UM of that limit or above it.  Measured on the default hub (greedy, simulated): weight 10,
margin 3 um gave 90.6 % within tolerance and a largest over-grind of 5.1 um over 0.11 % of the face, against
94.6 %, 19.2 um and 1.3 % with the mean square alone; weight 3: 91.7 %, 7.2 um, 0.23 %; weight 1: 92.8 %,
9.5 um, 0.37 %; weight 100 (three rounds of adding points): 88.9 %, 5.1 um and 0.06 %; the same
penalty on the under side too (weight 10, held above wanted - 8 um) made both worse, in the model 89.8 % and
18.9 um.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np
import scipy.sparse as sp

from .contact import DiscGrid, GapSurface, approach_along, tool_frames
from .errors import IPOPT_SOLVED, InputError
from .params import ProcessParams
from .removal import removal_matrix, to_casadi_sparse
from .spacing import SLOWEST_FEED_MM_S, DepthStats, depth_stats
from .trajectory import Timing, Trajectory, contact_poses, time_parameterise

log = logging.getLogger(__name__)

OVER_BAND_UM = 3.0
"""The over-grind stage penalises the points that the mean-square optimum leaves within this much of the
limit (less the margin) or above it, and those that each round brings there [um]."""


@dataclass(frozen=True)
class FeedModel:
    """The linear removal model of a trajectory's feed: ``depth = A @ sigma``.

    A (m, n) sparse [um mm/s]: depth at m face points per unit slowness at the n contact waypoints;
    waypoints (n,) int: their indices in the trajectory; half_mm (n,): half the length of the contact moves
    on either side of each (the grinding time is ``half_mm @ sigma`` [s]); ramp_mm (n,): the length of the
    landing or lift ramp at a contact run's first or last waypoint, flown at its speed (0 elsewhere);
    points_mm (m, 3): the face points; poses: how many poses the model sampled; in_area (m,) bool: the points
    of the area grid (the mean square and the statistics count these; the others, on the face's edges, are
    held under the over-grind limit only).
    """

    A: sp.csr_matrix = field(repr=False)
    waypoints: np.ndarray = field(repr=False)
    half_mm: np.ndarray = field(repr=False)
    ramp_mm: np.ndarray = field(repr=False)
    points_mm: np.ndarray = field(repr=False)
    poses: int
    in_area: np.ndarray = field(repr=False)

    def depth(self, sigma_s_mm: np.ndarray) -> np.ndarray:
        """Depth (m,) [um] at the face points for slowness (n,) [s/mm] at the contact waypoints."""
        return np.asarray(self.A @ np.asarray(sigma_s_mm, float)).ravel()


def feed_model(traj: Trajectory, surface: GapSurface, points_mm: np.ndarray, params: ProcessParams,
               step_mm: float = 1.0, grid: DiscGrid = DiscGrid(20, 90), h_every: int = 2,
               jump_mm: float = 0.05, edge_mm: np.ndarray | None = None) -> FeedModel:
    """The :class:`FeedModel` of ``traj`` at face points (m, 3) [mm] (and at ``edge_mm`` (e, 3), points on the
    face's edges, held under the over-grind limit only): poses every ``step_mm`` along the contact
    moves, h solved on ``surface`` at every ``h_every``-th pose and interpolated between where its solved
    neighbours differ by at most ``jump_mm`` (:func:`~hubopt.contact.approach_along`; the simulator holds h to
    0.01 mm, which at this model's 3 mm between solved poses doubled its build, 12 -> 25 s on the default
    hub)."""
    ps = contact_poses(traj, step_mm)
    frames = [tool_frames(p, n, d, params) for p, n, d in zip(ps.points_mm, ps.normals, ps.dirs)]
    h = approach_along(frames, surface, params, grid, h_every, what="feed model", jump_mm=jump_mm)
    ok = np.isfinite(h)
    area = np.asarray(points_mm, float).reshape(-1, 3)
    edge = np.zeros((0, 3)) if edge_mm is None else np.asarray(edge_mm, float).reshape(-1, 3)
    points_mm = np.vstack([area, edge])
    R = removal_matrix([f for f, k in zip(frames, ok) if k], h[ok], points_mm, params, substeps=1)
    waypoints = np.flatnonzero(traj.contact)
    col = np.full(len(traj), -1)
    col[waypoints] = np.arange(len(waypoints))
    move, u, share = ps.move[ok], ps.u[ok], ps.length_mm[ok]
    rows = np.tile(np.arange(len(move)), 2)
    B = sp.csr_matrix((np.concatenate([share * (1 - u), share * u]),
                       (rows, np.concatenate([col[move], col[move + 1]]))), shape=(len(move), len(waypoints)))
    A = sp.csr_matrix(R.T @ B)
    step = np.linalg.norm(np.diff(traj.points_mm, axis=0), axis=1)
    length = step * traj.contact_moves
    half = np.zeros(len(traj))
    half[:-1] += length / 2
    half[1:] += length / 2
    c = traj.contact
    ramp = np.zeros(len(traj))
    ramp[1:] += np.where(c[1:] & ~c[:-1], step, 0.0)          # the landing arrives at the run's first speed
    ramp[:-1] += np.where(c[:-1] & ~c[1:], step, 0.0)         # the lift leaves at its last
    in_area = np.concatenate([np.ones(len(area), bool), np.zeros(len(edge), bool)])
    return FeedModel(A, waypoints, half[waypoints], ramp[waypoints], points_mm, len(ps), in_area)


@dataclass(frozen=True)
class FeedRefinement:
    """What the refinement did: the refined speeds (n,) [mm/s] at the contact waypoints ``model.waypoints``,
    the model's depth (m,) [um] at its points before and after, their statistics over the area's points and
    (None without edge points) after over the edge points (the model's own figures, not the simulator's),
    and Ipopt's status, iterations and wall time [s]."""

    model: FeedModel = field(repr=False)
    speed_mm_s: np.ndarray = field(repr=False)
    depth_before_um: np.ndarray = field(repr=False)
    depth_after_um: np.ndarray = field(repr=False)
    before: DepthStats
    after: DepthStats
    status: str
    iterations: int
    wall_s: float
    edges_after: DepthStats | None = None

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


def refine_feed(traj: Trajectory, timing: Timing, model: FeedModel, params: ProcessParams, aim_um: float = 5.0,
                time_weight: float = 0.01, max_iter: int = 300, over_weight: float = 0.0,
                over_margin_um: float = 0.0, over_rounds: int = 1) -> tuple[Trajectory, FeedRefinement]:
    """Plan the feed of every contact waypoint of ``traj`` for an even depth ``target + aim_um`` [um] over
    the face points of ``model`` (see the module's NLP); ``timing`` gives the start.

    time_weight [um^2/s]: weight of the grinding time against the mean square depth error; max_iter: Ipopt's
    iteration limit (hub5 greedy: 50 iterations); over_weight, over_margin_um [um]: the over-grind stage
    (see the module; 0: none), over_rounds: how many times it adds the points that the last solve brought
    near the limit.  Returns the
    trajectory with the refined speeds (a lift or hop ramp leaving a contact run takes the run's last speed)
    and what was done; the figures are those of the executed speeds (the time parameterisation of the
    result).  Where Ipopt's result (or its last iterate) is no better than the start, the feed is left as it
    was.
    """
    if not (np.isfinite(time_weight) and time_weight >= 0):
        raise InputError(f"refine time_weight = {time_weight!r} um^2/s: expected a finite number >= 0")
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
    Ao = sp.csr_matrix(A[np.flatnonzero(hit)])          # all reached points: the over-grind limit's rows
    k = len(reached)
    if n == 0 or k == 0:
        raise InputError("feed refinement: the trajectory reaches no face point")
    sig0 = 1.0 / timing.speed_mm_s[model.waypoints]
    before = model.depth(sig0)
    col = np.full(len(traj), -1)
    col[model.waypoints] = np.arange(n)
    moves = np.flatnonzero(traj.contact_moves)
    length = np.linalg.norm(traj.points_mm[moves + 1] - traj.points_mm[moves], axis=1)
    moves, length = moves[length > 0], length[length > 0]
    i0, i1 = col[moves], col[moves + 1]

    aim = p.target_depth_um + aim_um
    # The mean square (A sigma - aim)^2 / k as a quadratic form in sigma, A^T A / k sparse over the waypoints
    # (measured on the default hub, in sigma: 5.7 s against 17.5 s with the depths as variables, same optimum).
    H = sp.csc_matrix(Ar.T @ Ar) / k
    b = np.asarray(Ar.T @ np.full(k, aim)).ravel() / k
    time_mm = model.half_mm + model.ramp_mm
    # The variables are the squared speeds w = v^2 = 1 / sigma^2: the acceleration limit |w1 - w0| <= 2 A_max l
    # is then linear, and the depth A w^(-1/2) convex in w.  (With sigma as the variables the limit is a
    # nonconvex row, in quotient or polynomial form, and Ipopt stalled at 200 iterations on some plans of the
    # default hub.)
    v0 = np.clip(1.0 / sig0, SLOWEST_FEED_MM_S, p.v_max_mm_s)
    w_ref = float(np.median(v0 ** 2))                           # variables w / w_ref, of order 1
    w = ca.MX.sym("w", n)
    sig = (w * w_ref) ** -0.5
    f = (ca.bilin(to_casadi_sparse(H), sig, sig) - 2 * ca.dot(ca.DM(b), sig) + aim ** 2
         + time_weight * ca.dot(ca.DM(time_mm), sig))
    g = (w[i1] - w[i0]) * w_ref / ca.DM(2 * p.a_max_mm_s2 * length)
    # The start (the spacing stage's feed) is close: a monotone barrier from mu = 1e-3.  (On the default hub's
    # greedy plan: 50 iterations, 17 s; the adaptive barrier wandered, the objective 636 -> 2369 -> 91, and
    # took 197, 87 s, to the same optimum.)
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.linear_solver": "mumps",
            "ipopt.mumps_pivot_order": 0, "ipopt.mu_strategy": "monotone", "ipopt.mu_init": 1e-3, "ipopt.tol": 1e-3,
            "ipopt.max_iter": int(max_iter), "ipopt.jac_c_constant": "yes", "ipopt.jac_d_constant": "yes"}
    solver = ca.nlpsol("refine", "ipopt", {"x": w, "f": f, "g": g}, opts)
    v_lo, v_hi = SLOWEST_FEED_MM_S, p.v_max_mm_s

    def objective(s):
        d = Ar @ s
        over = np.maximum(Ao[rows] @ s - lim, 0.0) if rows.size else np.zeros(0)
        return float(np.mean((d - aim) ** 2) + time_weight * time_mm @ s + over_weight * over @ over / k)

    def slowness(w_scaled):
        """sigma [s/mm] of the scaled squared speeds w / w_ref, held within the feed limits."""
        return 1.0 / np.sqrt(np.clip(w_scaled * w_ref, v_lo ** 2, v_hi ** 2))

    t0 = time.perf_counter()
    sol = solver(x0=v0 ** 2 / w_ref, lbx=v_lo ** 2 / w_ref, ubx=v_hi ** 2 / w_ref, lbg=-1.0, ubg=1.0)
    st = solver.stats()
    status, iters = st["return_status"], int(st["iter_count"])
    w1 = np.asarray(sol["x"]).ravel()
    lim = p.target_depth_um + p.max_over_um - over_margin_um
    rows = np.zeros(0, int)
    for _ in range(over_rounds if over_weight > 0 else 0):
        d1 = Ao @ slowness(w1)
        new = np.setdiff1d(np.flatnonzero(d1 > lim - OVER_BAND_UM), rows)
        if not new.size:
            break
        rows = np.union1d(rows, new).astype(int)
        # The squared excess, max(0, d - lim)^2: once differentiable, which Ipopt takes (its second derivative
        # jumps at the limit).
        excess = ca.fmax(ca.mtimes(to_casadi_sparse(Ao[rows]), sig) - lim, 0.0)
        f2 = f + over_weight * ca.sumsqr(excess) / k
        solver2 = ca.nlpsol("refine_over", "ipopt", {"x": w, "f": f2, "g": g}, opts)
        sol = solver2(x0=w1, lbx=v_lo ** 2 / w_ref, ubx=v_hi ** 2 / w_ref, lbg=-1.0, ubg=1.0)
        st = solver2.stats()
        iters += int(st["iter_count"])
        if st["return_status"] not in IPOPT_SOLVED:
            log.warning("feed refinement: the over-grind stage stopped (%s); the mean square's feed is kept",
                        st["return_status"])
            break
        status, w1 = st["return_status"], np.asarray(sol["x"]).ravel()
        log.info("feed refinement: over-grind rows %d, %s, %d iterations in all", len(rows), status, iters)
    sig1 = slowness(w1)
    wall = time.perf_counter() - t0
    if status not in IPOPT_SOLVED:
        log.warning("feed refinement: Ipopt stopped (%s) after %d iterations", status, iters)
    # The executed speeds (the time parameterisation of the result, which keeps the limit to Ipopt's tolerance).
    speed = np.array(traj.speed_mm_s, float, copy=True)
    speed[model.waypoints] = 1.0 / sig1
    ends = np.flatnonzero(traj.contact[:-1] & ~traj.contact[1:])
    speed[ends + 1] = speed[ends]             # a ramp leaving a contact run (a lift or a hop) starts at its speed
    refined = replace(traj, speed_mm_s=speed)
    sig1 = 1.0 / time_parameterise(refined, p).speed_mm_s[model.waypoints]
    if objective(sig1) >= objective(sig0):
        log.warning("feed refinement: no better feed found (%s); the feed is left as planned", status)
        sig1, refined = sig0, traj
    after = model.depth(sig1)
    stats = [depth_stats(d[area], p.target_depth_um, p.max_over_um, float(model.half_mm @ s))
             for d, s in ((before, sig0), (after, sig1))]
    log.info("feed refinement: %d waypoints, %d face points, %s in %d iterations, %.1f s; model within "
             "tolerance %.1f %% -> %.1f %%, grinding %.0f s -> %.0f s", n, k, status, iters, wall,
             100 * stats[0].within_tol, 100 * stats[1].within_tol, stats[0].time_s, stats[1].time_s)
    edges = (depth_stats(after[~area], p.target_depth_um, p.max_over_um) if (~area).any() else None)
    return refined, FeedRefinement(model, 1.0 / sig1, before, after, stats[0], stats[1], status, iters, wall,
                                   edges)
