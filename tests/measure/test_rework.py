"""Rework: a corrective plan for what a measured part still lacks of the wanted depth.

The ground part is simulated: a plate with an off-centre hole planned with the feed refinement, its verified
depth taken as the measurement, 25 % short on the half x > 0 (the Preston coefficient 25 % low there); the
rework is planned through the command line from a measurement folder and judged by the verifier on measured +
rework."""
from __future__ import annotations

import dataclasses
import json
import tomllib

import numpy as np
import pytest

from hubopt.batch.example import SMALL_CONFIG
from hubopt.cli import main
from hubopt.errors import InputError
from hubopt.io.export import load_plan, save_plan
from hubopt.measure.prior import Prior
from hubopt.model.figures import BELOW_TOL_UM, depth_stats
from hubopt.pipeline.config import Config
from hubopt.pipeline.measurement import pass_peak_um, rework_config
from hubopt.pipeline.outcome import plan_and_verify
from hubopt.pipeline.verification import verify_saved

from .test_measure import _part

SHORT = 0.75
"""The measured share of the verified depth on the half x > 0."""


def _config() -> Config:
    text = SMALL_CONFIG.replace("tighten_rounds = 0", "tighten_rounds = 2").replace('refine = "off"', 'refine = "face"')
    return Config.from_dict(tomllib.loads(text)["config"])


def _measured_folder(folder, points, depth):
    folder.mkdir()
    np.savez_compressed(folder / "measured.npz", points_mm=points, area_mm2=np.ones(len(points)), depth_um=depth,
                        count=np.ones(len(points), int), predicted_um=depth)
    return folder


@pytest.fixture(scope="module")
def reworked(tmp_path_factory):
    cfg = _config()
    folder = tmp_path_factory.mktemp("rework")
    _part().export(folder / "plate.stl")
    first = plan_and_verify(folder / "plate.stl", cfg, axis=(0.0, 0.0, 1.0))
    plan_dir = folder / "plan"
    plan_dir.mkdir()
    save_plan(first.planned.plan, plan_dir / "plan.json")
    v = first.verified.verification
    pts = v.points.points_mm
    measured = np.where(pts[:, 0] > 0, SHORT, 1.0) * v.depth_um
    measured[::97] = np.nan                              # points the scan did not see
    m_dir = _measured_folder(folder / "measured", pts, measured)
    out = folder / "rework"
    status = main(["--quiet", "rework", str(plan_dir), str(m_dir), "--out", str(out)])
    prior = Prior(pts, measured)
    return cfg, status, out, prior, v, first.figures["grinding_s"]


def test_rework_fills_what_the_measurement_lacks_and_over_grinds_nothing_new(reworked):
    cfg, status, out, prior, first, first_grinding_s = reworked
    p = cfg.process
    summary = json.loads((out / "summary.json").read_text())
    verified = json.loads((out / "verify.json").read_text())
    pre = prior.at(first.points.points_mm)
    before = depth_stats(pre, p.target_depth_um, p.max_over_um, weights=first.points.area_mm2)
    already_over = int(np.sum(pre > p.target_depth_um + p.max_over_um + 1e-9))
    assert before.within_tol < 0.6
    assert verified["within_tol"] > before.within_tol + 0.25
    assert verified["over_points"] <= already_over
    # The gate judges the program's own over-grind: the points over before, and what it adds.
    assert verified["over_points_before"] == already_over
    assert verified["over_points_new"] == 0 and verified["max_new_over_um"] == 0.0
    assert verified["max_deepened_over_um"] <= cfg.plan.verify_guard_um
    assert verified["max_over_um"] <= before.max_over_um + 1e-6
    assert summary["rework_of"]["short_points"] > 0
    assert 0 < summary["grinding_s"] < 0.5 * first_grinding_s          # it grinds what is missing, not the face again
    assert status == (0 if summary["gate"]["passed"] else 3)
    assert (out / "program.mod").is_file() or any(out.glob("*.script"))


