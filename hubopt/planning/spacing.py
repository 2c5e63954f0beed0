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

import dataclasses
import logging
import time
from dataclasses import dataclass, field
from typing import Literal

import casadi as ca
import numpy as np
from scipy.optimize import minimize_scalar

from ..errors import IPOPT_SOLVED, InputError, SolveError
from ..geometry.segmentation import SweepFamily
from ..model.figures import DepthStats, depth_stats
from ..params import ProcessParams
from .limits import accel_limit_parts
from .profiles import ProfileTable, profile_function, profile_interpolant

log = logging.getLogger(__name__)


TIME_WEIGHT = 1e-4
"""Weight of the grinding time in the spacing objective [um of MR per s]: a tie-breaker once MR is 0."""


@dataclass(frozen=True)
class Run:
    """A run of parallel paths to plan, in strip coordinates.

    family : the sweep family whose strip frame the run is in (:class:`~hubopt.geometry.segmentation.Lines`:
        t in mm; :class:`~hubopt.geometry.segmentation.Arcs`: t in rad, phi the radius in mm)
    t : (na,) stations along the paths (path points and workpiece columns)
    phi : (nb,) [mm] workpiece rows across the paths
    target_um : (na, nb) wanted depth; base_um : (na, nb) depth already there
    phi0_mm : level of the first path; paths : number of paths m + 1
    gap_bounds_mm : (lowest, highest) gap
    area : (na, nb) bool or None, the points that are material (the over-grind limit holds there only;
        e.g. a window between two spokes is not); None: all
    own : (na, nb) bool or None, the material points whose shortfall counts in MR and the statistics (a
        sub-region, when the run also holds a neighbour's rows within the footprint's reach); None: all of
        the material
    level_max_mm : highest level the last path may take (the sub-region's edge); path i may go at most to
        level_max_mm - (m - i) x the smallest gap, leaving room for the paths after it; None: no limit
    phi0_bounds_mm : (lowest, highest) level of the first path when the planners may move it (``phi0_mm``
        is then only its start); None: the first path stays at ``phi0_mm``
    over_weight : None: the over-grind limit is a hard constraint; a number: a penalty instead, this many um of
        MR per um of over-grind (summed over the material, divided by the own points' count), for runs whose
        base depth may already be over the limit (a neighbour's footprint) where no plan could keep it
    depth_weight : um of MR per um of mean depth over the own points: a pull towards the wanted depth from
        above (without it, any depth up to the limit is as good as the wanted one)
    cover_mr_um : the greedy stops adding paths once the MR over all own points is at most this (None:
        it places all ``paths``)
    fit_weight : um of MR per um^2 of mean squared deviation from the target over the points where MR
        counts: a pull towards an even depth (the ripple between paths), which MR alone, blind to depth
        above the target, leaves anywhere up to the limit
    """

    family: SweepFamily
    t: np.ndarray
    phi: np.ndarray
    target_um: np.ndarray
    base_um: np.ndarray
    phi0_mm: float
    paths: int
    gap_bounds_mm: tuple[float, float] = (2.0, 40.0)
    area: np.ndarray | None = None
    own: np.ndarray | None = None
    level_max_mm: float | None = None
    phi0_bounds_mm: tuple[float, float] | None = None
    over_weight: float | None = None
    depth_weight: float = 0.0
    cover_mr_um: float | None = None
    fit_weight: float = 0.0

    @property
    def material(self) -> np.ndarray:
        """(na, nb) bool: the run's material points."""
        return np.ones((len(self.t), len(self.phi)), bool) if self.area is None else np.asarray(self.area, bool)

    @property
    def own_points(self) -> np.ndarray:
        """(na, nb) bool: the material points whose shortfall counts (MR, statistics)."""
        return self.material if self.own is None else np.asarray(self.own, bool) & self.material

    def __post_init__(self) -> None:
        if not callable(getattr(self.family, "path_scale", None)):
            raise InputError(f"Run.family = {self.family!r}: expected a sweep family with a strip frame (Lines, "
                             "Arcs)")
        self.family.path_scale(1.0)            # a family without a strip frame refuses here
        shape = (len(self.t), len(self.phi))
        for name in ("area", "target_um", "base_um", "own"):
            if getattr(self, name) is not None and np.shape(getattr(self, name)) != shape:
                raise InputError(f"Run.{name} has shape {np.shape(getattr(self, name))}, expected {shape}")
        if self.paths < 1:
            raise InputError(f"Run.paths = {self.paths}: expected at least 1")
        lo, hi = self.gap_bounds_mm
        if not 0 < lo <= hi:
            raise InputError(f"Run.gap_bounds_mm = {self.gap_bounds_mm}: expected 0 < lowest <= highest")
        if self.family.min_level_mm > -np.inf and (np.asarray(self.phi) <= 0).any():
            raise InputError(f"a run of {self.family.name} needs rows phi > 0")
        if self.level_max_mm is not None and self.phi0_mm + (self.paths - 1) * lo > self.level_max_mm + 1e-9:
            raise InputError(f"Run: {self.paths} paths from level {self.phi0_mm:g} mm at gaps of at least {lo:g} mm "
                             f"do not fit below level_max_mm = {self.level_max_mm:g} mm; use fewer paths")

    @property
    def dt_station(self) -> float:
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else 1.0

    def path_step_mm(self, level_mm):
        """Spacing of the stations along a path at ``level_mm`` [mm] (numpy or CasADi)."""
        return self.dt_station * self.family.path_scale(level_mm)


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
    """The depth model of a run, numeric and symbolic (CasADi), and the NLP builders around it.

    profile : the cross profile P(v) as (v [mm], P [um mm/s]) (one for every path), or a
    :class:`ProfileTable` P(L, v) whose shape follows the path's level.
    """

    def __init__(self, run: Run, profile, params: ProcessParams):
        self.run, self.params = run, params
        self.profile = profile
        self.table = isinstance(profile, ProfileTable)
        self.P = profile_interpolant(profile)
        self.along = self.table and profile.t is not None        # the profile changes along the path
        if self.along:
            self._Pmaps = [f.map(len(run.phi)) for f in self.P]
            self._A = profile.weights(np.asarray(run.t, float))      # (na, nt) stations from samples
        else:
            self._Pmap = self.P.map(len(run.phi))
        self._num = profile_function(profile, self.P)
        self.na, self.nb = len(run.t), len(run.phi)

    def centre_offset(self, level: float) -> float:
        """Centroid of the cross profile at ``level`` [mm from the path]: where the path's removal lies."""
        if not self.table:
            v, P = self.profile
        else:
            t = self.profile
            v = np.asarray(t.v_mm, float)
            if self.along:
                P = np.mean([self._num(level, v, tk) for tk in t.t], axis=0)
            else:
                P = self._num(level, v)
        P = np.maximum(np.asarray(P, float), 0.0)
        return float(np.sum(v * P) / np.sum(P)) if np.sum(P) > 0 else 0.0

    # -------------------------------------------------------------------- numeric
    def path_depth(self, level: float, q: np.ndarray) -> np.ndarray:
        """Depth (na, nb) [um] of one path at ``level`` with dwell per mm q (na,)."""
        phi = np.asarray(self.run.phi, float)
        J = self.run.family.jacobian(level, phi)
        if self.along:
            rows = np.array([np.asarray(f(np.vstack([np.clip(np.full(phi.size, level), self.profile.levels_mm[0],
                                                             self.profile.levels_mm[-1]), phi - level]))).ravel()
                             for f in self._Pmaps])
            return q[:, None] * (self._A @ rows) * J
        return np.outer(q, self._num(level, phi - level) * J)

    def depth(self, levels: np.ndarray, Q: np.ndarray) -> np.ndarray:
        out = np.array(self.run.base_um, float, copy=True)
        for L, q in zip(levels, Q):
            out += self.path_depth(float(L), q)
        return out

    def grinding_time(self, levels: np.ndarray, Q: np.ndarray) -> float:
        return float(sum(np.sum(q) * self.run.path_step_mm(float(L)) for L, q in zip(levels, Q)))

    # -------------------------------------------------------------------- symbolic pieces
    @property
    def dwell_ref_mm(self) -> float:
        """Reference length [mm] of the NLPs' dwell variables: w = q x path_step(L) / (dwell_ref x dt_station)
        (arcs: w = q L / dwell_ref with dwell_ref the run's mean radius, so that w is the dwell per radian
        scaled to the size of q; lines: 1, w = q)."""
        return float(np.mean(self.run.phi)) if self.run.family.varying_scale else 1.0

    def sym_path_depth(self, level, w, scaled: bool = False):
        """CasADi (na, nb) depth of one path: outer(q, P(phi - L) J) for dwell per mm ``w`` = q; with
        ``scaled``, ``w`` is the NLPs' scaled dwell (see :attr:`dwell_ref_mm`) and the depth is
        outer(w, P(phi - L) dwell_ref / phi) for arcs, which is bilinear in w and P and no longer holds L
        outside the profile."""
        phi = ca.DM(np.asarray(self.run.phi, float))
        J = ca.transpose(self.run.family.jacobian(self.dwell_ref_mm if scaled else level, phi))
        off = ca.transpose(phi - level)
        if self.along:
            # The samples' rows (nt, nb), interpolated linearly to the stations (na, nb).
            arg = ca.vertcat(ca.repmat(level, 1, self.nb), off)
            M = ca.mtimes(ca.sparsify(ca.DM(self._A)), ca.vertcat(*[f(arg) for f in self._Pmaps]))
            return ca.times(ca.repmat(w, 1, self.nb), M * ca.repmat(J, self.na, 1))
        row = self._Pmap(ca.vertcat(ca.repmat(level, 1, self.nb), off) if self.table else off)
        return ca.mtimes(w, row * J)

    def accel_constraints(self, dt, level):
        """(g, lbg, ubg) of the feed-acceleration limit on one path at ``level``, polynomial form on the
        dwells dt (na,) [s] of its stations."""
        na = self.na
        if na < 2:
            return [], [], []
        p = self.params
        ds = self.run.path_step_mm(level)
        diff, allow = accel_limit_parts(dt, ds, p.a_max_mm_s2)
        scale = 1.0 / (2 * p.a_max_mm_s2 * (p.ds_mm / p.v_max_mm_s) ** 3)
        return [(diff - allow) * scale, (diff + allow) * scale], [-np.inf] * na + [0.0] * na, [0.0] * na + [np.inf] * na

    # -------------------------------------------------------------------- the NLP
    def build(self, free_paths: list[int], free_gaps: list[int], time_weight: float | None = None,
              name: str = "spacing", ipopt_options: dict | None = None, scaled_dwell: bool = False,
              paths_in: int | None = None) -> "SpacingNLP":
        """An NLP over the dwell of ``free_paths`` and the gaps ``free_gaps`` (indices into x); the other
        gaps and dwells, and the area over which MR counts, are parameters of each solve.

        The fixed paths whose levels no free variable moves (before the first free gap, the first level
        fixed) enter as one depth parameter, computed once per solve, instead of symbolically.  paths_in :
        only the first ``paths_in`` paths are in the NLP (the greedy's step: the paths after it have zero
        dwell, and :meth:`SpacingNLP.solve` refuses a dwell there).  Built with ``free_paths = [1]``,
        ``paths_in = 2``, the NLP is the greedy's step for every path (:meth:`SpacingNLP.solve_step`).

        scaled_dwell : for arcs, the free paths' dwell variables are w = q L / dwell_ref (see
            :attr:`dwell_ref_mm`) instead of q: the grinding time, the stations' dwell times and the depth
            per unit of w do not depend on the level, which takes the bilinear level x dwell terms out of
            the time and the acceleration rows (about half the Ipopt iterations on a whole ring); the feed
            bounds become linear rows in (w, L).  Off by default: on a greedy step whose strip is already
            covered (time alone to minimise) Ipopt can wander to its iteration limit in that form."""
        return SpacingNLP(self, free_paths, free_gaps, TIME_WEIGHT if time_weight is None else time_weight, name,
                          ipopt_options, scaled_dwell, paths_in)


