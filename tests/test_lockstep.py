"""The lockstep study driver (issue 11 part 4, issue 12 part 3).

Per trial the lockstep driver (every live trial planned by one Planner call per iteration,
finished trials masked out, then the batch rebuilt) gives what the one-trial driver gives: same
outcome, accepted k sequence, iteration count and final state; a killed study resumes without
losing or repeating a trial; records keep their fields. Tiny worlds, small iteration caps.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from waitr_warp.trials import lockstep as LS
from waitr_warp.trials import study as S

METHODS = [("waitr", "sl"), ("armour", "sl")]
CAPS = (2, 4, 3)  # per world: trials end in different rounds, so the batch first masks, then rebuilds
EXACT = (
    "world",
    "method",
    "planner",
    "hlp",
    "outcome",
    "iterations",
    "braking_iterations",
    "controller",
    "protocol",
    "stop_reason",
    "error",
    "config",
)
FLOATS = (
    "max_slip_m",
    "max_tilt_rad",
    "max_gap_m",
    "max_tracking_error_rad",
    "goal_distance_rad",
    "sim_time_s",
    "final_speed_rad_s",
)


def specs_of(out: Path) -> list[dict]:
    sp = S.make_specs(out, METHODS, n_random=3, seed=5, time_limit=60.0)  # budget far above the plans
    for s in sp:
        s["cfg"]["max_iterations"] = CAPS[int(s["world"][-3:])]
    return sp


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    root = tmp_path_factory.mktemp("lockstep")
    single, ks_single = specs_of(root / "single"), {}
    from waitr_warp.trials.run import TrialConfig, run_trial

    for s in single:  # the one-trial driver, with every iteration's k seen
        ks = ks_single[s["out"].replace("single", "lock")] = []
        res = run_trial(
            S.load_world(s), TrialConfig(**s["cfg"]), log=lambda i, r, ks=ks: ks.append(None if r.k is None else np.array(r.k))
        )
        res.update(
            world=s["world"], method=s["method"], driver="process", started_at=time.time(), pid=os.getpid()
        )  # as run_one
        S.write_result(s, res)
    lock, ks_lock = specs_of(root / "lock"), {}
    stats = LS.LockstepStats()
    LS.run_lockstep(
        lock,
        stats=stats,
        rebuild_fraction=0.5,
        log=lambda s, i, r: ks_lock.setdefault(s["out"], []).append(None if r.k is None else np.array(r.k)),
    )
    load = lambda sp: [json.loads(Path(s["out"]).read_text()) for s in sp]  # noqa: E731
    return load(single), load(lock), ks_single, ks_lock, stats


def test_lockstep_matches_one_trial_driver(both):
    single, lock, ks_single, ks_lock, stats = both
    assert len(single) == len(lock) == 6
    for a, b in zip(single, lock):
        assert set(a) == set(b)  # the same record fields
        for k in EXACT:
            if k == "config":
                continue  # the out folder differs, nothing else
            assert a[k] == b[k], (a["world"], a["method"], k)
        for k in FLOATS:
            assert b[k] == pytest.approx(a[k], rel=1e-9, abs=1e-12), (a["world"], a["method"], k)
        assert [(v["kind"], v["time"]) for v in a["violations"]] == [(v["kind"], v["time"]) for v in b["violations"]]
        assert a["config"] == b["config"]
        assert (a["driver"], b["driver"]) == ("process", "lockstep")
    assert {r["iterations"] for r in lock} == set(CAPS)  # the caps bound every trial here
    for out, ks in ks_lock.items():
        ref = ks_single[out]
        assert len(ks) == len(ref) and any(k is not None for k in ks)
        for x, y in zip(ref, ks):
            assert (x is None) == (y is None) and (x is None or np.array_equal(x, y)), out


def test_lockstep_batches_and_shrinks(both):
    *_, stats = both
    # two groups (WAITR and ARMOUR) x max(CAPS) rounds, one Planner call per group and round
    assert stats.rounds == max(CAPS) and stats.plan_calls == 2 * max(CAPS)
    # rebuild_fraction 0.5, per group: built once for 3 worlds; after the cap-2 trial ends 2 of 3 are
    # live (masked); after the cap-3 trial 1 of 3 (rebuilt for it)
    assert stats.builds == 4


def test_batch_planner_world_mask():
    from waitr_warp.options import PlannerOptions
    from waitr_warp.planning.planner import Planner
    from waitr_warp.scenes.worlds import generate_worlds

    worlds = generate_worlds(3, seed=0)
    q0 = np.array([w.q_start for w in worlds])
    qd0 = np.tile(np.full(7, 0.05), (3, 1))
    wps = np.array([w.q_start + 0.2 * (w.q_goal - w.q_start) / np.linalg.norm(w.q_goal - w.q_start) for w in worlds])
    bp = Planner(worlds, PlannerOptions(time_limit=120.0))
    full = bp.plan(q0, qd0, None, wps)
    masked = bp.plan(q0, qd0, None, wps, worlds=[0, 2])
    assert masked[1] is None and all(r is not None for r in full)
    for w in (0, 2):
        a, b = full[w], masked[w]
        assert (a.status, a.n_active, a.iterations) == (b.status, b.n_active, b.iterations)
        assert (a.k is None and b.k is None) or np.array_equal(a.k, b.k)
    with pytest.raises(ValueError, match="out of range"):
        bp.plan(q0, qd0, None, wps, worlds=[3])


KILLED = textwrap.dedent("""
    import json, os, signal, sys
    from pathlib import Path
    from waitr_warp.trials import study as S
    from waitr_warp.trials.lockstep import run_lockstep_study
    def progress(done, total, res):
        if res is not None and sys.argv[2] == "kill":
            os.kill(os.getpid(), signal.SIGKILL)  # the study dies right after its first record
    if __name__ == "__main__":  # (spawned workers import this file)
        sp = json.loads(Path(sys.argv[1]).read_text())
        run_lockstep_study(sp, workers=int(sys.argv[3]), progress=progress)
