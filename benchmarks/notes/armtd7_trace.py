"""Trace ARMTD+SL trials (default planner and lookahead): start/goal, wrapped and raw start-goal distance,
per-joint travelled vs net motion over the executed 1 ms states, and per iteration the wrapped error and
velocity.  .venv/bin/python benchmarks/notes/armtd7_trace.py 15,39,14"""
import os, sys, json
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np
import warp as wp
wp.config.quiet = True
from waitr_warp.armtd.model import ArmtdSettings, make_model
from waitr_warp.armtd.planner import ArmtdPlanner
from waitr_warp.armtd import run as R
from waitr_warp.armtd.scene import random_scene
from waitr_warp.planning.hlp import wrap_diff
m = make_model(settings=ArmtdSettings())
cont = ~np.isfinite(m.arm.lower)
print("cont", cont, "lower", m.arm.lower, "upper", m.arm.upper)
for i in [int(x) for x in sys.argv[1].split(",")]:
    s = random_scene(i, 0, m)
    Q = []
    orig = R.Playback.set
    def rec(self, q, qd, qdd):
        Q.append(np.array(q, float)); orig(self, q, qd, qdd)
    R.Playback.set = rec
    its = []
    class P(ArmtdPlanner):
        def plan(self, q0, qd0, w, k_init=None):
            r = super().plan(q0, qd0, w, k_init)
            its.append((q0.copy(), qd0.copy(), w.copy(), r[0].ok))
            return r
    pl = P(s.obstacles, device="cpu")
    res = R.run_trial(s, planner=pl)
    R.Playback.set = orig
    Q = np.array(Q)
    d = wrap_diff(s.goal - s.start, cont)
    seg = np.linalg.norm(np.diff(Q, axis=0), axis=1)
    perj = np.abs(np.diff(Q, axis=0)).sum(0)
    print(f"scene {i}: {res['outcome']} it {res['iterations']} npd {res['normalized_path_distance']}")
    print("  start", np.round(s.start, 3)); print("  goal ", np.round(s.goal, 3))
    print("  wrapped d", np.round(d, 3), "|d|", round(float(np.linalg.norm(d)), 3), " raw |g-s|", round(float(np.linalg.norm(s.goal - s.start)), 3))
    print("  per-joint travelled", np.round(perj, 3))
    print("  per-joint |net|    ", np.round(np.abs(Q[-1] - Q[0]), 3))
    print("  path", round(float(seg.sum()), 3), "L1-path", round(float(perj.sum()), 3))
    # per-iteration progress
    for k, (q0, qd0, w, ok) in enumerate(its):
        e = wrap_diff(s.goal - q0, cont)
        print(f"  it {k:3d} ok {int(ok)} |e| {np.linalg.norm(e):.3f} e {np.round(e,2)} qd {np.round(qd0,2)}")
    if len(sys.argv) > 2:  # save the executed states (every 1 ms) for coarser path-length samplings
        np.save(f"{sys.argv[2]}/Q_{i}.npy", Q)
