"""The whole-face feed refinement: its linear model against an exact pass profile and the simulator, its NLP
against an independent bounded least-squares solver, its limits; and the simulator's reach on a curved face."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear

from hubopt.errors import InputError
from hubopt.geometry.cloud import FaceCloud
from hubopt.model.contact import DiscGrid, Plane, plane_frames, solve_contact
from hubopt.model.removal import footprint
from hubopt.motion.refine import feed_model, mend_feed, refine_feed
from hubopt.motion.trajectory import time_parameterise
from hubopt.params import ProcessParams
from hubopt.pipeline.plan import plan_hub, simulate_plan
from hubopt.verify.simulate import simulate

from ..helpers import FAST, straight_pass

P = ProcessParams()
PLANE = Plane(np.zeros(3), np.array([0.0, 0.0, 1.0]))


def test_feed_model_of_a_straight_pass_is_the_pass_profile():
    """At constant feed, away from the pass's ends, the model's depth across the pass, averaged over the
    points' place between two poses, is the footprint's pass profile (the footprint integrated along the
    feed): an exact answer on a plane.  At a single place the rate's jump at the disc's rim, sampled every
    0.5 mm, makes it up to 6 % of the peak off (measured; 2 % at 0.1 mm); the pipeline's coarser disc grid
    for h adds 1 %."""
    v, step = 10.0, 0.5
    traj = straight_pass(-120.0, 120.0, 0.0, v)
    fp = footprint(solve_contact(plane_frames(P), PLANE, P), P, 0.25)
    across = fp.v_mm[::6]
    phase = np.arange(10) * step / 10
    X, Y = np.meshgrid(phase, across)
    pts = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    model = feed_model(traj, PLANE, pts, P, step_mm=step, grid=DiscGrid())     # h as the footprint's
    got = model.depth(np.full(len(model.waypoints), 1.0 / v)).reshape(X.shape).mean(axis=1)
    want = fp.pass_profile(v)[::6]
    assert want.max() > 10.0
    np.testing.assert_allclose(got, want, atol=0.01 * want.max())
    # The grinding time is the length over the feed.
    assert model.grinding_s(np.full(len(model.waypoints), 1.0 / v)) == pytest.approx(240.0 / v, rel=1e-9)


def test_feed_model_agrees_with_the_simulator_on_a_varying_feed():
    """A feed that slows from 20 to 0.5 mm/s and speeds up again at the acceleration limit (v^2 changes by
    2 A_max l per move: 9-fold in speed over the slowest 1 mm moves).  The model's time over each pose's
    share is exact for v^2 linear along a move, so its grinding time is the time parameterisation's to
    1e-9.  Its depth, one pose per 1 mm move, is within 1.5 % of the peak of the simulator's with poses
    every 0.125 mm (measured 0.85 %: the rate is averaged evenly over the share, the time is not); slowness
    linear along a move is more than 5 % off (measured 9.9 %)."""
    x = np.arange(-100.0, 100.0 + 1e-9, 1.0)
    traj = straight_pass(-100.0, 100.0, 0.0, np.where(np.abs(x) < 10.0, 0.5, 20.0))
    timing = time_parameterise(traj, P)
    assert timing.speed_mm_s.min() == pytest.approx(0.5) and timing.speed_mm_s.max() == pytest.approx(20.0)
    ys = np.linspace(-30, 30, 13)
    xs = np.linspace(-40, 40, 41)
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    model = feed_model(traj, PLANE, pts, P, step_mm=1.0)
    sigma = 1.0 / timing.speed_mm_s[model.waypoints]
    assert model.grinding_s(sigma) == pytest.approx(timing.contact_s, rel=1e-9)
    got = model.depth(sigma)
    sim = simulate(traj, timing, FaceCloud(pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)), 1.0), P, None, 0.125)
    peak = sim.depth_um.max()
    assert peak > 100.0
    np.testing.assert_allclose(got, sim.depth_um, atol=0.015 * peak)
    sigma_linear = np.asarray(model.A @ (0.5 * (model.Wa + model.Wb) @ sigma)).ravel()
    assert np.abs(sigma_linear - sim.depth_um).max() > 0.05 * peak


def test_refinement_matches_bounded_least_squares_and_keeps_the_limits():
    """With a loose acceleration limit and no time term, the refinement is nearly a bounded least-squares
    problem in the poses' slowness (its relaxation, each pose free; a lower bound): Ipopt reaches the optimum
    of scipy's lsq_linear (an independent solver) to 0.1 %, with the feed planned at every 3rd waypoint.
    With the paper's acceleration limit the refined speeds are ones that the time parameterisation leaves as
    they are, with v^2 linear between the knots."""
    traj = straight_pass(-80.0, 80.0, 0.0, 10.0)
    timing = time_parameterise(traj, P)
    xs = np.arange(-60.0, 60.1, 4.0)
    pts = np.column_stack([xs, np.full(len(xs), 8.0), np.zeros(len(xs))])
    model = feed_model(traj, PLANE, pts, P)
    aim = P.target_depth_um + 5.0
    loose = dataclasses.replace(P, a_max_mm_s2=1e6)
    _, ref = refine_feed(traj, timing, model, loose, aim_um=5.0, time_weight=0.0)
    A = model.A.toarray()
    lsq = lsq_linear(A, np.full(len(pts), aim), bounds=(1.0 / P.v_max_mm_s, 1.0 / 0.2), tol=1e-12)
    best = np.mean((A @ lsq.x - aim) ** 2)
    got = np.mean((ref.depth_after_um - aim) ** 2)
    assert got <= best * 1.001 + 1e-9
    assert ref.after.rms_um < ref.before.rms_um

    refined, ref = refine_feed(traj, timing, model, P, aim_um=5.0, time_weight=0.0)
    executed = time_parameterise(refined, P)
    np.testing.assert_allclose(executed.speed_mm_s, refined.speed_mm_s, rtol=1e-6)
    # The feed is planned at knots every 3rd waypoint (1 mm apart here), v^2 linear between: equal steps.
    steps = np.diff(refined.speed_mm_s ** 2)
    assert np.ptp(steps) > 1.0
    for j in range(0, len(steps) - 2, 3):
        np.testing.assert_allclose(steps[j:j + 3], steps[j], atol=1e-9 * P.v_max_mm_s ** 2)
    assert np.all(refined.speed_mm_s <= P.v_max_mm_s * (1 + 1e-9))
    assert np.mean((ref.depth_after_um - aim) ** 2) < np.mean((ref.depth_before_um - aim) ** 2)


def test_over_grind_stage_holds_every_point_under_the_limit():
    """Face points across one straight pass, and a row of edge points along it that the mean square does not
    count: the mean square alone leaves the pass's flat top above wanted + over-grind and the edge points far
    above it; the over-grind stage (weight 1000, margin 2 um) holds every point, the edge points too, under
    the limit less the margin (to 0.2 um: the penalty is no hard row), at a mean square no better than the
    mean square's own optimum.  The statistics count the area's points only."""
    traj = straight_pass(-80.0, 80.0, 0.0, 10.0)
    timing = time_parameterise(traj, P)
    xs, ys = np.arange(-40.0, 40.1, 4.0), np.arange(-24.0, 24.1, 2.0)
    X, Y = np.meshgrid(xs, ys)
    pts = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    edge = np.column_stack([xs + 2.0, np.full(len(xs), 1.0), np.zeros(len(xs))])
    model = feed_model(traj, PLANE, pts, P, held_mm=edge)
    area = model.in_area
    assert area.sum() == len(pts) and (~area).sum() == len(edge)
    lim = P.target_depth_um + P.max_over_um
    _, ls = refine_feed(traj, timing, model, P, aim_um=5.0, time_weight=0.0)
    assert ls.depth_after_um[area].max() > lim + 5.0
    assert ls.depth_after_um[~area].max() > lim + 20.0
    assert ls.after.max_over_um == pytest.approx(ls.depth_after_um[area].max() - lim)
    assert ls.held_after.max_over_um == pytest.approx(ls.depth_after_um[~area].max() - lim)
    refined, held = refine_feed(traj, timing, model, P, aim_um=5.0, time_weight=0.0, over_weight=1000.0,
                                over_margin_um=2.0)
    assert held.depth_after_um.max() <= lim - 2.0 + 0.2
    assert held.after.max_over_um == 0.0 and held.held_after.max_over_um == 0.0
    aim = P.target_depth_um + 5.0
    assert (np.mean((held.depth_after_um[area] - aim) ** 2)
            >= np.mean((ls.depth_after_um[area] - aim) ** 2) - 1e-9)
    np.testing.assert_allclose(time_parameterise(refined, P).speed_mm_s, refined.speed_mm_s, rtol=1e-6)
    with pytest.raises(InputError, match="over_margin_um"):
        refine_feed(traj, timing, model, P, over_weight=1.0, over_margin_um=P.max_over_um + 1.0)


def test_an_over_grind_stage_cut_short_still_holds_its_points(caplog):
    """The pass of the test above with Ipopt's iterations limited to what the mean square needs: the over-grind
    stage stops unsolved, and the result still holds every point it penalises (the area's and the edge's) under
    the limit less the margin, by the mean square's feed sped up where it grinds them (that feed alone leaves
    the edge points more than 20 um over) or by the stage's last iterate so sped up (here taken: the lower
    objective), closer to the aim than the start's feed."""
    traj = straight_pass(-80.0, 80.0, 0.0, 10.0)
    timing = time_parameterise(traj, P)
    X, Y = np.meshgrid(np.arange(-40.0, 40.1, 4.0), np.arange(-24.0, 24.1, 2.0))
    pts = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    edge = np.column_stack([np.arange(-40.0, 40.1, 4.0) + 2.0, np.full(X.shape[1], 1.0), np.zeros(X.shape[1])])
    model = feed_model(traj, PLANE, pts, P, held_mm=edge)
    lim = P.target_depth_um + P.max_over_um
    _, ls = refine_feed(traj, timing, model, P, aim_um=5.0, time_weight=0.0)
    assert ls.status == "Solve_Succeeded" and ls.depth_after_um.max() > lim + 20.0
    with caplog.at_level("INFO", logger="hubopt.motion.refine"):
        refined, held = refine_feed(traj, timing, model, P, aim_um=5.0, time_weight=0.0, over_weight=1000.0,
                                    over_margin_um=2.0, max_iter=ls.iterations)
    assert "over-grind stage stopped" in caplog.text
    assert "the over-grind stage's last iterate sped up where it grinds them leaves 0.00 um" in caplog.text
    assert held.depth_after_um.max() <= lim - 2.0 + 1e-3
    assert held.after.rms_um < held.before.rms_um
    np.testing.assert_allclose(time_parameterise(refined, P).speed_mm_s, refined.speed_mm_s, rtol=1e-6)


