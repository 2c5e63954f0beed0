"""After grinding: a written plan's program replayed by the verifier with its depth split by the wear clock, the
scans of the ground part measured at the verifier's points (:func:`measure_saved`), the process model fitted
to the measurement (:func:`calibrate_saved`), and a corrective plan for what the measurement still lacks
(:func:`rework`)."""
from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..geometry.face import Face
from ..measure.calibrate import Calibration, calibrate
from ..measure.measurement import Measurement, load_measured, measure
from ..measure.prior import Prior
from ..measure.scan import load_scan
from ..model.contact import Plane, plane_frames, solve_contact
from ..model.figures import BELOW_TOL_UM
from ..model.removal import footprint
from ..params import ProcessParams
from ..planning.profiles import cross_profile
from ..verify.verifier import Verification
from .config import Config
from .outcome import Outcome, plan_and_verify
from .plan import Plan, load_face, verify_trajectory

log = logging.getLogger(__name__)

BASIS_BIN_S = 2.0
"""Width of the wear clock's bins in the replay for calibration [s]."""


@dataclass(frozen=True)
class Replay:
    """A plan's program replayed by the verifier on its model: the face and the verification (with its
    :class:`~hubopt.verify.verifier.RemovalBasis`)."""

    plan: Plan
    face: Face
    verification: Verification


def replay_saved(plan: Plan, progress: bool = False) -> Replay:
    """The verifier's replay of a plan read back from its file, at the plan's own points (its seed and
    ``[verify]`` resolution), with the depth split by the wear clock (a rework's depth counts the depth its face
    had before; its basis is the program's removal alone)."""
    if not Path(plan.model).is_file():
        raise InputError(f"the plan's model file {plan.model} is not there")
    _, _, face = load_face(plan.model, plan.config, scale=plan.scale, model_to_wheel=plan.model_to_wheel)
    v = verify_trajectory(plan.trajectory, face, plan.config, plan.config.plan.seed, progress, desc="replay",
                          basis_bin_s=BASIS_BIN_S, prior=plan.prior)
    return Replay(plan, face, v)


def measure_saved(replay: Replay, after: str | Path, before: str | Path | None = None, scale: float = 1.0,
                  before_scale: float | None = None) -> Measurement:
    """The removal that the scan ``after`` (and ``before``, when given; else the CAD model is the reference)
    shows at the replay's points, against its verified prediction."""
    cfg = replay.plan.config
    seed = cfg.plan.seed
    after_scan = load_scan(after, scale, cfg.measure, seed)
    before_scan = None if before is None else load_scan(before, scale if before_scale is None else before_scale,
                                                        cfg.measure, seed)
    v = replay.verification
    return measure(v.points.points_mm, v.points.area_mm2, v.depth_um, replay.face.part_mesh, cfg.process,
                   after_scan, before_scan, cfg.measure, seed)


def measured_depth(replay: Replay, measured: str | Path, scale: float = 1.0) -> np.ndarray:
    """The measured depth (k,) [um] at the replay's points: from the folder that ``hubopt measure`` wrote (its
    points must be the replay's), or measured here from an after scan."""
    measured = Path(measured)
    if measured.is_dir():
        data = load_measured(measured)
        pts = replay.verification.points.points_mm
        if data["points_mm"].shape != pts.shape or not np.allclose(data["points_mm"], pts, atol=1e-6):
            raise InputError(f"{measured}: its points are not this plan's (measured from another plan, or the plan's "
                             "[verify] table or seed changed); measure the scan again against this plan")
        return data["depth_um"]
    return measure_saved(replay, measured, scale=scale).depth_um


def calibrate_saved(replay: Replay, depth_um: np.ndarray,
                    fit: tuple[str, ...] = ("preston_k", "wear_per_s", "landing_rise_s")) -> Calibration:
    """The process model fitted to the measured depth (k,) [um] at the replay's points (of a rework, less the
    depth its face had before: the fit is of the program's removal)."""
    v = replay.verification
    if replay.plan.prior is not None:
        depth_um = depth_um - replay.plan.prior.at(v.points.points_mm)
    return calibrate(v.basis, depth_um, v.points.points_mm, v.points.area_mm2, replay.plan.config.process, fit)


def measured_prior(plan: Plan, measured: str | Path, scale: float = 1.0, progress: bool = False) -> Prior:
    """The measured removal of a ground part as a :class:`~hubopt.measure.prior.Prior`: from the folder that
    ``hubopt measure`` wrote (its points in the plan's wheel frame), or measured here from an after scan of the
    plan's part (``scale``: the scan's units to mm)."""
    measured = Path(measured)
    if measured.is_dir():
        data = load_measured(measured)
        return Prior(data["points_mm"], data["depth_um"])
    m = measure_saved(replay_saved(plan, progress), measured, scale=scale)
    return Prior(m.points_mm, m.depth_um)


def rework(plan: Plan, prior: Prior, config: Config | None = None, progress: bool = False) -> Outcome:
    """A corrective plan for the part of ``plan`` whose face already has the ``prior`` depth (a measurement):
    planned, predicted and verified as :func:`~hubopt.pipeline.outcome.plan_and_verify` does a fresh one, on
    the plan's model, scale and frame, with what the prior leaves short of the wanted depth as the target that
    varies over the face (nothing where it is at or above wanted; sub-regions with no point short by more
    than the tolerance get no passes), and the limit at every point what it leaves below wanted + over-grind.
    The verified figures are of prior + rework.  config : the configuration (None: the plan's; e.g. the one
    that ``hubopt calibrate`` wrote)."""
    if not Path(plan.model).is_file():
        raise InputError(f"the plan's model file {plan.model} is not there")
    config = rework_config(plan.config if config is None else config)
    return plan_and_verify(plan.model, config, scale=plan.scale, model_to_wheel=plan.model_to_wheel, prior=prior,
                           progress=progress)


def pass_peak_um(params: ProcessParams, feed_mm_s: float) -> float:
    """The deepest point [um] of one pass at ``feed_mm_s`` on a plane (its cross profile's peak)."""
    contact = solve_contact(plane_frames(params), Plane(np.zeros(3), np.array([0.0, 0.0, 1.0])), params)
    _, P = cross_profile(footprint(contact, params, 0.25))
    return float(P.max()) / feed_mm_s


def rework_config(config: Config) -> Config:
    """The configuration of a rework: its force lowered (never raised) to the one at which one pass at
    ``[process] v_max_mm_s`` grinds at most half the tolerance below wanted (``BELOW_TOL_UM`` / 2) on a plane
    (:func:`pass_peak_um`, by bisection in log force), so that a pass can cross a spot that is already at wanted
    and leave it within tolerance."""
    p = config.process
    want = BELOW_TOL_UM / 2
    if pass_peak_um(p, p.v_max_mm_s) <= want:
        return config
    lo, hi = np.log(p.force_n) - np.log(1e3), np.log(p.force_n)
    for _ in range(14):                                     # the force to 0.05 %
        mid = 0.5 * (lo + hi)
        if pass_peak_um(replace(p, force_n=float(np.exp(mid))), p.v_max_mm_s) > want:
            hi = mid
        else:
            lo = mid
    force = float(np.exp(lo))
    log.info("rework: force %.4g N -> %.4g N, at which one pass at %g mm/s grinds at most %g um on a plane",
             p.force_n, force, p.v_max_mm_s, want)
    return replace(config, process=replace(p, force_n=force))
