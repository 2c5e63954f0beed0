"""The removal simulator: replays an executed trajectory over a dense point cloud of the whole face with the
contact model, independent of the optimisers' discretisation.

For every contact move of the trajectory, poses are sampled every ``step_mm`` along it (position and normal
interpolated, feed direction along the move, speed from the time parameterisation with constant
acceleration); at each pose the approach h is solved from the force balance against the face mesh itself
(:func:`hubopt.model.contact.approach_many`, so partial contact at a window's edge or a rim raises the pressure as
it would on the part), and the Preston rate at every cloud point under the disc, averaged over the pose's
share of the move (:func:`hubopt.model.removal.swept_rate`, exact where the disc's rim passes a point), times the
pose's time share, adds to the depth.  The optimisers use the footprint integrated
along the feed on a plane; this replays the true poses and contact, so it can catch what they miss.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from ..geometry.cloud import FaceCloud
from ..model.contact import DiscGrid, GapSurface, Plane, ToolFrames, approach_along, approach_many
from ..model.figures import DepthStats, depth_stats
from ..model.removal import patch_reach_mm, swept_rate
from ..motion.trajectory import PoseSamples, Timing, Trajectory, contact_poses
from ..params import ProcessParams

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DepthMap:
    """Simulated depth (k,) [um] at the cloud's points, its statistics over the face, and how it was made:
    the number of poses, the range of h(F) [mm], and the poses at which the pad bottoms out (h above its
    thickness: the contact model does not hold there, and their removal is its extrapolation)."""

    cloud: FaceCloud = field(repr=False)
    depth_um: np.ndarray = field(repr=False)
    stats: DepthStats
    poses: int
    h_range_mm: tuple[float, float]
    bottomed_poses: int = 0


def _poses(traj: Trajectory, timing: Timing, step_mm: float) -> tuple[PoseSamples, np.ndarray]:
    """Pose samples of the contact moves (:class:`~hubopt.motion.trajectory.PoseSamples`) and the time [s] over
    each pose's share, exact for constant acceleration along its move (v^2 linear in the arc length)."""
    ps = contact_poses(traj, step_mm)
    return ps, ps.dwell_s(traj, timing.speed_mm_s)


def simulate(traj: Trajectory, timing: Timing, cloud: FaceCloud, params: ProcessParams,
             surface: GapSurface | None = None, step_mm: float = 0.5, grid: DiscGrid = DiscGrid(20, 90),
             h_every: int = 4, progress=None) -> DepthMap:
    """Depth at the cloud's points [um] from replaying ``traj`` with ``timing``.

    surface : what the disc presses on for h(F) (the face mesh as a :class:`~hubopt.model.contact.MeshSurface`);
        None: the tangent plane at each pose (constant h);
    step_mm : pose spacing along the trajectory; h_every : h is solved at every h_every-th pose and
        interpolated between where the two agree within ``contact.JUMP_MM``, else solved at every pose
        between (:func:`~hubopt.model.contact.approach_along`);
    progress : optional callable(k, total) for a progress bar.
    """
    if not step_mm > 0:
        raise InputError(f"simulation step = {step_mm!r} mm: expected a positive step")
    ps, dt = _poses(traj, timing, step_mm)
    P, N, L = ps.points_mm, ps.normals, ps.length_mm
    frames: list[ToolFrames] = ps.frames(params)
    if surface is None:
        h_plane = approach_many(frames[:1], Plane(P[0], N[0]), params, grid)[0] if len(P) else 0.0
        h = np.full(len(P), h_plane)
    else:
        h = approach_along(frames, surface, params, grid, h_every, what="simulation")
    depth = np.zeros(len(cloud))
    if len(P):
        # Every point that the disc can press on (patch_reach_mm from the disc centre), however far the
        # curved face puts the patch from the contact point.
        tree = cKDTree(cloud.points_mm)
        centres = np.array([f.disc_centre for f in frames])
        reach = patch_reach_mm(np.nan_to_num(h, nan=0.0), params) + 0.5 * L + 1e-6
        chunk = 2000
        for s in range(0, len(P), chunk):
            near = tree.query_ball_point(centres[s:s + chunk], reach[s:s + chunk])
            for j, ids in enumerate(near):
                if ids and np.isfinite(h[s + j]):
                    ids = np.asarray(ids)
                    depth[ids] += swept_rate(cloud.points_mm[ids], frames[s + j], h[s + j], params,
                                             L[s + j]) * dt[s + j]
            if progress is not None:
                progress(min(s + chunk, len(P)), len(P))
    stats = depth_stats(depth, params.target_depth_um, params.max_over_um, timing.contact_s)
    log.info("simulation: %d poses, %d points; MR %.2f um, RMS %.2f um, %.1f %% within tolerance, "
             "largest over-grind %.2f um", len(P), len(cloud), stats.mr_um, stats.rms_um, 100 * stats.within_tol,
             stats.max_over_um)
    hr = (float(np.nanmin(h)), float(np.nanmax(h))) if np.isfinite(h).any() else (0.0, 0.0)
    bottomed = int(np.sum(h > params.pad_thickness_mm))
    if bottomed:
        log.warning("simulation: at %d of %d poses the pad bottoms out (h up to %.1f mm, above its thickness "
                    "%.1f mm): the contact model does not hold there", bottomed, len(P), hr[1],
                    params.pad_thickness_mm)
    return DepthMap(cloud, depth, stats, len(P), hr, bottomed)
