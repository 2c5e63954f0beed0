"""After grinding: a written plan's program replayed by the verifier with its depth split by the wear clock, the
scans of the ground part measured at the verifier's points (:func:`measure_saved`), and the process model fitted
to the measurement (:func:`calibrate_saved`)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..geometry.face import Face
from ..measure.calibrate import Calibration, calibrate
from ..measure.measurement import Measurement, load_measured, measure
from ..measure.scan import load_scan
from ..verify.verifier import Verification
from .plan import Plan, load_face, verify_trajectory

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
    ``[verify]`` resolution), with the depth split by the wear clock."""
    if not Path(plan.model).is_file():
        raise InputError(f"the plan's model file {plan.model} is not there")
    _, _, face = load_face(plan.model, plan.config, scale=plan.scale, model_to_wheel=plan.model_to_wheel)
    v = verify_trajectory(plan.trajectory, face, plan.config, plan.config.plan.seed, progress, desc="replay",
                          basis_bin_s=BASIS_BIN_S)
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
    """The process model fitted to the measured depth (k,) [um] at the replay's points."""
    v = replay.verification
    return calibrate(v.basis, depth_um, v.points.points_mm, v.points.area_mm2, replay.plan.config.process, fit)
