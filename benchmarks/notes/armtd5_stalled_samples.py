# Stalled iteration-cap trials: at iteration 150 (state from diag_armtd.py JSON), IPOPT vs 300 random x that pass the re-check.
# .venv/bin/python benchmarks/notes/armtd5_stalled_samples.py 10,26,45,58,62   (needs runs/diag32_armtd4.json)
import json, sys, numpy as np, warp as wp
wp.config.quiet = True
from waitr_warp.armtd.model import ArmtdSettings, make_model
from waitr_warp.armtd.planner import ArmtdPlanner, _NLP
from waitr_warp.armtd.trajectory import final_affine
from waitr_warp.armtd.scene import random_scene
D = {t['scene']: t for t in json.load(open('runs/diag32_armtd4.json'))}
m = make_model(settings=ArmtdSettings())
rng = np.random.default_rng(1)
for sc in [int(a) for a in sys.argv[1].split(',')]:
    s = random_scene(sc, 0, m)
    rec = D[s.name]['recs'][150]
    q0, qd0, w = (np.array(a) for a in rec['state'])
    pl = ArmtdPlanner(s.obstacles, settings=ArmtdSettings(time_limit=5))
    pl.warmup(q0)
    r = pl.plan(q0, qd0, w)[0]
    d = pl.d
    f0, f1 = final_affine(d.q0[0], d.qd0[0], d.ca[0], d.dka[0], 0.5, 1.0)
    cost = lambda x: float(np.sum((f0 + f1 * x - w) ** 2))
    X = rng.uniform(-1, 1, (300, 7))
    ok = [x for x in X if pl.recheck(0, x)[0]]
    cs = sorted(cost(x) for x in ok)
    print(s.name, 'rest', rec['rest'], 'ipopt', r.status, r.ipopt_status[:30], 'cost', None if r.k is None else round(cost(r.k), 4),
          'hold cost', round(cost(np.zeros(7)), 4), 'feasible samples', len(ok), 'best sampled', cs[:3], flush=True)
