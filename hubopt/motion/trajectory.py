"""The executed tool trajectory: waypoints of the whole plan (passes, in-contact connectors, lifted moves)
and their time parameterisation under the feed and acceleration limits.

A :class:`Trajectory` is a polyline of waypoints.  Waypoint k carries the speed of the move that arrives
at it (``speed_mm_s[k]``, mm/s; for k = 0 the move from the start position); a move is in contact when both
its ends are contact waypoints.  In contact, ``speed_mm_s`` is the planned feed (the dwell plan's, or the
connector feed); the executed speed follows from :func:`time_parameterise`: the largest speed profile at
or below the plan whose tangential acceleration stays within ``a_max`` (forward and backward passes,
constant acceleration between waypoints).

Landings and lifts are ramps: the tool descends onto a cell path's first point along its feed direction
from ``lift_mm`` above and ``lift_mm`` behind it, at the path's first feed, so it touches down already
moving (a tool that landed at rest would dwell, and over-grind, where it touched); it leaves the last point
the same way forwards.  Between two ramps the tool travels in the air at the travel speed.

A run that lands (or lifts) at the face's edge with the disc over a window would have the pad bottom out
there; :func:`drop_bottomed` moves its touch-down to the first waypoint where h(F) stays within the pad.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np
import shapely
from scipy.spatial.transform import Rotation

from ..errors import InputError
from ..geometry.passes import CellPath, Pass, SurfaceLifter, polyline_on_surface
from ..model.contact import DiscGrid, GapSurface, ToolFrames, approach_many, least_gaps, tool_axes, tool_frames
from ..params import MoveParams, ProcessParams
from ..planning.sequencing import Sequence

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Trajectory:
    """Waypoints of a whole plan.

    points_mm (n, 3); normals (n, 3): the surface normal under each waypoint; feed_dir (n, 3): the disc's tilt
    direction (from its centre towards its contact edge): the unit direction of travel along the surface, its
    reverse where the disc tilts to the other side (its contact edge trailing, :func:`clear_trajectory`), or a
    direction across the travel where a pass tilts the disc beside it (``Pass.tilt_dir``); it sets the tool's
    orientation only; speed_mm_s (n,): speed of the
    move arriving at each waypoint; contact (n,)
    bool: the tool presses on the face at the waypoint; cell (n,) int: the sub-region (-1 for moves between
    sub-regions).  The force while in contact is the process parameters' ``force_n``.
    """

    points_mm: np.ndarray
    normals: np.ndarray
    feed_dir: np.ndarray
    speed_mm_s: np.ndarray
    contact: np.ndarray
    cell: np.ndarray

    def __len__(self) -> int:
        return len(self.points_mm)

    @property
    def contact_moves(self) -> np.ndarray:
        """(n - 1,) bool: move k -> k + 1 is in contact."""
        return self.contact[:-1] & self.contact[1:]

    def orientations(self, params: ProcessParams) -> np.ndarray:
        """Tool orientation (n, 4) as unit quaternions (w, x, y, z) of the tool frame in the wheel frame.

        The tool frame is the disc frame {d} of :func:`hubopt.model.contact.tool_frames` with y and z turned
        over: x_t = x_d, y_t = -y_d, z_t = -z_d, so z_t points from the disc into the face (the approach
        direction, as for ABB tool data); the tilt omega about y_c is included.
        """
        _, d_axes, _ = tool_axes(self.points_mm, self.normals, self.feed_dir, params)
        x, y, z, w = Rotation.from_matrix(d_axes * np.array([1.0, -1.0, -1.0])).as_quat().T
        q = np.column_stack([w, x, y, z])
        return np.where((w < 0)[:, None], -q, q)


@dataclass(frozen=True)
class Timing:
    """Executed speeds and times of a trajectory.

    speed_mm_s (n,): speed at each waypoint; time_s (n,): arrival time; contact_s / air_s: time in contact
    and in the air [s].
    """

    speed_mm_s: np.ndarray = field(repr=False)
    time_s: np.ndarray = field(repr=False)
    contact_s: float
    air_s: float

    @property
    def total_s(self) -> float:
        return float(self.time_s[-1]) if len(self.time_s) else 0.0


def _directions(points: np.ndarray) -> np.ndarray:
    d = np.diff(points, axis=0)
    d = np.vstack([d, d[-1:]]) if len(d) else np.array([[1.0, 0.0, 0.0]])
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return d / np.where(n > 0, n, 1.0)


def _tilt(pas: Pass) -> np.ndarray:
    """The disc's tilt direction (n, 3) at the points of a pass: its own, else along the travel."""
    return _directions(pas.points_mm) if pas.tilt_dir is None else pas.tilt_dir