class SpacingNLP:
    """One Ipopt NLP of the spacing problem (see :meth:`SpacingModel.build`); built once, solved many times."""

    def __init__(self, model: SpacingModel, free_paths, free_gaps, time_weight, name, ipopt_options=None,
                 scaled_dwell: bool = False, paths_in: int | None = None):
        run, p = model.run, model.params
        self.model = model
        self.free_paths, self.free_gaps = list(free_paths), list(free_gaps)
        m = run.paths - 1
        na = model.na
        # The free paths' dwell variables: q [s/mm], or (scaled_dwell, arcs) w = q L / ref (SpacingModel.build).
        self.scaled = scaled_dwell and run.family.varying_scale
        Q = ca.MX.sym("W" if self.scaled else "Q", na, len(self.free_paths))
        ref, dts = model.dwell_ref_mm, run.dt_station
        xg = ca.MX.sym("x", len(self.free_gaps))
        self.free_l0 = run.phi0_bounds_mm is not None and 0 in self.free_paths
        l0 = ca.MX.sym("l0", 1 if self.free_l0 else 0)
        l0_par = ca.MX.sym("l0_par")
        x_par = ca.MX.sym("x_par", m)                  # all gaps (free ones overwritten)
        Q_par = ca.MX.sym("Q_par", na, run.paths)       # all dwells (free ones overwritten)
        x_all = [x_par[k] for k in range(m)]
        for j, k in enumerate(self.free_gaps):
            x_all[k] = xg[j]
        levels = [l0 if self.free_l0 else l0_par]
        for k in range(m):
            levels.append(levels[-1] + x_all[k])
        own = np.flatnonzero(run.own_points.ravel(order="F"))   # slacks only where MR can count
        self.own = own
        w = ca.MX.sym("w", len(own))                     # 1 where MR counts (own points, column-major), else 0
        active = sorted(set(self.free_paths))
        self.paths_in = run.paths if paths_in is None else int(paths_in)
        if not set(active) <= set(range(self.paths_in)):
            raise InputError(f"SpacingNLP: free paths {active} outside the first {self.paths_in} paths")
        first_free_gap = min(self.free_gaps) if self.free_gaps else m
        self.frozen = [] if self.free_l0 else [i for i in range(min(first_free_gap + 1, self.paths_in))
                                                if i not in active]
        D_par = ca.MX.sym("D_par", model.na, model.nb if self.frozen else 0)   # the frozen paths' depth [um]
        depth = ca.DM(np.asarray(run.base_um, float)) + (D_par if self.frozen else 0.0)
        for i in range(self.paths_in):
            if i in active:
                depth = depth + model.sym_path_depth(levels[i], Q[:, self.free_paths.index(i)], self.scaled)
            elif i not in self.frozen:
                depth = depth + model.sym_path_depth(levels[i], Q_par[:, i])
        dvec = ca.vec(depth)                             # column-major (na * nb)
        target = np.asarray(run.target_um, float).ravel(order="F")
        mat = np.flatnonzero(run.material.ravel(order="F"))
        s = ca.MX.sym("s", len(own))
        self.soft = run.over_weight is not None
        o = ca.MX.sym("o", len(mat) if self.soft else 0)       # over-grind slacks of a soft limit
        # One row per material point.  An own point's row target <= depth + s - o <= target + over-grind holds
        # both the slack (s >= target - depth) and the limit (depth - o <= target + over-grind, as s >= 0);
        # with s and o at their least values it is the pair of rows it replaces, at half the rows.
        d_mat = dvec[mat.tolist()] - o if self.soft else dvec[mat.tolist()]
        is_own = np.isin(mat, own)
        rows_own, rows_rest = np.flatnonzero(is_own), np.flatnonzero(~is_own)
        g = [d_mat[rows_own.tolist()] + s, d_mat[rows_rest.tolist()]]
        lbg = [target[own], -np.inf * np.ones(len(rows_rest))]
        ubg = [target[own] + p.max_over_um, target[mat[rows_rest]] + p.max_over_um]
        self.mat, self.no = mat, (len(mat) if self.soft else 0)
        self.level_rows = None                  # where the free paths' level rows start in g
        if run.level_max_mm is not None:
            self.level_rows = sum(int(np.size(b)) for b in lbg)
            g.append(ca.vertcat(*[levels[i] for i in self.free_paths]))
            lbg.append(-np.inf * np.ones(len(self.free_paths)))
            # Room for the paths after each free one at the smallest gap.
            ubg.append(np.array([run.level_max_mm - (run.paths - 1 - i) * run.gap_bounds_mm[0]
                                 for i in self.free_paths]))
        for j, i in enumerate(self.free_paths):
            dt = Q[:, j] * (ref * dts) if self.scaled else Q[:, j] * run.path_step_mm(levels[i])   # [s]
            ga, la, ua = model.accel_constraints(dt, levels[i])
            g += ga
            lbg += [np.array(la)]
            ubg += [np.array(ua)]
            if self.scaled:          # 1 / V_max <= q = w ref / L <= 1 / v_min
                g += [Q[:, j] * ref - levels[i] / p.v_max_mm_s, Q[:, j] * ref - levels[i] / p.v_min_mm_s]
                lbg += [np.zeros(na), -np.inf * np.ones(na)]
                ubg += [np.inf * np.ones(na), np.zeros(na)]
        if self.scaled:
            time_term = ca.sum1(ca.vec(Q)) * (ref * dts)
        else:
            time_term = sum(ca.sum1(Q[:, j]) * run.path_step_mm(levels[i]) for j, i in enumerate(self.free_paths))
        f = ca.dot(w, s) / ca.fmax(ca.sum1(w), 1.0) + time_weight * time_term
        if self.soft:
            f = f + run.over_weight * ca.sum1(o) / max(len(own), 1)
        if run.depth_weight:
            f = f + run.depth_weight * ca.sum1(dvec[own.tolist()]) / max(len(own), 1)
        if run.fit_weight:
            dev = dvec[own.tolist()] - target[own]
            f = f + run.fit_weight * ca.dot(w, dev * dev) / ca.fmax(ca.sum1(w), 1.0)
        z = ca.vertcat(ca.vec(Q), xg, l0, s, o)
        self.nQ, self.nx, self.ns = na * len(self.free_paths), len(self.free_gaps) + int(self.free_l0), len(own)
        self._f = ca.Function(f"{name}_f", [z, x_par, Q_par, w, l0_par, D_par], [f])
        self._g = ca.Function(f"{name}_g", [z, x_par, Q_par, w, l0_par, D_par], [ca.vertcat(*g)])
        nlp = {"x": z, "p": ca.vertcat(x_par, ca.vec(Q_par), w, l0_par, ca.vec(D_par)), "f": f, "g": ca.vertcat(*g)}
        # MUMPS's AMD ordering (pivot order 0): measured on a whole sub-region, 0.08 s per Ipopt iteration
        # against 0.13 s with its default (METIS); the gap columns are dense.
        opts = {"expand": True, "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-6,
                "ipopt.acceptable_tol": 1e-5, "ipopt.acceptable_iter": 5, "ipopt.constr_viol_tol": 1e-9,
                "ipopt.bound_relax_factor": 1e-12,
                "ipopt.max_iter": 500, "ipopt.linear_solver": "mumps", "ipopt.mu_strategy": "adaptive",
                "ipopt.mumps_pivot_order": 0,
                **(ipopt_options or {})}
        self.solver = ca.nlpsol(name, "ipopt", nlp, opts)
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        lo, hi = run.gap_bounds_mm
        b0 = run.phi0_bounds_mm or (run.phi0_mm, run.phi0_mm)
        ng = len(self.free_gaps)
        # Simple bounds on w: exact for lines (w = q); for arcs a relaxation over the levels' range, the rows
        # above being exact.
        top = run.level_max_mm if run.level_max_mm is not None else b0[1] + m * hi
        w_lo, w_hi = (b0[0] / ref, top / ref) if self.scaled else (1.0, 1.0)
        self.lbz = np.concatenate([np.full(self.nQ, w_lo / p.v_max_mm_s), np.full(ng, lo), [b0[0]] * self.free_l0,
                                   np.zeros(self.ns + self.no)])
        self.ubz = np.concatenate([np.full(self.nQ, w_hi / p.v_min_mm_s), np.full(ng, hi),
                                   [b0[1]] * self.free_l0, np.full(self.ns + self.no, np.inf)])

    def functions(self) -> tuple[ca.Function, ca.Function]:
        """(f(z, x, Q, w, l0, D), g(z, x, Q, w, l0, D)) CasADi Functions of the NLP, for derivative checks
        (D: :meth:`frozen_depth`)."""
        return self._f, self._g

    def frozen_depth(self, x_all: np.ndarray, Q_all: np.ndarray, phi0: float | None = None) -> np.ndarray:
        """The frozen paths' depth (na, nb) [um] (an (na, 0) array when none is frozen)."""
        model = self.model
        if not self.frozen:
            return np.zeros((model.na, 0))
        levels = levels_of(model.run, x_all, phi0)
        return sum(model.path_depth(float(levels[i]), np.asarray(Q_all[i], float)) for i in self.frozen)

    def _w_per_q(self, levels: np.ndarray) -> np.ndarray:
        """w / q of the free paths at ``levels`` [mm]: L / dwell_ref when scaled, else 1."""
        levels = np.asarray(levels, float)
        return levels / self.model.dwell_ref_mm if self.scaled else np.ones(len(levels))

    def start(self, x_all: np.ndarray, Q_all: np.ndarray, phi0: float | None = None,
              depth: np.ndarray | None = None, pad: float = 1e-3) -> np.ndarray:
        """The variable vector z for given gaps, dwells and first level: slacks at their least feasible values
        plus ``pad`` (an interior start for Ipopt); ``depth`` (na, nb) [um]: the depth they give, when known."""
        run = self.model.run
        phi0 = run.phi0_mm if phi0 is None else float(phi0)
        levels = levels_of(run, x_all, phi0)
        q0 = (np.asarray(Q_all, float)[self.free_paths] * self._w_per_q(levels[self.free_paths])[:, None]
              ).T.ravel(order="F")
        if depth is None:
            depth = self.model.depth(levels, Q_all)
        s0 = np.maximum(np.asarray(self.model.run.target_um).ravel(order="F") - depth.ravel(order="F"), 0.0)[self.own]
        parts = [q0, np.asarray(x_all, float)[self.free_gaps], [phi0] * self.free_l0, s0 + pad]
        if self.soft:
            lim = np.asarray(run.target_um).ravel(order="F")[self.mat] + self.model.params.max_over_um
            parts.append(np.maximum(depth.ravel(order="F")[self.mat] - lim, 0.0) + pad)
        return np.concatenate(parts)

    def solve(self, x_all: np.ndarray, Q_all: np.ndarray, area: np.ndarray, phi0: float | None = None
              ) -> tuple[np.ndarray, np.ndarray, str, int, float]:
        """Solve from gaps (m,), dwells (m + 1, na) and first level ``phi0`` (default the run's), MR over
        ``area`` (na, nb) bool; returns the updated (x_all, Q_all, status, iterations, phi0)."""
        phi0 = self.model.run.phi0_mm if phi0 is None else float(phi0)
        x_all = np.array(x_all, float, copy=True)
        Q_all = np.array(Q_all, float, copy=True)
        if np.any(Q_all[self.paths_in:]):
            raise InputError(f"SpacingNLP.solve: a dwell on paths {self.paths_in}.. that this NLP leaves out")
        return self._solve(x_all, Q_all, area, phi0, self.frozen_depth(x_all, Q_all, phi0), self.start(
            x_all, Q_all, phi0), self.ubg)

    def objective(self, x_all: np.ndarray, Q_all: np.ndarray, area: np.ndarray, phi0: float | None = None
                  ) -> float:
        """The NLP's objective [um of MR] at gaps (m,), dwells (m + 1, na) and first level, MR over ``area``
        (na, nb) bool: its own CasADi Function at the least slacks."""
        phi0 = self.model.run.phi0_mm if phi0 is None else float(phi0)
        Q_all = np.asarray(Q_all, float)
        z = self.start(x_all, Q_all, phi0, pad=0.0)
        w = np.asarray(area, float).ravel(order="F")[self.own]
        D = self.frozen_depth(x_all, Q_all, phi0)
        return float(self._f(z, np.asarray(x_all, float), Q_all.T, w, phi0, D))

    def solve_step(self, k: int, x_all: np.ndarray, Q_all: np.ndarray, area: np.ndarray, phi0: float
                   ) -> tuple[np.ndarray, np.ndarray, str, int, float]:
        """Solve this NLP, built as the greedy's step for path 1 (``free_paths = [1]``, ``paths_in = 2``: the
        new path at the previous one's level + a gap, over the previous paths' depth as a parameter), for
        path ``k`` >= 1 of gaps (m,), dwells (m + 1, na) (paths after k without dwell) and first level
        ``phi0``: the same problem as ``build([k], [k - 1], paths_in=k + 1)`` (or ``build([k], [],
        paths_in=k + 1)``), without building it.  Returns like :meth:`solve`."""
        run, model = self.model.run, self.model
        if self.free_paths != [1] or self.paths_in != 2 or self.free_l0 or not 1 <= k < run.paths:
            raise InputError(f"SpacingNLP.solve_step: path {k} of {run.paths}, on an NLP that is not the step "
                             "template (free_paths [1], paths_in 2)")
        x_all = np.array(x_all, float, copy=True)
        Q_all = np.array(Q_all, float, copy=True)
        if np.any(Q_all[k + 1:]):
            raise InputError(f"SpacingNLP.solve_step: a dwell on paths {k + 1}.. after the step's path")
        levels = levels_of(run, x_all, phi0)
        before = sum(model.path_depth(float(levels[i]), Q_all[i]) for i in range(k))
        xv = np.full(run.paths - 1, run.gap_bounds_mm[1])
        xv[0] = x_all[k - 1]
        Qv = np.zeros_like(Q_all)
        Qv[1] = Q_all[k]
        anchor = float(levels[k - 1])
        ubg = self.ubg
        if self.level_rows is not None:
            ubg = ubg.copy()
            ubg[self.level_rows] = run.level_max_mm - (run.paths - 1 - k) * run.gap_bounds_mm[0]
        depth = np.asarray(run.base_um, float) + before + model.path_depth(float(levels[k]), Q_all[k])
        xv, Qv, status, iters, _ = self._solve(xv, Qv, area, anchor, before, self.start(xv, Qv, anchor, depth), ubg)
        x_all[k - 1] = xv[0]
        Q_all[k] = Qv[1]
        return x_all, Q_all, status, iters, phi0

    def _solve(self, x_all, Q_all, area, phi0, frozen_um, z0, ubg):
        w = np.asarray(area, float).ravel(order="F")[self.own]
        D = np.asarray(frozen_um, float).ravel(order="F") if self.frozen else np.zeros(0)
        sol = self.solver(x0=z0, p=np.concatenate([x_all, Q_all.T.ravel(order="F"), w, [phi0], D]),
                          lbx=self.lbz, ubx=self.ubz, lbg=self.lbg, ubg=ubg)
        st = self.solver.stats()
        z = np.asarray(sol["x"]).ravel()
        if st["return_status"] not in IPOPT_SOLVED:
            raise SolveError("Ipopt did not solve the spacing NLP", st["return_status"], z)
        W = z[:self.nQ].reshape((self.model.na, len(self.free_paths)), order="F").T
        ng = len(self.free_gaps)
        x_all[self.free_gaps] = z[self.nQ:self.nQ + ng]
        if self.free_l0:
            phi0 = float(z[self.nQ + ng])
        Q_all[self.free_paths] = W / self._w_per_q(levels_of(self.model.run, x_all, phi0)[self.free_paths])[:, None]
        return x_all, Q_all, st["return_status"], int(st["iter_count"]), phi0


