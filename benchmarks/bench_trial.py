"""Whole-trial wall time on one core: one WAITR+graph trial (planning included) of a generated world.

    python benchmarks/bench_trial.py [--world 3] [--seed 0] [--iterations 25] [--repeats 2] [--profile]

Prints simulated seconds, wall seconds (best of ``--repeats``, after one untimed warm trial) and
simulated seconds per wall second; the trial's outcome and maxima are printed so that two
checkouts can be compared for identical results.
"""

import argparse
import cProfile
import json
import pstats
import time

from waitr_warp.bench.loop import one_core
from waitr_warp.trials.run import TrialConfig, run_trial
from waitr_warp.scenes.worlds import generate_world


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iterations", type=int, default=25)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args(argv)
    cfg = TrialConfig(planner="waitr", hlp="graph", max_iterations=a.iterations)
    keys = ("outcome", "iterations", "max_slip_m", "max_tilt_rad", "max_gap_m", "max_tracking_error_rad",
            "max_tracking_velocity_error_rad_s", "goal_distance_rad", "sim_time_s")
    with one_core():
        run_trial(generate_world(a.world, a.seed), TrialConfig(planner="waitr", hlp="graph", max_iterations=1))
        walls = []
        for _ in range(a.repeats):
            w = generate_world(a.world, a.seed)
            t0 = time.perf_counter()
            res = run_trial(w, cfg)
            walls.append(time.perf_counter() - t0)
        if a.profile:
            pr = cProfile.Profile()
            pr.enable()
            run_trial(generate_world(a.world, a.seed), cfg)
            pr.disable()
            pstats.Stats(pr).sort_stats("tottime").print_stats(25)
    best = min(walls)
    print(json.dumps({k: res[k] for k in keys}))
    print(f"trial wall [s]: {' '.join(f'{x:.2f}' for x in walls)}  best {best:.2f}; "
          f"sim {res['sim_time_s']:.1f} s -> {res['sim_time_s'] / best:.1f} sim s per wall s")


if __name__ == "__main__":
    main()
