"""Benchmark stages of the PZ-RNEA, constraint slicing, collision constraints and a whole planning
iteration (registered into :mod:`waitr_warp.bench.registry`)."""

from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np

from waitr_warp.bench.registry import BenchContext, register_stage
from waitr_warp.bench.timing import load_modules, measure, time_calls


def _ready(ctx: BenchContext, n_t: int, nmono: int, layout: str = "thread", block: int = 0):
    from waitr_warp.reachability import reach

    m = ctx.model
    d = ctx.data(n_t, nmono, layout, block)
    reach.trajectory(m, d)
    reach.fk(m, d)
    reach.volumes(m, d)
    return m, d


def _pinocchio_loop(ctx: BenchContext, n_t: int, per_interval: int = 10) -> float:
    """Seconds for ``per_interval`` point RNEA calls (Pinocchio, extended arm) per interval: what a
    sampling check of the wrench would cost, with no guarantee between samples."""
    import pinocchio as pin

    from waitr_warp.model.pinocchio_model import build_model

    model = build_model(ctx.arm)
    data = model.createData()
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, (n_t * per_interval, 8))
    q[:, 7] = 0.0
    t0 = time.perf_counter()
    for x in q:
        pin.rnea(model, data, x, x, x)
        _ = data.f[8]
    return time.perf_counter() - t0


@register_stage("rnea+constraints", "PZ-RNEA (nominal, interval, mismatch) + constraint PZs + sup: 3 kernels")
def stage_rnea(ctx: BenchContext) -> list:
    from waitr_warp.kernels import constraints as kcon
    from waitr_warp.kernels import rnea as krnea
    from waitr_warp.reachability import reach

    out = []
    for nmono in ctx.cfg.nmono:
        for n_t in ctx.cfg.n_intervals:
            for layout, block in itertools.product(ctx.cfg.layouts, ctx.cfg.blocks):
                m, d = _ready(ctx, n_t, nmono, layout, block)

                def fn():
                    reach.rnea(m, d)
                    reach.constraints(m, d)

                timing, compile_s, compiled = measure(ctx, fn, (krnea, kcon))
                ref_s = _pinocchio_loop(ctx, n_t) if ctx.cfg.reference else None
                ref = f"Pinocchio point RNEAs (no sets), 10 sampled points per interval x {n_t}" if ref_s else None
                name = "rnea+constraints" + _suffix(layout, block)
                info = dict(layout=layout, block=block, **d.flags())
                out.append(ctx.record(name, n_t, nmono, timing, compile_s, compiled, ref, ref_s, **info))
    return out


def _suffix(layout: str, block: int = 0) -> str:
    return ("" if layout == "thread" else f"/{layout}") + (f"/block{block}" if block else "")


@register_stage("slice+jacobian", "all active constraint values and Jacobians at k: 1 kernel + copy back")
def stage_slice(ctx: BenchContext) -> list:
    from waitr_warp.kernels import constraints as kcon
    from waitr_warp.kernels import layout as L
    from waitr_warp.reachability import reach
    from waitr_warp.reachability.arena import eval_batch, read_arena

    out = []
    for nmono, n_t in itertools.product(ctx.cfg.nmono, ctx.cfg.n_intervals):
        m, d = _ready(ctx, n_t, nmono)
        reach.rnea(m, d)
        reach.constraints(m, d)
        rows = reach.screen(d)
        sl = reach.ConstraintSlicer(m, d, rows)
        k = np.full(m.n_q, 0.3)
        timing, compile_s, compiled = measure(ctx, lambda: sl(k), (kcon,))
        ref_s = None
        if ctx.cfg.reference and len(rows):
            H = read_arena(d.arena)
            t_idx, c_idx = rows // L.NCON, rows % L.NCON
            t0 = time.perf_counter()
            for c in np.unique(c_idx):
                sel = c_idx == c
                eval_batch(H, t_idx[sel], L.CON + int(c), np.tile(k, (int(sel.sum()), 1)))
            ref_s = time.perf_counter() - t0
        ref = "numpy slice of the same rows from the host arena (values only, no Jacobian)" if ref_s else None
        rows_info = dict(active_rows=int(len(rows)), all_rows=int(n_t * L.NCON))
        out.append(ctx.record("slice+jacobian", n_t, nmono, timing, compile_s, compiled, ref, ref_s, **rows_info))
    return out


