"""The command-line front end of the bench (shared by ``waitr bench`` and benchmarks/bench_reach.py)."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path
from typing import Optional, Sequence

import warp as wp

from waitr_warp.api_checks import SOLVERS
from waitr_warp.bench.registry import STAGES, BenchConfig, load_stage_modules, run_bench
from waitr_warp.bench.report import print_records, print_tightness, write_json
from waitr_warp.bench.tightness import tightness
from waitr_warp.bench.timing import KERNEL_TIMES, use_fresh_kernel_cache
from waitr_warp.errors import InputError, WaitrError
from waitr_warp.options import PLANNER, error_layer_alias

#: documented ranges of bench's lists and counts (README "Command line"): the planner's term budget (as
#: ``waitr run --nmono``), the scenarios' planner.n_intervals cap (the arena grows linearly in it: 2,000,000
#: intervals would allocate 27 GB), and the solver pool's processes (as ``waitr study --solver-procs``)
NMONO_RANGE = (4, 64)
INTERVALS_RANGE = (1, 1000)
SOLVER_PROCS_RANGE = (0, 256)


def _int_list(s, what: str, rng: tuple | None = None, allow_zero: bool = False) -> tuple:
    """Comma-separated positive (``allow_zero``: non-negative) integers, each within ``rng`` (inclusive) when given."""
    try:
        vals = tuple(int(x) for x in str(s).split(",") if x.strip())
    except ValueError:
        raise InputError("<command line>", what, s, "expected comma-separated integers") from None
    if not vals or any(v < (0 if allow_zero else 1) for v in vals):
        raise InputError("<command line>", what, s, "expected positive integers")
    if rng is not None and any(not rng[0] <= v <= rng[1] for v in vals):
        raise InputError("<command line>", what, s, f"each must be in [{rng[0]}, {rng[1]}]")
    return vals


def check_stages(names: Optional[Sequence[str]], device: str) -> None:
    """Named stages exist, and at least one of them runs on ``device`` (else nothing would be timed)."""
    if not names:
        return
    load_stage_modules()
    unknown = [n for n in names if n not in STAGES]
    if unknown:
        raise InputError("<command line>", "--stages", ",".join(unknown), f"unknown stage; known: {', '.join(STAGES)}")
    if not any(STAGES[n].runs_on(device) for n in names):
        where = "; ".join(f"{n} runs on {', '.join(STAGES[n].devices)} only" for n in names)
        raise InputError("<command line>", "--stages", ",".join(names), f"no stage to run on --device {device}: {where}")


def _blocks(s: str) -> tuple:
    try:
        out = _int_list(s, "--block-dim", allow_zero=True)
    except InputError:
        out = ()
    if not out or any(b < 0 or b > 1024 or b % 32 for b in out):
        raise InputError("<command line>", "--block-dim", s, "expected 0 (spread over the SMs) or multiples of 32 up to 1024")
    return out


def _layouts(s: str, device=None) -> tuple:
    """--arena-layout's names, "auto" resolved for ``device`` (interleaved on CUDA, thread on the CPU)."""
    from waitr_warp.reachability.arena import LAYOUTS, resolve_layout

    out = tuple(x.strip() for x in str(s).split(",") if x.strip())
    bad = [x for x in out if x not in LAYOUTS + ("auto",)]
    if bad or not out:
        raise InputError(
            "<command line>", "--arena-layout", s, f"expected auto or a comma-separated subset of {', '.join(LAYOUTS)}"
        )
    return tuple(dict.fromkeys(resolve_layout(x, device) for x in out))


def _error_layer(error_layer) -> str:
    """``error_layer`` normalised: "off", "er" or "box" (ValueError otherwise)."""
    from waitr_warp.reachability.reach import dense_mode

    return dense_mode(error_layer) or "off"