def levels_of(run: Run, gaps: np.ndarray, phi0: float | None = None) -> np.ndarray:
    """Path levels (m + 1,) [mm] from the gaps (m,) and the first level (default the run's)."""
    return (run.phi0_mm if phi0 is None else phi0) + np.concatenate([[0.0], np.cumsum(gaps)])


def _strip_area(run: Run, levels: np.ndarray, k: int, model: SpacingModel | None = None) -> np.ndarray:
    """The points of the new strip when path k is placed: between where paths k - 1 and k grind (path 0: up
    to it; the last path: up to the far edge).  Where a path grinds is its level plus the centroid of its
    cross profile (:meth:`SpacingModel.centre_offset`; 0 for a symmetric profile): on a surface curved
    across the feed the tilted disc's patch lies well off the path (some 20 mm on a hub's dish)."""
    phi = np.asarray(run.phi)
    off = model.centre_offset if model is not None else (lambda L: 0.0)
    lo = -np.inf if k == 0 else levels[k - 1] + off(levels[k - 1])
    hi = np.inf if k == run.paths - 1 else levels[k] + off(levels[k])
    rows = (phi >= lo) & (phi <= hi)
    return np.broadcast_to(rows, (len(run.t), len(phi))) & run.own_points


def _result(model: SpacingModel, x, Q, method, wall, status, phi0: float | None = None) -> SpacingPlan:
    run = model.run
    levels = levels_of(run, x, phi0)
    depth = model.depth(levels, Q)
    own, mat = run.own_points, run.material
    over = float(np.max(depth[mat] - run.target_um[mat] - model.params.max_over_um, initial=0.0))
    time_s = model.grinding_time(levels, Q)
    stats = (depth_stats(depth[own], run.target_um[own], model.params.max_over_um, time_s) if own.any()
             else DepthStats(0.0, 0.0, 1.0, 0.0, time_s))
    stats = dataclasses.replace(stats, max_over_um=over)
    return SpacingPlan(np.asarray(x, float), levels, np.asarray(Q, float), depth, stats, method, wall, status)