def test_rework_grinds_what_is_short_and_leaves_what_is_done(reworked):
    cfg, _, out, prior, _, _ = reworked
    p = cfg.process
    plan = load_plan(out / "plan.json")
    _, v = verify_saved(plan)
    pts = v.verification.points.points_mm
    pre = prior.at(pts)
    own = v.verification.depth_um - pre
    done = pre >= p.target_depth_um
    short = pre < p.target_depth_um - BELOW_TOL_UM
    past = pre > p.target_depth_um + p.max_over_um - cfg.plan.refine_over_margin_um
    assert done.sum() > 50 and short.sum() > 50
    assert own.min() > -1e-4                                   # the plan file keeps depths to 0.1 nm
    assert own[done].mean() < BELOW_TOL_UM / 2 < own[short].mean()
    assert own[past].max(initial=0.0) <= 0.5                   # a point past the limit is not touched
    # what is missing is filled: the short points' mean shortfall falls to under half
    assert np.mean(p.target_depth_um - (pre + own)[short]) < 0.5 * np.mean(p.target_depth_um - pre[short])


def test_a_rework_plan_keeps_its_prior_and_verifies_again_the_same(reworked, tmp_path):
    _, _, out, prior, _, _ = reworked
    plan = load_plan(out / "plan.json")
    assert plan.prior is not None
    assert np.abs(plan.prior.depth_um - prior.depth_um).max() < 1e-3
    assert np.abs(plan.prior.at(prior.points_mm[:50]) - prior.depth_um[:50]).max() < 1e-3
    verified = json.loads((out / "verify.json").read_text())
    _, again = verify_saved(plan)
    assert again.verification.stats.within_tol == pytest.approx(verified["within_tol"], abs=1e-9)
    assert again.verification.over_points == verified["over_points"]


def test_nothing_to_rework_is_one_line_and_writes_nothing(reworked, tmp_path, capsys):
    cfg, _, out, prior, _, _ = reworked
    plan = load_plan(out / "plan.json")
    save_plan(dataclasses.replace(plan, prior=None), tmp_path / "plan.json")
    done = _measured_folder(tmp_path / "m", prior.points_mm, np.full(len(prior.points_mm), cfg.process.target_depth_um))
    capsys.readouterr()
    assert main(["--quiet", "rework", str(tmp_path), str(done), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nothing to rework" in err[0]
    assert not (tmp_path / "r").exists()
    assert main(["--quiet", "rework", str(tmp_path), str(tmp_path / "none"), "--out", str(tmp_path / "r")]) == 2
    assert not (tmp_path / "r").exists()


def test_the_rework_force_grinds_half_the_tolerance_in_one_fast_pass():
    cfg = Config()
    p = cfg.process
    peaks = [pass_peak_um(dataclasses.replace(p, force_n=f), p.v_max_mm_s) for f in (3.0, 6.0, 12.0, 24.0)]
    assert np.all(np.diff(peaks) > 0)                               # deeper with more force
    assert pass_peak_um(p, 0.5 * p.v_max_mm_s) == pytest.approx(2 * peaks[2], rel=1e-9)   # depth ~ 1 / feed
    low = rework_config(cfg)
    assert low.process.force_n < p.force_n
    assert pass_peak_um(low.process, p.v_max_mm_s) == pytest.approx(BELOW_TOL_UM / 2, rel=2e-3)
    gentle = dataclasses.replace(cfg, process=dataclasses.replace(p, force_n=1.0))
    assert rework_config(gentle) == gentle                           # never raised


def test_prior_reads_the_nearest_measured_point_and_refuses_bad_shapes():
    pts = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0]])
    pr = Prior(pts, np.array([1.0, np.nan, 3.0]))
    assert len(pr.depth_um) == 2
    assert pr.at(np.array([[9.0, 0.0, 0.0], [0.0, 8.0, 0.0]])).tolist() == [1.0, 3.0]
    assert pr.at_xy(np.array([[1.0, 9.0]])).tolist() == [3.0]
    with pytest.raises(InputError, match="expected points"):
        Prior(pts[:, :2], np.ones(3))
    with pytest.raises(InputError, match="no point"):
        Prior(pts, np.full(3, np.nan))