def _pass_on_plane(feed_mm_s: float):
    """A straight pass over the plane at ``feed_mm_s``, its timing, face points every 4 mm along and 2 mm across
    it, and its feed model."""
    traj = straight_pass(-80.0, 80.0, 0.0, feed_mm_s)
    X, Y = np.meshgrid(np.arange(-40.0, 40.1, 4.0), np.arange(-24.0, 24.1, 2.0))
    pts = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    return traj, time_parameterise(traj, P), pts, feed_model(traj, PLANE, pts, P)


def test_tightened_limits_hold_as_hard_constraints():
    """Per-point limits below the over-grind limit (the verify-and-tighten rounds) hold exactly at those points
    (to Ipopt's tolerance), however the mean square pulls, and the face still improves; a wrong shape is
    refused."""
    traj, timing, pts, model = _pass_on_plane(10.0)
    _, free = refine_feed(traj, timing, model, P, aim_um=5.0, time_weight=0.0, over_weight=100.0)
    limit = np.full(len(pts), P.target_depth_um + P.max_over_um)
    tight = np.flatnonzero((np.abs(pts[:, 0]) < 10.0) & (np.abs(pts[:, 1]) < 6.0))
    limit[tight] = free.depth_after_um[tight] - 8.0
    _, held = refine_feed(traj, timing, model, P, aim_um=5.0, time_weight=0.0, over_weight=100.0, limit_um=limit)
    assert np.all(held.depth_after_um[tight] <= limit[tight] + 0.05)
    assert held.depth_after_um[tight].max() < free.depth_after_um[tight].max() - 7.0
    # Ipopt's solution is kept: the residual its tolerance leaves over the limits (some 1e-5 um) does not make
    # a candidate that breaks them less, at a worse mean square, or the start, better.
    assert held.after.rms_um < held.before.rms_um
    with pytest.raises(InputError, match="limit_um"):
        refine_feed(traj, timing, model, P, limit_um=limit[:-1])


