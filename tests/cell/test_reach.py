"""The robot cell: inverse against forward kinematics, joint limits and the wrist singularity, the wheel's
rotation search, joint speeds, the arm's configuration data, the tool's data and the force-control program."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import RigidTransform, Rotation

from hubopt.cell import reach
from hubopt.cell.reach import base_poses, cell_reach, choose_branches, joint_limited_air, segments, wheel_poses
from hubopt.cell.robots import ARMS, CellParams, tool_data
from hubopt.errors import InputError
from hubopt.io.export import write_rapid
from hubopt.model.tool import ToolShape
from hubopt.motion.trajectory import Trajectory, time_parameterise
from hubopt.params import ProcessParams
from hubopt.pipeline.summary import quality_gate

from ..io.rapid_syntax import check_rapid, force_control_order

PROCESS = ProcessParams()
TOOL = ToolShape()


def ring(radius_mm: float = 150.0, n: int = 120, z_mm: float = 40.0, lift_mm: float = 30.0,
         span_deg: tuple = (0.0, 360.0)) -> Trajectory:
    """One ground ring (or arc over span_deg) on a flat face at z_mm, with a landing from and a lift to lift_mm
    above it."""
    a = np.radians(np.linspace(span_deg[0], span_deg[1], n))
    pts = np.column_stack([radius_mm * np.cos(a), radius_mm * np.sin(a), np.full(n, z_mm)])
    feed = np.column_stack([-np.sin(a), np.cos(a), np.zeros(n)])
    above = [pts[0] + [0, 0, lift_mm]], [pts[-1] + [0, 0, lift_mm]]
    points = np.vstack([above[0], pts, above[1]])
    feed = np.vstack([feed[:1], feed, feed[-1:]])
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    contact = np.r_[False, np.ones(n, bool), False]
    return Trajectory(points, normals, feed, np.full(len(points), 10.0), contact, np.zeros(len(points), int))


def _pose_close(a: RigidTransform, b: RigidTransform) -> tuple[float, float]:
    ma, mb = a.as_matrix(), b.as_matrix()
    return float(np.abs(ma[..., :3, 3] - mb[..., :3, 3]).max()), float(np.abs(ma[..., :3, :3] - mb[..., :3, :3]).max())


@settings(max_examples=25, deadline=None)
@given(name=st.sampled_from(sorted(ARMS)), seed=st.integers(0, 2 ** 31 - 1))
def test_inverse_kinematics_against_forward(name, seed):
    """Every branch the inverse kinematics returns for the pose of random joint angles within the limits gives
    that pose back through the forward kinematics, and one of them is the angles themselves."""
    arm = ARMS[name]
    rng = np.random.default_rng(seed)
    lim = arm.limits
    q = rng.uniform(lim[:, 0] + 1.0, lim[:, 1] - 1.0, size=(40, 6))
    q[:, [3, 5]] = ((q[:, [3, 5]] + 180.0) % 360.0) - 180.0      # the solver gives axes 4 and 6 in one turn
    q[:, 4] = np.where(np.abs(q[:, 4]) < 2.0, 2.0, q[:, 4])        # off the wrist singularity
    kin = arm.kinematics()
    ee = RigidTransform.from_components(translation=tool_data(CellParams(robot=name, tool_mass_kg=5.0), TOOL,
                                                              PROCESS).tcp_mm, rotation=Rotation.identity())
    poses = kin.batch_forward(q, ee)
    res = kin.reach(poses, ee_transform=ee)
    exists = np.isfinite(res.joints).all(axis=2)
    assert exists.any(axis=1).all()
    for k in range(len(q)):
        sols = res.joints[k, exists[k]]
        back = kin.batch_forward(sols, ee)
        dp, dr = _pose_close(back, RigidTransform.from_matrix(np.repeat(poses.as_matrix()[k:k + 1], len(sols), 0)))
        assert dp < 1e-6 and dr < 1e-9
        diff = np.abs(((sols - q[k]) + 180.0) % 360.0 - 180.0).max(axis=1)
        assert diff.min() < 1e-6


def _joints_for(q: np.ndarray, arm_name: str = "abb_irb4400_60") -> np.ndarray:
    """The eight branches (n, 8, 6) of the poses of joint angles q (n, 6)."""
    arm = ARMS[arm_name]
    kin = arm.kinematics()
    return kin.reach(kin.batch_forward(q)).joints


def test_wrist_singularity_and_joint_limits_are_not_reached():
    """A pose with axis 5 at 0.5 deg (the wrist singularity: axes 4 and 6 in line) and one with axis 2 a degree
    inside its limit are not reached with the default 5 deg margins; the same poses 20 deg away are."""
    arm = ARMS["abb_irb4400_60"]
    cell = CellParams()
    good = np.array([10.0, 20.0, 10.0, 30.0, 60.0, 20.0])
    q = np.array([good, good, good, good])
    q[1, 4] = 0.5
    q[2, 1] = arm.limits[1, 1] - 1.0
    q[3, 1] = arm.limits[1, 1] - 20.0
    for k in range(4):                                   # each pose its own segment: no continuity between them
        branch, joints, unreached, _ = choose_branches(_joints_for(q[k:k + 1]), np.array([0]), arm, cell)
        assert branch[0] >= 0 if k in (0, 3) else branch[0] == -1, k
        if branch[0] >= 0:
            lim = arm.limits
            assert ((joints[0] >= lim[:, 0] + cell.joint_margin_deg) & (joints[0] <= lim[:, 1] - cell.joint_margin_deg)
                    ).all()
            assert abs(joints[0, 4]) >= cell.wrist_margin_deg


def test_one_configuration_per_segment_and_joints_continuous():
    """Along a ground ring every reached waypoint of a segment has the same branch, and the joint angles move
    by less than 10 deg between neighbouring waypoints of a contact run (no jumps of a turn)."""
    traj = ring()
    tm = time_parameterise(traj, PROCESS)
    r = cell_reach(traj, tm, PROCESS, TOOL, CellParams())
    assert r.runnable and r.unreachable_waypoints == 0
    starts = segments(traj.contact, traj.points_mm[:, 2])
    for a, b in zip(starts, np.append(starts[1:], len(traj))):
        assert len(set(r.branch[a:b].tolist())) == 1
    run = np.flatnonzero(traj.contact)
    assert np.abs(np.diff(r.joints_deg[run], axis=0)).max() < 10.0
    lim = ARMS["abb_irb4400_60"].limits
    assert ((r.joints_deg >= lim[:, 0]) & (r.joints_deg <= lim[:, 1])).all()


def test_rings_the_same_way_round_are_each_turned_into_the_limits():
    """Six rings ground the same way round, each its own contact run: the tool turns six times about its axis
    over the program, so axis 6 runs on through more than five turns.  Each ring's stretch is turned back into
    the limits on its own: every waypoint is reached, and every ring's joints are the first ring's."""
    one = ring()
    k = 6
    traj = Trajectory(*(np.concatenate([getattr(one, f)] * k) for f in ("points_mm", "normals", "feed_dir",
                                                                        "speed_mm_s", "contact", "cell")))
    tm = time_parameterise(traj, PROCESS)
    r = cell_reach(traj, tm, PROCESS, TOOL, CellParams(rotation="fixed"))
    q = r.joints_deg.reshape(k, len(one), 6)
    assert np.ptp(np.nanmax(q[..., 5], axis=1) - np.nanmin(q[..., 5], axis=1)) < 1e-6
    assert np.nanmax(q[0, :, 5]) - np.nanmin(q[0, :, 5]) > 300.0          # a ring turns axis 6 nearly a turn
    assert r.unreachable_waypoints == 0 and r.runnable
    np.testing.assert_allclose(q, np.broadcast_to(q[:1], q.shape), atol=1e-6)


def test_segments_cut_the_air_at_its_highest_point():
    contact = np.array([0, 1, 1, 0, 0, 0, 1, 1, 0], bool)
    z = np.array([50, 0, 0, 10, 30, 10, 0, 0, 50], float)
    assert segments(contact, z).tolist() == [0, 5]


def test_air_moves_are_slowed_until_no_joint_turns_past_its_limit():
    """A hop in the air between two pieces of a ring over which the tool turns half a turn about its axis (its
    feed reversed) on a 2 mm move at 20 mm/s: the wrist turns faster than its limit.  Slowed, the arm's joints, solved
    again on the new timing, stay within their limits; the contact moves keep their speeds and times."""
    base = ring(n=120, span_deg=(0.0, 90.0))
    contact = base.contact.copy()
    contact[61:64] = False                                   # waypoints 61-63: the hop
    feed = base.feed_dir.copy()
    feed[63:] *= -1.0
    speed = np.where(contact, 10.0, 20.0)
    traj = dataclasses.replace(base, contact=contact, feed_dir=feed, speed_mm_s=speed)
    tm = time_parameterise(traj, PROCESS)
    cell = CellParams(rotation="fixed")
    r = cell_reach(traj, tm, PROCESS, TOOL, cell)
    assert r.max_joint_speed_ratio > 1.0
    slowed, tm2, r2, n = joint_limited_air(traj, tm, r, PROCESS, cell)
    assert n >= 1 and r2.max_joint_speed_ratio <= 1.0
    again = cell_reach(slowed, tm2, PROCESS, TOOL, cell)             # the arm solved again on the new timing
    assert again.max_joint_speed_ratio <= 1.0 + 1e-9
    assert np.array_equal(slowed.speed_mm_s[contact], traj.speed_mm_s[contact])
    assert tm2.contact_s == pytest.approx(tm.contact_s, rel=1e-12) and tm2.air_s > tm.air_s
    assert joint_limited_air(slowed, tm2, again, PROCESS, cell)[3] == 0        # nothing more to slow


def test_joint_speed_scales_with_the_feed():
    """The same moves in half the time turn the joints twice as fast."""
    traj = ring()
    tm = time_parameterise(traj, PROCESS)
    fast = dataclasses.replace(tm, time_s=tm.time_s / 2.0)
    cell = CellParams(rotation="fixed")
    slow_r = cell_reach(traj, tm, PROCESS, TOOL, cell)
    fast_r = cell_reach(traj, fast, PROCESS, TOOL, cell)
    assert fast_r.max_joint_speed_ratio == pytest.approx(2.0 * slow_r.max_joint_speed_ratio, rel=1e-9)
    assert 0.0 < slow_r.max_joint_speed_ratio < 1.0


def test_rotation_search_turns_the_far_side_in():
    """A wheel at the edge of the arm's reach, its ground arc on the side away from the base: at rotation 0 the
    arc's far end is out of reach; the search turns the arc towards the base and reaches all of it."""
    traj = ring(radius_mm=250.0, n=120, span_deg=(-60.0, 60.0))
    tm = time_parameterise(traj, PROCESS)
    far = (1800.0, 0.0, 300.0)
    fixed = cell_reach(traj, tm, PROCESS, TOOL, CellParams(wheel_position_mm=far, rotation="fixed"))
    auto = cell_reach(traj, tm, PROCESS, TOOL, CellParams(wheel_position_mm=far))
    assert fixed.unreachable_waypoints > 0
    assert auto.unreachable_waypoints == 0 and auto.runnable
    assert 90.0 <= auto.wheel_rotation_deg <= 270.0
    assert len(auto.rotations_deg) == 72 and auto.rotation_unreached[0] > 0


