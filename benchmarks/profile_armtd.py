"""Profile ARMTD planning iterations: per-stage timers and cProfile over a few Random Obstacles scenes.

    .venv/bin/python benchmarks/profile_armtd.py --scenes 10,30,50,90 --iters 15 [--cprofile]

Runs each scene's trial (straight-line HLP) for at most ``--iters`` iterations and prints the mean of
every stage in PlanResult.times (reach, screen, ipopt, callbacks, recheck, total) [ms] per scene.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="10,30,50,90")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iters", type=int, default=15)
    ap.add_argument("--cprofile", action="store_true")
    ap.add_argument("--time-limit", type=float, default=5.0)
    a = ap.parse_args()
    import warp as wp

    wp.config.quiet = True
    from waitr_warp.armtd.model import ArmtdSettings, make_model
    from waitr_warp.armtd.run import run_trial
    from waitr_warp.armtd.scene import random_scene

    settings = ArmtdSettings(time_limit=a.time_limit)
    m = make_model(settings=settings)
    prof = cProfile.Profile() if a.cprofile else None
    for i in [int(s) for s in a.scenes.split(",")]:
        sc = random_scene(i, a.seed, m)
        recs = []

        def log(it, res):
            recs.append(dict(res.times, n_active=res.n_active, evals=res.iterations))

        if prof:
            prof.enable()
        r = run_trial(sc, settings=settings, max_iterations=a.iters, log=log)
        if prof:
            prof.disable()
        keys = sorted({k for x in recs for k in x})
        mean = {k: np.mean([x.get(k, 0.0) for x in recs]) for k in keys}
        print(
            f"{sc.name} ({len(sc.obstacles)} boxes) {r['outcome']} it {len(recs)}: "
            + "  ".join(
                f"{k} {1e3 * v:.1f}" if k not in ("n_active", "evals", "rounds") else f"{k} {v:.2f}" for k, v in mean.items()
            ),
            flush=True,
        )
    if prof:
        pstats.Stats(prof).sort_stats("cumulative").print_stats(35)
        pstats.Stats(prof).sort_stats("tottime").print_stats(25)


if __name__ == "__main__":
    main()