def test_a_refinement_cut_short_still_holds_its_hard_limits():
    """Ipopt allowed no iteration, with tightened limits 8 um below the start's depth over a patch: the result
    holds them all the same (the start's feed sped up only around the patch, the least that holds it), and the
    feed far from the patch is the start's."""
    traj, timing, pts, model = _pass_on_plane(10.0)
    start = model.depth(1.0 / timing.speed_mm_s[model.waypoints])
    limit = np.full(len(pts), P.target_depth_um + P.max_over_um)
    tight = np.flatnonzero((np.abs(pts[:, 0]) < 10.0) & (np.abs(pts[:, 1]) < 6.0))
    limit[tight] = start[tight] - 8.0
    refined, held = refine_feed(traj, timing, model, P, aim_um=5.0, time_weight=0.0, limit_um=limit, max_iter=0)
    assert held.status == "Maximum_Iterations_Exceeded"
    assert np.all(held.depth_after_um[tight] <= limit[tight] + 1e-3)
    assert held.depth_after_um[tight].max() > limit[tight].max() - 1.0           # the least that holds them
    x = traj.points_mm[:, 0]
    far = np.abs(x) > 10.0 + P.disc_radius_mm + 2.0                  # no pose there touches the patch
    assert far.any() and np.allclose(refined.speed_mm_s[far & traj.contact], traj.speed_mm_s[far & traj.contact])
    assert refined.speed_mm_s[np.abs(x) < 5.0].min() > 10.0                       # sped up over the patch