def test_every_placement_is_solved_on_every_waypoint_when_the_search_can_afford_it():
    """Within EXACT_SOLVES the search's count of unreached waypoints at each rotation is exactly the arm's with
    the wheel fixed there, and the kept rotation is one that leaves the fewest."""
    traj = ring(radius_mm=250.0, n=2400, span_deg=(-60.0, 60.0))
    tm = time_parameterise(traj, PROCESS)
    cell = CellParams(wheel_position_mm=(1800.0, 0.0, 300.0))
    auto = cell_reach(traj, tm, PROCESS, TOOL, cell)
    assert auto.rotation_unreached.max() > auto.rotation_unreached.min()       # the rotation matters here
    for j in range(0, len(auto.rotations_deg), 9):
        fixed = cell_reach(traj, tm, PROCESS, TOOL, dataclasses.replace(cell, rotation="fixed",
                                                                       rotation_deg=auto.rotations_deg[j]))
        assert auto.rotation_unreached[j] == fixed.unreachable_waypoints
    assert auto.unreachable_waypoints == auto.rotation_unreached.min()


def test_among_placements_that_reach_as_much_the_search_keeps_one_whose_joints_keep_up_with_the_feed():
    """An arc near the axis, timed so fast that at every rotation a joint turns past its speed limit on the
    contact moves (the feed, which is not slowed for the arm): among the rotations that leave the fewest waypoints
    unreached, the search keeps one with the least excess, whatever its margin."""
    traj = ring(radius_mm=60.0, n=1200, span_deg=(-60.0, 60.0))
    tm = time_parameterise(traj, PROCESS)
    c = traj.contact
    cm = np.r_[False, c[1:] & c[:-1]]
    cell = CellParams()
    fixed = [cell_reach(traj, tm, PROCESS, TOOL, dataclasses.replace(cell, rotation="fixed", rotation_deg=r))
             for r in np.arange(0.0, 360.0, cell.rotation_step_deg)]
    fewest = min(f.unreachable_waypoints for f in fixed)
    ratio = np.array([f.speed_ratio[cm].max() for f in fixed if f.unreachable_waypoints == fewest])
    assert np.ptp(ratio) > 0.05 * ratio.min()               # the rotation matters to the joints' speed
    k = 1.2 / ratio.min()                                  # every rotation 20 % or more over the limit
    fast = dataclasses.replace(tm, time_s=tm.time_s / k)
    auto = cell_reach(traj, fast, PROCESS, TOOL, cell)
    assert auto.unreachable_waypoints == fewest
    assert auto.speed_ratio[cm].max() == pytest.approx(1.2, rel=1e-9)


