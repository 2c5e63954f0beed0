"""Whether the cell's arm runs a trajectory: the inverse kinematics of every waypoint, one arm configuration
along each contact run, joint limits with a margin, the distance from the wrist singularity, joint speeds at
the planned feeds, and the wheel's rotation on its fixture chosen for the largest worst margin
(:func:`cell_reach`).

A waypoint is reached when a branch of the closed-form inverse kinematics exists for its TCP pose, every
joint lies at least ``joint_margin_deg`` inside its limits and axis 5 at least ``wrist_margin_deg`` from 0.
The eight branches (front or back shoulder, elbow up or down, wrist flipped or not) are the arm's
configurations; along a contact run the arm may not change configuration, so each run (and each stretch of
air moves between runs) takes the one branch that reaches most of its waypoints, with the largest worst margin
among those; where consecutive stretches take different branches the arm changes configuration in the air.
Axes 4 and 6 turn more than once around: each stretch takes the turn of them that keeps it farthest inside
their limits, and the angles run on continuously along it.

What it does not check: collisions of the arm's links (only the tool's, :mod:`hubopt.model.tool`), the
dynamics (torques, the force loop), and the arm's real accuracy.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import RigidTransform, Rotation

from ..model.tool import ToolShape
from ..motion.trajectory import Timing, Trajectory, contact_runs, time_parameterise
from ..params import ProcessParams
from .robots import Arm, CellParams, ToolData, tool_data

EXACT_SOLVES = 1_500_000
"""The placement search solves every waypoint at every candidate placement when that takes at most this many
inverse kinematics solves in all (with the default cell's 72 rotations, plans up to about 20,000 waypoints): a
sample's estimate ranks placements by how often its stride meets a few unreached waypoints, and can pass over the
one placement that reaches them all."""

SEARCH_POSES = 2000
"""Beyond :data:`EXACT_SOLVES`, the placement search solves at most this many waypoints (every k-th) per
candidate rotation, over all its candidate positions together (at least 200 per position)."""

CONFIRM = 6
"""The placements that the search's sample ranks best and that are then solved on every waypoint, the best of
them by the same order kept."""


@dataclass(frozen=True)
class CellReach:
    """The arm against a trajectory of n waypoints.

    joints_deg (n, 6): the joint angles along the program [deg] (NaN where no branch exists); branch (n,): the
    configuration (0-7, the solver's slot: 4 wrist_flip + 2 shoulder + elbow; -1 where none exists);
    reached (n,) bool; joint_margin_deg (n,): the least distance of a joint from its limits [deg];
    wrist_deg (n,): |axis 5| [deg]; sigma_min (n,): the smallest singular value of the Jacobian [mm/rad]
    (0 at a singularity; NaN for the UR arms, whose solver does not give it); speed_ratio (n,): the largest
    joint speed of the move arriving at each waypoint over its limit; confdata (n, 4) int: ABB's cf1, cf4, cf6,
    cfx (0 for other controllers); contact (n,) bool; rotations_deg (m,),
    rotation_unreached (m,), rotation_margin_deg (m,): the candidate rotations at the chosen position with the
    waypoints they leave unreached (estimated from the search's sample) and their worst margin;
    wheel_position_mm: the chosen position of the wheel frame's origin in the base frame; joint_moves
    (j,) int: the waypoints k whose arriving move (in the air, at the top of a lift) changes the configuration
    or unwinds a joint by more than 90 deg, so that the program makes it as a joint move.
    """

    robot: str
    title: str
    wheel_rotation_deg: float
    wheel_position_mm: tuple
    tool: ToolData
    joints_deg: np.ndarray = field(repr=False)
    branch: np.ndarray = field(repr=False)
    reached: np.ndarray = field(repr=False)
    joint_margin_deg: np.ndarray = field(repr=False)
    wrist_deg: np.ndarray = field(repr=False)
    sigma_min: np.ndarray = field(repr=False)
    speed_ratio: np.ndarray = field(repr=False)
    confdata: np.ndarray = field(repr=False)
    contact: np.ndarray = field(repr=False)
    rotations_deg: np.ndarray = field(repr=False)
    rotation_unreached: np.ndarray = field(repr=False)
    rotation_margin_deg: np.ndarray = field(repr=False)
    joint_moves: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, int))
    wall_s: float = 0.0

    @property
    def unreachable_waypoints(self) -> int:
        return int((~self.reached).sum())

    @property
    def contact_runs_unreachable(self) -> int:
        """Contact runs with at least one waypoint the arm does not reach."""
        return sum(1 for a, b in contact_runs(self.contact) if not self.reached[a:b + 1].all())

    @property
    def configuration_changes(self) -> int:
        """Moves between reached waypoints across which the arm changes configuration (all in the air)."""
        ok = self.reached[1:] & self.reached[:-1]
        return int((ok & (self.branch[1:] != self.branch[:-1])).sum())

    @property
    def runnable(self) -> bool:
        """Every waypoint reached and no joint faster than its limit."""
        return self.unreachable_waypoints == 0 and self.max_joint_speed_ratio <= 1.0

    @property
    def max_joint_speed_ratio(self) -> float:
        return float(np.max(self.speed_ratio, initial=0.0))

    def base_in_wheel_mm(self) -> np.ndarray:
        """(3,) the robot base's origin in the wheel frame [mm]."""
        a = np.radians(self.wheel_rotation_deg)
        rel = -np.asarray(self.wheel_position_mm, float)
        c, s = np.cos(a), np.sin(a)
        return np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1], rel[2]])

    def _least(self, values: np.ndarray) -> float | None:
        v = values[self.reached]
        v = v[np.isfinite(v)]
        return float(v.min()) if v.size else None

    def reasons(self) -> list[str]:
        """One line for each thing that keeps the arm from running the program (empty: runnable)."""
        out = []
        if self.unreachable_waypoints:
            out.append(f"the {self.title} does not reach {self.unreachable_waypoints} of {len(self.reached)} "
                       f"waypoints ({self.contact_runs_unreachable} contact runs) within its joint and wrist "
                       "margins ([cell])")
        if self.max_joint_speed_ratio > 1.0:
            out.append(f"a joint of the {self.title} would turn {self.max_joint_speed_ratio:.2f} times its speed "
                       "limit")
        return out

    def to_dict(self) -> dict[str, Any]:
        """The figures of ``summary.json``'s ``"robot"``."""
        sing = self._least(np.sin(np.radians(self.wrist_deg)))
        return {"model": self.robot, "title": self.title, "reachable": self.runnable, "reasons": self.reasons(),
                "unreachable_waypoints": self.unreachable_waypoints,
                "unreachable_contact_waypoints": int((~self.reached & self.contact).sum()),
                "unreachable_contact_share": float((~self.reached & self.contact).sum() / max(1, self.contact.sum())),
                "contact_runs_unreachable": self.contact_runs_unreachable,
                "waypoints": int(len(self.reached)),
                "min_joint_margin_deg": self._least(self.joint_margin_deg),
                "min_singularity_margin": sing, "min_wrist_deg": self._least(self.wrist_deg),
                "min_sigma_mm_per_rad": self._least(self.sigma_min),
                "max_joint_speed_ratio": self.max_joint_speed_ratio,
                "configuration_changes": self.configuration_changes, "air_joint_moves": int(len(self.joint_moves)),
                "wheel_rotation_deg": self.wheel_rotation_deg, "wheel_position_mm": list(self.wheel_position_mm),
                "tool": {"tcp_mm": list(self.tool.tcp_mm), "mass_kg": self.tool.mass_kg,
                         "cog_mm": list(self.tool.cog_mm), "inertia_kgm2": list(self.tool.inertia_kgm2)},
                "wall_s": self.wall_s}