def test_a_refinement_cut_short_keeps_what_ipopt_gained():
    """Cut short with the hard limits still broken, Ipopt's feed mended the same way (sped up only where it
    grinds the points over them) is a candidate beside the start's: after 13 iterations the result holds the
    limits and is closer to the aim than the start's feed mended (which is what 0 iterations give)."""
    traj, timing, pts, model = _pass_on_plane(10.0)
    start = model.depth(1.0 / timing.speed_mm_s[model.waypoints])
    limit = np.full(len(pts), P.target_depth_um + P.max_over_um)
    tight = np.flatnonzero((np.abs(pts[:, 0]) < 10.0) & (np.abs(pts[:, 1]) < 6.0))
    limit[tight] = start[tight] - 8.0
    rms = {}
    for iters in (0, 13):
        _, held = refine_feed(traj, timing, model, P, aim_um=5.0, time_weight=0.0, limit_um=limit, max_iter=iters)
        assert held.status == "Maximum_Iterations_Exceeded"
        assert np.all(held.depth_after_um[tight] <= limit[tight] + 1e-3)
        rms[iters] = held.after.rms_um
    assert rms[13] < rms[0] - 0.1

def test_a_mended_feed_only_speeds_up_and_grinds_no_point_deeper():
    """A verify-and-mend round's mend: limits 8 um below the refined depth over a patch are held by a feed sped
    up only where it grinds the patch. No point of the model is ground deeper, no waypoint runs slower, the feed
    far from the patch is as it was, and the figures are the model's for the new feed. A feed that holds its
    limits is not mended."""
    traj, timing, pts, model = _pass_on_plane(10.0)
    refined, first = refine_feed(traj, timing, model, P, aim_um=5.0, time_weight=0.0)
    limit = np.full(len(pts), np.inf)
    tight = np.flatnonzero((np.abs(pts[:, 0]) < 10.0) & (np.abs(pts[:, 1]) < 6.0))
    limit[tight] = first.depth_after_um[tight] - 8.0
    got = mend_feed(refined, first, P, limit)
    assert got is not None
    mended, fr = got
    assert np.all(fr.depth_after_um[tight] <= limit[tight] + 1e-3)
    assert (limit - fr.depth_after_um)[tight].min() < 1.0                     # the least that holds them
    assert np.all(fr.depth_after_um <= first.depth_after_um + 1e-9)
    v0, v1 = (time_parameterise(t, P).speed_mm_s for t in (refined, mended))
    x = traj.points_mm[:, 0]
    assert np.all(v1 >= v0 - 1e-9) and np.all(v1[np.abs(x) < 5.0] > v0[np.abs(x) < 5.0] + 0.1)
    far = np.abs(x) > 10.0 + P.disc_radius_mm + 15.0                           # beyond the patch and the ramp to it
    assert far.any() and np.allclose(v1[far], v0[far])
    np.testing.assert_allclose(fr.depth_after_um, model.depth(1.0 / v1[model.waypoints]), rtol=1e-12)
    assert fr.after.time_s < first.after.time_s
    assert mend_feed(mended, fr, P, limit) is None


