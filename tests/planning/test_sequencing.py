"""Sequencing: the exact method against brute force, heuristics against the exact optimum, edge cases."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hubopt.errors import InputError
from hubopt.geometry.passes import ends_from_corners
from hubopt.params import MoveParams
from hubopt.planning.sequencing import (
    MoveModel,
    batch_costs,
    best_types,
    move_costs,
    random_ends,
    sequence,
)

MODEL = MoveModel(MoveParams(travel_mm_s=20.0, landing_mm_s=10.0, lift_mm=10.0, start_mm=(0.0, 0.0, 100.0)))


def _brute(costs, n):
    best = np.inf
    for order in itertools.permutations(range(n)):
        if n <= 5:
            for types in itertools.product(range(1, 5), repeat=n):
                t = np.ones(n, int)
                t[list(order)] = np.array(types)
                best = min(best, costs.total(order, t))
        else:
            best = min(best, float(batch_costs(costs, np.array([order]))[0]))
    return best


@settings(max_examples=20, deadline=None)
@given(n=st.integers(1, 7), seed=st.integers(0, 10_000))
def test_exact_equals_brute_force(n, seed):
    ends = random_ends(n, seed)
    costs = move_costs(ends, MODEL)
    ex = sequence(ends, MODEL, "exact")
    assert ex.optimal
    assert ex.interval_s == pytest.approx(_brute(costs, n), rel=1e-12, abs=1e-9)
    assert ex.interval_s == pytest.approx(costs.total(ex.order, ex.types), rel=1e-12)


@settings(max_examples=20, deadline=None)
@given(n=st.integers(1, 7), seed=st.integers(0, 10_000))
def test_best_types_for_an_order_equal_brute_force(n, seed):
    costs = move_costs(random_ends(n, seed), MODEL)
    order = np.random.default_rng(seed).permutation(n)
    types, c = best_types(costs, order)
    brute = min(costs.total(order, np.array(t)[np.argsort(order)]) for t in itertools.product(range(1, 5), repeat=n))
    assert c == pytest.approx(brute, rel=1e-12)
    assert costs.total(order, types) == pytest.approx(c, rel=1e-12)


@settings(max_examples=10, deadline=None)
@given(n=st.integers(2, 7), seed=st.integers(0, 10_000))
def test_heuristics_never_beat_the_optimum_nor_lose_to_plain(n, seed):
    ends = random_ends(n, seed)
    ex = sequence(ends, MODEL, "exact").interval_s
    plain = sequence(ends, MODEL, "plain").interval_s
    for method in ("heuristic", "ga_tsp"):
        s = sequence(ends, MODEL, method, seed=seed).interval_s
        assert ex - 1e-9 <= s <= plain + 1e-9


def test_zero_and_one_cell():
    empty = sequence(np.zeros((0, 4, 2, 3)), MODEL)
    assert empty.order.size == 0 and empty.interval_s == 0.0 and empty.lifts == 0
    one = sequence(random_ends(1, 3), MODEL)
    assert one.order.tolist() == [0] and one.lifts == 0 and len(one.moves) == 1
    # The type chosen starts nearest to the start position.
    ends = random_ends(1, 3)
    d = [np.linalg.norm(ends[0, t, 0] + [0, 0, 10.0] - np.array(MODEL.params.start_mm)) for t in range(4)]
    assert one.types[0] == int(np.argmin(d)) + 1


def test_same_seed_same_plan():
    ends = random_ends(11, 5)
    for method in ("heuristic", "ga_tsp"):
        a, b = sequence(ends, MODEL, method, seed=7), sequence(ends, MODEL, method, seed=7)
        assert a.order.tolist() == b.order.tolist() and a.types.tolist() == b.types.tolist()


def test_move_times_by_hand():
    a, b = np.array([0.0, 0.0, 0.0]), np.array([30.0, 40.0, 0.0])
    # 10 mm up and down at 10 mm/s (2 s) and 50 mm across at 20 mm/s (2.5 s); 70 mm in all.
    assert MODEL.time(a, b)[0] == pytest.approx(4.5)
    assert MODEL.length(a, b)[0] == pytest.approx(70.0)
    contact = MoveModel(MODEL.params, contact=lambda p, q: True)
    assert contact.time(a, b)[0] == pytest.approx(50.0 / MODEL.params.contact_feed_mm_s)
    L, T = MODEL.from_start(np.array([[0.0, 0.0, 0.0]]))
    assert L[0] == pytest.approx(90.0 + 10.0) and T[0] == pytest.approx(90.0 / 20.0 + 1.0)


def test_types_follow_pass_parity():
    fs, fe, ls, le = [0, 0], [10, 0], [0, 5], [10, 5]
    odd = ends_from_corners(fs, fe, ls, le, 3, z=0.0)
    even = ends_from_corners(fs, fe, ls, le, 2, z=0.0)
    assert np.allclose(odd[0], [[0, 0, 0], [10, 5, 0]]) and np.allclose(even[0], [[0, 0, 0], [0, 5, 0]])


def test_bad_input_refused():
    with pytest.raises(InputError, match="method"):
        sequence(random_ends(3, 0), MODEL, "lkh")
    with pytest.raises(InputError, match="at most"):
        sequence(random_ends(17, 0), MODEL, "exact")
    with pytest.raises(InputError, match="nan"):
        sequence(np.full((2, 4, 2, 3), np.nan), MODEL)
