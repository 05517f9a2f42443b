# Experiment for benchmarks/notes/error_factors.md (run from the repo root with .venv/bin/python):
# wrench width / sampled spread (waitr_warp.bench.wrench_tightness), V_M 0.015, the authors' k range,
# radii vs the dense error layer; sample: the tracking-error set sampled (box: (e, e_dot); er: (e, r)).
import math, numpy as np
import warp as wp
wp.config.log_level = 30
from waitr_warp.bench import wrench_tightness, WRENCH_NAMES
KA = np.array((math.pi/32, math.pi/32, math.pi/72, math.pi/72, math.pi/72, math.pi/32, math.pi/72))
for nm, de, smp in ((8, False, "box"), (8, "box", "box"), (8, False, "er"), (8, "er", "er"), (10, "er", "er"), (16, False, "er"), (16, "er", "er")):
    r = wrench_tightness(V_M=0.015, k_range=KA, nmono=nm, dense_err=de, sample=smp)
    print(f"| nmono {nm}, {de or 'radii'}, sample {smp} | " + " | ".join(f"{r['ratio'][n]:.2f}" for n in WRENCH_NAMES) + f" | {r['outside']} |", flush=True)