def test_per_waypoint_feed_caps_hold_and_the_depth_follows_them():
    """A cap on the feed over a stretch of a straight pass (as a tight curve's turn limit gives): the refined
    feed never exceeds it at any waypoint there (where the free refinement feeds faster), and a cap below
    v_min or of a wrong shape is refused."""
    traj, timing, _, model = _pass_on_plane(40.0)
    x = traj.points_mm[model.waypoints, 0]
    cap = np.where(np.abs(x) < 15.0, 2.0, P.v_max_mm_s)
    out, held = refine_feed(traj, timing, model, P, aim_um=5.0, time_weight=1.0, v_max_mm_s=cap)
    assert np.all(out.speed_mm_s[model.waypoints] <= cap + 1e-9)
    assert np.all(held.speed_mm_s <= cap + 1e-9)
    _, free = refine_feed(traj, timing, model, P, aim_um=5.0, time_weight=1.0)
    assert free.speed_mm_s[np.abs(x) < 15.0].min() > 2.0 + 1.0         # the cap binds: the free feed is faster
    with pytest.raises(InputError, match="v_max_mm_s"):
        refine_feed(traj, timing, model, P, v_max_mm_s=np.full(len(model.waypoints), 0.5 * P.v_min_mm_s))
    with pytest.raises(InputError, match="v_max_mm_s"):
        refine_feed(traj, timing, model, P, v_max_mm_s=cap[:-1])


def test_refined_feed_agrees_with_the_simulator_and_improves_the_face(planned, depth_map):
    """The feed refinement's own model (2 mm points, 1.5 mm poses) against the simulator (its cloud and pose
    step) over the whole small hub: mean within 2 um, RMS within 10 um.  And the refined feed puts
    more of the simulated face within tolerance than the spacing stage's own feed, with a smaller RMS."""
    ref = planned.refinement
    assert ref is not None and ref.after.rms_um < ref.before.rms_um
    err = depth_map.depth_um - ref.depth_at(depth_map.cloud.points_mm[:, :2])
    assert abs(np.mean(err)) < 2.0
    assert np.sqrt(np.mean(err ** 2)) < 10.0
    off = dataclasses.replace(FAST, plan=dataclasses.replace(FAST.plan, refine="off"))
    unrefined = simulate_plan(plan_hub(surface=planned.surface, config=off))
    assert depth_map.stats.within_tol > unrefined.stats.within_tol
    assert depth_map.stats.rms_um < unrefined.stats.rms_um


def _one_pass_on_a_plate(p):
    """One 120 mm pass at 5 mm/s along y = 70 mm on a plate, its timing, the plate's mesh, the verifier's points
    of a band around the pass (1 mm apart, beyond its start) and the feed model there."""
    from shapely.geometry import box

    from hubopt.verify.verifier import Resolution, verify_points

    from ..helpers import plate
    traj = straight_pass(-60.0, 60.0, 70.0, 5.0)
    mesh = plate(20.0, 160.0)
    pts = verify_points(box(-110, 66, 40, 74), mesh, Resolution(spacing_mm=1.0), seed=2)
    return traj, time_parameterise(traj, p), mesh, pts, feed_model(traj, PLANE, pts.points_mm, p, step_mm=1.0)