def build_trajectory(paths: list[CellPath], seq: Sequence, params: ProcessParams, moves: MoveParams,
                     lifter: SurfaceLifter, connector_mm_s: float | None = None) -> Trajectory:
    """The waypoints of cell paths in their sequence: passes at their planned feed (``Pass.feed_mm_s``, or
    the moves' contact feed when none is attached); between neighbouring passes a hop of ``moves.hop_mm``
    (the optimisers' profile model has no connectors, and a connector on the surface grinds a 40 mm band
    across a pass end), or with ``hop_mm = 0`` a connector on the surface at ``connector_mm_s`` (default
    V_max: the least removal); lifted moves as ramps and travel in the air.

    ``paths`` are the cell paths in visiting order; ``seq.moves[k]`` is the move into ``paths[k]``.
    """
    if len(paths) != len(seq.moves):
        raise InputError(f"{len(paths)} cell paths but {len(seq.moves)} moves in the sequence")
    v_conn = params.v_max_mm_s if connector_mm_s is None else connector_mm_s
    P, N, D, V, C, K = [], [], [], [], [], []

    def add(points, normals, speed, contact, cell, dirs=None):
        points = np.atleast_2d(points)
        P.append(points)
        N.append(np.atleast_2d(normals))
        D.append(_directions(points) if dirs is None else np.atleast_2d(dirs))
        V.append(np.broadcast_to(speed, (len(points),)).astype(float))
        C.append(np.full(len(points), contact))
        K.append(np.full(len(points), cell))

    def connect(a: Pass, b: Pass, cell: int) -> None:
        """From the end of pass a to the start of pass b: a hop, or in contact on the surface."""
        if moves.hop_mm > 0:
            da, db = _directions(a.points_mm)[-1], _directions(b.points_mm)[0]
            h = moves.hop_mm
            fa = a.feed_mm_s[-1] if a.feed_mm_s is not None else moves.contact_feed_mm_s
            add(a.end + [0.0, 0.0, h] + h * np.array([da[0], da[1], 0.0]), a.normals[-1], fa, False, cell,
                _tilt(a)[-1])
            add(b.start + [0.0, 0.0, h] - h * np.array([db[0], db[1], 0.0]), b.normals[0], moves.travel_mm_s, False,
                cell, _tilt(b)[0])
            return
        pas = polyline_on_surface(np.vstack([a.end[:2], b.start[:2]]), lifter, params.ds_mm, cell)
        if len(pas.points_mm) > 2:
            add(pas.points_mm[1:-1], pas.normals[1:-1], v_conn, True, cell)

    up = np.array([0.0, 0.0, moves.lift_mm])
    for k, cp in enumerate(paths):
        first = cp.passes[0]
        d0 = _directions(first.points_mm)[0]
        if k == 0 or seq.moves[k].lifted:
            above = first.start + up - moves.lift_mm * np.array([d0[0], d0[1], 0.0])
            if k == 0:
                add(np.asarray(moves.start_mm, float), first.normals[0], moves.travel_mm_s, False, -1, _tilt(first)[0])
            add(above, first.normals[0], moves.travel_mm_s, False, -1, _tilt(first)[0])
        else:
            connect(paths[k - 1].passes[-1], first, -1)      # a neighbour: no lift
        for j, pas in enumerate(cp.passes):
            feed = pas.feed_mm_s if pas.feed_mm_s is not None else np.full(len(pas.points_mm), moves.contact_feed_mm_s)
            add(pas.points_mm, pas.normals, feed, True, cp.cell, pas.tilt_dir)
            if j + 1 < len(cp.passes):
                connect(pas, cp.passes[j + 1], cp.cell)
        last = cp.passes[-1]
        dl = _directions(last.points_mm)[-1]
        fl = last.feed_mm_s[-1] if last.feed_mm_s is not None else moves.contact_feed_mm_s
        if k + 1 == len(paths) or seq.moves[k + 1].lifted:
            add(last.end + up + moves.lift_mm * np.array([dl[0], dl[1], 0.0]), last.normals[-1], fl, False, -1,
                _tilt(last)[-1])
    pts = np.vstack(P)
    return Trajectory(pts, np.vstack(N), np.vstack(D), np.concatenate(V), np.concatenate(C), np.concatenate(K))


def drop_bottomed(traj: Trajectory, surface: GapSurface, params: ProcessParams, grid: DiscGrid = DiscGrid(20, 90),
                  batch: int = 4) -> tuple[Trajectory, int]:
    """The trajectory without the contact waypoints at the ends of its contact runs where the pad would
    bottom out, and how many were dropped.

    Where a pass starts (or ends) at the face's edge, the tilted disc lies behind the contact point, over the
    window or past the rim, and only a sliver of the pad touches: holding the normal force there takes an
    approach h(F) above the pad's thickness H (22.8 mm against H = 10 mm at spoke pass starts on the default
    hub).  No pad compresses beyond its thickness; its backing plate would strike the edge, and the contact
    model, taken past H, grinds the edge 170 um deep.  Such a run now touches down (or lifts off) at its
    first (last) waypoint where h <= H; the ramp from the air reaches it directly.  A run with no such
    waypoint is dropped whole.  h is solved at the run ends only, ``batch`` waypoints at a time.
    """
    keep = np.ones(len(traj), bool)
    runs = contact_runs(traj.contact)                                  # [first, last] contact waypoint of each run

    def bottomed(ks: np.ndarray) -> np.ndarray:
        fr = [tool_frames(traj.points_mm[k], traj.normals[k], traj.feed_dir[k], params) for k in ks]
        h = approach_many(fr, surface, params, grid)
        return ~(h <= params.pad_thickness_mm)                  # nan (touching nothing) counts as bottomed

    # Walk in from both ends of every run, ``batch`` waypoints a round for the ends not yet settled.
    fronts = [(a, b, 1) for a, b in runs] + [(b, a, -1) for a, b in runs]     # (first, last, step)
    todo = {i: f[0] for i, f in enumerate(fronts)}              # front -> next waypoint to look at
    while todo:
        looks = {i: np.arange(k, fronts[i][1] + fronts[i][2], fronts[i][2])[:batch] for i, k in todo.items()}
        bad = bottomed(np.concatenate(list(looks.values())))
        at, todo = 0, {}
        for i, ks in looks.items():
            b = bad[at:at + len(ks)]
            at += len(ks)
            n_bad = len(b) if b.all() else int(np.argmax(~b))
            keep[ks[:n_bad]] = False
            if b.all() and ks[-1] != fronts[i][1]:
                todo[i] = int(ks[-1]) + fronts[i][2]
    dropped = int((~keep).sum())
    if dropped:
        log.info("trajectory: %d contact waypoints dropped at run ends where the pad would bottom out (h > %.1f mm)",
                 dropped, params.pad_thickness_mm)
    out = Trajectory(traj.points_mm[keep], traj.normals[keep], traj.feed_dir[keep], traj.speed_mm_s[keep],
                     traj.contact[keep], traj.cell[keep])
    return out, dropped