def _bench_world():
    from waitr_warp.scenes.worlds import generate_worlds

    return generate_worlds(1, seed=0)[0]


@register_stage("planning_iteration", "one WAITR iteration: sets, collision build, screening, IPOPT, re-check")
def stage_iteration(ctx: BenchContext) -> list:
    from waitr_warp.kernels import collision as kcol
    from waitr_warp.kernels import constraints as kcon
    from waitr_warp.kernels import rnea as krnea
    from waitr_warp.options import PlannerOptions
    from waitr_warp.planning.planner import Planner

    world = _bench_world()
    out = []
    for n_t, nm in itertools.product(ctx.cfg.n_intervals, ctx.cfg.nmono):
        import dataclasses

        w = dataclasses.replace(world, planner=dataclasses.replace(world.planner, n_intervals=n_t))
        for contact in (True, False):
            opts = PlannerOptions(contact=contact, time_limit=10.0, nmono=nm, error_layer=ctx.cfg.error_layer)
            p = Planner([w], opts, device=ctx.device)
            compile_s, compiled = load_modules((krnea, kcon, kcol), ctx.device)
            q0 = w.q_start
            wpnt = q0 + 0.2 * (w.q_goal - q0) / np.linalg.norm(w.q_goal - q0)
            parts = []

            def fn():
                r = p.plan(q0, np.zeros(7), np.zeros(7), wpnt)[0]
                parts.append((r.status, r.times))

            timing = time_calls(fn, ctx.device, max(1, min(ctx.cfg.repeats, 10)), 1)
            br = {k: float(np.median([t[k] for _, t in parts if k in t])) for k in parts[-1][1]}
            name = "planning_iteration" + ("" if contact else "/armour")
            info = dict(obstacles=len(w.obstacles), status=parts[-1][0], breakdown_median_s=br)
            out.append(ctx.record(name, n_t, nm, timing, compile_s, compiled, None, None, **info))
    return out


def _batch_problems(ctx: BenchContext, nworld: int, n_obstacles: int = 10):
    """nworld moving initial states near the level-tray pose, 10 box obstacles each (1-5 cm, within
    reach), and per-world [Delta] (3-8 %): deterministic."""
    from waitr_warp.model.uncertainty import intervals_from_percent

    rng = np.random.default_rng(1234)
    q0 = np.asarray(ctx.cfg.q0) + rng.uniform(-0.3, 0.3, (nworld, 7))
    qd0 = np.tile(ctx.cfg.qd0, (nworld, 1)) * rng.uniform(0.5, 1.5, (nworld, 7))
    qdd0 = np.tile(ctx.cfg.qdd0, (nworld, 1)) * rng.uniform(0.5, 1.5, (nworld, 7))
    obs = [
        [(rng.uniform((-0.7, -0.7, 0.05), (0.7, 0.7, 1.0)), rng.uniform(0.01, 0.05, 3)) for _ in range(n_obstacles)]
        for _ in range(nworld)
    ]
    ivs = [intervals_from_percent(ctx.arm.nominal, float(p)) for p in rng.uniform(3.0, 8.0, nworld)]
    return q0, qd0, qdd0, obs, ivs