def plan_from_levels(model: SpacingModel, levels_mm: np.ndarray, dwell_per_mm: np.ndarray, method: str,
                     wall_s: float, status: str) -> SpacingPlan:
    """The :class:`SpacingPlan` of given levels (k,) [mm] and dwell (k, na) [s/mm] (chosen elsewhere), with the
    model's depth and figures."""
    levels = np.asarray(levels_mm, float)
    return _result(model, np.diff(levels), np.asarray(dwell_per_mm, float), method, wall_s, status, float(levels[0]))


def plan_greedy(model: SpacingModel, method: Literal["paper", "gradient"] = "gradient",
                x0_mm: float | None = None) -> SpacingPlan:
    """Greedy spacing: paths placed one after another, each new gap chosen for the new strip alone.

    ``paper``: a derivative-free bounded 1-D search (scipy's bounded Brent search: golden section and
    parabolic steps, no derivatives) over the new gap, the new path's dwell planned by an Ipopt NLP inside
    every evaluation; ``gradient``: the new gap and the new path's dwell as one Ipopt NLP.  When the run lets
    the first path move (``Run.phi0_bounds_mm``), the first step places it with its dwell.

    When a path after the first cannot be placed at all (its NLP is infeasible: even at the largest feed it
    would push material its predecessors already ground above wanted + over-grind), the greedy stops there
    and the plan has fewer paths than the run (its status says so).
    """
    run, p = model.run, model.params
    t0 = time.perf_counter()
    m = run.paths - 1
    lo, hi = run.gap_bounds_mm
    x = np.full(m, x0_mm if x0_mm is not None else (lo + hi) / 2)
    Q = np.full((run.paths, model.na), 1.0 / p.v_max_mm_s)
    phi0 = run.phi0_mm
    status = "ok"
    evaluations = 0
    # Built once per run: the first path's NLP, and the step NLP that places every later path over the depth
    # of those before it (SpacingNLP.solve_step).
    first = model.build([0], [], name="greedy_first", paths_in=1)
    step = None
    if run.paths > 1:
        step = model.build([1], [] if method == "paper" else [0],
                           name="greedy_dwell" if method == "paper" else "greedy_step", paths_in=2)
    for k in range(run.paths):
        # Paths not yet placed: parked at the largest gaps with zero dwell, so they remove nothing.
        x_try = x.copy()
        x_try[k:] = hi
        Q_try = Q.copy()
        Q_try[k + 1:] = 0.0

        def solve(xx, QQ, area):
            return first.solve(xx, QQ, area, phi0) if k == 0 else step.solve_step(k, xx, QQ, area, phi0)
        if method == "paper" and k >= 1:
            def mr_of_gap(gap):
                nonlocal evaluations
                evaluations += 1
                xx = x_try.copy()
                xx[k - 1] = gap
                area = _strip_area(run, levels_of(run, xx, phi0), k, model)
                try:
                    QQ = solve(xx, Q_try, area)[1]
                except SolveError:
                    return 1e6
                d = model.depth(levels_of(run, xx, phi0), QQ)
                return float(np.mean(np.maximum(run.target_um - d, 0.0)[area])) if area.any() else 0.0
            hi_k = hi if run.level_max_mm is None else min(hi, run.level_max_mm - levels_of(run, x_try, phi0)[k - 1])
            res = minimize_scalar(mr_of_gap, bounds=(lo, max(hi_k, lo)), method="bounded", options={"xatol": 0.05})
            x_try[k - 1] = float(res.x)
            strip = _strip_area(run, levels_of(run, x_try, phi0), k, model)
            x_try, Q_try, status, _, phi0 = solve(x_try, Q_try, strip)
        else:
            try:
                x_try, Q_try, status, _, phi0 = solve(x_try, Q_try, _strip_area(run, levels_of(run, x_try, phi0), k,
                                                                                model))
            except SolveError as exc:
                if k == 0:
                    raise
                status = f"stopped at {k} of {run.paths} paths: path {k} {exc.status}"
                log.info("greedy: %s", status)
                x, Q = x[:k - 1], Q[:k]
                break
            if k >= 1 or first.free_l0:
                # The strip moved with the gap: solve again over the new gap's strip.
                x_try, Q_try, status, _, phi0 = solve(x_try, Q_try, _strip_area(run, levels_of(run, x_try, phi0), k,
                                                                                model))
        if k >= 1:
            x[k - 1] = x_try[k - 1]
        Q[k] = Q_try[k]
        if run.cover_mr_um is not None and k + 1 < run.paths:
            d = model.depth(levels_of(run, x_try, phi0)[:k + 1], Q[:k + 1])
            own = run.own_points
            mr = float(np.mean(np.maximum(run.target_um - d, 0.0)[own])) if own.any() else 0.0
            if mr <= run.cover_mr_um:
                status = f"covered with {k + 1} of {run.paths} paths (MR {mr:.3f} um)"
                log.info("greedy: %s", status)
                x, Q = x[:k], Q[:k + 1]
                break
    plan = _result(model, x, Q, "paper_greedy" if method == "paper" else "grad_greedy", time.perf_counter() - t0,
                   status, phi0)
    log.info("%s: MR %.3f um in %.2f s (%d inner evaluations)", plan.method, plan.stats.mr_um, plan.wall_s,
             evaluations)
    return plan


