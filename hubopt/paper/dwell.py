"""Dwell-time (feed-rate) planning along one path (paper Eq. 5-7), as one Ipopt NLP with exact derivatives.

Variables: the dwell dt_i [s] at each of the n path points (feed v_i = ds / dt_i).  Given the removal-rate
matrix w (n, m) [um/s] from the path points to m workpiece points, the depth at point j is
``depth_j = sum_i w_ij dt_i`` [um].  Constraint groups, each with a name in the results:

* ``depth``: paper mode ``depth_j <= Re_j``; target mode ``depth_j <= Re_j + over`` (the over-grind limit);
* ``feed``: ``dt_i >= ds / V_max``;
* ``acceleration``: the paper's central difference ``|(dt_{i-1} - dt_{i+1}) ds / (2 dt_i^3)| <= A_max``
  (one-sided ``|(dt_0 - dt_1) ds / dt_0^3|`` and ``|(dt_{n-2} - dt_{n-1}) ds / dt_{n-1}^3|`` at the ends),
  written in the polynomial form ``|dt_{i-1} - dt_{i+1}| ds <= 2 A_max dt_i^3`` (same set, as dt_i > 0; half
  the Ipopt iterations of the quotient form).

Objectives:

* ``paper``: maximise the removed material ``sum_i dt_i sum_j w_ij`` (Eq. 5); reported minimised, as
  ``-sum_i dt_i sum_j w_ij`` [um];
* ``target``: mean square of ``depth_j - Re_j`` over weighted points [um^2] plus ``time_weight`` [um^2/s]
  times the total dwell [s].

The NLP is built once per removal matrix (``DwellPlanner``) and solved again for new targets without
rebuilding: the targets and weights are NLP parameters and the depth limits are bounds.  A linear programme
without the acceleration limit (scipy's HiGHS) gives the warm start and, in paper mode, a bound on the
objective.  The paper's SLSQP (scipy, finite-difference or analytic gradients) is kept as the baseline.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog, minimize

from ..errors import IPOPT_SOLVED, InfeasibleTarget, InputError, SolveError
from ..model.removal import to_casadi_sparse
from ..params import ProcessParams
from ..planning.limits import accel_limit_parts, acceleration

log = logging.getLogger(__name__)

Mode = Literal["paper", "target"]
Method = Literal["ipopt", "lp", "slsqp_fd", "slsqp_grad"]
MODES = ("paper", "target")
METHODS = ("ipopt", "lp", "slsqp_fd", "slsqp_grad")


@dataclass(frozen=True)
class DwellPlan:
    """A dwell plan for one path.

    Attributes
    ----------
    dwell_s : (n,) float [s]             dt_i
    feed_mm_s : (n,) float [mm/s]        ds / dt_i
    accel_mm_s2 : (n,) float [mm/s^2]    the paper's finite-difference acceleration at each point
    depth_um : (m,) float [um]           depth left at the workpiece points
    objective : float                    paper: -removed [um]; target: mean square error [um^2] + time term
    mode, method : str
    status : str                         the solver's own status
    success : bool
    iterations : int
    wall_s : float [s]
    violations : dict[str, float]        largest violation of each constraint group, relative to its limit
    lp_bound : float or None             paper mode: the LP optimum without acceleration limits (a bound)
    """

    dwell_s: np.ndarray
    feed_mm_s: np.ndarray
    accel_mm_s2: np.ndarray
    depth_um: np.ndarray
    objective: float
    mode: str
    method: str
    status: str
    success: bool
    iterations: int
    wall_s: float
    violations: dict
    lp_bound: float | None = None

    @property
    def max_violation(self) -> float:
        return max(self.violations.values())

    @property
    def time_s(self) -> float:
        """Total dwell, the grinding time of the path [s]."""
        return float(self.dwell_s.sum())

    @property
    def lp_gap(self) -> float | None:
        """Relative gap of the objective to the LP bound (paper mode), >= 0 up to solver tolerance."""
        if self.lp_bound is None:
            return None
        return (self.objective - self.lp_bound) / abs(self.lp_bound)


class DwellPlanner:
    """The dwell NLP for one removal matrix, built once and solved for many targets.

    w : (n, m) sparse [um/s] removal-rate matrix; params : ds, V_max, A_max and the over-grind limit.
    Workpiece points that no path point reaches are left out of the problem (their depth is 0).
    """

    def __init__(self, w: sp.spmatrix, params: ProcessParams, mode: Mode = "paper", time_weight: float = 0.0,
                 ipopt_options: dict | None = None):
        if mode not in MODES:
            raise InputError(f"dwell mode = {mode!r}: expected one of {MODES}")
        if not (np.isfinite(time_weight) and time_weight >= 0):
            raise InputError(f"time_weight = {time_weight!r} um^2/s: expected a finite number >= 0")
        w = sp.csr_matrix(w)
        if w.ndim != 2 or w.shape[0] < 1:
            raise InputError(f"removal matrix of shape {w.shape}: expected (n >= 1, m)")
        if (w.data < 0).any() or not np.isfinite(w.data).all():
            raise InputError("removal matrix has negative or non-finite rates")
        self.w = w
        self.params = params
        self.mode = mode
        self.time_weight = float(time_weight)
        self.n, self.m = w.shape
        self.active = np.flatnonzero(np.asarray(w.getnnz(axis=0)) > 0)
        self.wt_active = sp.csr_matrix(w[:, self.active].T)      # (k, n)
        self.removal_per_dwell = np.asarray(w.sum(axis=1)).ravel()  # (n,) [um/s summed over points]
        self._build(ipopt_options or {})

    # ------------------------------------------------------------------ build
    def _build(self, user_opts: dict) -> None:
        p = self.params
        k = len(self.active)
        dt = ca.MX.sym("dt", self.n)
        target = ca.MX.sym("target", k)
        weight = ca.MX.sym("weight", k)
        Wt = to_casadi_sparse(self.wt_active)
        depth = ca.mtimes(Wt, dt)
        if self.mode == "paper":
            self._obj_scale = 1.0 / max(float(self.removal_per_dwell.sum()) * p.dt_min_s, 1e-12)
            f = -ca.dot(ca.DM(self.removal_per_dwell), dt) * self._obj_scale
        else:
            err = depth - target
            self._obj_scale = 1.0
            f = ca.dot(weight, err * err) / ca.fmax(ca.sum1(weight), 1e-12) + self.time_weight * ca.sum1(dt)
        diff, allow = accel_limit_parts(dt, p.ds_mm, p.a_max_mm_s2)
        g = [depth]
        if diff is not None:
            # Scaled so that the allowance is 1 at the fastest feed: tolerances then mean the same at every dt.
            acc_scale = 1.0 / (2 * p.a_max_mm_s2 * p.dt_min_s ** 3)
            g += [(diff - allow) * acc_scale, (diff + allow) * acc_scale]
        nlp = {"x": dt, "p": ca.vertcat(target, weight), "f": f, "g": ca.vertcat(*g)}
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
                "ipopt.acceptable_tol": 1e-8, "ipopt.constr_viol_tol": 1e-10,
                "ipopt.acceptable_constr_viol_tol": 1e-9, "ipopt.bound_relax_factor": 1e-12,
                "ipopt.max_iter": 3000, "ipopt.linear_solver": "mumps", "ipopt.mu_strategy": "adaptive"}
        opts.update(user_opts)
        self._solver = ca.nlpsol("dwell", "ipopt", nlp, opts)
        self._n_accel = 0 if diff is None else self.n

    # ------------------------------------------------------------------ checks
    def _targets(self, target_um) -> np.ndarray:
        t = np.broadcast_to(np.asarray(target_um, float), (self.m,)).copy()
        if not np.isfinite(t).all() or (t < 0).any():
            bad = np.flatnonzero(~np.isfinite(t) | (t < 0))[:5]
            raise InputError(f"wanted depth must be finite and >= 0 um; points {bad.tolist()} are not")
        return t

    def depth_limit(self, target_um: np.ndarray) -> np.ndarray:
        """The upper depth limit (m,) [um]: Re (paper) or Re + over-grind (target)."""
        return target_um if self.mode == "paper" else target_um + self.params.max_over_um

    def check_feasible(self, target_um) -> None:
        """Raise InfeasibleTarget if the fastest feed already removes more than the depth limit somewhere."""
        limit = self.depth_limit(self._targets(target_um))
        least = np.asarray(self.w.T @ np.full(self.n, self.params.dt_min_s)).ravel()
        bad = np.flatnonzero(least > limit * (1 + 1e-9) + 1e-12)
        if bad.size:
            raise InfeasibleTarget(
                f"{bad.size} workpiece point(s) get more than the depth limit even at V_max = "
                f"{self.params.v_max_mm_s:g} mm/s, e.g. point {bad[0]}: limit {limit[bad[0]]:.3f} um, least depth "
                f"{least[bad[0]]:.3f} um; raise the wanted depth or the over-grind limit, or lower the force",
                bad, least[bad])

    # ------------------------------------------------------------------ results
    def evaluate(self, dwell_s: np.ndarray, target_um) -> tuple[np.ndarray, float, dict]:
        """(depth (m,) [um], objective, largest relative violation per constraint group) of a dwell plan."""
        p = self.params
        t = self._targets(target_um)
        dt = np.asarray(dwell_s, float)
        depth = np.asarray(self.w.T @ dt).ravel()
        limit = self.depth_limit(t)
        if self.mode == "paper":
            obj = -float(self.removal_per_dwell @ dt)
        else:
            obj = float(np.mean((depth[self.active] - t[self.active]) ** 2)) + self.time_weight * dt.sum()
        a = acceleration(dt, p.ds_mm)
        viol = {
            "depth": float(np.max(np.maximum(depth - limit, 0) / np.maximum(limit, 1e-12), initial=0.0)),
            "feed": float(np.max(np.maximum(p.dt_min_s - dt, 0) / p.dt_min_s, initial=0.0)),
            "acceleration": float(np.max(np.maximum(np.abs(a) - p.a_max_mm_s2, 0) / p.a_max_mm_s2,
                                         initial=0.0)),
        }
        return depth, obj, viol

    def _plan(self, dt, target, method, status, success, iters, wall, lp_bound=None) -> DwellPlan:
        depth, obj, viol = self.evaluate(dt, target)
        return DwellPlan(np.asarray(dt, float), self.params.ds_mm / dt, acceleration(dt, self.params.ds_mm),
                         depth, obj, self.mode, method, status, success, iters, wall, viol, lp_bound)

    # ------------------------------------------------------------------ solvers
    def solve_lp(self, target_um) -> DwellPlan:
        """The linear programme without acceleration limits (HiGHS): warm start and, in paper mode, a bound.

        In target mode it maximises removal under the depth limit, a feasible start for the NLP."""
        t = self._targets(target_um)
        self.check_feasible(t)
        t0 = time.perf_counter()
        res = linprog(-self.removal_per_dwell, A_ub=self.wt_active, b_ub=self.depth_limit(t)[self.active],
                      bounds=[(self.params.dt_min_s, None)] * self.n, method="highs")
        wall = time.perf_counter() - t0
        if res.status != 0:
            raise SolveError("the dwell LP failed", res.message, getattr(res, "x", None))
        bound = float(res.fun) if self.mode == "paper" else None
        return self._plan(res.x, t, "lp", res.message, True, int(res.nit), wall, bound)

    def solve(self, target_um, weights: np.ndarray | None = None, x0: np.ndarray | None = None) -> DwellPlan:
        """Solve the NLP with Ipopt for wanted depths ``target_um`` (m,) or scalar [um].

        weights : (m,) >= 0, target mode only: the points whose depth error counts (default: every point
        that the path reaches).  x0 : (n,) [s] start; default: the LP solution.
        """
        t = self._targets(target_um)
        self.check_feasible(t)
        lp = self.solve_lp(t)
        wts = np.ones(self.m) if weights is None else np.broadcast_to(np.asarray(weights, float), (self.m,))
        if (wts < 0).any() or not np.isfinite(wts).all():
            raise InputError("weights must be finite and >= 0")
        start = lp.dwell_s if x0 is None else np.asarray(x0, float)
        ubg = np.concatenate([self.depth_limit(t)[self.active], np.zeros(self._n_accel),
                              np.full(self._n_accel, np.inf)])
        lbg = np.concatenate([np.full(len(self.active), -np.inf), np.full(self._n_accel, -np.inf),
                              np.zeros(self._n_accel)])
        t0 = time.perf_counter()
        sol = self._solver(x0=start, p=np.concatenate([t[self.active], wts[self.active]]),
                           lbx=self.params.dt_min_s, ubx=np.inf, lbg=lbg, ubg=ubg)
        wall = time.perf_counter() - t0
        st = self._solver.stats()
        status = st["return_status"]
        dt = np.asarray(sol["x"]).ravel()
        ok = status in IPOPT_SOLVED
        if not ok:
            raise SolveError("Ipopt did not solve the dwell NLP", status, dt)
        plan = self._plan(dt, t, "ipopt", status, ok, int(st["iter_count"]), wall, lp.lp_bound)
        log.debug("dwell NLP: %s, %d iterations, %.3f s", status, plan.iterations, wall)
        return plan

    def solve_slsqp(self, target_um, gradients: bool, x0: np.ndarray | None = None,
                    maxiter: int = 500) -> DwellPlan:
        """The paper's method: scipy SLSQP, with finite-difference (``gradients=False``) or analytic gradients.

        Fairly scaled: variables y = dt / dt_min, constraints divided by their limits.  SLSQP's failures are
        reported in ``status``/``success``, not raised, since it is a baseline.
        """
        if self.mode != "paper":
            raise InputError("the SLSQP baseline solves the paper's problem: use mode='paper'")
        p = self.params
        t = self._targets(target_um)
        self.check_feasible(t)
        s = p.dt_min_s
        limit = self.depth_limit(t)[self.active]
        lim = np.maximum(limit, 1e-9)
        A = self.wt_active.multiply(1.0 / lim[:, None]).tocsr() * s       # depth / limit per unit y
        A_dense = A.toarray()
        c = self.removal_per_dwell * s
        cs = c / max(c.sum(), 1e-12)
        acc_scale = 2 * p.a_max_mm_s2 * s ** 3
        n = self.n

        def f(y):
            return -cs @ y

        def fgrad(y):
            return -cs

        def g_depth(y):
            return 1.0 - A @ y

        def g_acc(y):
            diff, allow = accel_limit_parts(y * s, p.ds_mm, p.a_max_mm_s2)
            return np.concatenate([(allow - diff), (allow + diff)]) / acc_scale

        def g_acc_jac(y):
            dt = y * s
            J_diff = np.zeros((n, n))
            J_allow = np.zeros((n, n))
            J_diff[0, 0], J_diff[0, 1] = p.ds_mm, -p.ds_mm
            J_diff[n - 1, n - 2], J_diff[n - 1, n - 1] = p.ds_mm, -p.ds_mm
            idx = np.arange(1, n - 1)
            J_diff[idx, idx - 1], J_diff[idx, idx + 1] = p.ds_mm, -p.ds_mm
            fac = np.full(n, 2 * p.a_max_mm_s2)
            fac[[0, -1]] = p.a_max_mm_s2
            J_allow[np.arange(n), np.arange(n)] = 3 * fac * dt ** 2
            return np.vstack([J_allow - J_diff, J_allow + J_diff]) * s / acc_scale

        cons = [{"type": "ineq", "fun": g_depth}]
        if n >= 2:
            cons.append({"type": "ineq", "fun": g_acc})
        if gradients:
            cons[0]["jac"] = lambda y: -A_dense
            if n >= 2:
                cons[1]["jac"] = g_acc_jac
        y0 = (self.solve_lp(t).dwell_s if x0 is None else np.asarray(x0, float)) / s
        t0 = time.perf_counter()
        res = minimize(f, y0, jac=fgrad if gradients else None, method="SLSQP", constraints=cons,
                       bounds=[(1.0, None)] * n, options={"maxiter": maxiter, "ftol": 1e-12})
        wall = time.perf_counter() - t0
        return self._plan(res.x * s, t, "slsqp_grad" if gradients else "slsqp_fd", res.message,
                          bool(res.success), int(res.nit), wall)


def plan_dwell(w: sp.spmatrix, target_um, params: ProcessParams, mode: Mode = "target",
               method: Method = "ipopt", time_weight: float = 0.0, weights: np.ndarray | None = None
               ) -> DwellPlan:
    """Plan the dwell times of one path: build the problem and solve it once (see :class:`DwellPlanner`)."""
    if method not in METHODS:
        raise InputError(f"dwell method = {method!r}: expected one of {METHODS}")
    planner = DwellPlanner(w, params, mode, time_weight)
    if method == "ipopt":
        return planner.solve(target_um, weights)
    if method == "lp":
        return planner.solve_lp(target_um)
    return planner.solve_slsqp(target_um, gradients=(method == "slsqp_grad"))
