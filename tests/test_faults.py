"""Fault injection (issue 9, part 6): every fault ends in a braking stop or a clear trial outcome
with its reason, and loses no other trial.

(a) IPOPT cut off at its time limit -> the iteration fails ("timeout", reason "time limit: ..."),
    the arm executes the previous plan's braking tail, nothing uncertified is accepted.
(b) a NaN state from the simulator -> outcome "error", error kind "sim_diverged", with the reason.
(c) a diverging simulation (huge torque, velocity blow-up: MuJoCo warns and resets) -> likewise.
(d) a PZ / collision capacity overflow -> the planner refuses ("capacity", with the reason); brake.
(e) a study worker killed mid-trial, a hung trial, a trial that raises -> the trial is rerun or
    written as "error" ("worker_crashed" / "trial_timeout" / "exception"); the others finish.

Faults are injected through wrappers (a cyipopt.Problem subclass, a SimWorld driver that tampers
with torques, state or reports, the arena flags after the real reach_all, fake study trials), so
the code under test is the production path. Trials use the default scenario, a 5 s budget (far
above the ~0.1 s plans, so that machine load changes nothing) and at most 3 iterations.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

# A spawned study worker re-imports this module to find its trial function: this delay (set by a
# test through the environment, which workers inherit) makes such a worker slow to start.
if float(os.environ.get("WAITR_TEST_WORKER_IMPORT_DELAY", "0")) > 0:
    time.sleep(float(os.environ["WAITR_TEST_WORKER_IMPORT_DELAY"]))

ITERS = 3


@pytest.fixture(scope="module")
def world():
    from waitr_warp.scenes.scenario import load_scenario

    return load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "default.toml")


def cfg(**kw):
    from waitr_warp.trials.run import TrialConfig

    base = dict(max_iterations=ITERS, time_limit=5.0, max_failures=1)
    base.update(kw)
    return TrialConfig(**base)


def drive(world, config, on_plan=None, before_step=None, after_step=None):
    """run_trial's loop with hooks: before_step(i, sim, u) -> u, after_step(i, sim, rep) -> rep.

    Returns (result, trace) with trace[i] = (time, q, qd) of the report after step i as sent."""
    from waitr_warp.sim.world import SimWorld
    from waitr_warp.trials.run import trial_process

    gen = trial_process(world, config, on_plan=on_plan)
    _, params = next(gen)
    sim = SimWorld(world.arm, world.obstacles, q0=world.q_start, timestep=config.timestep, params=params)
    trace = []
    try:
        u = gen.send(sim.report())
        while True:
            i = len(trace)
            if before_step is not None:
                u = before_step(i, sim, u)
            sim.step(u)
            rep = sim.report()
            if after_step is not None:
                rep = after_step(i, sim, rep)
            trace.append((rep.time, rep.q, rep.qd))
            u = gen.send(rep)
    except StopIteration as stop:
        return stop.value, trace


def check_error_result(res, kind, *phrases):
    """Outcome "error" with its kind and reason, JSON-clean, counted apart by summarize."""
    from waitr_warp.trials import study as S

    assert res["outcome"] == "error", res["outcome"]
    assert res["error"]["kind"] == kind, res["error"]
    for p in phrases:
        assert p in res["error"]["detail"], res["error"]["detail"]
    assert kind in res["stop_reason"] and res["error"]["detail"] in res["stop_reason"]
    json.dumps(res, allow_nan=False)  # every number finite: nothing measured after the fault
    res = {**res, "method": "waitr+sl"}
    s = S.summarize([res], [("waitr", "sl")])["waitr+sl"]
    assert (s["trials"], s["goals"], s["safe_stops"], s["iteration_limits"], s["violations"], s["errors"]) == (1, 0, 0, 0, 0, 1)
    assert s["errors_by_kind"] == {kind: 1}


# --- (a) IPOPT cut off at its time limit ------------------------------------------------------


def cutting_cyipopt(cut_from: int):
    """A cyipopt stand-in whose Problem gets a tiny max_wall_time from its ``cut_from``-th solve on
    (IPOPT then really stops on its wall-time check, status -5)."""
    import cyipopt

    class Problem(cyipopt.Problem):
        solves = 0

        def solve(self, x0, *a, **k):
            Problem.solves += 1
            if Problem.solves >= cut_from:
                self.add_option("max_wall_time", 1e-9)
            return super().solve(x0, *a, **k)

    return type("cyipopt_cut", (), {"Problem": Problem}), Problem


def test_ipopt_cut_off_is_a_timeout(world, monkeypatch):
    import waitr_warp.planning.nlp as N
    import waitr_warp.planning.planner as P

    p = P.Planner([world], P.PlannerOptions(time_limit=5.0))
    p.warmup(world.q_start)
    qd0 = 0.3 * np.array([1, -1, 1, 1, -1, 1, 1.0])  # moving: constraints bind, IPOPT runs
    free = p.plan(world.q_start, qd0, np.zeros(7), world.q_goal)[0]
    assert free.ok and free.n_active > 0, (free.status, free.reason)
    shim, Problem = cutting_cyipopt(1)
    monkeypatch.setattr(N, "cyipopt", shim)  # the IPOPT solve lives in planning/nlp.py
    res = p.plan(world.q_start, qd0, np.zeros(7), world.q_goal)[0]
    assert Problem.solves == 1
    assert not res.ok and res.k is None
    assert res.status == "timeout" and res.reason.startswith("time limit: IPOPT stopped"), res.reason
    assert "status -5" in res.reason and res.ipopt_status == "Maximum wall time exceeded"


def test_ipopt_out_of_budget_with_slow_callbacks(world, monkeypatch):
    """The real budget: callbacks slowed to 0.3 s each, a 1 s time limit. IPOPT (or, on a very
    loaded machine, the reachable sets) runs out of it; the iteration is a timeout, no k."""
    import waitr_warp.planning.planner as P

    p = P.Planner([world], P.PlannerOptions(time_limit=1.0))
    p.warmup(world.q_start)
    real = P.NLP._eval

    def slow(self, x):
        if self._x is None or not np.array_equal(x, self._x):
            time.sleep(0.3)
        real(self, x)

    monkeypatch.setattr(P.NLP, "_eval", slow)
    qd0 = 0.3 * np.array([1, -1, 1, 1, -1, 1, 1.0])
    res = p.plan(world.q_start, qd0, np.zeros(7), world.q_goal)[0]
    assert res.status == "timeout" and res.k is None, (res.status, res.reason)
    assert res.reason.startswith("time limit:"), res.reason
    assert res.times["total"] < 1.0 + 0.6  # stopped near the budget (one callback late at most)


def test_trial_brakes_when_ipopt_is_cut_off(world, monkeypatch):
    """Iteration 1 is certified, iteration 2's solve is cut off: the arm runs plan 1's braking tail
    to rest and the trial stops safely with the reason; every accepted k passes the re-check."""
    from oracle.reach import desired_state

    import waitr_warp.planning.nlp as N

    shim, Problem = cutting_cyipopt(2)
    monkeypatch.setattr(N, "cyipopt", shim)  # the IPOPT solve lives in planning/nlp.py
    plans = []

    kr = []

    def on_plan(planner, res, t):
        ok = None if res.k is None else planner.recheck(res.k)[0]
        plans.append((res.status, res.reason, res.k, ok, t))
        kr.append(planner.m.kr_np)

    res, trace = drive(world, cfg(), on_plan=on_plan)
    assert Problem.solves == 2, "the second iteration never reached IPOPT"
    assert [p[0] for p in plans] == ["certified", "timeout"], plans
    assert plans[0][3] == (True, "") and plans[1][2] is None
    assert res["outcome"] == "safe_stop" and res["error"] is None and res["braking_iterations"] == 1
    assert "timeout" in res["stop_reason"] and "time limit" in res["stop_reason"], res["stop_reason"]
    # braking tail: plan 1 ends at rest at t_f; the arm is there and still
    z = np.zeros(7)
    ps = world.planner
    q_rest = desired_state(world.q_start, z, z, kr[0], plans[0][2], ps.t_final, ps.t_final)[0]
    t_end, q_end, qd_end = trace[-1]
    assert t_end >= ps.t_final  # the whole plan, tail included, was executed
    assert np.abs(qd_end).max() < 0.05, qd_end
    assert np.abs(q_end - q_rest).max() < res["eps_p"], (q_end, q_rest)
    assert not res["violations"]


# --- (b), (c) a simulator that stops being physics --------------------------------------------


def test_nan_report_ends_trial_as_error(world):
    def poison(i, sim, rep):
        if i == 300:
            rep.q = rep.q.copy()
            rep.q[2] = np.nan
        return rep

    res, trace = drive(world, cfg(max_failures=3), after_step=poison)
    assert len(trace) == 301  # no torque was asked for after the bad report
    check_error_result(res, "sim_diverged", "non-finite q")
    assert res["error"]["time"] == pytest.approx(0.300)
    assert res["sim_time_s"] == pytest.approx(0.300)  # the last good report


def test_nan_velocity_in_mujoco_ends_trial_as_error(world):
    """NaN written into MuJoCo's qvel: MuJoCo warns and auto-resets to qpos0 (finite, but not this
    trial's physics); SimWorld's fault names it."""

    def poison(i, sim, u):
        if i == 250:
            sim.data.qvel[sim._vadr[3]] = np.nan
        return u

    res, trace = drive(world, cfg(max_failures=3), before_step=poison)
    assert len(trace) == 251
    check_error_result(res, "sim_diverged", "MuJoCo: NaN, inf or huge value in qvel", "reset the simulation")


def test_huge_torque_divergence_ends_trial_as_error(world):
    def blow_up(i, sim, u):
        return np.full(7, 1e8) if i >= 200 else u

    res, trace = drive(world, cfg(max_failures=3), before_step=blow_up)
    assert len(trace) < 260, len(trace)  # caught within a few steps of the blow-up
    check_error_result(res, "sim_diverged", "MuJoCo: NaN, inf or huge value")
    # the breaches measured before MuJoCo gave up are kept for inspection
    assert {v["kind"] for v in res["violations"]} <= {
        "torque_limit",
        "velocity_limit",
        "joint_limit",
        "collision",
        "slip",
        "tip",
        "lift_off",
        "tracking_bound",
    }


def test_velocity_blow_up_ends_trial_as_error(world):
    def blow_up(i, sim, u):
        if i == 150:
            sim.data.qvel[sim._vadr[0]] = 1e12
        return u

    res, trace = drive(world, cfg(max_failures=3), before_step=blow_up)
    assert len(trace) == 151
    check_error_result(res, "sim_diverged", "qvel")


def test_simulator_reset_without_warning_is_caught():
    """A simulator that resets silently (time goes back) or reports inf: sim_fault says so."""
    from waitr_warp.sim.world import StepReport
    from waitr_warp.trials.run import sim_fault

    ok = StepReport(time=0.5, rel=np.zeros(3), slip=0.0, tilt=0.0, gap=0.0, q=np.zeros(7), qd=np.zeros(7))
    assert sim_fault(ok, 0.499) == ""
    assert "time went from" in sim_fault(ok, 0.5)
    assert "non-finite qd" in sim_fault(StepReport(0.5, np.zeros(3), 0, 0, 0, q=np.zeros(7), qd=np.full(7, np.inf)))
    assert "non-finite slip" in sim_fault(StepReport(0.5, np.zeros(3), np.nan, 0, 0, q=np.zeros(7), qd=np.zeros(7)))
    assert sim_fault(StepReport(0.5, np.zeros(3), 0, 0, 0, q=np.zeros(7), qd=np.zeros(7), fault="boom")) == "boom"


def test_run_trial_with_a_raising_simulator(world, monkeypatch):
    import waitr_warp.trials.run as run
    from waitr_warp.sim.world import SimWorld

    class Broken(SimWorld):
        def step(self, tau):
            if self.time >= 0.2:
                raise RuntimeError("solver exploded")
            super().step(tau)

    monkeypatch.setattr(run, "SimWorld", Broken)
    res = run.run_trial(world, cfg(max_failures=3))
    check_error_result(res, "sim_diverged", "the simulator raised RuntimeError: solver exploded")


def test_nonfinite_controller_torque_ends_trial(world, monkeypatch):
    import waitr_warp.trials.run as run
    from waitr_warp.kernels.robust import S_FINITE

    real = run.make_controller

    class NanAfter100:
        """The trial's controller whose torque turns NaN after 100 steps (u and its finite flag)."""

        def __init__(self, ctrl):
            self.ctrl, self.sc, self.calls = ctrl, ctrl.sc, 0

        def set_plan(self, *a):
            self.ctrl.set_plan(*a)

        def track(self, t, q, qd):
            self.calls += 1
            u = self.ctrl.track(t, q, qd)
            if self.calls > 100:
                u[:] = np.nan
                self.sc[0, S_FINITE] = 0.0
            return u

    def nan_controller(world_, params, options):
        ctrl, kind = real(world_, params, options)
        return NanAfter100(ctrl), kind

    monkeypatch.setattr(run, "make_controller", nan_controller)
    res, trace = drive(world, cfg(max_failures=3))
    assert len(trace) == 100
    check_error_result(res, "controller_nonfinite", "torque")


