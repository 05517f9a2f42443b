"""The seven Hard Scenarios of ARMTD (paper Fig. 4, Sec. V-B) as scene TOMLs under scenarios/armtd/.

Obstacles are shaped from the paper's descriptions (dimensions are ours: the paper gives none); start
and goal are drawn (fixed seed) among configurations whose wrist volume lies in the scenario's start /
goal region and which are clear of collision and self-intersection for ARMTD's prisms (which contain
the cylinders) by the RRT's default margin (2 cm), so that the RRT can start from them. Each scene draws
from its own generator ([seed, scene number]), so adding or changing one leaves the others as they are.
Then every scene runs with the chosen high-level planner and the table of outcomes is printed:

    .venv/bin/python benchmarks/make_hard_scenarios.py                    # write the scenes, run ARMTD+SL
    .venv/bin/python benchmarks/make_hard_scenarios.py --hlp rrt          # ... ARMTD+RRT (waitr_warp/armtd/rrt.py)
    .venv/bin/python benchmarks/make_hard_scenarios.py --no-write --hlp rrt --json runs/hard_rrt.json
    .venv/bin/python benchmarks/make_hard_scenarios.py --no-run           # only write the scenes
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "scenarios" / "armtd"


def _b(c, s):
    return (list(map(float, c)), list(map(float, s)))


def scenarios():
    """name -> (obstacles [(centre, size)] [m], start region, goal region): regions are (lo, hi) boxes
    for the wrist volume's centre [m], base frame."""
    S = {}
    S["hard_1_table"] = (
        [_b((0.85, 0, 0.55), (0.6, 1.2, 0.04))],
        ((0.6, -0.3, 0.2), (0.95, 0.3, 0.42)),
        ((0.6, -0.3, 0.8), (0.95, 0.3, 1.1)),
    )
    S["hard_2_wall"] = (
        [_b((0.8, 0.0, 0.75), (0.5, 0.04, 1.1))],
        ((0.55, -0.6, 0.5), (0.95, -0.25, 1.0)),
        ((0.55, 0.25, 0.5), (0.95, 0.6, 1.0)),
    )
    S["hard_3_posts"] = (
        [_b((0.75, 0.22, 0.7), (0.06, 0.06, 1.4)), _b((0.75, -0.22, 0.7), (0.06, 0.06, 1.4))],
        ((0.35, -0.15, 0.6), (0.55, 0.15, 1.0)),
        ((0.95, -0.1, 0.6), (1.1, 0.1, 1.0)),
    )
    sh = []
    for y in (0.55, -0.55):
        sh += [_b((0.85, y, z), (0.4, 0.5, 0.02)) for z in (0.35, 0.8, 1.25)]
        sh += [_b((1.06, y, 0.8), (0.02, 0.5, 0.9))]
    S["hard_4_shelves"] = (sh, ((0.7, -0.7, 0.42), (0.95, -0.4, 0.72)), ((0.7, 0.4, 0.42), (0.95, 0.7, 0.72)))
    bx = [
        _b((0.45, 0, 0.15), (0.02, 0.7, 0.3)),
        _b((1.15, 0, 0.15), (0.02, 0.7, 0.3)),
        _b((0.8, 0.35, 0.15), (0.7, 0.02, 0.3)),
        _b((0.8, -0.35, 0.15), (0.7, 0.02, 0.3)),
        _b((0.8, 0, 0.01), (0.7, 0.7, 0.02)),
    ]
    S["hard_5_box_on_ground"] = (bx, ((0.6, -0.15, 0.15), (1.0, 0.15, 0.3)), ((0.5, -0.3, 0.75), (0.9, 0.3, 1.1)))
    sk = [
        _b((0.35, 0, 0.6), (0.3, 1.2, 0.04)),
        _b((1.2, 0, 0.6), (0.3, 1.2, 0.04)),
        _b((0.775, 0.5, 0.6), (0.55, 0.2, 0.04)),
        _b((0.775, -0.5, 0.6), (0.55, 0.2, 0.04)),
        _b((0.775, 0, 0.15), (0.55, 0.8, 0.02)),
        # cupboard: open front at x = 0.55, 0.5 m deep, 1 m wide, opening 0.5 m tall (z 1.1 to 1.6); a
        # 0.45 m opening at z 1.3 left no free goal for the prisms, so it was widened and lowered
        _b((0.8, 0, 1.6), (0.5, 1.0, 0.02)),
        _b((0.8, 0, 1.1), (0.5, 1.0, 0.02)),
        _b((1.06, 0, 1.35), (0.02, 1.0, 0.52)),
    ]
    S["hard_6_sink_to_cupboard"] = (sk, ((0.6, -0.25, 0.25), (0.95, 0.25, 0.58)), ((0.6, -0.4, 1.15), (0.95, 0.4, 1.45)))
    win = [
        _b((0.75, 0.0, 0.35), (0.04, 1.6, 0.7)),
        _b((0.75, 0.0, 1.45), (0.04, 1.6, 0.5)),
        _b((0.75, 0.6, 0.95), (0.04, 0.4, 0.5)),
        _b((0.75, -0.6, 0.95), (0.04, 0.4, 0.5)),
    ]
    S["hard_7_small_window"] = (win, ((0.3, -0.2, 0.8), (0.55, 0.2, 1.1)), ((0.9, -0.2, 0.8), (1.1, 0.2, 1.1)))
    return S


