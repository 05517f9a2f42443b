"""ARMTD on the authors' own 100 saved Random Obstacles scenes (scenarios/armtd_authors/, converted by
waitr_warp.armtd.authors), in set-ups run once each, with every setting chosen elsewhere:

- ``paper``: the paper's text and the project's protocol (links as cylinders of radius 0.146 m; 1 rad
  max-norm straight-line lookahead; the rest goal rule; 200 iterations, 5 failures): run_trial's
  defaults, chosen on the seed-0 scenes of our generator (docs/armtd.md, armtd1-armtd9);
- ``authors``: the authors' public code (``run.PROTOCOLS["authors"]``: each link segment swept by a
  0.073 m axis-aligned cube, 0.2 rad 2-norm lookahead, the pass goal rule, 1000 iterations).

``paper_rrt`` and ``authors_rrt`` are the same two protocols with the RRT-Connect high-level planner
(``armtd+rrt``; :data:`SETUP_SPECS` holds each set-up's protocol, HLP and RRT options, chosen on
held-out scenes of our generator: docs/armtd.md, armtd11); ``--setups`` picks them (default the two
straight-line set-ups).

All have the whole robot collidable (the scenes carry the floor, base, tower and head boxes). A scene
whose start is in contact for a set-up's volumes is refused for that set-up (outcome ``refused``);
a goal in contact is flagged. Reported per set-up: goals (of all and of the accepted scenes), crashes,
refusals, safe stops, iteration caps, MST mean / p95 (over every planning iteration), MNPD (over the
goals), goals in contact.

    .venv/bin/python benchmarks/bench_armtd_authors.py --procs 16 --out runs/armtd_authors   # all 200 trials
    .venv/bin/python benchmarks/bench_armtd_authors.py --scenes 0,57 --procs 2 --out /tmp/aa    # 2 scenes
    .venv/bin/python benchmarks/bench_armtd_authors.py --tally runs/armtd_authors            # the table again

``--serial`` measures the MST on one quiet core in the same run as the baseline set-up (issue 24 item 6):
every trial in this one process, one after another, the set-ups interleaved scene by scene (their order
alternating from scene to scene, so that a drift of the machine falls on both), pinned to ``--core``
(sched_setaffinity); the table then adds each set-up's MST over the scenes both ran and its ratio to
the first set-up's, scene by scene (median):

    .venv/bin/python benchmarks/bench_armtd_authors.py --serial --core 0 --scenes 0,10,20 --out /tmp/mst

Each finished trial is appended to ``OUT/results.jsonl`` at once (a run cut off by a time limit keeps
what it finished; a rerun into the same folder skips those trials), then ``OUT/summary.json`` and
``OUT/table.md`` are written. One trial per process (Warp CPU device, OMP_NUM_THREADS=1), ``--procs``
at once: on a loaded host the MST is inflated; compare set-ups within one run.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import site  # noqa: E402
import sys  # noqa: E402

# the device host's wheels (benchmarks/device_run.sh: EXTRA_SITE=/root/site) and this source tree, for this
# process and for the spawned workers, which run this file's top level again
for _d in os.environ.get("EXTRA_SITE", "").split(os.pathsep):
    if _d:
        site.addsitedir(_d)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

#: the RRT options of the rrt set-ups (armtd.rrt.RrtOptions), chosen on held-out scenes of seed 1 (authors' rules;
#: docs/armtd.md armtd11): the search cut at 60 s (then the straight line), so that one 10-minute device call
#: holds every trial; with the cube volume a 4 cm margin (at 2 cm the arm stalled on the path of scene 67 of
#: seed 1; at 4 cm, or 0 where start or goal is nearer, 8 of 8 scenes reached the goal), with the 0.146 m
#: cylinders the default 2 cm (at 4 cm scene 96 stalled)
RRT_PAPER = "max_time=60"
RRT_AUTHORS = "max_time=60,margin=0.04"
#: the set-ups: name -> (run.PROTOCOLS key, high-level planner, RRT options "key=value,..." or None)
SETUP_SPECS = {
    "paper": ("project", "sl", None),
    "authors": ("authors", "sl", None),
    "paper_rrt": ("project", "rrt", RRT_PAPER),
    "authors_rrt": ("authors", "rrt", RRT_AUTHORS),
}
SETUPS = tuple(SETUP_SPECS)
DEFAULT_SETUPS = ("paper", "authors")
#: the hlp_info keys a result keeps (the RRT's: path found, search time [s], samples, why not searched)
HLP_KEEP = ("found", "time_s", "samples", "timed_out", "not_searched", "margin_used", "turns_used", "sl_step", "sl_norm")
PAPER = {"goals": 84, "crashes": 0, "mst_s": 0.273, "mnpd": 1.076}


def _trial(task):
    """One (set-up, scene name) trial in this worker process -> a compact result dict."""
    setup, name = task
    from waitr_warp.armtd import authors as A
    from waitr_warp.armtd.run import PROTOCOLS, run_trial
    from waitr_warp.armtd.scene import load_scene

    scene = load_scene(A.ROOT / f"{name}.toml")
    proto, hlp, hlp_options = SETUP_SPECS[setup]
    kw = dict(PROTOCOLS[proto])
    t0 = time.perf_counter()
    try:
        r = run_trial(scene, hlp=hlp, hlp_options=hlp_options, **kw)
    except Exception as e:  # noqa: BLE001 - recorded as an error row, the run goes on
        return {"setup": setup, "world": name, "outcome": "error", "error": f"{type(e).__name__}: {e}"}
    keep = (
        "outcome",
        "crashed",
        "iterations",
        "braking_iterations",
        "stop_reason",
        "normalized_path_distance",
        "goal_in_contact",
        "link_radius",
        "volume",
        "goal_rule",
        "planning_times_s",
        "violations",
    )
    out = {"setup": setup, "world": name, "wall_s": time.perf_counter() - t0}
    out.update({k: r.get(k) for k in keep})
    out["hlp"] = hlp
    out["hlp_info"] = {k: v for k, v in (r.get("hlp_info") or {}).items() if k in HLP_KEEP}
    return out


def tally(rows: list[dict]) -> dict:
    """Per set-up counts and times (module docstring)."""
    out = {}
    for setup in SETUPS:
        rs = [r for r in rows if r["setup"] == setup]
        if not rs:
            continue
        times = np.array([t for r in rs for t in (r.get("planning_times_s") or [])])
        npd = [r["normalized_path_distance"] for r in rs if r["outcome"] == "goal" and r.get("normalized_path_distance")]
        n_ref = sum(r["outcome"] == "refused" for r in rs)
        goals = sum(r["outcome"] == "goal" for r in rs)
        out[setup] = {
            "trials": len(rs),
            "refused": n_ref,
            "accepted": len(rs) - n_ref,
            "goals": goals,
            "goals_of_accepted": goals / max(len(rs) - n_ref, 1),
            "crashes": sum(bool(r.get("crashed")) for r in rs),
            "safe_stops": sum(r["outcome"] == "safe_stop" for r in rs),
            "iteration_caps": sum(r["outcome"] == "iteration_limit" for r in rs),
            "errors": sum(r["outcome"] == "error" for r in rs),
            "goals_in_contact": sum(bool(r.get("goal_in_contact")) for r in rs),
            "iterations": int(times.size),
            "mst_mean_s": float(times.mean()) if times.size else None,
            "mst_p95_s": float(np.percentile(times, 95)) if times.size else None,
            "mst_max_s": float(times.max()) if times.size else None,
            "mnpd": float(np.mean(npd)) if npd else None,
            "refused_worlds": sorted(r["world"] for r in rs if r["outcome"] == "refused"),
            "failed_worlds": sorted(r["world"] for r in rs if r["outcome"] not in ("goal", "refused")),
        }
    return out


def table(summ: dict) -> str:
    lines = [
        "| set-up | trials | refused (start in contact) | goals | goals / accepted | crashes | safe stops | caps | "
        "errors | goal in contact | MST mean | MST p95 | MNPD | iterations |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for k, s in summ.items():
        ms = lambda x: "-" if x is None else f"{1e3 * x:.1f} ms"  # noqa: E731
        lines.append(
            f"| {k} | {s['trials']} | {s['refused']} | {s['goals']} | {100 * s['goals_of_accepted']:.1f} % | {s['crashes']} | "
            f"{s['safe_stops']} | {s['iteration_caps']} | {s['errors']} | {s['goals_in_contact']} | {ms(s['mst_mean_s'])} | "
            f"{ms(s['mst_p95_s'])} | {'-' if s['mnpd'] is None else format(s['mnpd'], '.3f')} | {s['iterations']} |"
        )
    p = PAPER
    lines.append(f"| paper (Table I, GPU desktop) | 100 | | {p['goals']} | | {p['crashes']} | | | | | ")
    lines[-1] += f"{1e3 * p['mst_s']:.0f} ms | | {p['mnpd']} | |"
    return "\n".join(lines)


def _write(out: Path, rows: list[dict], meta: dict):
    summ = tally(rows)
    (out / "summary.json").write_text(json.dumps({"meta": meta, "setups": summ}, indent=1))
    (out / "table.md").write_text(table(summ) + "\n")
    return summ


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--setups",
        default=",".join(DEFAULT_SETUPS),
        help=f"comma-separated, of {', '.join(SETUPS)} (SETUP_SPECS: protocol, HLP); default {','.join(DEFAULT_SETUPS)}",
    )
    ap.add_argument("--scenes", default=None, help="comma-separated indices 0..99 (count-major order) or names; default all")
    ap.add_argument("--procs", type=int, default=max(os.cpu_count() or 1, 1), help="trials at once (one process each)")
    ap.add_argument("--out", default="runs/armtd_authors", help="folder: results.jsonl, summary.json, table.md")
    ap.add_argument("--tally", default=None, help="only tally this folder's results.jsonl")
    ap.add_argument(
        "--serial",
        action="store_true",
        help="every trial in this process, one at a time, the set-ups interleaved scene by scene (MST on one core)",
    )
    ap.add_argument("--core", type=int, default=None, help="with --serial: pin this process to this CPU core")
    a = ap.parse_args()
    if a.core is not None and not a.serial:
        raise SystemExit("--core: only with --serial")
    if a.tally:
        out = Path(a.tally)
        rows = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines() if x.strip()]
        print(table(_write(out, rows, {"tallied": time.strftime("%Y-%m-%d %H:%M:%S")})))
        present = [s for s in SETUPS if any(r["setup"] == s for r in rows)]
        if len(present) > 1:
            print(paired(rows, present))
        return 0
    from waitr_warp.armtd import authors as A

    names = A.names()
    if a.scenes:
        sel = [x.strip() for x in a.scenes.split(",") if x.strip()]
        names = [names[int(x)] if x.isdigit() else x for x in sel]
        unknown = [x for x in names if x not in A.names()]
        if unknown:
            raise SystemExit(f"--scenes: unknown scene {unknown[0]!r} (scene_004_001 ... scene_040_010 or 0..99)")
    setups = [s.strip() for s in a.setups.split(",") if s.strip()]
    bad = [s for s in setups if s not in SETUPS]
    if bad:
        raise SystemExit(f"--setups: unknown set-up {bad[0]!r} ({', '.join(SETUPS)})")
    if a.procs < 1:
        raise SystemExit(f"--procs = {a.procs}: must be >= 1")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    res_file = out / "results.jsonl"
    done = [json.loads(x) for x in res_file.read_text().splitlines() if x.strip()] if res_file.exists() else []
    have = {(r["setup"], r["world"]) for r in done}
    if a.serial:  # scene by scene, the set-ups' order alternating
        tasks = [(s, n) for i, n in enumerate(names) for s in (setups if i % 2 == 0 else setups[::-1]) if (s, n) not in have]
        if a.core is not None:
            if a.core not in os.sched_getaffinity(0):
                raise SystemExit(f"--core = {a.core}: not among this process's cores {sorted(os.sched_getaffinity(0))}")
            os.sched_setaffinity(0, {a.core})
    else:  # the authors' protocol's 1000-iteration trials first, so that none starts last alone
        order = sorted(setups, key=lambda s: SETUP_SPECS[s][0] != "authors")
        tasks = [(s, n) for s in order for n in names if (s, n) not in have]
    meta = {
        "host": platform.node(),
        "cpus": os.cpu_count(),
        "procs": a.procs,
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
        "scenes": len(names),
        "setups": setups,
        "serial": bool(a.serial),
        "core": a.core,
        "load_avg": os.getloadavg(),
    }
    print(f"{len(tasks)} trials to run ({len(have)} already in {res_file}), {a.procs} at once", flush=True)
    if tasks:  # compile (or load) the kernels once here, so that the workers do not all compile them at once
        from waitr_warp.armtd.planner import ArmtdPlanner

        ArmtdPlanner([(np.array([0.6, 0.0, 0.8]), np.full(3, 0.1))]).plan(np.zeros(7), np.zeros(7), np.full(7, 0.3))
    t0 = time.perf_counter()
    rows = list(done)
    if a.serial:
        pool, results = None, map(_trial, tasks)
    else:
        pool = mp.get_context("spawn").Pool(a.procs, maxtasksperchild=20)
        results = pool.imap_unordered(_trial, tasks)
    with open(res_file, "a") as f:
        for r in results:
            rows.append(r)
            f.write(json.dumps(r) + "\n")
            f.flush()
            print(
                f"[{time.perf_counter() - t0:7.1f} s] {r['setup']:7s} {r['world']} {r['outcome']:15s} "
                f"it {r.get('iterations')} crash {r.get('crashed')}",
                flush=True,
            )
    if pool is not None:
        pool.close()
        pool.join()
    meta["wall_s"] = time.perf_counter() - t0
    print(table(_write(out, rows, meta)))
    if a.serial:
        print(paired(rows, setups))
    return 0


def paired(rows: list[dict], setups: list[str]) -> str:
    """MST per set-up over the scenes every set-up planned in (not refused), and each set-up's per-scene
    MST ratio to the first set-up's (median, min, max): the like-for-like comparison of one run."""
    by = {(r["setup"], r["world"]): np.asarray(r.get("planning_times_s") or [], float) for r in rows}
    scenes = sorted({w for _, w in by if all(by.get((s, w), np.zeros(0)).size for s in setups)})
    lines = [
        f"MST over the {len(scenes)} scenes every set-up planned in ({', '.join(setups)}; one process, interleaved):",
        "| set-up | MST mean | MST p95 | iterations | per-scene MST ratio to " + setups[0] + " (median / min / max) |",
        "|---|---|---|---|---|",
    ]
    if not scenes:
        return "\n".join(lines[:1] + ["(none)"])
    base = np.array([by[(setups[0], w)].mean() for w in scenes])
    for s in setups:
        t = np.concatenate([by[(s, w)] for w in scenes])
        ratio = np.array([by[(s, w)].mean() for w in scenes]) / base
        lines.append(
            f"| {s} | {1e3 * t.mean():.1f} ms | {1e3 * np.percentile(t, 95):.1f} ms | {t.size} | "
            f"{np.median(ratio):.2f} / {ratio.min():.2f} / {ratio.max():.2f} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
