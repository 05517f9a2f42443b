"""The planner in closed loop: every iteration returns a re-checked k or brakes; WAITR reaches a
goal in MuJoCo with no physics-measured violation."""

import numpy as np
import pytest

from waitr_warp.options import PlannerOptions
from waitr_warp.planning.planner import Planner
from waitr_warp.scenes.scenario import load_scenario, make_world
from waitr_warp.scenes.worlds import generate_worlds
from waitr_warp.trials.run import TrialConfig, run_trial


@pytest.fixture(scope="module")
def default_world():
    return load_scenario("scenarios/default.toml")


def test_iteration_returns_rechecked_k_or_brakes(default_world, rng):
    """Random initial states (some infeasible: fast, near obstacles): each result either carries a k
    that passes an independent re-check of every row, or no k with a status that says why."""
    worlds = [default_world] + generate_worlds(2, seed=3)
    seen = set()
    for w in worlds:
        p = Planner([w], PlannerOptions(time_limit=5.0))
        p.warmup(w.q_start)
        for trial in range(6):
            qd0 = rng.uniform(-0.6, 0.6, 7) * (trial % 3 == 2)
            q0 = w.q_start + rng.uniform(-0.05, 0.05, 7)
            wp_ = q0 + rng.uniform(-0.5, 0.5, 7)
            res = p.plan(q0, qd0, np.zeros(7), wp_)[0]
            seen.add(res.status)
            if res.ok:
                assert np.all(np.abs(res.k) <= 1.0)
                ok, why = p.recheck(res.k)[0]
                assert ok, why
            else:
                assert res.k is None and res.status in ("infeasible", "timeout", "solver_error") and res.reason
    assert "certified" in seen and len(seen) >= 2, seen  # both branches exercised


def test_recheck_rejects_a_colliding_k(default_world):
    """A box placed where the tray ends up for k = e_1: the independent re-check refuses that k."""
    from waitr_warp.reachability import collision as col
    from waitr_warp.reachability import reach as R
    from waitr_warp.scenes import geometry

    w0 = default_world
    q_end = w0.q_start.copy()
    q_end[0] += np.pi / 72  # where the plan k = e_1 comes to rest
    _, p_tray, _ = geometry.tray_box(w0.arm, q_end)
    w = make_world(w0.q_start, w0.q_goal, [(p_tray, (0.03, 0.03, 0.03))], arm=w0.arm, validate=False)
    p = Planner([w])
    R.reach_all(p.m, p.d, w.q_start)
    col.build(p.m, p.d, p.cd)
    k = np.zeros(7)
    k[0] = 1.0
    ok, why = p.recheck(k)[0]
    assert not ok and "collision" in why, why


def test_waitr_reaches_a_goal_without_violations(default_world):
    """Closed loop in MuJoCo (robust controller, true parameters drawn in [Delta]): a goal 0.15 rad
    away along joint 1 (which keeps the tray level) is reached; no slip, tip, lift-off, collision,
    limit or tracking-bound violation is measured."""
    w0 = default_world
    goal = w0.q_start.copy()
    goal[0] += 0.15
    w = make_world(w0.q_start, goal, w0.obstacles, arm=w0.arm, name="near_goal")
    r = run_trial(w, TrialConfig(planner="waitr", hlp="sl", max_iterations=12))
    assert r["outcome"] == "goal", r["stop_reason"]
    assert r["violations"] == []
    assert r["max_slip_m"] < 0.002 and r["max_tracking_error_rad"] <= r["eps_p"]
    assert r["planning_time_s"]["max"] < 1.0


def test_armour_slips_where_waitr_does_not():
    """Low friction (mu = 0.08), a wide k range (0.25 rad) and a 1 s horizon: ARMOUR's plans, blind
    to the contact wrench, make the object slide in MuJoCo; WAITR certifies no such plan and brakes
    (here it cannot move at all), so the object stays put."""
    from waitr_warp.model.objects import ObjectSpec
    from waitr_warp.model.robot import ExtendedArm, load_robot
    from waitr_warp.scenes.scenario import PlannerSettings
    from waitr_warp.sim.configs import HOME_LEVEL

    arm = ExtendedArm(load_robot(), obj=ObjectSpec(mu=0.08))
    q0 = np.array(HOME_LEVEL, float)
    goal = q0.copy()
    goal[0] += 1.2
    ps = PlannerSettings(t_plan=0.5, t_final=1.0, n_intervals=40, k_range=tuple([0.25] * 7))
    w = make_world(q0, goal, [], arm=arm, planner=ps, name="low_friction")
    out = {}
    for planner in ("armour", "waitr"):
        out[planner] = run_trial(w, TrialConfig(planner=planner, hlp="sl", max_iterations=6, nmono=16))
    armour, waitr = out["armour"], out["waitr"]
    assert armour["outcome"] == "violation" and "slip" in {v["kind"] for v in armour["violations"]}
    assert armour["max_slip_m"] > 0.002
    assert waitr["outcome"] != "violation" and waitr["violations"] == []
    assert waitr["max_slip_m"] < 0.002