def overrun_edges(traj: Trajectory, region: shapely.Geometry, surface: GapSurface, clearance, params: ProcessParams,
                  length_mm: float, step_mm: float = 1.0, grid: DiscGrid = DiscGrid(20, 90)
                  ) -> tuple[Trajectory, int]:
    """The trajectory with its contact runs continued past the face's edge where they leave it with the disc's
    body behind them, and how many run ends were continued.

    A run that ends (or starts) at the face's edge with the disc's contact edge leading off the face (its tilt
    direction within 45 deg of the way out, so that the body of the disc lies behind, over the face) leaves the
    last ``L`` mm before the edge short: the footprint lies behind the contact point (``L`` its length along the
    feed, 6.75 mm on a plane with the default tool), so those points are under it for only part of its length
    (on a plate, runs 20 mm apart: 5 % of the depth inside 0-1 mm from the edge, 51 % 2-4 mm from it).  Such a
    run is continued straight on in its last tangent plane, every ``step_mm`` up to ``length_mm`` past its end,
    at its end feed, over the void while the pad still presses on the face behind: the waypoints kept are those
    up to the first where the pad touches nothing, bottoms out (h above its thickness) or the tool strikes the
    part (``clearance``).  The run's ramp into the air (or the hop) moves with its end, so it keeps its shape.
    A run that enters the face at its edge (the body over the void, where the pad's sliver presses hard) is
    left as it is.

    region : the face's projection (shapely, mm); a run's end is at the edge where the point ``step_mm`` on
    along its direction lies outside it.  surface : the whole part, for h(F)."""
    if not step_mm > 0:
        raise InputError(f"overrun step = {step_mm!r} mm: expected a positive step")
    c = np.asarray(traj.contact, bool)
    n = len(traj)
    P = traj.points_mm
    if not length_mm > 0 or not c.any():
        return traj, 0
    ends = []                                    # (waypoint, the waypoint before it in the run, sense)
    for a, b in contact_runs(c):
        if b > a:
            ends += [(b, b - 1, 1), (a, a + 1, -1)]
    ends = np.array(ends, int).reshape(-1, 3)
    if not len(ends):
        return traj, 0
    k, j = ends[:, 0], ends[:, 1]
    z = traj.normals[k]
    d = P[k] - P[j]
    d -= np.einsum("ij,ij->i", d, z)[:, None] * z                 # in the tangent plane at the end
    norm = np.linalg.norm(d, axis=1)
    ok = norm > 1e-9
    d = d / np.where(ok, norm, 1.0)[:, None]
    c_axes, _, _ = tool_axes(P[k], z, traj.feed_dir[k], params)
    leads = np.einsum("ij,ij->i", c_axes[:, :, 0], d) > np.cos(np.radians(45.0))    # the contact edge leads out
    beyond = P[k, :2] + step_mm * d[:, :2]
    off = ~shapely.contains_xy(region, beyond[:, 0], beyond[:, 1])
    pick = np.flatnonzero(ok & leads & off)
    if not len(pick):
        return traj, 0
    u = np.arange(1, int(np.floor(length_mm / step_mm + 1e-9)) + 1) * step_mm
    if not len(u) or u[-1] < length_mm - 1e-9:
        u = np.r_[u, length_mm]
    q = (P[k[pick]][:, None, :] + u[None, :, None] * d[pick][:, None, :]).reshape(-1, 3)
    kk = np.repeat(k[pick], len(u))
    frames = [tool_frames(p_, traj.normals[i], traj.feed_dir[i], params) for p_, i in zip(q, kk)]
    h = approach_many(frames, surface, params, grid)
    good = (h <= params.pad_thickness_mm) & ~clearance.collides(q, traj.normals[kk], traj.feed_dir[kk], params)
    good = good.reshape(len(pick), len(u))
    count = np.where(good.all(axis=1), len(u), np.argmin(good, axis=1))   # the clear prefix of each end
    if not count.any():
        return traj, 0
    shift = np.zeros((n, 3))                     # the ramp (or hop) into the air beside a continued end moves with it
    before: dict[int, np.ndarray] = {}           # waypoint -> the overrun points before it (a run's start) ...
    after: dict[int, np.ndarray] = {}            # ... or after it (a run's end)
    for e, m in zip(pick, count):
        if not m:
            continue
        w, _, sense = ends[e]
        (after if sense > 0 else before)[int(w)] = P[w] + u[:m, None] * d[e]
        if 0 <= w + sense < n and not c[w + sense]:
            shift[w + sense] += u[m - 1] * d[e]
    src, pts = [], []                            # for every waypoint of the result: the waypoint it copies, its point
    none = np.zeros((0, 3))
    for i in range(n):
        here = [*before.get(i, none)[::-1], P[i] + shift[i], *after.get(i, none)]
        src += [i] * len(here)
        pts += here
    src = np.array(src)
    out = Trajectory(np.array(pts), traj.normals[src], traj.feed_dir[src], traj.speed_mm_s[src], c[src],
                     traj.cell[src])
    continued = len(before) + len(after)
    log.info("trajectory: %d run ends continued past the face's edge (%d waypoints, up to %.1f mm), where the "
             "disc's body lies behind over the face", continued, len(out) - n, length_mm)
    return out, continued


