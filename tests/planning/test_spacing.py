"""Spacing: exact derivatives, limits met, global never worse than greedy, uniform gaps on a flat strip,
residual depth carried between runs."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hubopt.errors import InputError
from hubopt.geometry.segmentation import Arcs, Lines
from hubopt.model.contact import Plane, plane_frames, solve_contact
from hubopt.model.figures import depth_stats
from hubopt.model.removal import footprint
from hubopt.params import ProcessParams
from hubopt.planning.limits import acceleration
from hubopt.planning.profiles import ProfileTable, cross_profile, profile_function
from hubopt.planning.spacing import TIME_WEIGHT, Run, SpacingModel, levels_of, plan_global, plan_greedy

P = ProcessParams(force_n=8.0, target_depth_um=80.0, max_over_um=20.0)


@pytest.fixture(scope="module")
def profile():
    c = solve_contact(plane_frames(P), Plane(np.zeros(3), np.array([0.0, 0.0, 1.0])), P)
    return cross_profile(footprint(c, P, 0.25))


def _strip(paths, width, base=0.0, length=30.0, phi0=6.0):
    t = np.arange(0.0, length + 1e-9, 2.0)
    phi = np.arange(0.0, width + 1e-9, 1.0)
    shape = (len(t), len(phi))
    return Run(Lines(), t, phi, np.full(shape, 80.0), np.full(shape, float(base)), phi0, paths, (4.0, 30.0))


def _limits_met(model, plan):
    run = model.run
    mat = run.material
    assert np.all(plan.depth_um[mat] <= run.target_um[mat] + P.max_over_um + 1e-6)
    assert np.all(plan.dwell_per_mm >= (1 / P.v_max_mm_s) * (1 - 1e-6))
    lo, hi = run.gap_bounds_mm
    assert np.all((plan.gaps_mm >= lo - 1e-6) & (plan.gaps_mm <= hi + 1e-6))
    for L, q in zip(plan.levels_mm, plan.dwell_per_mm):
        ds = run.path_step_mm(L)
        assert np.all(np.abs(acceleration(q * ds, ds)) <= P.a_max_mm_s2 * (1 + 1e-6))


def test_mr_and_stats_by_hand():
    d = np.array([70.0, 80.0, 95.0, 105.0])
    s = depth_stats(d, 80.0, 20.0, time_s=3.0)
    assert s.mr_um == pytest.approx(10.0 / 4)
    assert s.rms_um == pytest.approx(np.sqrt((100 + 0 + 225 + 625) / 4))
    assert s.within_tol == pytest.approx(0.75)          # 105 um is above 80 + 20
    assert s.max_over_um == pytest.approx(5.0)
    assert depth_stats(np.array([50.0, 80.0]), 80.0, 20.0).within_tol == pytest.approx(0.5)


@pytest.mark.parametrize("free_first,arcs", [(False, False), (True, False), (True, True)])
def test_global_derivatives_match_finite_differences(profile, free_first, arcs):
    run = _strip(3, 50.0, length=10.0)
    if arcs:       # arcs in the scaled dwell of the global NLP, with a fit term
        t = np.linspace(0.0, 0.06, 6)
        shape = (len(t), len(run.phi))
        run = Run(Arcs(), t, run.phi + 150.0, np.full(shape, 80.0), np.zeros(shape), 156.0, 3, (4.0, 30.0),
                  fit_weight=0.05)
    if free_first:
        run = dataclasses.replace(run, phi0_bounds_mm=(run.phi0_mm - 5.0, run.phi0_mm + 5.0))
    model = SpacingModel(run, profile, P)
    nlp = model.build([0, 1, 2], [0, 1], name="check", scaled_dwell=arcs)
    f, g = nlp.functions()
    import casadi as ca
    rng = np.random.default_rng(0)
    z0 = nlp.start(np.array([15.0, 17.0]), np.full((3, model.na), 0.2))
    z0 += rng.uniform(0, 0.01, z0.size)
    args = (np.array([15.0, 17.0]), np.full((model.na, 3), 0.2), np.ones(nlp.ns), run.phi0_mm,
            nlp.frozen_depth(np.array([15.0, 17.0]), np.full((3, model.na), 0.2)))
    z = ca.MX.sym("z", z0.size)
    J = ca.Function("J", [z], [ca.jacobian(g(z, *args), z)])
    Jz = np.array(J(z0).full())
    cols = list(range(nlp.nQ, nlp.nQ + nlp.nx)) + [0, 5, nlp.nQ - 1]
    h = 1e-6
    for k in cols:
        e = np.zeros_like(z0)
        e[k] = h
        fd = (np.array(g(z0 + e, *args)).ravel() - np.array(g(z0 - e, *args)).ravel()) / (2 * h)
        assert np.allclose(Jz[:, k], fd, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(fd).max()))
    grad = ca.Function("grad", [z], [ca.gradient(f(z, *args), z)])
    gz = np.array(grad(z0)).ravel()
    for k in cols:
        e = np.zeros_like(z0)
        e[k] = h
        fd = (float(f(z0 + e, *args)) - float(f(z0 - e, *args))) / (2 * h)
        assert gz[k] == pytest.approx(fd, rel=1e-5, abs=1e-9)


def test_greedy_step_nlp_takes_the_fixed_paths_depth_as_a_parameter(profile):
    """A greedy step's NLP (path 2 and the gap before it free, path 3 left out) holds the depth of paths 0
    and 1, whose levels no variable moves, as one parameter: its rows must equal the numeric depth model of
    all paths, at random gaps and dwells, and a dwell on a left-out path is refused."""
    run = _strip(4, 60.0, base=5.0)
    model = SpacingModel(run, profile, P)
    nlp = model.build([2], [1], name="step", paths_in=3)
    assert nlp.frozen == [0, 1]
    g = nlp.functions()[1]
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = rng.uniform(4.0, 30.0, 3)
        Q = rng.uniform(1.0 / P.v_max_mm_s, 0.2, (4, model.na))
        Q[3] = 0.0
        z = nlp.start(x, Q)
        rows = np.asarray(g(z, x, Q.T, np.ones(nlp.ns), run.phi0_mm, nlp.frozen_depth(x, Q))).ravel()
        depth = model.depth(levels_of(run, x), Q).ravel(order="F")
        own = np.isin(nlp.mat, nlp.own)
        s = z[nlp.nQ + nlp.nx:nlp.nQ + nlp.nx + nlp.ns]
        expect = np.concatenate([depth[nlp.mat[own]] + s, depth[nlp.mat[~own]]])
        assert np.allclose(rows[:len(expect)], expect, rtol=1e-12, atol=1e-9)
    Q[3] = 0.1
    with pytest.raises(InputError, match="leaves out"):
        nlp.solve(x, Q, np.ones((model.na, model.nb), bool))


def test_step_template_solves_every_greedy_step_as_its_own_build_does(profile):
    """The greedy's step NLP, built once for path 1, solved for path k over the depth of paths 0 .. k - 1,
    gives the gap and dwell that the NLP built for step k gives (the same problem), and refuses a dwell on a
    path after k."""
    run = _strip(4, 60.0, base=5.0)
    model = SpacingModel(run, profile, P)
    template = model.build([1], [0], name="template", paths_in=2)
    rng = np.random.default_rng(5)
    for k in (1, 2, 3):
        x = np.full(3, 30.0)
        x[:k - 1] = rng.uniform(8.0, 14.0, k - 1)
        x[k - 1] = 12.0
        Q = np.zeros((4, model.na))
        Q[:k + 1] = rng.uniform(1.0 / P.v_max_mm_s, 0.1, (k + 1, model.na))
        area = np.ones((model.na, model.nb), bool)
        own = model.build([k], [k - 1], name=f"own_{k}", paths_in=k + 1).solve(x, Q, area)
        step = template.solve_step(k, x, Q, area, run.phi0_mm)
        assert np.allclose(step[0], own[0], atol=1e-5)
        assert np.allclose(step[1], own[1], rtol=1e-4, atol=1e-7)
    Q[3] = 0.1
    with pytest.raises(InputError, match="after the step"):
        template.solve_step(2, x, Q, area, run.phi0_mm)


def test_nlp_objective_is_the_plan_figures_weighted_sum(profile):
    """The NLP's objective, evaluated by its own CasADi Function, equals MR + time weight x time + the depth,
    fit and over-grind terms computed from the depth model by hand, at random gaps and dwells."""
    base = _strip(3, 60.0, base=5.0)
    run = dataclasses.replace(base, over_weight=10.0, depth_weight=0.01, fit_weight=0.05,
                              own=np.broadcast_to(base.phi < 50.0, (len(base.t), len(base.phi))))
    model = SpacingModel(run, profile, P)
    nlp = model.build([0, 1, 2], [0, 1], name="all")
    rng = np.random.default_rng(7)
    own, mat = run.own_points, run.material
    for _ in range(4):
        x = rng.uniform(4.0, 30.0, 2)
        Q = rng.uniform(1.0 / P.v_max_mm_s, 0.3, (3, model.na))
        levels = levels_of(run, x)
        d = model.depth(levels, Q)
        err = d - run.target_um
        expect = (np.mean(np.maximum(-err, 0.0)[own]) + TIME_WEIGHT * model.grinding_time(levels, Q)
                  + run.depth_weight * d[own].mean() + run.fit_weight * np.mean(err[own] ** 2)
                  + run.over_weight * np.maximum(err[mat] - P.max_over_um, 0.0).sum() / own.sum())
        assert nlp.objective(x, Q, own) == pytest.approx(expect, rel=1e-10)


def cost(plan) -> float:
    """MR [um] + TIME_WEIGHT x grinding time [s]: the spacing NLPs' objective without weights, from the plan's
    own figures."""
    return plan.stats.mr_um + TIME_WEIGHT * plan.stats.time_s


def test_plans_meet_limits_and_global_is_never_worse(profile):
    run = _strip(3, 60.0)
    model = SpacingModel(run, profile, P)
    for method in ("paper", "gradient"):
        greedy = plan_greedy(model, method)
        _limits_met(model, greedy)
        glob = plan_global(model, greedy)
        _limits_met(model, glob)
        assert glob.stats.mr_um <= greedy.stats.mr_um + 1e-9
        assert cost(glob) <= cost(greedy) + 1e-9
        assert glob.stats.max_over_um == 0.0


def test_flat_strip_gives_near_uniform_gaps(profile):
    run = _strip(6, 110.0, phi0=8.0)
    model = SpacingModel(run, profile, P)
    glob = plan_global(model, plan_greedy(model, "gradient"))
    inner = glob.gaps_mm[1:-1]
    assert inner.std() < 0.1 * inner.mean()
    assert glob.stats.within_tol > 0.9


def test_carried_residual_is_neither_skipped_nor_ground_twice(profile):
    """A neighbour already removed 50 um at this run's lower edge (fading over 20 mm).  Planned with that
    depth carried, nothing is over-ground; planned blind and added after, the edge is ground twice."""
    run0 = _strip(3, 60.0)
    phi = run0.phi
    base = np.broadcast_to(50.0 * np.clip(1 - phi / 20.0, 0, 1), run0.target_um.shape).copy()
    carried = Run(Lines(), run0.t, phi, run0.target_um, base, run0.phi0_mm, 3, run0.gap_bounds_mm)
    plan = plan_greedy(SpacingModel(carried, profile, P), "gradient")
    assert plan.stats.max_over_um == 0.0
    blind = plan_greedy(SpacingModel(run0, profile, P), "gradient")
    assert (blind.depth_um + base).max() > run0.target_um.max() + P.max_over_um
    assert plan.stats.time_s < blind.stats.time_s


def test_bad_runs_refused(profile):
    run = _strip(3, 30.0)
    with pytest.raises(InputError, match="family"):
        Run("spiral", run.t, run.phi, run.target_um, run.base_um, 0.0, 3)
    with pytest.raises(InputError, match="shape"):
        Run(Lines(), run.t, run.phi, run.target_um[:2], run.base_um, 0.0, 3)
    with pytest.raises(InputError, match="gap_bounds"):
        Run(Lines(), run.t, run.phi, run.target_um, run.base_um, 0.0, 3, (5.0, 1.0))
    assert levels_of(run, np.array([1.0, 2.0])).tolist() == [6.0, 7.0, 9.0]


def _arc_run(paths=3):
    t = np.linspace(0.0, 0.6, 11)
    phi = np.arange(150.0, 200.0 + 1e-9, 2.0)
    shape = (len(t), len(phi))
    return Run(Arcs(), t, phi, np.full(shape, 80.0), np.zeros(shape), 160.0, paths, (4.0, 20.0))


def test_profile_along_the_path_matches_its_samples_and_symbolic_depth(profile):
    """A table with stations: exact at its samples, linear between them (closed: across the seam), and the
    NLPs' symbolic depth equal to the numeric one (the depth the plans report)."""
    import casadi as ca
    v, Pv = profile
    levels = np.linspace(140.0, 210.0, 8)
    ts = np.array([0.0, 0.3, 0.6])
    gain = np.array([1.0, 0.7, 1.2])
    table = ProfileTable(levels, v, gain[:, None, None] * np.tile(Pv, (len(levels), 1))[None], ts)
    f = profile_function(table)
    base = np.interp([0.0, 5.0], v, Pv)
    assert np.allclose(f(170.0, np.array([0.0, 5.0]), np.array([0.3, 0.3])), 0.7 * base, rtol=1e-9)
    assert np.allclose(f(170.0, np.array([0.0]), np.array([0.45])), 0.95 * base[0], rtol=1e-9)
    closed = dataclasses.replace(table, t=np.array([0.0, 2.0, 4.0]), period=6.0)
    k0, k1, a = closed.bracket(np.array([5.0, -1.0]))
    assert list(k0) == [2, 2] and list(k1) == [0, 0] and np.allclose(a, 0.5)
    run = _arc_run()
    model = SpacingModel(run, table, P)
    L = ca.MX.sym("L")
    q = ca.MX.sym("q", model.na)
    sym = ca.Function("d", [L, q], [model.sym_path_depth(L, q)])
    qq = np.random.default_rng(3).uniform(0.02, 0.5, model.na)
    num = model.path_depth(171.3, qq)
    assert np.allclose(np.array(sym(171.3, qq)), num, rtol=1e-9, atol=1e-9 * num.max())
    # The station at t = 0.3 sees 0.7 of the first station's depth per unit dwell.
    assert np.allclose(num[5] / qq[5], 0.7 * num[0] / qq[0], rtol=1e-9)


def test_scaled_dwell_nlp_meets_limits_and_is_never_worse(profile):
    """The global NLP in scaled dwell (w = q L / ref) keeps the feed and acceleration limits on q and ends
    no worse than its greedy start."""
    run = _arc_run(3)
    model = SpacingModel(run, profile, P)
    g = plan_greedy(model)
    glob = plan_global(model, g)
    _limits_met(model, glob)
    assert np.all(glob.dwell_per_mm <= 1 / 0.2 * (1 + 1e-6))
    assert cost(glob) <= cost(g) + 1e-9
