"""Path-spacing planning (paper section 2.3, Eq. 8): the gaps between parallel paths and the dwell along
each, greedy (path by path, the paper's way or with exact gradients) or global (all gaps and all dwells of a
run of paths as ONE CasADi NLP with exact first and second derivatives, solved by Ipopt).

Model.  A run of m + 1 parallel paths of one sweep family is described in strip coordinates: ``t`` along
the paths (lines: mm; arcs: the angle, rad) and ``phi`` across them (mm: the line offset or the arc's
radius).  Path i lies at ``L_i = L_0 + x_1 + ... + x_i`` (x the gaps [mm]) and has a dwell per unit length
``q_i(t)`` [s/mm] (the inverse feed) at stations ``t_a``.  A workpiece point (t_a, phi_b) gets the depth

    depth_ab = base_ab + sum_i q_ia P(phi_b - L_i) J_i(b)            [um]

with ``P(v) = integral of the footprint along the feed`` [um mm/s] (the cross-feed depth profile per unit
dwell, a cubic B-spline of the offset, so depth is differentiable in the gaps) and ``J_i(b) = L_i / phi_b``
for arcs (a point off the tool's radius sees the footprint pass at phi_b / L_i times the tool's speed), 1
for lines.  This profile form assumes the dwell varies little over the footprint's length along the feed
(~7 mm at 12 N); ``base`` carries depth already removed (earlier paths, a neighbouring sub-region).

Mean residual.  MR = mean over the area of max(Re - depth, 0): the shortfall below the wanted depth; depth
between Re and Re + over-grind is within tolerance, depth above Re + over-grind is forbidden (a hard
constraint of every planner).  In the NLPs MR is exact, through slacks s_ab >= Re_ab - depth_ab, s >= 0.
Feed ``q >= 1 / V_max`` and the paper's acceleration limit (polynomial form, on dt = q ds) hold on every
path.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Literal

import casadi as ca
import numpy as np
from scipy.optimize import minimize_scalar

from .dwell import accel_limit_parts
from .errors import InputError, SolveError
from .params import ProcessParams
from .removal import Footprint

log = logging.getLogger(__name__)

Family = Literal["lines", "arcs"]

TIME_WEIGHT = 1e-4
"""Weight of the grinding time in the spacing objective [um of MR per s]: a tie-breaker once MR is 0."""

SLOWEST_FEED_MM_S = 0.2
"""The slowest feed a plan may use [mm/s]: bounds the dwell, so that a path over no material cannot drift."""


@dataclass(frozen=True)
class DepthStats:
    """What a process engineer reads off a depth map (all over the area's points).

    mr_um : mean residual (shortfall below wanted) [um]; rms_um : RMS of depth - wanted [um];
    within_tol : share of points within [wanted - 10 um, wanted + over-grind]; max_over_um : largest depth
    above wanted + over-grind (0 when none) [um]; time_s : grinding time [s].
    """

    mr_um: float
    rms_um: float
    within_tol: float
    max_over_um: float
    time_s: float


def depth_stats(depth_um: np.ndarray, target_um: np.ndarray, over_um: float, time_s: float = 0.0,
                below_um: float = 10.0) -> DepthStats:
    """The figures of :class:`DepthStats` for depth and wanted depth arrays of the same shape [um]."""
    d = np.asarray(depth_um, float).ravel()
    t = np.broadcast_to(np.asarray(target_um, float), np.shape(depth_um)).ravel()
    if d.size == 0:
        raise InputError("depth_stats needs at least one point")
    err = d - t
    return DepthStats(float(np.mean(np.maximum(-err, 0.0))), float(np.sqrt(np.mean(err ** 2))),
                      float(np.mean((err >= -below_um) & (err <= over_um + 1e-9))),
                      float(max(np.max(err - over_um), 0.0)), float(time_s))


def cross_profile(fp: Footprint) -> tuple[np.ndarray, np.ndarray]:
    """(v [mm], P(v) [um mm/s]): the footprint integrated along the feed, with zero tails to +-400 mm."""
    P = fp.pass_profile(1.0)
    v = fp.v_mm
    tail = np.array([v[-1] + 2.0, v[-1] + 10.0, 100.0, 400.0])
    return np.concatenate([-tail[::-1], v, tail]), np.concatenate([np.zeros(4), P, np.zeros(4)])


@dataclass(frozen=True)
class Run:
    """A run of parallel paths to plan, in strip coordinates.

    family : "lines" (t in mm) or "arcs" (t in rad, phi the radius in mm)
    t : (na,) stations along the paths (path points and workpiece columns)
    phi : (nb,) [mm] workpiece rows across the paths
    target_um : (na, nb) wanted depth; base_um : (na, nb) depth already there
    phi0_mm : level of the first path; paths : number of paths m + 1
    gap_bounds_mm : (lowest, highest) gap
    area : (na, nb) bool or None, the points that are material (MR, statistics and the over-grind limit
        count there only; e.g. a window between two spokes is not); None: all
    """

    family: Family
    t: np.ndarray
    phi: np.ndarray
    target_um: np.ndarray
    base_um: np.ndarray
    phi0_mm: float
    paths: int
    gap_bounds_mm: tuple[float, float] = (2.0, 40.0)
    area: np.ndarray | None = None

    @property
    def material(self) -> np.ndarray:
        """(na, nb) bool: the run's material points."""
        return np.ones((len(self.t), len(self.phi)), bool) if self.area is None else np.asarray(self.area, bool)

    def __post_init__(self) -> None:
        if self.family not in ("lines", "arcs"):
            raise InputError(f"run family = {self.family!r}: expected 'lines' or 'arcs'")
        shape = (len(self.t), len(self.phi))
        if self.area is not None and np.shape(self.area) != shape:
            raise InputError(f"Run.area has shape {np.shape(self.area)}, expected {shape}")
        for name in ("target_um", "base_um"):
            if np.shape(getattr(self, name)) != shape:
                raise InputError(f"Run.{name} has shape {np.shape(getattr(self, name))}, expected {shape}")
        if self.paths < 1:
            raise InputError(f"Run.paths = {self.paths}: expected at least 1")
        lo, hi = self.gap_bounds_mm
        if not 0 < lo <= hi:
            raise InputError(f"Run.gap_bounds_mm = {self.gap_bounds_mm}: expected 0 < lowest <= highest")
        if self.family == "arcs" and (np.asarray(self.phi) <= 0).any():
            raise InputError("an arc run needs radii phi > 0")

    @property
    def dt_station(self) -> float:
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else 1.0

    def path_step_mm(self, level_mm):
        """Spacing of the stations along a path at ``level_mm`` [mm] (numpy or CasADi)."""
        return self.dt_station * (level_mm if self.family == "arcs" else 1.0)


@dataclass(frozen=True)
class SpacingPlan:
    """A spacing plan for a run.

    gaps_mm : (m,) ; levels_mm : (m + 1,) path levels; dwell_per_mm : (m + 1, na) [s/mm] = 1 / feed;
    depth_um : (na, nb) the model's depth; stats : DepthStats over the run's points; method; wall_s; status.
    """

    gaps_mm: np.ndarray
    levels_mm: np.ndarray
    dwell_per_mm: np.ndarray
    depth_um: np.ndarray = field(repr=False)
    stats: DepthStats
    method: str
    wall_s: float
    status: str

    @property
    def feed_mm_s(self) -> np.ndarray:
        return 1.0 / self.dwell_per_mm


class SpacingModel:
    """The depth model of a run, numeric and symbolic (CasADi), and the NLP builders around it."""

    def __init__(self, run: Run, profile: tuple[np.ndarray, np.ndarray], params: ProcessParams):
        self.run, self.params = run, params
        v, P = profile
        self._v, self._P = np.asarray(v, float), np.asarray(P, float)
        self.P = ca.interpolant("P", "bspline", [self._v.tolist()], self._P.tolist())
        self._Pmap = self.P.map(len(run.phi))
        self.na, self.nb = len(run.t), len(run.phi)

    # -------------------------------------------------------------------- numeric
    def P_num(self, v: np.ndarray) -> np.ndarray:
        return np.asarray(self.P.map(np.size(v))(np.ravel(v))).reshape(np.shape(v))

    def path_depth(self, level: float, q: np.ndarray) -> np.ndarray:
        """Depth (na, nb) [um] of one path at ``level`` with dwell per mm q (na,)."""
        phi = np.asarray(self.run.phi, float)
        J = level / phi if self.run.family == "arcs" else np.ones_like(phi)
        return np.outer(q, self.P_num(phi - level) * J)

    def depth(self, levels: np.ndarray, Q: np.ndarray) -> np.ndarray:
        out = np.array(self.run.base_um, float, copy=True)
        for L, q in zip(levels, Q):
            out += self.path_depth(float(L), q)
        return out

    def grinding_time(self, levels: np.ndarray, Q: np.ndarray) -> float:
        return float(sum(np.sum(q) * self.run.path_step_mm(float(L)) for L, q in zip(levels, Q)))

    # -------------------------------------------------------------------- symbolic pieces
    def sym_path_depth(self, level, q):
        """CasADi (na, nb) depth of one path: outer(q, P(phi - L) J)."""
        phi = ca.DM(np.asarray(self.run.phi, float))
        row = self._Pmap(ca.transpose(phi - level))
        if self.run.family == "arcs":
            row = row * ca.transpose(level / phi)
        return ca.mtimes(q, row)

    def accel_constraints(self, q, level):
        """(g, lbg, ubg) of the feed-acceleration limit on one path, polynomial form on dt = q ds."""
        na = self.na
        if na < 2:
            return [], [], []
        p = self.params
        ds = self.run.path_step_mm(level)
        diff, allow = accel_limit_parts(q * ds, ds, p.a_max_mm_s2)
        scale = 1.0 / (2 * p.a_max_mm_s2 * (p.ds_mm / p.v_max_mm_s) ** 3)
        return [(diff - allow) * scale, (diff + allow) * scale], [-np.inf] * na + [0.0] * na, [0.0] * na + [np.inf] * na

    # -------------------------------------------------------------------- the NLP
    def build(self, free_paths: list[int], free_gaps: list[int], time_weight: float | None = None,
              name: str = "spacing", ipopt_options: dict | None = None) -> "SpacingNLP":
        """An NLP over the dwell of ``free_paths`` and the gaps ``free_gaps`` (indices into x); the other
        gaps and dwells, and the area over which MR counts, are parameters of each solve."""
        return SpacingNLP(self, free_paths, free_gaps, TIME_WEIGHT if time_weight is None else time_weight, name,
                          ipopt_options)


class SpacingNLP:
    """One Ipopt NLP of the spacing problem (see :meth:`SpacingModel.build`); built once, solved many times."""

    def __init__(self, model: SpacingModel, free_paths, free_gaps, time_weight, name, ipopt_options=None):
        run, p = model.run, model.params
        self.model = model
        self.free_paths, self.free_gaps = list(free_paths), list(free_gaps)
        m = run.paths - 1
        na, nb = model.na, model.nb
        Q = ca.MX.sym("Q", na, len(self.free_paths))
        xg = ca.MX.sym("x", len(self.free_gaps))
        x_par = ca.MX.sym("x_par", m)                  # all gaps (free ones overwritten)
        Q_par = ca.MX.sym("Q_par", na, run.paths)       # all dwells (free ones overwritten)
        x_all = [x_par[k] for k in range(m)]
        for j, k in enumerate(self.free_gaps):
            x_all[k] = xg[j]
        levels = [run.phi0_mm]
        for k in range(m):
            levels.append(levels[-1] + x_all[k])
        w = ca.MX.sym("w", na * nb)                      # 1 where MR counts (column-major), else 0
        active = sorted(set(self.free_paths))
        depth = ca.DM(np.asarray(run.base_um, float))
        for i in range(run.paths):
            qi = Q[:, self.free_paths.index(i)] if i in active else Q_par[:, i]
            depth = depth + model.sym_path_depth(levels[i], qi)
        dvec = ca.vec(depth)                             # column-major (na * nb)
        target = np.asarray(run.target_um, float).ravel(order="F")
        mat = np.flatnonzero(run.material.ravel(order="F"))
        s = ca.MX.sym("s", na * nb)
        g = [dvec[mat.tolist()], s + dvec]
        lbg = [-np.inf * np.ones(len(mat)), target]
        ubg = [target[mat] + p.max_over_um, np.inf * np.ones(na * nb)]
        for j, i in enumerate(self.free_paths):
            ga, la, ua = model.accel_constraints(Q[:, j], levels[i])
            g += ga
            lbg += [np.array(la)]
            ubg += [np.array(ua)]
        time_term = sum(ca.sum1(Q[:, j]) * run.path_step_mm(levels[i]) for j, i in enumerate(self.free_paths))
        f = ca.dot(w, s) / ca.fmax(ca.sum1(w), 1.0) + time_weight * time_term
        z = ca.vertcat(ca.vec(Q), xg, s)
        self.nQ, self.nx, self.ns = na * len(self.free_paths), len(self.free_gaps), na * nb
        self._f = ca.Function(f"{name}_f", [z, x_par, Q_par, w], [f])
        self._g = ca.Function(f"{name}_g", [z, x_par, Q_par, w], [ca.vertcat(*g)])
        nlp = {"x": z, "p": ca.vertcat(x_par, ca.vec(Q_par), w), "f": f, "g": ca.vertcat(*g)}
        opts = {"expand": True, "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-6,
                "ipopt.acceptable_tol": 1e-5, "ipopt.acceptable_iter": 5, "ipopt.constr_viol_tol": 1e-9,
                "ipopt.bound_relax_factor": 1e-12,
                "ipopt.max_iter": 500, "ipopt.linear_solver": "mumps", "ipopt.mu_strategy": "adaptive",
                **(ipopt_options or {})}
        self.solver = ca.nlpsol(name, "ipopt", nlp, opts)
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        lo, hi = run.gap_bounds_mm
        self.lbz = np.concatenate([np.full(self.nQ, 1.0 / p.v_max_mm_s), np.full(self.nx, lo), np.zeros(self.ns)])
        self.ubz = np.concatenate([np.full(self.nQ, 1.0 / SLOWEST_FEED_MM_S), np.full(self.nx, hi),
                                   np.full(self.ns, np.inf)])

    def functions(self) -> tuple[ca.Function, ca.Function]:
        """(f(z, x, Q, w), g(z, x, Q, w)) CasADi Functions of the NLP, for derivative checks."""
        return self._f, self._g

    def start(self, x_all: np.ndarray, Q_all: np.ndarray) -> np.ndarray:
        """The variable vector z for given gaps and dwells (slacks at their least feasible values)."""
        q0 = np.asarray(Q_all, float)[self.free_paths].T.ravel(order="F")
        depth = self.model.depth(levels_of(self.model.run, x_all), Q_all)
        s0 = np.maximum(np.asarray(self.model.run.target_um).ravel(order="F") - depth.ravel(order="F"), 0.0)
        return np.concatenate([q0, np.asarray(x_all, float)[self.free_gaps], s0 + 1e-3])

    def solve(self, x_all: np.ndarray, Q_all: np.ndarray, area: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, str, int]:
        """Solve from gaps (m,) and dwells (m + 1, na), MR over ``area`` (na, nb) bool; returns the updated
        (x_all, Q_all, status, iterations)."""
        x_all = np.array(x_all, float, copy=True)
        Q_all = np.array(Q_all, float, copy=True)
        w = np.asarray(area, float).ravel(order="F")
        sol = self.solver(x0=self.start(x_all, Q_all), p=np.concatenate([x_all, Q_all.T.ravel(order="F"), w]),
                          lbx=self.lbz, ubx=self.ubz, lbg=self.lbg, ubg=self.ubg)
        st = self.solver.stats()
        z = np.asarray(sol["x"]).ravel()
        if st["return_status"] not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
            raise SolveError("Ipopt did not solve the spacing NLP", st["return_status"], z)
        Q_new = z[:self.nQ].reshape((self.model.na, len(self.free_paths)), order="F").T
        for j, i in enumerate(self.free_paths):
            Q_all[i] = Q_new[j]
        x_all[self.free_gaps] = z[self.nQ:self.nQ + self.nx]
        return x_all, Q_all, st["return_status"], int(st["iter_count"])


def levels_of(run: Run, gaps: np.ndarray) -> np.ndarray:
    return run.phi0_mm + np.concatenate([[0.0], np.cumsum(gaps)])


def _strip_area(run: Run, levels: np.ndarray, k: int) -> np.ndarray:
    """The points of the new strip when path k is placed: between path k - 1 and k (path 0: up to it;
    the last path: up to the far edge)."""
    phi = np.asarray(run.phi)
    lo = -np.inf if k == 0 else levels[k - 1]
    hi = np.inf if k == run.paths - 1 else levels[k]
    rows = (phi >= lo) & (phi <= hi)
    return np.broadcast_to(rows, (len(run.t), len(phi))) & run.material


def _result(model: SpacingModel, x, Q, method, wall, status) -> SpacingPlan:
    run = model.run
    levels = levels_of(run, x)
    depth = model.depth(levels, Q)
    mat = run.material
    stats = depth_stats(depth[mat], run.target_um[mat], model.params.max_over_um, model.grinding_time(levels, Q))
    return SpacingPlan(np.asarray(x, float), levels, np.asarray(Q, float), depth, stats, method, wall, status)


def plan_greedy(model: SpacingModel, method: Literal["paper", "gradient"] = "gradient",
                x0_mm: float | None = None) -> SpacingPlan:
    """Greedy spacing: paths placed one after another, each new gap chosen for the new strip alone.

    ``paper``: a derivative-free bounded 1-D search (scipy's bounded Brent search: golden section and
    parabolic steps, no derivatives) over the new gap, the new path's dwell planned by an Ipopt NLP inside
    every evaluation; ``gradient``: the new gap and the new path's dwell as one Ipopt NLP.
    """
    run, p = model.run, model.params
    t0 = time.perf_counter()
    m = run.paths - 1
    lo, hi = run.gap_bounds_mm
    x = np.full(m, x0_mm if x0_mm is not None else (lo + hi) / 2)
    Q = np.full((run.paths, model.na), 1.0 / p.v_max_mm_s)
    status = "ok"
    evaluations = 0
    for k in range(run.paths):
        # Paths not yet placed: parked at the largest gaps with zero dwell, so they remove nothing.
        x_try = x.copy()
        x_try[k:] = hi
        Q_try = Q.copy()
        Q_try[k + 1:] = 0.0
        free_gap = [k - 1] if k >= 1 else []
        if method == "paper" and free_gap:
            inner = model.build([k], [], name=f"greedy_dwell_{k}")       # built once, solved per gap

            def mr_of_gap(gap):
                nonlocal evaluations
                evaluations += 1
                xx = x_try.copy()
                xx[k - 1] = gap
                area = _strip_area(run, levels_of(run, xx), k)
                try:
                    _, QQ, _, _ = inner.solve(xx, Q_try, area)
                except SolveError:
                    return 1e6
                d = model.depth(levels_of(run, xx), QQ)
                return float(np.mean(np.maximum(run.target_um - d, 0.0)[area]))
            res = minimize_scalar(mr_of_gap, bounds=(lo, hi), method="bounded", options={"xatol": 0.05})
            x_try[k - 1] = float(res.x)
            x_try, Q_try, status, _ = inner.solve(x_try, Q_try, _strip_area(run, levels_of(run, x_try), k))
        else:
            nlp = model.build([k], free_gap, name=f"greedy_{k}")
            x_try, Q_try, status, _ = nlp.solve(x_try, Q_try, _strip_area(run, levels_of(run, x_try), k))
            if free_gap:
                # The strip moved with the gap: solve again over the new gap's strip.
                x_try, Q_try, status, _ = nlp.solve(x_try, Q_try, _strip_area(run, levels_of(run, x_try), k))
        if k >= 1:
            x[k - 1] = x_try[k - 1]
        Q[k] = Q_try[k]
    plan = _result(model, x, Q, "paper_greedy" if method == "paper" else "grad_greedy", time.perf_counter() - t0,
                   status)
    log.info("%s: MR %.3f um in %.2f s (%d inner evaluations)", plan.method, plan.stats.mr_um, plan.wall_s,
             evaluations)
    return plan


def plan_global(model: SpacingModel, start: SpacingPlan, trust_mm: float | None = None) -> SpacingPlan:
    """Global spacing: all gaps and all dwells as one NLP, MR over the whole run, started from ``start``
    (a greedy plan); never worse than it (the start is returned if Ipopt ends worse or fails).

    trust_mm : optional bound on how far each gap may move from the start's.
    """
    run = model.run
    t0 = time.perf_counter()
    area = run.material
    nlp = model.build(list(range(run.paths)), list(range(run.paths - 1)), name="global",
                      ipopt_options={"ipopt.max_iter": 1500})
    if trust_mm is not None:
        lo, hi = run.gap_bounds_mm
        nlp.lbz[nlp.nQ:nlp.nQ + nlp.nx] = np.maximum(start.gaps_mm - trust_mm, lo)
        nlp.ubz[nlp.nQ:nlp.nQ + nlp.nx] = np.minimum(start.gaps_mm + trust_mm, hi)
    try:
        x, Q, status, iters = nlp.solve(start.gaps_mm, start.dwell_per_mm, area)
    except SolveError as exc:
        log.warning("global spacing failed (%s); keeping the start plan", exc.status)
        return _result(model, start.gaps_mm, start.dwell_per_mm, "global", time.perf_counter() - t0,
                       f"kept start: {exc.status}")
    plan = _result(model, x, Q, "global", time.perf_counter() - t0, f"{status} ({iters} iterations)")
    # Never worse than the start by the NLP's own objective (MR + time weight x grinding time), nor in MR.
    worse = (plan.stats.mr_um > start.stats.mr_um + 1e-9
             or objective(plan, TIME_WEIGHT) > objective(start, TIME_WEIGHT) + 1e-9
             or plan.stats.max_over_um > 1e-6)
    if worse:
        return _result(model, start.gaps_mm, start.dwell_per_mm, "global", plan.wall_s, "kept start: not better")
    return plan


def objective(plan: SpacingPlan, time_weight: float) -> float:
    """The spacing NLPs' objective of a plan: MR [um] + time_weight [um/s] x grinding time [s]."""
    return plan.stats.mr_um + time_weight * plan.stats.time_s