# --- (d) capacity overflow --------------------------------------------------------------------


def inject_scratch_overflow(monkeypatch, from_call: int):
    """After the real reach_all (from its ``from_call``-th call on) mark a scratch overflow in
    interval 3, as the product kernel does when a product does not fit."""
    from waitr_warp.reachability import reach as R

    real = R.reach_all
    calls = [0]

    def reach_all(m, d, *a, **k):
        real(m, d, *a, **k)
        calls[0] += 1
        if calls[0] >= from_call:
            f = d.arena.flags.numpy().copy()
            f[3, 1] += 1
            d.arena.flags.assign(f)

    monkeypatch.setattr(R, "reach_all", reach_all)
    return calls


def test_scratch_overflow_refuses_to_certify(world, monkeypatch):
    from waitr_warp.options import PlannerOptions
    from waitr_warp.planning.planner import Planner

    p = Planner([world], PlannerOptions(time_limit=5.0))
    p.warmup(world.q_start)
    assert p.plan(world.q_start, np.zeros(7), np.zeros(7), world.q_goal)[0].ok
    inject_scratch_overflow(monkeypatch, 1)
    res = p.plan(world.q_start, np.zeros(7), np.zeros(7), world.q_goal)[0]
    assert not res.ok and res.k is None and res.status == "capacity"
    assert "PZ scratch overflow in 1 of" in res.reason and "capacity exceeded" in res.reason, res.reason


