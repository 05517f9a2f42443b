"""Why ARMTD trials end without the goal, per trial, on scenes of our generator (held out from the
authors' 100): each trial's planning iterations are traced (goal distance, certified or not, the
failure's status) and every non-goal trial gets one cause.

    .venv/bin/python benchmarks/armtd_causes.py --seed 1 --style authors --scenes 67,68,77 \
        --protocol authors --hlp sl,rrt --json /tmp/causes.json
    .venv/bin/python benchmarks/armtd_causes.py --tally /tmp/causes.json      # the causes table again
    .venv/bin/python benchmarks/armtd_causes.py --search-only --scenes 64,67 --hlp-options max_time=150   # the RRT alone
    .venv/bin/python benchmarks/armtd_causes.py --contacts    # starts/goals in contact on the authors' 100 (no planning)

Causes (first match):

- ``refused``: the start is in contact for the set-up's volumes;
- ``goal in contact``: the goal itself is in contact (no plan can end there);
- ``safe stop: <status>``: ``max_failures`` consecutive plans failed; the last failure's status
  (``infeasible`` / ``timeout`` / ...);
- ``stalled: local minimum`` (iteration cap): plans keep being certified (< half of the last half's
  iterations fail) but the best goal distance [rad, max norm] did not improve by 0.01 rad in the last
  half of the trial: the HLP's waypoint is behind an obstacle;
- ``stalled: failing plans`` (iteration cap): as above with most of the last half's plans failing;
- ``slow progress`` (iteration cap): the goal distance was still improving in the last half.

Everything runs in this process (Warp CPU, OMP_NUM_THREADS=1); the scenes are
``scene.random_scene(i, seed, style=...)``.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import time
from collections import Counter

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

STALL_TOL = 0.01  # rad: an improvement of the best goal distance smaller than this is no progress


def classify(r: dict, trace: list) -> str:
    """The cause of a non-goal trial ``r`` (run_trial's result) from its per-iteration ``trace``
    [(goal distance [rad], certified, status)]; "" for a goal."""
    if r["outcome"] == "goal":
        return ""
    if r["outcome"] == "refused":
        return "refused"
    if r["outcome"] == "violation":
        return f"violation: {r['stop_reason'][:40]}"
    if r.get("goal_in_contact"):
        return "goal in contact"
    if r["outcome"] == "safe_stop":
        last = next((s for _, ok, s in reversed(trace) if not ok), "?")
        return f"safe stop: {last}"
    d = np.array([t[0] for t in trace])
    ok = np.array([t[1] for t in trace])
    half = len(d) // 2
    best_first, best_all = d[: half + 1].min(), d.min()
    if best_first - best_all < STALL_TOL:
        return "stalled: failing plans" if (~ok[half:]).mean() > 0.5 else "stalled: local minimum"
    return "slow progress"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="", help="comma-separated scene indices of --seed")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--style", default="authors", choices=("paper", "authors"))
    ap.add_argument("--protocol", default="authors", help="run.PROTOCOLS key (project, authors)")
    ap.add_argument("--hlp", default="sl", help="comma-separated HLPs run in turn per scene (sl, rrt)")
    ap.add_argument("--hlp-options", default=None, help="RRT options key=value,... (rrt only)")
    ap.add_argument("--set", default="", help="run_trial overrides key=value,... (e.g. sl_step=0.4,max_iterations=500)")
    ap.add_argument(
        "--time-limit",
        type=float,
        default=None,
        help="planning budget per iteration [s] (default the paper's t_plan 0.5 s); a large one keeps a loaded "
        "machine's timeouts out of the causes",
    )
    ap.add_argument("--json", default=None, help="append each trial's summary here (JSON lines)")
    ap.add_argument("--tally", default=None, help="print the causes table of a --json file and exit")
    ap.add_argument(
        "--search-only",
        action="store_true",
        help="only the RRT search of each scene (the authors' cube volume, the body; --hlp-options), no trial",
    )
    ap.add_argument(
        "--contacts",
        action="store_true",
        help="geometry only: the authors' 100 saved scenes' starts and goals in contact for 0.146 m cylinders and for "
        "the 0.073 m cube (with their body boxes), the bound they put on each set-up's goals",
    )
    a = ap.parse_args()
    if a.tally:
        return tally(a.tally)
    if a.contacts:
        return contacts()
    if a.search_only:
        return search_only(a)
    import warp as wp

    wp.config.quiet = True
    from waitr_warp.armtd import run as R
    from waitr_warp.armtd.model import ArmtdSettings
    from waitr_warp.armtd.scene import random_scene
    from waitr_warp.model.joint_space import wrap_diff

    if a.time_limit is not None:
        kw0 = {"settings": ArmtdSettings(time_limit=a.time_limit)}
    else:
        kw0 = {}
    if a.protocol not in R.PROTOCOLS:
        ap.error(f"--protocol = {a.protocol!r}: expected one of {', '.join(R.PROTOCOLS)}")
    kw = dict(R.PROTOCOLS[a.protocol], **kw0)
    for item in filter(None, a.set.split(",")):
        k, _, v = item.partition("=")
        try:
            kw[k] = ast.literal_eval(v)
        except (ValueError, SyntaxError):
            kw[k] = v
    trace: list = []
    goal = [None]

    class Traced(R.ArmtdPlanner):
        def plan(self, q0, qd0, waypoints, k_init=None):
            out = super().plan(q0, qd0, waypoints, k_init=k_init)
            cont = ~np.isfinite(self.m.arm.lower)
            dist = float(np.abs(wrap_diff(np.asarray(q0) - goal[0], cont)).max())
            trace.append((dist, bool(out[0].ok), out[0].status))
            return out

    R.ArmtdPlanner = Traced
    for i in [int(x) for x in a.scenes.split(",") if x]:
        s = random_scene(i, a.seed, style=a.style)
        for hlp in a.hlp.split(","):
            trace.clear()
            goal[0] = s.goal
            t0 = time.perf_counter()
            r = R.run_trial(s, hlp=hlp, hlp_options=a.hlp_options if hlp == "rrt" else None, **kw)
            cause = classify(r, trace)
            d = [t[0] for t in trace]
            row = {
                "scene": i,
                "seed": a.seed,
                "style": a.style,
                "protocol": a.protocol,
                "set": a.set,
                "time_limit": a.time_limit,
                "hlp": hlp,
                "n_obstacles": len(s.obstacles),
                "outcome": r["outcome"],
                "cause": cause,
                "iterations": r["iterations"],
                "failed_plans": int(sum(not t[1] for t in trace)),
                "goal_dist_start": d[0] if d else None,
                "goal_dist_min": min(d) if d else None,
                "goal_dist_end": r["goal_distance_rad"],
                "mst_ms": None if r["planning_time_s"]["mean"] is None else 1e3 * r["planning_time_s"]["mean"],
                "hlp_found": r["hlp_info"].get("found"),
                "hlp_time_s": r["hlp_info"].get("time_s"),
                "hlp_margin_used": r["hlp_info"].get("margin_used"),
                "hlp_not_searched": r["hlp_info"].get("not_searched"),
                "wall_s": time.perf_counter() - t0,
                "stop_reason": r["stop_reason"][:120],
            }
            print(
                f"seed {a.seed} scene {i:3d} ({row['n_obstacles']:2d} boxes) {hlp:3s}: {r['outcome']:15s} "
                f"it {r['iterations']:4d} "
                f"fail {row['failed_plans']:3d} d {row['goal_dist_start'] or 0:.2f}->{row['goal_dist_min'] or 0:.2f} "
                f"MST {row['mst_ms'] or 0:5.1f} ms wall {row['wall_s']:5.0f} s  {cause}",
                flush=True,
            )
            if a.json:
                with open(a.json, "a") as f:
                    f.write(json.dumps(row) + "\n")


def search_only(a):
    """The RRT search alone on each scene (cube volume 0.073 m, the body collidable): found, samples, time."""
    import warp as wp

    wp.config.quiet = True
    from waitr_warp.armtd.model import fetch_arm, make_model
    from waitr_warp.armtd.rrt import RrtOptions, RrtPlanner
    from waitr_warp.armtd.run import CUBE_CORE
    from waitr_warp.armtd.scene import AUTHORS_RADIUS, random_scene, with_body

    m = make_model(fetch_arm(CUBE_CORE))
    opt = RrtOptions.parse(a.hlp_options)
    for i in [int(x) for x in a.scenes.split(",") if x]:
        s = random_scene(i, a.seed, style=a.style)
        r = RrtPlanner(m, with_body(s.obstacles), opt, AUTHORS_RADIUS).plan(s.start, s.goal)
        print(f"seed {a.seed} scene {i}: " + ", ".join(f"{k} {v}" for k, v in r.items() if k != "path"), flush=True)


def contacts():
    """Starts and goals of the authors' 100 in contact, for the paper's 0.146 m cylinders (MuJoCo) and the
    authors' 0.073 m cube (geometry.cube_checks); a refused start's goal is not counted as accepted."""
    import warp as wp

    wp.config.quiet = True
    from waitr_warp.armtd import authors as A
    from waitr_warp.armtd.model import fetch_arm, load_volumes
    from waitr_warp.armtd.run import Playback
    from waitr_warp.armtd.scene import AUTHORS_RADIUS, load_scene

    for label, arm, cube in (("0.146 m cylinders", fetch_arm(0.146), 0.0), ("0.073 m cube", fetch_arm(AUTHORS_RADIUS), 0.073)):
        vols, pairs = load_volumes(arm)
        refused, goal_acc = [], []
        for name in A.names():
            s = load_scene(A.ROOT / f"{name}.toml")
            sim = Playback(arm, vols, pairs, s.obstacles, s.start, cube=cube)
            if [e for e in sim.events if e["kind"] in ("collision", "self_intersection")]:
                refused.append(name)
            elif sim.contacts_at(s.goal):
                goal_acc.append(name)
        n = len(A.names())
        acc = n - len(refused)
        print(f"{label}: {len(refused)} starts in contact (refused); of the {acc} accepted, {len(goal_acc)} goals in contact")
        print(f"    goals in contact: {', '.join(goal_acc)}")


def tally(path: str):
    rows = [json.loads(x) for x in open(path) if x.strip()]
    for hlp in sorted({(r["hlp"], r["protocol"], r["set"]) for r in rows}):
        rs = [r for r in rows if (r["hlp"], r["protocol"], r["set"]) == hlp]
        goals = sum(r["outcome"] == "goal" for r in rs)
        print(f"{hlp[0]} (protocol {hlp[1]}{', ' + hlp[2] if hlp[2] else ''}): {goals}/{len(rs)} goals")
        for c, n in Counter(r["cause"] for r in rs if r["cause"]).most_common():
            print(f"    {n:3d}  {c}: " + ", ".join(f"{r['seed']}/{r['scene']}" for r in rs if r["cause"] == c))


if __name__ == "__main__":
    main()
