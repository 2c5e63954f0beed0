"""Cross profiles: the footprint integrated along the feed, P(v) [um mm/s] at the offset v [mm] across the
pass, per unit dwell per mm.  As a 1-D profile (a plane), or as a :class:`ProfileTable` P(L, v) (and along
the pass, P(t, L, v)) measured on the face where the profile changes with the pass's level and station.
Their cubic B-splines (CasADi, exact derivatives) are the depth model of the spacing NLPs."""
from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import InputError, SolveError
from ..geometry.passes import SurfaceLifter
from ..model.contact import solve_contact
from ..model.removal import Footprint, footprint
from ..params import ProcessParams


def zero_tails(v: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Profiles on offsets v (n,) [mm] (P (n,) or (k, n)) with four zero points on each side out to
    +-400 mm (or further), so that their B-splines stay 0 beyond the footprint instead of swinging."""
    v = np.asarray(v, float)
    right = np.array([v[-1] + 2.0, v[-1] + 10.0, max(100.0, v[-1] + 20.0), max(400.0, v[-1] + 100.0)])
    left = np.array([v[0] - 2.0, v[0] - 10.0, min(-100.0, v[0] - 20.0), min(-400.0, v[0] - 100.0)])
    pad = [(0, 0)] * (np.ndim(P) - 1) + [(4, 4)]
    return np.concatenate([left[::-1], v, right]), np.pad(np.asarray(P, float), pad)


def cross_profile(fp: Footprint) -> tuple[np.ndarray, np.ndarray]:
    """(v [mm], P(v) [um mm/s]): the footprint integrated along the feed, with zero tails to +-400 mm."""
    return zero_tails(fp.v_mm, fp.pass_profile(1.0))


@dataclass(frozen=True)
class ProfileTable:
    """Cross profiles that change with the path's level (curvature across the feed, a rim or bore under
    the patch) and, when ``t`` is given, along the path (a window or hole that the patch reaches at some
    stations only): P[i, j] (or P[k, i, j] at station ``t[k]``) [um mm/s] for a path at ``levels_mm[i]``
    at the offset ``v_mm[j]`` = phi - L [mm].  Its cubic B-spline in (L, v) (one per sample, linear between
    samples in t) is the depth model of :class:`SpacingModel`, differentiable in the level.

    t : (nt,) increasing stations [the run's t units] of the samples along the path, or None
    period : the period of t for a closed path (2 pi for a full circle), 0 for an open one
    """

    levels_mm: np.ndarray
    v_mm: np.ndarray
    P: np.ndarray
    t: np.ndarray | None = None
    period: float = 0.0

    def __post_init__(self) -> None:
        shape = (len(self.levels_mm), len(self.v_mm))
        if self.t is not None:
            shape = (len(self.t),) + shape
        if np.shape(self.P) != shape or len(self.levels_mm) < 2:
            raise InputError(f"ProfileTable: P has shape {np.shape(self.P)}, expected {shape} with at least 2 "
                             "levels")
        if self.t is not None and (len(self.t) < 1 or np.any(np.diff(self.t) <= 0)):
            raise InputError("ProfileTable: t must be one or more increasing stations")

    def wrap(self, t: np.ndarray) -> np.ndarray:
        """Stations t brought into the samples' range: one period for a closed path, clipped for an open one."""
        t = np.asarray(t, float)
        t0 = float(self.t[0])
        if self.period > 0:
            return t0 + np.mod(t - t0, self.period)
        return np.clip(t, t0, float(self.t[-1]))

    def bracket(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(k0, k1, a): the samples either side of stations t and the weight of k1 (linear in t; a closed
        path's last sample is followed by its first, one period on)."""
        ts = np.asarray(self.t, float)
        tw = self.wrap(t)
        n = len(ts)
        if n == 1:
            z = np.zeros(np.shape(tw), int)
            return z, z, np.zeros(np.shape(tw))
        knots = np.append(ts, ts[0] + self.period) if self.period > 0 else ts
        k0 = np.clip(np.searchsorted(knots, tw, side="right") - 1, 0, len(knots) - 2)
        a = (tw - knots[k0]) / (knots[k0 + 1] - knots[k0])
        return k0, (k0 + 1) % n, np.clip(a, 0.0, 1.0)

    def weights(self, t: np.ndarray) -> np.ndarray:
        """(len(t), nt): the linear-interpolation weights of the samples at stations t."""
        k0, k1, a = self.bracket(t)
        W = np.zeros((len(k0), len(self.t)))
        np.add.at(W, (np.arange(len(k0)), k0), 1.0 - a)
        np.add.at(W, (np.arange(len(k0)), k1), a)
        return W

    def interpolant(self, name: str = "P2", sample: int | None = None) -> ca.Function:
        """The cubic B-spline P([L; v]) [um mm/s] of the table, or of its sample ``sample`` (CasADi, exact
        derivatives).  Along t the samples are interpolated linearly (:meth:`weights`): t is no variable."""
        P = np.asarray(self.P, float) if sample is None else np.asarray(self.P, float)[sample]
        if P.ndim != 2:
            raise InputError("ProfileTable.interpolant: a table with stations t needs the sample's index")
        return ca.interpolant(name, "bspline", [np.asarray(self.levels_mm, float).tolist(),
                                                np.asarray(self.v_mm, float).tolist()], P.ravel(order="F").tolist())

    @functools.cached_property
    def splines(self) -> list[ca.Function]:
        """One B-spline per sample (one in all when the table has no t), built once per table: the spacing
        model and the pipeline's depth prediction of a sub-region share them."""
        if self.t is None:
            return [self.interpolant()]
        return [self.interpolant(f"P2_{k}", k) for k in range(len(self.t))]

    @functools.cached_property
    def batched(self) -> list["Batched"]:
        """The :attr:`splines` evaluated on many points at once (:class:`Batched`), built once per table."""
        return [Batched(f) for f in self.splines]


def profile_interpolant(profile) -> ca.Function | list[ca.Function]:
    """The cubic B-spline of a cross profile: P(v) of (v [mm], P [um mm/s]), P([L; v]) of a table, or a
    list of them (one per sample) of a table with stations."""
    if isinstance(profile, ProfileTable):
        return profile.splines[0] if profile.t is None else profile.splines
    v, P = profile
    return ca.interpolant("P", "bspline", [np.asarray(v, float).tolist()], np.asarray(P, float).tolist())


class Batched:
    """A CasADi Function of one column (d, 1) evaluated on many columns (d, N): by maps of it built once per
    size class (powers of two from 64 to 4096; longer inputs in chunks), not once per call."""

    CHUNK = 4096

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self._maps: dict[int, ca.Function] = {}

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """Values (N,) at the columns of X (d, N)."""
        X = np.atleast_2d(np.asarray(X, float))
        N = X.shape[1]
        out = np.empty(N)
        for a in range(0, N, self.CHUNK):
            n = min(self.CHUNK, N - a)
            size = max(64, 1 << (n - 1).bit_length())
            if size not in self._maps:
                self._maps[size] = self.fn.map(size)
            Xp = np.repeat(X[:, a:a + 1], size, axis=1)          # padded with the chunk's first column
            Xp[:, :n] = X[:, a:a + n]
            out[a:a + n] = np.asarray(self._maps[size](Xp)).ravel()[:n]
        return out


def profile_function(profile, fn=None):
    """A numpy function (L [mm], v [mm], t=None) -> P [um mm/s] of the same B-splines the NLPs use (``fn``,
    built when not given; 1-D profiles ignore L and t, 2-D tables t; a table's level is held inside its
    range; a table with stations interpolates its samples linearly in t, at its first sample if t is None;
    a table's splines and their maps are its own, built once: :attr:`ProfileTable.batched`)."""
    if not isinstance(profile, ProfileTable):
        one = Batched(profile_interpolant(profile) if fn is None else fn)
        return lambda L, x, t=None: one(np.ravel(np.asarray(x, float))[None, :])
    fns = profile.batched
    lo, hi = float(profile.levels_mm[0]), float(profile.levels_mm[-1])

    def at(k, L, v):
        return fns[k](np.vstack([L, v])) if v.size else np.zeros(0)

    def f2(L, v, t=None):
        v = np.ravel(np.asarray(v, float))
        L = np.clip(np.broadcast_to(L, v.shape), lo, hi)
        if profile.t is None:
            return at(0, L, v)
        k0, k1, a = profile.bracket(np.broadcast_to(profile.t[0] if t is None else t, v.shape))
        out = np.zeros(v.size)
        for k in np.unique(np.concatenate([k0, k1])):
            m0, m1 = k0 == k, k1 == k
            m = m0 | m1
            w = np.where(m0[m], 1.0 - a[m], 0.0) + np.where(m1[m], a[m], 0.0)
            out[m] += w * at(k, L[m], v[m])
        return out
    return f2


def profile_table(family, t_samples, lo: float, hi: float, lifter: SurfaceLifter, surface, params: ProcessParams,
                  plane_profile: tuple[np.ndarray, np.ndarray], step_mm: float = 4.0, period: float = 0.0,
                  azimuth_rad: float = 0.0, spacing_mm: float = 1.0) -> ProfileTable:
    """Cross profiles P(t, L, v) [um mm/s] measured on the face: at levels every ``step_mm`` from lo - 2 to
    hi + 2 mm and at each station of ``t_samples`` (a number: one station, and a table without t), the tool
    is posed (lifted point, face normal, feed along the sweep curve), h solved against ``surface`` and the
    footprint integrated along the feed on the surface; v is the offset across the sweep curves in the
    wheel plane.  So curvature across the feed (which shifts the tilted disc's patch, some 20 mm on a hub's
    dish), and a rim, window or bore under part of the patch (which raises the pressure on
    what is left), enter the plan where they are.  Where the tool cannot be posed, the plane's profile
    stands in.  ``period``: 2 pi for the stations of a closed arc; ``azimuth_rad``: the disc's tilt azimuth
    from the feed (:func:`~hubopt.model.contact.tool_axes`); ``spacing_mm``: the footprints' grid [mm] (the
    profiles' offsets are half of it apart)."""
    from ..model.contact import DiscGrid, tool_frames
    v_pl, P_pl = plane_profile
    inner = v_pl[np.abs(v_pl) < 60]
    v = np.arange(np.floor(inner.min()) - 20.0, np.ceil(inner.max()) + 20.0 + 1e-9, spacing_mm / 2)
    levels = np.linspace(lo - 2.0, hi + 2.0, max(int(np.ceil((hi - lo + 4.0) / step_mm)) + 1, 4))
    ts = np.atleast_1d(np.asarray(t_samples, float))
    T, LV = np.meshgrid(ts, levels, indexing="ij")
    pts, nrm, hit = lifter.lift(family.strip_xy(T.ravel(), LV.ravel()))
    along, across = family.directions(T.ravel())
    plane_row = np.interp(v, v_pl, P_pl)
    rows = np.tile(plane_row, (T.size, 1))
    for k, (t, L) in enumerate(zip(T.ravel(), LV.ravel())):
        if L <= family.min_level_mm or not hit[k]:
            continue
        try:
            fr = tool_frames(pts[k], nrm[k], np.array([along[k, 0], along[k, 1], 0.0]), params, azimuth_rad)
            c = solve_contact(fr, surface, params, DiscGrid(30, 180))
            fp = footprint(c, params, spacing_mm, surface, oversample=2)
        except (InputError, SolveError):
            continue
        dphi = fp.v_mm * float(fr.c_axes[:2, 1] @ across[k])
        o = np.argsort(dphi)
        rows[k] = np.interp(v, dphi[o], fp.pass_profile(1.0)[o], left=0.0, right=0.0)
    vv, P = zero_tails(v, rows.reshape(len(ts), len(levels), len(v)))
    if np.ndim(t_samples) == 0:
        return ProfileTable(levels, vv, P[0])
    return ProfileTable(levels, vv, P, ts, period)