def test_the_search_s_best_placements_are_solved_on_every_waypoint(monkeypatch):
    """Beyond EXACT_SOLVES the search ranks the rotations on a sample of the waypoints (here every other one);
    the kept rotation's figures are those of every waypoint: its count of unreached waypoints and its worst
    margin are the ones the arm has with the wheel fixed at that rotation."""
    monkeypatch.setattr(reach, "EXACT_SOLVES", 0)
    traj = ring(radius_mm=250.0, n=2400, span_deg=(-60.0, 60.0))
    tm = time_parameterise(traj, PROCESS)
    far = (1800.0, 0.0, 300.0)
    cell = CellParams(wheel_position_mm=far)
    auto = cell_reach(traj, tm, PROCESS, TOOL, cell)
    fixed = cell_reach(traj, tm, PROCESS, TOOL, dataclasses.replace(cell, rotation="fixed",
                                                                   rotation_deg=auto.wheel_rotation_deg))
    kept = int(np.flatnonzero(auto.rotations_deg == auto.wheel_rotation_deg)[0])
    assert auto.rotation_unreached[kept] == fixed.unreachable_waypoints == auto.unreachable_waypoints
    assert auto.rotation_margin_deg[kept] == pytest.approx(fixed.rotation_margin_deg[0], abs=1e-9)
    assert np.array_equal(auto.joints_deg, fixed.joints_deg, equal_nan=True)


