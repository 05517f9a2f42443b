"""The device solver's QP kernel at several block sizes (threads per world; ``DEVICE_SOLVER.block_dim``) on one
device, against block size 1 on the same batch (``bench.planning.batch_problems``): per (nworld, block_dim) the
median planning iteration and solve time, the certified count, and the largest k and relative cost differences
from block size 1 (equal to rounding expected: the lanes only sum the rows in another order).

    python benchmarks/devsolver_lanes.py --device cuda:0 --nworld 100,1000 --blocks 1,32,64,128 --json out.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import numpy as np

from waitr_warp.bench.planning import batch_problems
from waitr_warp.options import DEVICE_SOLVER, PlannerOptions
from waitr_warp.planning.device_solver import DeviceSolver
from waitr_warp.planning.planner import Planner


def run(device: str, nworld: int, block_dim: int, repeats: int) -> dict:
    worlds, q0, qd0, wps = batch_problems(nworld)
    p = Planner(worlds, PlannerOptions(time_limit=600.0, nmono=8, solver="device"), device=device)
    cap = p.device_solver.m.capacity
    p.device_solver = DeviceSolver(nworld, cap, settings=dataclasses.replace(DEVICE_SOLVER, block_dim=block_dim), device=device)
    p.warmup()
    p.device_solver.warmup()
    r = p.plan(q0, qd0, None, wps)
    ts, solve = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        r = p.plan(q0, qd0, None, wps)
        ts.append(time.perf_counter() - t)
        solve.append(r[0].times["solver"])
    return dict(
        nworld=nworld,
        block_dim=block_dim,
        plan_ms=1e3 * float(np.median(ts)),
        solve_ms=1e3 * float(np.median(solve)),
        certified=sum(x.ok for x in r),
        status=[x.status for x in r],
        cost=[x.cost if x.ok else None for x in r],
        k=[x.k.tolist() if x.ok else None for x in r],
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--nworld", default="100,1000")
    ap.add_argument("--blocks", default="1,32,64,128")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    out = []
    for nw in (int(v) for v in a.nworld.split(",")):
        base = None
        for bd in (int(v) for v in a.blocks.split(",")):
            rec = run(a.device, nw, bd, a.repeats)
            base = base or rec
            same = sum(x == y for x, y in zip(rec["status"], base["status"]))
            dk = [np.abs(np.array(x) - np.array(y)).max() for x, y in zip(rec["k"], base["k"]) if x and y]
            dc = [abs(x - y) / max(abs(y), 1e-12) for x, y in zip(rec["cost"], base["cost"]) if x and y]
            rec.update(same_status_as_first=same, max_k_diff=max(dk, default=0.0), max_rel_cost_diff=max(dc, default=0.0))
            print(
                f"nworld {nw} block_dim {bd}: plan {rec['plan_ms']:.1f} ms, solve {rec['solve_ms']:.1f} ms, certified "
                f"{rec['certified']}, same status as block_dim {base['block_dim']}: {same}/{nw}, max |k diff| "
                f"{rec['max_k_diff']:.2e}, max rel cost diff {rec['max_rel_cost_diff']:.2e}",
                flush=True,
            )
            out.append({k: v for k, v in rec.items() if k not in ("status", "cost", "k")})
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