@register_stage(
    "batch",
    "nworld worlds' sets + every constraint and collision row + screening: one launch per "
    "stage (ratio: the same worlds one after another)",
)
def stage_batch(ctx: BenchContext) -> list:
    from waitr_warp.kernels import collision as kcol
    from waitr_warp.kernels import constraints as kcon
    from waitr_warp.kernels import fk as kfk
    from waitr_warp.kernels import rnea as krnea
    from waitr_warp.kernels import trajectory as ktraj
    from waitr_warp.reachability import collision as col
    from waitr_warp.reachability import reach

    out = []
    for nworld in ctx.cfg.nworld:
        q0, qd0, qdd0, obs, ivs = _batch_problems(ctx, nworld)
        for nmono, n_t, layout, block in itertools.product(ctx.cfg.nmono, ctx.cfg.n_intervals, ctx.cfg.layouts, ctx.cfg.blocks):
            m = reach.make_model(ctx.arm, intervals=ivs, device=ctx.device)
            d = reach.make_data(m, n_t, nmono, nworld=nworld, layout=layout, block=block)
            cd = col.make_collision_data(m, d, obs if nworld > 1 else obs[0])
            singles = []
            for w in range(nworld):
                mw = reach.make_model(ctx.arm, intervals=ivs[w], device=ctx.device)
                dw = reach.make_data(mw, n_t, nmono)
                singles.append((mw, dw, col.make_collision_data(mw, dw, obs[w])))
            compile_s, compiled = load_modules((ktraj, kfk, krnea, kcon, kcol), ctx.device)

            def fn():
                reach.reach_all(m, d, q0, qd0, qdd0)
                col.build(m, d, cd, check=False)

            def seq():
                for w, (mw, dw, cw) in enumerate(singles):
                    reach.reach_all(mw, dw, q0[w], qd0[w], qdd0[w])
                    col.build(mw, dw, cw, check=False)

            reps = max(1, ctx.cfg.repeats)
            timing = time_calls(fn, ctx.device, reps, ctx.cfg.warmup)
            ref = time_calls(seq, ctx.device, reps, ctx.cfg.warmup)
            name, desc = f"batch/nworld={nworld}{_suffix(layout, block)}", f"the same {nworld} worlds one after another"
            info = dict(nworld=nworld, obstacles_per_world=10, per_world_ms=1e3 * timing.median / nworld)
            info.update(sequential_per_world_ms=1e3 * ref.median / nworld, con_rows=int(nworld * n_t * 45))
            info.update(col_pairs=int(cd.n_pairs), **d.flags())
            out.append(
                ctx.record(name, n_t, nmono, timing, compile_s, compiled, f"{desc} (median of {reps})", ref.median, **info)
            )
    return out


def batch_problems(nworld: int, seed: int = 0):
    """``nworld`` random obstacle worlds, each moving (qd0 0.05 rad/s) toward a waypoint 0.2 rad along
    its start-goal line: (worlds, q0, qd0, waypoints), arrays (nworld, 7)."""
    from waitr_warp.scenes.worlds import generate_worlds

    worlds = generate_worlds(nworld, seed=seed)
    q0 = np.array([w.q_start for w in worlds])
    qd0 = np.tile(np.full(7, 0.05), (nworld, 1))
    wps = np.array([w.q_start + 0.2 * (w.q_goal - w.q_start) / np.linalg.norm(w.q_goal - w.q_start) for w in worlds])
    return worlds, q0, qd0, wps


@register_stage(
    "planning_batch",
    "one batched WAITR iteration of nworld worlds, NLPs in --solver-procs worker "
    "processes (ratio: the same batch with the NLPs in threads, one after another)",
)
def stage_planning_batch(ctx: BenchContext) -> list:
    import os

    from waitr_warp.options import PlannerOptions
    from waitr_warp.planning.planner import Planner
    from waitr_warp.planning.solve_pool import SolvePool

    if ctx.cfg.solver == "device":
        return _planning_batch_device(ctx)
    out = []
    for nworld, nm in itertools.product(ctx.cfg.nworld, ctx.cfg.nmono):
        if nworld < 2:
            continue
        worlds, q0, qd0, wps = batch_problems(nworld)
        procs = ctx.cfg.solver_procs or max(1, min(nworld, (os.cpu_count() or 2) - 1))
        pool = SolvePool(procs)
        try:
            opts = PlannerOptions(time_limit=600.0, nmono=nm, error_layer=ctx.cfg.error_layer)
            bt = Planner(worlds, opts, device=ctx.device)
            bp = Planner(worlds, opts, device=ctx.device, pool=pool)
            timing, ref, rp, rt = time_pair(ctx, bp, bt, q0, qd0, wps)
        finally:
            pool.close()
        same = [a.status == b.status for a, b in zip(rp, rt)]
        dk = [float(np.abs(a.k - b.k).max()) for a, b in zip(rp, rt) if a.k is not None and b.k is not None]
        br = {k: float(rp[0].times[k]) for k in ("reach", "collision", "ipopt", "recheck", "total")}
        desc = f"the same batch, NLPs in threads one after another (median of {len(ref.samples)})"
        info = dict(nworld=nworld, solver_procs=procs, certified_pool=sum(r.ok for r in rp))
        info.update(certified_threads=sum(r.ok for r in rt), same_status=int(sum(same)))
        info.update(max_k_diff=max(dk) if dk else 0.0, last_call_s=br)
        name, n_t = f"planning_batch/nworld={nworld}", worlds[0].planner.n_intervals
        out.append(ctx.record(name, n_t, nm, timing, 0.0, False, desc, ref.median, **info))
    return out