def test_wear_and_touch_down_terms_against_the_verifier():
    """The planner's own wear factors and touch-down depth (process_terms) against the verifier's replay, which
    models both on its own code path; and a feed refined with them grinds the wanted depth more evenly under
    that process than one that ignores them."""
    from hubopt.motion.refine import process_terms
    from hubopt.verify.verifier import Resolution, verify

    p = dataclasses.replace(P, wear_per_s=0.01, landing_rise_s=0.3, paper_change="never")
    traj, timing, mesh, pts, model = _one_pass_on_a_plate(p)
    k, fixed = process_terms(traj, timing, model, PLANE, p)
    t = model.pose_mm / 5.0
    clock = np.cumsum(t) - 0.5 * t + 3.0 * 0.3          # contact time since the start, the hold first
    np.testing.assert_allclose(k, np.exp(-0.01 * clock), rtol=2e-3)
    # The hold's depth (without wear): planner and verifier (its own force balance) agree within 3 % of its peak.
    res = Resolution(elements=1600, step_mm=1.0, sub_mm=0.25)
    p0 = dataclasses.replace(p, wear_per_s=0.0)
    held = (verify(traj, p0, mesh, pts, res).depth_um
            - verify(traj, dataclasses.replace(p0, landing_rise_s=0.0), mesh, pts, res).depth_um)
    fixed0 = process_terms(traj, timing, model, PLANE, p0)[1]
    assert held.max() > 5.0
    np.testing.assert_allclose(fixed0, held, atol=0.03 * held.max())
    far = np.linalg.norm(pts.points_mm[:, :2] - [-60.0, 70.0], axis=1) > 2.5 * P.disc_radius_mm
    assert far.any() and np.all(fixed0[far] == 0.0)
    # Refined for 80 um with and without the terms, judged by the verifier under the process.
    from scipy.sparse import diags
    aware = dataclasses.replace(model, A=model.A @ diags(k))
    errors = []
    inside = np.abs(pts.points_mm[:, 0] + 10.0) < 40.0           # from 1.3 disc radii after the touch-down on
    for m_, f_ in ((model, None), (aware, fixed)):
        refined, _ = refine_feed(traj, timing, m_, p, aim_um=0.0, time_weight=0.0, fixed_um=f_)
        d = verify(refined, p, mesh, pts, res).depth_um[inside]
        errors.append(float(np.sqrt(np.mean((d - p.target_depth_um) ** 2))))
    assert errors[1] < 0.5 * errors[0], errors


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2 ** 31 - 1), with_over=st.booleans(), with_hard=st.booleans())
def test_the_structured_hessian_is_the_automatic_one(seed, with_over, with_hard):
    """The refinement hands Ipopt its Lagrangian's Hessian built from the NLP's structure; at random points and
    multipliers it must equal CasADi's own second derivative of the same objective and constraints (with the
    over-grind term's kink, the hard rows, and ramps that share a knot)."""
    import casadi as ca
    import scipy.sparse as sp

    from hubopt.model.removal import to_casadi_sparse
    from hubopt.motion.refine import _hessian_of_lagrangian
    rng = np.random.default_rng(seed)
    k, q, m = 14, 40, 25
    left = rng.integers(0, k - 1, q)
    t_a, t_b = rng.uniform(0, 1, q), rng.uniform(0, 1, q)
    Ma = sp.csr_matrix((np.concatenate([1 - t_a, t_a]), (np.tile(np.arange(q), 2), np.concatenate([left, left + 1]))),
                       shape=(q, k))
    Mb = sp.csr_matrix((np.concatenate([1 - t_b, t_b]), (np.tile(np.arange(q), 2), np.concatenate([left, left + 1]))),
                       shape=(q, k))
    A = sp.random(m, q, density=0.3, random_state=rng, format="csr") * 50.0
    scale, tw = rng.uniform(50, 500), rng.uniform(0, 0.1)
    H_s, b = sp.csc_matrix(A.T @ A) / m, rng.uniform(0, 5, q)
    pose_mm = rng.uniform(0.1, 1.0, q)
    at, ramp_w = rng.integers(0, k, 5), rng.uniform(0, 3, 5)
    w = ca.MX.sym("w", k)
    MaD, MbD = to_casadi_sparse(Ma), to_casadi_sparse(Mb)
    s = 2.0 / np.sqrt(scale) / (ca.sqrt(ca.mtimes(MaD, w)) + ca.sqrt(ca.mtimes(MbD, w)))
    H, bD = to_casadi_sparse(H_s), ca.DM(b)
    f = ca.bilin(H, s, s) - 2 * ca.dot(bD, s) + tw * ca.dot(ca.DM(pose_mm), s) \
        + sum(float(r) * (w[int(j)] * scale) ** -0.5 for j, r in zip(at, ramp_w))
    w0 = rng.uniform(0.2, 3.0, k)
    s0 = ca.Function("s", [w], [s])(w0)
    over = None
    if with_over:
        rows = sp.csr_matrix(A[rng.choice(m, 10, replace=False)])
        lim = np.asarray(rows @ np.asarray(s0).ravel()).ravel() + rng.normal(0, 1.0, 10)  # some over, some under
        weight = rng.uniform(0.1, 5.0)
        f = f + weight * ca.sumsqr(ca.fmax(ca.mtimes(to_casadi_sparse(rows), s) - ca.DM(lim), 0.0))
        over = (rows, lim, weight)
    g = w[1:] - w[:-1]
    hard = sp.csr_matrix(A[rng.choice(m, 6, replace=False)]) if with_hard else None
    if with_hard:
        g = ca.vertcat(g, ca.mtimes(to_casadi_sparse(hard), s))
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.shape[0])
    auto = ca.Function("auto", [w, lam_f, lam_g], [ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), w)[0])])
    over_D = None if over is None else (to_casadi_sparse(over[0]), over[1], over[2])
    mine = _hessian_of_lagrangian(MaD, MbD, scale, 2 * H, lambda s_: 2 * ca.mtimes(H, s_) - 2 * bD
                                  + tw * ca.DM(pose_mm), over_D, (at, ramp_w), k - 1,
                                  None if hard is None else to_casadi_sparse(hard))
    lf, lg = rng.uniform(0.5, 2.0), rng.normal(0, 1.0, g.shape[0])
    expect = np.asarray(ca.densify(auto(w0, lf, lg)))
    got = np.asarray(ca.densify(mine(w0, ca.DM(0, 1), lf, lg)))
    assert np.abs(expect).max() > 0
    np.testing.assert_allclose(got, expect, rtol=1e-9, atol=1e-9 * np.abs(expect).max())


