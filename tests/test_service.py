"""The service study driver (issue 25): trials advance independently in actor processes, one planning
service batches whatever requests are pending.

Per trial it gives what the process driver (one trial, its own planner) gives: the same outcome,
iteration count and final state, the accepted k sequence equal to 1e-9; its records say which driver
ran them and keep the per-trial compute apart from the latency; a dead actor's trials are rerun.
Tiny worlds, small iteration caps.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import _drivers  # (tests/ is on sys.path)
import numpy as np
import pytest

from waitr_warp.trials import service as SV
from waitr_warp.trials import study as S

CAPS = (2, 4, 3)  # per world: trials end at different times, so the batches change


def specs_of(out: Path) -> list[dict]:
    return _drivers.specs_of(out, 3, CAPS)


@pytest.fixture(scope="module", params=["service", "actors"])
def both(tmp_path_factory, request):
    from waitr_warp.trials.run import TrialConfig, run_trial

    root = tmp_path_factory.mktemp(request.param)
    ks_single, ks_service = {}, {}
    for s in specs_of(root / "single"):  # the process driver's trial, every iteration's k seen
        ks = ks_single[Path(s["out"]).name] = []
        res = run_trial(
            S.load_world(s), TrialConfig(**s["cfg"]), log=lambda i, r, ks=ks: ks.append(None if r.k is None else np.array(r.k))
        )
        res.update(world=s["world"], method=s["method"], driver="process", started_at=time.time(), pid=os.getpid())
        S.write_result(s, res)
    stats = SV.ServiceStats()
    sp = specs_of(root / "service")
    SV.run_service_study(
        sp,
        workers=2,
        per_worker=2,
        stats=stats,
        planning=request.param,
        on_plan=lambda s, r: ks_service.setdefault(Path(s["out"]).name, []).append(None if r.k is None else np.array(r.k)),
    )
    load = lambda sp: {Path(s["out"]).name: json.loads(Path(s["out"]).read_text()) for s in sp}  # noqa: E731
    return load(specs_of(root / "single")), load(sp), ks_single, ks_service, (stats, request.param)


def test_service_matches_process_driver(both):
    single, service, ks_single, ks_service, _ = both
    assert len(single) == len(service) == 6
    for name, a in single.items():
        b = service[name]
        assert set(a) == set(b)  # the same record fields
        _drivers.assert_same_trial(name, a, b, "service", ks_single[name], ks_service[name])
    assert {r["iterations"] for r in service.values()} == set(CAPS)


def test_service_batches_and_times(both):
    _, service, *_, (stats, planning) = both
    if planning == "service":
        assert stats.requests == sum(r["iterations"] for r in service.values())
        assert stats.batches < stats.requests and stats.max_batch >= 2  # requests of several trials planned together
    sizes = {r["planning_batch_size"]["max"] for r in service.values()}
    assert max(sizes) <= (2 if planning == "actors" else 4)  # per_worker 2 of 2 actors
    for name, r in service.items():
        n = r["iterations"]
        comp, wait = r["planning_times_s"], r["planning_latencies_s"]
        assert len(comp) == len(wait) == n
        # a trial's own compute is its share of its batch: never more than the time the driver made it wait
        assert all(0 < c <= w + 1e-9 for c, w in zip(comp, wait)), name
        assert r["planning_batch_time_s"]["max"] <= max(wait) + 1e-9


def test_share_times_definition():
    from waitr_warp.trials.lockstep import share_times

    one = share_times({"total": 0.5, "ipopt": 0.2}, 1)
    assert one["compute"] == pytest.approx(0.5) and one["latency"] == 0.5 and (one["batch_size"], one["batch_s"]) == (1, 0.5)
    # 4 worlds: shared stages 0.4 s / 4 + serial solves 0.8 s / 4; in 2 processes 0.8 s x 2 / 4
    assert share_times({"total": 1.2, "ipopt": 0.8}, 4)["compute"] == pytest.approx(0.3)
    t = share_times({"total": 1.2, "ipopt": 0.8}, 4, parallel=2, latency=2.0)
    assert t["compute"] == pytest.approx(0.5) and t["latency"] == 2.0 and t["batch_size"] == 4


def test_default_driver():
    assert S.default_driver("cpu") == "process" and S.default_driver("cuda:0") == S.default_driver("cuda") == "service"
    assert set(S.DEFAULT_DRIVER.values()) <= set(S.DRIVERS)


def test_pick_sim():
    assert SV.pick_sim("cpu", 4096, 16) == "mujoco"  # CPU only: MuJoCo C, whatever the size
    assert SV.pick_sim("cuda:0", 300, 16) == "mujoco"  # 185 sim-s/s on the GPU < 16 cores x 30
    assert SV.pick_sim("cuda:0", 300, 2) == "mujoco_warp"  # 2 cores: 60 sim-s/s
    assert SV.pick_sim("cuda", 4096, 16, gpu_rates={1: 2.0, 4096: 2000.0}) == "mujoco_warp"
    assert SV.pick_sim("cuda", 1, 16) == "mujoco"


def _kill_first_actor(stats_holder):
    """on_plan hook: SIGKILL the actor that sent the first answered request (once)."""

    def hook(spec, res):
        if not stats_holder:
            import multiprocessing as mp

            kids = [p for p in mp.active_children() if p.name == "waitr-study-actor"]
            if kids:
                os.kill(kids[0].pid, signal.SIGKILL)
                stats_holder.append(kids[0].pid)

    return hook


def test_dead_actor_trials_rerun(tmp_path):
    """An actor killed mid-study: its unfinished trials run again on a new actor; every record written once."""
    sp = S.make_specs(tmp_path / "s", [("waitr", "sl")], n_random=2, seed=0, time_limit=30.0, max_iterations=3)
    killed: list = []
    t0 = time.perf_counter()
    stats = SV.ServiceStats()
    res = SV.run_service_study(sp, workers=2, per_worker=1, on_plan=_kill_first_actor(killed), stats=stats)
    assert killed and len(res) == 2 and all(r["outcome"] != "error" for r in res), [r["outcome"] for r in res]
    assert all(r["driver"] == "service" and r["iterations"] == 3 for r in res)
    assert stats.stop_s < 3.0 and time.perf_counter() - t0 < 600


def test_whole_groups_plan_the_askers_through_the_mask():
    """PlanBatches as the CUDA service keeps it (every joined trial in the group's planner, the askers
    planned through the mask, rebuilt once half have left): the same results as a planner built for
    exactly the askers, and builds only when a new trial asks or half have left."""
    from waitr_warp.scenes.worlds import generate_worlds
    from waitr_warp.trials.lockstep import PlanBatches
    from waitr_warp.trials.run import PlanRequest, TrialConfig

    worlds = generate_worlds(3, seed=0)
    cfg = TrialConfig(time_limit=120.0)
    whole, exact = PlanBatches(rebuild_fraction=0.5, whole_groups=True), PlanBatches()
    for t, w in enumerate(worlds):
        whole.join(t, w, cfg)

    def asks(ids):
        out = {}
        for t in ids:
            w = worlds[t]
            wp = w.q_start + 0.2 * (w.q_goal - w.q_start) / np.linalg.norm(w.q_goal - w.q_start)
            out[t] = (w, cfg, PlanRequest(w.q_start, np.zeros(7), np.zeros(7), wp))
        return out

    for ids in ([0, 2], [1], [0, 1, 2]):
        a, b = whole.plan(asks(ids)), exact.plan(asks(ids))
        assert sorted(a) == sorted(b) == ids
        for t in ids:
            assert (a[t].status, a[t].n_active) == (b[t].status, b[t].n_active)
            assert (a[t].k is None) == (b[t].k is None) and (a[t].k is None or np.array_equal(a[t].k, b[t].k))
            assert a[t].times["batch_size"] == len(ids)
    assert whole.builds == 1 and exact.builds == 3  # one planner of all three, masked, vs one per asking set
    whole.leave(0)
    whole.leave(1)
    whole.plan(asks([2]))  # 1 of 3 live <= 0.5: rebuilt for the live one
    assert whole.builds == 2 and whole.groups[next(iter(whole.groups))]["ids"] == [2]
