"""Per-trial normalized path distance (NPD) from bench_armtd.py JSON records: per variant the goals,
crashes, stops, caps, MST, MNPD (mean over goal trials, Table I), the NPD quartiles and the mean
iterations of goal trials; the MNPD over the scenes every variant completes; outcome changes per scene.

    .venv/bin/python benchmarks/notes/armtd7_npd.py runs/armtd7_random100_sl.json [more.json ...]
"""

import json
import sys
from collections import defaultdict

import numpy as np

recs = [r for p in sys.argv[1:] for r in json.load(open(p))]
by = defaultdict(dict)
for r in recs:
    by[r.get("variant") or "default"][r["world"]] = r
common = set.intersection(*[{w for w, r in d.items() if r["outcome"] == "goal"} for d in by.values()])
print(f"{'variant':10s} {'goals':>6s} {'crash':>6s} {'stops':>6s} {'caps':>5s} {'MST ms':>7s} {'MNPD':>6s} "
      f"{'q25':>6s} {'median':>6s} {'q75':>6s} {'max':>6s} {'it(goal)':>8s} {'MNPD common':>12s}")
for v, d in by.items():
    rs = list(d.values())
    g = [r for r in rs if r["outcome"] == "goal"]
    npd = np.array([r["normalized_path_distance"] for r in g])
    t = [x for r in rs for x in r["planning_times_s"]]
    q = np.percentile(npd, [25, 50, 75])
    print(f"{v:10s} {len(g):6d} {sum(r['crashed'] for r in rs):6d} {sum(r['outcome'] == 'safe_stop' for r in rs):6d} "
          f"{sum(r['outcome'] == 'iteration_limit' for r in rs):5d} {1e3 * np.mean(t):7.1f} {npd.mean():6.3f} "
          f"{q[0]:6.3f} {q[1]:6.3f} {q[2]:6.3f} {npd.max():6.3f} {np.mean([r['iterations'] for r in g]):8.1f} "
          f"{np.mean([d[w]['normalized_path_distance'] for w in common]):12.3f}")
print(f"common goal scenes: {len(common)}")
worlds = sorted(set.union(*[set(d) for d in by.values()]))
vs = list(by)
for w in worlds:
    o = [by[v][w]["outcome"] if w in by[v] else "-" for v in vs]
    if len(set(o)) > 1:
        print(f"  {w}: " + ", ".join(f"{v} {x}" for v, x in zip(vs, o)))