def test_a_wheel_out_of_reach_is_reported_and_not_runnable(tmp_path):
    """A wheel 2.5 m from the base: nothing is reached; the gate fails with the robot's reason and the RAPID
    program stops at its first instruction."""
    traj = ring()
    tm = time_parameterise(traj, PROCESS)
    cell = CellParams(wheel_position_mm=(2500.0, 0.0, 300.0))
    r = cell_reach(traj, tm, PROCESS, TOOL, cell)
    assert not r.runnable and r.unreachable_waypoints == len(traj)
    d = r.to_dict()
    assert d["reachable"] is False and d["contact_runs_unreachable"] == 1 and d["min_joint_margin_deg"] is None
    verify = {"max_depth_um": 90.0, "within_tol_reachable": 1.0, "over_points": 0, "collisions": 0}
    gate = quality_gate(verify, 0.85, d)
    assert not gate["passed"] and any("does not reach" in line for line in gate["reasons"])
    assert quality_gate(verify, 0.85, cell_reach(traj, tm, PROCESS, TOOL, CellParams()).to_dict())["passed"]


def test_confdata_follows_the_joints():
    """cf1, cf4, cf6 are the quarter turns of axes 1, 4 and 6; cfx's lowest bit is axis 5's sign."""
    traj = ring()
    r = cell_reach(traj, time_parameterise(traj, PROCESS), PROCESS, TOOL, CellParams())
    ok = r.reached
    np.testing.assert_array_equal(r.confdata[ok, :3], np.floor(r.joints_deg[ok][:, [0, 3, 5]] / 90.0))
    np.testing.assert_array_equal(r.confdata[ok, 3] % 2, (r.joints_deg[ok, 4] < 0).astype(int))
    assert ((r.confdata[ok, 3] >= 0) & (r.confdata[ok, 3] <= 7)).all()


