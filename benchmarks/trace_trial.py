"""Trace one trial of a random study world: every iteration's planned configuration, waypoint,
path position and plan status, plus the trial result and the HLP's record (stall recoveries).

    .venv/bin/python benchmarks/trace_trial.py 11 --hlp graph --planner waitr --out /tmp/trace_011.json

World INDEX of seed SEED (``waitr study --random N --seed SEED`` names it random_SEED_INDEX), the
authors' protocol (as ``waitr study``: ``run_trial`` with the default TrialConfig of the method).
Rows: q (the planned configuration the iteration plans from) [rad], wp (the waypoint) [rad],
s / d (arc length of the nearest path point and the distance to it [rad]; graph HLP only),
status, reason, k, t (planning time [s]), cost. docs/goals_gb_hlp.md was made with it.
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def trace(index: int, seed: int = 0, hlp: str = "graph", planner: str = "waitr") -> dict:
    import warp as wp

    wp.config.quiet = True
    from waitr_warp.scenes.worlds import generate_world
    from waitr_warp.trials import run

    rows, made = [], {}
    make = run.make_hlp

    def logged_hlp(kind, world, **kw):
        h = make(kind, world, **kw)
        inner = h.waypoint

        def waypoint(q_now, q_goal):
            w = inner(q_now, q_goal)
            r = {"q": np.asarray(q_now).tolist(), "wp": np.asarray(w).tolist()}
            if getattr(h, "path", None) is not None:
                r["s"], r["d"] = h.project(q_now)
            rows.append(r)
            return w

        h.waypoint = waypoint
        made["hlp"] = h
        return h

    def log(it, res):
        rows[-1].update(
            status=res.status,
            reason=res.reason,
            t=res.times.get("total", 0.0),
            cost=res.cost,
            k=None if res.k is None else np.asarray(res.k).tolist(),
        )

    run.make_hlp = logged_hlp
    try:
        result = run.run_trial(generate_world(index, seed), run.TrialConfig(planner=planner, hlp=hlp), log=log)
    finally:
        run.make_hlp = make
    h = made.get("hlp")
    return {
        "result": result,
        "rows": rows,
        "info": getattr(h, "info", {}),
        "replans": getattr(h, "replans", []),
        "path": None if getattr(h, "path", None) is None else h.path.tolist(),
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("index", type=int)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hlp", choices=("sl", "graph"), default="graph")
    ap.add_argument("--planner", choices=("waitr", "armour"), default="waitr")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    out = trace(a.index, a.seed, a.hlp, a.planner)
    with open(a.out, "w") as f:
        json.dump(out, f)
    r = out["result"]
    print(a.index, r["outcome"], r["iterations"], r["stop_reason"], f"{r['wall_time_s']:.1f} s")


if __name__ == "__main__":
    main()
