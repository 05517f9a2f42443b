"""The Monte Carlo study (issue "The 100-world study as the main job", tests section).

Summary counts equal the per-trial records; resume after a kill runs no trial twice and loses none;
the same seed gives the same trials; the Ray and local backends agree on a tiny study. The studies
are tiny (random worlds of seed 0, waitr+sl and armour+sl, 2 planning iterations) so that the file
runs in well under two minutes on two cores with a warm kernel cache.
"""

from __future__ import annotations

import copy
import csv
import glob
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from waitr_warp.trials import study as S
from waitr_warp.trials.protocol import paper_columns
from waitr_warp.trials.run import VIOLATION_KINDS

METHODS = [("waitr", "sl"), ("armour", "sl")]
ITERS = 2
OUTPUT_FILES = ("summary.json", "trials.csv", "outcomes.png", "planning_time.png", "max_slip.png")
# fields that must agree between two runs of one trial (timing fields, pid and started_at excluded)
EXACT = ("world", "method", "planner", "hlp", "outcome", "iterations", "braking_iterations", "controller", "protocol")
FLOATS = (
    "max_slip_m",
    "max_tilt_rad",
    "max_gap_m",
    "max_tracking_error_rad",
    "goal_distance_rad",
    "sim_time_s",
    "eps_p",
    "eps_v",
)


def tiny_specs(out: Path, n_worlds: int = 1) -> list[dict]:
    specs = S.make_specs(out, METHODS, n_random=n_worlds, seed=0, max_iterations=ITERS)
    for s in specs:  # a budget far above the ~0.1 s plans: outcomes must not depend on machine load
        s["cfg"]["time_limit"] = 5.0
    return specs


def fingerprint(r: dict) -> dict:
    out = {k: r[k] for k in EXACT}
    out["violations"] = [(v["kind"], pytest.approx(v["time"], abs=1e-9)) for v in r["violations"]]
    out.update({k: pytest.approx(r[k], rel=1e-6, abs=1e-12) for k in FLOATS})
    return out


def by_trial(results: list[dict]) -> dict:
    return {(r["world"], r["method"]): r for r in results}


@pytest.fixture(scope="module")
def local_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study_local")
    specs = tiny_specs(out)
    results = S.run_study(specs, workers=1)
    return out, specs, results


def expected_summary(results: list[dict], methods) -> dict:
    """The counts of summarize(), recomputed from the records by a different route."""
    exp = {}
    for planner, hlp in methods:
        name = f"{planner}+{hlp}"
        outcomes = [r["outcome"] for r in results if r["method"] == name]
        kinds = {k: 0 for k in VIOLATION_KINDS}
        for r in results:
            if r["method"] == name:
                for k in set(v["kind"] for v in r["violations"]):
                    kinds[k] += 1
        exp[name] = {
            "trials": len(outcomes),
            "goals": outcomes.count("goal"),
            "safe_stops": outcomes.count("safe_stop"),
            "iteration_limits": outcomes.count("iteration_limit"),
            "violations": outcomes.count("violation"),
            "errors": outcomes.count("error"),
            "violations_by_kind": kinds,
        }
    return exp


def check_summary(summary: dict, results: list[dict], methods):
    exp = expected_summary(results, methods)
    assert list(summary) == list(exp)
    for name, e in exp.items():
        s = summary[name]
        for key in ("trials", "goals", "safe_stops", "iteration_limits", "violations", "errors"):
            assert s[key] == e[key], (name, key)
        assert s["goals"] + s["safe_stops"] + s["iteration_limits"] + s["violations"] + s["errors"] == s["trials"], name
        goals, stops, viol = paper_columns(s)  # Table II's columns: the cap counts as a safe stop
        assert (goals, stops, viol) == (e["goals"], e["safe_stops"] + e["iteration_limits"], e["violations"]), name
        assert {k: v for k, v in s["violations_by_kind"].items() if v} == {
            k: v for k, v in e["violations_by_kind"].items() if v
        }, name


