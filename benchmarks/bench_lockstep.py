"""Lockstep study driver vs one trial per process, side by side in one run (docs/lockstep.md).

    .venv/bin/python benchmarks/bench_lockstep.py [--worlds 6] [--iterations 5] [--workers 1,2]

Times a study of N random worlds x 3 methods (waitr+sl, waitr+graph, armour+graph) at a small
iteration cap with each driver and worker count, checks that both drivers give the same trials
(outcome, iterations, braking iterations, final goal distance), and times what a shrinking batch
costs: one Planner.plan of N worlds with all live, with one live (the mask), and a rebuild for one.
Every study gets a large per-iteration budget (--time-limit) so that outcomes do not depend on load.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from waitr_warp.trials import lockstep as LS
from waitr_warp.trials import study as S

METHODS = "waitr+sl,waitr+graph,armour+graph"


def run(driver: str, workers: int, args, root: Path):
    out = root / f"{driver}_{workers}"
    specs = S.make_specs(
        out,
        S.parse_methods(args.methods),
        n_random=args.worlds,
        seed=args.seed,
        max_iterations=args.iterations,
        time_limit=args.time_limit,
    )
    stats = LS.LockstepStats()
    t0 = time.perf_counter()
    if driver == "process":
        res = S.run_study(specs, workers=workers)
    else:
        res = LS.run_lockstep_study(specs, workers=workers, stats=stats)
    return time.perf_counter() - t0, res, stats


def mask_costs(n: int, seed: int) -> dict:
    """Seconds of: Planner build for n worlds; plan with all n live; plan with 1 of n live
    (mask); build for 1; plan of that 1 (median of 3 each)."""
    from waitr_warp.options import PlannerOptions
    from waitr_warp.planning.planner import Planner
    from waitr_warp.scenes.worlds import generate_worlds

    ws = generate_worlds(n, seed=seed)
    q0 = np.array([w.q_start for w in ws])
    wp = np.array([w.q_start + 0.2 * (w.q_goal - w.q_start) / np.linalg.norm(w.q_goal - w.q_start) for w in ws])
    z = np.zeros_like(q0)
    med = lambda f: float(np.median([_t(f) for _ in range(3)]))  # noqa: E731
    opts = PlannerOptions(time_limit=60.0)
    out = {"build_n": med(lambda: Planner(ws, opts))}
    bp = Planner(ws, opts)
    bp.warmup()
    out["plan_all_n"] = med(lambda: bp.plan(q0, z, z, wp))
    out["plan_1_of_n_masked"] = med(lambda: bp.plan(q0, z, z, wp, worlds=[0]))
    out["build_1"] = med(lambda: Planner(ws[:1], opts))
    b1 = Planner(ws[:1], opts)
    out["plan_1_rebuilt"] = med(lambda: b1.plan(q0[:1], z[:1], z[:1], wp[:1]))
    return out


def _t(f) -> float:
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


def key(r):
    return (r["world"], r["method"])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=6)
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--methods", default=METHODS)
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    ap.add_argument("--time-limit", type=float, default=30.0)
    args = ap.parse_args(argv)
    try:
        workers = [int(x) for x in args.workers.split(",")]
        if args.worlds < 1 or args.iterations < 1 or min(workers) < 1:
            raise ValueError
    except ValueError:
        print(
            f"bench_lockstep: --worlds, --iterations and --workers must be integers >= 1 (got {args.worlds}, "
            f"{args.iterations}, {args.workers!r})",
            file=sys.stderr,
        )
        return 2
    S.quiet_warp("cpu")
    n_trials = args.worlds * len(args.methods.split(","))
    print(
        f"# lockstep vs process driver: {args.worlds} random worlds (seed {args.seed}) x {args.methods}, "
        f"cap {args.iterations} iterations; {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}"
    )
    rows, results = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for w in workers:
            for driver in ("process", "lockstep"):
                wall, res, st = run(driver, w, args, Path(tmp))
                results[(driver, w)] = {key(r): r for r in res}
                its = sum(r["iterations"] for r in res)
                extra = (
                    f"{st.rounds} rounds, {st.plan_calls} Planner calls, {st.builds} builds "
                    f"({st.build_s:.2f} s), plan {st.plan_s:.1f} s, track {st.track_s:.1f} s"
                    if driver == "lockstep" and w == 1
                    else ""
                )
                rows.append((driver, w, wall, its, extra))
                print(f"  {driver:8s} workers {w}: {wall:6.1f} s ({its} trial-iterations)", flush=True)
    base = results[("process", workers[0])]
    same = {
        k: sum(
            all(results[k][t][f] == base[t][f] for f in ("outcome", "iterations", "braking_iterations"))
            and abs(results[k][t]["goal_distance_rad"] - base[t]["goal_distance_rad"]) < 1e-9
            for t in base
        )
        for k in results
    }
    print(f"\n| driver | workers | wall [s] | trial-iterations / s | same trials as process,{workers[0]} | notes |")
    print("|---|---|---|---|---|---|")
    for driver, w, wall, its, extra in rows:
        print(f"| {driver} | {w} | {wall:.1f} | {its / wall:.1f} | {same[(driver, w)]}/{n_trials} | {extra} |")
    c = mask_costs(args.worlds, args.seed)
    print(f"\nshrinking batch ({args.worlds} worlds, one iteration each, median of 3):")
    print("| Planner build, n | plan all n | plan 1 of n (mask) | build for 1 | plan 1 (rebuilt) |")
    print("|---|---|---|---|---|")
    print(
        "| "
        + " | ".join(
            f"{1e3 * c[k]:.0f} ms" for k in ("build_n", "plan_all_n", "plan_1_of_n_masked", "build_1", "plan_1_rebuilt")
        )
        + " |"
    )
    print(json.dumps({"rows": rows, "mask_costs": c}), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
