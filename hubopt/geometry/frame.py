"""The wheel frame of a model file: the axis of rotational symmetry, the styled side the face is on, and the
centre, found from the mesh by rules a user can check (:func:`find_frame`).

The wheel frame has its z axis along the wheel's axis, pointing out of the styled face, and its origin on the
axis.  ``model_to_wheel`` is the 4 x 4 rigid transform that takes the model file's coordinates (times the
scale, so in mm) to it.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import trimesh

from ..errors import InputError

log = logging.getLogger(__name__)

ROUNDNESS_TOL = 0.05
"""Largest spread of the model's outline radius about the axis ((p95 - p5) / median over 5-degree sectors) for
the model to count as round: a low-poly rim of 32 facets spreads 0.5 %, a square 41 %."""
SIDE_MARGIN = 0.1
"""The disc must lie at least this share of the width off the middle of the axial extent to tell the styled side
by its position."""
SECTORS = 72


@dataclass(frozen=True)
class WheelFrame:
    """The wheel frame of a model.

    model_to_wheel : (4, 4) rigid transform from the model file's coordinates (in mm) to the wheel frame;
    axis (3,) : the wheel's axis in the file (towards the styled face); centre_mm (3,) : a point of the axis in
    the file [mm]; roundness : spread of the outline radius (:data:`ROUNDNESS_TOL`); why : how it was found.
    """

    model_to_wheel: np.ndarray
    axis: np.ndarray
    centre_mm: np.ndarray
    roundness: float
    why: str


def _outline(points: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The points projected on the plane normal to ``axis``: (k, 2) in-plane coordinates and the plane's
    basis (2, 3)."""
    u = np.cross(axis, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 0.5:
        u = np.cross(axis, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    basis = np.vstack([u, v])
    return points @ basis.T, basis


def _circle(xy: np.ndarray) -> np.ndarray:
    """The least-squares circle's centre (2,) through ``xy`` (k, 2) (Kasa's algebraic fit)."""
    A = np.column_stack([2 * xy, np.ones(len(xy))])
    b = (xy ** 2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    return sol[:2]


def roundness(points: np.ndarray, axis: np.ndarray) -> tuple[float, np.ndarray]:
    """How round the points are about a line along ``axis``: the spread of their outline radius over the
    sectors the outline passes through (those reaching half the largest radius; (p95 - p5) / median) and the
    line's point (3,).  The centre is the circle through
    the convex hull of the projection, refitted to the outline's sector maxima (a half hub keeps its centre)."""
    from scipy.spatial import ConvexHull
    xy, basis = _outline(points, axis)
    try:
        hull = xy[ConvexHull(xy).vertices]
    except Exception:           # collinear or too few points: not a wheel about this axis
        return np.inf, np.zeros(3)
    c = _circle(hull)
    for _ in range(3):
        d = xy - c
        ang = np.floor((np.arctan2(d[:, 1], d[:, 0]) + np.pi) / (2 * np.pi) * SECTORS).astype(int) % SECTORS
        r = np.hypot(d[:, 0], d[:, 1])
        rmax = np.full(SECTORS, -1.0)
        np.maximum.at(rmax, ang, r)
        full = rmax > 0.5 * rmax.max()       # a sector the outline passes through (not a cut's sliver)
        if full.sum() < SECTORS // 3:
            return np.inf, np.zeros(3)
        top = np.zeros(SECTORS, int)
        order = np.lexsort((r, ang))
        top[ang[order]] = order           # the farthest point of each sector (last written wins)
        c = _circle(xy[top[full]])
    d = xy - c
    ang = np.floor((np.arctan2(d[:, 1], d[:, 0]) + np.pi) / (2 * np.pi) * SECTORS).astype(int) % SECTORS
    rmax = np.full(SECTORS, -1.0)
    np.maximum.at(rmax, ang, np.hypot(d[:, 0], d[:, 1]))
    rmax = rmax[rmax > 0.5 * rmax.max()]
    spread = float((np.percentile(rmax, 95) - np.percentile(rmax, 5)) / np.median(rmax))
    return spread, c @ basis


def _candidates(points: np.ndarray) -> list[tuple[np.ndarray, str]]:
    eye = np.eye(3)
    out = [(eye[i], "xyz"[i]) for i in range(3)]
    _, vecs = np.linalg.eigh(np.cov((points - points.mean(axis=0)).T))
    for i in range(3):
        v = vecs[:, i] / np.linalg.norm(vecs[:, i])
        v = v * np.sign(v[np.argmax(np.abs(v))])
        if min(np.linalg.norm(v - e[0]) for e in out[:3]) > 1e-6:
            out.append((v, "principal axis " + ",".join(f"{a:.3f}" for a in v)))
    return out


def revolution_axis(points: np.ndarray, normals: np.ndarray, iterations: int = 4) -> np.ndarray | None:
    """The axis direction (3,) of the surface of revolution that fits the oriented points best: every normal line
    of a surface of revolution meets its axis, which is linear in the axis' Pluecker coordinates (a, m),
    ``(p x n) . a + n . m = 0`` (Pottmann and Randrup 1998).  Solved by the smallest singular vector, refitted on
    the 60 % of points that fit best (spokes' walls and lug holes do not belong to the revolution).  None when
    degenerate."""
    scale = float(np.max(np.ptp(points, axis=0))) or 1.0
    p = (points - points.mean(axis=0)) / scale
    rows = np.hstack([np.cross(p, normals), normals])
    keep = np.ones(len(rows), bool)
    a = None
    for _ in range(iterations):
        _, _, vt = np.linalg.svd(rows[keep], full_matrices=False)
        x = vt[-1]
        if np.linalg.norm(x[:3]) < 1e-6:
            return None
        x = x / np.linalg.norm(x[:3])
        a = x[:3]
        res = np.abs(rows @ x)
        keep = res <= np.percentile(res, 60)
    return a * np.sign(a[np.argmax(np.abs(a))])


def _name(axis: np.ndarray) -> str:
    for i, n in enumerate("xyz"):
        for s in (1, -1):
            if np.allclose(axis, s * np.eye(3)[i], atol=1e-9):
                return ("" if s > 0 else "-") + n
    return ",".join(f"{a:.4g}" for a in axis)


def styled_side(points: np.ndarray, normals: np.ndarray, axis: np.ndarray, centre: np.ndarray,
                watertight: bool) -> tuple[int, str]:
    """+1 when the styled face is towards +``axis``, -1 when towards -axis, 0 when the mesh does not tell,
    with the reason.  The disc (the surfaces facing along the axis within 0.6 of the outer radius; its mean
    axial position, by area) lies nearer
    the styled side's end of the axial extent; a disc in the middle is judged on an open mesh by the side its
    single-sided surfaces face (game and visualisation exports model the visible side only)."""
    z = (points - centre) @ axis
    radial = (points - centre) - np.outer(z, axis)
    r = np.linalg.norm(radial, axis=1)
    lo, hi = float(z.min()), float(z.max())
    width = hi - lo
    disc = (r < 0.6 * r.max()) & (np.abs(normals @ axis) > 0.64)
    if disc.sum() < 10:
        return 0, "no surface faces along the axis"
    frac = 0.5
    if width > 0.01 * 2 * r.max():
        frac = float(np.mean((z[disc] - lo) / width))
        if abs(frac - 0.5) >= SIDE_MARGIN:
            side = 1 if frac > 0.5 else -1
            return side, f"the disc lies {max(frac, 1 - frac):.0%} of the width towards that end"
    if not watertight:
        up = int((normals[disc] @ axis > 0).sum())
        down = int(disc.sum()) - up
        if max(up, down) >= 3 * max(min(up, down), 1):
            return (1 if up > down else -1), (f"the disc lies mid-width ({frac:.0%}); its open surfaces face that "
                                              f"way ({max(up, down)} of {up + down} samples)")
    return 0, f"the disc lies mid-width ({frac:.0%} of it), so the styled side is not clear"


def _auto_axis(pts: np.ndarray, normals: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, str]:
    """The roundest candidate axis: (spread, centre (3,), axis (3,), its name)."""
    cands = _candidates(pts)
    rev = revolution_axis(pts, normals)
    if rev is not None:
        cands.append((rev, "the axis of revolution " + ",".join(f"{v:.3f}" for v in rev)))
    scored = [(roundness(pts, a), a, name) for a, name in cands]
    best = min(s[0][0] for s in scored)
    # a coordinate axis wins ties: CAD exports are usually aligned with one
    (spread, centre), a, name = next(s for s in scored if s[0][0] <= best + 0.005)
    return spread, centre, a, name


NOT_A_WHEEL = ("a wheel is round about its axis; for a plate or a test coupon set [face] part = \"any\" and give "
               "the axis towards the face with --axis")


def find_frame(mesh: trimesh.Trimesh, axis="auto", source: str = "<mesh>", samples: int = 20000,
               round_only: bool = True) -> WheelFrame:
    """The wheel frame of ``mesh`` (in mm, the model file's orientation).

    axis : "auto" (the axis of rotational symmetry among the coordinate axes and the principal axes, and the
    styled side by :func:`styled_side`), or the axis (3,) in the file pointing to the face (then the centre is
    found, and a warning names the styled side when the axis points away from it).  Raises InputError naming
    ``--axis`` when the model is not round about any candidate or the styled side is not clear; with
    ``round_only`` also when the model is not round about a given axis (naming the axis it is round about, if
    any).
    """
    pts, fi = trimesh.sample.sample_surface(mesh, samples, seed=0)
    pts = np.vstack([pts, mesh.vertices])
    normals = np.vstack([mesh.face_normals[fi], mesh.vertex_normals])
    if isinstance(axis, str) and axis == "auto":
        spread, centre, a, name = _auto_axis(pts, normals)
        if not spread <= ROUNDNESS_TOL:
            raise InputError(f"{source}: no axis about which the model is round (outline radius spreads "
                             f"{spread:.0%} at best, at most {ROUNDNESS_TOL:.0%} for a wheel); {NOT_A_WHEEL}")
        side, why = styled_side(pts, normals, a, centre, bool(mesh.is_watertight))
        if side == 0:
            raise InputError(f"{source}: the wheel's axis is {name} but {why}; pass the side of the face with "
                             f"--axis {_name(a)} or --axis {_name(-a)}")
        a = side * a
        why = f"axis {_name(a)}: the model is round about it (outline radius spread {spread:.1%}); {why}"
    else:
        a = np.asarray(axis, float)
        if a.shape != (3,) or not np.isfinite(a).all() or np.linalg.norm(a) == 0:
            raise InputError(f"wheel axis = {axis!r}: expected 'auto' or three numbers, not all zero")
        a = a / np.linalg.norm(a)
        spread, centre = roundness(pts, a)
        if (round_only and not spread <= ROUNDNESS_TOL) or not np.isfinite(spread):
            best, _, b, _ = _auto_axis(pts, normals)
            hint = (f"it is round about {_name(b)} (outline radius spread {best:.1%}): --axis {_name(b)}, --axis "
                    f"{_name(-b)} or --axis auto" if best <= ROUNDNESS_TOL else NOT_A_WHEEL)
            what = (f"has no outline seen along the axis {_name(a)} (flat or degenerate that way)"
                    if not np.isfinite(spread) else
                    f"is not round about the axis {_name(a)} (outline radius spreads {spread:.0%}, at most "
                    f"{ROUNDNESS_TOL:.0%} for a wheel)")
            raise InputError(f"{source}: the model {what}; {hint}")
        why = f"axis {_name(a)} as given (outline radius spread {spread:.1%})"
        side, side_why = styled_side(pts, normals, a, centre, bool(mesh.is_watertight))
        if side < 0:
            log.warning("%s: --axis %s points to the back: the styled face is towards %s (%s); planning the side "
                        "towards %s as given", source, _name(a), _name(-a), side_why, _name(a))
            why += f"; the styled face is towards {_name(-a)}"
    centre = np.where(np.abs(centre) < 1e-6 * max(float(np.max(mesh.extents)), 1.0), 0.0, centre)
    R = np.eye(4)
    if not np.allclose(a, [0.0, 0.0, 1.0]):
        R = trimesh.geometry.align_vectors(a, [0.0, 0.0, 1.0])
    T = np.eye(4)
    T[:3, 3] = -(R[:3, :3] @ centre)
    T[2, 3] = 0.0                     # keep the file's axial coordinate
    M = T @ R
    return WheelFrame(M, a, centre, float(spread), why)


def parse_axis(text: str, where: str = "axis"):
    """An axis as the command line and batch manifests give it: "auto", "x", "y", "z", "-x", "-y", "-z" or
    three numbers "ax,ay,az" -> "auto" or a 3-tuple; InputError naming ``where`` otherwise."""
    if text == "auto":
        return "auto"
    named = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0),
             "-x": (-1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0), "-z": (0.0, 0.0, -1.0)}
    if text in named:
        return named[text]
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        v = ()
    if len(v) != 3:
        raise InputError(f"{where} {text!r}: expected auto, x, y, z, -x, -y, -z or three numbers 'ax,ay,az'")
    return v
