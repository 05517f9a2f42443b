"""ARMTD on the Fetch, Random Obstacles (paper Table I): goals, crashes, mean solve time per iteration
(MST) and mean normalized path distance (MNPD), beside the paper's numbers.

    .venv/bin/python benchmarks/bench_armtd.py                 # 100 scenes of seed 0, straight-line HLP
    .venv/bin/python benchmarks/bench_armtd.py --n 20 --json runs/armtd.json
    .venv/bin/python benchmarks/bench_armtd.py --per-count 2          # 20 scenes: 2 per box count
    .venv/bin/python benchmarks/bench_armtd.py --per-count 2 --boxed  # the boxed sets, for comparison
    .venv/bin/python benchmarks/bench_armtd.py --per-count 2 --compare  # before/after the speed-ups, per scene
    .venv/bin/python benchmarks/bench_armtd.py --per-count 2 --ablate
        # armtd4 / + fallback / + restart / + fixed normals / + stall stop
    .venv/bin/python benchmarks/bench_armtd.py --ablate --variants armtd5,armtd6   # before/after armtd6's solver changes
    .venv/bin/python benchmarks/bench_armtd.py --sl-steps 1,0.5,0.25   # straight-line waypoint lookahead A/B [rad]
    .venv/bin/python benchmarks/bench_armtd.py --link-radii 0.146,0.073  # link cylinder radius A/B [m]

``--compare`` runs every scene twice in turn (same process, same machine state): "before" is
ArmtdPlanner(select_pad=None, lazy=False, ipopt_tol=1e-6, half_spaces=True, acceptable=False) (every
screened row in IPOPT, Jacobians at every evaluation, IPOPT tol 1e-6 and no acceptable-level stop,
boxed half-spaces of every pair), "after" the defaults (working-set rows, values-only and sign-only
launches, tol 1e-4 with the acceptable-level stop, no half-spaces for far pairs). Both print goals, crashes, MST and
the mean per-stage times of an iteration [ms]: sets
(JRS, FK, volumes, self rows), screen (obstacle half-spaces, screening, row selection), ipopt
(callbacks included), callbacks, recheck (every row at the solution).

Scenes: waitr_warp.armtd.scene.random_scene (the same as ``waitr worlds generate --robot fetch``).
Everything runs in this process on the Warp CPU device (one core: Warp CPU kernels are single-threaded,
IPOPT/MUMPS is run single-threaded). Solve time = one planning iteration (reachable sets, constraint
build, IPOPT, re-check), wall clock.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

PAPER = {"goals": 84, "crashes": 0, "mst_s": 0.273, "mnpd": 1.076}


def _write_json(path: str, results: dict):
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w") as f:
        json.dump([r for res in results.values() for r in res], f, indent=1)
    os.replace(tmp, path)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100, help="scenes (0..n-1 of the seed)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hlp", default="sl", choices=("sl",))
    ap.add_argument("--json", default=None, help="write every trial's result here")
    ap.add_argument("--per-count", type=int, default=None, help="only the first K scenes of each box count (of scenes 0..n-1)")
    ap.add_argument(
        "--time-limit",
        type=float,
        default=None,
        help="wall-time budget per planning iteration [s] (default t_plan = 0.5 s, the paper's); a large "
        "value separates the sets' tightness from this machine's speed",
    )
    ap.add_argument(
        "--compare",
        action="store_true",
        help="run each scene with the planner before the speed-ups and with the defaults, side by side",
    )
    ap.add_argument(
        "--ablate",
        action="store_true",
        help="run each scene with armtd4's planner (fixed_normals=False, fallback=False, restarts=0, "
        "stall_iters=0, stall_first=False, shortcut=False), with the fallback only, fallback + restart, "
        "armtd5 (fixed normals, fallback, restart) and the defaults (armtd6: + IPOPT's stall stop, "
        "the re-check before a restart, the separable-minimiser shortcut), in turn",
    )
    ap.add_argument(
        "--variants", default=None, help="with --ablate: a comma-separated subset of armtd4,fallback,restart,armtd5,armtd6"
    )
    ap.add_argument(
        "--sl-steps",
        default=None,
        help="comma-separated straight-line waypoint steps [rad, max norm ahead of q] run in turn for "
        "each scene with the default planner (variants sl<step>); default: run.SL_STEP",
    )
    ap.add_argument(
        "--link-radii",
        default=None,
        help="comma-separated radii [m] of the arm's link cylinders run in turn for each scene (variants "
        "r<radius>; planning volumes and MuJoCo crash geoms alike, armtd.model.fetch_arm); the scenes "
        "stay those generated for the default 0.146 m arm",
    )
    ap.add_argument(
        "--link-radius",
        type=float,
        default=None,
        help="radius [m] of the link cylinders for every variant (default 0.146, the paper's text)",
    )
    ap.add_argument("--max-iterations", type=int, default=200, help="planning iterations per trial (default 200)")
    ap.add_argument(
        "--sl-norm",
        default="max",
        choices=("max", "2"),
        help="norm of the straight-line lookahead (max: ours; 2: the authors' code)",
    )
    ap.add_argument(
        "--goal-rule",
        default="rest",
        choices=("rest", "pass"),
        help="rest: a certified plan ends at rest in the goal box (ours); pass: any executed state in it (the authors' code)",
    )
    ap.add_argument(
        "--authors",
        action="store_true",
        help="the authors' public-code protocol, as `waitr study --protocol authors` (run.PROTOCOLS['authors']): "
        "--volume cube --link-radius 0.073 --robot-body --sl-steps 0.2 --sl-norm 2 --goal-rule pass "
        "--max-iterations 1000 (docs/armtd.md, armtd8 and armtd10); the scenes stay --scene-style's (add "
        "--scene-style authors for theirs, armtd9)",
    )
    ap.add_argument(
        "--volume",
        default="cylinder",
        choices=("cylinder", "cube"),
        help="link volumes: cylinder (of --link-radius, default 0.146 m) or cube (each segment swept by the "
        "axis-aligned cube of half-side --link-radius, default 0.073 m: the authors' code; run.VOLUMES)",
    )
    ap.add_argument(
        "--robot-body",
        action="store_true",
        help="the whole robot collidable: the floor, base, tower and head boxes (armtd.scene.BODY) are obstacles "
        "for planning and crash detection",
    )
    ap.add_argument("--scenes", default=None, help="comma-separated scene indices (instead of --n/--per-count)")
    ap.add_argument(
        "--scene-style",
        default="paper",
        choices=("paper", "authors"),
        help="paper: our Random Obstacles generator (centres in the arm's reach); authors: the rules of "
        "the authors' public generator (centres in a box, 5 cm gaps, base/tower/head/floor as "
        "obstacles; waitr_warp.armtd.scene)",
    )
    ap.add_argument(
        "--boxed",
        action="store_true",
        help="the generators' k-dependence boxed and the square prism (ArmtdSettings(sliced=False))",
    )
    a = ap.parse_args()
    if a.authors:
        from waitr_warp.armtd.run import PROTOCOLS

        P = PROTOCOLS["authors"]
        a.volume, a.link_radius, a.robot_body = P["volume"], P["link_radius"], P["robot_body"]
        a.sl_norm, a.goal_rule = P["sl_norm"], P["goal_rule"]
        a.max_iterations, a.sl_steps = P["max_iterations"], a.sl_steps or str(P["sl_step"])
    from dataclasses import replace

    import warp as wp

    wp.config.quiet = True
    from waitr_warp.armtd.model import ArmtdSettings, fetch_arm, make_model
    from waitr_warp.armtd.planner import ArmtdPlanner
    from waitr_warp.armtd.run import CUBE_CORE, SL_STEP, run_trial
    from waitr_warp.armtd.scene import AUTHORS_RADIUS, random_scene, with_body

    if a.time_limit is not None and not a.time_limit > 0:
        ap.error(f"--time-limit = {a.time_limit}: must be > 0 s")
    settings = ArmtdSettings(sliced=not a.boxed, time_limit=a.time_limit)
    m = make_model(settings=settings)
    idx = [i for i in range(a.n) if a.per_count is None or i % 10 < a.per_count]
    if a.scenes:
        idx = [int(i) for i in a.scenes.split(",")]
    variants = (
        {"before": dict(select_pad=None, lazy=False, ipopt_tol=1e-6, half_spaces=True, acceptable=False), "after": {}}
        if a.compare
        else {"": {}}
    )
    if a.ablate:
        a5 = dict(stall_iters=0, stall_first=False, shortcut=False)  # armtd5's planner
        variants = {
            "armtd4": dict(a5, fixed_normals=False, fallback=False, restarts=0),
            "fallback": dict(a5, fixed_normals=False, restarts=0),
            "restart": dict(a5, fixed_normals=False),
            "armtd5": a5,
            "armtd6": {},
        }
        if a.variants:
            variants = {k: variants[k] for k in a.variants.split(",")}
    steps = {v: SL_STEP for v in variants}
    if a.sl_steps:
        if a.ablate or a.compare:
            ap.error("--sl-steps runs the default planner: not with --ablate or --compare")
        try:
            vals = [float(x) for x in a.sl_steps.split(",")]
        except ValueError:
            ap.error(f"--sl-steps = {a.sl_steps!r}: comma-separated numbers [rad]")
        if not all(np.isfinite(x) and x > 0 for x in vals):
            ap.error(f"--sl-steps = {a.sl_steps!r}: every step must be > 0 rad")
        variants = {f"sl{x:g}": {} for x in vals}
        steps = {f"sl{x:g}": x for x in vals}
    arms = {v: None if a.link_radius is None else fetch_arm(a.link_radius) for v in variants}
    if a.volume == "cube":  # planned as the segment plus the cube on every volume's box (run_trial(volume="cube"))
        settings = replace(settings, cube=float(a.link_radius or AUTHORS_RADIUS))
        arms = {v: fetch_arm(CUBE_CORE) for v in variants}
    if a.link_radii:
        if a.ablate or a.compare or a.sl_steps or a.link_radius is not None or a.volume == "cube":
            ap.error(
                "--link-radii runs the default planner: not with --ablate, --compare, --sl-steps, --link-radius, "
                "--volume cube or --authors"
            )
        try:
            radii = [float(x) for x in a.link_radii.split(",")]
            arms = {f"r{r:g}": fetch_arm(r) for r in radii}
        except ValueError as e:
            ap.error(f"--link-radii = {a.link_radii!r}: {e}")
        variants = {v: {} for v in arms}
        steps = {v: SL_STEP for v in arms}
    if a.max_iterations < 1:
        ap.error(f"--max-iterations = {a.max_iterations}: must be >= 1")
    results = {v: [] for v in variants}
    stages = {v: [] for v in variants}
    t0 = time.perf_counter()
    for i in idx:
        s = random_scene(i, a.seed, m, a.scene_style)
        for v, kw in variants.items():
            rec = stages[v]
            r = run_trial(
                s,
                hlp=a.hlp,
                settings=settings,
                planner=ArmtdPlanner(
                    with_body(s.obstacles) if a.robot_body else s.obstacles, arm=arms[v] or s.arm(), settings=settings, **kw
                ),
                robot_body=a.robot_body,
                log=lambda it, res, rec=rec: rec.append(res.times),
                sl_step=steps[v],
                max_iterations=a.max_iterations,
                sl_norm=a.sl_norm,
                goal_rule=a.goal_rule,
            )
            r["n_obstacles"] = len(s.obstacles)
            r["variant"] = v
            results[v].append(r)
            npd = r["normalized_path_distance"]
            print(
                f"{s.name} ({len(s.obstacles):2d} boxes){' ' + v if v else ''}: {r['outcome']:15s} it "
                f"{r['iterations']:3d}  MST {1e3 * r['planning_time_s']['mean']:6.1f} ms  "
                f"NPD {'-' if npd is None else f'{npd:.3f}'}  {r['stop_reason'][:80]}",
                flush=True,
            )
            if a.json:  # after every trial, so that a stopped run keeps what it did
                _write_json(a.json, results)
    print()
    n = len(idx)
    sets = "boxed" if a.boxed else "sliced"
    radius_label = ", ".join(f"{x:g}" for x in sorted({r["link_radius"] for res in results.values() for r in res}))
    print(
        f"Random Obstacles, ARMTD ({sets}) + {a.hlp.upper()}, {n} scenes of seed {a.seed}, Warp cpu, "
        f"{platform.processor() or platform.machine()}, time limit {settings.time_limit or settings.t_plan} s, "
        f"{time.perf_counter() - t0:.0f} s; link radius {radius_label} m, lookahead norm {a.sl_norm}, "
        f"goal rule {a.goal_rule}, {a.max_iterations} iterations at most, scene style {a.scene_style}, "
        f"volume {a.volume}, robot body {'collidable' if a.robot_body else 'not collidable'}"
    )
    print(
        f"{'':22s}{'goals':>10s}{'crashes':>10s}{'MST [s]':>10s}{'MNPD':>8s}{'median':>9s}{'p95':>8s}{'stops':>7s}"
        f"{'caps':>6s}{'timeouts':>10s}"
    )
    for v, res in results.items():
        times = [t for r in res for t in r["planning_times_s"]]
        goals = sum(r["outcome"] == "goal" for r in res)
        crashes = sum(r["crashed"] for r in res)
        npd = [r["normalized_path_distance"] for r in res if r["normalized_path_distance"] is not None]
        tmo = sum("time limit" in r["stop_reason"] for r in res)
        print(
            f"{('this engine ' + v):22s}{f'{goals}/{n}':>10s}{f'{crashes}/{n}':>10s}{np.mean(times):10.4f}"
            f"{(np.mean(npd) if npd else float('nan')):8.3f}{1e3 * np.median(times):7.1f}ms"
            f"{1e3 * np.percentile(times, 95):6.0f}ms{sum(r['outcome'] == 'safe_stop' for r in res):7d}"
            f"{sum(r['outcome'] == 'iteration_limit' for r in res):6d}{tmo:10d}"
        )
    print(f"{'paper (Table I, GPU)':22s}{'84/100':>10s}{'0/100':>10s}{PAPER['mst_s']:10.3f}{PAPER['mnpd']:8.3f}")
    print("\nper-stage mean per iteration [ms] (timeouts: safe stops whose last failure was the time limit)")
    keys = ("sets", "screen", "ipopt", "callbacks", "recheck", "total")
    print(f"{'':22s}" + "".join(f"{k:>10s}" for k in keys) + f"{'iterations':>12s}")
    for v, rec in stages.items():
        print(
            f"{('this engine ' + v):22s}"
            + "".join(f"{1e3 * np.mean([t.get(k, 0.0) for t in rec]):10.1f}" for k in keys)
            + f"{len(rec):12d}"
        )
    if a.json:
        _write_json(a.json, results)


if __name__ == "__main__":
    main()
