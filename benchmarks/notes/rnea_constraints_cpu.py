# CPU time of rnea+constraints, one world, 40 intervals, nmono 8 (for benchmarks/notes/nmono_e_removal.md).
# Run from the repo root: .venv/bin/python benchmarks/notes/rnea_constraints_cpu.py [calls] [dense_err]
# Prints the min and median over `calls` of thread CPU time and of wall time [ms] (Warp's CPU kernels run
# on the calling thread, so thread time excludes the other sessions' load on this shared box).
import sys
import time

import numpy as np
import warp as wp

wp.config.quiet = True
from waitr_warp.bench import LEVEL_TRAY_Q0  # noqa: E402
from waitr_warp.model.robot import ExtendedArm, load_robot  # noqa: E402
from waitr_warp.reachability import reach as R  # noqa: E402

calls = int(sys.argv[1]) if len(sys.argv) > 1 else 80
dense = sys.argv[2] if len(sys.argv) > 2 else ""
m = R.model_with(ExtendedArm(load_robot()), device="cpu")
d = R.make_data(m, n_t=40, nmono=8, dense_err=dense)
R.reach_all(m, d, np.array(LEVEL_TRAY_Q0), np.full(7, 0.1), np.full(7, 0.05))
R.reach(m, d, np.array(LEVEL_TRAY_Q0), np.full(7, 0.1), np.full(7, 0.05))
cpu, wall = [], []
for _ in range(calls):
    c0, w0 = time.thread_time(), time.perf_counter()
    R.rnea(m, d)
    R.constraints(m, d)
    wp.synchronize()
    cpu.append(time.thread_time() - c0)
    wall.append(time.perf_counter() - w0)
print(f"{R.__file__}: rnea+constraints dense_err={dense or 'off'} over {calls} calls: thread CPU min "
      f"{1e3 * min(cpu):.2f} ms median {1e3 * np.median(cpu):.2f} ms; wall min {1e3 * min(wall):.2f} ms "
      f"median {1e3 * np.median(wall):.2f} ms")
