"""The project's exceptions.

Every failure that a user can act on raises one of these, with a message that names what was found and
what would be valid.  Solver failures carry the solver's status and its last iterate, so that a silently bad
plan is never returned.
"""
from __future__ import annotations

import numpy as np

IPOPT_SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
"""Ipopt's return statuses that count as solved."""


class InputError(ValueError):
    """Bad input: a field, file or value that hubopt cannot use (the message says which and why)."""


class InfeasibleTarget(ValueError):
    """A wanted depth that no dwell time within the feed and acceleration limits can reach.

    Attributes
    ----------
    points : (k,) int
        Indices of the workpiece points where the limits are broken.
    least_depth_um : (k,) float [um]
        The least depth that the limits allow at those points.
    """

    def __init__(self, message: str, points: np.ndarray, least_depth_um: np.ndarray):
        super().__init__(message)
        self.points = np.asarray(points)
        self.least_depth_um = np.asarray(least_depth_um)


class SolveError(RuntimeError):
    """A numerical solver did not converge.

    Attributes
    ----------
    status : str
        The solver's own return status (e.g. Ipopt's ``return_status``).
    last_iterate : ndarray or None
        The solver's last iterate, for diagnosis.
    """

    def __init__(self, message: str, status: str, last_iterate: np.ndarray | None = None):
        super().__init__(f"{message} (solver status: {status})")
        self.status = status
        self.last_iterate = None if last_iterate is None else np.asarray(last_iterate)