def test_a_rework_with_a_landing_transient_lands_only_where_its_holds_have_room(reworked):
    """With a force rise at touch-down, each touch-down's hold grinds a deep spot at a standstill (tens of um at
    the rework's force), so a rework can only touch down where the face is still far short: here the half x > 0,
    measured at 30 % of its depth.  In the rework's program, as run (its pieces split where moves were left
    out), every touch-down's hold with every move at its fastest feed stays under each point's limit, by the
    feed refinement's own model: the feed can then hold the face under the limit."""
    from hubopt.motion.refine import hold_matrix
    from hubopt.motion.trajectory import turn_speed_caps
    from hubopt.pipeline.measurement import rework
    cfg, _, out, _, first, _ = reworked
    plan = load_plan(out / "plan.json")
    pts = first.points.points_mm
    prior = Prior(pts, np.where(pts[:, 0] > 0, 0.3, 1.0) * first.depth_um)
    landing = dataclasses.replace(cfg, process=dataclasses.replace(cfg.process, landing_rise_s=0.25))
    fix = rework(dataclasses.replace(plan, prior=None), prior, landing)
    planned = fix.planned
    traj, p, pc = planned.plan.trajectory, planned.plan.config.process, planned.plan.config.plan
    face = planned.face
    assert fix.figures["grinding_s"] > 0
    c = np.asarray(traj.contact, bool)
    starts = np.flatnonzero(c & ~np.concatenate([[False], c[:-1]]))
    assert len(starts) > 1
    model = planned.refinement.model
    surface = face.contact_surface(p.pad_thickness_mm)
    holds = np.asarray(hold_matrix(traj, starts, model.points_mm, surface, p).sum(axis=1)).ravel()
    assert holds.max() > 20.0                                            # the holds are deep
    fastest = model.pose_slowness(1.0 / turn_speed_caps(traj, p, planned.plan.config.moves.max_turn_deg_s)
                                  [model.waypoints])
    least = np.asarray(model.A @ fastest).ravel() + holds
    pre = prior.at(model.points_mm)
    limit = p.target_depth_um + p.max_over_um - pc.refine_over_margin_um
    room = pre < limit
    assert room.sum() > 100
    assert np.max((pre + least - limit)[room]) <= 0.5, np.max((pre + least - limit)[room])


def test_touch_downs_that_meet_the_face_moving_let_a_rework_fill_what_holds_cannot(reworked):
    """The measured part reworked with the force rising over 0.25 s at every touch-down.  Touch-downs that hold
    grind a spot deeper than the room the short half has: the rework is refused in one line that names the way
    out.  Touch-downs that meet the face moving grind no spot: the rework plans, replays no hold, fills what is
    short and pushes no point over the limit that was not over before."""
    from hubopt.pipeline.measurement import rework
    cfg, _, out, prior, first, _ = reworked
    plan = dataclasses.replace(load_plan(out / "plan.json"), prior=None)
    p = cfg.process
    hold, moving = (dataclasses.replace(cfg, process=dataclasses.replace(p, landing_rise_s=0.25, touch_down=t))
                    for t in ("hold", "moving"))
    with pytest.raises(InputError, match="touch_down = \"moving\"") as exc:
        rework(plan, prior, hold)
    assert "\n" not in str(exc.value)
    fix = rework(plan, prior, moving)
    v = fix.verified.verification
    assert v.holds == 0
    pre = prior.at(v.points.points_mm)
    before = depth_stats(pre, p.target_depth_um, p.max_over_um, weights=v.points.area_mm2)
    assert v.stats.within_tol > before.within_tol + 0.25
    limit = p.target_depth_um + p.max_over_um
    assert not np.any((v.depth_um > limit + 1e-9) & (pre <= limit))
