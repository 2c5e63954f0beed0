"""The verifier's judgement of a plan (:mod:`hubopt.verify.verifier`), beside the planner's own prediction
(:mod:`hubopt.verify.simulate`): one call for a plan just made (:func:`verify_planned`) and one for a plan
read back from its folder (:func:`verify_saved`)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..geometry.face import Face
from ..geometry.passes import SurfaceLifter
from ..verify.simulate import DepthMap
from ..verify.verifier import Verification
from .plan import Plan, load_face, verify_trajectory
from .reach import Reach, reach_map

WHAT_IS_NOT_MODELLED = (
    "the force loop's dynamics beyond the rise at touch-down of [process] landing_rise_s (the set force is taken at "
    "every other pose)",
    "paper wear beyond the law of [process] wear_per_s (the Preston coefficient falls only as that law says)",
    "the disc's and the pad's deformation beyond the Winkler pad model, and heat",
    "the robot's path and speed errors (the program's poses and speeds are taken as executed)")
"""What the verifier does not model: its figures are a simulation, not a measurement."""


@dataclass(frozen=True)
class Verified:
    """The verifier's result and its comparison with the planner's prediction.

    verification : the verifier's depth and figures; planner_um (k,) [um] or None : the planner's own simulated
    depth at the verifier's points (linear between its points, nearest beyond); planner_vs_verifier_rms_um,
    planner_minus_verifier_mean_um : their RMS and mean difference [um] (None without a prediction).
    """

    verification: Verification
    planner_um: np.ndarray | None = field(default=None, repr=False)
    planner_vs_verifier_rms_um: float | None = None
    planner_minus_verifier_mean_um: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """The figures as written to ``verify.json``."""
        out = self.verification.to_dict()
        out.update({"planner_vs_verifier_rms_um": self.planner_vs_verifier_rms_um,
                    "planner_minus_verifier_mean_um": self.planner_minus_verifier_mean_um,
                    "not_modelled": list(WHAT_IS_NOT_MODELLED)})
        return out


def verify_face(plan: Plan, face: Face, progress: bool = False, reach: Reach | None = None) -> Verification:
    """The verifier's replay of ``plan``'s program on the part of ``face``, at the points drawn with the
    plan's seed and the resolution of its ``[verify]`` table, with the tool's collisions counted and the
    figures over the reachable face (``reach``: the map, made here when not given); a rework's figures count
    the depth its face had before (``plan.prior``)."""
    if reach is None:
        reach = reach_map(face, SurfaceLifter(face.mesh), plan.config)
    return verify_trajectory(plan.trajectory, face, plan.config, plan.config.plan.seed, progress, reach=reach,
                             prior=plan.prior)


def compare(verification: Verification, depth_map: DepthMap | None) -> Verified:
    """The verifier's result with the planner's simulated depth at its points and their differences."""
    if depth_map is None:
        return Verified(verification)
    from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator
    xy = depth_map.cloud.points_mm[:, :2]
    at = verification.points.points_mm[:, :2]
    planner = LinearNDInterpolator(xy, depth_map.depth_um)(at)
    bad = ~np.isfinite(planner)
    if bad.any():
        planner[bad] = NearestNDInterpolator(xy, depth_map.depth_um)(at[bad])
    diff = planner - verification.depth_um
    w = verification.points.area_mm2
    return Verified(verification, planner, float(np.sqrt(np.average(diff ** 2, weights=w))),
                    float(np.average(diff, weights=w)))


def verify_planned(planned, depth_map: DepthMap | None = None, progress: bool = False) -> Verified:
    """Verify a plan just made (:class:`~hubopt.pipeline.plan.Planned`) and compare it with the planner's
    simulated ``depth_map``."""
    return compare(verify_face(planned.plan, planned.face, progress, planned.reach), depth_map)


def verify_saved(plan: Plan, progress: bool = False) -> tuple[Face, Verified]:
    """Verify a plan read back from its file: its model is loaded again as the plan says (file, scale, frame)
    and its face selected by the plan's own config."""
    _, _, face = load_face(plan.model, plan.config, scale=plan.scale, model_to_wheel=plan.model_to_wheel)
    return face, Verified(verify_face(plan, face, progress))
