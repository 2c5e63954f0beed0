"""The process loop after grinding: scans registered and read as depth, the process model calibrated on them.

The ground part is simulated: a plate with an off-centre hole planned coarsely, its program replayed by the
verifier with a known Preston coefficient (12 % above the plan's), paper wear and a force rise at touch-down, at a
finer resolution and on other points than the plan's replay; the scan is that surface sampled every 0.3 mm with
5 um noise, 1 % outliers and a rigid misalignment of a few mm and degrees."""
from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from shapely.geometry import box

from hubopt.batch.example import SMALL_CONFIG
from hubopt.errors import InputError
from hubopt.io.export import save_plan
from hubopt.measure.calibrate import calibrate
from hubopt.measure.depth import synthetic_scan
from hubopt.measure.measurement import measure
from hubopt.measure.scan import Scan, load_scan
from hubopt.model import dynamics
from hubopt.pipeline.config import Config
from hubopt.pipeline.plan import plan_hub, verify_trajectory
from hubopt.verify.verifier import Resolution, verify, verify_points

from ..helpers import plate, straight_pass

NOISE_UM = 5.0
ROTATION_DEG = (2.0, -1.5, 3.0)
TRANSLATION_MM = (3.0, -2.0, 4.0)


def _part() -> trimesh.Trimesh:
    box = trimesh.creation.box((180.0, 140.0, 10.0))
    box.apply_translation([0.0, 0.0, -5.0])
    hole = trimesh.creation.cylinder(radius=25.0, height=30.0, sections=128)
    hole.apply_translation([30.0, 15.0, 0.0])
    return box.difference(hole)


@pytest.fixture(scope="module")
def ground(tmp_path_factory):
    cfg = Config.from_dict(tomllib.loads(SMALL_CONFIG)["config"])
    cfg = dataclasses.replace(cfg, process=dataclasses.replace(cfg.process, paper_change="never"), verify=Resolution())
    folder = tmp_path_factory.mktemp("ground")
    _part().export(folder / "plate.stl")
    planned = plan_hub(folder / "plate.stl", cfg, axis=(0.0, 0.0, 1.0))
    save_plan(planned.plan, folder / "plan.json")
    replay = verify_trajectory(planned.plan.trajectory, planned.face, cfg, 0, basis_bin_s=2.0)
    truth_p = dataclasses.replace(cfg.process, preston_k=1.12 * cfg.process.preston_k, wear_per_s=3e-3,
                                  landing_rise_s=0.25)
    truth_pts = verify_points(planned.face.region, planned.face.mesh, Resolution(spacing_mm=0.8), seed=7)
    truth = verify(planned.plan.trajectory, truth_p, planned.face.part_mesh, truth_pts,
                   Resolution(elements=3200, step_mm=1.0, h_tol_mm=0.001, sub_mm=0.25))
    scan = synthetic_scan(planned.face.part_mesh, truth_pts.points_mm, truth.depth_um, noise_um=NOISE_UM,
                          outliers=0.01, rotation_deg=ROTATION_DEG, translation_mm=TRANSLATION_MM, seed=3)
    m = measure(replay.points.points_mm, replay.points.area_mm2, replay.depth_um, planned.face.part_mesh, cfg.process,
                Scan(scan, "synthetic"), seed=0)
    true_at = truth.depth_um[cKDTree(truth_pts.points_mm).query(replay.points.points_mm)[1]]
    trimesh.PointCloud(scan).export(folder / "after.ply")
    return planned, replay, truth_p, folder, m, true_at


