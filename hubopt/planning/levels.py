"""Pass levels of a ring-shaped (closed) sub-region by discrete search over its cross profiles.

The greedy spacing planner places a sub-region's passes one after another, each for the strip it adds, and
its first pass where it starts.  Where the face ends beside a pass, the cross profile is far from a bell: a
pass some 10 mm inside a window's edge presses the pad onto the edge and grinds it deeper than the middle of
its path, while a pass just inside the edge grinds the edge at a fraction of its peak (on a dish the patch
shifts outwards).  Which levels keep the whole cross-section within tolerance then depends on all the passes
together, which a pass-by-pass choice does not see.  For a closed sub-region, whose profile table is one
station, this module tries every set of levels on a grid (each with the feeds that fit the aimed depth best in
the least-squares sense, bounded by the feed limits) and keeps the one with the largest share of the
sub-region's rows within tolerance (on a coarser grid, then level by level, when there are too many sets).
The chosen set's feeds then keep the over-grind limit on every row of material its passes reach, its own and
its neighbours' (a :class:`Hold`): they are sped up until the limit holds, or to the fastest feed.  The limit
only sets the feed: the levels are those of the best set by the rows' score (the cross-section is a model, and
the feed refinement plans the feed on the face again).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

from ..errors import InputError


@dataclass(frozen=True)
class Hold:
    """Rows whose depth must stay at or under a limit: columns (c, h) [um mm/s], the depth at the h rows of a
    pass at each candidate level per unit feed rate (as the scored columns); base_um (h,): depth already
    there; limit_um: the highest depth allowed [um] (a number or (h,))."""

    columns: np.ndarray
    base_um: np.ndarray
    limit_um: float | np.ndarray


@dataclass(frozen=True)
class LevelChoice:
    """The chosen levels (k,) [mm], their uniform dwell (k,) [s/mm], the share of the rows within tolerance
    and the RMS deviation from the aimed depth [um] of the cross-section model, how many sets were tried, and
    how far the hold's rows are left over their limit [um]: 0 when the feeds keep it, else the excess at the
    fastest feed."""

    levels_mm: np.ndarray
    dwell_per_mm: np.ndarray
    within_tol: float
    rms_um: float
    tried: int
    over_um: float = 0.0


_PATTERNS = 243
"""The most patterns of free and bound variables that :func:`bounded_lstsq` tries on the normal equations: up to
5 passes (3^5); a set of more is solved by scipy's bvls (the patterns' loop is slower there, measured at 9)."""

_CHUNK = 4096
"""Sets of levels scored at once by :func:`search_levels` (bounds the (sets, rows, passes) arrays it builds)."""


def bounded_lstsq(M: np.ndarray, y: np.ndarray, bounds: tuple[float, float]) -> np.ndarray:
    """The x (n, k) that minimises ||M[i] x - y||, lo <= x <= hi, for each of the n matrices M (n, m, k) with a
    few columns, y (m,) or (n, m): the same problem as scipy's ``lsq_linear(M[i], y, bounds)`` (which solves the
    sets it leaves, see below), solved for all at once.

    The problem is convex; where M[i] has full column rank its minimiser is unique and is the point that meets
    the KKT conditions for one pattern of the k variables (free within the bounds, or at one bound with the
    gradient pointing out of the box).  With at most ``_PATTERNS`` patterns (3^k), they are solved in turn on
    the normal equations, the fewest variables at a bound first, and each set takes the first whose point meets
    them.  Sets of more columns, sets whose normal matrix is near singular (eigenvalue ratio under 1e-10) and
    sets that meet no pattern within rounding are solved by ``lsq_linear`` (bvls) one by one."""
    M = np.asarray(M, float)
    n, m, k = M.shape
    y = np.broadcast_to(np.asarray(y, float), (n, m))
    lo, hi = float(bounds[0]), float(bounds[1])
    x, solved = _on_patterns(M, y, lo, hi) if 3 ** k <= _PATTERNS else (np.zeros((n, k)), np.zeros(n, bool))
    for i in np.flatnonzero(~solved):
        x[i] = lsq_linear(M[i], y[i], bounds=(lo, hi), method="bvls").x
    return x


def _on_patterns(M: np.ndarray, y: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`bounded_lstsq`'s KKT patterns for M (n, m, k), y (n, m): x (n, k) and which sets (n,) bool it
    solved (the rest: near singular, or no pattern met within rounding)."""
    n, _, k = M.shape
    G = np.einsum("nmi,nmj->nij", M, M)
    b = np.einsum("nmi,nm->ni", M, y)
    x = np.zeros((n, k))
    eig = np.linalg.eigvalsh(G) if n else np.ones((0, k))
    singular = eig[:, 0] <= 1e-10 * np.maximum(eig[:, -1], 1e-300)
    solved = np.zeros(n, bool)
    tol = 1e-9 * np.maximum(np.abs(b).max(axis=1, initial=0.0), 1e-300)[:, None]
    span = 1e-12 * max(abs(lo), abs(hi), 1.0)
    # 0: free, 1: at lo, 2: at hi; the fewest at a bound first
    for pattern in sorted(itertools.product((0, 1, 2), repeat=k), key=lambda pat: sum(v > 0 for v in pat)):
        idx = np.flatnonzero(~singular & ~solved)
        if not len(idx):
            break
        pat = np.array(pattern)
        free, fixed = np.flatnonzero(pat == 0), np.flatnonzero(pat != 0)
        xs = np.tile(np.where(pat == 1, lo, hi).astype(float), (len(idx), 1))
        Gi = G[idx]
        if len(free):
            rhs = b[idx][:, free] - np.einsum("nij,nj->ni", Gi[:, free][:, :, fixed], xs[:, fixed])
            xs[:, free] = np.linalg.solve(Gi[:, free][:, :, free], rhs[..., None])[..., 0]
        grad = np.einsum("nij,nj->ni", Gi, xs) - b[idx]                # of 0.5 ||M x - y||^2
        meets = np.all(np.where(pat == 0, (xs >= lo - span) & (xs <= hi + span),
                                np.where(pat == 1, grad >= -tol[idx], grad <= tol[idx])), axis=1)
        x[idx[meets]] = np.clip(xs[meets], lo, hi)
        solved[idx[meets]] = True
    return x, solved


