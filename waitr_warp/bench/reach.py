"""Bench stages of the reachable sets: trajectory PZs and PZ forward kinematics (+ volumes), against the
numpy oracle of the tests (``tests/oracle/reach.py`` of a source checkout) timed in the same process.
The package never imports the oracle: the bench loads it from the checkout's tests/ when it is there
(an installed package without its tests times no reference).

The reference is slow: it runs ``ref_repeats`` times, and its FK on an evenly spaced subset of the
intervals, scaled linearly to all of them (every interval does the same work); the record's
``reference`` field says which.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import warp as wp

from waitr_warp.bench.registry import BenchContext, register_stage
from waitr_warp.bench.timing import load_modules, time_calls


@dataclass
class RefTiming:
    traj: np.ndarray  # (ref_repeats,) seconds, all intervals
    fk: np.ndarray  # (ref_repeats,) seconds, scaled to all intervals
    n_fk: int  # intervals timed for FK

    def describe(self, what: str, n_t: int, repeats: int) -> str:
        sub = "all" if self.n_fk == n_t else f"{self.n_fk} of {n_t} (evenly spaced, scaled x{n_t / self.n_fk:.1f})"
        parts = {
            "trajectory": f"numpy reference oracle/reach.trajectory_pz, all {n_t} intervals",
            "fk": f"numpy reference oracle/reach.fk_pz (no volumes), {sub} intervals",
            "trajectory+fk": f"numpy reference oracle/reach.trajectory_pz (all {n_t}) + fk_pz (no volumes, {sub}) intervals",
        }
        return f"{parts[what]}; median of {repeats}"


def oracle_reach():
    """The tests' numpy oracle of the reachable sets (tests/oracle/reach.py beside the package in a source
    checkout), or None where there is none."""
    import importlib
    import sys

    tests = Path(__file__).resolve().parents[2] / "tests"
    if not (tests / "oracle" / "reach.py").is_file():
        return None
    if str(tests) not in sys.path:
        sys.path.append(str(tests))
    return importlib.import_module("oracle.reach")


def reference_timing(ctx: BenchContext, n_t: int, nmono: int) -> RefTiming | None:
    """Time the numpy oracle with the stage's settings (memoized per (n_t, nmono)); None without one."""
    key = (n_t, nmono)
    if key in ctx._ref:
        return ctx._ref[key]
    ref = oracle_reach()
    if ref is None:
        return None

    m, arm, cfg = ctx.model, ctx.arm, ctx.cfg
    k_scale = m.kr_np
    n_fk = n_t if cfg.ref_intervals <= 0 else min(n_t, cfg.ref_intervals)
    idx = np.unique(np.round(np.linspace(0, n_t - 1, n_fk)).astype(int))
    n_fk = len(idx)

    def traj():
        return ref.trajectory_pz(cfg.q0, cfg.qd0, cfg.qdd0, k_scale, m.t_f, n_t, m.eps_p, m.eps_v, m.k_r, m.taylor_order, nmono)

    tr = traj()
    tt, tf = [], []
    for _ in range(max(1, cfg.ref_repeats)):
        t0 = time.perf_counter()
        traj()
        tt.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for i in idx:
            ref.fk_pz(arm.joint_R, arm.joint_p, tr[i]["cos"], tr[i]["sin"], nmono)
        tf.append((time.perf_counter() - t0) * n_t / n_fk)
    out = RefTiming(np.array(tt), np.array(tf), n_fk)
    ctx._ref[key] = out
    return out


# ------------------------------------------------------------------------------------------------
# stages: trajectory PZs and PZ forward kinematics


def _reach_stage(ctx: BenchContext, name: str, what: str) -> list:
    from waitr_warp.kernels import fk as kfk
    from waitr_warp.kernels import trajectory as ktraj
    from waitr_warp.reachability import reach

    m = ctx.model
    mods = {"trajectory": (ktraj,), "fk": (kfk,), "trajectory+fk": (ktraj, kfk)}[what]
    out = []
    for nmono in ctx.cfg.nmono:
        for n_t in ctx.cfg.n_intervals:
            d = ctx.data(n_t, nmono)
            compile_s, compiled = load_modules(mods, ctx.device)
            reach.trajectory(m, d)  # FK reads the trajectory's cos/sin
            if what == "trajectory":

                def fn():
                    reach.trajectory(m, d)
            elif what == "fk":

                def fn():
                    reach.fk(m, d)
                    reach.volumes(m, d)
            else:

                def fn():
                    reach.trajectory(m, d)
                    reach.fk(m, d)
                    reach.volumes(m, d)

            timing = time_calls(fn, ctx.device, max(1, ctx.cfg.repeats), ctx.cfg.warmup)
            flags = d.flags()
            ref_desc = ref_s = None
            r = reference_timing(ctx, n_t, nmono) if ctx.cfg.reference else None
            if r is not None:
                samples = {"trajectory": r.traj, "fk": r.fk, "trajectory+fk": r.traj + r.fk}[what]
                ref_s = float(np.median(samples))
                ref_desc = r.describe(what, n_t, len(samples))
            out.append(
                ctx.record(
                    name,
                    n_t,
                    nmono,
                    timing,
                    compile_s,
                    compiled,
                    ref_desc,
                    ref_s,
                    truncations=flags["truncations"],
                    max_terms=flags["max_terms"],
                    exponent_overflow=flags["exponent_overflow"],
                )
            )
    return out


@register_stage("trajectory", "trajectory PZs (q, qd, qd_a, qdd_a, cos/sin q) per interval: 1 kernel")
def stage_trajectory(ctx: BenchContext) -> list:
    return _reach_stage(ctx, "trajectory", "trajectory")


@register_stage("fk", "PZ forward kinematics + link/tray occupancy zonotopes: 2 kernels")
def stage_fk(ctx: BenchContext) -> list:
    return _reach_stage(ctx, "fk", "fk")


@register_stage("trajectory+fk", "trajectory PZs, FK and volumes back to back: 3 kernels")
def stage_trajectory_fk(ctx: BenchContext) -> list:
    return _reach_stage(ctx, "trajectory+fk", "trajectory+fk")


@register_stage("trajectory+fk/graph", "trajectory+fk replayed as one CUDA graph", devices=("cuda",))
def stage_trajectory_fk_graph(ctx: BenchContext) -> list:
    from waitr_warp.kernels import fk as kfk
    from waitr_warp.kernels import trajectory as ktraj
    from waitr_warp.reachability import reach

    m = ctx.model
    out = []
    for nmono in ctx.cfg.nmono:
        for n_t in ctx.cfg.n_intervals:
            d = ctx.data(n_t, nmono)
            compile_s, compiled = load_modules((ktraj, kfk), ctx.device)
            with wp.ScopedCapture(device=ctx.device) as cap:
                reach.trajectory(m, d)
                reach.fk(m, d)
                reach.volumes(m, d)
            graph = cap.graph
            timing = time_calls(lambda: wp.capture_launch(graph), ctx.device, max(1, ctx.cfg.repeats), ctx.cfg.warmup)
            ref_desc = ref_s = None
            r = reference_timing(ctx, n_t, nmono) if ctx.cfg.reference else None
            if r is not None:
                ref_s = float(np.median(r.traj + r.fk))
                ref_desc = r.describe("trajectory+fk", n_t, len(r.traj))
            out.append(ctx.record("trajectory+fk/graph", n_t, nmono, timing, compile_s, compiled, ref_desc, ref_s))
    return out
