"""Per-stage time of ARMTD iterations on authors-style scenes with and without their four fixed
obstacles (floor, base, tower, head), links of 0.073 m, our SL rules: armtd9.

    .venv/bin/python benchmarks/notes/armtd9_fixed_obstacles.py 0,11,35
"""
import sys, numpy as np, copy
import warp as wp
wp.config.quiet = True
from waitr_warp.armtd.model import ArmtdSettings, fetch_arm
from waitr_warp.armtd.planner import ArmtdPlanner
from waitr_warp.armtd.run import run_trial
from waitr_warp.armtd.scene import random_scene
arm = fetch_arm(0.073)
st = ArmtdSettings()
for i in [int(x) for x in sys.argv[1].split(",")]:
    s = random_scene(i, 0, style="authors")
    for lab, obs in (("all", s.obstacles), ("nofixed", s.obstacles[:-4])):
        sc = copy.copy(s); sc.obstacles = obs
        rec = []
        r = run_trial(sc, settings=st, planner=ArmtdPlanner(obs, arm=arm, settings=st), log=lambda it, res: rec.append(res.times))
        keys = ("sets", "screen", "ipopt", "callbacks", "recheck", "total")
        print(i, lab, r["outcome"], r["iterations"], " ".join(f"{k} {1e3*np.mean([t.get(k,0) for t in rec]):.1f}" for k in keys), flush=True)
