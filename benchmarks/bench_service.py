"""The study drivers side by side (issue 25, docs/service.md): wall and CPU time, same outcomes.

    .venv/bin/python benchmarks/bench_service.py [--worlds scenarios/main | --random 8] [--methods ...]
        [--workers 2] [--max-iterations N] [--configs service-actors,service-central,lockstep,process]
        [--concurrent]

Each configuration runs the same study (the study's own specs, as ``waitr study`` makes them) into its
own folder: ``service-actors`` (the service driver with each actor planning its own trials, the CPU
default), ``service-central`` (one planning service for every actor), ``lockstep`` and ``process``.
``--concurrent`` starts them all at once, so that on a machine shared with other work each gets the
same conditions; otherwise one after another. Prints per configuration the wall time, the CPU time of
its processes (user + system, children included), the outcome counts per method, and whether every
trial's outcome and iteration count equal the first configuration's.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import resource
import sys
import tempfile
import time
from pathlib import Path

CONFIGS = ("service-actors", "service-central", "lockstep", "process")


def _specs(args, out: Path) -> list[dict]:
    from waitr_warp.trials import study as S

    return S.make_specs(
        out,
        S.parse_methods(args.methods),
        worlds_dir=Path(args.worlds) if args.worlds else None,
        n_random=args.random,
        seed=args.seed,
        max_iterations=args.max_iterations,
    )


def run_config(config: str, args, out: Path) -> dict:
    """Run one configuration's study into ``out``; {wall_s, cpu_s, records}."""
    from waitr_warp.trials import study as S

    S.quiet_warp("cpu")
    specs = _specs(args, out)
    t = time.perf_counter()
    if config.startswith("service"):
        from waitr_warp.trials.service import run_service_study

        res = run_service_study(specs, workers=args.workers, planning=config.split("-")[1].replace("central", "service"))
    elif config == "lockstep":
        from waitr_warp.trials.lockstep import run_lockstep_study

        res = run_lockstep_study(specs, workers=args.workers)
    else:
        res = S.run_study(specs, workers=args.workers)
    wall = time.perf_counter() - t
    ru = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
    cpu = sum(r.ru_utime + r.ru_stime for r in ru)
    return {"config": config, "wall_s": wall, "cpu_s": cpu, "records": res}


def _child(config, args, out, path):
    Path(path).write_text(json.dumps(run_config(config, args, out)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", default=None)
    ap.add_argument("--random", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--methods", default="waitr+sl,waitr+graph,armour+graph,not+graph")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--max-iterations", type=int, default=None)
    ap.add_argument("--configs", default=",".join(CONFIGS))
    ap.add_argument("--concurrent", action="store_true")
    args = ap.parse_args(argv)
    if not args.worlds and not args.random:
        args.worlds = "scenarios/main"
    configs = args.configs.split(",")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        if args.concurrent:
            ctx = mp.get_context("spawn")
            procs = []
            for c in configs:
                p = ctx.Process(target=_child, args=(c, args, root / c, root / f"{c}.json"))
                p.start()
                procs.append((c, p))
            for c, p in procs:
                p.join()
            rows = [json.loads((root / f"{c}.json").read_text()) for c in configs]
        else:
            for c in configs:
                proc = mp.get_context("spawn").Process(target=_child, args=(c, args, root / c, root / f"{c}.json"))
                proc.start()
                proc.join()
                rows.append(json.loads((root / f"{c}.json").read_text()))
    what = args.worlds or f"{args.random} random worlds (seed {args.seed})"
    print(
        f"# {what} x {args.methods}, workers {args.workers}, cap {args.max_iterations or 'protocol'}, "
        f"{'concurrent' if args.concurrent else 'one after another'}"
    )
    ref = {(r["world"], r["method"]): (r["outcome"], r["iterations"]) for r in rows[0]["records"]}
    print("| configuration | wall [s] | CPU [s] | outcomes (goal/safe stop+cap/violation/error per method) | same trials |")
    print("|---|---|---|---|---|")
    for row in rows:
        recs = row["records"]
        per = {}
        for r in recs:
            o = per.setdefault(r["method"], [0, 0, 0, 0])
            o[{"goal": 0, "safe_stop": 1, "iteration_limit": 1, "violation": 2}.get(r["outcome"], 3)] += 1
        outs = ", ".join(f"{m} {'/'.join(map(str, o))}" for m, o in sorted(per.items()))
        same = sum(ref.get((r["world"], r["method"])) == (r["outcome"], r["iterations"]) for r in recs)
        print(f"| {row['config']} | {row['wall_s']:.1f} | {row['cpu_s']:.1f} | {outs} | {same}/{len(recs)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
