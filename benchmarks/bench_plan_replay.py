"""Planning iterations of a real trial, replayed through two planner settings side by side.

    python benchmarks/bench_plan_replay.py [--world 0] [--seed 0] [--hlp graph|sl] [--iterations 0]
                                           [--repeats 1]

Runs one WAITR trial (IPOPT Hessian "cost") and records its PlanRequests (start state, waypoint),
then replays every request through two one-world Planners of the same world, ``hessian="lbfgs"`` (the
earlier default) and ``"cost"``, alternating per request so that both see the same load (one core,
``bench_loop.one_core``). Prints per setting the CPU and wall ms per iteration, the medians of the
stages (reach, collision, ipopt, callbacks, recheck), how many iterations each certified, and the
largest |k_cost - k_lbfgs| over iterations both certified (the two solves may stop at different
points of the same feasible set; each k is re-checked on its own).
"""

import argparse
import time

import numpy as np

import waitr_warp.trials.run as run
from waitr_warp.bench.loop import one_core
from waitr_warp.options import PlannerOptions
from waitr_warp.planning.planner import Planner
from waitr_warp.scenes.worlds import generate_world
from waitr_warp.trials.run import TrialConfig, run_trial

SETTINGS = ("lbfgs", "cost")
STAGES = ("reach", "collision", "ipopt", "callbacks", "recheck", "total")


def record(world, hlp: str, iterations: int) -> list:
    """The PlanRequests of one trial (the trial's own planner answers them)."""
    reqs = []
    orig = run.answer_plan

    def rec(planner, req):
        reqs.append(req)
        return orig(planner, req)

    run.answer_plan = rec
    try:
        run_trial(world, TrialConfig(planner="waitr", hlp=hlp, max_iterations=iterations or None))
    finally:
        run.answer_plan = orig
    return reqs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hlp", choices=("graph", "sl"), default="graph")
    ap.add_argument("--iterations", type=int, default=0, help="planning iterations of the recorded trial (0: protocol)")
    ap.add_argument("--repeats", type=int, default=1)
    a = ap.parse_args(argv)
    with one_core():
        world = generate_world(a.world, a.seed)
        reqs = record(world, a.hlp, a.iterations)
        planners = {h: Planner([world], PlannerOptions(hessian=h)) for h in SETTINGS}
        for p in planners.values():
            p.warmup(world.q_start)
        cpu = {h: 0.0 for h in SETTINGS}
        wall = {h: 0.0 for h in SETTINGS}
        stages = {h: {s: [] for s in STAGES} for h in SETTINGS}
        ok = {h: 0 for h in SETTINGS}
        dk = []
        for rep in range(a.repeats):
            for i, req in enumerate(reqs):
                order = SETTINGS if (i + rep) % 2 == 0 else SETTINGS[::-1]
                ks = {}
                for h in order:
                    c0, t0 = time.process_time(), time.perf_counter()
                    res = planners[h].plan(req.q0, req.qd0, req.qdd0, req.waypoint)[0]
                    cpu[h] += time.process_time() - c0
                    wall[h] += time.perf_counter() - t0
                    for s in STAGES:
                        stages[h][s].append(res.times.get(s, 0.0))
                    ok[h] += res.ok
                    ks[h] = res.k
                if all(k is not None for k in ks.values()):
                    dk.append(float(np.abs(ks["cost"] - ks["lbfgs"]).max()))
    n = len(reqs) * a.repeats
    print(f"world {a.world} seed {a.seed} hlp {a.hlp}: {len(reqs)} iterations x {a.repeats}")
    for h in SETTINGS:
        med = " ".join(f"{s} {1e3 * np.median(stages[h][s]):.2f}" for s in STAGES)
        print(
            f"  {h:5s}: cpu {1e3 * cpu[h] / n:.2f} ms/it, wall {1e3 * wall[h] / n:.2f} ms/it; "
            f"median wall ms: {med}; certified {ok[h]}/{n}"
        )
    print(
        f"  cost/lbfgs: cpu {cpu['cost'] / cpu['lbfgs']:.3f}, wall {wall['cost'] / wall['lbfgs']:.3f}, "
        f"median ipopt {np.median(stages['cost']['ipopt']) / np.median(stages['lbfgs']['ipopt']):.3f}; "
        f"max |dk| {max(dk) if dk else float('nan'):.3g}, median {np.median(dk) if dk else float('nan'):.3g}"
    )


if __name__ == "__main__":
    main()
