"""The service driver on a Ray cluster (issue 25, item 3): a local cluster of two nodes, one CPU each.

Each node's trials are planned by that node's planning service (their records say which), and per
trial the results are the process driver's: the same outcomes and record fields, the accepted k
sequence equal to 1e-9, a trial actor killed mid-study included (its trials run again on its node).
Ray is in the test extra (``make test`` installs it): no skip without it.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import _drivers  # (tests/ is on sys.path)
import numpy as np
import pytest

from waitr_warp.trials import study as S
from waitr_warp.trials.service import ServiceStats

CAPS = (2, 3)  # per world: trials end at different times


def specs_of(out: Path) -> list[dict]:
    return _drivers.specs_of(out, 2, CAPS)


@pytest.fixture(scope="module")
def cluster():
    import tempfile

    import ray  # the ray extra, which make test installs
    from ray.cluster_utils import Cluster

    # A private Ray temp dir: a Cluster writes its address to <temp>/ray/ray_current_cluster, which a plain
    # ray.init() elsewhere on this machine (test_study's local cluster, other sessions) would otherwise join.
    with pytest.MonkeyPatch.context() as mp, tempfile.TemporaryDirectory(prefix="wr", dir="/tmp") as tmp:
        mp.delenv("RAY_ADDRESS", raising=False)
        mp.setenv("RAY_TMPDIR", tmp)
        c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
        try:
            c.add_node(num_cpus=1)
            ray.init(address=c.address, include_dashboard=False, log_to_driver=False, configure_logging=False)
            c.wait_for_nodes()
            yield c
        finally:
            ray.shutdown()
            c.shutdown()


@pytest.fixture(scope="module")
def runs(cluster, tmp_path_factory):
    from waitr_warp.trials.ray_service import run_ray_service_study
    from waitr_warp.trials.run import TrialConfig, run_trial

    root = tmp_path_factory.mktemp("ray")
    ks_single, ks_ray = {}, {}
    for s in specs_of(root / "single"):  # the process driver's trial, every iteration's k seen
        ks = ks_single[Path(s["out"]).name] = []
        res = run_trial(
            S.load_world(s), TrialConfig(**s["cfg"]), log=lambda i, r, ks=ks: ks.append(None if r.k is None else np.array(r.k))
        )
        res.update(world=s["world"], method=s["method"], driver="process", started_at=time.time(), pid=os.getpid())
        S.write_result(s, res)
    stats = ServiceStats()
    sp = specs_of(root / "ray")
    killed: list = []

    def kill_another(done, total, rec):  # at the first record: kill a trial actor that ran none (its trials rerun)
        import ray

        if rec is None or killed:
            return
        others = [n for n in ray.util.list_named_actors() if n.startswith("waitr-trials-") and n != rec["driver_info"]["actor"]]
        if others:
            ray.kill(ray.get_actor(others[0]), no_restart=True)
            killed.append(others[0])

    t0 = time.perf_counter()
    run_ray_service_study(
        sp,
        per_worker=2,
        stats=stats,
        progress=kill_another,
        on_plan=lambda s, r: ks_ray.setdefault(Path(s["out"]).name, []).append(None if r.k is None else np.array(r.k)),
    )
    wall = time.perf_counter() - t0
    load = lambda sp: {Path(s["out"]).name: json.loads(Path(s["out"]).read_text()) for s in sp}  # noqa: E731
    return load(specs_of(root / "single")), load(sp), ks_single, ks_ray, stats, wall, killed


def test_ray_service_matches_process_driver(runs):
    single, got, ks_single, ks_ray, *_ = runs
    assert len(single) == len(got) == 4
    for name, a in single.items():
        b = got[name]
        assert set(a) | {"driver_info"} == set(b)  # the same record fields, and where it ran
        _drivers.assert_same_trial(name, a, b, "service", ks_single[name], ks_ray[name])
    assert {r["iterations"] for r in got.values()} == set(CAPS)


def test_each_node_plans_its_own_trials(runs, cluster):
    import ray

    _, got, *_, stats, wall, killed = runs
    nodes = {n["NodeID"] for n in ray.nodes() if n["Alive"]}
    assert len(nodes) == 2 and len(stats.services) == 2
    service_of = {v["node_id"]: sid for sid, v in stats.services.items()}
    assert set(service_of) == nodes  # one service on each node
    used = set()
    for name, r in got.items():
        info = r["driver_info"]
        assert info["backend"] == "ray" and info["node_id"] in nodes, name
        assert info["planned_by"] == [service_of[info["node_id"]]], name  # its own node's service, no other
        used.add(info["node_id"])
    assert used == nodes  # both nodes ran trials
    for sid, v in stats.services.items():  # each service answered exactly its node's plan requests
        mine = [r for r in got.values() if r["driver_info"]["node_id"] == v["node_id"]]
        assert v["requests"] >= sum(r["iterations"] for r in mine) > 0  # the killed actor's requests too
    assert sum(stats.sizes) >= stats.requests and stats.max_batch <= 2  # a node's batch: at most its two trials
    summary = S.summarize(list(got.values()), _drivers.METHODS)
    assert all(v["drivers"] == ["service"] and v["backends"] == ["ray"] for v in summary.values())
    assert stats.stop_s < 3.0, stats.stop_s
    # the killed actor's trials ran again on a new actor of its node, planned by that node's service (above)
    actors = {r["driver_info"]["actor"] for r in got.values()}
    assert len(killed) == 1 and killed[0] not in actors and len(actors) == 2, (killed, actors)
    again = [r for r in got.values() if r["driver_info"]["actor"].endswith("-2")]  # the third actor launched
    assert again and all(r["driver_info"]["actor"].rsplit("-", 1)[0] == killed[0].rsplit("-", 1)[0] for r in again)
    print(f"ray service study: {wall:.1f} s, start {stats.start_s:.1f} s, stop {stats.stop_s:.2f} s, batches {stats.sizes}")


def test_cli_picks_the_ray_drivers(runs, tmp_path, monkeypatch):
    """``waitr study --backend ray``: ``--driver service`` runs run_ray_service_study (given here the records of
    the study above, which ran it on the cluster), ``auto`` on the CPU the process driver on Ray; summary.json
    says driver and backend; lockstep is refused."""
    from typer.testing import CliRunner

    from waitr_warp import cli
    from waitr_warp.trials import ray_service

    _, got, *_ = runs
    calls = []

    def ran(name):
        def run(specs, **kw):
            calls.append((name, len(specs), kw.get("device"), kw.get("backend"), kw.get("solver_procs")))
            return [got[Path(s["out"]).name.replace("random_0_", "random_5_")] for s in specs]

        return run

    monkeypatch.setattr(ray_service, "run_ray_service_study", ran("service"))
    monkeypatch.setattr(S, "run_study", ran("process"))
    args = ["study", "--random", "2", "--methods", "waitr+sl,armour+sl", "--max-iterations", "3", "--backend", "ray"]
    r = CliRunner().invoke(cli.app, args + ["--driver", "service", "--out", str(tmp_path / "s")])
    assert r.exit_code == 0, r.output
    assert "driver: service" in r.output and calls == [("service", 4, "cpu", None, 0)]
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert all(v["drivers"] == ["service"] and v["backends"] == ["ray"] and v["trials"] == 2 for v in summary.values())
    r = CliRunner().invoke(cli.app, args + ["--out", str(tmp_path / "p")])  # --driver auto
    assert r.exit_code == 0 and "driver: process" in r.output and calls[1] == ("process", 4, None, "ray", None), r.output
    r = CliRunner().invoke(cli.app, args + ["--driver", "lockstep", "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "Ray backend runs the service driver" in r.output
