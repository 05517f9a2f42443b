"""ARMTD's batched form: one planning iteration of N Random Obstacles worlds at once (issue 13's "the
batched form on the GPU"), against the same worlds planned one after another, in one process.

    .venv/bin/python benchmarks/bench_armtd_batch.py --device cpu --nworld 1,16
    python benchmarks/bench_armtd_batch.py --device cuda:0 --nworld 1,100      # on the GPU machine

For each batch size N: scenes 0..N-1 of seed 0 (4-40 boxes), each world at its start configuration
with a joint speed drawn in [-0.5, 0.5] rad/s (seeded; sets of a moving arm), waypoint 1 rad ahead on
the straight line to its goal. Timed, median of ``--repeats`` calls after a warm-up:
  reach:  ``armtd.model.reach`` of all N worlds (JRS, FK, volumes, self rows, obstacle screening; one
          launch per stage for the batch) vs N single-world reaches one after another;
  plan:   ``ArmtdPlanner.plan`` of the batch (the sets once, then each world's IPOPT solve and re-check
          in turn on the host) vs N single-world planners.
Every world's certify/fail decision is compared between the batch and the single-world planners
(they must agree; k equal to 1e-6 where both certify).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def _median_s(fn, repeats: int) -> float:
    fn()  # warm-up (kernel load, first-call allocations)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--nworld", default="1,16", help="comma-separated batch sizes")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    try:
        sizes = [int(x) for x in a.nworld.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--nworld = {a.nworld!r}: comma-separated integers")
    if not sizes or min(sizes) < 1 or a.repeats < 1:
        ap.error("--nworld values and --repeats must be >= 1")
    import warp as wp

    wp.config.quiet = True
    from waitr_warp.armtd import model as M
    from waitr_warp.armtd.planner import ArmtdPlanner
    from waitr_warp.armtd.run import StraightLineHLP
    from waitr_warp.armtd.scene import random_scene

    settings = M.ArmtdSettings(time_limit=5.0)  # the budget must not cut a solve short in a timing run
    m = M.make_model(settings=settings)
    cont = ~np.isfinite(m.arm.lower)
    name = wp.get_device(a.device).name if wp.get_device(a.device).is_cuda else (platform.processor() or "cpu")
    print(f"ARMTD batched planning iteration, {a.device} ({name}), median of {a.repeats}")
    print(
        f"{'nworld':>7s}{'reach batch':>13s}{'reach seq':>11s}{'ratio':>7s}{'plan batch':>12s}{'plan seq':>10s}"
        f"{'ratio':>7s}{'certified':>11s}{'agree':>7s}"
    )
    for nw in sizes:
        scenes = [random_scene(i, a.seed, m) for i in range(nw)]
        rng = np.random.default_rng([a.seed, nw])
        q0 = np.stack([s.start for s in scenes])
        qd0 = rng.uniform(-0.5, 0.5, q0.shape)
        qd0[:, -1] = 0.0  # the wrist roll is held (scenes plan 6 DOFs)
        wps = np.stack([StraightLineHLP(s.goal, cont).waypoint(s.start) for s in scenes])
        obs = [s.obstacles for s in scenes] if nw > 1 else scenes[0].obstacles
        batch = ArmtdPlanner(
            obs, settings=settings, device=a.device, nworld=nw, max_obstacles=max(len(s.obstacles) for s in scenes)
        )
        singles = [ArmtdPlanner(s.obstacles, settings=settings, device=a.device) for s in scenes]
        reach_b = _median_s(lambda: (M.reach(batch.m, batch.d, q0, qd0), wp.synchronize_device(a.device)), a.repeats)

        def reach_seq():
            for w, p in enumerate(singles):
                M.reach(p.m, p.d, q0[w], qd0[w])
            wp.synchronize_device(a.device)

        reach_s = _median_s(reach_seq, a.repeats)
        res_b = []
        plan_b = _median_s(lambda: res_b.append(batch.plan(q0, qd0, wps)), max(1, a.repeats // 2))
        res_s = []
        plan_s = _median_s(
            lambda: res_s.append([p.plan(q0[w], qd0[w], wps[w])[0] for w, p in enumerate(singles)]), max(1, a.repeats // 2)
        )
        rb, rs = res_b[-1], res_s[-1]
        ok_b = [r.k is not None for r in rb]
        agree = sum(
            bool(x == (r.k is not None)) and (not x or np.allclose(r.k, q.k, atol=1e-6)) for x, r, q in zip(ok_b, rs, rb)
        )
        print(
            f"{nw:7d}{1e3 * reach_b:11.1f}ms{1e3 * reach_s:9.1f}ms{reach_s / reach_b:6.1f}x{1e3 * plan_b:10.1f}ms"
            f"{1e3 * plan_s:8.1f}ms{plan_s / plan_b:6.2f}x{sum(ok_b):>7d}/{nw:<3d}{agree:>4d}/{nw}",
            flush=True,
        )
        if agree != nw:
            raise SystemExit(f"nworld {nw}: the batch and the single-world planners disagree on {nw - agree} worlds")


if __name__ == "__main__":
    main()
