"""The seven Hard Scenarios of ARMTD (paper Fig. 4, Sec. V-B) as scene TOMLs under scenarios/armtd/.

Obstacles are shaped from the paper's descriptions (dimensions are ours: the paper gives none); start
and goal are drawn (fixed seed) among configurations whose wrist volume lies in the scenario's start /
goal region and which are free of collision and self-intersection for ARMTD's prisms (which contain
the cylinders). Then every scene runs with the straight-line HLP:

    .venv/bin/python benchmarks/make_hard_scenarios.py            # write the scenes and run SL on each
    .venv/bin/python benchmarks/make_hard_scenarios.py --no-run   # only write the scenes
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
    S["hard_1_table"] = ([_b((0.85, 0, 0.55), (0.6, 1.2, 0.04))],
                         ((0.6, -0.3, 0.2), (0.95, 0.3, 0.42)), ((0.6, -0.3, 0.8), (0.95, 0.3, 1.1)))
    S["hard_2_wall"] = ([_b((0.8, 0.0, 0.75), (0.5, 0.04, 1.1))],
                        ((0.55, -0.6, 0.5), (0.95, -0.25, 1.0)), ((0.55, 0.25, 0.5), (0.95, 0.6, 1.0)))
    S["hard_3_posts"] = ([_b((0.75, 0.22, 0.7), (0.06, 0.06, 1.4)), _b((0.75, -0.22, 0.7), (0.06, 0.06, 1.4))],
                         ((0.35, -0.15, 0.6), (0.55, 0.15, 1.0)), ((0.95, -0.1, 0.6), (1.1, 0.1, 1.0)))
    sh = []
    for y in (0.55, -0.55):
        sh += [_b((0.85, y, z), (0.4, 0.5, 0.02)) for z in (0.35, 0.8, 1.25)]
        sh += [_b((1.06, y, 0.8), (0.02, 0.5, 0.9))]
    S["hard_4_shelves"] = (sh, ((0.7, -0.7, 0.42), (0.95, -0.4, 0.72)), ((0.7, 0.4, 0.42), (0.95, 0.7, 0.72)))
    bx = [_b((0.45, 0, 0.15), (0.02, 0.7, 0.3)), _b((1.15, 0, 0.15), (0.02, 0.7, 0.3)),
          _b((0.8, 0.35, 0.15), (0.7, 0.02, 0.3)), _b((0.8, -0.35, 0.15), (0.7, 0.02, 0.3)),
          _b((0.8, 0, 0.01), (0.7, 0.7, 0.02))]
    S["hard_5_box_on_ground"] = (bx, ((0.6, -0.15, 0.15), (1.0, 0.15, 0.3)), ((0.5, -0.3, 0.75), (0.9, 0.3, 1.1)))
    sk = [_b((0.35, 0, 0.6), (0.3, 1.2, 0.04)), _b((1.2, 0, 0.6), (0.3, 1.2, 0.04)),
          _b((0.775, 0.5, 0.6), (0.55, 0.2, 0.04)), _b((0.775, -0.5, 0.6), (0.55, 0.2, 0.04)),
          _b((0.775, 0, 0.15), (0.55, 0.8, 0.02)),
          _b((0.8, 0, 1.75), (0.5, 1.0, 0.02)), _b((0.8, 0, 1.3), (0.5, 1.0, 0.02)), _b((1.06, 0, 1.52), (0.02, 1.0, 0.46))]
    S["hard_6_sink_to_cupboard"] = (sk, ((0.6, -0.25, 0.25), (0.95, 0.25, 0.58)), ((0.6, -0.4, 1.35), (0.95, 0.4, 1.65)))
    win = [_b((0.75, 0.0, 0.35), (0.04, 1.6, 0.7)), _b((0.75, 0.0, 1.45), (0.04, 1.6, 0.5)),
           _b((0.75, 0.6, 0.95), (0.04, 0.4, 0.5)), _b((0.75, -0.6, 0.95), (0.04, 0.4, 0.5))]
    S["hard_7_small_window"] = (win, ((0.3, -0.2, 0.8), (0.55, 0.2, 1.1)), ((0.9, -0.2, 0.8), (1.1, 0.2, 1.1)))
    return S


def _pick(m, obstacles, region, rng, n=20000, tries=40):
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
            hit, selfx = G.config_checks(arm, m.volumes, m.pairs, Q, obstacles)
            ok = Q[~hit & ~selfx]
            if len(ok):
                return ok[0]
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-run", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    import warp as wp

    wp.config.quiet = True
    from waitr_warp.armtd.model import make_model
    from waitr_warp.armtd.run import run_trial
    from waitr_warp.armtd.scene import Scene, load_scene, scene_to_toml

    m = make_model()
    rng = np.random.default_rng(a.seed)
    OUT.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, (obs, r0, r1) in scenarios().items():
        q0 = _pick(m, obs, r0, rng)
        q1 = _pick(m, obs, r1, rng)
        if q0 is None or q1 is None:
            print(f"{name}: no free {'start' if q0 is None else 'goal'} found")
            continue
        s = Scene(name=name, start=q0, goal=q1, obstacles=[(np.array(c), np.array(z)) for c, z in obs])
        p = OUT / f"{name}.toml"
        p.write_text(scene_to_toml(s, f"ARMTD Hard Scenario ({name}), shaped from the paper's Fig. 4; "
                                      "written by benchmarks/make_hard_scenarios.py"))
        paths.append(p)
    if a.no_run:
        return
    done = crashes = 0
    for p in paths:
        s = load_scene(p)
        r = run_trial(s, hlp="sl")
        done += r["outcome"] == "goal"
        crashes += bool(r["crashed"])
        print(f"{s.name:26s} {r['outcome']:15s} it {r['iterations']:3d} crashed {r['crashed']}  "
              f"MST {1e3 * r['planning_time_s']['mean']:6.1f} ms  {r['stop_reason'][:80]}", flush=True)
    print(f"Hard Scenarios, ARMTD + SL: {done}/{len(paths)} completed, {crashes} crashes (paper: SL 0/7, 0 crashes)")


if __name__ == "__main__":
    main()
