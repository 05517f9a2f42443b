"""The planner's speed paths: IPOPT's ``hessian="cost"`` (the default; ``"lbfgs"`` the earlier one)
feeds the objective's true Hessian; the per-x callback cache gives what a fresh evaluation gives;
the re-check's values-only slicers give the full slicers' values; and whatever IPOPT returns or
starts from, only a k that passes the independent re-check is accepted."""

import numpy as np
import pytest

import waitr_warp.planning.planner as P
from waitr_warp.options import PlannerOptions
from waitr_warp.planning.nlp import check_hessian
from waitr_warp.planning.planner import Planner
from waitr_warp.reachability import collision as col
from waitr_warp.reachability import reach as R
from waitr_warp.scenes import geometry
from waitr_warp.scenes.scenario import load_scenario, make_world


@pytest.fixture(scope="module")
def world():
    return load_scenario("scenarios/default.toml")


@pytest.fixture(scope="module")
def blocked(world):
    """The default world with a box where the tray comes to rest for k = e_1 (that k collides)."""
    q_end = world.q_start.copy()
    q_end[0] += np.pi / 72
    _, p_tray, _ = geometry.tray_box(world.arm, q_end)
    return make_world(world.q_start, world.q_goal, [(p_tray, (0.03, 0.03, 0.03))], arm=world.arm, validate=False)


def _nlp(planner, q0, wpt):
    """The iteration's NLP (screened rows, as plan() builds it) after reach_all / col.build at q0."""
    z = np.zeros(planner.m.n_q)
    R.reach_all(planner.m, planner.d, q0, z, z)
    col.build(planner.m, planner.d, planner.cd)
    con = R.ConstraintSlicer(planner.m, planner.d, R.screen(planner.d))
    cs = col.CollisionSlicer(planner.m, planner.d, planner.cd, col.active_rows(planner.cd))
    q_tp0, dq_dk = planner.plan_position(0, q0, z, z)
    nlp = P.NLP(q_tp0, dq_dk, wpt, con, cs, q_end0=q0, dq_end_dk=planner.m.kr_np, end_weight=planner.end_weight)
    return nlp, con, cs


def test_cost_hessian_is_the_objectives_hessian(world, rng):
    """hessian(x, lam, f) = f * d2 objective / dx2 (+1e-9 on the diagonal), checked against central
    differences of the objective's gradient at random x; lagrange multipliers do not enter."""
    p = Planner([world])
    nlp, _, _ = _nlp(p, world.q_start, world.q_start + rng.uniform(-0.3, 0.3, 7))
    rows, cols = nlp.hessianstructure()
    assert np.array_equal(rows, np.arange(7)) and np.array_equal(cols, np.arange(7))
    h = 1e-4
    for _ in range(3):
        x = rng.uniform(-1, 1, 7)
        fd = np.array([(nlp.gradient(x + h * e) - nlp.gradient(x - h * e)) / (2 * h) for e in np.eye(7)])
        assert np.allclose(fd, fd.T, atol=1e-9)
        assert np.abs(fd - np.diag(np.diag(fd))).max() < 1e-9  # separable: diagonal
        for f in (1.0, 0.37):
            got = nlp.hessian(x, rng.normal(size=4), f)
            np.testing.assert_allclose(got, f * np.diag(fd) + 1e-9, rtol=1e-7, atol=1e-12)


def test_callback_cache_matches_fresh_evaluation(world, rng):
    """NLP's per-x cache: constraints/jacobian equal a fresh slicer evaluation at the same x, also when
    the caller mutates its x array in place between calls (the cache keeps its own copy)."""
    p = Planner([world])
    nlp, con, cs = _nlp(p, world.q_start, world.q_start + 0.2)
    assert con.n + cs.n > 0
    x = rng.uniform(-1, 1, 7)
    for _ in range(4):
        v, j = nlp.constraints(x).copy(), nlp.jacobian(x).copy()
        fresh = [s(x) for s in (con, cs) if s.n]
        np.testing.assert_array_equal(v, np.concatenate([f[0] for f in fresh]))
        np.testing.assert_array_equal(j, np.concatenate([f[1] for f in fresh]).ravel())
        n0 = nlp.n_eval
        nlp.constraints(x), nlp.jacobian(x)
        assert nlp.n_eval == n0  # same x: served from the cache
        x[:] = rng.uniform(-1, 1, 7)  # in place: the next call must see the new x
    assert nlp.n_eval == 4