def search_levels(columns: np.ndarray, candidates_mm: np.ndarray, aim_um: np.ndarray, band_um: tuple[float, float],
                  dwell_bounds: tuple[float, float], max_passes: int, gap_bounds_mm: tuple[float, float],
                  base_um: np.ndarray | None = None, max_sets: int = 20_000, hold: Hold | None = None
                  ) -> LevelChoice:
    """The set of at most ``max_passes`` levels out of ``candidates_mm`` (c,) [mm] (increasing), no two closer
    than ``gap_bounds_mm[0]`` nor further than ``gap_bounds_mm[1]``, whose bounded least-squares dwell brings
    the most rows into ``band_um`` = (lowest, highest) depth [um] (ties: the smaller RMS deviation from
    ``aim_um``).

    Every set is tried when there are at most ``max_sets``; else every set on every s-th candidate (the
    smallest s that keeps within ``max_sets``), and then each level of the best is moved in turn to the best
    candidate between its neighbours until none moves.
    columns (c, m) [um mm/s]: the depth at the m rows of a pass at each candidate level per unit feed rate
    (the cross profile, with the arc's length factor); aim_um (m,): the aimed depth; base_um (m,): depth
    already there; dwell_bounds [s/mm]: (1 / V_max, 1 / slowest feed).

    hold: rows that must stay at or under their limit.  The chosen set's least-squares dwell q is moved towards
    the fastest feed, q_min + s (q - q_min) with the largest s in [0, 1] that keeps them; its share within the
    band and RMS are those of that dwell, and ``over_um`` what is left over the limit at s = 0.
    """
    C = np.asarray(columns, float)
    cand = np.asarray(candidates_mm, float)
    if C.ndim != 2 or C.shape[0] != len(cand) or len(cand) == 0:
        raise InputError(f"search_levels: columns of shape {C.shape} for {len(cand)} candidate levels")
    base = np.zeros(C.shape[1]) if base_um is None else np.asarray(base_um, float)
    aim = np.broadcast_to(np.asarray(aim_um, float), base.shape)
    lo_b, hi_b = band_um
    tried = 0
    if hold is not None:
        H = np.asarray(hold.columns, float)
        if H.ndim != 2 or H.shape[0] != len(cand):
            raise InputError(f"search_levels: hold columns of shape {H.shape} for {len(cand)} candidate levels")
        room = np.broadcast_to(np.asarray(hold.limit_um, float), H.shape[1:]) - np.asarray(hold.base_um, float)

    def held(combo, q):
        """The dwell sped up until the hold rows keep their limit, and the excess left [um]."""
        if hold is None:
            return q, 0.0
        Mh = H[list(combo)].T
        fast = np.full(len(q), dwell_bounds[0])
        at_fast, extra = Mh @ fast, Mh @ (q - fast)
        over = at_fast + extra > room + 1e-9
        if over.any():
            with np.errstate(divide="ignore", invalid="ignore"):
                s = np.min(np.where(extra[over] > 0, (room[over] - at_fast[over]) / extra[over], 1.0))
            q = fast + np.clip(s, 0.0, 1.0) * (q - fast)
        excess = float(np.max(Mh @ q - room, initial=0.0))
        return q, excess if excess > 1e-9 else 0.0          # a row held at its limit, to rounding

    def figures(M: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(share of the rows within the band, - RMS deviation from the aim [um]) (n,) of dwells q (n, k) of sets
        whose columns are M (n, m, k)."""
        d = base + (M @ q[:, :, None])[:, :, 0]
        return np.mean((d >= lo_b) & (d <= hi_b + 1e-9), axis=1), -np.sqrt(np.mean((d - aim) ** 2, axis=1))

    def score(combos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For sets (n, k) of candidate indices: those within the gap limits (their rows in ``combos``) and the
        figures (n',) of each one's bounded least-squares dwell."""
        nonlocal tried
        if combos.shape[1] > 1:
            gaps = np.diff(cand[combos], axis=1)
            fits = (gaps.min(axis=1) >= gap_bounds_mm[0] - 1e-9) & (gaps.max(axis=1) <= gap_bounds_mm[1] + 1e-9)
            combos = combos[fits]
        tried += len(combos)
        M = np.moveaxis(C[combos], 1, 2)                                # (n', m, k)
        return (combos, *figures(M, bounded_lstsq(M, aim - base, dwell_bounds)))

    def better(combos: np.ndarray, best):
        """``best`` = ((share, - RMS), set) replaced by the best of ``combos`` (n, k) if that is better (the first
        of equals in their order)."""
        for chunk in range(0, len(combos), _CHUNK):
            kept, share, neg_rms = score(combos[chunk:chunk + _CHUNK])
            if not len(kept):
                continue
            top = np.flatnonzero(share == share.max())
            i = int(top[np.argmax(neg_rms[top])])
            if best is None or (float(share[i]), float(neg_rms[i])) > best[0]:
                best = ((float(share[i]), float(neg_rms[i])), tuple(int(c) for c in kept[i]))
        return best

    def sets(n):
        return sum(math.comb(n, k) for k in range(1, max_passes + 1))
    stride = 1
    while sets(len(range(0, len(cand), stride))) > max_sets:
        stride += 1
    best = None
    for k in range(1, max_passes + 1):
        best = better(np.array(list(itertools.combinations(range(0, len(cand), stride), k)), int).reshape(-1, k), best)
    if best is None:
        raise InputError("search_levels: no set of levels fits the gap limits")
    if stride > 1:
        moved = True
        while moved:
            moved = False
            for i in range(len(best[1])):
                combo = list(best[1])
                left = combo[i - 1] + 1 if i > 0 else 0
                right = combo[i + 1] if i + 1 < len(combo) else len(cand)
                trials = np.array([combo[:i] + [j] + combo[i + 1:] for j in range(left, right) if j != combo[i]],
                                  int).reshape(-1, len(combo))
                moved_to = better(trials, best)
                if moved_to is not best:
                    best, moved = moved_to, True
    combo = list(best[1])
    # The chosen set's dwell solved again on its own by scipy's bvls: the sets are compared on the batched
    # solution, which agrees with it to rounding, and the plan takes the one solver's answer either way.
    q = lsq_linear(C[combo].T, aim - base, bounds=dwell_bounds, method="bvls").x
    q, over = held(combo, q)
    within, neg_rms = figures(C[combo].T[None], q[None])
    return LevelChoice(cand[combo], np.asarray(q, float), float(within[0]), -float(neg_rms[0]), tried, over)
