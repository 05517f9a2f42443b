"""The benchmark harness: records, JSON, the stage registry, and the tightness report's soundness."""

import json

import numpy as np
import pytest

from waitr_warp import bench

FIELDS = {
    "stage",
    "device",
    "n_intervals",
    "median_s",
    "p10_s",
    "p90_s",
    "reference",
    "ratio",
    "nmono",
    "compile_s",
    "repeats",
    "device_name",
}


def test_bench_cpu_records_and_json(tmp_path):
    out = tmp_path / "bench.json"
    recs = bench.run_cli(
        device="cpu",
        json_out=out,
        repeats=3,
        stages="trajectory,fk,trajectory+fk",
        nmono="8",
        intervals="4",
        ref_repeats=1,
        ref_intervals=2,
        tightness_report=False,
    )
    assert [r.stage for r in recs] == ["trajectory", "fk", "trajectory+fk"]
    data = json.loads(out.read_text())
    assert isinstance(data, list) and len(data) == 3
    for d in data:
        assert FIELDS <= set(d)
        assert d["device"] == "cpu" and d["n_intervals"] == 4 and d["nmono"] == 8 and d["repeats"] == 3
        assert 0 < d["p10_s"] <= d["median_s"] <= d["p90_s"]
        assert d["compile_s"] >= 0 and d["ratio"] > 0 and d["reference_s"] > 0
        assert "reference" in d["reference"]
    assert "2 of 4" in data[1]["reference"]  # FK reference on a subset, scaled


@pytest.mark.skipif(not __import__("warp").is_cuda_available(), reason="no CUDA device on this machine")
def test_kernel_times_cuda(capsys):
    """--kernel-times: every rnea/constraint kernel appears with a GPU time, summing below the wall time."""
    recs = bench.run_cli(
        device="cuda:0",
        repeats=3,
        stages="rnea+constraints",
        nmono="8",
        intervals="8",
        reference=False,
        tightness_report=False,
        kernel_times=True,
    )
    try:
        k = recs[0].info["kernels_ms"]
        assert k and all(v >= 0 for v in k.values())
        assert any("rnea" in n for n in k), list(k)
        assert 0 < sum(k.values()) <= 1e3 * recs[0].p90_s * 1.5
        assert "GPU" in capsys.readouterr().out
    finally:
        bench.KERNEL_TIMES["on"] = False
    recs = bench.run_cli(
        device="cuda:0", repeats=2, stages="rnea+constraints", nmono="8", intervals="8", reference=False, tightness_report=False
    )
    assert "kernels_ms" not in recs[0].info


def test_registry_and_unknown_stage():
    calls = []

    @bench.register_stage("dummy_test_stage", devices=("cpu",))
    def dummy(ctx):
        t = bench.time_calls(lambda: calls.append(1), ctx.device, 2)
        return [ctx.record("dummy_test_stage", 1, 1, t, 0.0, False)]

    try:
        recs = bench.run_bench(bench.BenchConfig(device="cpu", repeats=2), ["dummy_test_stage"])
        assert len(recs) == 1 and recs[0].ratio is None and len(calls) == 2
        with pytest.raises(ValueError):
            bench.run_bench(bench.BenchConfig(device="cpu"), ["no_such_stage"])
    finally:
        bench.STAGES.pop("dummy_test_stage")


def test_desired_batch_matches_reference():
    from oracle.reach import desired_state

    rng = np.random.default_rng(0)
    q0, qd0, qdd0 = np.array(bench.LEVEL_TRAY_Q0), np.full(7, 0.1), np.full(7, 0.05)
    kr = np.full(7, np.pi / 72)
    k = rng.uniform(-1, 1, (5, 7))
    t = rng.uniform(0, 2.0, 5)
    q, qd = bench.desired_q_qd(q0, qd0, qdd0, kr, k, t, 2.0)
    for i in range(5):
        qr, qdr, _ = desired_state(q0, qd0, qdd0, kr, k[i], t[i], 2.0)
        np.testing.assert_allclose(q[i], qr, atol=1e-12)
        np.testing.assert_allclose(qd[i], qdr, atol=1e-12)


def test_tightness_sound():
    rows = bench.tightness(device="cpu", n_t=4, nmono=16, n_box=64, n_k=3, n_slice=16)
    assert len(rows) == 7 + 7 + 8
    for r in rows:
        assert r.outside == 0, r
        if not np.isnan(r.box_ratio_min):
            assert r.box_ratio_min >= 1.0 - 1e-9 and r.slice_ratio_min >= 1.0 - 1e-9, r


def test_planning_batch_device_solver_against_ipopt(tmp_path):
    """``planning_batch --solver device`` (issue 23's interface): the device solver and IPOPT on the same
    batch, with the counts and the signed cost gap (device - IPOPT, relative) the checks read."""
    out = tmp_path / "pb.json"
    recs = bench.run_cli(
        device="cpu",
        json_out=out,
        repeats=1,
        stages="planning_batch",
        solver="device",
        nworld="3",
        intervals="40",
        reference=False,
    )
    assert [r.stage for r in recs] == ["planning_batch/device/nworld=3"]
    info = json.loads(out.read_text())[0]["info"]
    assert info["nworld"] == 3 and info["solver"] == "device"
    assert 0 <= info["certified"] <= 3 and 0 <= info["certified_ipopt"] <= 3 and info["certified_ipopt"] >= 1
    assert info["same_status"] == 3  # these three worlds: both solvers agree on every status
    assert info["max_cost_gap"] <= info["max_abs_cost_gap"] + 1e-15
    assert info["max_cost_gap"] <= 0.01  # never 1 % costlier than IPOPT where both certify (the target)
    assert info["solve_ms"] > 0 and info["solve_ms_ipopt"] > 0
