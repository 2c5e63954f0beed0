"""The level search of closed sub-regions: exact on a small case, and over random inputs never beaten by any
admissible set of levels, with its gaps and dwell within their bounds; its batched bounded least squares against
scipy's."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear

from hubopt.errors import InputError
from hubopt.planning.levels import Hold, bounded_lstsq, search_levels

BAND = (70.0, 100.0)
DWELL = (1.0 / 50.0, 5.0)


def _bell(rows, centre, width=3.0, peak=100.0):
    return peak * np.clip(1.0 - ((rows - centre) / width) ** 2, 0.0, None)


def test_exact_small_case_prefers_the_levels_that_flatten_the_depth():
    """Two flat-topped passes cover rows 0-4 and 5-9 exactly; a pass between them with an edge spike (the
    pad pressed onto a window's edge) cannot: the search picks the two flat ones, each at dwell 85/100."""
    rows = np.arange(10.0)
    flat_a = np.where(rows < 5, 100.0, 0.0)
    flat_b = np.where(rows >= 5, 100.0, 0.0)
    spike = np.full(10, 60.0)
    spike[0] = 140.0
    cols = np.array([flat_a, spike, flat_b])
    choice = search_levels(cols, np.array([0.0, 5.0, 10.0]), np.full(10, 85.0), BAND, DWELL, 3, (2.0, 30.0))
    assert choice.levels_mm.tolist() == [0.0, 10.0]
    np.testing.assert_allclose(choice.dwell_per_mm, [0.85, 0.85], rtol=1e-6)
    assert choice.within_tol == 1.0
    assert choice.rms_um == pytest.approx(0.0, abs=1e-6)


def test_a_pass_that_grinds_outboard_of_its_rows_is_held_by_the_neighbours_limit():
    """A pass whose patch lies mostly on the neighbours' rows (a ring at a rim's lip): scored alone, its own rows
    want the slowest feed, which would grind the neighbours 5 times past the limit; held, the dwell is the
    largest that keeps them at the limit.  A row that the pass grinds past the limit at any feed leaves the
    chosen levels as they are, at the fastest feed, and says by how much."""
    own = np.full(10, 10.0)
    neighbours = np.full(10, 100.0)
    cols = np.array([own])
    free = search_levels(cols, np.array([5.0]), np.full(10, 85.0), BAND, DWELL, 1, (2.0, 30.0))
    assert free.dwell_per_mm[0] == pytest.approx(DWELL[1])
    assert neighbours[0] * free.dwell_per_mm[0] > 4 * BAND[1]
    hold = Hold(np.array([np.concatenate([own, neighbours])]), np.zeros(20), BAND[1])
    held = search_levels(cols, np.array([5.0]), np.full(10, 85.0), BAND, DWELL, 1, (2.0, 30.0), hold=hold)
    assert held.dwell_per_mm[0] == pytest.approx(BAND[1] / neighbours[0])
    assert held.over_um == 0.0
    assert held.within_tol == 0.0 and held.rms_um == pytest.approx(85.0 - 10.0 * held.dwell_per_mm[0])
    spiky = np.concatenate([np.full(10, 100.0), [1e4], np.zeros(9)])
    choice = search_levels(np.array([spiky[:10]]), np.array([0.0]), np.full(10, 85.0), BAND, DWELL, 1, (2.0, 30.0),
                           hold=Hold(np.array([spiky]), np.zeros(20), BAND[1]))
    assert choice.dwell_per_mm[0] == pytest.approx(DWELL[0])
    assert choice.over_um == pytest.approx(1e4 * DWELL[0] - BAND[1])


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 3))
def test_a_held_choice_keeps_its_levels_and_the_limit_whenever_its_fastest_feed_can(seed, max_passes):
    """Random bells with random spill onto held rows beyond the scored ones: the levels are those chosen without
    the hold; the dwell lies between theirs and the fastest feed, and keeps the limit on every held row when
    the fastest feed does (with a row at the limit when it had to be sped up)."""
    rng = np.random.default_rng(seed)
    rows = np.linspace(0.0, 30.0, 31)
    cand = np.sort(rng.choice(np.arange(0.0, 31.0, 1.0), size=6, replace=False))
    spill = np.linspace(31.0, 50.0, 20)
    peak = rng.uniform(60, 400, len(cand))
    cols = np.array([_bell(rows, c, 5.0, pk) for c, pk in zip(cand, peak)])
    held_rows = np.concatenate([rows, spill])
    H = np.array([_bell(held_rows, c + rng.uniform(0, 25), 6.0, pk * rng.uniform(0.5, 60))
                  + _bell(held_rows, c, 5.0, pk) * (held_rows <= 30) for c, pk in zip(cand, peak)])
    base = rng.uniform(0.0, 90.0, len(held_rows))
    gaps = (2.0, 20.0)
    args = (cols, cand, np.full(len(rows), 85.0), BAND, DWELL, max_passes, gaps, base[:31])
    free = search_levels(*args)
    choice = search_levels(*args, hold=Hold(H, base, BAND[1]))
    assert choice.levels_mm.tolist() == free.levels_mm.tolist()
    assert np.all(choice.dwell_per_mm >= DWELL[0] - 1e-9) and np.all(choice.dwell_per_mm <= free.dwell_per_mm + 1e-12)
    idx = [int(np.flatnonzero(cand == L)[0]) for L in choice.levels_mm]
    depth = base + H[idx].T @ choice.dwell_per_mm
    at_fastest = float(np.max(base + H[idx].T @ np.full(len(idx), DWELL[0]) - BAND[1]))
    assert float(np.max(depth - BAND[1], initial=0.0)) == pytest.approx(choice.over_um, abs=1e-6)
    # one factor s in [0, 1] from the fastest feed to the free dwell
    step = free.dwell_per_mm - DWELL[0]
    s = float(step @ (choice.dwell_per_mm - DWELL[0]) / (step @ step)) if step @ step > 0 else 1.0
    assert -1e-9 <= s <= 1 + 1e-9
    np.testing.assert_allclose(choice.dwell_per_mm, DWELL[0] + s * step, atol=1e-9)
    if at_fastest <= 0:
        assert choice.over_um == 0.0
        if s < 1 - 1e-9:
            assert depth.max() == pytest.approx(BAND[1], abs=1e-6)
    else:
        assert choice.over_um > 0


