"""What ``waitr bench`` prints: the ratio defined, each reference named, only the nmono asked for, the
tightness table only on request, and per-kernel times on the CPU with --kernel-times."""

from __future__ import annotations

import io

from rich.console import Console

from waitr_warp import bench


def _run(**kw):
    buf = io.StringIO()
    args = dict(
        device="cpu",
        repeats=2,
        stages="rnea+constraints,slice+jacobian",
        nmono="6",
        intervals="4",
        ref_repeats=1,
        ref_intervals=2,
    )
    args.update(kw)
    recs = bench.run_cli(console=Console(file=buf, width=250), **args)
    return recs, buf.getvalue()


def test_bench_table_defines_ratio_and_references():
    recs, out = _run(kernel_times=True)
    assert {r.nmono for r in recs} == {6}, [(r.stage, r.nmono) for r in recs]  # only the nmono asked for
    assert "ratio = ref ms / median ms" in out
    assert "ref of rnea+constraints: Pinocchio point RNEAs" in out and "numpy reference" not in out
    assert "tightness" not in out  # off unless asked for
    # CPU per-kernel launch times of every stage
    for r in recs:
        assert r.info.get("kernels_ms"), r.stage
    assert "rnea_pz" in recs[0].info["kernels_ms"] and "CPU launches" in out


def test_bench_tightness_when_asked():
    _, out = _run(stages="trajectory", tightness_report=True, reference=False)
    assert "tightness: n_t 4, nmono 6" in out
