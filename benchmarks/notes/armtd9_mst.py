"""Mean solve time per iteration of three ARMTD set-ups, interleaved scene by scene in one process (so
that a drift of this machine's speed falls on all three alike): armtd9.

    paper      our scenes (--scene-style paper), links of radius 0.146 m, our SL rules, 200 iterations
    auth_r073  the authors' scene rules, links of 0.073 m, our SL rules, 200 iterations
    auth_full  the authors' scene rules and their whole protocol (bench_armtd.py --authors)

    .venv/bin/python benchmarks/notes/armtd9_mst.py 0,1,10,11,...   # scene indices of seed 0
"""
import os, sys, time
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np, warp as wp
wp.config.quiet = True
from waitr_warp.armtd.model import ArmtdSettings, fetch_arm, make_model
from waitr_warp.armtd.planner import ArmtdPlanner
from waitr_warp.armtd.run import AUTHORS, SL_STEP, run_trial
from waitr_warp.armtd.scene import random_scene

s = ArmtdSettings(); m = make_model(settings=s); thin = fetch_arm(AUTHORS["link_radius"])
full = dict(sl_step=AUTHORS["sl_step"], sl_norm=AUTHORS["sl_norm"], goal_rule=AUTHORS["goal_rule"],
            max_iterations=AUTHORS["max_iterations"])
CFG = {"paper": ("paper", None, dict(sl_step=SL_STEP)), "auth_r073": ("authors", thin, dict(sl_step=SL_STEP)),
       "auth_full": ("authors", thin, full)}
KEYS = ("sets", "screen", "ipopt", "callbacks", "recheck", "total")
rec = {k: [] for k in CFG}; goals = {k: 0 for k in CFG}; n = 0; t0 = time.perf_counter()
for i in [int(x) for x in sys.argv[1].split(",")]:
    n += 1
    for name, (style, arm, kw) in CFG.items():
        sc = random_scene(i, 0, m, style)
        r0 = len(rec[name])
        r = run_trial(sc, settings=s, planner=ArmtdPlanner(sc.obstacles, arm=arm, settings=s),
                      log=lambda it, res, name=name: rec[name].append(res.times), **kw)
        goals[name] += r["outcome"] == "goal"
        t = np.array([x["total"] for x in rec[name][r0:]])
        print(f"{sc.name:14s} {name:10s} {r['outcome']:15s} it {r['iterations']:4d} MST {1e3 * t.mean():6.1f} ms", flush=True)
print(f"\n{n} scenes of seed 0, interleaved, Warp cpu, one process, {time.perf_counter() - t0:.0f} s; per-stage mean per iteration [ms]")
print(f"{'':10s}{'goals':>7s}" + "".join(f"{k:>10s}" for k in KEYS) + f"{'iterations':>12s}{'vs paper':>10s}")
base = np.mean([x["total"] for x in rec["paper"]])
for name in CFG:
    tot = np.mean([x["total"] for x in rec[name]])
    print(f"{name:10s}{goals[name]:7d}" + "".join(f"{1e3 * np.mean([x.get(k, 0.0) for x in rec[name]]):10.1f}" for k in KEYS)
          + f"{len(rec[name]):12d}{tot / base:9.2f}x")