def test_poses_in_the_base_frame():
    """The wheel frame's origin sits at wheel_position_mm and the rotation turns the poses about the axis."""
    traj = ring()
    cell = CellParams(wheel_position_mm=(1000.0, 200.0, 300.0))
    in_wheel = wheel_poses(traj, PROCESS)
    p0 = base_poses(in_wheel, cell, 0.0).translation
    p90 = base_poses(in_wheel, cell, 90.0).translation
    np.testing.assert_allclose(p0 - cell.wheel_position_mm, traj.points_mm, atol=1e-9)
    rel = p90 - cell.wheel_position_mm
    np.testing.assert_allclose(rel, traj.points_mm @ np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]]), atol=1e-9)


def test_tool_data_from_the_dimensions():
    """The TCP lies at the disc's rim on the pad's bottom, the centre of gravity inside the tool's length, the
    inertia positive and largest across the axis for a long tool."""
    cell = CellParams()
    td = tool_data(cell, TOOL, PROCESS)
    length = cell.adapter_mm + TOOL.housing_length_mm + TOOL.plate_thickness_mm + PROCESS.pad_thickness_mm
    assert td.tcp_mm == pytest.approx((PROCESS.disc_radius_mm, 0.0, length))
    assert 0.0 < td.cog_mm[2] < length and td.mass_kg == cell.tool_mass_kg
    assert td.inertia_kgm2[0] == td.inertia_kgm2[1] > td.inertia_kgm2[2] > 0.0
    heavier = tool_data(dataclasses.replace(cell, tool_mass_kg=30.0), TOOL, PROCESS)
    assert heavier.inertia_kgm2[0] == pytest.approx(2.0 * td.inertia_kgm2[0])


def test_cell_config_is_checked():
    with pytest.raises(InputError, match="payload"):
        CellParams(robot="abb_irb2400_10", tool_mass_kg=20.0)
    with pytest.raises(InputError, match="robot"):
        CellParams(robot="kuka_kr6")
    with pytest.raises(InputError, match="wheel_position_mm"):
        CellParams.from_dict({"wheel_position_mm": [1000.0, 0.0]})


