"""The batch's NLPs in worker processes: host-sliced rows against the device slicers, the pool's plans
against the threads' plans, and failures that brake instead of crashing."""

import dataclasses
import os
import signal

import numpy as np
import pytest

from waitr_warp.bench.planning import batch_problems
from waitr_warp.options import PlannerOptions
from waitr_warp.planning import host_rows as HR
from waitr_warp.planning.planner import Planner
from waitr_warp.planning.solve_pool import SolvePool, SolveTask
from waitr_warp.reachability import collision as col
from waitr_warp.reachability import reach as R


@pytest.fixture(scope="module")
def pool():
    with SolvePool(2) as p:
        yield p


def _screened(bp, q0, qd0):
    R.reach_all(bp.m, bp.d, q0, qd0, np.zeros_like(q0))
    col.build(bp.m, bp.d, bp.cd)
    return R.screen(bp.d), col.active_rows(bp.cd)


@pytest.mark.parametrize("dense", ["", "er"])
def test_host_rows_match_device_slicers(dense):
    """Every screened row of every world: host values and Jacobians equal the device slicers' to
    rounding, at random k, box corners and k = 0 (constraint rows, dense error blocks, collision pairs)."""
    worlds, q0, qd0, _ = batch_problems(3)
    bp = Planner(worlds, PlannerOptions(error_layer=dense or False))
    con_rows, col_rows = _screened(bp, q0, 4 * qd0)
    assert len(con_rows) > 0 and len(col_rows) > 0  # the comparison has rows of both kinds
    packed = HR.gather_rows(bp.m, bp.d, bp.cd, con_rows, col_rows)
    assert (packed.con_err is not None) == bool(dense)
    if dense:
        assert np.abs(packed.con_err).max() > 0  # error blocks in use, so their terms are compared
    con_w = R.split_rows(con_rows, 3, bp._con_per)
    col_w = R.split_rows(col_rows, 3, bp.cd.pairs_per_world)
    rng = np.random.default_rng(1)
    a = b = 0
    for w in range(3):
        nc, npair = len(con_w[w]), len(col_w[w])
        hr = HR.HostRows(packed.take(slice(a, a + nc), slice(b, b + npair)), 7)
        a, b = a + nc, b + npair
        assert hr.n == nc + npair
        sl_con = R.ConstraintSlicer(bp.m, bp.d, con_w[w])
        sl_col = col.CollisionSlicer(bp.m, bp.d, bp.cd, col_w[w])
        ks = [rng.uniform(-1, 1, 7) for _ in range(4)] + [np.sign(rng.uniform(-1, 1, 7)), np.zeros(7)]
        for k in ks:
            v, J = hr(k)
            parts = [sl_con(k)] if nc else []
            if npair:
                parts.append(sl_col(k))
            if not parts:
                assert v.shape == (0,)
                continue
            vd = np.concatenate([p[0] for p in parts])
            Jd = np.concatenate([p[1] for p in parts])
            scale = 1.0 + np.abs(vd).max()
            np.testing.assert_allclose(v, vd, rtol=0, atol=1e-13 * scale)
            np.testing.assert_allclose(J, Jd, rtol=0, atol=1e-12 * (1.0 + np.abs(Jd).max()))


def test_host_rows_without_rows_and_bad_blocks():
    z = np.zeros((0, 8))
    empty = HR.PackedRows(
        z.astype(np.int32),
        z,
        np.zeros(0),
        None,
        z.astype(np.int32),
        np.zeros((0, 8, 3)),
        np.zeros((0, 4, 3)),
        np.zeros((0, 4)),
        np.zeros(0, np.int32),
    )
    v, J = HR.HostRows(empty, 7)(np.zeros(7))
    assert v.shape == (0,) and J.shape == (0, 7)
    # a pair without half-space rows is never certified (as on the device)
    one = HR.PackedRows(
        z.astype(np.int32),
        z,
        np.zeros(0),
        None,
        np.zeros((1, 8), np.int32),
        np.zeros((1, 8, 3)),
        np.zeros((1, 4, 3)),
        np.zeros((1, 4)),
        np.zeros(1, np.int32),
    )
    v, J = HR.HostRows(one, 7)(np.zeros(7))
    assert v[0] >= 1e300 and not J.any()
    bad = HR.PackedRows(
        np.zeros((1, 8), np.int32),
        np.zeros((1, 8)),
        np.zeros(1),
        np.zeros((1, 14, 4)),
        z.astype(np.int32),
        np.zeros((0, 8, 3)),
        np.zeros((0, 4, 3)),
        np.zeros((0, 4)),
        np.zeros(0, np.int32),
    )
    with pytest.raises(ValueError, match="k coefficients"):
        HR.HostRows(bad, 7)


def test_pool_plans_match_threads_and_pass_the_recheck(pool):
    """Per world: the same status as the threads' lockstep, k equal to rounding; every certified k
    passes an independent single-world planner's re-check."""
    worlds, q0, qd0, wps = batch_problems(4)
    worlds[1] = dataclasses.replace(worlds[1], planner=dataclasses.replace(worlds[1].planner, k_range=(0.05,) * 7))
    bt = Planner(worlds, PlannerOptions(time_limit=120.0))
    bp = Planner(worlds, PlannerOptions(time_limit=120.0), pool=pool)
    rt = bt.plan(q0, qd0, None, wps)
    rp = bp.plan(q0, qd0, None, wps)
    assert sum(r.ok for r in rp) >= 2
    for w, (a, b) in enumerate(zip(rt, rp)):
        assert a.status == b.status and a.n_active == b.n_active and a.n_rows == b.n_rows
        if a.k is None:
            assert b.k is None
            continue
        np.testing.assert_allclose(b.k, a.k, rtol=0, atol=1e-7)
        single = Planner([worlds[w]])
        R.reach_all(single.m, single.d, q0[w], qd0[w], np.zeros(7))
        col.build(single.m, single.d, single.cd)
        ok, why = single.recheck(b.k)[0]
        assert ok, why
    # a world mask plans only the listed worlds, in the pool as without it
    masked = bp.plan(q0, qd0, None, wps, worlds=[0, 2])
    assert masked[1] is None and masked[3] is None
    for w in (0, 2):
        assert masked[w].status == rp[w].status


