"""Whole-trial wall time on one core: one WAITR trial (planning included) of a generated world.

    python benchmarks/bench_trial.py [--world 3] [--seed 0] [--hlp graph|sl] [--iterations 25]
                                     [--hessian cost|lbfgs] [--repeats 2] [--profile]

``--iterations 0``: the protocol's caps (GB-HLP 1000, SL-HLP 2000; the trial usually ends earlier at
its goal). Prints simulated seconds, wall seconds (best of ``--repeats``, after one untimed warm
trial), CPU seconds of the same trial (on a shared box CPU time moves less than wall time), the
planning share (sum of the iterations' planning times over the trial's wall time) and simulated
seconds per wall second; the trial's outcome and maxima are printed so that two checkouts or two
``--hessian`` settings can be compared.
"""

import argparse
import cProfile
import json
import pstats
import time

from waitr_warp.bench.loop import one_core
from waitr_warp.scenes.worlds import generate_world
from waitr_warp.trials.run import TrialConfig, run_trial


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iterations", type=int, default=25, help="planning iterations (0: the protocol's cap)")
    ap.add_argument("--hlp", choices=("graph", "sl"), default="graph")
    ap.add_argument(
        "--hessian", choices=("cost", "lbfgs"), default="cost", help="IPOPT Hessian (waitr_warp.planning.planner.HESSIANS)"
    )
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--profile", action="store_true")
    a = ap.parse_args(argv)
    cfg = TrialConfig(planner="waitr", hlp=a.hlp, max_iterations=a.iterations or None, hessian=a.hessian)
    keys = (
        "outcome",
        "iterations",
        "max_slip_m",
        "max_tilt_rad",
        "max_gap_m",
        "max_tracking_error_rad",
        "max_tracking_velocity_error_rad_s",
        "goal_distance_rad",
        "sim_time_s",
    )
    with one_core():
        run_trial(generate_world(a.world, a.seed), TrialConfig(planner="waitr", hlp=a.hlp, max_iterations=1))
        walls, cpus, shares = [], [], []
        for _ in range(a.repeats):
            w = generate_world(a.world, a.seed)
            t0, c0 = time.perf_counter(), time.process_time()
            res = run_trial(w, cfg)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
            shares.append(sum(res["planning_times_s"]) / walls[-1])
        if a.profile:
            pr = cProfile.Profile()
            pr.enable()
            run_trial(generate_world(a.world, a.seed), cfg)
            pr.disable()
            pstats.Stats(pr).sort_stats("tottime").print_stats(25)
    best = min(walls)
    print(json.dumps({k: res[k] for k in keys}))
    print(
        f"trial wall [s]: {' '.join(f'{x:.2f}' for x in walls)}  best {best:.2f}; cpu [s]: "
        f"{' '.join(f'{x:.2f}' for x in cpus)}; planning share {' '.join(f'{x:.2f}' for x in shares)}; "
        f"sim {res['sim_time_s']:.1f} s -> {res['sim_time_s'] / best:.1f} sim s per wall s"
    )


if __name__ == "__main__":
    main()