def wheel_poses(traj: Trajectory, process: ProcessParams) -> RigidTransform:
    """The TCP poses of the waypoints in the wheel frame [mm] (the tool frames of
    :meth:`~hubopt.motion.trajectory.Trajectory.orientations` at the waypoints)."""
    q = traj.orientations(process)
    return RigidTransform.from_components(translation=np.asarray(traj.points_mm, float),
                                          rotation=Rotation.from_quat(q, scalar_first=True))


def base_poses(in_wheel: RigidTransform, cell: CellParams, rotation_deg: float) -> RigidTransform:
    """Poses in the wheel frame -> in the robot's base frame [mm]: the wheel frame turned by ``rotation_deg``
    about its axis and moved to ``wheel_position_mm``."""
    wheel = RigidTransform.from_components(translation=np.asarray(cell.wheel_position_mm, float),
                                           rotation=Rotation.from_euler("z", rotation_deg, degrees=True))
    return wheel * in_wheel


def _flange_to_tcp(tool: ToolData) -> RigidTransform:
    return RigidTransform.from_components(translation=np.asarray(tool.tcp_mm, float), rotation=Rotation.identity())


def _unwrapped(joints: np.ndarray) -> np.ndarray:
    """Joint angles (n, ..., 6) made continuous along axis 0 (no jumps of 360 deg), across NaN rows too (they
    stay NaN)."""
    q = np.array(joints, float)
    bad = ~np.isfinite(q)
    idx = np.where(~bad, np.arange(len(q)).reshape((-1,) + (1,) * (q.ndim - 1)), 0)
    np.maximum.accumulate(idx, axis=0, out=idx)
    filled = np.take_along_axis(q, idx, axis=0)
    filled = np.where(np.isfinite(filled), filled, 0.0)
    out = np.unwrap(filled, period=360.0, axis=0)
    out[bad] = np.nan
    return out