def test_summary_counts_equal_records(local_study, tmp_path):
    out, specs, results = local_study
    assert len(results) == len(specs) == len(METHODS)
    for s, r in zip(specs, results):
        assert (r["world"], r["method"]) == (s["world"], s["method"])
        assert r["outcome"] in ("goal", "safe_stop", "iteration_limit", "violation")
        assert 1 <= r["iterations"] <= ITERS
        assert r["protocol"]["max_iterations"] == ITERS and r["protocol"]["hlp"] == s["method"].split("+")[1]
        if r["outcome"] == "iteration_limit":
            assert r["iterations"] == ITERS and "iteration limit" in r["stop_reason"]
        assert len(r["planning_times_s"]) == r["iterations"]
        assert (r["outcome"] == "violation") == bool(r["violations"])
    summary = S.summarize(results, METHODS)
    check_summary(summary, results, METHODS)
    assert sum(v["trials"] for v in summary.values()) == len(results)
    S.write_outputs(out, results, summary)
    for f in OUTPUT_FILES:
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    assert json.loads((out / "summary.json").read_text()) == json.loads(json.dumps(summary))
    with open(out / "trials.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(results)
    assert sorted((r["world"], r["method"]) for r in rows) == sorted(by_trial(results))
    recs = by_trial(results)
    for row in rows:
        rec = recs[(row["world"], row["method"])]
        assert row["outcome"] == rec["outcome"] and int(row["iterations"]) == rec["iterations"]
        assert row["violation_kinds"] == ";".join(sorted({v["kind"] for v in rec["violations"]}))


def test_summary_counts_mixed_outcomes(local_study, tmp_path):
    """Every outcome and repeated violation events of one kind: each trial counts once per kind."""
    _, _, results = local_study
    base = results[0]
    recs = []
    plan = [
        ("waitr+sl", "goal", []),
        ("waitr+sl", "safe_stop", []),
        ("waitr+sl", "iteration_limit", []),
        ("waitr+sl", "error", []),
        ("waitr+sl", "violation", ["slip", "slip", "tip"]),
        ("armour+sl", "violation", ["slip"]),
        ("armour+sl", "violation", ["collision", "tracking_bound"]),
        ("armour+sl", "goal", []),
    ]
    for i, (method, outcome, kinds) in enumerate(plan):
        r = copy.deepcopy(base)
        r.update(
            world=f"w{i}",
            method=method,
            outcome=outcome,
            violations=[{"kind": k, "time": 0.1 * j, "detail": ""} for j, k in enumerate(kinds)],
        )
        recs.append(r)
    summary = S.summarize(recs, METHODS)
    check_summary(summary, recs, METHODS)
    assert summary["waitr+sl"]["violations_by_kind"]["slip"] == 1
    assert summary["armour+sl"]["violations_by_kind"]["slip"] == 1
    assert (summary["armour+sl"]["goals"], summary["armour+sl"]["violations"]) == (1, 2)
    assert paper_columns(summary["waitr+sl"]) == (1, 2, 1)  # the capped trial is a safe stop; the error is in none
    assert (summary["waitr+sl"]["iteration_limits"], summary["waitr+sl"]["errors"]) == (1, 1)
    S.write_outputs(tmp_path, recs, summary)
    with open(tmp_path / "trials.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == len(recs)


def test_resume_skips_finished_trials(local_study):
    out, specs, results = local_study
    before = {s["out"]: Path(s["out"]).read_bytes() for s in specs}
    calls = []
    again = S.run_study(specs, workers=1, progress=lambda done, total, res: calls.append((done, total, res)))
    assert calls == [(len(specs), len(specs), None)]  # nothing ran
    assert {s["out"]: Path(s["out"]).read_bytes() for s in specs} == before
    assert [fingerprint(r) for r in again] == [fingerprint(r) for r in results]


def test_same_seed_same_trials(local_study, tmp_path):
    _, _, results = local_study
    again = S.run_study(tiny_specs(tmp_path), workers=1)
    assert [fingerprint(r) for r in again] == [fingerprint(r) for r in results]


def _study_cmd(out: Path, workers: int) -> list[str]:
    # the process driver: one trial per worker, so trials end one by one and the kill lands between them
    # (the lockstep driver ends a worker's trials in the same round; its kill test, with trials of
    # different lengths, is tests/test_lockstep.py::test_killed_lockstep_study_resumes)
    return [
        sys.executable,
        "-m",
        "waitr_warp.cli",
        "study",
        "--random",
        "2",
        "--seed",
        "0",
        "--workers",
        str(workers),
        "--methods",
        "waitr+sl,armour+sl",
        "--max-iterations",
        str(ITERS),
        "--driver",
        "process",
        "--out",
        str(out),
    ]


def _trial_files(out: Path) -> dict[str, bytes]:
    files = {}
    for p in glob.glob(str(out / "trials" / "*.json")):
        try:
            files[Path(p).name] = Path(p).read_bytes()
        except FileNotFoundError:  # replaced between glob and read
            pass
    return files


def test_resume_after_kill(tmp_path):
    """SIGKILL the study (its main process only, as an OOM killer or a lost job would) once the first
    trial is on disk; the rerun runs only the missing trials and the study ends complete. Every
    version of every trial file seen from the kill to the end of the rerun is recorded: a trial run
    twice (by the rerun, or by a worker of the killed study still running) shows as a second version."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    for attempt in range(3):  # the kill must land between trials; on a starved host it may come too late
        out = tmp_path / f"study{attempt}"
        expected = {Path(s["out"]).name for s in S.make_specs(out, METHODS, n_random=2, seed=0)}
        assert len(expected) == 4
        t_start = time.time()
        p = subprocess.Popen(_study_cmd(out, workers=2), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
        try:
            deadline = time.time() + 240
            while not _trial_files(out):
                assert p.poll() is None, f"study ended (rc {p.returncode}) before the kill: {p.stderr.read()[-2000:]}"
                assert time.time() < deadline, "no trial finished within 240 s"
                time.sleep(0.05)
            p.send_signal(signal.SIGKILL)
        finally:
            p.kill()
            p.wait()
            p.stderr.close()
        time.sleep(1.5)  # pool workers notice the lost parent within 0.5 s and exit without writing more
        first = _trial_files(out)
        if len(first) < len(expected):
            break
    assert 1 <= len(first) < len(expected), f"every trial was on disk before the kill, 3 times: {sorted(first)}"
    for data in first.values():
        assert json.loads(data)["started_at"] >= t_start - 1  # complete, valid results only
    seen = {name: {data} for name, data in first.items()}
    t_rerun = time.time()
    rerun = subprocess.Popen(_study_cmd(out, workers=2), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.time() + 300
        while rerun.poll() is None:
            for name, data in _trial_files(out).items():
                seen.setdefault(name, set()).add(data)
            assert time.time() < deadline, "the rerun took over 300 s"
            time.sleep(0.05)
        err = rerun.stderr.read()
    finally:
        rerun.kill()
        rerun.wait()
        rerun.stderr.close()
    assert rerun.returncode == 0, err[-3000:]
    final = _trial_files(out)
    for name, data in final.items():
        seen.setdefault(name, set()).add(data)
    assert set(final) == expected  # none lost
    assert not list((out / "trials").glob("*.tmp"))
    twice = {name: len(v) for name, v in seen.items() if len(v) > 1}
    assert not twice, f"trials written more than once: {twice}"
    for name in expected - set(first):
        rec = json.loads(final[name])
        assert rec["started_at"] >= t_rerun, f"{name} was run by the killed study after the kill"
    results = [json.loads(d) for d in final.values()]
    summary = json.loads((out / "summary.json").read_text())
    check_summary(summary, results, METHODS)
    assert sum(v["trials"] for v in summary.values()) == len(expected)
    with open(out / "trials.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == len(expected)


def test_ray_backend_agrees_with_local(local_study, tmp_path, monkeypatch):
    import ray  # the ray extra, which make test installs: no skip when it is missing

    _, _, results = local_study
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    S.connect_ray(num_cpus=2)  # a local cluster, with Ray's default authentication for the installed version
    try:
        got = S.run_study(tiny_specs(tmp_path), backend="ray")
    finally:
        ray.shutdown()
    assert [fingerprint(r) for r in got] == [fingerprint(r) for r in results]
    assert len({r["pid"] for r in got} - {os.getpid()}) >= 1  # the trials ran in Ray worker processes
    assert all(r["driver"] == "process" and r["driver_info"]["backend"] == "ray" for r in got)  # and say so
    assert all(s["backends"] == ["ray"] for s in S.summarize(got, METHODS).values())


def test_long_trials_start_first():
    """The worker pool gets the SL-HLP trials (cap 2000) before the GB-HLP ones (1000), world order
    kept within each; an explicit max_iterations wins over the protocol's cap."""
    specs = [
        {"world": f"w{i}", "method": m, "cfg": {"hlp": m.split("+")[1], "max_iterations": None}}
        for i in range(3)
        for m in ("waitr+graph", "waitr+sl", "armour+graph")
    ]
    order = [(s["world"], s["method"]) for s in S.longest_first(specs)]
    assert order[:3] == [("w0", "waitr+sl"), ("w1", "waitr+sl"), ("w2", "waitr+sl")]
    assert order[3:] == [(s["world"], s["method"]) for s in specs if s["method"] != "waitr+sl"]
    capped = [
        {"cfg": {"hlp": "sl", "max_iterations": 5}},
        {"cfg": {"hlp": "graph", "max_iterations": None}},
        {"cfg": {"hlp": "rrt", "max_iterations": None}},
    ]
    assert [S.iteration_cap(s) for s in capped] == [5, 1000, 0]
    assert S.longest_first(capped) == [capped[1], capped[0], capped[2]]


def test_resume_removes_half_written_records_of_dead_writers(tmp_path):
    """A worker of a killed study can end between writing <trial>.<pid>.tmp and renaming it; the
    next run's resume deletes such files of processes that are gone and keeps a live writer's."""
    out = tmp_path / "study"
    specs = S.make_specs(out, METHODS, n_random=1, seed=0)
    trials = Path(specs[0]["out"]).parent
    trials.mkdir(parents=True, exist_ok=True)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = trials / f"{Path(specs[0]['out']).stem}.{dead.pid}.tmp"
    live = trials / f"{Path(specs[0]['out']).stem}.{os.getpid()}.tmp"
    stale.write_text("{")
    live.write_text("{")
    assert S.resume(specs) == (0, 0)
    assert not stale.exists() and live.exists()