def test_registration_undoes_the_misalignment(ground):
    planned, _, _, _, m, _ = ground
    centre = planned.face.part_mesh.bounds.mean(axis=0)
    R = Rotation.from_euler("xyz", ROTATION_DEG, degrees=True).as_matrix()
    # The scan is (x - c) R' + c + t; its inverse takes it back to the part.
    T = m.after.transform
    rot_err = np.degrees(Rotation.from_matrix(T[:3, :3] @ R).magnitude())
    probe = np.array([[90.0, 70.0, 0.0], [-90.0, -70.0, 0.0], [0.0, 0.0, -10.0]])
    scanned = (probe - centre) @ R.T + centre + np.array(TRANSLATION_MM)
    assert rot_err < 0.005
    assert np.abs(m.after.apply(scanned) - probe).max() < 0.002          # 2 um at the plate's corners
    assert m.after.fit_rms_mm < 2.0 * NOISE_UM * 1e-3


def test_measured_depth_is_the_simulated_within_the_noise(ground):
    *_, m, true_at = ground
    err = m.depth_um - true_at
    ok = np.isfinite(err)
    assert ok.mean() > 0.99
    # The depth read over 1 mm about a point differs from the point's own most where the depth is steep (the
    # passes' edges, the touch-downs): 90 % of the points are within the scan's noise, the mean within 1 um.
    assert np.percentile(np.abs(err[ok]), 90) < NOISE_UM
    assert abs(np.average(err[ok], weights=m.area_mm2[ok])) < 1.0
    assert m.stats.within_tol < m.predicted.within_tol          # the true process is not the plan's


def test_calibration_recovers_the_process(ground):
    _, replay, truth_p, _, m, true_at = ground
    cal = calibrate(replay.basis, m.depth_um, replay.points.points_mm, replay.points.area_mm2, replay.params)
    assert set(cal.fitted) == {"preston_k", "wear_per_s", "landing_rise_s"}
    assert cal.preston_k == pytest.approx(truth_p.preston_k, rel=0.03)
    assert cal.wear_per_s == pytest.approx(truth_p.wear_per_s, rel=0.10)
    assert cal.landing_rise_s == pytest.approx(truth_p.landing_rise_s, rel=0.25)
    assert cal.preston_k_ci[0] < cal.preston_k < cal.preston_k_ci[1]
    assert cal.fit_rms_um < 0.2 * cal.plan_rms_um
    assert cal.fit_rms_um < NOISE_UM
    # The calibrated process replayed predicts the true depth five times better than the plan's.
    again = replay.basis.depth_um(cal.preston_k, cal.wear_per_s, cal.landing_rise_s)
    w = m.area_mm2
    assert np.sqrt(np.average((again - true_at) ** 2, weights=w)) < 0.2 * np.sqrt(
        np.average((replay.depth_um - true_at) ** 2, weights=w))


def test_a_process_without_wear_or_rise_calibrates_to_zero_and_gives_a_valid_config(ground):
    """Exact data of K alone: the fit holds the wear rate and the rise time at their bound 0 (not Ipopt's -1e-8),
    and the calibrated process is a valid one."""
    _, replay, truth_p, _, _, _ = ground
    exact = replay.basis.depth_um(truth_p.preston_k)
    cal = calibrate(replay.basis, exact, replay.points.points_mm, replay.points.area_mm2, replay.params)
    assert cal.preston_k == pytest.approx(truth_p.preston_k, rel=1e-4)
    assert 0.0 <= cal.wear_per_s < 1e-6 and 0.0 <= cal.landing_rise_s < 1e-4
    assert cal.process(replay.params).preston_k == cal.preston_k


def test_a_scan_turned_far_is_registered():
    """A scanner frame far from the part's (turned 150 deg about one axis, 40 deg about another, 600 mm away):
    no local start fits, the principal axes' starts do; the plate turned upside down (90 % of the scan on the
    part, the hole elsewhere) is not taken."""
    from hubopt.measure.register import register_scan
    part = _part()
    rot = (40.0, 10.0, -150.0)
    scan = synthetic_scan(part, np.full((1, 3), 1e6), np.zeros(1), spacing_mm=0.8, rotation_deg=rot,
                          translation_mm=(300.0, -200.0, 500.0), seed=1)
    reg = register_scan(Scan(scan, "far"), part, np.zeros((0, 3)))
    R = Rotation.from_euler("xyz", rot, degrees=True).as_matrix()
    assert np.degrees(Rotation.from_matrix(reg.transform[:3, :3] @ R).magnitude()) < 0.005
    assert reg.start.startswith("principal") and reg.overlap > 0.98


