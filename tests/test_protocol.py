"""The authors' protocol as defaults, overridable, recorded; outcomes as the paper counts them."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from waitr_warp.options import ControllerOptions
from waitr_warp.planning import planner as P
from waitr_warp.scenes.scenario import load_scenario
from waitr_warp.trials.protocol import GOAL_TOLERANCE, HLP_PROTOCOL, OUTCOMES, method_protocol
from waitr_warp.trials.run import TrialConfig, resolve_protocol, run_trial

DEFAULT_SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "default.toml"


@pytest.fixture(scope="module")
def world():
    return load_scenario(DEFAULT_SCENARIO)


def test_defaults_are_the_authors(world):
    assert (world.planner.t_plan, world.planner.t_final, world.planner.n_intervals) == (1.0, 2.0, 40)
    assert world.planner.goal_tolerance == pytest.approx(math.pi / 30)
    sl = resolve_protocol(world, TrialConfig(planner="waitr", hlp="sl"))
    gb = resolve_protocol(world, TrialConfig(planner="waitr", hlp="graph"))
    ar = resolve_protocol(world, TrialConfig(planner="armour", hlp="graph"))
    assert (sl["max_iterations"], sl["max_failures"]) == (2000, 6)
    assert (gb["max_iterations"], gb["max_failures"]) == (1000, 3)
    assert (ar["max_iterations"], ar["max_failures"]) == (1000, 3)
    assert sl["goal_tolerance"] == GOAL_TOLERANCE
    with pytest.raises(ValueError):
        method_protocol("rrt")


def test_overrides_win_in_order(world):
    """The config beats the scenario's [planner] table, which beats the protocol."""
    w = dataclasses.replace(
        world, planner=dataclasses.replace(world.planner, max_iterations=77, max_failures=2, goal_tolerance=0.2)
    )
    p = resolve_protocol(w, TrialConfig(hlp="sl"))
    assert (p["max_iterations"], p["max_failures"], p["goal_tolerance"]) == (77, 2, 0.2)
    p = resolve_protocol(w, TrialConfig(hlp="sl", max_iterations=5, max_failures=1, goal_tolerance=0.1, V_M=0.002))
    assert (p["max_iterations"], p["max_failures"], p["goal_tolerance"], p["V_M"]) == (5, 1, 0.1, 0.002)


def test_toml_overrides(tmp_path):
    src = (
        open(DEFAULT_SCENARIO)
        .read()
        .replace('hlp = "straight_line"', 'hlp = "straight_line"\nmax_iterations = 9\nmax_failures = 4')
    )
    f = tmp_path / "w.toml"
    f.write_text(src)
    w = load_scenario(f)
    assert (w.planner.max_iterations, w.planner.max_failures) == (9, 4)


def _failing_plan(self, q0, qd0, qdd0, waypoints, k_init=None, worlds=None):
    return [P.PlanResult(None, "infeasible", "forced by the test", times={"total": 0.0})]


def test_failure_streak_is_a_safe_stop_and_the_cap_an_iteration_limit(world, monkeypatch):
    monkeypatch.setattr(P.Planner, "plan", _failing_plan)
    r = run_trial(world, TrialConfig(hlp="sl", max_failures=2, max_iterations=10))
    assert r["outcome"] == "safe_stop" and r["iterations"] == 2 and r["braking_iterations"] == 2
    assert "2 consecutive failed plans" in r["stop_reason"] and r["violations"] == []
    assert r["protocol"]["max_failures"] == 2 and r["protocol"]["max_iterations"] == 10
    # the options the trial resolved once, both of them, are in its record
    assert r["options"]["planner"]["nmono"] == TrialConfig().nmono and r["options"]["planner"]["contact"] is True
    assert r["options"]["controller"] == dataclasses.asdict(ControllerOptions.for_trial(TrialConfig(hlp="sl")))
    r = run_trial(world, TrialConfig(hlp="sl", max_failures=5, max_iterations=3))
    assert r["outcome"] == "iteration_limit" and r["iterations"] == 3
    assert "iteration limit (3)" in r["stop_reason"]
    assert set(OUTCOMES) >= {"goal", "safe_stop", "iteration_limit", "violation"}


def test_goal_is_per_joint_within_tolerance_at_rest(world):
    """The default world is reachable in a few plans: the goal test is the per-joint max norm."""
    w = dataclasses.replace(world, q_goal=world.q_start + np.r_[0.05, 0, 0, 0, 0, 0, 0.0])
    r = run_trial(w, TrialConfig(hlp="sl", max_iterations=4, time_limit=30.0))
    assert r["outcome"] == "goal", r["stop_reason"]
    assert r["goal_distance_rad"] <= GOAL_TOLERANCE and r["final_speed_rad_s"] < 1e-2
    assert r["protocol"]["goal_tolerance"] == GOAL_TOLERANCE
    assert set(HLP_PROTOCOL) == {"sl", "graph"}
