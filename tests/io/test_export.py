"""The plan file, the waypoint CSV and the RAPID module."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hubopt.errors import InputError
from hubopt.io.export import load_plan, plan_to_dict, save_plan, write_rapid, write_waypoints_csv

from .rapid_syntax import check_rapid


def test_json_round_trip(planned, tmp_path):
    save_plan(planned.plan, tmp_path / "plan.json")
    back = load_plan(tmp_path / "plan.json")
    assert plan_to_dict(back) == plan_to_dict(planned.plan)
    assert back.config == planned.plan.config
    for a, b in zip(back.cells, planned.plan.cells):
        np.testing.assert_array_equal(a.dwell_per_mm, b.dwell_per_mm)
        np.testing.assert_array_equal(a.profile.P, b.profile.P)
    np.testing.assert_array_equal(back.trajectory.points_mm, planned.plan.trajectory.points_mm)
    data = json.loads((tmp_path / "plan.json").read_text())
    data["version"] = 99
    (tmp_path / "new.json").write_text(json.dumps(data))
    with pytest.raises(InputError, match="version 99"):
        load_plan(tmp_path / "new.json")


@pytest.mark.parametrize("force_control", [False, True])
def test_rapid_module_parses(planned, tmp_path, force_control):
    path = tmp_path / "program.mod"
    write_rapid(planned.plan, path, force_control=force_control)
    text = path.read_text()
    assert check_rapid(text) == []
    n = len(planned.plan.trajectory)
    assert text.count("CONST robtarget") == n
    assert ("FCPressL" in text) == force_control


def test_the_press_start_moves_on_where_the_model_s_touch_down_does(planned, tmp_path):
    """The RAPID press start's force threshold is the share of the force at which the process model's
    touch-down moves on: 95 % after a hold, 0 for one that meets the face moving."""
    import dataclasses
    import re

    from hubopt.model.dynamics import SETTLED
    plan = planned.plan
    thresholds = {}
    for touch_down in ("hold", "moving"):
        p = dataclasses.replace(plan.config.process, landing_rise_s=0.2, touch_down=touch_down)
        moved = dataclasses.replace(plan, config=dataclasses.replace(plan.config, process=p))
        write_rapid(moved, tmp_path / f"{touch_down}.mod", force_control=True)
        text = (tmp_path / f"{touch_down}.mod").read_text()
        assert check_rapid(text) == []
        starts = re.findall(r"FCPress1LStart p\d+, \w+, \\Fz:=[\d.]+, ([\d.]+),", text)
        thresholds[touch_down] = {float(m) for m in starts}
    assert thresholds == {"hold": {100 * SETTLED}, "moving": {0.0}}


def test_rapid_checker_finds_errors(planned, tmp_path):
    path = tmp_path / "program.mod"
    write_rapid(planned.plan, path)
    text = path.read_text()
    assert check_rapid(text.replace("ENDPROC", "")) != []
    assert check_rapid(text.replace("MoveL p5,", "MoveL p999999,", 1)) != []
    assert check_rapid(text.replace("CONST robtarget p3 := [[", "CONST robtarget p3 := [[[", 1)) != []


def test_waypoint_csv(planned, tmp_path):
    write_waypoints_csv(planned.plan, planned.timing, tmp_path / "w.csv")
    rows = (tmp_path / "w.csv").read_text().splitlines()
    assert len(rows) == len(planned.plan.trajectory) + 1
    q = np.loadtxt(tmp_path / "w.csv", delimiter=",", skiprows=1, usecols=(4, 5, 6, 7))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
    # The quaternion carries the tilt: the tool's z is the tilted disc axis, at omega from the normal.
    from scipy.spatial.transform import Rotation
    t = planned.plan.trajectory
    k = int(np.flatnonzero(t.contact)[10])
    z_t = Rotation.from_quat(q[k, [1, 2, 3, 0]]).as_matrix()[:, 2]
    angle = np.arccos(np.clip(-z_t @ t.normals[k], -1, 1))
    assert angle == pytest.approx(planned.plan.config.process.tilt_rad, abs=1e-5)


def test_a_version_1_plan_still_loads(planned, tmp_path):
    """Version 1 held the force in the trajectory too; such a file loads, with the config's force."""
    data = plan_to_dict(planned.plan)
    data["version"] = 1
    data["trajectory"]["force_n"] = planned.plan.config.process.force_n
    (tmp_path / "v1.json").write_text(json.dumps(data))
    back = load_plan(tmp_path / "v1.json")
    assert back.version == 1
    np.testing.assert_array_equal(back.trajectory.speed_mm_s, planned.plan.trajectory.speed_mm_s)
    assert back.config.process.force_n == planned.plan.config.process.force_n