def run_cli(
    device: str = "cpu",
    json_out=None,
    repeats: int = 20,
    stages: Optional[str] = None,
    nmono: str = str(PLANNER.nmono),
    intervals: str = "40,128",
    ref_repeats: int = 3,
    ref_intervals: int = 10,
    reference: bool = True,
    tightness_report: bool = False,
    tightness_json=None,
    cold: bool = False,
    console=None,
    opt_level: Optional[int] = None,
    nworld: str = "1,16",
    error_layer: str = PLANNER.error_layer,
    kernel_times: bool = False,
    solver_procs: int = 0,
    solver: str = PLANNER.solver,
    candidates: str = "256",
    arena_layout: str = "auto",
    block_dim: str = "0",
    dense_err: str | None = None,
) -> list:
    """Run the benchmark, print the tables, write JSON; returns the records (``dense_err``: the deprecated
    alias of ``error_layer``)."""
    import sys

    from rich.console import Console

    console = console or (Console() if sys.stdout.isatty() else Console(width=150))
    if repeats < 1:
        raise InputError("<command line>", "--repeats", repeats, "expected >= 1")
    n_intervals = _int_list(intervals, "--intervals", INTERVALS_RANGE)
    nmonos = _int_list(nmono, "--nmono", NMONO_RANGE)
    nworlds = _int_list(nworld, "--nworld")
    n_candidates = _int_list(candidates, "--candidates", (1, 1 << 20))
    if not SOLVER_PROCS_RANGE[0] <= int(solver_procs) <= SOLVER_PROCS_RANGE[1]:
        why = f"must be in [{SOLVER_PROCS_RANGE[0]}, {SOLVER_PROCS_RANGE[1]}] (0: one per core but one)"
        raise InputError("<command line>", "--solver-procs", solver_procs, why)
    if solver not in SOLVERS:
        raise InputError("<command line>", "--solver", solver, f"expected {' or '.join(SOLVERS)}")
    names = [s.strip() for s in stages.split(",") if s.strip()] if stages else None
    check_stages(names, device)
    wp.config.log_level = max(wp.config.log_level, 30)  # warnings only: no banner, no module-load lines
    if opt_level is not None:  # Warp's compiler optimisation level (0-3; default -O3 on CUDA, -O2 on CPU)
        wp.config.optimization_level = int(opt_level)
    wp.init()
    KERNEL_TIMES["on"] = bool(kernel_times)
    if cold:
        console.print(f"fresh kernel cache: {use_fresh_kernel_cache()}", style="dim")
    cfg = BenchConfig(
        device=device,
        n_intervals=n_intervals,
        nmono=nmonos,
        repeats=repeats,
        ref_repeats=ref_repeats,
        ref_intervals=ref_intervals,
        reference=reference,
        nworld=nworlds,
        error_layer=_error_layer(error_layer_alias(error_layer, dense_err, "run_cli")),
        solver_procs=int(solver_procs),
        solver=solver,
        candidates=n_candidates,
        layouts=_layouts(arena_layout, device),
        blocks=_blocks(block_dim),
    )
    records = run_bench(cfg, names, progress=lambda msg: console.print(msg, style="dim"))
    print_records(records, console)
    if json_out:
        write_json(records, json_out)
        console.print(f"wrote {json_out}")
    if tightness_report:
        allrows = {}
        for nm in cfg.nmono:
            n_t = cfg.n_intervals[0]
            rows = tightness(device=cfg.device, n_t=n_t, nmono=nm, q0=cfg.q0, qd0=cfg.qd0, qdd0=cfg.qdd0)
            allrows[f"n_t={n_t},nmono={nm}"] = [asdict(r) for r in rows]
            print_tightness(
                rows,
                title=f"tightness: n_t {n_t}, nmono {nm}, {cfg.device} (1024 samples over K and 8 k x 64 samples per interval)",
                console=console,
            )
        if tightness_json:
            Path(tightness_json).write_text(json.dumps(allrows, indent=2) + "\n")
            console.print(f"wrote {tightness_json}")
    return records


def main(argv=None) -> int:
    """argparse front end (``python benchmarks/bench_reach.py``); the same options as ``waitr bench``."""
    p = argparse.ArgumentParser(description="Benchmark the reachability stages (see benchmarks/README.md).")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    p.add_argument("--json", dest="json_out", default=None, help="write the records to this JSON file")
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--stages", default=None, help=f"comma-separated subset of: {', '.join(STAGES)}")
    p.add_argument("--nmono", default=str(PLANNER.nmono), help="PZ term budget(s) timed by every stage, e.g. 8 or 8,16")
    p.add_argument("--intervals", default="40,128", help="numbers of time intervals, e.g. 40,128")
    p.add_argument("--ref-repeats", type=int, default=3)
    p.add_argument("--ref-intervals", type=int, default=10, help="FK reference on this many intervals (0: all)")
    p.add_argument("--no-reference", dest="reference", action="store_false")
    p.add_argument(
        "--tightness", dest="tightness_report", action="store_true", default=False, help="also print the tightness table"
    )
    p.add_argument("--no-tightness", dest="tightness_report", action="store_false")
    p.add_argument("--tightness-json", default=None)
    p.add_argument("--cold", action="store_true", help="use an empty kernel cache (compile_s includes compiles)")
    p.add_argument(
        "--opt-level",
        type=int,
        default=None,
        choices=range(4),
        help="Warp's compiler optimisation level (default: Warp's, -O3 CUDA / -O2 CPU)",
    )
    p.add_argument("--nworld", default="1,16", help="batch size(s) of the batch stage, e.g. 1,16,100")
    p.add_argument(
        "--solver-procs",
        type=int,
        default=0,
        help="planning_batch: IPOPT worker processes (0: one per core but one, at most nworld)",
    )
    p.add_argument(
        "--solver", default=PLANNER.solver, help="planning_batch: ipopt, or device (IPOPT on the same batch beside it)"
    )
    p.add_argument("--candidates", default="256", help="candidates: M candidate k of one world, e.g. 256,4096")
    p.add_argument(
        "--arena-layout",
        default="auto",
        help="arena memory order(s) for rnea+constraints and batch: auto (interleaved on CUDA, thread on the "
        "CPU), thread, interleaved or both",
    )
    p.add_argument(
        "--block-dim",
        default="0",
        help="CUDA block size(s) of the per-interval kernels for rnea+constraints and batch (0: spread over the SMs)",
    )
    p.add_argument(
        "--kernel-times",
        action="store_true",
        help="CUDA: GPU time of each kernel per call (Warp activity timing), after each stage",
    )
    a = p.parse_args(argv)
    try:
        run_cli(**vars(a))
    except WaitrError as e:
        print(f"error: {e}")
        return 2
    return 0