def test_engine_refuses_sets_past_capacity(world, monkeypatch):
    """Engine: a scratch overflow in reachable_sets raises CapacityError and leaves no bounds to read;
    in plan it is status "capacity" for every world and bounds stay unreadable."""
    from waitr_warp.api import Engine
    from waitr_warp.errors import CapacityError

    eng = Engine([world, world])
    inject_scratch_overflow(monkeypatch, 1)
    with pytest.raises(CapacityError, match="scratch overflow"):
        eng.reachable_sets(world.q_start)
    with pytest.raises(RuntimeError, match="reachable_sets"):
        eng.bounds(np.zeros(7))
    res = eng.plan(world.q_start, None, None, world.q_goal)
    assert [r.status for r in res] == ["capacity", "capacity"] and all(r.k is None and r.n_rows > 0 for r in res)
    with pytest.raises(RuntimeError, match="reachable_sets"):
        eng.constraints(np.zeros(7))


def test_collision_capacity_refuses_to_certify(world):
    from waitr_warp.options import PlannerOptions
    from waitr_warp.planning.planner import Planner
    from waitr_warp.reachability import collision as col

    p = Planner([world], PlannerOptions(time_limit=5.0))
    p.cd = col.make_collision_data(p.m, p.d, world.obstacles, max_rows=1)  # a pair needs up to 30
    p.recheck_col = col.CollisionSlicer(p.m, p.d, p.cd, col.all_rows(p.cd))
    p.warmup(world.q_start)  # loads kernels: capacities are plan()'s business
    res = p.plan(world.q_start, np.zeros(7), np.zeros(7), world.q_goal)[0]
    assert not res.ok and res.status == "capacity"
    assert res.reason.startswith("CollisionCapacityError: a pair needs") and "buffers hold 1" in res.reason