def test_gap_bounds_are_kept_and_an_impossible_bound_is_refused():
    rows = np.arange(10.0)
    cols = np.array([np.where(rows < 5, 100.0, 0.0), np.where(rows >= 5, 100.0, 0.0)])
    # The two flat passes are 10 mm apart: with gaps of at most 8 mm only one pass at a time is admissible.
    choice = search_levels(cols, np.array([0.0, 10.0]), np.full(10, 85.0), BAND, DWELL, 2, (2.0, 8.0))
    assert len(choice.levels_mm) == 1
    assert choice.within_tol == 0.5
    with pytest.raises(InputError, match="columns"):
        search_levels(cols, np.array([0.0]), np.full(10, 85.0), BAND, DWELL, 2, (2.0, 8.0))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 3), st.floats(1.0, 6.0))
def test_no_admissible_set_does_better(seed, max_passes, gap_min):
    """Brute force over every admissible set of bell-shaped passes on random levels and base depths: none has
    a larger share within the band (or the same share and a smaller RMS); the choice keeps its bounds."""
    rng = np.random.default_rng(seed)
    rows = np.linspace(0.0, 30.0, 31)
    cand = np.sort(rng.choice(np.arange(0.0, 31.0, 1.0), size=6, replace=False))
    cols = np.array([_bell(rows, c, rng.uniform(3, 8), rng.uniform(60, 400)) for c in cand])
    base = rng.uniform(0.0, 30.0, len(rows))
    aim = np.full(len(rows), 85.0)
    gaps = (gap_min, 20.0)
    choice = search_levels(cols, cand, aim, BAND, DWELL, max_passes, gaps, base)
    g = np.diff(choice.levels_mm)
    assert np.all(g >= gaps[0] - 1e-9) and np.all(g <= gaps[1] + 1e-9)
    assert np.all(choice.dwell_per_mm >= DWELL[0] - 1e-9) and np.all(choice.dwell_per_mm <= DWELL[1] + 1e-9)
    idx = [int(np.flatnonzero(cand == L)[0]) for L in choice.levels_mm]
    d = base + cols[idx].T @ choice.dwell_per_mm
    assert choice.within_tol == pytest.approx(np.mean((d >= BAND[0]) & (d <= BAND[1] + 1e-9)))
    for k in range(1, max_passes + 1):
        for combo in itertools.combinations(range(len(cand)), k):
            gg = np.diff(cand[list(combo)])
            if k > 1 and (gg.min() < gaps[0] - 1e-9 or gg.max() > gaps[1] + 1e-9):
                continue
            q = lsq_linear(cols[list(combo)].T, aim - base, bounds=DWELL, method="bvls").x
            dd = base + cols[list(combo)].T @ q
            within = np.mean((dd >= BAND[0]) & (dd <= BAND[1] + 1e-9))
            assert within <= choice.within_tol + 1e-12