def test_a_scan_of_another_part_is_refused(ground):
    planned, replay, *_ = ground
    sphere = trimesh.creation.icosphere(4, radius=80.0)
    pts = trimesh.sample.sample_surface(sphere, 20_000, seed=1)[0]
    with pytest.raises(InputError, match="does not fit the part"):
        measure(replay.points.points_mm, replay.points.area_mm2, replay.depth_um, planned.face.part_mesh,
                replay.params, Scan(pts, "sphere.ply"))


def test_basis_gives_the_verifiers_depth(params):
    """The verifier's depth with wear and a force rise is the basis's K (M + tau B) exp(-a t), the bins' width
    aside (exp(-a t) varies by a * bin / 2 within a bin); without wear, exactly."""
    mesh = plate(20.0, 160.0)
    traj = straight_pass(-60.0, 60.0, 70.0, 8.0)
    pts = verify_points(box(-100, 20, 100, 120), mesh, Resolution(spacing_mm=1.5), seed=1)
    res = Resolution(elements=400, step_mm=2.0, sub_mm=0.5)
    for wear, rise in ((0.0, 0.4), (0.02, 0.4)):
        p = dataclasses.replace(params, wear_per_s=wear, landing_rise_s=rise)
        direct = verify(traj, p, mesh, pts, res, basis_bin_s=0.5)
        via = direct.basis.depth_um(params.preston_k, wear, rise)
        tol = 1e-9 if wear == 0 else wear * 0.5 / 2 + 1e-9
        assert np.allclose(via, direct.depth_um, rtol=tol, atol=1e-9 * direct.depth_um.max())
        assert direct.depth_um.max() > 10.0
    # The hold adds depth only about the touch-down, linearly in the rise time.
    p1, p2 = (dataclasses.replace(params, landing_rise_s=t) for t in (0.2, 0.4))
    d0, d1, d2 = (verify(traj, p, mesh, pts, res).depth_um for p in (params, p1, p2))
    assert np.allclose(d2 - d0, 2.0 * (d1 - d0), rtol=1e-9, atol=1e-9)
    extra = d1 - d0
    far = np.linalg.norm(pts.points_mm[:, :2] - [-60.0, 70.0], axis=1) > 2.5 * params.disc_radius_mm
    assert extra.max() > 1.0 and np.all(extra >= -1e-12) and np.all(extra[far] == 0.0)


def test_wear_clock_resets_where_the_paper_changes(params):
    dt = np.ones(12)
    step_run = np.repeat(np.arange(4), 3)                     # 4 runs of 3 one-second steps
    cells = np.array([0, 0, 1, 1])
    sub = dynamics.wear_clock(dt, step_run, cells, dataclasses.replace(params, paper_change="sub-region"))
    assert sub[1].tolist() == [0.0, 3.0, 0.0, 3.0]
    assert sub[0][:3].tolist() == [0.5, 1.5, 2.5]
    every = dynamics.wear_clock(dt, step_run, cells, dataclasses.replace(params, paper_change="interval",
                                                                         paper_change_s=5.0))
    assert every[1].tolist() == [0.0, 3.0, 0.0, 3.0]          # changed at the first touch-down after 5 s
    never = dynamics.wear_clock(dt, step_run, cells, dataclasses.replace(params, paper_change="never"),
                                run_hold_s=np.full(4, 0.5))
    assert never[1].tolist() == [0.0, 3.5, 7.0, 10.5]
    assert never[0][3] == pytest.approx(3.5 + 0.5 + 0.5)


