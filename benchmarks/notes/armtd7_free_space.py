"""Free-space ARMTD closed loop (no boxes): per joint the clipped minimiser of ||q(t_f;k) - q_des||^2 over
K^a (eq. 36-37; in free space this is the exact optimum of the separable cost), the SL waypoint and the goal
check of run.run_trial, path length from 1 ms samples; no joint-limit rows. Prints per lookahead the goals,
MNPD, NPD median/max, the share of path length moving away from the goal and the mean iterations, then
compares with a bench_armtd.py JSON (a run at the default 1 rad lookahead).

    .venv/bin/python benchmarks/notes/armtd7_free_space.py runs/armtd6_random100.json   # ~40 s
"""
import sys, json, math
import numpy as np
from waitr_warp.armtd.model import ArmtdSettings, make_model
from waitr_warp.armtd.scene import random_scene
from waitr_warp.planning.hlp import wrap_diff
s = ArmtdSettings(); tp, tf = s.t_plan, s.t_final
A, B = tp + (tf - tp) / 2, 0.5 * tp**2 + tp * (tf - tp) / 2  # q(t_f) = q0 + A v0 + B ka
def seg(q, v, ka, t_end, dt=1e-3):
    t = np.arange(0, t_end + 1e-12, dt)[:, None]
    v1, q1 = v + ka * tp, q + v * tp + 0.5 * ka * tp**2
    tb = np.clip(t - tp, 0, None); a = -v1 / (tf - tp)
    return np.where(t < tp, q + v * t + 0.5 * ka * t**2, q1 + v1 * tb + 0.5 * a * tb**2)
def trial(q0, goal, cont, step=1.0, norm="max", tol=math.pi / 30, maxit=200):
    q, v, L, back = q0.copy(), np.zeros_like(q0), 0.0, 0.0
    d0 = wrap_diff(goal - q0, cont); sgn = np.sign(d0)
    for it in range(maxit):
        d = wrap_diff(goal - q, cont)
        n = np.abs(d).max() if norm == "max" else np.linalg.norm(d)
        w = q + (d if n <= step else d * step / n)
        c, dk = s.ka_box(v)
        ka = np.clip((w - q - A * v) / B, c - dk, c + dk)
        done = np.abs(wrap_diff(q + A * v + B * ka - goal, cont)).max() <= tol
        Q = seg(q, v, ka, tf if done else tp)
        dq = np.diff(Q, axis=0)
        L += np.linalg.norm(dq, axis=1).sum()
        back += np.linalg.norm(np.where(dq * sgn < 0, dq, 0), axis=1).sum()  # motion away from the goal
        if done:
            return it + 1, L, back
        q, v = Q[-1], v + ka * tp
    return None, L, back
if __name__ == "__main__":
    m = make_model(settings=s); cont = ~np.isfinite(m.arm.lower)
    runs = json.load(open(sys.argv[1]))
    variants = [dict(step=x) for x in (0.1, 0.25, 0.35, 0.5, 0.75, 1.0, 2.0)] + [dict(step=1.0, norm="2")]
    goals = [i for i, r in enumerate(runs) if r["outcome"] == "goal"]
    out = {}
    for j, kw in enumerate(variants):
        rows = []
        for i in range(100):
            sc = random_scene(i, 0, m)
            dist = np.linalg.norm(wrap_diff(sc.goal - sc.start, cont))
            it, L, back = trial(sc.start, sc.goal, cont, **kw)
            rows.append((it, L / dist, back / L))
        out[j] = rows
        g = [r for r in rows if r[0]]
        print(f"{kw}: goals {len(g)}/100, MNPD {np.mean([r[1] for r in g]):.3f} (on armtd6's {len(goals)} goal scenes "
              f"{np.mean([rows[i][1] for i in goals]):.3f}), median NPD {np.median([r[1] for r in g]):.3f}, "
              f"max {np.max([r[1] for r in g]):.3f}, share of path moving away from the goal {np.mean([r[2] for r in g]):.3f}, "
              f"mean iterations {np.mean([r[0] for r in g]):.1f}", flush=True)
    j1 = [j for j, kw in enumerate(variants) if kw == dict(step=1.0)][0]
    real = np.array([runs[i]["normalized_path_distance"] for i in goals]); free = np.array([out[j1][i][1] for i in goals])
    same = np.abs(real - free) < 1e-3
    print(f"armtd6 goal trials: real MNPD {real.mean():.3f}; free-space (step 1) on the same scenes {free.mean():.3f}; "
          f"{same.sum()}/{len(goals)} trials equal the free-space NPD within 1e-3 (real MNPD on those {real[same].mean():.3f}, "
          f"on the other {(~same).sum()}: real {real[~same].mean():.3f} vs free {free[~same].mean():.3f}); "
          f"real NPD < free on {(real < free - 1e-3).sum()}")