def test_bad_hessian_setting():
    with pytest.raises(ValueError, match="IPOPT Hessian"):
        check_hessian("newton")


@pytest.mark.parametrize("hessian", ["cost", "lbfgs"])
def test_an_uncertified_solver_answer_is_rejected(blocked, monkeypatch, hessian):
    """IPOPT replaced by a solver that 'succeeds' with the colliding k = e_1: the re-check refuses
    it, no k is returned and the reason names the collision."""
    p = Planner([blocked], PlannerOptions(time_limit=5.0, hessian=hessian))
    p.warmup(blocked.q_start)
    bad = np.eye(7)[0]
    monkeypatch.setattr(P, "solve_nlp", lambda nlp, res, *a, **k: bad.copy())
    res = p.plan(blocked.q_start, np.zeros(7), np.zeros(7), blocked.q_start + bad * np.pi / 72)[0]
    assert res.k is None and res.status == "infeasible"
    assert "collision" in res.reason, res.reason


@pytest.mark.parametrize("hessian", ["cost", "lbfgs"])
def test_start_from_an_uncertified_k(blocked, hessian):
    """IPOPT started at the colliding k = e_1 (a warm start from a bad k) towards a waypoint there:
    the answer is either no k, or a k that passes the re-check (so not e_1 itself)."""
    p = Planner([blocked], PlannerOptions(time_limit=5.0, hessian=hessian))
    p.warmup(blocked.q_start)
    k_bad = np.eye(7)[0]
    assert not p.recheck(k_bad)[0][0]
    res = p.plan(blocked.q_start, np.zeros(7), np.zeros(7), blocked.q_start + k_bad * np.pi / 72, k_init=k_bad[None])[0]
    if res.ok:
        ok, why = p.recheck(res.k)[0]
        assert ok, why
        assert np.abs(res.k - k_bad).max() > 1e-6
    else:
        assert res.status in ("infeasible", "timeout", "solver_error") and res.reason


def test_values_only_slicers_match_the_full_ones(world, rng):
    """The re-check's slicers (jacobian=False) give bit-identical values to the IPOPT slicers over
    every constraint row and every collision pair, at random k (obstacles near the arm)."""
    obstacles = list(world.obstacles)
    for _ in range(6):  # boxes near the tray and links at the start pose, so that many pairs have rows
        _, p_tray, _ = geometry.tray_box(world.arm, world.q_start + rng.uniform(-0.05, 0.05, 7))
        obstacles.append((p_tray + rng.uniform(-0.15, 0.15, 3), (0.04, 0.04, 0.04)))
    w = make_world(world.q_start, world.q_goal, obstacles, arm=world.arm, validate=False)
    p = Planner([w])
    R.reach_all(p.m, p.d, w.q_start, rng.uniform(-0.3, 0.3, 7), np.zeros(7))
    col.build(p.m, p.d, p.cd)
    full_con = R.ConstraintSlicer(p.m, p.d, p.all_con_rows)
    full_col = col.CollisionSlicer(p.m, p.d, p.cd, p.all_col_rows)
    assert full_col.n > 0 and int(p.cd.n_rows.numpy().max()) > 0  # some pairs carry half-space rows
    for k in [np.zeros(7), np.ones(7), *rng.uniform(-1, 1, (4, 7))]:
        v, j = p.recheck_con(k)
        vc, jc = p.recheck_col(k)
        assert j is None and jc is None
        np.testing.assert_array_equal(v, full_con(k)[0])
        np.testing.assert_array_equal(vc, full_col(k)[0])