def contact_runs(contact: np.ndarray) -> list[tuple[int, int]]:
    """[first, last] waypoint of every run of True in ``contact`` (n,) bool."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], np.asarray(contact, int), [0]])))
    return list(zip(edges[::2], edges[1::2] - 1))


def clear_trajectory(traj: Trajectory, clearance, params: ProcessParams, moves: MoveParams
                     ) -> tuple[Trajectory, dict]:
    """The trajectory with the tool kept clear of the part (``clearance``: a
    :class:`~hubopt.model.tool.Clearance`).

    Per contact run, the disc tilts to the side that meets the part at fewer waypoints (its ``feed_dir``
    reversed over the whole run when the other side wins: the same depth, the footprint mirrored along the
    feed).  Waypoints where that side meets the part and the other does not are ground tilted to the other
    side, as pieces of their own: the run is split where the side changes (the tool cannot swing its disc over
    while in contact), lifting ``moves.lift_mm`` off and landing again.  The waypoints that collide either way
    are left out and the run is split there too.  Returns the trajectory and counts (runs turned, waypoints
    ground tilted to the other side, waypoints left out, runs left out whole)."""
    c = np.asarray(traj.contact, bool)
    n = len(traj)
    keep = np.ones(n, bool)
    split = np.zeros(n, bool)
    feed = np.array(traj.feed_dir, float, copy=True)
    turned = flipped = 0
    for a, b in contact_runs(c):
        ks = np.arange(a, b + 1)
        hit = clearance.collides(traj.points_mm[ks], traj.normals[ks], feed[ks], params)
        if not hit.any():
            continue
        other = clearance.collides(traj.points_mm[ks], traj.normals[ks], -feed[ks], params)
        # the landing and lift-off above the run turn with its first and last waypoints
        ramp = [(k, j) for k, j in ((a - 1, 0), (b + 1, -1)) if 0 <= k < n and not c[k]]
        flip = other.sum() < hit.sum()
        if flip:
            turned += 1
            hit, other = other, hit
        side = np.full(len(ks), flip) ^ (hit & ~other)          # True: tilted to the other side
        feed[ks[side]] = -feed[ks[side]]
        for k, j in ramp:
            if side[j]:
                feed[k] = -feed[k]
        split[ks[:-1][side[1:] != side[:-1]]] = True
        flipped += int(np.sum(hit & ~other))
        keep[ks[hit & other]] = False
    counts = {"runs_turned": turned, "waypoints_turned": flipped, "waypoints_left_out": int((c & ~keep).sum()),
              "runs_left_out": 0}
    if keep.all() and not split.any():
        return replace(traj, feed_dir=feed), counts
    out, counts["runs_left_out"] = leave_out(replace(traj, feed_dir=feed), keep, moves, split)
    log.info("tool clearance: %d contact runs tilted to the other side, %d contact waypoints ground tilted to the "
             "other side from the rest of their run, %d left out where the tool would strike the part either way "
             "(%d runs whole)", turned, flipped, counts["waypoints_left_out"], counts["runs_left_out"])
    return out, counts


def leave_out(traj: Trajectory, keep: np.ndarray, moves: MoveParams, split: np.ndarray | None = None
              ) -> tuple[Trajectory, int]:
    """The trajectory without the contact waypoints where ``keep`` (n,) bool is false, each contact run split
    there, and between waypoints k and k + 1 where ``split`` (n,) bool is true at k: the tool lifts
    ``moves.lift_mm`` off the last kept waypoint and lands on the next.  Returns the trajectory and how many
    runs were left out whole."""
    c = np.asarray(traj.contact, bool)
    keep = np.asarray(keep, bool) | ~c
    cut = np.zeros(len(traj), bool) if split is None else np.asarray(split, bool)
    feed = traj.feed_dir
    left_out = 0
    up = np.array([0.0, 0.0, moves.lift_mm])
    P, N, D, V, C, K = [], [], [], [], [], []

    def add(k: int, lift: bool, speed: float | None = None) -> None:
        P.append(traj.points_mm[k] + (up if lift else 0.0))
        N.append(traj.normals[k])
        D.append(feed[k])
        V.append(traj.speed_mm_s[k] if speed is None else speed)
        C.append(bool(c[k]) and not lift)
        K.append(traj.cell[k])
    runs = {a: b for a, b in contact_runs(c)}
    k = 0
    while k < len(traj):
        if k not in runs:
            add(k, False)
            k += 1
            continue
        a, b = k, runs[k]
        pieces = []
        for p0, p1 in contact_runs(keep[a:b + 1]):
            ends = [a + p0 + i for i in np.flatnonzero(cut[a + p0:a + p1])]
            starts = [a + p0] + [e + 1 for e in ends]
            pieces += list(zip(starts, ends + [a + p1]))
        if not pieces:
            left_out += 1
        for j, (p0, p1) in enumerate(pieces):
            if j > 0:                                        # land on the next kept piece
                add(p0, True, moves.travel_mm_s)
            for i in range(p0, p1 + 1):
                add(i, False)
            if j + 1 < len(pieces):                          # lift off before the part left out
                add(p1, True, moves.landing_mm_s)
        k = b + 1
    return Trajectory(np.array(P), np.array(N), np.array(D), np.array(V, float), np.array(C, bool),
                      np.array(K, int)), left_out


def fly_ramps(traj: Trajectory, surface: GapSurface, params: ProcessParams, moves: MoveParams,
              step_mm: float = 1.0, grid: DiscGrid = DiscGrid(20, 90)) -> tuple[Trajectory, int]:
    """The trajectory with its landings and lifts flown at the landing speed where the pad is clear of the face.

    A move between the air and a contact waypoint e (a landing onto it or a lift off it) planned slower than
    ``moves.landing_mm_s`` (at the run's feed, so that the tool touches down already moving) is sampled every
    ``step_mm`` from e, the tool posed at each sample as the robot has it there (the disc's frame slerped
    between the move's ends, as in :func:`frames_along`), and its least gap to ``surface`` (the pad unloaded,
    along the tool's axis, :func:`~hubopt.model.contact.least_gaps`) found at each sample.  It is split at the sample
    nearest e beyond which every sample is more than ``moves.approach_mm`` clear: the part nearer e keeps its
    planned speed, the rest flies at the landing speed.  A move with no such sample (a hop) is left whole.
    The waypoint added takes the orientation between its move's ends (the normal and tilt direction
    interpolated), so the contact moves and every move's path are unchanged: the tool grinds the same, sooner.
    Returns the trajectory and how many moves were split."""
    c = np.asarray(traj.contact, bool)
    P = traj.points_mm
    ks = np.flatnonzero(c[:-1] ^ c[1:])                          # move k -> k + 1 between the air and a contact
    ks = ks[traj.speed_mm_s[ks + 1] < moves.landing_mm_s]
    e = np.where(c[ks], ks, ks + 1)                              # its contact end
    a = np.where(c[ks], ks + 1, ks)                              # its end in the air
    length = np.linalg.norm(P[a] - P[e], axis=1)
    count = np.floor(length / step_mm).astype(int)               # samples j = 1..count, j step_mm from e
    if not count.any():
        return traj, 0
    move_of = np.repeat(np.arange(len(ks)), count)
    j = np.arange(len(move_of)) - np.repeat(np.cumsum(count) - count, count) + 1
    u = j * step_mm / length[move_of]
    pts = P[e][move_of] + u[:, None] * (P[a] - P[e])[move_of]
    c_e, d_e, _ = tool_axes(P[e], traj.normals[e], traj.feed_dir[e], params)
    c_a, d_a, _ = tool_axes(P[a], traj.normals[a], traj.feed_dir[a], params)
    C, D = (slerp_frames(f_e[move_of], f_a[move_of], u) for f_e, f_a in ((c_e, c_a), (d_e, d_a)))
    frames = [ToolFrames(q, c_q, d_q, q - params.disc_radius_mm * d_q[:, 0]) for q, c_q, d_q in zip(pts, C, D)]
    clear = least_gaps(frames, surface, params, grid) > moves.approach_mm
    # per move: the first sample from which every sample on to the air end is clear
    split_u = np.full(len(ks), np.inf)
    bounds = np.cumsum(count)[:-1]
    for m, (cl, um) in enumerate(zip(np.split(clear, bounds), np.split(u, bounds))):
        tail = len(cl) if cl.all() else int(np.argmin(cl[::-1]))          # clear samples at the air end
        if tail:
            split_u[m] = um[len(cl) - tail]
    ok = split_u < 1.0
    ks, e, a, u_s = ks[ok], e[ok], a[ok], split_u[ok]
    if not len(ks):
        return traj, 0
    q = P[e] + u_s[:, None] * (P[a] - P[e])

    def between(v: np.ndarray) -> np.ndarray:
        """The unit vectors at q between those at e and a (the orientation the robot has there on the move)."""
        w = (1.0 - u_s)[:, None] * v[e] + u_s[:, None] * v[a]
        return w / np.linalg.norm(w, axis=1, keepdims=True)
    speed = np.array(traj.speed_mm_s, float, copy=True)
    lift = c[ks]
    speed[ks[lift] + 1] = moves.landing_mm_s                     # a lift's upper part
    q_speed = np.where(lift, traj.speed_mm_s[ks + 1], moves.landing_mm_s)   # arriving at q: a lift's lower part
    at = ks + 1                                                  # at its feed, a landing's upper part fast
    out = Trajectory(np.insert(P, at, q, axis=0), np.insert(traj.normals, at, between(traj.normals), axis=0),
                     np.insert(traj.feed_dir, at, between(traj.feed_dir), axis=0), np.insert(speed, at, q_speed),
                     np.insert(c, at, False), np.insert(traj.cell, at, traj.cell[a]))
    return out, int(len(ks))


def move_poses(traj: Trajectory, first: int, last: int, params: ProcessParams, step_mm: float = 2.0
               ) -> tuple[np.ndarray, np.ndarray]:
    """Disc frames (k, 3, 3) and centres (k, 3) [mm] every ``step_mm`` along the moves from waypoint ``first``
    to ``last``: position linear, orientation slerped between the waypoints' (as the robot moves)."""
    P = traj.points_mm[first:last + 1]
    _, d_axes, _ = tool_axes(P, traj.normals[first:last + 1], traj.feed_dir[first:last + 1], params)
    return frames_along(P, d_axes, params.disc_radius_mm, step_mm)


def frames_along(points_mm: np.ndarray, d_axes: np.ndarray, radius_mm: float, step_mm: float = 2.0
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Disc frames (k, 3, 3) and centres (k, 3) [mm] every ``step_mm`` along the polyline of TCP points
    ``points_mm`` (m, 3) with the disc frames ``d_axes`` (m, 3, 3) at its vertices: position linear, orientation
    slerped (the centre lies ``radius_mm`` from the TCP along -x_d)."""
    P = points_mm
    L = np.linalg.norm(np.diff(P, axis=0), axis=1)
    m = np.maximum(np.ceil(L / step_mm).astype(int), 1)
    move = np.concatenate([np.repeat(np.arange(len(L)), m), [max(len(P) - 2, 0)]])
    u = np.concatenate([(np.arange(m.sum()) - np.repeat(np.cumsum(m) - m, m)) / np.repeat(m, m), [1.0]])
    if len(P) == 1:
        return d_axes, P - radius_mm * d_axes[:, :, 0]
    R = slerp_frames(d_axes[move], d_axes[move + 1], u)
    c = P[move] + u[:, None] * (P[move + 1] - P[move])
    return R, c - radius_mm * R[:, :, 0]


def slerp_frames(start: np.ndarray, end: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The frames (k, 3, 3) a fraction ``u`` (k,) of the way from the frames ``start`` to ``end`` (k, 3, 3) each
    (the rotation between them scaled, as the robot interpolates orientation along a linear move)."""
    r0, r1 = Rotation.from_matrix(start), Rotation.from_matrix(end)
    return (r0 * Rotation.from_rotvec((r0.inv() * r1).as_rotvec() * np.asarray(u, float)[:, None])).as_matrix()


_ESCAPE_OFF_MM = (25.0, 50.0, 100.0)
"""How far, besides ``lift_mm``, the tool may back off along its axis before it climbs straight up, in the
search for a clear way off (or onto) a contact waypoint."""


@dataclass(frozen=True)
class AirRouting:
    """What :func:`safe_air_moves` changed: stretches rerouted, contact waypoints left out because no clear way
    led off or onto them (and of those, whole runs), stretches that had to cross high above the part."""

    rerouted: int = 0
    waypoints_left_out: int = 0
    runs_left_out: int = 0
    crossed_high: int = 0


class _Ways:
    """Clear ways off the contact waypoints of one trajectory: the tool backs off along its axis, then climbs
    straight up, its orientation held; every pose tested every 2 mm up to ``top_mm`` (where no pose of the
    tool can meet the part)."""

    def __init__(self, traj: Trajectory, clearance, params: ProcessParams, moves: MoveParams, top_mm: float):
        self.traj, self.clearance, self.params, self.top = traj, clearance, params, top_mm
        _, self.axes, _ = tool_axes(traj.points_mm, traj.normals, traj.feed_dir, params)
        self.offs = sorted({moves.lift_mm, *(d for d in _ESCAPE_OFF_MM if d > moves.lift_mm)})
        self._cache: dict[int, np.ndarray | None] = {}

    def clear(self, points: np.ndarray, axes: np.ndarray) -> bool:
        """Whether the tool is clear of the part all along the polyline ``points`` (m, 3) with frames (m, 3, 3)."""
        return not self.clearance.collides_frames(*frames_along(points, axes, self.params.disc_radius_mm)).any()

    def off(self, k: int) -> np.ndarray | None:
        """The first point of a clear way off waypoint k (backed off along its axis; straight up above it), or
        None where there is none."""
        if k not in self._cache:
            p, ax = self.traj.points_mm[k], self.axes[k]
            self._cache[k] = None
            for d in self.offs:
                q = p + d * ax[:, 2]
                if self.clear(np.array([p, q, [q[0], q[1], max(self.top, q[2])]]), np.repeat(ax[None], 3, 0)):
                    self._cache[k] = q
                    break
        return self._cache[k]

    def last_clear(self, ks: np.ndarray) -> int | None:
        """Index into ``ks`` (waypoints from a run's end inwards) of the first with a clear way off: looked for
        1, 2, 4, ... waypoints inwards (and at the last), then by bisection back towards the end; None where none
        of those has one."""
        tried = sorted({*(2 ** np.arange(int(np.log2(max(len(ks), 1))) + 1) - 1), len(ks) - 1})
        j = -1
        for i in tried:
            if i >= len(ks):
                break
            if self.off(int(ks[i])) is not None:
                while i - j > 1:
                    mid = (i + j) // 2
                    if self.off(int(ks[mid])) is not None:
                        i = mid
                    else:
                        j = mid
                return i
            j = i
        return None


def safe_air_moves(traj: Trajectory, clearance, params: ProcessParams, moves: MoveParams, safe_z_mm: float
                   ) -> tuple[Trajectory, AirRouting]:
    """The trajectory with every stretch of moves in the air that would strike the part (``clearance``, tested
    every 2 mm with the orientation slerped, landing and lift-off included) routed over it.

    First the direct way: back along the tool's axis off the last contact waypoint, past ``lift_mm`` up to
    ``safe_z_mm`` (so the housing moves along itself, never sideways past what stands beside it; straight up
    where the axis lies almost flat), across at that height (where the tool turns), and in along the next
    contact waypoint's axis onto it, with a stop ``lift_mm`` before it.  Where that strikes, each end gets the
    shortest clear way off it (backed off along its axis by ``lift_mm`` or 25, 50, 100 mm, then straight up),
    and the crossing between them runs at ``safe_z_mm``, higher, or where nothing of the tool can meet the part
    (:attr:`~hubopt.model.tool.Clearance.reach_mm` above its top), whichever is lowest and clear.  Where no way
    leads off (or onto) a run's end, the run is shortened to its last waypoint that has one (looked for 1, 2,
    4, ... waypoints inwards, then by bisection), or left out whole: that area is not ground.  Returns the
    trajectory and what changed."""
    top = safe_z_mm - moves.lift_mm + clearance.reach_mm + 1.0
    left, whole = 0, 0
    for _ in range(4):
        ways = _Ways(traj, clearance, params, moves, top)
        keep = _ends_with_a_way(traj, ways, safe_z_mm, moves)
        if keep.all():
            break
        left += int((~keep).sum())
        traj, w = leave_out(traj, keep, moves)
        whole += w
    else:
        ways = _Ways(traj, clearance, params, moves, top)
    routed, done, high = _route(traj, ways, params, moves, safe_z_mm)
    out = AirRouting(done, left, whole, high)
    if done or left:
        log.info("tool clearance: %d stretches in the air routed over the part (at z = %.1f mm, %d higher); %d "
                 "contact waypoints left out where no clear way leads off or onto them (%d runs whole)", done,
                 safe_z_mm, high, left, whole)
    return routed, out


def _stretches(traj: Trajectory) -> list[tuple[int, int]]:
    """[first, last] waypoint of every stretch in the air."""
    return contact_runs(~np.asarray(traj.contact, bool))


def _direct(traj: Trajectory, ways: _Ways, a: int, b: int, safe_z_mm: float, lift_mm: float) -> list[tuple]:
    """The direct way over the stretch [a, b] as rows (source waypoint, point): back off the last contact
    waypoint along its axis, up to ``safe_z_mm`` (along the axis, or straight up where it lies almost flat),
    across, and in along the next one's axis."""
    n = len(traj)

    def over(q: np.ndarray, ax: np.ndarray) -> np.ndarray:
        if ax[2] < 0.2:
            ax = np.array([0.0, 0.0, 1.0])
        return q + max(safe_z_mm - float(q[2]), 0.0) / ax[2] * ax
    rows: list[tuple] = []
    if a > 0:
        off = traj.points_mm[a - 1] + lift_mm * ways.axes[a - 1][:, 2]
        rows += [(a - 1, off), (a - 1, over(off, ways.axes[a - 1][:, 2]))]
    else:
        rows += [(a, traj.points_mm[a]), (a, over(traj.points_mm[a], np.array([0.0, 0.0, 1.0])))]
    if b < n - 1:
        on = traj.points_mm[b + 1] + lift_mm * ways.axes[b + 1][:, 2]
        rows += [(b + 1, over(on, ways.axes[b + 1][:, 2])), (b + 1, on)]
    return rows


def _rows_clear(traj: Trajectory, ways: _Ways, a: int, b: int, rows: list[tuple]) -> bool:
    """Whether the way ``rows`` over the stretch [a, b], from the contact waypoint before it to the one after
    it, is clear."""
    ks = [k for k, _ in rows]
    pts = [q for _, q in rows]
    if a > 0:
        ks, pts = [a - 1] + ks, [traj.points_mm[a - 1]] + pts
    if b < len(traj) - 1:
        ks, pts = ks + [b + 1], pts + [traj.points_mm[b + 1]]
    return ways.clear(np.array(pts), ways.axes[np.array(ks)])


def _ends_with_a_way(traj: Trajectory, ways: _Ways, safe_z_mm: float, moves: MoveParams) -> np.ndarray:
    """(n,) bool: the waypoints kept when every run's end next to a striking stretch, whose direct way strikes
    too, is moved back to its last waypoint with a clear way off (or onto) it."""
    c = np.asarray(traj.contact, bool)
    keep = np.ones(len(traj), bool)
    runs = contact_runs(c)
    first_of = {b: a for a, b in runs}
    last_of = {a: b for a, b in runs}
    n = len(traj)
    for a, b in _stretches(traj):
        lo, hi = max(a - 1, 0), min(b + 1, n - 1)
        if ways.clear(traj.points_mm[lo:hi + 1], ways.axes[lo:hi + 1]):
            continue
        if _rows_clear(traj, ways, a, b, _direct(traj, ways, a, b, safe_z_mm, moves.lift_mm)):
            continue
        ends = []
        if a > 0:
            ends.append(np.arange(a - 1, first_of[a - 1] - 1, -1))
        if b < n - 1:
            ends.append(np.arange(b + 1, last_of[b + 1] + 1))
        for ks in ends:
            i = ways.last_clear(ks)
            keep[ks if i is None else ks[:i]] = False
    return keep | ~c


def _route(traj: Trajectory, ways: _Ways, params: ProcessParams, moves: MoveParams, safe_z_mm: float
           ) -> tuple[Trajectory, int, int]:
    """The trajectory with each striking stretch routed (see :func:`safe_air_moves`); returns it, the number of
    stretches routed and of those that cross above ``safe_z_mm``."""
    c = np.asarray(traj.contact, bool)
    n = len(traj)
    rows: list = []                          # (source waypoint, its point moved or None: its own, contact)
    done = high = 0
    pos = 0
    for a, b in _stretches(traj):
        rows += [(k, None, bool(c[k])) for k in range(pos, a)]
        pos = b + 1
        lo, hi = max(a - 1, 0), min(b + 1, n - 1)
        if ways.clear(traj.points_mm[lo:hi + 1], ways.axes[lo:hi + 1]):
            rows += [(k, None, False) for k in range(a, b + 1)]
            continue
        done += 1
        way = _direct(traj, ways, a, b, safe_z_mm, moves.lift_mm)
        if not _rows_clear(traj, ways, a, b, way):
            high_way = _high_way(traj, ways, a, b, safe_z_mm)
            if high_way is None:
                log.warning("tool clearance: no clear way over the stretch of waypoints %d-%d (an end has none); it "
                            "keeps the direct way, which strikes the part", a, b)
            else:
                way = high_way
                high += int(max(q[2] for _, q in way) > safe_z_mm + 1e-6)
        rows += [(k, q, False) for k, q in way]
    rows += [(k, None, bool(c[k])) for k in range(pos, n)]
    if not done:
        return traj, 0, 0
    ks = np.array([k for k, _, _ in rows], int)
    pts = traj.points_mm[ks].copy()
    moved = np.array([q is not None for _, q, _ in rows])
    pts[moved] = [q for _, q, _ in rows if q is not None]
    speed = traj.speed_mm_s[ks].copy()
    speed[moved] = moves.travel_mm_s
    contact = np.array([ct for _, _, ct in rows], bool)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9])     # no zero-length move
    ks, pts, speed, contact = ks[keep], pts[keep], speed[keep], contact[keep]
    return Trajectory(pts, traj.normals[ks], traj.feed_dir[ks], speed, contact, traj.cell[ks]), done, high