def test_hold_quadrature_is_exact_enough():
    """The hold's integral of a rate that goes as F^beta, against scipy's adaptive quadrature."""
    from scipy.integrate import quad
    shares, w = dynamics.hold_quadrature()
    for beta in (0.5, 0.89, 1.5):
        exact = quad(lambda u: (1.0 - np.exp(-u)) ** beta, 0.0, dynamics.HOLD_U)[0]
        assert np.sum(w * shares ** beta) == pytest.approx(exact, rel=2e-3)


@pytest.mark.parametrize("name, body, match", [
    ("scan.txt", b"1 2 3\n", "a scan must be one of"),
    ("missing.ply", None, "scan not found"),
    ("few.xyz", b"1 2 3\n4 5 6\n", "at least 100"),
])
def test_bad_scan_files_are_refused_in_one_line(tmp_path, name, body, match):
    path = tmp_path / name
    if body is not None:
        path.write_bytes(body)
    with pytest.raises(InputError, match=match) as info:
        load_scan(path)
    assert "\n" not in str(info.value)


def test_measure_and_calibrate_on_the_command_line(ground, tmp_path, capsys):
    """hubopt measure and hubopt calibrate on the plan's folder and the scan file: the same figures as the
    library's, the files they name, a calibrated config that loads."""
    import json

    from hubopt.cli import main
    _, _, truth_p, folder, m, _ = ground
    out = tmp_path / "meas"
    assert main(["--quiet", "measure", str(folder), str(folder / "after.ply"), "--out", str(out)]) == 0
    figures = json.loads((out / "measure.json").read_text())
    assert figures["within_tol"] == pytest.approx(m.stats.within_tol, abs=0.01)
    assert {"measured_depth.png", "measured_minus_predicted.png", "measured.npz"} <= {f.name for f in out.iterdir()}
    assert main(["--quiet", "calibrate", str(folder), str(out), "--json", str(tmp_path / "cal.json")]) == 0
    cal = json.loads((tmp_path / "cal.json").read_text())
    assert {"preston_k", "preston_k_ci", "fit_rms_um"} <= set(cal)
    assert cal["preston_k"] == pytest.approx(truth_p.preston_k, rel=0.03)
    assert Config.from_toml(tmp_path / "cal.toml").process.preston_k == pytest.approx(cal["preston_k"])
    assert "K = " in capsys.readouterr().out


def test_cli_refuses_bad_input_and_writes_nothing(tmp_path, capsys):
    from hubopt.cli import main
    assert main(["measure", str(tmp_path), str(tmp_path / "a.ply"), "--out", str(tmp_path / "m")]) == 2
    assert "no plan.json" in capsys.readouterr().err
    assert main(["calibrate", str(tmp_path), str(tmp_path), "--json", str(tmp_path / "c.json")]) == 2
    assert not (tmp_path / "m").exists() and not (tmp_path / "c.json").exists()


def test_a_program_that_touched_down_moving_keeps_its_rise_time(ground):
    """A program whose touch-downs met the face moving has no hold to fit the rise time on (its moves already
    hold the rise at the process's tau): the fit keeps the process's rise time, not 0, and recovers K."""
    import dataclasses

    import scipy.sparse as sp

    from hubopt.verify.verifier import RemovalBasis
    _, replay, truth_p, _, _, _ = ground
    b = replay.basis
    moving = RemovalBasis(b.moves, sp.csr_matrix(b.holds.shape), b.clock_s, b.bin_s)
    p = dataclasses.replace(replay.params, landing_rise_s=0.2, touch_down="moving")
    cal = calibrate(moving, moving.depth_um(truth_p.preston_k), replay.points.points_mm, replay.points.area_mm2, p)
    assert "landing_rise_s" not in cal.fitted and cal.landing_rise_s_ci is None
    assert cal.landing_rise_s == 0.2 and cal.process(p).landing_rise_s == 0.2
    assert cal.preston_k == pytest.approx(truth_p.preston_k, rel=1e-4)
