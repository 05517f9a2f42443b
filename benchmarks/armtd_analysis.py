"""ARMTD analyses behind the figures of docs/armtd.md (Random Obstacles scenes of seed 0, Warp cpu, one
process). Run from the repository root; each subcommand prints one table or trace:

    .venv/bin/python benchmarks/armtd_analysis.py stall-gap 10,45,58 --iterations 120
        armtd6 section 2: exact distance (MuJoCo cylinders) of the arm to the nearest boxes where an SL trial
        stalls (5 s budget per plan so that time cannot matter)
    .venv/bin/python benchmarks/armtd_analysis.py trace 15,39,14 [--save DIR]
        armtd7 section 2: per-joint travelled vs net motion and per-iteration error of ARMTD+SL trials
    .venv/bin/python benchmarks/armtd_analysis.py free-space runs/armtd6_random100.json
        armtd7 section 2: the free-space model of the loop per lookahead (goals, MNPD, NPD median/max, share of
        path moving away, mean iterations), compared with a bench_armtd.py JSON at the default 1 rad lookahead
        (make it with `.venv/bin/python benchmarks/bench_armtd.py --json runs/armtd6_random100.json`)
    .venv/bin/python benchmarks/armtd_analysis.py npd runs/armtd7_random100_sl.json [more.json ...]
        armtd7 section 3: per variant goals, crashes, stops, caps, MST, MNPD, NPD quartiles (bench_armtd.py JSON)
    .venv/bin/python benchmarks/armtd_analysis.py tally runs/armtd_authors_a.json runs/armtd_authors_b.json ...
        armtd8/armtd9: one table row from bench_armtd.py JSON files (union by scene)
    .venv/bin/python benchmarks/armtd_analysis.py fixed-obstacles 0,11,35
        armtd9 section 2: per-stage time on authors-style scenes with and without their four fixed obstacles
    .venv/bin/python benchmarks/armtd_analysis.py mst 0,2,4,...
        armtd9 section 3: MST of the three set-ups (paper, auth_r073, auth_full) interleaved scene by scene

Until 0e8deb0354 these were the scripts benchmarks/notes/{armtd6_stall_gap, armtd7_trace, armtd7_free_space,
armtd7_npd, armtd8_agg, armtd9_fixed_obstacles, armtd9_mst}.py.
"""

import argparse
import copy
import json
import math
import os
import time
from collections import defaultdict

