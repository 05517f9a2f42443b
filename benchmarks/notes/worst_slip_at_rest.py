# Experiment for benchmarks/notes/error_factors.md (run from the repo root with .venv/bin/python).
"""Worst slip ratio |f_t|/(mu f_n) over the tracking-error box at rest (k = 0), nominal params."""
import math, numpy as np
from waitr_warp.model.robot import ExtendedArm, load_robot
from waitr_warp.reachability import reach
from waitr_warp.bench import tracked_state, LEVEL_TRAY_Q0
from waitr_warp.model.dynamics import passivity_rnea_batch
arm = ExtendedArm(load_robot())
p = arm.nominal
mu = arm.object.mu if hasattr(arm, "object") else 0.6
rng = np.random.default_rng(0)
for VM in (0.001, 0.015):
    m = reach.model_with(arm, V_M=VM)
    ep, ev = m.eps_p, m.eps_v
    q0 = np.array([-0.384, 1.583, -0.851, -1.069, -0.474, -1.483, -0.959])[None]
    z = np.zeros((1, 7))
    def ratio(x):
        e, ed = x[:, :7] * ep, x[:, 7:] * ev
        st = tracked_state(m, np.repeat(q0, len(x), 0), np.zeros_like(e), np.zeros_like(e), e, ed)
        _, w = passivity_rnea_batch(arm, p.mass, p.com, p.inertia, *st)
        return np.hypot(w[:, 0], w[:, 1]) / (mu * w[:, 2]), w
    best = -1
    X = rng.choice([-1.0, 1.0], size=(20000, 14))
    r, w = ratio(X)
    i = r.argmax(); best = r[i]; x = X[i].copy()
    for it in range(30):  # coordinate flips
        improved = False
        for j in range(14):
            y = x.copy(); y[j] = -y[j]
            ry, _ = ratio(y[None])
            if ry[0] > best: best, x, improved = ry[0], y, True
        if not improved: break
    r0, w0 = ratio(np.zeros((1, 14)))
    print(f"V_M {VM}: eps_p {ep:.4f} eps_v {ev:.4f} mu {mu}; at rest f = {w0[0,:3].round(3)}; worst |f_t|/(mu f_n) = {best:.3f} (vertex search)")
