"""Outcomes and accepted k sequences of a fixed set of trials, dumped for a bitwise before/after check.

A refactor that claims "behaviour unchanged" runs this on the tree before and after:

    .venv/bin/python benchmarks/k_sequences.py OLD.json              # dump
    .venv/bin/python benchmarks/k_sequences.py NEW.json OLD.json     # dump, then compare (exit 1 on a difference)

Trials: the worlds of scenarios/main x WAITR+SL, WAITR+GB, ARMOUR+GB, each capped at --max-iterations
(default 12), on the CPU, one after another in this process (run_trial: the process driver's trial logic). Every
PlanResult's status and k (as float64 hex, so equality is bitwise) and each trial's outcome are dumped.
Each plan gets --time-limit seconds (default 30, far above any plan's need: the baseline has no timeout),
so that a loaded machine cannot turn a slow plan into a "timeout" and a difference means different bits.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def dump(max_iterations: int, time_limit: float = 30.0) -> dict:
    from waitr_warp.checks import quiet_warp_init
    from waitr_warp.scenes.scenario import load_scenario
    from waitr_warp.trials.run import TrialConfig, run_trial

    quiet_warp_init()

    out = {}
    for path in sorted((ROOT / "scenarios" / "main").glob("*.toml")):
        world = load_scenario(path)
        for planner, hlp in (("waitr", "sl"), ("waitr", "graph"), ("armour", "graph")):
            seq = []

            def log(_i, res, seq=seq):
                seq.append([res.status, None if res.k is None else [float(x).hex() for x in res.k]])

            cfg = TrialConfig(planner=planner, hlp=hlp, max_iterations=max_iterations, time_limit=time_limit)
            result = run_trial(world, cfg, log=log)
            out[f"{path.stem}__{planner}+{hlp}"] = {"outcome": result["outcome"], "plans": seq}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("old", type=Path, nargs="?")
    ap.add_argument("--max-iterations", type=int, default=12)
    ap.add_argument("--time-limit", type=float, default=30.0, help="planning budget per iteration [s]")
    a = ap.parse_args(argv)
    new = dump(a.max_iterations, a.time_limit)
    a.out.write_text(json.dumps(new, indent=1))
    print(f"wrote {a.out}: {len(new)} trials, {sum(len(v['plans']) for v in new.values())} plans")
    if a.old is None:
        return 0
    old = json.loads(a.old.read_text())
    bad = [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
    for k in bad:
        print(f"differs: {k}")
    print("bitwise identical" if not bad else f"{len(bad)} of {len(new)} trials differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
