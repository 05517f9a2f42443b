# Experiment for benchmarks/notes/error_factors.md (run from the repo root with .venv/bin/python):
# as factor_rows_at_k0.py, radii vs the dense affine error layer (dense_err): sup of the contact rows
# at k = 0 over the 40 intervals and the first plan, V_M 0.015, the authors' k range, the level start
# of scenarios/default.toml and a tilted one (joint 6 of the start + 0.2 rad).
# Usage: dense_rows_at_k0.py [nmono,...] (default 8,12,16) [--no-plan] [--time-limit S] (per plan
# iteration; default the scenario's t_plan).
import dataclasses, math, sys, time
import numpy as np
from waitr_warp.scenes.scenario import load_scenario
from waitr_warp.planning.planner import WaitrPlanner
from waitr_warp.reachability import reach as R
from waitr_warp.reachability.collision import build
from waitr_warp.sim.configs import tray_tilt
KA = (math.pi/32, math.pi/32, math.pi/72, math.pi/72, math.pi/72, math.pi/32, math.pi/72)
args = [a for a in sys.argv[1:] if not a.startswith("--")]
nmonos = [int(x) for x in args[0].split(",")] if args and "." not in args[0] else [8, 12, 16]
plan = "--no-plan" not in sys.argv
tl = float(sys.argv[sys.argv.index("--time-limit") + 1]) if "--time-limit" in sys.argv else None
w = load_scenario("scenarios/default.toml")
w.planner = dataclasses.replace(w.planner, k_range=KA)
for label, dq in (("level", 0.0), ("tilted", 0.2)):
    q0 = np.array(w.q_start, float); q0[5] += dq
    print(f"{label} start: tray tilt {math.degrees(tray_tilt(w.arm, q0)):.1f} deg", flush=True)
    for nm in nmonos:
        for dense in (False, "box", "er"):
            pl = WaitrPlanner(w, V_M=0.015, nmono=nm, dense_err=dense, time_limit=tl)
            z = np.zeros(7)
            R.reach_all(pl.m, pl.d, q0, z, z)
            build(pl.m, pl.d, pl.cd)
            v, _ = pl.recheck_con(np.zeros(7))
            names = np.array(R.CONSTRAINT_NAMES)[pl.all_con_rows % R.L.NCON]
            out = {n: round(float(v[names == n].max()), 3) for n in ("h_sep", "h_slip", "h_tip")}
            msg = ""
            if plan:
                t = time.perf_counter(); res = pl.plan(q0, z, z, w.q_goal); dt = time.perf_counter() - t
                msg = f"; first plan {res.status} ({dt:.1f} s) {(res.reason or '')[:70]}"
            print(f"  nmono {nm:2d} {'dense ' + dense if dense else 'radii'}: rows at k=0 {out}{msg}", flush=True)