def _high_way(traj: Trajectory, ways: _Ways, a: int, b: int, safe_z_mm: float) -> list[tuple] | None:
    """The way over the stretch [a, b] by the ends' clear ways off and a crossing at ``safe_z_mm``, half way
    to the height where nothing of the tool can meet the part, or that height: the lowest that is clear (rows
    as in :func:`_direct`); None where an end has no clear way."""
    n = len(traj)
    e = ways.off(a - 1) if a > 0 else traj.points_mm[0]
    s = ways.off(b + 1) if b < n - 1 else None
    if e is None or (b < n - 1 and s is None):
        return None
    ke = a - 1 if a > 0 else 0
    for z in (safe_z_mm, 0.5 * (safe_z_mm + ways.top), ways.top):
        up_e = np.array([e[0], e[1], max(z, e[2])])
        rows = [(ke, e), (ke, up_e)]
        if s is not None:
            rows += [(b + 1, np.array([s[0], s[1], max(z, s[2])])), (b + 1, s)]
        if z == ways.top or _rows_clear(traj, ways, a, b, rows):
            return rows
    return None


def turn_speed_caps(traj: Trajectory, params: ProcessParams, max_turn_deg_s: float) -> np.ndarray:
    """(n,) the fastest feed [mm/s] at each waypoint at which the tool turns no faster than ``max_turn_deg_s``
    along the contact moves beside it: a move of length L over which the tool frame turns by the angle a allows
    max_turn * L / a; a waypoint takes the least of its moves' (never below ``v_min_mm_s``; the process's
    ``v_max_mm_s`` where it does not bind, and away from contact)."""
    n = len(traj)
    caps = np.full(n, float(params.v_max_mm_s))
    if n < 2:
        return caps
    rot = Rotation.from_quat(traj.orientations(params), scalar_first=True)
    angle = (rot[:-1].inv() * rot[1:]).magnitude()
    length = np.linalg.norm(np.diff(traj.points_mm, axis=0), axis=1)
    move = np.where(traj.contact_moves & (angle > 1e-12),
                    np.radians(max_turn_deg_s) * length / np.maximum(angle, 1e-12), np.inf)
    caps[:-1] = np.minimum(caps[:-1], move)
    caps[1:] = np.minimum(caps[1:], move)
    return np.maximum(caps, params.v_min_mm_s)


