"""Why ARMTD trials on Random Obstacles end without the goal: per failed planning iteration, IPOPT's
status, the re-check's reason, whether the arm was at rest and whether k = 0 (hold / the centre of
K^a) or any of ``--samples`` random x passes the exact re-check (a feasible plan exists that IPOPT
missed), and the trial's progress towards the goal (stuck in a local minimum of the straight line).

    .venv/bin/python benchmarks/diag_armtd.py --scenes 10,13,22 [--samples 200] [--json OUT] [--time-limit 5]
        [--planner fixed_normals=False,fallback=False]   # ArmtdPlanner keywords (here: armtd4's planner)
"""

from __future__ import annotations

import argparse
import json
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--json", default=None)
    ap.add_argument("--time-limit", type=float, default=None, help="planning budget per iteration [s]")
    ap.add_argument("--planner", default="", help="ArmtdPlanner keyword overrides, key=value,...")
    a = ap.parse_args()
    import warp as wp

    wp.config.quiet = True
    from waitr_warp.armtd.model import ArmtdSettings, make_model
    from waitr_warp.armtd.planner import ArmtdPlanner
    from waitr_warp.armtd.run import run_trial
    from waitr_warp.armtd.scene import random_scene
    from waitr_warp.model.joint_space import wrap_diff

    kw = {}
    for item in filter(None, a.planner.split(",")):
        k, v = item.split("=")
        kw[k] = eval(v)  # noqa: S307 - a diagnostic's own command line
    settings = ArmtdSettings(time_limit=a.time_limit)
    m = make_model(settings=settings)
    rng = np.random.default_rng(0)
    out = []
    for i in (int(x) for x in a.scenes.split(",")):
        s = random_scene(i, a.seed, m)
        cont = ~np.isfinite(m.arm.lower)
        recs = []

        class P(ArmtdPlanner):
            def plan(self, q0, qd0, wp_, k_init=None):
                r = super().plan(q0, qd0, wp_, k_init)
                res = r[0]
                rec = {
                    "status": res.status,
                    "reason": res.reason[:90],
                    "ipopt": res.ipopt_status,
                    "rest": bool(np.abs(qd0).max() < 1e-9),
                    "goal_dist": float(np.abs(wrap_diff(s.goal - q0, cont)).max()),
                    "rounds": res.times.get("rounds"),
                    "n_active": res.n_active,
                    "fallback": bool(getattr(res, "fallback", False)),
                }
                if not res.ok:
                    ok0, why0 = self.recheck(0, np.zeros(len(q0)))
                    rec["k0_ok"], rec["k0_why"] = ok0, why0[:60]
                    X = rng.uniform(-1, 1, (a.samples, len(q0)))
                    oks = [self.recheck(0, x)[0] for x in X]
                    rec["samples_ok"] = int(sum(oks))
                rec["state"] = [np.asarray(q0).tolist(), np.asarray(qd0).tolist(), np.asarray(wp_).tolist()]
                recs.append(rec)
                return r

        pl = P(s.obstacles, settings=settings, **kw)
        r = run_trial(s, planner=pl)
        fails = [x for x in recs if x["status"] != "certified"]
        gd = [x["goal_dist"] for x in recs]
        print(
            f"{s.name} ({len(s.obstacles)} boxes): {r['outcome']} it {r['iterations']} fails {len(fails)} "
            f"fallbacks {sum(x['fallback'] for x in recs)} "
            f"goal dist start {gd[0]:.2f} min {min(gd):.2f} last {gd[-1]:.2f}",
            flush=True,
        )
        for j, x in enumerate(recs):
            if x["status"] != "certified":
                print(
                    f"   it {j + 1:3d} rest={x['rest']:d} {x['status']:10s} ipopt={x['ipopt'][:40]:40s} "
                    f"k0={x['k0_ok']:d} samples_ok={x['samples_ok']:3d} rounds={x['rounds']} rows={x['n_active']} "
                    f"gd={x['goal_dist']:.2f} | {x['reason'][:70]} | k0: {x['k0_why'][:50]}",
                    flush=True,
                )
        out.append({"scene": s.name, "outcome": r["outcome"], "iterations": r["iterations"], "recs": recs})
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
