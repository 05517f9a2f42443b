"""Real-time factor of the closed loop on one core: the trial's loop and bare mj_step.

    python benchmarks/bench_closed_loop.py [--repeats 3] [--profile]

The same measurement as ``waitr bench --stages closed_loop`` (waitr_warp/bench/loop.py).
"""

from waitr_warp.bench.loop import main

if __name__ == "__main__":
    raise SystemExit(main())
