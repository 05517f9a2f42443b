"""Benchmarks of the planning pipeline: a registry of timed stages, and a tightness report.

A *stage* is a function ``fn(ctx: BenchContext) -> list[Record]`` registered with
:func:`register_stage`; it times one part of the pipeline (trajectory PZs, FK, later PZ-RNEA,
constraint build, slice + Jacobian, IPOPT, a whole planning iteration) on ``ctx.device`` for each
``n_t`` in ``ctx.cfg.n_intervals`` and, where one exists, a reference implementation in the same
process, so that ``ratio = reference median / stage median`` means something on a noisy machine.
Modules that define stages register them at import; list them in :data:`STAGE_MODULES` so that
``waitr bench`` imports them.

Modules: :mod:`.registry` (stages, records, settings, context, :func:`run_bench`), :mod:`.timing` (the
timing protocol, kernel times), stages by topic (:mod:`.reach`: trajectory and FK; :mod:`.planning`,
:mod:`.loop`, :mod:`.gpu_loop`), :mod:`.tightness`, :mod:`.report` (tables, JSON) and :mod:`.cli` (``waitr
bench``, benchmarks/bench_reach.py). The names below are re-exported here.
"""

from __future__ import annotations

from waitr_warp.bench.cli import main, run_cli
from waitr_warp.bench.reach import RefTiming, reference_timing  # registers the trajectory/FK stages
from waitr_warp.bench.registry import (
    LEVEL_TRAY_Q0,
    STAGE_MODULES,
    STAGES,
    BenchConfig,
    load_stage_modules,
    register_stage,
    run_bench,
    stages_help,
)
from waitr_warp.bench.tightness import WRENCH_NAMES, desired_q_qd, desired_q_qd_qdd, tightness, tracked_state, wrench_tightness
from waitr_warp.bench.timing import KERNEL_TIMES, time_calls

__all__ = [
    "KERNEL_TIMES",
    "LEVEL_TRAY_Q0",
    "STAGES",
    "STAGE_MODULES",
    "WRENCH_NAMES",
    "BenchConfig",
    "RefTiming",
    "desired_q_qd",
    "desired_q_qd_qdd",
    "load_stage_modules",
    "main",
    "reference_timing",
    "register_stage",
    "run_bench",
    "run_cli",
    "stages_help",
    "time_calls",
    "tightness",
    "tracked_state",
    "wrench_tightness",
]