def time_pair(ctx: BenchContext, planner, reference, q0, qd0, wps):
    """Time one batched iteration of ``planner`` (ctx's repeats, at most 5, after one warm call) and of
    ``reference`` (at most 3) on the same inputs, each warmed up first: (timing, reference timing,
    planner's results, reference's results) of their last calls."""
    planner.warmup()
    reference.warmup()
    got = {}

    def run(p, name):
        def fn():
            got[name] = p.plan(q0, qd0, None, wps)

        return fn

    reps = max(1, min(ctx.cfg.repeats, 5))
    timing = time_calls(run(planner, "a"), ctx.device, reps, 1)
    ref = time_calls(run(reference, "b"), ctx.device, max(1, min(reps, 3)), 0)
    return timing, ref, got["a"], got["b"]


def cost_gaps(dev, ref) -> list:
    """Relative cost gaps (device - IPOPT) / max(|IPOPT|, 1e-12) over the worlds both certify."""
    return [(a.cost - b.cost) / max(abs(b.cost), 1e-12) for a, b in zip(dev, ref) if a.ok and b.ok]


def _planning_batch_device(ctx: BenchContext) -> list:
    """planning_batch with ``--solver device``: the device solver's batched iteration, timed, beside IPOPT on
    the same batch (same worlds, sets, screened rows and starts: a second planner of the same inputs;
    worker processes for nworld > 1, the one world's own solve for nworld = 1)."""
    import os

    from waitr_warp.options import PlannerOptions
    from waitr_warp.planning.planner import Planner
    from waitr_warp.planning.solve_pool import SolvePool

    out = []
    for nworld, nm in itertools.product(ctx.cfg.nworld, ctx.cfg.nmono):
        worlds, q0, qd0, wps = batch_problems(nworld)
        procs = ctx.cfg.solver_procs or max(1, min(nworld, (os.cpu_count() or 2) - 1))
        pool = SolvePool(procs) if nworld > 1 else None
        try:
            opts = PlannerOptions(time_limit=600.0, nmono=nm, error_layer=ctx.cfg.error_layer)
            dev = Planner(worlds, dataclasses.replace(opts, solver="device"), device=ctx.device)
            ipo = Planner(worlds, opts, device=ctx.device, pool=pool)
            timing, ref, rd, ri = time_pair(ctx, dev, ipo, q0, qd0, wps)
        finally:
            if pool is not None:
                pool.close()
        gaps = cost_gaps(rd, ri)
        dk = [float(np.abs(a.k - b.k).max()) for a, b in zip(rd, ri) if a.ok and b.ok]
        keys = ("reach", "collision", "ipopt", "recheck", "total")
        info = dict(nworld=nworld, solver="device", certified=sum(r.ok for r in rd), certified_ipopt=sum(r.ok for r in ri))
        info.update(
            same_status=int(sum(a.status == b.status for a, b in zip(rd, ri))),
            # how much costlier the device solver's answer is than IPOPT's (<= 0: never costlier), and the
            # largest gap either way (a lower cost is another local minimum, not a failure)
            max_cost_gap=max(gaps, default=0.0),
            max_abs_cost_gap=max((abs(g) for g in gaps), default=0.0),
            mean_cost_gap=float(np.mean(gaps)) if gaps else 0.0,
            max_k_diff=max(dk, default=0.0),
            solve_ms=1e3 * float(rd[0].times["ipopt"]),
            solve_ms_ipopt=1e3 * float(ri[0].times["ipopt"]),
            ipopt_procs=procs if pool is not None else 0,
            last_call_s={k: float(rd[0].times[k]) for k in keys},
            last_call_s_ipopt={k: float(ri[0].times[k]) for k in keys},
        )
        how = f"{procs} worker processes" if pool is not None else "its own solve"
        desc = f"the same batch with IPOPT ({how}; median of {len(ref.samples)})"
        name, n_t = f"planning_batch/device/nworld={nworld}", worlds[0].planner.n_intervals
        out.append(ctx.record(name, n_t, nm, timing, 0.0, False, desc, ref.median, **info))
    return out
