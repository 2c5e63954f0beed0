"""Calibration: the process model fitted to a measured depth map over the executed program, by least squares
with CasADi and Ipopt.

The verifier's replay of the program gives the depth split by the paper's wear clock
(:class:`~hubopt.verify.verifier.RemovalBasis`): with a Preston coefficient K, a wear rate a [1/s] and a rise
time tau [s] of the force at touch-down, the depth at the face points is d(K, a, tau) = K (M + tau B) exp(-a t).
The fit minimises the area-weighted squared difference from the measured depth over the points the program
touches.  Parameters the data do not carry are held at zero and reported so: the wear rate needs a wear clock
that spans at least ``MIN_CLOCK_SPAN_S`` (paper changes far enough apart), the rise time needs touch-downs.  One
round of trimming drops the points whose residual is over 5 robust standard deviations (scan artefacts) and fits
again.  The 95 % intervals come from a cluster-robust (sandwich) covariance at the optimum over square blocks of
the face ``BLOCK_MM`` wide: the residuals may be correlated within a block (a model error or a scanner's
systematic error is), not between blocks; where they are correlated farther, the intervals are too narrow.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ..errors import IPOPT_SOLVED, InputError, SolveError
from ..model import dynamics as dyn
from ..params import ProcessParams
from ..verify.verifier import RemovalBasis

log = logging.getLogger(__name__)

MIN_CLOCK_SPAN_S = 10.0
"""Least span of the wear clock over the measured points for the wear rate to be fitted [s]."""

BLOCK_MM = 10.0
"""Side of the square blocks of the face within which the confidence intervals allow the errors to be
correlated [mm]."""

Z95 = 1.959964
"""The two-sided 95 % quantile of the normal distribution."""


@dataclass(frozen=True)
class Calibration:
    """The fitted process coefficients.

    preston_k [um/(MPa mm)], wear_per_s [1/s], landing_rise_s [s] with their 95 % intervals (``*_ci``: (lo, hi);
    None for a coefficient not fitted); fitted : the names fitted; fit_rms_um : RMS residual after the fit;
    plan_rms_um : RMS residual with the plan's own coefficients; points : points in the fit; trimmed : points
    dropped as outliers; status : Ipopt's return status.
    """

    preston_k: float
    preston_k_ci: tuple[float, float]
    wear_per_s: float
    wear_per_s_ci: tuple[float, float] | None
    landing_rise_s: float
    landing_rise_s_ci: tuple[float, float] | None
    fitted: tuple[str, ...]
    fit_rms_um: float
    plan_rms_um: float
    points: int
    trimmed: int
    status: str

    def to_dict(self) -> dict:
        return {"preston_k": self.preston_k, "preston_k_ci": list(self.preston_k_ci), "wear_per_s": self.wear_per_s,
                "wear_per_s_ci": None if self.wear_per_s_ci is None else list(self.wear_per_s_ci),
                "landing_rise_s": self.landing_rise_s,
                "landing_rise_s_ci": None if self.landing_rise_s_ci is None else list(self.landing_rise_s_ci),
                "fitted": list(self.fitted), "fit_rms_um": self.fit_rms_um, "plan_rms_um": self.plan_rms_um,
                "points": self.points, "trimmed": self.trimmed, "status": self.status}

    def process(self, base: ProcessParams) -> ProcessParams:
        """``base`` with the fitted coefficients."""
        import dataclasses
        return dataclasses.replace(base, preston_k=self.preston_k, wear_per_s=self.wear_per_s,
                                   landing_rise_s=self.landing_rise_s)


class _Fit:
    """The least-squares NLP in scaled unknowns x = (K / K0, a * T, tau / T_r), built once per data set."""

    def __init__(self, M: sp.csr_matrix, B: sp.csr_matrix, clock_s: np.ndarray, k0: float, span_s: float,
                 rise_scale_s: float):
        self.scale = np.array([k0, 1.0 / span_s, rise_scale_s])
        x = ca.MX.sym("x", 3)
        self.m = ca.MX.sym("m", M.shape[0])
        self.w = ca.MX.sym("w", M.shape[0])
        e = ca.exp(-(x[1] * self.scale[1]) * ca.DM(clock_s))
        model = (x[0] * self.scale[0]) * (ca.mtimes(_dm(M), e) + (x[2] * self.scale[2]) * ca.mtimes(_dm(B), e))
        r = model - self.m
        f = ca.sum1(self.w * r ** 2) / M.shape[0]
        self.depth = ca.Function("depth", [x], [model])
        self.jac = ca.Function("depth_jacobian", [x], [ca.jacobian(model, x)])
        self.solver = ca.nlpsol("calibrate", "ipopt", {"x": x, "f": f, "p": ca.vertcat(self.m, self.w)},
                                {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                                 "ipopt.tol": 1e-10, "ipopt.max_iter": 200})

    def solve(self, measured: np.ndarray, weights: np.ndarray, free: np.ndarray, x0: np.ndarray
              ) -> tuple[np.ndarray, str]:
        lbx = np.zeros(3)
        ubx = np.where(free, np.inf, 0.0)
        sol = self.solver(x0=np.where(free, x0, 0.0), lbx=lbx, ubx=ubx, p=np.concatenate([measured, weights]))
        status = self.solver.stats()["return_status"]
        # Ipopt keeps its bounds to its tolerance (a coefficient of 0 may come back as -1e-8): held at them.
        return np.clip(np.asarray(sol["x"]).ravel(), lbx, ubx), status


def _dm(A: sp.spmatrix) -> ca.DM:
    A = sp.csc_matrix(A)
    A.sort_indices()
    return ca.DM(ca.Sparsity(A.shape[0], A.shape[1], A.indptr.tolist(), A.indices.tolist()), A.data)


def calibrate(basis: RemovalBasis, measured_um: np.ndarray, points_mm: np.ndarray, area_mm2: np.ndarray,
              process: ProcessParams, fit: tuple[str, ...] = ("preston_k", "wear_per_s", "landing_rise_s")
              ) -> Calibration:
    """Fit the coefficients named in ``fit`` (the Preston coefficient always) to the measured depth (k,) [um]
    (nan: not measured) at the basis's points (k, 3) [mm], weighted by their areas (k,) [mm^2]; see the
    module."""
    measured_um = np.asarray(measured_um, float)
    moves, holds = basis.moves.tocsr(), basis.holds.tocsr()
    touched = np.asarray(moves.sum(axis=1)).ravel() > 0
    use = np.isfinite(measured_um) & touched
    if use.sum() < 10:
        raise InputError(f"only {int(use.sum())} measured points lie where the program grinds: nothing to calibrate on")
    rows = np.flatnonzero(use)
    M, B = moves[rows], holds[rows]
    # The wear clock's span over the points used (where the moves remove something).
    cols = np.flatnonzero(np.asarray(M.sum(axis=0)).ravel() > 0)
    span = float(np.ptp(basis.clock_s[cols])) if len(cols) else 0.0
    free = np.array([True, "wear_per_s" in fit and span >= MIN_CLOCK_SPAN_S,
                     "landing_rise_s" in fit and B.nnz > 0])
    fitted = tuple(name for name, f in zip(("preston_k", "wear_per_s", "landing_rise_s"), free) if f)
    k0 = process.preston_k
    problem = _Fit(M, B, basis.clock_s, k0, max(span, 1.0), 1.0)
    m, w = measured_um[rows], np.asarray(area_mm2, float)[rows]
    w = w / w.mean()
    x0 = np.array([1.0, 0.1, 0.1])
    x, status = problem.solve(m, w, free, x0)
    keep = np.ones(len(rows), bool)
    r = np.asarray(problem.depth(x)).ravel() - m
    mad = 1.4826 * np.median(np.abs(r - np.median(r)))
    out = np.abs(r - np.median(r)) > 5.0 * max(mad, 1e-9)
    if out.any():
        keep = ~out
        wk = np.where(keep, w, 0.0)
        x, status = problem.solve(m, wk, free, x)
    if status not in IPOPT_SOLVED:
        raise SolveError("the calibration's least-squares fit did not converge", status, x * problem.scale)
    r = (np.asarray(problem.depth(x)).ravel() - m)[keep]
    wk = w[keep]
    fit_rms = float(np.sqrt(np.average(r ** 2, weights=wk)))
    plan_x = np.array([1.0, process.wear_per_s / problem.scale[1], process.landing_rise_s / problem.scale[2]])
    r_plan = (np.asarray(problem.depth(plan_x)).ravel() - m)[keep]
    plan_rms = float(np.sqrt(np.average(r_plan ** 2, weights=wk)))
    # Covariance of the free unknowns: the sandwich (J'WJ)^-1 (sum_c g_c g_c') (J'WJ)^-1 over square blocks of the
    # face BLOCK_MM wide (g_c = sum over the block's points of w r J), robust to errors correlated within a block.
    J = np.asarray(problem.jac(x))[keep][:, free]
    xy = np.asarray(points_mm, float)[rows][keep, :2]
    block = np.unique(np.floor(xy / BLOCK_MM).astype(np.int64), axis=0, return_inverse=True)[1].ravel()
    g = np.zeros((int(block.max()) + 1, J.shape[1]))
    np.add.at(g, block, (wk * r)[:, None] * J)
    try:
        bread = np.linalg.inv(J.T @ (wk[:, None] * J))
        cov = bread @ (g.T @ g) @ bread
    except np.linalg.LinAlgError:
        cov = np.full((int(free.sum()),) * 2, np.inf)
    half = Z95 * np.sqrt(np.maximum(np.diag(cov), 0.0))
    value = x * problem.scale
    if not free[2] and dyn.rises_moving(process):
        # touch-downs that met the face moving: the basis's moves hold their rise at the process's tau (their
        # depth is not linear in it), so it is kept, not fitted
        value[2] = process.landing_rise_s
    ci: list[tuple[float, float] | None] = [None, None, None]
    for j, i in enumerate(np.flatnonzero(free)):
        ci[i] = (float(value[i] - half[j] * problem.scale[i]), float(value[i] + half[j] * problem.scale[i]))
    out_ = Calibration(float(value[0]), ci[0], float(value[1]), ci[1], float(value[2]), ci[2], fitted, fit_rms,
                       plan_rms, int(keep.sum()), int((~keep).sum()), status)
    log.info("calibrated: K = %.5g [%.5g, %.5g], wear %.3g /s, rise %.3g s; residual %.2f um (plan's %.2f um)",
             out_.preston_k, *out_.preston_k_ci, out_.wear_per_s, out_.landing_rise_s, fit_rms, plan_rms)
    return out_
