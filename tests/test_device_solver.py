"""The batched device NLP solver (issue 23 item 1; ``PlannerOptions(solver="device")``).

- Against IPOPT on the same batch (same worlds, sets, screened rows, starts): the same status, the
  cost within 1 % where both certify, k close.
- Every device-certified k passes the exact re-check and an independent sampled check: Pinocchio
  wrenches and torques along the planned trajectory at sampled true parameters (contact constraints,
  torque and position limits), by point computations that share no code with the sets.
- An obstacle on the only way to the waypoint: a world whose start is boxed in is never certified and
  brakes with the worst row named.
- CUDA against the CPU (skipped without CUDA, with the reason).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import HAS_CUDA
from oracle.reach import desired_state

from waitr_warp.bench.planning import batch_problems, cost_gaps
from waitr_warp.errors import InputError
from waitr_warp.model.dynamics import contact_constraints
from waitr_warp.model.pinocchio_model import build_model, rnea_extended
from waitr_warp.model.uncertainty import sample_params, vertex_params
from waitr_warp.options import PlannerOptions
from waitr_warp.planning.planner import Planner
from waitr_warp.scenes import geometry
from waitr_warp.scenes.scenario import load_scenario, make_world

NW = 6


@pytest.fixture(scope="module")
def batch():
    worlds, q0, qd0, wps = batch_problems(NW)
    opts = PlannerOptions(time_limit=600.0)
    ipo = Planner(worlds, opts)
    dev = Planner(worlds, dataclasses.replace(opts, solver="device"))
    ri = ipo.plan(q0, qd0, None, wps)
    rd = dev.plan(q0, qd0, None, wps)
    return dict(worlds=worlds, q0=q0, qd0=qd0, wps=wps, ipo=ipo, dev=dev, ri=ri, rd=rd)


def test_solver_option_is_checked():
    with pytest.raises(InputError, match="solver"):
        PlannerOptions(solver="gurobi")


def test_device_matches_ipopt_on_the_same_batch(batch):
    ri, rd = batch["ri"], batch["rd"]
    assert [r.status for r in rd] == [r.status for r in ri]
    assert sum(r.ok for r in rd) >= NW - 1  # clear cases: the batch's worlds are planned
    gaps = cost_gaps(rd, ri)
    assert len(gaps) == sum(r.ok for r in ri)
    assert max(abs(g) for g in gaps) < 1e-2, gaps
    for a, b in zip(rd, ri):
        if a.ok and b.ok:
            assert np.abs(a.k - b.k).max() < 0.1
            assert a.ipopt_status.startswith("device SQP") and a.times["solver"] == a.times["ipopt"] > 0


def test_device_matches_ipopt_on_random_states():
    """Random initial states as tests/test_planner.py draws them (some fast: infeasible): per problem the same
    status as IPOPT, the cost within 1 % where both certify; both outcomes are exercised."""
    from waitr_warp.scenes.worlds import generate_worlds

    rng = np.random.default_rng(0)
    seen, gaps = set(), []
    for w in [load_scenario("scenarios/default.toml")] + generate_worlds(1, seed=3):
        pi = Planner([w], PlannerOptions(time_limit=600.0))
        pd = Planner([w], PlannerOptions(time_limit=600.0, solver="device"))
        for trial in range(8):
            qd0 = rng.uniform(-0.6, 0.6, 7) * (trial % 3 == 2)
            q0 = w.q_start + rng.uniform(-0.05, 0.05, 7)
            wpt = q0 + rng.uniform(-0.5, 0.5, 7)
            a = pi.plan(q0, qd0, np.zeros(7), wpt)[0]
            b = pd.plan(q0, qd0, np.zeros(7), wpt)[0]
            assert a.status == b.status, (a.reason, b.reason)
            seen.add(b.status)
            if a.ok:
                gaps.append(abs(b.cost - a.cost) / max(abs(a.cost), 1e-12))
                assert pd.recheck(b.k)[0][0]
            else:
                assert b.k is None and b.reason
    assert {"certified", "infeasible"} <= seen, seen
    assert max(gaps) < 1e-2, gaps


def _sampled_violations(planner, w, world, q0, qd0, k, rng, n=60) -> int:
    """Pinocchio at n sampled times of world w's plan at k (true parameters sampled in [Delta] and at its
    vertices): contact constraints > 0, |nominal torque| > limit, q outside the limits. Returns the count."""
    arm = world.arm
    kr = planner.m.kr_of(w)
    models = [build_model(arm, sample_params(world.intervals, rng)) for _ in range(2)]
    models += [build_model(arm, vertex_params(world.intervals, rng)) for _ in range(2)]
    datas = [m.createData() for m in models]
    nom = build_model(arm)
    nom_d = nom.createData()
    bad = 0
    t_f = world.planner.t_final
    for s, t in enumerate(rng.uniform(0, t_f, n)):
        q, qd, qdd = desired_state(q0, qd0, np.zeros(7), kr, k, t, t_f)
        c = s % len(models)
        wr = rnea_extended(models[c], datas[c], q, qd, qdd)[1]
        bad += int((contact_constraints(wr, arm.obj.mu, arm.obj.contact_radius) > 0).sum())
        tau = rnea_extended(nom, nom_d, q, qd, qdd)[0]
        bad += int((np.abs(tau) > np.asarray(arm.torque_limit)).sum())
        bad += int(((q > arm.upper + 1e-12) | (q < arm.lower - 1e-12)).sum())
    return bad


def test_every_device_certified_k_passes_the_recheck_and_samples(batch):
    dev, rd = batch["dev"], batch["rd"]
    rng = np.random.default_rng(5)
    K = np.array([r.k if r.ok else np.zeros(7) for r in rd])
    verdicts = dev.recheck(K)
    n_cert = 0
    for w, r in enumerate(rd):
        if not r.ok:
            continue
        n_cert += 1
        assert np.all(np.abs(r.k) <= 1.0)
        ok, why = verdicts[w]
        assert ok, why
        assert _sampled_violations(dev, w, batch["worlds"][w], batch["q0"][w], batch["qd0"][w], r.k, rng) == 0
    assert n_cert >= 1


def test_sampled_check_can_fail(batch):
    """The sampled check is not vacuous: at a fast start far from rest, k = 1 breaks a torque or contact limit."""
    dev, w = batch["dev"], 0
    world = batch["worlds"][w]
    rng = np.random.default_rng(1)
    fast = np.full(7, 3.0)
    assert _sampled_violations(dev, w, world, batch["q0"][w], fast, np.ones(7), rng, n=30) > 0


def test_boxed_in_world_is_never_certified():
    """Obstacles around the tray's start pose (every k's plan starts there): no k is collision-free;
    the device solver's answer fails the re-check, the world brakes with the collision named."""
    w0 = load_scenario("scenarios/default.toml")
    _, p_tray, _ = geometry.tray_box(w0.arm, w0.q_start)
    w = make_world(w0.q_start, w0.q_goal, [(p_tray, (0.02, 0.02, 0.02))], arm=w0.arm, validate=False)
    p = Planner([w], PlannerOptions(time_limit=600.0, solver="device"))
    r = p.plan(w.q_start, np.zeros(7), np.zeros(7), w.q_goal)[0]
    assert r.status == "infeasible" and r.k is None
    assert "collision" in r.reason, r.reason
    assert "device SQP" in r.ipopt_status


