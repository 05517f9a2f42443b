# Experiment for benchmarks/notes/error_factors.md (run from the repo root with .venv/bin/python):
# closed-loop trials (MuJoCo) of scenarios/default.toml, level and tilted start (joint 6 + 0.2 rad),
# V_M 0.015, the authors' k range, WAITR+SL with the dense error layer ("er", nmono 10) against the
# radii path (nmono 8). The planner option is not a TrialConfig field (study records stay as they
# are), so this script wraps the planner class that waitr_warp.trials.run builds.
# Usage: dense_trial.py [max_iterations] (default 20).
import dataclasses, functools, math, sys, time
import numpy as np
import warp as wp
wp.config.log_level = 30
from waitr_warp.trials import run as RUN
from waitr_warp.planning.planner import WaitrPlanner
from waitr_warp.trials.run import TrialConfig, run_trial
from waitr_warp.scenes.scenario import load_scenario
KA = (math.pi/32, math.pi/32, math.pi/72, math.pi/72, math.pi/72, math.pi/32, math.pi/72)
it = int(sys.argv[1]) if len(sys.argv) > 1 else 20
for label, dq in (("level", 0.0), ("tilted", 0.2)):
    for name, nm, de in (("radii", 8, False), ("dense er", 10, "er")):
        w = load_scenario("scenarios/default.toml")
        w.planner = dataclasses.replace(w.planner, k_range=KA)
        q0 = np.array(w.q_start, float); q0[5] += dq
        w = dataclasses.replace(w, q_start=q0) if dataclasses.is_dataclass(w) else w
        RUN.WaitrPlanner = functools.partial(WaitrPlanner, dense_err=de)
        t = time.perf_counter()
        r = run_trial(w, TrialConfig(V_M=0.015, nmono=nm, max_iterations=it))
        keys = ("outcome", "iterations", "braking_iterations", "violations", "max_slip_m", "max_tilt_rad",
                "goal_distance_rad", "sim_time_s")
        print(f"{label} {name} nmono {nm}: " + ", ".join(f"{k} {r.get(k)}" for k in keys if k in r)
              + f" ({time.perf_counter() - t:.0f} s)", flush=True)
RUN.WaitrPlanner = WaitrPlanner