def _turned(joints: np.ndarray, starts: np.ndarray, arm: Arm) -> np.ndarray:
    """Joint angles (n, ..., 6), each joint of each stretch (beginning at ``starts``) turned by the whole number
    of turns that keeps it farthest inside its limits (the one nearest to centring its range in them: the angles
    run on continuously over the whole program, so a stretch after several rings the same way round can lie any
    number of turns from the limits)."""
    lim = arm.limits
    safe_lo = np.where(np.isfinite(joints), joints, np.inf)
    safe_hi = np.where(np.isfinite(joints), joints, -np.inf)
    q_min = np.minimum.reduceat(safe_lo, starts, axis=0)
    q_max = np.maximum.reduceat(safe_hi, starts, axis=0)
    # a joint's least margin, min(q_min + t - lo, hi - q_max - t), is largest at the shift t that centres its
    # range, and falls off either side: the whole turn nearest to that is the best; a stretch of NaN rows alone
    # stays as it is
    solved = np.isfinite(q_min) & np.isfinite(q_max)
    centre = (lim[:, 0] + lim[:, 1] - np.where(solved, q_min, 0.0) - np.where(solved, q_max, 0.0)) / 2
    shift = np.where(solved, np.round(centre / 360.0) * 360.0, 0.0)
    counts = np.diff(np.append(starts, len(joints)))
    return joints + np.repeat(shift, counts, axis=0)


def _margins(joints: np.ndarray, arm: Arm) -> np.ndarray:
    """(n, ...) the least distance of a joint from its limits [deg] (negative: outside; NaN: no branch)."""
    lim = arm.limits
    return np.min(np.minimum(joints - lim[:, 0], lim[:, 1] - joints), axis=-1)


def _slack(joints: np.ndarray, arm: Arm, cell: CellParams) -> np.ndarray:
    """(n, ...) the worst margin of each waypoint over the required one [deg]: the joint margin over
    ``joint_margin_deg`` or axis 5's distance from 0 over ``wrist_margin_deg``; -inf without a branch.  A
    waypoint is reached where it is at least 0."""
    slack = np.minimum(_margins(joints, arm) - cell.joint_margin_deg, np.abs(joints[..., 4]) - cell.wrist_margin_deg)
    return np.where(np.isfinite(slack), slack, -np.inf)


def segments(contact: np.ndarray, z_mm: np.ndarray) -> np.ndarray:
    """The starts of the stretches on which the arm keeps one configuration and one turn of each joint: each
    contact run with the air moves around it, the air between two runs cut after its highest waypoint (where
    the arm may reconfigure or unwind, clear of the part); (m,) int, the first 0."""
    c = np.asarray(contact, bool)
    z = np.asarray(z_mm, float)
    runs = [(a, b + 1) for a, b in contact_runs(c)]
    starts = [0]
    for (_, end), (begin, _) in zip(runs[:-1], runs[1:]):
        if begin - end >= 2:
            starts.append(end + int(np.argmax(z[end:begin - 1])) + 1)
        else:
            starts.append(begin)
    return np.array(starts, int)