def test_tiny_nmono_is_sound_or_refused(world):
    """nmono = 2 (the least that holds a factor) truncates nearly everything into radii (sound,
    counted): the iteration either refuses with a reason or returns a k that passes the independent
    re-check. nmono = 1 is refused before any kernel runs (a factor would overrun its slot)."""
    from waitr_warp.options import PlannerOptions
    from waitr_warp.planning.planner import Planner
    from waitr_warp.reachability.arena import read_arena

    with pytest.raises(ValueError, match="nmono.*must be in"):
        Planner([world], PlannerOptions(nmono=1))
    p = Planner([world], PlannerOptions(time_limit=5.0, nmono=2))
    p.warmup(world.q_start)
    res = p.plan(world.q_start, np.zeros(7), np.zeros(7), world.q_goal)[0]
    assert read_arena(p.d.arena).flag_dict()["truncations"] > 0
    if res.ok:
        assert p.recheck(res.k)[0] == (True, "")
    else:
        assert res.k is None and res.reason


def test_trial_brakes_on_capacity_overflow(world, monkeypatch):
    calls = inject_scratch_overflow(monkeypatch, 3)  # warmup, iteration 1 clean; iteration 2 overflows
    statuses = []
    res, trace = drive(world, cfg(), on_plan=lambda pl, r, t: statuses.append((r.status, r.k is None)))
    assert calls[0] == 3
    assert statuses == [("certified", False), ("capacity", True)]
    assert res["outcome"] == "safe_stop" and "capacity" in res["stop_reason"] and "scratch overflow" in res["stop_reason"]
    assert np.abs(trace[-1][2]).max() < 0.05  # braked to rest