def turn_limited(traj: Trajectory, params: ProcessParams, max_turn_deg_s: float) -> Trajectory:
    """The trajectory with each contact waypoint's speed held to :func:`turn_speed_caps`."""
    caps = turn_speed_caps(traj, params, max_turn_deg_s)
    speed = np.where(traj.contact, np.minimum(traj.speed_mm_s, caps), traj.speed_mm_s)
    return replace(traj, speed_mm_s=speed)


def time_parameterise(traj: Trajectory, params: ProcessParams) -> Timing:
    """Executed speeds and times: in contact the largest profile at or below the planned speeds with
    |dv/dt| <= A_max (boundary speeds of a contact run free: the ramps match them); in the air the planned
    speed of each move."""
    n = len(traj)
    v = np.array(traj.speed_mm_s, float, copy=True)
    v = np.minimum(v, np.where(traj.contact, params.v_max_mm_s, np.inf))
    if (v <= 0).any() or not np.isfinite(v).all():
        k = int(np.flatnonzero((v <= 0) | ~np.isfinite(v))[0])
        raise InputError(f"waypoint {k}: planned speed {traj.speed_mm_s[k]!r} mm/s; expected a positive speed")
    ds = np.linalg.norm(np.diff(traj.points_mm, axis=0), axis=1)
    cm = traj.contact_moves
    v = np.sqrt(_accelerate_within(v ** 2, 2.0 * params.a_max_mm_s2 * ds, traj.contact))
    dt = np.empty(n - 1)
    dt[cm] = 2.0 * ds[cm] / (v[:-1][cm] + v[1:][cm])
    air = ~cm
    dt[air] = ds[air] / traj.speed_mm_s[1:][air]
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return Timing(v, t, float(dt[cm].sum()), float(dt[air].sum()))