def plan_global(model: SpacingModel, start: SpacingPlan, trust_mm: float | None = None) -> SpacingPlan:
    """Global spacing: all gaps and all dwells (and the first level, when the run lets it move) as one NLP,
    MR over the whole run, started from ``start`` (a greedy plan); never worse than it (the start is returned
    if Ipopt ends worse or fails).

    trust_mm : optional bound on how far each gap may move from the start's.
    """
    run = model.run
    t0 = time.perf_counter()
    area = run.own_points
    phi0 = float(start.levels_mm[0])
    nlp = model.build(list(range(run.paths)), list(range(run.paths - 1)), name="global",
                      ipopt_options={"ipopt.max_iter": 1500}, scaled_dwell=True)
    if trust_mm is not None:
        lo, hi = run.gap_bounds_mm
        ng = run.paths - 1
        nlp.lbz[nlp.nQ:nlp.nQ + ng] = np.maximum(start.gaps_mm - trust_mm, lo)
        nlp.ubz[nlp.nQ:nlp.nQ + ng] = np.minimum(start.gaps_mm + trust_mm, hi)

    def kept(why: str, wall: float) -> SpacingPlan:
        return dataclasses.replace(start, method="global", wall_s=wall, status=f"kept start: {why}")
    try:
        x, Q, status, iters, l0 = nlp.solve(start.gaps_mm, start.dwell_per_mm, area, phi0)
    except SolveError as exc:
        log.warning("global spacing failed (%s); keeping the start plan", exc.status)
        return kept(exc.status, time.perf_counter() - t0)
    plan = _result(model, x, Q, "global", time.perf_counter() - t0, f"{status} ({iters} iterations)", l0)
    # Never worse than the start by the NLP's own objective; with MR and time alone in it, nor in MR.
    worse = nlp.objective(x, Q, area, l0) > nlp.objective(start.gaps_mm, start.dwell_per_mm, area, phi0) + 1e-9
    if run.over_weight is None and not run.depth_weight and not run.fit_weight:
        worse = worse or plan.stats.mr_um > start.stats.mr_um + 1e-9 or plan.stats.max_over_um > 1e-6
    return kept("not better", plan.wall_s) if worse else plan

