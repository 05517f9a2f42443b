# Experiment for benchmarks/notes/error_factors.md (run from the repo root with .venv/bin/python).
import math, sys, dataclasses, numpy as np
from waitr_warp.scenes.scenario import load_scenario
from waitr_warp.planning.planner import WaitrPlanner
from waitr_warp.reachability import reach as R
KA = (math.pi/32, math.pi/32, math.pi/72, math.pi/72, math.pi/72, math.pi/32, math.pi/72)
w = load_scenario("scenarios/default.toml")
w.planner = dataclasses.replace(w.planner, k_range=KA)
for VM in (0.001, 0.015):
  for nm in (8, 16, 32):
    pl = WaitrPlanner(w, V_M=VM, nmono=nm)
    z = np.zeros(7)
    R.reach_all(pl.m, pl.d, w.q_start, z, z)
    from waitr_warp.reachability.collision import build
    build(pl.m, pl.d, pl.cd)
    v, _ = pl.recheck_con(np.zeros(7))
    rows = pl.all_con_rows
    names = np.array(R.CONSTRAINT_NAMES)[rows % R.L.NCON]
    out = {n: round(float(v[names == n].max()), 3) for n in ("h_sep", "h_slip", "h_tip") if (names == n).any()}
    res = pl.plan(w.q_start, z, z, w.q_goal)
    print(f"V_M {VM} nmono {nm}: rows at k=0 {out}; plan: {res.status} {res.reason[:80] if res.reason else ''}", flush=True)