def test_a_moving_touch_down_grinds_no_spot():
    """A touch-down that meets the face moving: the verifier grinds nowhere more than with the set force at once
    (force share <= 1), less where the force is still rising, the same past the rise, and holds nothing; the
    planner adds no fixed depth for it.  Refined by the planner, each under its process and judged by the
    verifier, the run's first millimetres come out without the hold's spot (its peak over 20 um lower: no feed
    takes a hold's spot back on a single pass)."""
    from hubopt.model import dynamics as dyn
    from hubopt.motion.refine import process_terms
    from hubopt.verify.verifier import Resolution, verify

    tau = 0.3
    p = dataclasses.replace(P, landing_rise_s=tau, touch_down="moving")
    traj, timing, mesh, pts, model = _one_pass_on_a_plate(p)
    k, fixed = process_terms(traj, timing, model, PLANE, p)
    assert np.all(k == 1.0) and np.all(fixed == 0.0)                    # no wear, no hold
    res = Resolution(elements=1600, step_mm=1.0, sub_mm=0.25)
    hold = dataclasses.replace(p, touch_down="hold")
    moving = verify(traj, p, mesh, pts, res)
    at_once = verify(traj, dataclasses.replace(p, landing_rise_s=0.0), mesh, pts, res)
    held = verify(traj, hold, mesh, pts, res)
    assert moving.holds == 0 and held.holds == 1
    assert np.all(moving.depth_um <= at_once.depth_um + 1e-9)
    assert held.depth_um.max() > at_once.depth_um.max() + 5.0                     # the hold grinds a spot
    x = pts.points_mm[:, 0]
    rise_mm = dyn.RISEN_U * tau * 5.0
    start = (x > -60.0 - P.disc_radius_mm) & (x < -60.0 + rise_mm)
    assert np.max(at_once.depth_um[start] - moving.depth_um[start]) > 5.0
    past = (x > -60.0 + rise_mm + 20.0) & (x < 40.0)                    # the patch reaches less than 20 mm
    assert past.any()
    np.testing.assert_allclose(moving.depth_um[past], at_once.depth_um[past], rtol=1e-9, atol=1e-9)
    first = (x > -64.0) & (x < -60.0 + 2.0 * rise_mm)                  # with the hold's spot
    peaks = []
    for q in (p, hold):
        _, f_ = process_terms(traj, timing, model, PLANE, q)
        refined, _ = refine_feed(traj, timing, model, q, aim_um=0.0, time_weight=0.0, fixed_um=f_)
        peaks.append(float(verify(refined, q, mesh, pts, res).depth_um[first].max()))
    assert peaks[0] < peaks[1] - 20.0, peaks