def test_pool_failures_brake(pool):
    """A task that raises in its worker and a worker killed between iterations: solver_error results
    (or a fresh pool), never an exception in the parent."""
    bad = HR.PackedRows(
        np.zeros((1, 8), np.int32),
        np.zeros((1, 8)),
        np.zeros(1),
        np.zeros((1, 14, 4)),
        np.zeros((0, 8), np.int32),
        np.zeros((0, 8, 3)),
        np.zeros((0, 4, 3)),
        np.zeros((0, 4)),
        np.zeros(0, np.int32),
    )
    z = np.zeros(7)
    import time

    task = SolveTask(z, np.ones(7), z, z, np.ones(7), 1.0, bad, None, time.time() + 30.0, 1e-6, "cost")
    out = pool.solve([task])
    assert out[0].status == "solver_error" and out[0].x is None and "k coefficients" in out[0].reason
    os.kill(pool.pids[0], signal.SIGKILL)
    worlds, q0, qd0, wps = batch_problems(3)
    bp = Planner(worlds, PlannerOptions(time_limit=120.0), pool=pool)
    res = bp.plan(q0, qd0, None, wps)  # every world gets a result: planned by the fresh pool or braking
    assert all(r.status in ("certified", "infeasible", "solver_error") for r in res)
    res = bp.plan(q0, qd0, None, wps)
    assert all(r.status != "solver_error" for r in res) and any(r.ok for r in res)


def test_pool_closes_without_waiting():
    """close() returns within about its grace, and no worker of the pool is left."""
    import multiprocessing as mp
    import time

    from waitr_warp.planning import solve_pool as SP

    p = SolvePool(2)
    pids = set(p.pids)
    assert {c.pid for c in mp.active_children()} >= pids
    t = time.perf_counter()
    p.close(grace=0.5)
    assert time.perf_counter() - t < 3.0
    time.sleep(0.1)
    assert not pids & {c.pid for c in mp.active_children()}
    p.close()  # twice: nothing to do
    assert SP.CLOSE_GRACE_S <= 2.0


def test_pool_refuses_bad_input():
    with pytest.raises(ValueError, match=">= 1 worker"):
        SolvePool(0)


def test_lockstep_study_with_solver_processes(tmp_path):
    """The lockstep driver with --solver-procs: per trial the outcome and iteration count of the
    driver without it, and accepted k equal to rounding."""
    import json
    from pathlib import Path

    from waitr_warp.trials import lockstep as LS
    from waitr_warp.trials import study as S

    ks = {}
    out = {}
    for procs in (0, 2):
        specs = S.make_specs(tmp_path / f"p{procs}", [("waitr", "sl"), ("armour", "sl")], n_random=2, seed=5, time_limit=60.0)
        for s in specs:
            s["cfg"]["max_iterations"] = 3
        got = ks[procs] = {}
        LS.run_lockstep(
            specs, solver_procs=procs, log=lambda s, i, r, got=got: got.setdefault(Path(s["out"]).name, []).append(r.k)
        )
        out[procs] = {Path(s["out"]).name: json.loads(Path(s["out"]).read_text()) for s in specs}
    assert out[0].keys() == out[2].keys() and len(out[0]) == 4
    for name, a in out[0].items():
        b = out[2][name]
        assert (a["outcome"], a["iterations"]) == (b["outcome"], b["iterations"]), name
        for ka, kb in zip(ks[0][name], ks[2][name], strict=True):
            assert (ka is None) == (kb is None)
            if ka is not None:
                np.testing.assert_allclose(kb, ka, rtol=0, atol=1e-7)
    assert any(k is not None for v in ks[2].values() for k in v)


def test_study_cli_solver_procs_checks(tmp_path):
    from typer.testing import CliRunner

    from waitr_warp.cli import app

    r = CliRunner().invoke(
        app, ["study", "--random", "1", "--driver", "process", "--solver-procs", "2", "--out", str(tmp_path / "s")]
    )
    assert r.exit_code != 0 and "--solver-procs" in r.output and "service" in r.output
    r = CliRunner().invoke(app, ["study", "--random", "1", "--solver-procs", "-1", "--out", str(tmp_path / "s")])
    assert r.exit_code != 0 and "--solver-procs" in r.output


def test_engine_batch_with_solver_processes():
    """The importers' batch form: with a pool, the same plans as without; each certified k gives
    rows <= 0 through ``constraints``."""
    from waitr_warp.api import Engine

    worlds, q0, qd0, wps = batch_problems(3)
    plain = Engine(worlds, time_limit=120.0).plan(q0, qd0, None, wps)
    with Engine(worlds, time_limit=120.0, solver_procs=2) as eng:
        assert eng.pool is not None and len(eng.pool.pids) == 2
        res = eng.plan(q0, qd0, None, wps)
        assert [r.status for r in res] == [r.status for r in plain] and any(r.ok for r in res)
        K = np.array([r.k if r.ok else np.zeros(7) for r in res])
        rows = eng.constraints(K)
        for w, r in enumerate(res):
            if r.ok:
                np.testing.assert_allclose(r.k, plain[w].k, rtol=0, atol=1e-7)
                assert rows[w].max() <= 0.0
    assert eng.pool is None
