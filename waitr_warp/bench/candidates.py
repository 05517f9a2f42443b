"""Benchmark stage of the candidate axis: M trajectory parameters of one world scored and certified
against its sets computed once (registered into :mod:`waitr_warp.bench.registry`)."""

from __future__ import annotations

import numpy as np

from waitr_warp.bench.registry import BenchContext, register_stage
from waitr_warp.bench.timing import load_modules, time_calls


@register_stage(
    "candidates",
    "M candidate k of one world (10 obstacles) scored and certified against its sets computed once: "
    "2 launches + 1 copy (ratio: the planner's re-check of the same candidates one at a time)",
)
def stage_candidates(ctx: BenchContext) -> list:
    from waitr_warp.bench.planning import batch_problems
    from waitr_warp.kernels import candidates as kc
    from waitr_warp.options import PlannerOptions
    from waitr_warp.planning.planner import Planner
    from waitr_warp.reachability import collision as col
    from waitr_warp.reachability import reach
    from waitr_warp.reachability.candidates import CandidateScorer

    out = []
    worlds, q0, qd0, _ = batch_problems(1)
    rng = np.random.default_rng(7)
    for nm in ctx.cfg.nmono:
        p = Planner(worlds, PlannerOptions(nmono=nm, error_layer=ctx.cfg.error_layer), device=ctx.device)
        sets = time_calls(lambda: (reach.reach_all(p.m, p.d, q0, qd0, None), col.build(p.m, p.d, p.cd)), ctx.device, 3, 1)
        scorer = CandidateScorer(p.m, p.d, p.cd)
        compile_s, compiled = load_modules((kc,), ctx.device)
        for M in ctx.cfg.candidates:
            K = rng.uniform(-1.0, 1.0, (M, p.m.n_q))
            world = np.zeros(M, np.int32)
            got = {}

            def fn():
                got["s"] = scorer(K, world)

            timing = time_calls(fn, ctx.device, max(1, ctx.cfg.repeats), ctx.cfg.warmup)
            n_ref = min(M, 32)  # the re-check one candidate at a time, scaled to M
            ref = time_calls(lambda: [p.recheck(K[j : j + 1]) for j in range(n_ref)], ctx.device, 3, 1)
            agree = int(sum(p.recheck(K[j : j + 1])[0][0] == bool(got["s"].certified[j]) for j in range(n_ref)))
            out.append(
                ctx.record(
                    f"candidates/M={M}",
                    p.d.n_t,
                    nm,
                    timing,
                    compile_s,
                    compiled,
                    f"the re-check of one candidate at a time ({n_ref} timed, scaled to {M})",
                    ref.median * M / n_ref,
                    candidates=M,
                    certified=int(got["s"].certified.sum()),
                    recheck_agrees=f"{agree}/{n_ref}",
                    per_candidate_us=1e6 * timing.median / M,
                    sets_ms=1e3 * sets.median,
                    obstacles=len(worlds[0].obstacles),
                )
            )
    return out