def test_rapid_force_control_in_order(planned, tmp_path):
    """The small hub's program with force control: it parses, FCCalib with the tool's load comes first, each
    contact run is supervised, pressed and ended by FCPressEnd and FCDeact, the targets carry the arm's
    configurations and the tool data the cell's TCP."""
    path = tmp_path / "program.mod"
    robot = planned.robot
    assert robot is not None and robot.runnable
    write_rapid(planned.plan, path, force_control=True, robot=robot)
    text = path.read_text()
    assert check_rapid(text) == []
    assert force_control_order(text) == []
    runs = int(np.sum(np.diff(planned.plan.trajectory.contact_moves.astype(int)) == 1)
               + planned.plan.trajectory.contact_moves[0])
    assert text.count("FCPress1LStart") == runs == text.count("FCDeact;")
    assert "ConfL\\On;" in text and "NOT RUNNABLE" not in text
    tcp = robot.tool.tcp_mm
    assert f"[[{tcp[0]:.6g},{tcp[1]:.6g},{tcp[2]:.6g}],[1,0,0,0]]" in text
    cf = robot.confdata[5]
    assert f"],[{cf[0]},{cf[1]},{cf[2]},{cf[3]}],[9E9" in text.split("CONST robtarget p5 :=")[1].split("\n")[0]
    broken = text.replace("    FCDeact;\n", "", 1)
    assert force_control_order(broken) != []
    assert force_control_order(text.replace("    FCCalib lGrinder;\n", "", 1)) != []


def test_rapid_of_an_unreachable_cell_stops_first(tmp_path):
    from hubopt.pipeline.config import Config
    from hubopt.pipeline.plan import Plan
    traj = ring()
    tm = time_parameterise(traj, PROCESS)
    cell = CellParams(wheel_position_mm=(2500.0, 0.0, 300.0))
    r = cell_reach(traj, tm, PROCESS, TOOL, cell)
    plan = Plan("ring", Config(cell=cell), (), np.zeros(0, int), np.zeros(0, int), traj, 0.0)
    write_rapid(plan, tmp_path / "p.mod", force_control=True, robot=r)
    text = (tmp_path / "p.mod").read_text()
    assert check_rapid(text) == []
    main = text.split("PROC main()")[1].strip().splitlines()
    assert main[0].startswith("TPWrite") and main[1].strip() == "EXIT;"
    assert "! NOT RUNNABLE: the ABB IRB 4400/60 does not reach" in text


def test_position_search_brings_the_wheel_into_reach():
    """A wheel 2.3 m out, on a fixture that can move it 1.2 m along x: the search moves it in and reaches every
    waypoint; no candidate position, solved on its own, leaves fewer waypoints out or keeps a larger worst
    margin (the ring is small enough for the search to solve every waypoint)."""
    traj = ring()
    tm = time_parameterise(traj, PROCESS)
    cell = CellParams(wheel_position_mm=(2300.0, 0.0, 300.0), position_range_mm=(1200.0, 0.0, 0.0),
                      position_step_mm=100.0, rotation="fixed")
    assert cell.offsets()[0].tolist() == [0.0, 0.0, 0.0] and len(cell.offsets()) == 25
    r = cell_reach(traj, tm, PROCESS, TOOL, cell)
    assert r.runnable and 1100.0 <= r.wheel_position_mm[0] < 2300.0 and r.wheel_position_mm[1:] == (0.0, 300.0)

    def key(c):
        slack = np.minimum(c.joint_margin_deg - cell.joint_margin_deg, c.wrist_deg - cell.wrist_margin_deg)
        worst = float(slack[c.reached].min()) if c.reached.any() else -np.inf
        return (-c.unreachable_waypoints, float(worst))
    for off in cell.offsets():
        alone = dataclasses.replace(cell, wheel_position_mm=tuple(np.add(cell.wheel_position_mm, off)),
                                    position_range_mm=(0.0, 0.0, 0.0))
        assert key(cell_reach(traj, tm, PROCESS, TOOL, alone)) <= key(r)