def _pick(m, obstacles, region, rng, margin=0.0, n=20000, tries=40):
    from waitr_warp.armtd import geometry as G

    arm = m.arm
    lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    for _ in range(tries):
        Q = rng.uniform(lo, hi, (n, arm.n_q))
        Q[:, 6] = 0.0
        c, _, _ = G.prisms(arm, m.volumes, Q)
        w = c[:, 2]
        inside = np.all((w >= region[0]) & (w <= region[1]), axis=1)
        Q = Q[inside]
        if len(Q):
            hit, selfx = G.config_checks(arm, m.volumes, m.pairs, Q, obstacles, margin)
            ok = Q[~hit & ~selfx]
            if len(ok):
                return ok[0]
    return None


PAPER = {"sl": "ARMTD+SL 0/7 completed, 0 crashes", "rrt": "ARMTD+RRT* 5/7 completed, 0 crashes"}


def write_scenes(seed: int) -> list[Path]:
    """Write scenarios/armtd/hard_*.toml; returns the paths written (a scene without a free start or
    goal is reported and skipped)."""
    from waitr_warp.armtd.model import make_model
    from waitr_warp.armtd.rrt import RrtOptions
    from waitr_warp.armtd.scene import Scene, scene_to_toml

    m = make_model()
    margin = RrtOptions().margin
    OUT.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, (obs, r0, r1) in scenarios().items():
        rng = np.random.default_rng([seed, int(name.split("_")[1])])
        q0 = _pick(m, obs, r0, rng, margin)
        q1 = _pick(m, obs, r1, rng, margin)
        if q0 is None or q1 is None:
            print(f"{name}: no free {'start' if q0 is None else 'goal'} found")
            continue
        s = Scene(name=name, start=q0, goal=q1, obstacles=[(np.array(c), np.array(z)) for c, z in obs])
        p = OUT / f"{name}.toml"
        p.write_text(
            scene_to_toml(
                s,
                f"ARMTD Hard Scenario ({name}), shaped from the paper's Fig. 4 (dimensions ours); "
                f"written by benchmarks/make_hard_scenarios.py (seed {seed})",
            )
        )
        paths.append(p)
    return paths


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-run", action="store_true", help="only write the scenes")
    ap.add_argument("--no-write", action="store_true", help="run on the scenes already in scenarios/armtd/")
    ap.add_argument("--seed", type=int, default=0, help="scene generator seed")
    ap.add_argument("--hlp", choices=("sl", "rrt"), default="sl")
    ap.add_argument("--hlp-options", default="", help="RRT options key=value,... (waitr_warp/armtd/rrt.py RrtOptions)")
    ap.add_argument(
        "--sl-step",
        type=float,
        default=None,
        help="straight-line waypoint step [rad, max norm] (default waitr_warp.armtd.run.SL_STEP)",
    )
    ap.add_argument(
        "--authors",
        action="store_true",
        help="the authors' public-code protocol: links of radius 0.073 m, lookahead 0.2 rad in the 2-norm "
        "(SL), goal rule pass, 1000 iterations (docs/armtd.md, armtd8)",
    )
    ap.add_argument(
        "--robot-body",
        action="store_true",
        help="the whole robot collidable: the Fetch's floor, base, torso tower and head boxes (armtd.scene.BODY) "
        "are obstacles for planning and crash detection (run_trial(robot_body=True); the scene files lack them)",
    )
    ap.add_argument("--only", default="", help="comma-separated substrings of scene names to run")
    ap.add_argument("--json", type=Path, default=None, help="write the per-scene results here")
    a = ap.parse_args()
    import json

    import warp as wp

    wp.config.quiet = True
    from waitr_warp.armtd.run import run_trial
    from waitr_warp.armtd.scene import load_scene

    paths = sorted(OUT.glob("hard_*.toml")) if a.no_write else write_scenes(a.seed)
    if a.no_run:
        return
    if a.only:
        paths = [p for p in paths if any(k in p.stem for k in a.only.split(","))]
    rows = []
    for p in paths:
        s = load_scene(p)
        kw = {} if a.sl_step is None else {"sl_step": a.sl_step}
        if a.authors:
            from waitr_warp.armtd.model import fetch_arm
            from waitr_warp.armtd.planner import ArmtdPlanner
            from waitr_warp.armtd.run import AUTHORS

            kw = {k: v for k, v in AUTHORS.items() if k != "link_radius"}
            kw.update(
                planner=ArmtdPlanner(s.obstacles, arm=fetch_arm(AUTHORS["link_radius"])),
                sl_step=a.sl_step or AUTHORS["sl_step"],
            )
        if a.robot_body:
            from waitr_warp.armtd.scene import with_body

            kw["robot_body"] = True
            if "planner" in kw:  # a planner built here must see the body too
                kw["planner"] = ArmtdPlanner(with_body(s.obstacles), arm=fetch_arm(AUTHORS["link_radius"]))
        r = run_trial(s, hlp=a.hlp, hlp_options=a.hlp_options, **kw)
        rows.append(r)
        h = r["hlp_info"]
        mst = "-" if r["planning_time_s"]["mean"] is None else f"{1e3 * r['planning_time_s']['mean']:6.1f} ms"
        extra = f"  path {'found' if h.get('found') else 'NOT found'} in {h.get('time_s', 0):.1f} s" if a.hlp == "rrt" else ""
        print(
            f"{s.name:26s} {r['outcome']:15s} it {r['iterations']:3d} crashed {r['crashed']}  "
            f"MST {mst}{extra}  {r['stop_reason'][:70]}",
            flush=True,
        )
    done = sum(r["outcome"] == "goal" for r in rows)
    crashes = sum(bool(r["crashed"]) for r in rows)
    print(f"\n| scene | outcome | iterations | crashed | {'path found | ' if a.hlp == 'rrt' else ''}stop reason |")
    print(f"|---|---|---|---|{'---|' if a.hlp == 'rrt' else ''}---|")
    for r in rows:
        pf = (("yes" if r["hlp_info"].get("found") else "no") + " | ") if a.hlp == "rrt" else ""
        print(
            f"| {r['world']} | {r['outcome']} | {r['iterations']} | {'yes' if r['crashed'] else 'no'} | {pf}"
            f"{(r['stop_reason'] or '-')[:60]} |"
        )
    print(
        f"\nHard Scenarios, ARMTD + {a.hlp.upper()}{' (whole robot collidable)' if a.robot_body else ''}: "
        f"{done}/{len(rows)} completed, {crashes} crashes, {sum(r['outcome'] == 'refused' for r in rows)} refused "
        f"(paper Table II: {PAPER[a.hlp]})"
    )
    if a.json is not None:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
