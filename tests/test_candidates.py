"""The candidate axis (reachability/candidates.py): M candidates scored against each world's sets
computed once give, bit for bit, the worst row of the planner's own re-check at each candidate, and
its verdict."""

import numpy as np
import pytest
from conftest import DEVICES

from waitr_warp.kernels import layout as L
from waitr_warp.kernels import rows as ROWS
from waitr_warp.planning.planner import Planner
from waitr_warp.reachability import collision as col
from waitr_warp.reachability import reach as R
from waitr_warp.reachability.candidates import CandidateScorer
from waitr_warp.scenes import geometry
from waitr_warp.scenes.scenario import load_scenario, make_world

pytestmark = pytest.mark.xdist_group("candidates")


@pytest.fixture(scope="module", params=DEVICES)
def batch(request):
    """Two worlds: the default scene, and one with a box where the tray comes to rest for k = e_1."""
    w0 = load_scenario("scenarios/default.toml")
    q_end = w0.q_start.copy()
    q_end[0] += np.pi / 72
    _, p_tray, _ = geometry.tray_box(w0.arm, q_end)
    w1 = make_world(w0.q_start + 0.01, w0.q_goal, [(p_tray, (0.03, 0.03, 0.03))], arm=w0.arm, validate=False)
    p = Planner([w0, w1], device=request.param)
    q0 = np.array([w0.q_start, w0.q_start])
    qd0 = np.array([np.zeros(7), np.full(7, 0.3)])
    R.reach_all(p.m, p.d, q0, qd0, np.zeros((2, 7)))
    col.build(p.m, p.d, p.cd)
    return p


@pytest.mark.parametrize("contact", [True, False])
def test_scores_equal_the_recheck_bitwise(batch, rng, contact):
    p = batch
    e1 = np.eye(7)[0]
    K = np.vstack([rng.uniform(-1, 1, (10, 7)), np.zeros(7), e1, e1, -e1])
    world = np.array([i % 2 for i in range(10)] + [0, 0, 1, 1])
    s = CandidateScorer(p.m, p.d, p.cd, contact=contact)(K, world)
    rows = np.arange(L.NCON)
    if not contact:
        rows = rows[~np.isin(rows, ROWS.CONTACT_ROWS)]
    for j in range(len(K)):
        w = world[j]
        Kw = np.zeros((2, 7))
        Kw[w] = K[j]
        v, _ = p.recheck_con(Kw)
        a = sum(len(r) for r in p._rc_con[:w])
        rc = p._rc_con[w]
        vw = v[a : a + len(rc)]
        keep = np.isin(rc % L.NCON, rows)
        assert s.con_h[j] == vw[keep].max(), (j, s.con_h[j], vw[keep].max())
        vc = p.recheck_col(Kw)[0]
        b = sum(len(r) for r in p._rc_col[:w])
        vcw = vc[b : b + len(p._rc_col[w])]
        assert s.col_h[j] == (vcw.max() if vcw.size else -1e308), j
        if contact:
            assert bool(s.certified[j]) == p.recheck(Kw)[w][0], j
    # both verdicts occur: the box world's k = e_1 collides, the default world's k = 0 is clear
    assert s.certified[10] and not s.certified[12] and s.col_h[12] > 0
    assert "collision" in CandidateScorer(p.m, p.d, p.cd).why(s, 12)


def test_nan_candidate_is_never_certified(batch):
    p = batch
    K = np.zeros((2, 7))
    K[1, 3] = np.nan
    s = CandidateScorer(p.m, p.d, p.cd)(K, np.array([0, 0]))
    assert s.certified[0] and not s.certified[1]
    assert np.isnan(s.margin[1])


def test_bench_stage_records_candidates():
    """`waitr bench --stages candidates`: one record per M, its verdicts those of the re-check."""
    from waitr_warp.bench.registry import BenchConfig, run_bench

    cfg = BenchConfig(n_intervals=(8,), nmono=(8,), repeats=1, warmup=0, candidates=(5,))
    (rec,) = run_bench(cfg, ["candidates"])
    assert rec.stage == "candidates/M=5" and rec.info["candidates"] == 5
    assert rec.info["recheck_agrees"] == "5/5" and 0 <= rec.info["certified"] <= 5


def test_engine_candidates_match_its_plan_and_bounds():
    """Engine.candidates: the planner's accepted k is certified among the candidates, with the cost
    the planner reports; bad arguments are refused by name; constraint values agree with bounds()."""
    from waitr_warp.api import Engine
    from waitr_warp.errors import InputError

    world = load_scenario("scenarios/default.toml")
    eng = Engine(world)
    q0 = world.q_start
    wpt = q0 + 0.2 * (world.q_goal - q0) / np.linalg.norm(world.q_goal - q0)
    res = eng.plan(q0, None, None, wpt)[0]
    assert res.ok, res.reason
    K = np.vstack([res.k, np.zeros(7), np.full(7, -1.0)])
    s = eng.candidates(K, waypoints=wpt)
    assert s.certified[0]
    assert s.cost[0] == pytest.approx(res.cost, rel=1e-6, abs=1e-9)
    assert s.cost[1] > s.cost[0]  # the planner's k improves on standing still
    b = eng.bounds(K[1])["constraints"].hi[0]  # (n_t, NCON): sup of each row at K[1]
    assert s.con_h[1] == b.max()
    for bad, msg in ((np.full((2, 7), 2.0), "K"), (np.zeros(7), "K")):
        with pytest.raises(InputError, match=msg):
            eng.candidates(bad)
    with pytest.raises(InputError, match="worlds"):
        eng.candidates(np.zeros((2, 7)), worlds=[0, 1])
