# Experiment for benchmarks/notes/error_factors.md (run from the repo root with .venv/bin/python):
# cost of rnea+constraints (one CPU thread, 40 intervals, the bench's moving start) of the radii path
# and the dense error layer, interleaved in one process so that a loaded machine hits every
# configuration alike. Usage: dense_cost.py [rounds] (default 15); prints median and p10 [ms].
import sys, time
import numpy as np
import warp as wp
wp.config.log_level = 30
from waitr_warp.reachability import reach as R
from waitr_warp.bench import BenchConfig
from waitr_warp.model.robot import ExtendedArm, load_robot
cfg = BenchConfig()
arm = ExtendedArm(load_robot())
m = R.make_model(arm, device="cpu")
confs = [("radii", 8, False), ("radii", 16, False), ("dense box", 8, "box"), ("dense er", 8, "er"), ("dense er", 10, "er"), ("dense er", 12, "er"),
         ("dense er", 16, "er")]
data = []
for name, nm, de in confs:
    d = R.make_data(m, 40, nm, dense_err=de)
    R.set_initial_state(m, d, cfg.q0, cfg.qd0, cfg.qdd0)
    R.trajectory(m, d); R.fk(m, d); R.rnea(m, d); R.constraints(m, d); wp.synchronize()
    data.append(d)
rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 15
times = [[] for _ in confs]
for _ in range(rounds):
    for c, d in enumerate(data):
        R.trajectory(m, d); R.fk(m, d)
        t = time.perf_counter(); R.rnea(m, d); R.constraints(m, d); wp.synchronize()
        times[c].append(1e3 * (time.perf_counter() - t))
base = np.median(times[0])
for (name, nm, _), ts in zip(confs, times):
    print(f"{name:9s} nmono {nm:2d}: median {np.median(ts):7.1f} ms  p10 {np.percentile(ts, 10):7.1f} ms  "
          f"({np.median(ts) / base:.2f}x radii nmono 8)")