def choose_branches(all_joints: np.ndarray, starts: np.ndarray, arm: Arm, cell: CellParams
            ) -> tuple[np.ndarray, np.ndarray, int, float]:
    """One branch per segment (:func:`segments`): the one that reaches most of its waypoints, then the one with
    the largest worst margin, then the previous segment's; all_joints (n, 8, 6) [deg].  -> branch (n,) (-1: not
    reached), joints (n, 6) on it (continuous within each segment, turned into the limits), waypoints not
    reached, worst margin [deg] over the reached ones (-inf: none reached)."""
    n = len(all_joints)
    q = _turned(_unwrapped(all_joints), starts, arm)
    slack = _slack(q, arm, cell)                                   # (n, 8)
    ok = slack >= 0.0
    good = np.add.reduceat(ok, starts, axis=0)                     # (segments, 8)
    least = np.minimum.reduceat(np.where(ok, slack, np.inf), starts, axis=0)
    chosen, prev = [], -1
    for i in range(len(starts)):
        s = max(range(q.shape[1]), key=lambda j: (int(good[i, j]), float(least[i, j]), j == prev))
        chosen.append(s if good[i, s] > 0 else -1)
        if good[i, s] > 0:
            prev = s
    per_point = np.repeat(np.array(chosen), np.diff(np.append(starts, n)))
    rows = np.arange(n)
    joints = np.where((per_point >= 0)[:, None], q[rows, np.maximum(per_point, 0)], np.nan)
    reached = (per_point >= 0) & ok[rows, np.maximum(per_point, 0)]
    branch = np.where(reached, per_point, -1)
    worst = float(slack[rows, np.maximum(per_point, 0)][reached].min()) if reached.any() else -np.inf
    return branch, joints, int(n - reached.sum()), worst


def _confdata(joints: np.ndarray, branch: np.ndarray, arm: Arm, flange: RigidTransform) -> np.ndarray:
    """ABB's confdata (n, 4) int: cf1, cf4, cf6 the quarter turns of axes 1, 4 and 6 (floor(q / 90 deg)) and
    cfx: 4 x (wrist centre behind axis 1) + 2 x (wrist centre behind the lower arm) + (axis 5 negative)."""
    n = len(joints)
    out = np.zeros((n, 4), int)
    ok = branch >= 0
    if not ok.any() or arm.controller != "abb":
        return out
    q = np.radians(joints[ok])
    m = flange.as_matrix()[ok]
    a1, _, _, c1, _, _, c4 = arm.geometry
    wc = m[:, :3, 3] - c4 * m[:, :3, 2]
    forward = wc[:, 0] * np.cos(q[:, 0]) + wc[:, 1] * np.sin(q[:, 0])
    d_f, d_z = forward - a1, wc[:, 2] - c1
    behind_arm = np.cos(q[:, 1]) * d_f - np.sin(q[:, 1]) * d_z < 0.0
    cfx = 4 * (forward < 0.0) + 2 * behind_arm + (joints[ok, 4] < 0.0)
    out[ok] = np.column_stack([np.floor(joints[ok][:, [0, 3, 5]] / 90.0).astype(int), cfx])
    return out


def joint_speed_ratio(joints_deg: np.ndarray, reached: np.ndarray, starts: np.ndarray, timing: Timing, arm: Arm
                      ) -> np.ndarray:
    """(n,) the largest ratio of a joint's speed to its limit on the move arriving at each waypoint (0 for the
    first, for a move from or to an unreached waypoint and where the arm may reconfigure: at ``starts``, see
    :func:`segments`), the joints (n, 6) [deg] taken linear in time over each move of ``timing``."""
    n = len(joints_deg)
    speed = np.zeros(n)
    if n > 1:
        dt = np.diff(np.asarray(timing.time_s, float))
        cut = np.zeros(n - 1, bool)
        cut[np.asarray(starts[1:], int) - 1] = True
        same = reached[1:] & reached[:-1] & ~cut & (dt > 0)
        dq = np.where(same[:, None], np.abs(np.diff(joints_deg, axis=0)) / arm.speeds, 0.0)
        speed[1:] = dq.max(axis=1) / np.where(dt > 0, dt, 1.0)
    return speed


