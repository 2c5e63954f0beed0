"""The dwell NLP: limits met, agreement with the LP when acceleration is free, constant feed on a plane,
infeasible targets refused, determinism, explicit solver failure."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hubopt.errors import InfeasibleTarget, InputError, SolveError
from hubopt.paper.dwell import DwellPlanner, plan_dwell
from hubopt.paper.strip import strip_case
from hubopt.params import ProcessParams
from hubopt.planning.limits import acceleration

TOL = 1e-6


@pytest.fixture(scope="module")
def case(params):
    return strip_case(params, 60, spacing_mm=0.5, half_width_mm=3.0)


@pytest.fixture(scope="module")
def paper_planner(case, params):
    return DwellPlanner(case.w, params, "paper")


@pytest.fixture(scope="module")
def target_planner(case, params):
    return DwellPlanner(case.w, params, "target")


def _wavy(case, mean, amp, period):
    return mean + amp * np.sin(2 * np.pi * case.points_mm[:, 0] / period)


def _limits_met(plan, limit_um, params):
    assert np.all(plan.depth_um <= limit_um * (1 + TOL) + 1e-9)
    assert np.all(plan.dwell_s >= params.dt_min_s * (1 - TOL))
    assert np.all(np.abs(acceleration(plan.dwell_s, params.ds_mm)) <= params.a_max_mm_s2 * (1 + TOL))
    assert plan.max_violation <= TOL


@settings(max_examples=8, deadline=None)
@given(mean=st.floats(40, 120), amp=st.floats(0, 30), period=st.floats(15, 80))
def test_paper_plans_meet_limits(paper_planner, case, params, mean, amp, period):
    target = _wavy(case, mean, amp, period)
    plan = paper_planner.solve(target)
    _limits_met(plan, target, params)
    # The LP without acceleration limits bounds the objective from below.
    assert plan.objective >= plan.lp_bound - 1e-9 * abs(plan.lp_bound)


@settings(max_examples=8, deadline=None)
@given(mean=st.floats(40, 120), amp=st.floats(0, 30), period=st.floats(15, 80))
def test_target_plans_meet_limits(target_planner, case, params, mean, amp, period):
    target = _wavy(case, mean, amp, period)
    plan = target_planner.solve(target)
    _limits_met(plan, target + params.max_over_um, params)


def test_free_acceleration_matches_the_lp(case):
    params = ProcessParams(a_max_mm_s2=1e9)
    planner = DwellPlanner(case.w, params, "paper")
    plan = planner.solve(80.0)
    lp = planner.solve_lp(80.0)
    assert plan.objective == pytest.approx(lp.objective, rel=1e-6)
    assert plan.lp_gap < 1e-6


def test_uniform_target_on_a_plane_gives_constant_feed(params):
    """Away from the ends the feed is constant.  The footprint lies behind the contact point only, so the
    last ~30 path points ring while the plan meets the target at the path's far end (a one-sided kernel);
    the first 10 and last 35 points are left out."""
    n = 100
    long_case = strip_case(params, n, spacing_mm=0.5, half_width_mm=3.0)
    mid = slice(10, n - 35)
    for mode in ("paper", "target"):
        feed = DwellPlanner(long_case.w, params, mode).solve(80.0).feed_mm_s[mid]
        assert feed.max() - feed.min() < 1e-4 * feed.mean()
        # ... at the feed that one pass needs for 80 um (the peak per pass is ~39 um at 10 mm/s).
        assert 4.5 < feed.mean() < 5.5


def test_unreachable_target_is_refused(paper_planner, target_planner, params):
    with pytest.raises(InfeasibleTarget) as exc:
        paper_planner.solve(2.0)
    assert exc.value.points.size > 0
    assert np.all(exc.value.least_depth_um > 2.0)
    assert "V_max" in str(exc.value)
    strict = DwellPlanner(target_planner.w, ProcessParams(max_over_um=0.0), "target")
    with pytest.raises(InfeasibleTarget):
        strict.solve(2.0)


def test_same_input_same_plan(case, params):
    a = plan_dwell(case.w, 80.0, params, mode="target")
    b = plan_dwell(case.w, 80.0, params, mode="target")
    assert np.array_equal(a.dwell_s, b.dwell_s)


def test_resolve_without_rebuild_equals_fresh_build(case, params, target_planner):
    t2 = _wavy(case, 90.0, 10.0, 40.0)
    target_planner.solve(80.0)
    again = target_planner.solve(t2)
    fresh = DwellPlanner(case.w, params, "target").solve(t2)
    assert np.allclose(again.dwell_s, fresh.dwell_s, rtol=1e-8)


def test_ipopt_failure_is_explicit(case, params):
    planner = DwellPlanner(case.w, params, "target", ipopt_options={"ipopt.max_iter": 1})
    with pytest.raises(SolveError) as exc:
        planner.solve(80.0)
    assert "Maximum_Iterations" in exc.value.status
    assert exc.value.last_iterate.shape == (case.w.shape[0],)


def test_slsqp_baseline_agrees_on_a_small_case(params):
    small = strip_case(params, 30, spacing_mm=1.0, half_width_mm=3.0)
    planner = DwellPlanner(small.w, params, "paper")
    ip = planner.solve(80.0)
    for grad in (True, False):
        sq = planner.solve_slsqp(80.0, gradients=grad)
        if sq.success:
            assert ip.objective <= sq.objective + 1e-6 * abs(sq.objective)
            assert sq.max_violation < 1e-6


def test_bad_options_refused(case, params):
    with pytest.raises(InputError, match="mode"):
        DwellPlanner(case.w, params, "fast")
    with pytest.raises(InputError, match="method"):
        plan_dwell(case.w, 80.0, params, method="cobyla")
    with pytest.raises(InputError, match="wanted depth"):
        DwellPlanner(case.w, params).solve(np.nan)


def test_time_weight_shortens_the_plan(case, params, target_planner):
    slow = target_planner.solve(80.0)
    fast = DwellPlanner(case.w, params, "target", time_weight=2000.0).solve(80.0)
    assert fast.time_s < slow.time_s
    assert dataclasses.asdict(fast)["mode"] == "target"