def test_planner_exception_brakes(world, monkeypatch):
    """A planner that raises (a bug) fails its iteration ("planner_error") and the arm brakes."""
    import waitr_warp.trials.run as run

    real = run.Planner.plan
    n = [0]

    def plan(self, *a, **k):
        n[0] += 1
        if n[0] == 2:
            raise ZeroDivisionError("bug in the planner")
        return real(self, *a, **k)

    monkeypatch.setattr(run.Planner, "plan", plan)
    res, trace = drive(world, cfg())
    assert res["outcome"] == "safe_stop" and res["error"] is None
    assert "planner_error (ZeroDivisionError: bug in the planner)" in res["stop_reason"], res["stop_reason"]
    assert np.abs(trace[-1][2]).max() < 0.05


# --- (e) the study: killed, hung and raising trials -------------------------------------------


def fake_trial(spec):
    """A study trial stand-in (runs in the worker processes): writes its pid, sleeps, writes a
    result; spec["fault"] = "hang" sleeps for ever, "self_kill" SIGKILLs its own worker."""
    from waitr_warp.trials import study as S

    out = Path(spec["out"])
    out.with_suffix(".pid").write_text(str(os.getpid()))
    fault = spec.get("fault")
    if fault == "self_kill":
        os.kill(os.getpid(), signal.SIGKILL)
    if fault == "hang":
        time.sleep(3600)
    time.sleep(spec.get("sleep", 0.2))
    res = S.error_record(spec, "none", "")
    res.update(outcome="goal", error=None, stop_reason="", max_slip_m=0.0, max_tilt_rad=0.0, goal_distance_rad=0.0)
    S.write_result(spec, res)
    return res


def fake_specs(out: Path, n: int, **faults):
    (out / "trials").mkdir(parents=True, exist_ok=True)
    specs = []
    for i in range(n):
        s = {
            "world": f"w{i}",
            "method": "waitr+sl",
            "out": str(out / "trials" / f"w{i}__waitr+sl.json"),
            "cfg": {"planner": "waitr", "hlp": "sl"},
        }
        s.update(faults.get(f"w{i}", {}))
        specs.append(s)
    return specs


def kill_when_started(spec, times: int = 1):
    """A thread that SIGKILLs the worker running ``spec`` once it has started it (``times`` times)."""
    pid_file = Path(spec["out"]).with_suffix(".pid")

    def run():
        killed = set()
        deadline = time.time() + 120
        while len(killed) < times and time.time() < deadline:
            try:
                pid = int(pid_file.read_text())
            except (FileNotFoundError, ValueError):
                pid = None
            if pid is not None and pid not in killed:
                os.kill(pid, signal.SIGKILL)
                killed.add(pid)
            time.sleep(0.02)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


