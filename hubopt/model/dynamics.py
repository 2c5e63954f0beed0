"""What changes with time during grinding: the paper's wear and the force's rise at touch-down.

* **Paper wear**: the Preston coefficient of a paper that has ground for t seconds since it was changed is
  K(t) = K exp(-rate t) (``[process] wear_per_s``); the paper is changed at the start of every sub-region, at
  the first touch-down after every ``paper_change_s`` of grinding, or never (``paper_change``).  The wear clock
  counts contact time only (air moves do not wear the paper).
* **Landing transient**: at every touch-down (the first waypoint of a contact run) the force rises as
  F(t) = F (1 - exp(-t / tau)) (``landing_rise_s`` = tau).  With ``touch_down = "hold"`` the tool holds still
  until the force reaches ``SETTLED`` of F (t = 3.0 tau), as a force controller's press-start instruction does;
  then it moves on at the set force.  The depth ground during the hold is tau times the integral over u = t / tau
  in [0, U] of the stationary removal rate at the force F (1 - exp(-u)): for a given pose it is linear in tau,
  which is what makes tau a parameter that a least-squares fit of measured depth can recover.  With
  ``touch_down = "moving"`` the tool meets the face already moving at the run's first feed: there is no hold,
  and a pose t seconds of contact after its run's touch-down presses with F (1 - exp(-t / tau))
  (:func:`rise_share`), so no spot is ground and the run's first few tau of feed grind less.
"""
from __future__ import annotations

import numpy as np

from ..params import ProcessParams

SETTLED = 0.95
"""Share of the set force at which a touch-down's hold ends."""

HOLD_U = float(-np.log(1.0 - SETTLED))
"""Length of the hold in rise times, -ln(1 - SETTLED) (3.0)."""


def wear_factor(clock_s: np.ndarray, params: ProcessParams) -> np.ndarray:
    """K(t) / K (same shape as ``clock_s``) for grinding times ``clock_s`` [s] since the last paper change."""
    return np.exp(-params.wear_per_s * np.asarray(clock_s, float))


RISEN_U = float(-np.log(1e-3))
"""Rise times after which a moving touch-down's force is taken as the set force (99.9 % of it, 6.9 tau)."""


def holds(params: ProcessParams) -> bool:
    """Whether every touch-down holds still while the force rises (a landing transient, ``touch_down = "hold"``)."""
    return params.landing_rise_s > 0 and params.touch_down == "hold"


def rises_moving(params: ProcessParams) -> bool:
    """Whether the force rises while the tool moves on (a landing transient, ``touch_down = "moving"``)."""
    return params.landing_rise_s > 0 and params.touch_down == "moving"


def hold_s(params: ProcessParams) -> float:
    """Duration of every touch-down's hold [s] (0 without a hold)."""
    return HOLD_U * params.landing_rise_s if holds(params) else 0.0


def rise_share(since_s: np.ndarray, params: ProcessParams) -> np.ndarray:
    """F(t) / F (same shape as ``since_s``) at ``since_s`` [s] of contact after a moving touch-down; 1 where
    the force has risen (past ``RISEN_U`` rise times) or with no moving touch-down."""
    t = np.asarray(since_s, float)
    if not rises_moving(params):
        return np.ones_like(t)
    u = t / params.landing_rise_s
    return np.where(u >= RISEN_U, 1.0, -np.expm1(-np.maximum(u, 0.0)))


def hold_quadrature(nodes: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes of the hold: force shares F(t)/F (nodes,) and weights (nodes,) in rise times, so that
    the depth of a hold is tau * sum_j weight_j * rate(share_j F)."""
    x, w = np.polynomial.legendre.leggauss(int(nodes))
    u = 0.5 * HOLD_U * (x + 1.0)
    return 1.0 - np.exp(-u), 0.5 * HOLD_U * w


def wear_clock(step_s: np.ndarray, step_run: np.ndarray, run_cell: np.ndarray, params: ProcessParams,
               run_hold_s: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The wear clock: grinding time since the last paper change [s] at the middle of every contact step and at
    the start of every touch-down's hold.

    step_s (m,) [s]: the duration of each contact step, in program order; step_run (m,) int: its contact run
    (non-decreasing); run_cell (r,) int: the sub-region of each run; run_hold_s (r,) [s]: each run's hold at
    touch-down (None: none).  Returns (clock at each step's middle (m,), clock at each run's touch-down (r,)).
    """
    step_s = np.asarray(step_s, float)
    step_run = np.asarray(step_run, int)
    run_cell = np.asarray(run_cell)
    r = len(run_cell)
    hold = np.zeros(r) if run_hold_s is None else np.asarray(run_hold_s, float)
    run_s = hold + np.bincount(step_run, weights=step_s, minlength=r)[:r]
    start = np.zeros(r)
    clock = 0.0
    for k in range(r):
        if k > 0:
            if params.paper_change == "sub-region" and run_cell[k] != run_cell[k - 1]:
                clock = 0.0
            elif params.paper_change == "interval" and clock >= params.paper_change_s:
                clock = 0.0
        start[k] = clock
        clock += run_s[k]
    # Within a run: its start, its hold, then the steps one after another.
    mid = start[step_run] + hold[step_run] + contact_since_touch_down(step_s, step_run)
    return mid, start


def contact_since_touch_down(step_s: np.ndarray, step_run: np.ndarray) -> np.ndarray:
    """Contact time [s] (m,) from each step's run's touch-down to the step's middle (its hold not counted).

    step_s (m,) [s]: the duration of each contact step, in program order; step_run (m,) int: its contact run
    (non-decreasing)."""
    step_s = np.asarray(step_s, float)
    step_run = np.asarray(step_run, int)
    within = np.cumsum(step_s) - step_s
    first = np.searchsorted(step_run, step_run)                   # each step's run's first step
    return within - within[first] + 0.5 * step_s
