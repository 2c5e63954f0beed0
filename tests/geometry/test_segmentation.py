"""Sweep-line segmentation: the paper's rules as properties over random regions, exact counts on shapes
with known answers, and refusals of bad input."""
from __future__ import annotations

import random

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon, box

from hubopt.errors import InputError
from hubopt.geometry.segmentation import Arcs, LevelSet, Lines, decompose, overlaps, segment


@st.composite
def regions(draw):
    """A star-shaped outline about the origin with up to three disjoint holes inside it."""
    k = draw(st.integers(5, 12))
    angles = np.sort(np.array(draw(st.lists(st.floats(0, 2 * np.pi), min_size=k, max_size=k, unique=True))))
    radii = np.array(draw(st.lists(st.floats(40, 100), min_size=k, max_size=k)))
    outer = Polygon(np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])).buffer(0)
    if outer.geom_type != "Polygon" or outer.area < 500:
        outer = Point(0, 0).buffer(60)
    holes = []
    for _ in range(draw(st.integers(0, 3))):
        cx, cy = draw(st.floats(-60, 60)), draw(st.floats(-60, 60))
        rad = draw(st.floats(4, 15))
        if draw(st.booleans()):
            h = Point(cx, cy).buffer(rad, 16)
        else:
            h = box(cx - rad, cy - rad / 2, cx + rad, cy + rad / 2)
        if outer.buffer(-3).contains(h) and all(h.distance(o) > 3 for o in holes):
            holes.append(h)
    region = outer.difference(shapely.union_all(holes)) if holes else outer
    return region


families = st.one_of(st.floats(0, np.pi).map(Lines), st.just(Arcs()))


def _check_partition(seg):
    keys = [s.key for s in seg.segments]
    assert len(set(keys)) == len(keys)
    in_cells = [s.key for c in seg.cells for s in c.segments]
    assert sorted(in_cells) == sorted(keys)            # no segment lost, none twice


@settings(max_examples=25, deadline=None)
@given(region=regions(), family=families)
def test_cells_follow_the_papers_rules(region, family):
    seg = segment(region, family, 2.0)
    _check_partition(seg)
    for cell in seg.cells:
        curves = [s.curve for s in cell.segments]
        assert curves == list(range(curves[0], curves[0] + len(curves)))   # one segment per consecutive curve
        for q, p in zip(cell.segments[:-1], cell.segments[1:]):
            assert overlaps(p, q, family)


@settings(max_examples=15, deadline=None)
@given(region=regions(), family=families, seed=st.integers(0, 2 ** 31))
def test_result_does_not_depend_on_input_order(region, family, seed):
    seg = segment(region, family, 2.0)
    per_level = [[s for s in seg.segments if s.curve == k] for k in range(len(seg.levels))]
    rng = random.Random(seed)
    for lv in per_level:
        rng.shuffle(lv)
    shuffled = decompose(per_level, family)
    as_sets = lambda cells: sorted(tuple(sorted(s.key for s in c.segments)) for c in cells)  # noqa: E731
    assert as_sets(shuffled) == as_sets(seg.cells)


@pytest.mark.parametrize("angle", [0.0, 0.3, np.pi / 2, 2.5])
def test_convex_shapes_give_one_cell(angle):
    assert len(segment(box(0, 0, 120, 70), Lines(angle), 1.0).cells) == 1
    assert len(segment(Point(10, 5).buffer(50), Lines(angle), 1.0).cells) == 1


def _annulus(k_windows: int, through: bool = False):
    ring = Point(0, 0).buffer(150, 256).difference(Point(0, 0).buffer(50, 256))
    if k_windows == 0:
        return ring
    r0, r1 = (40, 160) if through else (80, 120)
    band = Point(0, 0).buffer(r1, 256).difference(Point(0, 0).buffer(r0, 256))
    spokes = shapely.union_all([shapely.LineString([(0, 0), (200 * np.cos(a), 200 * np.sin(a))]).buffer(10)
                                for a in 2 * np.pi * np.arange(k_windows) / k_windows])
    return ring.difference(band.difference(spokes))


@pytest.mark.parametrize("k", [3, 5, 6])
def test_annulus_with_windows_and_arcs(k):
    """Windows inside the band: the inner ring, k spokes, the outer ring = k + 2 cells.  Windows cut
    through both rings: the region is k separate spokes = k cells.  No windows: 1 cell (full circles)."""
    assert len(segment(_annulus(k), Arcs(), 1.0).cells) == k + 2
    assert len(segment(_annulus(k, through=True), Arcs(), 1.0).cells) == k
    assert len(segment(_annulus(0), Arcs(), 1.0).cells) == 1


def test_annulus_and_straight_lines():
    """Straight lines across an annulus: the cap above the hole, the two sides beside it, the cap below
    = 4 cells; likewise a rectangle with a hole in the middle."""
    assert len(segment(_annulus(0), Lines(0.0), 1.0).cells) == 4
    assert len(segment(_annulus(0), Lines(1.0), 1.0).cells) == 4
    assert len(segment(box(0, 0, 100, 60).difference(box(40, 20, 60, 40)), Lines(0.0), 1.0).cells) == 4


def test_user_level_set_matches_arcs():
    region = _annulus(5)
    user = LevelSet(lambda x, y: np.hypot(x, y), grid_mm=1.0)
    assert len(segment(region, user, 2.0).cells) == len(segment(region, Arcs(), 2.0).cells) == 7


def test_bad_regions_refused():
    with pytest.raises(InputError, match="empty"):
        segment(Polygon(), Lines(0.0), 1.0)
    with pytest.raises(InputError, match="smaller than the tool"):
        segment(box(0, 0, 0.4, 0.3), Arcs(), 0.01, min_width_mm=75.0)
    with pytest.raises(InputError, match="spacing"):
        segment(box(0, 0, 100, 100), Lines(0.0), 0.0)