def _contact_over_speed(joints_deg: np.ndarray, reached: np.ndarray, starts: np.ndarray, timing: Timing,
                        contact_moves: np.ndarray, arm: Arm) -> float:
    """How far the fastest joint exceeds its speed limit on a contact move (``contact_moves`` (n - 1,) bool,
    :attr:`~hubopt.motion.trajectory.Trajectory.contact_moves`): ratio - 1, 0 within the limits.  The moves in
    the air are slowed to their limits afterwards (:func:`joint_limited_air`), the feed is not."""
    ratio = joint_speed_ratio(joints_deg, reached, starts, timing, arm)
    return float(max(np.max(ratio[1:][contact_moves], initial=0.0) - 1.0, 0.0))


def joint_limited_air(traj: Trajectory, timing: Timing, robot: CellReach, process: ProcessParams, cell: CellParams
                      ) -> tuple[Trajectory, Timing, CellReach, int]:
    """The program with every move in the air (landings, lifts, hops and travel) slowed to where no joint of
    the arm turns faster than its limit (its speed divided by the move's :func:`joint_speed_ratio`), timed
    again; the contact moves, whose feed is the dwell plan, are left as they are.  Returns the trajectory, its
    timing, the arm's figures with the new joint speeds and the number of moves slowed."""
    c = np.asarray(traj.contact, bool)
    air = np.concatenate([[False], ~(c[1:] & c[:-1])])               # the move arriving at k is in the air
    fast = air & (robot.speed_ratio > 1.0)
    if not fast.any():
        return traj, timing, robot, 0
    speed = np.array(traj.speed_mm_s, float, copy=True)
    speed[fast] = speed[fast] / (robot.speed_ratio[fast] * (1.0 + 1e-9))
    traj = dataclasses.replace(traj, speed_mm_s=speed)
    timing = time_parameterise(traj, process)
    starts = segments(c, traj.points_mm[:, 2])
    ratio = joint_speed_ratio(robot.joints_deg, robot.reached, starts, timing, cell.arm)
    return traj, timing, dataclasses.replace(robot, speed_ratio=ratio), int(fast.sum())