def test_time_limit_applies():
    worlds, q0, qd0, wps = batch_problems(2)
    p = Planner(worlds, PlannerOptions(time_limit=1e-4, solver="device"))
    for r in p.plan(q0, qd0, None, wps):
        assert r.status == "timeout" and r.k is None and "time limit" in r.reason


def test_engine_plans_with_the_device_solver():
    from waitr_warp.api import Engine

    w = load_scenario("scenarios/default.toml")
    with pytest.raises(InputError, match="solver"):
        Engine(w, solver="cplex")
    eng = Engine(w, solver="device", time_limit=600.0)
    assert eng.options.solver == "device"
    wpt = w.q_start + 0.1 * (w.q_goal - w.q_start)
    r = eng.plan(w.q_start, np.zeros(7), np.zeros(7), wpt)[0]
    assert r.ok and r.ipopt_status.startswith("device SQP")
    assert eng.planner.recheck(r.k)[0][0]


def test_capacity_overflow_is_a_capacity_status():
    from waitr_warp.planning.device_solver import DeviceSolver

    worlds, q0, qd0, wps = batch_problems(2)
    p = Planner(worlds, PlannerOptions(time_limit=600.0, solver="device"))
    p.device_solver = DeviceSolver(2, 3)  # fewer rows than the screening keeps
    for r in p.plan(q0, qd0, None, wps):
        assert r.status == "capacity" and r.k is None and "exceed its capacity of 3" in r.reason


@pytest.mark.cuda
@pytest.mark.skipif(not HAS_CUDA, reason="no CUDA device on this machine")
def test_cuda_agrees_with_cpu():
    worlds, q0, qd0, wps = batch_problems(4)
    opts = PlannerOptions(time_limit=600.0, solver="device")
    rc = Planner(worlds, opts, device="cpu").plan(q0, qd0, None, wps)
    rg = Planner(worlds, opts, device="cuda:0").plan(q0, qd0, None, wps)
    assert [r.status for r in rc] == [r.status for r in rg]
    for a, b in zip(rc, rg):
        if a.ok:
            # (CUDA may contract to FMAs: the rows agree to rounding, so the SQP path may differ in its last bits)
            assert np.abs(a.k - b.k).max() < 1e-4 and abs(a.cost - b.cost) <= 1e-6 * max(1e-3, abs(a.cost))
