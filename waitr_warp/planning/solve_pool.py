"""Worker processes that solve a batch's NLPs in parallel on the host's cores.

cyipopt holds the GIL inside IPOPT, so the threads of :class:`~waitr_warp.planning.planner.Planner`'s
lockstep give no parallel solves. A :class:`SolvePool` runs each world's IPOPT in a worker process
instead: the task carries the world's cost (affine in k) and its screened rows, packed
(:class:`~waitr_warp.planning.host_rows.PackedRows`, gathered from the device once per iteration);
the worker slices them on the host (:class:`~waitr_warp.planning.host_rows.HostRows`) and returns k.
The parent re-checks every returned k on the device (the judge; nothing a worker says is trusted).

Workers are spawned (never forked: the parent may hold a CUDA context), once per pool, and reused
across iterations and batches; each runs single-threaded numpy. A worker that dies or raises gives
its world a ``solver_error`` result (the trial brakes), never an exception in the parent.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass

import numpy as np

from waitr_warp.planning.host_rows import PackedRows

_ONE_THREAD = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: [s] a closing pool gives its workers to exit before it kills them (SolvePool.close)
CLOSE_GRACE_S = 1.0


@dataclass
class SolveTask:
    """One world's NLP: cost ||q_tp0 + dq_dk k - waypoint||^2 + end_weight ||q_end0 + dq_end_dk k - waypoint||^2
    (all (n_q,)), rows ``rows`` (sup h(k) <= -margin), start k_init (n_q,) or None, wall-clock
    ``deadline`` (time.time() [s]) and IPOPT Hessian mode ``hessian``."""

    q_tp0: np.ndarray
    dq_dk: np.ndarray
    waypoint: np.ndarray
    q_end0: np.ndarray
    dq_end_dk: np.ndarray
    end_weight: float
    rows: PackedRows
    k_init: np.ndarray | None
    deadline: float
    margin: float
    hessian: str


@dataclass
class SolveOutput:
    """What a worker returns: k (n_q,) or None, and the PlanResult fields nlp.solve_nlp fills."""

    x: np.ndarray | None
    status: str
    reason: str
    ipopt_status: str
    cost: float | None
    n_eval: int
    t_callbacks: float
    t_solve: float


_BARRIER = None  # set in each worker by _init: the pool's start-up barrier


def _init(barrier):
    """Worker initializer: imports the solver stack (the first task then pays no import)."""
    global _BARRIER
    from waitr_warp.interrupt import ignore_sigint

    ignore_sigint()  # Ctrl-C is the study process's to handle (waitr_warp.interrupt)
    from waitr_warp.planning import host_rows, nlp  # noqa: F401

    _BARRIER = barrier


def _warm(_):
    """One start-up task per worker: each waits at the barrier until all ``procs`` tasks run, so no
    worker takes two and every worker's pid is reported."""
    _BARRIER.wait(timeout=300)
    return os.getpid()


def solve_chunk(tasks: list) -> list:
    """Several tasks in one worker call (one round trip for the chunk); a task that raises gives
    its own solver_error output, the others still run."""
    out = []
    for t in tasks:
        try:
            out.append(solve_task(t))
        except Exception as e:  # noqa: BLE001 - a failed solve brakes its world, never the batch
            out.append(SolveOutput(None, "solver_error", f"{type(e).__name__}: {e}", "", None, 0, 0.0, 0.0))
    return out


def solve_task(task: SolveTask) -> SolveOutput:
    """Run one task (in a worker, or inline): IPOPT on the host-sliced rows (see nlp.solve_nlp)."""
    from waitr_warp.planning.host_rows import HostRows
    from waitr_warp.planning.nlp import NLP, PlanResult, solve_nlp

    t0 = time.perf_counter()
    n = int(task.q_tp0.shape[0])
    rows = HostRows(task.rows, n)
    nlp = NLP(
        task.q_tp0,
        task.dq_dk,
        task.waypoint,
        rows,
        None,
        q_end0=task.q_end0,
        dq_end_dk=task.dq_end_dk,
        end_weight=task.end_weight,
    )
    res = PlanResult(k=None, status="infeasible", n_active=rows.n)
    remaining = task.deadline - time.time()
    if remaining <= 0.01:
        return SolveOutput(
            None,
            "timeout",
            "time limit: the batch's budget ran out before this world's solve",
            "",
            None,
            0,
            0.0,
            time.perf_counter() - t0,
        )
    x = solve_nlp(nlp, res, n, rows.n, task.k_init, remaining, task.margin, task.hessian)
    return SolveOutput(
        None if x is None else np.asarray(x, float),
        res.status,
        res.reason or "",
        res.ipopt_status or "",
        res.cost,
        nlp.n_eval,
        nlp.t_callbacks,
        time.perf_counter() - t0,
    )


