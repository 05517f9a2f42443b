"""Dispatch cost of the solve pool (docs/batch_planning.md, "Dispatch"): 100 tasks with no rows (a
closed-form solve, so pure dispatch) and 100 with 500 dummy rows, on N worker processes; prints the wall
time of one `SolvePool.solve` of the 100 tasks (the last of 3) and the workers' summed solve time.
The figure: 61.3 ms one task per round trip (before chunked dispatch), 8.3 ms in chunks, 2 workers.

    .venv/bin/python benchmarks/bench_pool_dispatch.py [--workers 2]
"""

import argparse
import time

import numpy as np

from waitr_warp.planning import host_rows as HR
from waitr_warp.planning.solve_pool import SolvePool, SolveTask


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    args = ap.parse_args()
    z8 = np.zeros((0, 8))
    empty = HR.PackedRows(
        z8.astype(np.int32),
        z8,
        np.zeros(0),
        None,
        z8.astype(np.int32),
        np.zeros((0, 8, 3)),
        np.zeros((0, 4, 3)),
        np.zeros((0, 4)),
        np.zeros(0, np.int32),
    )
    big = HR.PackedRows(
        np.zeros((200, 8), np.int32),
        np.zeros((200, 8)),
        np.zeros(200),
        None,
        np.zeros((300, 8), np.int32),
        np.zeros((300, 8, 3)),
        np.zeros((300, 24, 3)),
        np.zeros((300, 24)),
        np.zeros(300, np.int32),
    )
    print("big bytes", big.nbytes)
    z = np.zeros(7)
    with SolvePool(args.workers) as pool:
        for rows in (empty, big):
            tasks = [
                SolveTask(z, np.ones(7), z, z, np.ones(7), 1.0, rows, None, time.time() + 60, 1e-6, "cost") for _ in range(100)
            ]
            for _ in range(3):
                t0 = time.perf_counter()
                out = pool.solve(tasks)
                dt = time.perf_counter() - t0
            print(
                f"100 tasks: {1e3 * dt:.1f} ms, worker time sum {1e3 * sum(o.t_solve for o in out):.1f} ms",
                out[0].status,
                out[0].ipopt_status,
            )


if __name__ == "__main__":
    main()
