#!/usr/bin/env python
"""Throughput of MuJoCo C (one world at a time, in a loop) vs MuJoCo-Warp (all worlds per step).

    python benchmarks/bench_batch_sim.py --device cpu --nworld 1,8,32 [--steps 100] [--json out.json] [--cold]

Workload: the packaged default scenario (arm, tray, free box resting on it, 4 obstacles), gravity
compensation torques, 1 ms steps (waitr_warp.sim.batch.time_backends). Columns are world-steps per
second: stepping only, and stepping plus every world's StepReport after every step (what a
closed-loop trial does). ``--cold`` points Warp at an empty kernel cache first, so the first
nworld's ``compile`` column is MuJoCo-Warp's real cold compile time on this device.
"""

import argparse
import json
import os
import sys
import tempfile
import time


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--nworld", default="1,8,32", help="comma-separated world counts")
    ap.add_argument("--steps", type=int, default=100, help="timed steps per measurement")
    ap.add_argument("--json", default=None, help="write the records here")
    ap.add_argument("--cold", action="store_true", help="empty Warp kernel cache (measures compile)")
    a = ap.parse_args(argv)
    if a.cold:
        os.environ["WARP_CACHE_PATH"] = tempfile.mkdtemp(prefix="warp_cold_")
    import warp as wp

    wp.config.quiet = True
    wp.init()
    from waitr_warp.sim.batch import describe_backend, pick_backend, time_backends

    rows = []
    print(f"device {a.device} ({wp.get_device(a.device).name}), {a.steps} steps, world-steps/s")
    print(f"{'nworld':>6} {'C step':>10} {'C +report':>10} {'Warp step':>10} {'Warp +rep':>10} {'compile s':>9}  faster")
    for n in [int(x) for x in a.nworld.split(",")]:
        t = time.perf_counter()
        r = time_backends(n, a.device, steps=a.steps)
        r["wall_s"] = time.perf_counter() - t
        r["faster"] = "mujoco_warp" if r["mujoco_warp_report"] > r["mujoco_report"] else "mujoco"
        r["rule"] = pick_backend(a.device, n)
        rows.append(r)
        print(
            f"{n:>6} {r['mujoco']:>10.0f} {r['mujoco_report']:>10.0f} {r['mujoco_warp']:>10.0f} "
            f"{r['mujoco_warp_report']:>10.0f} {r['compile_s']:>9.1f}  {describe_backend(r['faster'], a.device, n)}"
            f"{'' if r['rule'] == r['faster'] else '  (rule says ' + r['rule'] + ')'}"
        )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