def test_an_iteration_tick_counts_every_ipopt_iteration_and_changes_nothing():
    """The refinement with its over-grind stage (two Ipopt solves) and an iteration tick: the tick runs once per
    iteration of each solve, its start included, and the feed is the one planned without it, to the bit."""
    traj = straight_pass(-80.0, 80.0, 0.0, 10.0)
    timing = time_parameterise(traj, P)
    xs, ys = np.arange(-40.0, 40.1, 4.0), np.arange(-24.0, 24.1, 2.0)
    X, Y = np.meshgrid(xs, ys)
    model = feed_model(traj, PLANE, np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)]), P)
    ticks = []
    kw = {"aim_um": 5.0, "time_weight": 0.0, "over_weight": 1000.0, "over_margin_um": 2.0}
    plain, first = refine_feed(traj, timing, model, P, **kw)
    ticked, again = refine_feed(traj, timing, model, P, on_iteration=lambda: ticks.append(1), **kw)
    assert first.iterations > 0
    assert len(ticks) == again.iterations + 2
    np.testing.assert_array_equal(ticked.speed_mm_s, plain.speed_mm_s)


def test_a_solve_the_monotone_barrier_gives_up_is_solved_again_with_the_adaptive_one(monkeypatch):
    """Ipopt's monotone barrier can stop a feasible refinement as "locally infeasible" (measured on a real
    wheel's tighten round, with hard limits held).  Such a solve, here made to stop so at its start, is run again
    from that start with the adaptive barrier, and its result is taken: the same convex optimum as the
    refinement whose solves all succeed, not the start's feed; an iteration cap is not retried."""
    import casadi as ca

    from hubopt.motion import refine as refine_module
    traj, timing, pts, model = _pass_on_plane(10.0)
    kw = dict(aim_um=5.0, time_weight=0.0, over_weight=100.0)
    _, plain = refine_feed(traj, timing, model, P, **kw)
    real, barriers = ca.nlpsol, []

    class GivesUp:
        """A solver that stops at its start, as Ipopt's "Infeasible_Problem_Detected"."""

        def __init__(self, solver):
            self.solver, self.st = solver, None

        def __call__(self, **args):
            self.solver(**args)
            self.st = {**self.solver.stats(), "return_status": "Infeasible_Problem_Detected", "iter_count": 3}
            return {"x": args["x0"]}

        def stats(self):
            return self.st

    gives_up = True                     # the monotone barrier's solves stop at their start

    def nlpsol(name, plugin, problem, opts):
        barriers.append(opts["ipopt.mu_strategy"])
        solver = real(name, plugin, problem, opts)
        return GivesUp(solver) if gives_up and opts["ipopt.mu_strategy"] == "monotone" else solver
    monkeypatch.setattr(refine_module.ca, "nlpsol", nlpsol)
    _, again = refine_feed(traj, timing, model, P, **kw)
    assert barriers[:2] == ["monotone", "adaptive"] and len(barriers) % 2 == 0
    assert again.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level") and again.iterations > 3
    start = plain.before.rms_um
    assert again.after.rms_um < start - 1.0
    assert again.after.rms_um == pytest.approx(plain.after.rms_um, abs=0.05 * (start - plain.after.rms_um))
    # every solve was retried and solved so, and the refinement says so; the plain one retried none
    assert again.retried == again.retried_solved == len(barriers) // 2 >= 1
    assert plain.retried == plain.retried_solved == 0
    # an iteration cap is the caller's: not retried
    barriers.clear()
    gives_up = False
    _, capped = refine_feed(traj, timing, model, P, max_iter=0, **kw)
    assert capped.status == "Maximum_Iterations_Exceeded" and set(barriers) == {"monotone"}
    assert capped.retried == 0
