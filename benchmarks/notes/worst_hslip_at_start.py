# Experiment for benchmarks/notes/error_factors.md (run from the repo root with .venv/bin/python):
# worst h_slip over the (e, e_dot) box at rest (k = 0), nominal parameters, vertex search, at the
# start of scenarios/default.toml (dq 0) and the tilted one (joint 6 + 0.2 rad), V_M 0.015.
import dataclasses, math, numpy as np
from waitr_warp.scenes.scenario import load_scenario
from waitr_warp.planning.planner import WaitrPlanner
from waitr_warp.bench import tracked_state
from waitr_warp.model.dynamics import passivity_rnea_batch, contact_constraints
w = load_scenario("scenarios/default.toml")
arm = w.arm
pl = WaitrPlanner(w, V_M=0.015, nmono=8)
m = pl.m
p = arm.nominal
rng = np.random.default_rng(0)
for dq in (0.0, 0.2):
    q0 = np.array(w.q_start, float); q0[5] += dq
    def hs(x):
        e, ed = x[:, :7] * m.eps_p, x[:, 7:] * m.eps_v
        st = tracked_state(m, np.repeat(q0[None], len(x), 0), np.zeros_like(e), np.zeros_like(e), e, ed)
        _, wr = passivity_rnea_batch(arm, p.mass, p.com, p.inertia, *st)
        return contact_constraints(wr, arm.obj.mu, arm.obj.contact_radius)[:, 1]
    X = rng.choice([-1.0, 1.0], size=(20000, 14)); h = hs(X); i = h.argmax(); best = h[i]; x = X[i].copy()
    for it in range(30):
        imp = False
        for j in range(14):
            y = x.copy(); y[j] = -y[j]; hy = hs(y[None])[0]
            if hy > best: best, x, imp = hy, y, True
        if not imp: break
    print(f"dq {dq}: eps_p {m.eps_p:.4f} eps_v {m.eps_v:.4f}: worst h_slip (nominal params, at rest, vertex search) {best:.3f}; at e=0 {hs(np.zeros((1,14)))[0]:.3f}")