def _check_study(specs, results, errors: dict):
    from waitr_warp.trials import study as S

    assert [(r["world"], r["method"]) for r in results] == [(s["world"], s["method"]) for s in specs]
    for s, r in zip(specs, results):
        if s["world"] in errors:
            kind, phrase = errors[s["world"]]
            assert r["outcome"] == "error" and r["error"]["kind"] == kind, r
            assert phrase in r["error"]["detail"] and kind in r["stop_reason"], r["error"]
        else:
            assert r["outcome"] == "goal", r
    assert not list(Path(specs[0]["out"]).parent.glob("*.tmp"))
    summary = S.summarize(results, [("waitr", "sl")])["waitr+sl"]
    assert summary["errors"] == len(errors) and summary["goals"] == len(specs) - len(errors)
    assert summary["goals"] + summary["safe_stops"] + summary["iteration_limits"] + summary["violations"] + summary[
        "errors"
    ] == len(specs)


def test_killed_worker_is_reported(tmp_path):
    from waitr_warp.trials import study as S

    specs = fake_specs(tmp_path, 5, w1={"sleep": 30.0})
    th = kill_when_started(specs[1])
    t0 = time.time()
    results = S.run_study(specs, workers=2, retries=0, trial_fn=fake_trial)
    th.join(5)
    assert time.time() - t0 < 25  # w1 never slept its 30 s: it was killed, and nothing waited on it
    _check_study(specs, results, {"w1": ("worker_crashed", "died from signal 9 (SIGKILL)")})
    S.write_outputs(tmp_path, results, S.summarize(results, [("waitr", "sl")]))  # a study with errors writes out


def test_killed_worker_trial_is_rerun(tmp_path):
    from waitr_warp.trials import study as S

    specs = fake_specs(tmp_path, 4, w2={"sleep": 1.0})
    th = kill_when_started(specs[2])
    seen = []
    results = S.run_study(
        specs,
        workers=2,
        retries=1,
        trial_fn=fake_trial,
        progress=lambda d, n, r: seen.append(None if r is None else r["world"]),
    )
    th.join(5)
    _check_study(specs, results, {})
    assert sorted(w for w in seen if w) == [s["world"] for s in specs]  # each reported once


def test_self_killing_trial_reported_after_retries(tmp_path):
    from waitr_warp.trials import study as S

    specs = fake_specs(tmp_path, 3, w0={"fault": "self_kill"})
    results = S.run_study(specs, workers=2, retries=1, trial_fn=fake_trial)
    _check_study(specs, results, {"w0": ("worker_crashed", "(after 2 attempts)")})
    assert results[0]["attempts"] == 2


def test_hung_trial_is_timed_out(tmp_path):
    from waitr_warp.trials import study as S

    specs = fake_specs(tmp_path, 3, w1={"fault": "hang"})
    t0 = time.time()
    results = S.run_study(specs, workers=2, retries=0, trial_timeout=8.0, trial_fn=fake_trial)
    assert time.time() - t0 < 40
    _check_study(specs, results, {"w1": ("trial_timeout", "killed after 8 s")})


def test_slow_worker_start_is_not_a_trial_timeout(tmp_path, monkeypatch):
    """trial_timeout counts from the worker's acknowledgement that it began the trial: a worker that
    takes longer than the timeout to start (spawn + imports on a loaded host) runs its trials."""
    from waitr_warp.trials import study as S

    monkeypatch.setenv("WAITR_TEST_WORKER_IMPORT_DELAY", "4")
    specs = fake_specs(tmp_path, 2)
    t0 = time.time()
    results = S.run_study(specs, workers=2, retries=0, trial_timeout=2.0, trial_fn=fake_trial)
    assert time.time() - t0 > 4.0  # the worker did start slowly
    _check_study(specs, results, {})


@pytest.mark.parametrize("workers", [1, 2])
def test_raising_trial_is_an_error_record(tmp_path, workers):
    """The real run_one: a world file that cannot be read raises inside the trial; it becomes an
    error record (kind "exception", the exception named) and the other trial is unaffected."""
    from waitr_warp.trials import study as S

    specs = fake_specs(tmp_path, 2)
    specs[0]["path"] = str(tmp_path / "missing.toml")
    # run_one for the bad spec, fake_trial for the good one
    results = S.run_study(specs, workers=workers, trial_fn=mixed_trial)
    _check_study(specs, results, {"w0": ("exception", "missing.toml")})


def mixed_trial(spec):
    from waitr_warp.trials import study as S

    return S.run_one(spec) if spec.get("path") else fake_trial(spec)
