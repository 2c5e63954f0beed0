"""The feed limit every planner holds besides ``[process]`` v_min_mm_s and v_max_mm_s: the paper's acceleration
limit along a path in its polynomial form on the dwells."""
from __future__ import annotations

import casadi as ca
import numpy as np


def acceleration(dwell_s: np.ndarray, ds_mm: float) -> np.ndarray:
    """The paper's finite-difference feed acceleration (n,) [mm/s^2] of a dwell sequence (n,) [s]."""
    dt = np.asarray(dwell_s, float)
    a = np.zeros_like(dt)
    if dt.size < 2:
        return a
    a[1:-1] = (dt[:-2] - dt[2:]) * ds_mm / (2 * dt[1:-1] ** 3)
    a[0] = (dt[0] - dt[1]) * ds_mm / dt[0] ** 3
    a[-1] = (dt[-2] - dt[-1]) * ds_mm / dt[-1] ** 3
    return a


def accel_limit_parts(dt, ds, a_max: float):
    """(difference term, allowance) of the polynomial acceleration limit |d| <= allow, numpy or CasADi.

    dt : (n,) dwells [s]; ds : point spacing [mm] (a number or a CasADi expression); a_max [mm/s^2].
    """
    n = dt.shape[0]
    if n < 2:
        return None, None
    if isinstance(dt, (ca.MX, ca.SX)):
        cat = ca.vertcat
    else:
        def cat(*xs):
            return np.concatenate([np.atleast_1d(x) for x in xs])
    diff = cat(dt[0] - dt[1], dt[0:n - 2] - dt[2:n], dt[n - 2] - dt[n - 1]) * ds
    allow = cat(a_max * dt[0] ** 3, 2 * a_max * dt[1:n - 1] ** 3, a_max * dt[n - 1] ** 3)
    return diff, allow
