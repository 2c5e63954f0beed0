"""A straight pass over a flat strip: the small, exactly known case used by tests, benchmarks and notebooks."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..model.contact import DiscGrid, Plane, ToolFrames, solve_contact
from ..model.removal import path_frames, removal_matrix
from ..params import ProcessParams


@dataclass(frozen=True)
class StripCase:
    """n path points along +x on the plane z = 0 and m workpiece points on a grid around them.

    Attributes
    ----------
    path_mm : (n, 3) float [mm]      path points, spaced ds
    points_mm : (m, 3) float [mm]    workpiece points
    frames : list of n ToolFrames
    h_mm : float [mm]                the approach under the force (the same on a plane)
    w : (n, m) sparse [um/s]         removal-rate matrix
    """

    path_mm: np.ndarray
    points_mm: np.ndarray
    frames: list[ToolFrames]
    h_mm: float
    w: sp.csr_matrix


def strip_case(params: ProcessParams, n: int, spacing_mm: float = 1.0, half_width_mm: float = 5.0,
               margin_mm: float = 0.0, grid: DiscGrid = DiscGrid()) -> StripCase:
    """A straight path of n points and workpiece points on a square grid of ``spacing_mm`` over the strip
    |y| <= half_width, x in [-margin, (n - 1) ds + margin] (defaults: about 11 n points).

    Keep the spacing at or below ds: sparser points leave the dwell between them free to oscillate.
    """
    ds = params.ds_mm
    path = np.column_stack([np.arange(n) * ds, np.zeros(n), np.zeros(n)])
    z = np.array([0.0, 0.0, 1.0])
    frames = path_frames(path, np.tile(z, (n, 1)), params)
    h = solve_contact(frames[0], Plane(np.zeros(3), z), params, grid).h_mm
    spacing = spacing_mm
    xs = np.arange(-margin_mm, (n - 1) * ds + margin_mm + 1e-9, spacing)
    ys = np.arange(-half_width_mm, half_width_mm + 1e-9, spacing)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    return StripCase(path, pts, frames, h, removal_matrix(frames, np.full(n, h), pts, params))
