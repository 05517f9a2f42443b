"""Dispatch cost of the solve pool: 100 tasks with no rows (closed-form solve) and 100 with 500 dummy rows,
on 2 worker processes (see batch_planning.md). Run: .venv/bin/python benchmarks/notes/pool_dispatch.py"""
import numpy as np, time
from waitr_warp.planning.solve_pool import SolvePool, SolveTask
from waitr_warp.planning import host_rows as HR
z8 = np.zeros((0, 8))
empty = HR.PackedRows(z8.astype(np.int32), z8, np.zeros(0), None, z8.astype(np.int32), np.zeros((0, 8, 3)), np.zeros((0, 4, 3)), np.zeros((0, 4)), np.zeros(0, np.int32))
big = HR.PackedRows(np.zeros((200, 8), np.int32), np.zeros((200, 8)), np.zeros(200), None, np.zeros((300, 8), np.int32), np.zeros((300, 8, 3)), np.zeros((300, 24, 3)), np.zeros((300, 24)), np.zeros(300, np.int32))
print("big bytes", big.nbytes)
z = np.zeros(7)
with SolvePool(2) as pool:
    for rows in (empty, big):
        tasks = [SolveTask(z, np.ones(7), z, z, np.ones(7), 1.0, rows, None, time.time() + 60, 1e-6, "cost") for _ in range(100)]
        for _ in range(3):
            t0 = time.perf_counter(); out = pool.solve(tasks); dt = time.perf_counter() - t0
        print(f"100 tasks: {1e3*dt:.1f} ms, worker time sum {1e3*sum(o.t_solve for o in out):.1f} ms", out[0].status, out[0].ipopt_status)
