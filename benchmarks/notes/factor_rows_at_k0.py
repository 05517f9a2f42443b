# Experiment for benchmarks/notes/error_factors.md (run from the repo root with .venv/bin/python):
# sup of the contact rows at k = 0 and the first plan, V_M 0.015, the authors' k range, level start
# of scenarios/default.toml and a tilted one (joint 6 of the start + 0.2 rad), radii vs error factors.
import dataclasses, math, sys, time
import numpy as np
from waitr_warp.scenes.scenario import load_scenario
from waitr_warp.planning.planner import WaitrPlanner
from waitr_warp.reachability import reach as R
from waitr_warp.reachability.collision import build
from waitr_warp.sim.configs import tray_tilt
KA = (math.pi/32, math.pi/32, math.pi/72, math.pi/72, math.pi/72, math.pi/32, math.pi/72)
w = load_scenario("scenarios/default.toml")
w.planner = dataclasses.replace(w.planner, k_range=KA)
combos = [(8, 0), (16, 0), (8, 28), (8, 56), (16, 28), (16, 56)]
for label, dq in (("level", 0.0), ("tilted", 0.2)):
    q0 = np.array(w.q_start, float); q0[5] += dq
    print(f"{label} start: tray tilt {math.degrees(tray_tilt(w.arm, q0)):.1f} deg", flush=True)
    for nm, ne in combos:
        pl = WaitrPlanner(w, V_M=0.015, nmono=nm, nmono_e=ne)
        z = np.zeros(7)
        R.reach_all(pl.m, pl.d, q0, z, z)
        build(pl.m, pl.d, pl.cd)
        v, _ = pl.recheck_con(np.zeros(7))
        names = np.array(R.CONSTRAINT_NAMES)[pl.all_con_rows % R.L.NCON]
        out = {n: round(float(v[names == n].max()), 3) for n in ("h_sep", "h_slip", "h_tip")}
        t = time.perf_counter(); res = pl.plan(q0, z, z, w.q_goal); dt = time.perf_counter() - t
        print(f"  nmono {nm:2d} nmono_e {ne:2d}: rows at k=0 {out}; first plan {res.status} ({dt:.1f} s) "
              f"{(res.reason or '')[:70]}", flush=True)