def test_many_candidates_coarse_search_then_polish_is_no_worse_than_the_coarse_grid():
    """With more sets than ``max_sets`` the search runs on every s-th candidate and then moves one level at a
    time on the full grid: never worse than the coarse grid's best, within the gap bounds."""
    rows = np.linspace(0.0, 60.0, 61)
    cand = np.arange(0.0, 61.0, 1.0)
    cols = np.array([_bell(rows, c, 9.0, 300.0 + 100.0 * np.sin(c)) for c in cand])
    aim = np.full(len(rows), 85.0)
    fine = search_levels(cols, cand, aim, BAND, DWELL, 4, (4.0, 25.0), max_sets=2000)
    assert fine.tried < 5000
    stride = 1
    while sum(math.comb(len(cand[::stride]), k) for k in range(1, 5)) > 2000:
        stride += 1
    assert stride > 1
    coarse = search_levels(cols[::stride], cand[::stride], aim, BAND, DWELL, 4, (4.0, 25.0), max_sets=10 ** 9)
    assert (fine.within_tol, -fine.rms_um) >= (coarse.within_tol, -coarse.rms_um)
    g = np.diff(fine.levels_mm)
    assert np.all(g >= 4.0 - 1e-9) and np.all(g <= 25.0 + 1e-9)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 7), st.floats(0.0, 1.0))
@example(82, 5, 0.625)
@example(571, 4, 1.0)
def test_bounded_lstsq_is_scipy_s_bvls_for_every_set(seed, k, shift):
    """Random sets of k bell columns (some of them repeated: a singular normal matrix; more than 5: solved by
    bvls itself), aims from below the
    slowest feed's reach to above the fastest's, so that the bounds bind in every pattern: each set's dwell keeps
    the bounds and meets the KKT conditions of the bounded least squares (the gradient of the squared residual
    is zero on the free dwells and points out of the box on the bound ones), to rounding, so its residual is
    the least; it is no larger than that of scipy's lsq_linear (bvls), and where bvls reaches the same residual
    and the columns are independent, the dwell is bvls's (bvls can stop short of the least residual on an
    ill-conditioned set, e.g. seed 82, k 5, shift 0.625).  The KKT conditions are checked on the sets of independent
    columns: a set with a repeated column is solved by bvls, which can stop where a dwell at its upper bound has
    the gradient pointing into the box (seed 571, k 4, shift 1.0); there only the residual is compared."""
    rng = np.random.default_rng(seed)
    rows = np.linspace(0.0, 30.0, 25)
    n = 60
    cols = np.array([[_bell(rows, c, rng.uniform(3, 9), rng.uniform(20, 400)) for c in rng.uniform(0, 30, k)]
                     for _ in range(n)])                        # (n, k, m)
    cols[::7, -1] = cols[::7, 0]                                # a repeated column
    M = np.moveaxis(cols, 1, 2)
    y = rng.uniform(-20.0, 200.0 * (0.2 + shift), (n, len(rows)))
    x = bounded_lstsq(M, y, DWELL)
    assert x.shape == (n, k)
    assert np.all(x >= DWELL[0] - 1e-12) and np.all(x <= DWELL[1] + 1e-12)
    for i in range(n):
        ref = lsq_linear(M[i], y[i], bounds=DWELL, method="bvls", tol=1e-12).x
        mine, theirs = np.linalg.norm(M[i] @ x[i] - y[i]), np.linalg.norm(M[i] @ ref - y[i])
        assert mine <= theirs + 1e-9 * max(theirs, 1.0)
        grad = M[i].T @ (M[i] @ x[i] - y[i])
        scale = np.abs(M[i]).max() * np.abs(y[i]).max() * len(rows)
        low, high = x[i] <= DWELL[0] + 1e-12, x[i] >= DWELL[1] - 1e-12
        if i % 7:                                               # independent columns: one minimiser
            assert np.all(np.abs(grad[~low & ~high]) <= 1e-10 * scale)
            assert np.all(grad[low] >= -1e-10 * scale) and np.all(grad[high] <= 1e-10 * scale)
            if theirs <= mine + 1e-9 * max(mine, 1.0):
                assert np.allclose(x[i], ref, rtol=1e-7, atol=1e-9 * DWELL[1])