def test_a_cell_with_part_of_the_face_out_of_reach(planned, depth_map, tmp_path):
    """The small hub's program with the wheel at the edge of the arm's reach: some contact waypoints are out
    of reach; the summary says so under "robot", the gate's robot reason is there and the RAPID program is not
    runnable."""
    from hubopt.pipeline.summary import summary
    cell = CellParams(wheel_position_mm=(1780.0, 0.0, 300.0), rotation="fixed")
    plan = planned.plan
    far = cell_reach(plan.trajectory, planned.timing, plan.config.process, plan.config.tool, cell)
    assert 0 < far.unreachable_waypoints < len(plan.trajectory) and far.contact_runs_unreachable > 0
    s = summary(dataclasses.replace(planned, robot=far), depth_map)
    robot = s["robot"]
    assert robot["reachable"] is False and robot["unreachable_waypoints"] == far.unreachable_waypoints
    assert 0.0 < robot["unreachable_contact_share"] < 1.0
    verify = {"max_depth_um": 90.0, "within_tol_reachable": 1.0, "over_points": 0, "collisions": 0}
    assert any("does not reach" in line for line in quality_gate(verify, 0.0, robot)["reasons"])
    write_rapid(dataclasses.replace(plan, config=dataclasses.replace(plan.config, cell=cell)), tmp_path / "p.mod",
                robot=far)
    assert "EXIT;" in (tmp_path / "p.mod").read_text().split("PROC main()")[1].splitlines()[2]


def test_base_in_the_wheel_frame():
    traj = ring()
    r = cell_reach(traj, time_parameterise(traj, PROCESS), PROCESS, TOOL, CellParams(rotation="fixed",
                                                                                     rotation_deg=90.0))
    back = base_poses(RigidTransform.from_components(translation=r.base_in_wheel_mm(), rotation=Rotation.identity()),
                      CellParams(wheel_position_mm=r.wheel_position_mm), 90.0).translation
    np.testing.assert_allclose(back, 0.0, atol=1e-9)


def test_urscript_for_a_ur_arm(tmp_path):
    """A UR16e in front of a small fixture: every waypoint reached; the URScript program parses, zeroes the sensor
    once, wraps each contact run in force_mode at the contact force, starts with a movej in the IK's
    configuration, and its movel poses are the waypoints in m; the program writer picks it for a UR cell."""
    from hubopt.io.export import write_program
    from hubopt.pipeline.config import Config
    from hubopt.pipeline.plan import Plan

    from ..io.urscript_syntax import check_urscript, force_mode_order
    traj = ring()
    tm = time_parameterise(traj, PROCESS)
    cell = CellParams(robot="ur16e", wheel_position_mm=(550.0, 0.0, -300.0))
    r = cell_reach(traj, tm, PROCESS, TOOL, cell)
    assert r.runnable and r.to_dict()["min_sigma_mm_per_rad"] is None
    plan = Plan("ring", Config(cell=cell), (), np.zeros(0, int), np.zeros(0, int), traj, 0.0)
    name = write_program(plan, tmp_path, force_control=True, robot=r)
    assert name == "program.script"
    text = (tmp_path / name).read_text()
    assert check_urscript(text) == [] and force_mode_order(text) == []
    assert text.count("force_mode(pose_trans") == 1 and f"[0,0,{PROCESS.force_n:g},0,0,0]" in text
    first = [line.strip() for line in text.splitlines() if line.strip().startswith("movej")][0]
    q0 = np.radians(r.joints_deg[0])
    assert first.startswith("movej([" + ",".join(f"{v:.6f}" for v in q0))
    p5 = traj.points_mm[5] / 1000.0
    assert f"p[{p5[0]:.6f},{p5[1]:.6f},{p5[2]:.6f}," in text
    assert force_mode_order(text.replace("  end_force_mode()\n", "", 1)) != []
    assert check_urscript(text.replace("movel(", "movel[", 1)) != []
    far = cell_reach(traj, tm, PROCESS, TOOL, dataclasses.replace(cell, wheel_position_mm=(1500.0, 0.0, -300.0)))
    write_program(plan, tmp_path, robot=far)
    body = [line.strip() for line in (tmp_path / name).read_text().splitlines()[1:]
            if line.strip() and not line.strip().startswith("#")]
    assert body[0].startswith("textmsg") and body[1] == "halt"
