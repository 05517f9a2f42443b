"""Exact distance of the arm (MuJoCo cylinders) to the nearest boxes where an SL trial stalls.

    .venv/bin/python benchmarks/notes/armtd6_stall_gap.py 10,45,58 120   # scenes, iterations (time limit 5 s)
"""
import os, sys
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np, warp as wp, mujoco
wp.config.quiet = True
from waitr_warp.armtd.model import ArmtdSettings, make_model
from waitr_warp.armtd import run as R
from waitr_warp.armtd.scene import random_scene
inst = []
class PB(R.Playback):
    def __init__(self, *a, **k):
        super().__init__(*a, **k); inst.append(self)
R.Playback = PB
s = ArmtdSettings(time_limit=5.0); m = make_model(settings=s)
for i in [int(x) for x in sys.argv[1].split(',')]:
    sc = random_scene(i, 0, m); inst.clear()
    r = R.run_trial(sc, settings=s, max_iterations=int(sys.argv[2]))
    sim = inst[-1]; M_, D = sim.model, sim.data
    arm_geoms = [g for g in range(M_.ngeom) if (mujoco.mj_id2name(M_, mujoco.mjtObj.mjOBJ_GEOM, g) or '').endswith('_capsule')]
    best = []
    ft = np.zeros(6)
    for g in arm_geoms:
        for o in sim.obst:
            d = mujoco.mj_geomDistance(M_, D, g, o, 1.0, ft)
            best.append((d, mujoco.mj_id2name(M_, mujoco.mjtObj.mjOBJ_GEOM, g), mujoco.mj_id2name(M_, mujoco.mjtObj.mjOBJ_GEOM, o)))
    best.sort()
    print(sc.name, r['outcome'], r['iterations'], 'goal dist %.3f' % r['goal_distance_rad'], 'closest:', [(round(d*1000,1), a, b) for d, a, b in best[:3]], flush=True)
