"""Whether a process can grind the wanted depth at all: the window of forces on a plane, from the contact and
removal models (:func:`force_window`), checked before any planning (:func:`check_force`).

On a plane, parallel passes ``gap`` apart at feed ``v`` remove on average

    depth = R(h) / (v gap),   R(h) = K omega sum_i p_i(h) rho_i dA_i   [um mm^2 / s]

whatever the footprint's shape: every area element dA_i of the plane under the disc element dS_i (dA_i = dS_i /
cos(tilt)) removes K p v_rel per second, with the sliding speed v_rel = omega rho, and a pass of length L lasts
L / v.  Both R and the force F(h) = sum_i W_i max(0, h -
g_i)^beta grow with the approach h, so the window follows from h alone:

* the pad bottoms out at h = H (the pad's thickness): F(H) is the largest force the pad can carry;
* the deepest a plan can grind is with the densest passes (``gap_min``) at the slowest feed (``v_min``): a force
  whose R(h) gives less than the wanted depth there is too small;
* the least it can grind is with the widest passes (``gap_max``) at the fastest feed (``v_max``): a force whose
  R(h) gives more than wanted + over-grind there is too large.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ..errors import InputError
from ..params import ProcessParams
from .contact import DiscGrid, Plane, element_gaps, element_points, element_weights, force_exact, plane_frames


@dataclass(frozen=True)
class ForceWindow:
    """The forces [N] at which a process can grind the wanted depth on a plane.

    least_n : below it the wanted depth needs a feed under v_min even with passes gap_min apart;
    most_n : the smaller of bottom_n and the force above which even passes gap_max apart at v_max remove more
    than wanted + over-grind; bottom_n : the force at which the pad bottoms out (h = H);
    depth_range_um : (2,) the least and largest mean depth [um] a plan can remove at the given force.
    """

    least_n: float
    most_n: float
    bottom_n: float
    depth_range_um: tuple[float, float]

    def holds(self, force_n: float) -> bool:
        return self.least_n <= force_n <= self.most_n


class _PlaneModel:
    """F(h) [N] and R(h) [um mm^2 / s] of the tilted disc on a plane."""

    def __init__(self, params: ProcessParams, grid: DiscGrid):
        fr = plane_frames(params)
        self.gaps = element_gaps(fr, Plane(np.zeros(3), np.array([0.0, 0.0, 1.0])), params, grid)   # z = 0
        _, rho, _, area = element_points(fr, params, grid)
        self.weights = element_weights(area, params)
        # p_i rho_i dA_i K omega = W_i pen^beta rho_i K omega / cos(tilt) (W_i = E dS_i / H^beta; the plane's
        # area under a disc element is dA_i = dS_i / cos(tilt))
        self.rate_weights = self.weights * rho * params.preston_k * params.spindle_rad_s / float(fr.axis[2])
        self.beta = params.beta

    def force(self, h: float) -> float:
        return float(force_exact(h, self.gaps, self.weights, self.beta))

    def rate(self, h: float) -> float:
        return float(force_exact(h, self.gaps, self.rate_weights, self.beta))

    def h_at_rate(self, rate: float, h_hi: float) -> float:
        lo = float(np.min(self.gaps))
        return float(brentq(lambda h: self.rate(h) - rate, lo, h_hi, xtol=1e-12, rtol=1e-14))


def force_window(params: ProcessParams, gap_min_mm: float, gap_max_mm: float,
                 grid: DiscGrid = DiscGrid(30, 180)) -> ForceWindow:
    """The window of forces on a plane (see the module), for passes ``gap_min_mm``-``gap_max_mm`` apart and feeds
    ``[process]`` v_min_mm_s-v_max_mm_s.  least_n > most_n when no force can grind the wanted depth."""
    m = _PlaneModel(params, grid)
    H = params.pad_thickness_mm
    bottom = m.force(H)
    r_need = params.target_depth_um * params.v_min_mm_s * gap_min_mm         # at the deepest: wanted depth
    r_cap = (params.target_depth_um + params.max_over_um) * params.v_max_mm_s * gap_max_mm
    r_top = m.rate(H)
    least = m.force(m.h_at_rate(r_need, H)) if r_need < r_top else np.inf
    most = min(bottom, m.force(m.h_at_rate(r_cap, H)) if r_cap < r_top else bottom)
    h = _h_at_force(m, params.force_n, H)
    r = m.rate(h)
    depths = (r / (params.v_max_mm_s * gap_max_mm), r / (params.v_min_mm_s * gap_min_mm))
    return ForceWindow(float(least), float(most), float(bottom), (float(depths[0]), float(depths[1])))


def least_approach_mm(params: ProcessParams, gap_min_mm: float, grid: DiscGrid = DiscGrid(30, 180)) -> float:
    """The least approach h [mm] at a pose for the pad to grind the wanted depth where the tool is posed: the
    pressure there, E (h / H)^beta, must be at least the share of the plane's (E (h_0 / H)^beta at the force,
    h_0 the plane's approach) that the wanted depth is of the deepest a plan grinds on a plane (passes
    ``gap_min_mm`` apart at v_min): h_0 (target / deepest)^(1 / beta).  h_0 itself when the plane's deepest
    falls short of the wanted depth (:func:`check_force` refuses such a force)."""
    m = _PlaneModel(params, grid)
    h0 = _h_at_force(m, params.force_n, params.pad_thickness_mm)
    deepest_um = m.rate(h0) / (params.v_min_mm_s * gap_min_mm)
    share = min(params.target_depth_um / deepest_um, 1.0) if deepest_um > 0 else 1.0
    return float(h0 * share ** (1.0 / params.beta))


def _h_at_force(m: _PlaneModel, force_n: float, H: float) -> float:
    hi = H
    while m.force(hi) < force_n and hi < 1e3 * H:
        hi *= 2.0
    return float(brentq(lambda h: m.force(h) - force_n, float(np.min(m.gaps)), hi, xtol=1e-12, rtol=1e-14))


def check_force(params: ProcessParams, gap_min_mm: float, gap_max_mm: float) -> ForceWindow:
    """The force window; InputError naming ``[process] force_n`` and the window when the force is outside it (or
    naming the fields that leave no window at all)."""
    w = force_window(params, gap_min_mm, gap_max_mm)
    F = params.force_n
    feeds = f"feeds {params.v_min_mm_s:g}-{params.v_max_mm_s:g} mm/s, passes {gap_min_mm:g}-{gap_max_mm:g} mm apart"
    if w.least_n > w.most_n:
        raise InputError(f"ProcessParams.force_n = {F:g} N: no force grinds {params.target_depth_um:g} um (+ "
                         f"{params.max_over_um:g} um) with {feeds} before the pad bottoms out at {w.bottom_n:.4g} N; "
                         "lower target_depth_um or v_min_mm_s, or raise preston_k")
    window = f"valid with {feeds}: {w.least_n:.4g}-{w.most_n:.4g} N"
    if F > w.bottom_n:
        raise InputError(f"ProcessParams.force_n = {F:g} N bottoms out the pad (h above its thickness "
                         f"{params.pad_thickness_mm:g} mm on a plane above {w.bottom_n:.4g} N); {window}")
    if F < w.least_n:
        most = w.depth_range_um[1]
        most_text = f"{most:.3g} um" if most >= 0.01 else "almost nothing (< 0.01 um)"
        raise InputError(f"ProcessParams.force_n = {F:g} N is too small: it removes at most {most_text}, not the "
                         f"wanted {params.target_depth_um:g} um, even at v_min_mm_s with the passes gap_min_mm apart; "
                         f"{window}")
    if F > w.most_n:
        raise InputError(f"ProcessParams.force_n = {F:g} N is too large: it removes at least {w.depth_range_um[0]:.3g} "
                         f"um, over the wanted {params.target_depth_um:g} + {params.max_over_um:g} um, even at "
                         f"v_max_mm_s with the passes gap_max_mm apart; {window}")
    return w