""")


def test_killed_lockstep_study_resumes(tmp_path):
    """SIGKILL the study right after its first record (2 worker processes); the rerun runs exactly
    the missing trials: every trial on disk once, none written twice, the kept records untouched."""
    sp = S.make_specs(tmp_path / "study", METHODS, n_random=2, seed=0, time_limit=5.0)
    for s in sp:  # world 0's trials end long before world 1's: the kill comes between them
        s["cfg"]["max_iterations"] = 1 if s["world"].endswith("0") else 5
    spec_file = tmp_path / "specs.json"
    spec_file.write_text(json.dumps(sp))
    script = tmp_path / "killed.py"
    script.write_text(KILLED)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    p = subprocess.run(
        [sys.executable, str(script), str(spec_file), "kill", "2"], env=env, capture_output=True, text=True, timeout=300
    )
    assert p.returncode == -9, p.stderr[-2000:]
    time.sleep(1.5)  # workers notice the lost parent within 0.5 s and end
    first = {Path(s["out"]).name: Path(s["out"]).read_bytes() for s in sp if Path(s["out"]).exists()}
    assert 1 <= len(first) < len(sp), sorted(first)
    t_rerun = time.time()
    p = subprocess.run(
        [sys.executable, str(script), str(spec_file), "go", "2"], env=env, capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0, p.stderr[-2000:]
    final = {Path(s["out"]).name: Path(s["out"]).read_bytes() for s in sp}
    assert len(final) == len(sp)  # none lost
    for name, data in first.items():
        assert final[name] == data  # kept, not run again
    for name in set(final) - set(first):
        assert json.loads(final[name])["started_at"] >= t_rerun - 1
    assert not list((tmp_path / "study" / "trials").glob("*.tmp"))
    assert S.resume(sp) == (len(sp), 0)  # every record's configuration is the spec's


def test_cli_driver_option(tmp_path):
    from waitr_warp import cli

    r = CliRunner().invoke(cli.app, ["study", "--driver", "fast", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "--driver" in r.output and "lockstep" in r.output
    r = CliRunner().invoke(cli.app, ["study", "--driver", "lockstep", "--backend", "ray", "--out", str(tmp_path / "y")])
    assert r.exit_code == 2 and "Ray" in r.output


def test_batched_tracker_matches_one_trial_driver(both, tmp_path):
    """BatchSimTracker (one batch of MuJoCo C worlds, segments of every trial stepped together,
    idle worlds untouched) gives the one-trial driver's trials too."""
    single = both[0]
    lock = specs_of(tmp_path / "lock")
    stats = LS.LockstepStats()
    LS.run_lockstep(lock, sim="mujoco_loop", stats=stats)
    assert LS.REBUILD_FRACTION == 1.0 and stats.builds == 6  # default: rebuilt whenever a trial ends
    for a, s in zip(single, lock):
        b = json.loads(Path(s["out"]).read_text())
        for k in EXACT[:-1]:
            assert a[k] == b[k], (a["world"], a["method"], k)
        for k in FLOATS:
            assert b[k] == pytest.approx(a[k], rel=1e-9, abs=1e-12), (a["world"], a["method"], k)
    with pytest.raises(ValueError, match="sim"):
        LS.run_lockstep(specs_of(tmp_path / "bad"), sim="bullet")
