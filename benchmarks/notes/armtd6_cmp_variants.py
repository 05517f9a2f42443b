"""Interleaved ArmtdPlanner variants on Random Obstacles scenes (time limit 5 s), per-stage means [ms].

    .venv/bin/python benchmarks/notes/armtd6_cmp_variants.py 10,30,50,90 '{"armtd5": {"stall_iters": 0, "stall_first": false, "shortcut": false}, "armtd6": {}}' 15
"""
import os, sys, json, time
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np, warp as wp
wp.config.quiet = True
from waitr_warp.armtd.model import ArmtdSettings, make_model
from waitr_warp.armtd.planner import ArmtdPlanner
from waitr_warp.armtd.run import run_trial
from waitr_warp.armtd.scene import random_scene
V = json.loads(sys.argv[2]); its = int(sys.argv[3]) if len(sys.argv) > 3 else 200
s = ArmtdSettings(time_limit=5.0); m = make_model(settings=s)
allt = {k: [] for k in V}; stages = {k: [] for k in V}; goals = {k: 0 for k in V}
for i in [int(x) for x in sys.argv[1].split(',')]:
    sc = random_scene(i, 0, m)
    for name, kw in V.items():
        rec = []
        r = run_trial(sc, settings=s, planner=ArmtdPlanner(sc.obstacles, settings=s, **kw), max_iterations=its, log=lambda it, res: rec.append(res.times))
        t = np.array([x['total'] for x in rec]); allt[name] += list(t); goals[name] += r['outcome'] == 'goal'
        st = "  ".join(f"{k} {1e3 * np.mean([x.get(k, 0.0) for x in rec]):5.1f}" for k in ("sets", "screen", "ipopt", "callbacks", "recheck"))
        stages[name] += rec
        print(f"{sc.name} {name:10s} {r['outcome']:15s} it {r['iterations']:3d} MST {1e3*t.mean():6.1f} med {1e3*np.median(t):6.1f}  {st}", flush=True)
for name in V:
    t = np.array(allt[name]); rec = stages[name]
    st = "  ".join(f"{k} {1e3 * np.mean([x.get(k, 0.0) for x in rec]):5.1f}" for k in ("sets", "screen", "ipopt", "callbacks", "recheck"))
    print(f"ALL {name:10s} goals {goals[name]} MST {1e3*t.mean():.1f} median {1e3*np.median(t):.1f} n {len(t)}  {st}")
