"""Issue 25's study figures side by side (benchmarks/device_run.sh part study25): per run folder, the
trials done, the wall time the script measured, outcomes per method and the medians of each plan's
own compute and of the latency the driver made it wait.

    python benchmarks/study25_table.py WALLS_FILE N_TRIALS LABEL=FOLDER [LABEL=FOLDER ...]
"""

from __future__ import annotations

import json
import statistics as st
import sys
from pathlib import Path


def table(walls: dict, n_trials: int, runs: list[tuple[str, Path]]) -> str:
    lines = []
    for lab, folder in runs:
        recs = [json.loads(p.read_text()) for p in sorted((folder / "trials").glob("*.json"))]
        drivers = sorted({r.get("driver", "?") for r in recs})
        lines.append(f"{lab}: {walls.get(lab, 'not run')}; {len(recs)} of {n_trials} trials done; drivers {drivers}")
        for m in sorted({r["method"] for r in recs}):
            rs = [r for r in recs if r["method"] == m]
            n = {o: sum(r["outcome"] == o for r in rs) for o in ("goal", "safe_stop", "iteration_limit", "violation", "error")}
            c = [t for r in rs for t in r.get("planning_times_s", [])]
            w = [t for r in rs for t in r.get("planning_latencies_s", [])]
            med = lambda x: f"{1e3 * st.median(x):.0f}" if x else "-"  # noqa: E731
            lines.append(
                f"  {m:13s} {len(rs):4d} done: goals/safe stops (cap incl.)/violations/errors "
                f"{n['goal']}/{n['safe_stop'] + n['iteration_limit']}/{n['violation']}/{n['error']}; "
                f"plan compute median {med(c)} ms, latency median {med(w)} ms"
            )
    return "\n".join(lines)


if __name__ == "__main__":
    walls = {ln.split()[0]: ln.strip() for ln in open(sys.argv[1]) if ln.strip()}
    runs = [(a.split("=", 1)[0], Path(a.split("=", 1)[1])) for a in sys.argv[3:]]
    print(table(walls, int(sys.argv[2]), runs))