class SolvePool:
    """``procs`` worker processes solving :class:`SolveTask` s (see the module docstring).

    ``solve(tasks)`` returns one :class:`SolveOutput` per task, in order; a task whose worker fails
    gets status "solver_error" with the reason. ``close()`` (or ``with``) stops the workers in at
    most about a second."""

    def __init__(self, procs: int):
        procs = int(procs)
        if procs < 1:
            raise ValueError(f"a solve pool needs >= 1 worker process, got {procs}")
        self.procs = procs
        self._ex = None
        self._start()

    def _start(self):
        saved = {k: os.environ.get(k) for k in _ONE_THREAD}
        os.environ.update({k: "1" for k in _ONE_THREAD})  # the spawned workers inherit it
        # A spawned worker re-runs the parent's main script unless told it has none; the tasks need
        # only waitr_warp, so the main module is hidden while the workers start (all start at once,
        # on the first submit): a user's script without an ``if __name__ == "__main__"`` guard works.
        main = sys.modules.get("__main__")
        hidden = {a: getattr(main, a) for a in ("__file__", "__spec__") if main is not None and hasattr(main, a)}
        try:
            if "__spec__" in hidden:
                main.__spec__ = None
            if "__file__" in hidden:
                del main.__file__
            ctx = mp.get_context("spawn")
            self._ex = ProcessPoolExecutor(
                max_workers=self.procs, mp_context=ctx, initializer=_init, initargs=(ctx.Barrier(self.procs),)
            )
            from waitr_warp.interrupt import children_ignore_sigint

            with children_ignore_sigint():  # the workers start on these submits, ignoring Ctrl-C
                warm = [self._ex.submit(_warm, i) for i in range(self.procs)]
            self.pids = sorted(f.result() for f in warm)
        finally:
            for a, v in hidden.items():
                setattr(main, a, v)
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v

    def solve(self, tasks: list) -> list:
        # chunks of about a quarter of the tasks per worker: a few round trips per worker (each costs
        # a pickle and a pipe hop in the parent), while a slow solve still leaves others to balance
        size = max(1, len(tasks) // (4 * self.procs))
        chunks = [tasks[i : i + size] for i in range(0, len(tasks), size)]
        try:
            futs = [self._ex.submit(solve_chunk, c) for c in chunks]
        except BrokenProcessPool:  # a worker died between iterations: a fresh pool, then the same tasks
            self._ex.shutdown(wait=False, cancel_futures=True)
            self._start()
            futs = [self._ex.submit(solve_chunk, c) for c in chunks]
        out, broken = [], False
        for f, c in zip(futs, chunks):
            try:
                out.extend(f.result())
            except BrokenProcessPool as e:
                broken = True
                out.extend(SolveOutput(None, "solver_error", f"solve worker died: {e}", "", None, 0, 0.0, 0.0) for _ in c)
            except Exception as e:  # noqa: BLE001 - a failed solve brakes its world, never the batch
                out.extend(SolveOutput(None, "solver_error", f"{type(e).__name__}: {e}", "", None, 0, 0.0, 0.0) for _ in c)
        if broken:  # replace the dead pool for the next iteration
            self._ex.shutdown(wait=False, cancel_futures=True)
            self._start()
        return out

    def close(self, grace: float = CLOSE_GRACE_S):
        """Stop the workers without waiting on them: pending tasks are cancelled, each idle worker is
        told to end, and any still alive after ``grace`` seconds (busy in a solve, or slow to exit) is
        killed. (Waiting for the workers to exit took 65 s on the GPU host, issue 25.)"""
        if self._ex is None:
            return
        self._ex.shutdown(wait=False, cancel_futures=True)
        self._ex = None
        deadline = time.monotonic() + grace
        while True:
            left = [p for p in mp.active_children() if p.pid in self.pids]
            if not left or time.monotonic() >= deadline:
                break
            time.sleep(0.02)
        for p in left:
            p.kill()
            p.join(1.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