os.environ.setdefault("OMP_NUM_THREADS", "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import warp as wp  # noqa: E402

wp.config.quiet = True

from waitr_warp.armtd import run as R  # noqa: E402
from waitr_warp.armtd.model import ArmtdSettings, fetch_arm, make_model  # noqa: E402
from waitr_warp.armtd.planner import ArmtdPlanner  # noqa: E402
from waitr_warp.armtd.run import AUTHORS, SL_STEP, run_trial  # noqa: E402
from waitr_warp.armtd.scene import random_scene  # noqa: E402
from waitr_warp.planning.hlp import wrap_diff  # noqa: E402

STAGES = ("sets", "screen", "ipopt", "callbacks", "recheck", "total")


def _ints(s):
    return [int(x) for x in s.split(",")]


def stall_gap(args):
    """Exact distance of the arm (MuJoCo cylinders) to the nearest boxes after N iterations of an SL trial."""
    inst = []
    orig = R.Playback

    class PB(orig):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            inst.append(self)

    s = ArmtdSettings(time_limit=5.0)
    m = make_model(settings=s)
    R.Playback = PB
    try:
        for i in _ints(args.scenes):
            sc = random_scene(i, 0, m)
            inst.clear()
            r = R.run_trial(sc, settings=s, max_iterations=args.iterations)
            sim = inst[-1]
            M_, D = sim.model, sim.data
            name = lambda g: mujoco.mj_id2name(M_, mujoco.mjtObj.mjOBJ_GEOM, g)  # noqa: E731
            arm_geoms = [g for g in range(M_.ngeom) if (name(g) or "").endswith("_capsule")]
            best, ft = [], np.zeros(6)
            for g in arm_geoms:
                for o in sim.obst:
                    best.append((mujoco.mj_geomDistance(M_, D, g, o, 1.0, ft), name(g), name(o)))
            best.sort()
            print(
                sc.name,
                r["outcome"],
                r["iterations"],
                "goal dist %.3f" % r["goal_distance_rad"],
                "closest:",
                [(round(d * 1000, 1), a, b) for d, a, b in best[:3]],
                flush=True,
            )
    finally:
        R.Playback = orig


def trace(args):
    """Start/goal, wrapped and raw start-goal distance, per-joint travelled vs net motion over the executed 1 ms
    states, and per iteration the wrapped error and velocity (default planner and lookahead)."""
    m = make_model(settings=ArmtdSettings())
    cont = ~np.isfinite(m.arm.lower)
    print("cont", cont, "lower", m.arm.lower, "upper", m.arm.upper)
    orig = R.Playback.set
    for i in _ints(args.scenes):
        s = random_scene(i, 0, m)
        Q, its = [], []

        def rec(self, q, qd, qdd):
            Q.append(np.array(q, float))
            orig(self, q, qd, qdd)

        class P(ArmtdPlanner):
            def plan(self, q0, qd0, w, k_init=None):
                r = super().plan(q0, qd0, w, k_init)
                its.append((q0.copy(), qd0.copy(), w.copy(), r[0].ok))
                return r

        R.Playback.set = rec
        try:
            res = R.run_trial(s, planner=P(s.obstacles, device="cpu"))
        finally:
            R.Playback.set = orig
        Q = np.array(Q)
        d = wrap_diff(s.goal - s.start, cont)
        seg = np.linalg.norm(np.diff(Q, axis=0), axis=1)
        perj = np.abs(np.diff(Q, axis=0)).sum(0)
        print(f"scene {i}: {res['outcome']} it {res['iterations']} npd {res['normalized_path_distance']}")
        print("  start", np.round(s.start, 3))
        print("  goal ", np.round(s.goal, 3))
        print(
            "  wrapped d",
            np.round(d, 3),
            "|d|",
            round(float(np.linalg.norm(d)), 3),
            " raw |g-s|",
            round(float(np.linalg.norm(s.goal - s.start)), 3),
        )
        print("  per-joint travelled", np.round(perj, 3))
        print("  per-joint |net|    ", np.round(np.abs(Q[-1] - Q[0]), 3))
        print("  path", round(float(seg.sum()), 3), "L1-path", round(float(perj.sum()), 3))
        for k, (q0, qd0, w, ok) in enumerate(its):
            e = wrap_diff(s.goal - q0, cont)
            print(f"  it {k:3d} ok {int(ok)} |e| {np.linalg.norm(e):.3f} e {np.round(e, 2)} qd {np.round(qd0, 2)}")
        if args.save:  # the executed states (every 1 ms), for coarser path-length samplings
            np.save(f"{args.save}/Q_{i}.npy", Q)


def free_space(args):
    """Free-space ARMTD loop (no boxes, no joint-limit rows): per joint the clipped minimiser of
    ||q(t_f;k) - q_des||^2 over K^a (eq. 36-37; the exact optimum of the separable cost in free space), the SL
    waypoint and goal check of run.run_trial, path length from 1 ms samples."""
    s = ArmtdSettings()
    tp, tf = s.t_plan, s.t_final
    A, B = tp + (tf - tp) / 2, 0.5 * tp**2 + tp * (tf - tp) / 2  # q(t_f) = q0 + A v0 + B ka

    def seg(q, v, ka, t_end, dt=1e-3):
        t = np.arange(0, t_end + 1e-12, dt)[:, None]
        v1, q1 = v + ka * tp, q + v * tp + 0.5 * ka * tp**2
        tb = np.clip(t - tp, 0, None)
        a = -v1 / (tf - tp)
        return np.where(t < tp, q + v * t + 0.5 * ka * t**2, q1 + v1 * tb + 0.5 * a * tb**2)

    def trial(q0, goal, cont, step=1.0, norm="max", tol=math.pi / 30, maxit=200):
        q, v, L, back = q0.copy(), np.zeros_like(q0), 0.0, 0.0
        sgn = np.sign(wrap_diff(goal - q0, cont))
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

    m = make_model(settings=s)
    cont = ~np.isfinite(m.arm.lower)
    runs = json.load(open(args.json))
    variants = [dict(step=x) for x in (0.1, 0.25, 0.35, 0.5, 0.75, 1.0, 2.0)] + [dict(step=1.0, norm="2")]
    goals = [i for i, r in enumerate(runs) if r["outcome"] == "goal"]
    out = {}
    for j, kw in enumerate(variants):
        rows = []
        for i in range(args.n):
            sc = random_scene(i, 0, m)
            dist = np.linalg.norm(wrap_diff(sc.goal - sc.start, cont))
            it, L, back = trial(sc.start, sc.goal, cont, **kw)
            rows.append((it, L / dist, back / L))
        out[j] = rows
        g = [r for r in rows if r[0]]
        on = [rows[i][1] for i in goals if i < len(rows)]
        print(
            f"{kw}: goals {len(g)}/{args.n}, MNPD {np.mean([r[1] for r in g]):.3f} (on the JSON's {len(on)} goal "
            f"scenes {np.mean(on):.3f}), median NPD {np.median([r[1] for r in g]):.3f}, "
            f"max {np.max([r[1] for r in g]):.3f}, share of path moving away from the goal "
            f"{np.mean([r[2] for r in g]):.3f}, mean iterations {np.mean([r[0] for r in g]):.1f}",
            flush=True,
        )
    j1 = [j for j, kw in enumerate(variants) if kw == dict(step=1.0)][0]
    goals = [i for i in goals if i < args.n]
    real = np.array([runs[i]["normalized_path_distance"] for i in goals])
    free = np.array([out[j1][i][1] for i in goals])
    same = np.abs(real - free) < 1e-3
    print(
        f"JSON goal trials: real MNPD {real.mean():.3f}; free-space (step 1) on the same scenes {free.mean():.3f}; "
        f"{same.sum()}/{len(goals)} trials equal the free-space NPD within 1e-3 (real MNPD on those "
        f"{real[same].mean():.3f}, on the other {(~same).sum()}: real {real[~same].mean():.3f} vs free "
        f"{free[~same].mean():.3f}); real NPD < free on {(real < free - 1e-3).sum()}"
    )


def npd(args):
    """Per variant: goals, crashes, stops, caps, MST, MNPD (mean over goal trials, Table I), the NPD quartiles,
    the mean iterations of goal trials, the MNPD over the scenes every variant completes; outcome changes."""
    recs = [r for p in args.json for r in json.load(open(p))]
    by = defaultdict(dict)
    for r in recs:
        by[r.get("variant") or "default"][r["world"]] = r
    common = set.intersection(*[{w for w, r in d.items() if r["outcome"] == "goal"} for d in by.values()])
    print(
        f"{'variant':10s} {'goals':>6s} {'crash':>6s} {'stops':>6s} {'caps':>5s} {'MST ms':>7s} {'MNPD':>6s} "
        f"{'q25':>6s} {'median':>6s} {'q75':>6s} {'max':>6s} {'it(goal)':>8s} {'MNPD common':>12s}"
    )
    for v, d in by.items():
        rs = list(d.values())
        g = [r for r in rs if r["outcome"] == "goal"]
        x = np.array([r["normalized_path_distance"] for r in g])
        t = [y for r in rs for y in r["planning_times_s"]]
        q = np.percentile(x, [25, 50, 75])
        print(
            f"{v:10s} {len(g):6d} {sum(r['crashed'] for r in rs):6d} {sum(r['outcome'] == 'safe_stop' for r in rs):6d} "
            f"{sum(r['outcome'] == 'iteration_limit' for r in rs):5d} {1e3 * np.mean(t):7.1f} {x.mean():6.3f} "
            f"{q[0]:6.3f} {q[1]:6.3f} {q[2]:6.3f} {x.max():6.3f} {np.mean([r['iterations'] for r in g]):8.1f} "
            f"{np.mean([d[w]['normalized_path_distance'] for w in common]):12.3f}"
        )
    print(f"common goal scenes: {len(common)}")
    vs = list(by)
    for w in sorted(set.union(*[set(d) for d in by.values()])):
        o = [by[v][w]["outcome"] if w in by[v] else "-" for v in vs]
        if len(set(o)) > 1:
            print(f"  {w}: " + ", ".join(f"{v} {x}" for v, x in zip(vs, o)))


def tally(args):
    """Goals, crashes, stops, caps, MST and MNPD of bench_armtd.py JSON files (union by scene)."""
    rs = {}
    for p in args.json:
        for r in json.load(open(p)):
            rs[r["world"]] = r
    rs = [rs[k] for k in sorted(rs)]
    count = lambda o: sum(r["outcome"] == o for r in rs)  # noqa: E731
    t = np.array([x for r in rs for x in r["planning_times_s"]])
    x = [r["normalized_path_distance"] for r in rs if r["normalized_path_distance"] is not None]
    tmo = sum("time limit" in r["stop_reason"] for r in rs)
    print(
        f"{len(rs)} scenes: goals {count('goal')}, crashes {sum(bool(r['crashed']) for r in rs)}, violations "
        f"{count('violation')}, safe stops {count('safe_stop')} (timeouts {tmo}), caps {count('iteration_limit')}; "
        f"MST {1e3 * t.mean():.1f} ms median {1e3 * np.median(t):.1f} p95 {1e3 * np.percentile(t, 95):.0f} ms, "
        f"iterations {t.size}; MNPD {np.mean(x):.3f} (n {len(x)})"
    )
    print("not goal:", [r["world"][-3:] + ":" + r["outcome"][:4] for r in rs if r["outcome"] != "goal"])


def fixed_obstacles(args):
    """Per-stage time on authors-style scenes with and without their four fixed obstacles (floor, base, tower,
    head), links of 0.073 m, our SL rules."""
    arm = fetch_arm(0.073)
    st = ArmtdSettings()
    for i in _ints(args.scenes):
        s = random_scene(i, 0, style="authors")
        for lab, obs in (("all", s.obstacles), ("nofixed", s.obstacles[:-4])):
            sc = copy.copy(s)
            sc.obstacles = obs
            rec = []
            r = run_trial(
                sc, settings=st, planner=ArmtdPlanner(obs, arm=arm, settings=st), log=lambda it, res: rec.append(res.times)
            )
            print(
                i,
                lab,
                r["outcome"],
                r["iterations"],
                " ".join(f"{k} {1e3 * np.mean([t.get(k, 0) for t in rec]):.1f}" for k in STAGES),
                flush=True,
            )


def mst(args):
    """Mean solve time per iteration of three set-ups, interleaved scene by scene in one process (so that a drift
    of the machine's speed falls on all three alike): paper = our scenes, links of 0.146 m, our SL rules;
    auth_r073 = the authors' scene rules, links of 0.073 m, our SL rules; auth_full = their scene rules and
    whole protocol (bench_armtd.py --authors)."""
    s = ArmtdSettings()
    m = make_model(settings=s)
    thin = fetch_arm(AUTHORS["link_radius"])
    full = dict(
        sl_step=AUTHORS["sl_step"],
        sl_norm=AUTHORS["sl_norm"],
        goal_rule=AUTHORS["goal_rule"],
        max_iterations=AUTHORS["max_iterations"],
    )
    cfg = {
        "paper": ("paper", None, dict(sl_step=SL_STEP)),
        "auth_r073": ("authors", thin, dict(sl_step=SL_STEP)),
        "auth_full": ("authors", thin, full),
    }
    rec = {k: [] for k in cfg}
    goals = {k: 0 for k in cfg}
    n, t0 = 0, time.perf_counter()
    for i in _ints(args.scenes):
        n += 1
        for name, (style, arm, kw) in cfg.items():
            sc = random_scene(i, 0, m, style)
            r0 = len(rec[name])
            r = run_trial(
                sc,
                settings=s,
                planner=ArmtdPlanner(sc.obstacles, arm=arm, settings=s),
                log=lambda it, res, name=name: rec[name].append(res.times),
                **kw,
            )
            goals[name] += r["outcome"] == "goal"
            t = np.array([x["total"] for x in rec[name][r0:]])
            print(
                f"{sc.name:14s} {name:10s} {r['outcome']:15s} it {r['iterations']:4d} MST {1e3 * t.mean():6.1f} ms", flush=True
            )
    print(
        f"\n{n} scenes of seed 0, interleaved, Warp cpu, one process, {time.perf_counter() - t0:.0f} s; "
        "per-stage mean per iteration [ms]"
    )
    print(f"{'':10s}{'goals':>7s}" + "".join(f"{k:>10s}" for k in STAGES) + f"{'iterations':>12s}{'vs paper':>10s}")
    base = np.mean([x["total"] for x in rec["paper"]])
    for name in cfg:
        tot = np.mean([x["total"] for x in rec[name]])
        print(
            f"{name:10s}{goals[name]:7d}"
            + "".join(f"{1e3 * np.mean([x.get(k, 0.0) for x in rec[name]]):10.1f}" for k in STAGES)
            + f"{len(rec[name]):12d}{tot / base:9.2f}x"
        )


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.split("\n")[2:]),
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("stall-gap", help=stall_gap.__doc__)
    p.add_argument("scenes", help="comma-separated scene indices of seed 0")
    p.add_argument("--iterations", type=int, default=120, help="planning iterations before measuring (default 120)")
    p = sub.add_parser("trace", help=trace.__doc__)
    p.add_argument("scenes", help="comma-separated scene indices of seed 0")
    p.add_argument("--save", default=None, help="save each trial's executed 1 ms states as DIR/Q_<scene>.npy")
    p = sub.add_parser("free-space", help=free_space.__doc__)
    p.add_argument("json", help="a bench_armtd.py --json file (default planner, 1 rad lookahead)")
    p.add_argument("--n", type=int, default=100, help="scenes 0..n-1 (default 100)")
    p = sub.add_parser("npd", help=npd.__doc__)
    p.add_argument("json", nargs="+", help="bench_armtd.py --json files")
    p = sub.add_parser("tally", help=tally.__doc__)
    p.add_argument("json", nargs="+", help="bench_armtd.py --json files")
    p = sub.add_parser("fixed-obstacles", help=fixed_obstacles.__doc__)
    p.add_argument("scenes", help="comma-separated scene indices of seed 0")
    p = sub.add_parser("mst", help=mst.__doc__)
    p.add_argument("scenes", help="comma-separated scene indices of seed 0")
    args = ap.parse_args(argv)
    {
        "stall-gap": stall_gap,
        "trace": trace,
        "free-space": free_space,
        "npd": npd,
        "tally": tally,
        "fixed-obstacles": fixed_obstacles,
        "mst": mst,
    }[args.cmd](args)


if __name__ == "__main__":
    main()