def _accelerate_within(v2: np.ndarray, reach: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """(n,) squared speeds [mm^2/s^2] lowered to the largest profile at or below ``v2`` (n,) whose square grows
    or falls by at most ``reach`` (n - 1,) = 2 A_max ds over each move within a contact run (``contact`` (n,)
    bool, :func:`contact_runs`).

    Along a run with c the running sum of ``reach``, the forward pass w_k = min(w_k, w_(k-1) + reach) is
    w_k = c_k + min over j <= k of (w_j - c_j), and the backward pass its mirror: two cumulative minima per
    run."""
    w = np.array(v2, float, copy=True)
    for a, b in contact_runs(contact):
        if b > a:
            c = np.r_[0.0, np.cumsum(reach[a:b])]
            run = np.minimum.accumulate(w[a:b + 1] - c) + c
            w[a:b + 1] = np.minimum.accumulate((run + c)[::-1])[::-1] - c
    return w


def acceleration(traj: Trajectory, timing: Timing) -> np.ndarray:
    """(n - 1,) tangential acceleration [mm/s^2] of each contact move (0 for moves in the air)."""
    ds = np.linalg.norm(np.diff(traj.points_mm, axis=0), axis=1)
    v = timing.speed_mm_s
    a = np.where(ds > 0, (v[1:] ** 2 - v[:-1] ** 2) / (2 * np.where(ds > 0, ds, 1.0)), 0.0)
    return np.where(traj.contact_moves, a, 0.0)


def share_slowness(v2_start: np.ndarray, v2_end: np.ndarray) -> np.ndarray:
    """Mean slowness [s/mm] over a stretch whose squared speed [mm^2/s^2] goes linearly in the arc length
    (constant acceleration) from ``v2_start`` to ``v2_end`` (arrays of one shape): exactly 2 / (v_a + v_b)."""
    return 2.0 / (np.sqrt(v2_start) + np.sqrt(v2_end))


@dataclass(frozen=True)
class PoseSamples:
    """Tool poses sampled along the contact moves of a trajectory, by the midpoint rule.

    points_mm (k, 3), normals (k, 3) (interpolated between the move's ends), dirs (k, 3): the move's unit
    direction, reversed where the waypoint's ``feed_dir`` opposes it (the disc tilted to the other side); move
    (k,) int: the index k of the move k -> k + 1 that holds the pose; u (k,): its place along
    the move (0 at waypoint k, 1 at k + 1); length_mm (k,): the length of the move that the pose stands for;
    azimuth_rad (k,): the waypoint's tilt direction from ``dirs`` [rad] (0 but where the disc tilts beside the
    pass, :func:`hubopt.model.contact.tool_axes`).
    """

    points_mm: np.ndarray = field(repr=False)
    normals: np.ndarray = field(repr=False)
    dirs: np.ndarray = field(repr=False)
    move: np.ndarray = field(repr=False)
    u: np.ndarray = field(repr=False)
    length_mm: np.ndarray = field(repr=False)
    azimuth_rad: np.ndarray = field(repr=False)

    def frames(self, params: ProcessParams) -> list:
        """The tool's frames (:class:`~hubopt.model.contact.ToolFrames`) at the poses: {c} along ``dirs``, the
        disc tilted at ``azimuth_rad``."""
        return [tool_frames(p, n, d, params, a)
                for p, n, d, a in zip(self.points_mm, self.normals, self.dirs, self.azimuth_rad)]

    def ends(self, traj: "Trajectory") -> tuple[np.ndarray, np.ndarray]:
        """The fractions (ua, ub) of its move at which each pose's share begins and ends."""
        a = traj.points_mm
        half = 0.5 * self.length_mm / np.linalg.norm(a[self.move + 1] - a[self.move], axis=1)
        return self.u - half, self.u + half

    def dwell_s(self, traj: "Trajectory", speed_mm_s: np.ndarray) -> np.ndarray:
        """Time [s] spent over each pose's share with ``speed_mm_s`` (at the waypoints) and v^2 linear along a
        move (constant acceleration): exactly 2 l / (v_a + v_b), v_a, v_b the speeds at the share's ends."""
        v0, v1 = speed_mm_s[self.move] ** 2, speed_mm_s[self.move + 1] ** 2
        ua, ub = self.ends(traj)
        return self.length_mm * share_slowness(v0 + (v1 - v0) * ua, v0 + (v1 - v0) * ub)

    def __len__(self) -> int:
        return len(self.move)


def contact_poses(traj: Trajectory, step_mm: float) -> PoseSamples:
    """Poses every ``step_mm`` [mm] (at most) along the contact moves of ``traj``, at the midpoints of equal
    parts of each move."""
    if not step_mm > 0:
        raise InputError(f"pose step = {step_mm!r} mm: expected a positive step")
    a = traj.points_mm
    k = np.flatnonzero(traj.contact_moves)
    seg = a[k + 1] - a[k]
    L = np.linalg.norm(seg, axis=1)
    k, seg, L = k[L > 0], seg[L > 0], L[L > 0]
    m = np.maximum(np.ceil(L / step_mm).astype(int), 1)
    move = np.repeat(k, m)
    first = np.repeat(np.cumsum(m) - m, m)
    u = (np.arange(len(move)) - first + 0.5) / np.repeat(m, m)
    n = traj.normals[move] * (1 - u)[:, None] + traj.normals[move + 1] * u[:, None]
    d = np.repeat(seg / L[:, None], m, axis=0)
    # The disc tilts to the side its waypoint's feed_dir says (reversed where clear_trajectory turned a run, across
    # the move where its pass tilts the disc beside it).
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    t = traj.feed_dir[move]
    side = np.where(np.einsum("ij,ij->i", t, d) < 0, -1.0, 1.0)
    d = d * side[:, None]
    azimuth = np.arctan2(np.einsum("ij,ij->i", t, np.cross(n, d)), np.einsum("ij,ij->i", t, d))
    azimuth = np.where(np.abs(azimuth) < np.radians(10.0), 0.0, azimuth)     # along the travel, up to slerp
    return PoseSamples(a[move] + u[:, None] * (a[move + 1] - a[move]), n, d, move, u, np.repeat(L / m, m), azimuth)