def cell_reach(traj: Trajectory, timing: Timing, process: ProcessParams, tool: ToolShape, cell: CellParams
               ) -> CellReach:
    """The cell's arm against a trajectory (see the module).  The wheel's placement is searched first: every
    rotation ``rotation_step_deg`` apart (``[cell] rotation = "auto"``) at every position of
    :meth:`~hubopt.cell.robots.CellParams.offsets`, each judged by the waypoints it leaves out of reach, then by
    how far a joint exceeds its speed limit along the contact moves, then by its worst margin, then by how little
    it moves the wheel.  Each is solved on every waypoint when all of them take at most :data:`EXACT_SOLVES`
    solves; otherwise on an even sample of the waypoints (at most :data:`SEARCH_POSES` in all the candidates'
    solves, at least 200 each; the joint speeds not judged), and the :data:`CONFIRM` best are then solved on
    every waypoint and the best of them by the same order is kept."""
    t0 = time.perf_counter()
    arm = cell.arm
    kin = arm.kinematics()
    td = tool_data(cell, tool, process)
    ee = _flange_to_tcp(td)
    n = len(traj)
    contact = np.asarray(traj.contact, bool)
    if cell.rotation == "auto":
        rotations = (cell.rotation_deg + np.arange(0.0, 360.0, cell.rotation_step_deg)) % 360.0
    else:
        rotations = np.array([cell.rotation_deg % 360.0])
    offsets = cell.offsets()
    in_wheel = wheel_poses(traj, process)
    home = np.asarray(cell.wheel_position_mm, float)
    starts = segments(contact, traj.points_mm[:, 2])
    unreached_r, margin_r = np.zeros(len(rotations)), np.full(len(rotations), -np.inf)
    best = (0, 0)
    full = {}                                   # (position, rotation) -> (poses, solution) on every waypoint
    if len(rotations) * len(offsets) > 1:
        exact = len(rotations) * len(offsets) * n <= EXACT_SOLVES
        per = n if exact else max(200, SEARCH_POSES // len(offsets))
        stride = max(1, -(-n // per))
        sample = np.arange(0, n, stride)
        cuts = segments(contact[sample], traj.points_mm[sample, 2])
        score = np.zeros((len(offsets), len(rotations), 3))      # unreached, worst margin, contact over speed
        for i, off in enumerate(offsets):
            placed = dataclasses.replace(cell, wheel_position_mm=tuple(home + off))
            for j, rot in enumerate(rotations):
                res = kin.reach(base_poses(in_wheel[sample], placed, float(rot)), arm.limits, ee_transform=ee)
                br, q, unreached, worst = choose_branches(res.joints, cuts, arm, cell)
                over = _contact_over_speed(q, br >= 0, cuts, timing, traj.contact_moves, arm) if exact else 0.0
                score[i, j] = unreached * stride, worst, over
        turn = np.abs(((rotations - cell.rotation_deg) + 180.0) % 360.0 - 180.0)
        moved = np.repeat(np.linalg.norm(offsets, axis=1), len(rotations))

        def ranked(k: np.ndarray) -> np.ndarray:
            """The placements k (flat indices) best first: fewest unreached, no joint over its speed limit along
            the contact moves (the least excess), largest worst margin, least moved."""
            return k[np.lexsort((np.tile(turn, len(offsets))[k], moved[k], -score[..., 1].ravel()[k],
                                 score[..., 2].ravel()[k], score[..., 0].ravel()[k]))]
        flat = ranked(np.arange(score[..., 0].size))
        # the sample's count is an estimate: the best few placements are solved on every waypoint, and the
        # best of those by the same order is kept (their rows of the search's figures become exact)
        if stride > 1:
            for i, j in (divmod(int(k), len(rotations)) for k in flat[:CONFIRM]):
                placed = dataclasses.replace(cell, wheel_position_mm=tuple(float(v) for v in home + offsets[i]))
                poses = base_poses(in_wheel, placed, float(rotations[j]))
                res = kin.reach(poses, arm.limits, ee_transform=ee)
                br, q, unreached, worst = choose_branches(res.joints, starts, arm, cell)
                score[i, j] = unreached, worst, _contact_over_speed(q, br >= 0, starts, timing, traj.contact_moves,
                                                                    arm)
                full[i, j] = poses, res
            flat = ranked(flat[:CONFIRM])
        best = divmod(int(flat[0]), len(rotations))
        unreached_r, margin_r = score[best[0], :, 0], score[best[0], :, 1]
    rot = float(rotations[best[1]])
    placed = dataclasses.replace(cell, wheel_position_mm=tuple(float(v) for v in home + offsets[best[0]]))
    if best in full:                            # solved on every waypoint by the search's confirmation
        poses, res = full[best]
    else:
        poses = base_poses(in_wheel, placed, rot)
        res = kin.reach(poses, arm.limits, ee_transform=ee)
    branch, joints, unreached, worst = choose_branches(res.joints, starts, arm, cell)
    reached = branch >= 0
    if len(rotations) * len(offsets) == 1:
        unreached_r[0], margin_r[0] = unreached, worst
    rows = np.arange(n)
    sigma = np.where(reached, res.sigma_min[rows, np.maximum(branch, 0)], np.nan)
    flange = poses * ee.inv()
    speed = joint_speed_ratio(joints, reached, starts, timing, arm)
    cuts = starts[1:]
    jump = (branch[cuts] != branch[cuts - 1]) | (np.nan_to_num(np.abs(joints[cuts] - joints[cuts - 1]), nan=0.0)
                                                  .max(axis=1, initial=0.0) > 90.0)
    joint_moves = cuts[jump & reached[cuts] & reached[cuts - 1]]
    return CellReach(arm.name, arm.title, rot, placed.wheel_position_mm, td, joints, branch, reached,
                     np.where(reached, _margins(joints, arm), np.nan), np.where(reached, np.abs(joints[:, 4]), np.nan),
                     sigma, speed, _confdata(joints, branch, arm, flange), contact, rotations, unreached_r, margin_r,
                     joint_moves, time.perf_counter() - t0)
