"""Printing the bench's records and tightness rows (rich tables), and writing the records as JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Sequence

from waitr_warp.bench.registry import Record
from waitr_warp.bench.tightness import TightnessRow


def write_json(records: Sequence[Record], path) -> None:
    path = Path(path)
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps([r.as_dict() for r in records], indent=2) + "\n")


def _ms(x) -> str:
    return "-" if x is None else f"{1e3 * x:.3f}"


def _table(title: str, columns: Sequence[str], n_left: int):
    """A rich Table with these columns, the first ``n_left`` left-justified, the others right."""
    from rich.table import Table

    tab = Table(title=title)
    for i, col in enumerate(columns):
        tab.add_column(col, justify="left" if i < n_left else "right", no_wrap=True)
    return tab


def print_records(records: Sequence[Record], console=None) -> None:
    from rich.console import Console

    console = console or Console()
    if not records:
        console.print("no records")
        return
    cols = ("stage", "device", "n_int", "nmono", "median ms", "p10-p90 ms", "load s", "ref ms", "ratio")
    tab = _table(f"waitr bench: {records[0].device_name}", cols, 2)
    for r in records:
        ratio = "-" if r.ratio is None else (f"{r.ratio:.2f}x" if r.ratio < 10 else f"{r.ratio:.0f}x")
        load = f"{r.compile_s:.3f}{'*' if r.compiled else ''}"
        span = f"{_ms(r.p10_s)}-{_ms(r.p90_s)}"
        tab.add_row(r.stage, r.device, str(r.n_intervals), str(r.nmono), _ms(r.median_s), span, load, _ms(r.reference_s), ratio)
    console.print(tab)
    console.print(
        f"{records[0].repeats} repeats; load s: kernel-module load before the first call "
        "(* = compiled, else from the kernel cache); ref ms: the stage's reference, timed in this "
        "process; ratio = ref ms / median ms (> 1: the stage is that many times faster)"
    )
    refs = {}
    for r in records:
        if r.reference:
            refs.setdefault(r.reference, []).append(r.stage)
    for ref, stages in refs.items():
        console.print(f"  ref of {', '.join(dict.fromkeys(stages))}: {ref}", style="dim")
    for r in records:
        if "rtf" in r.info:  # the closed_loop stage: real-time factors
            rtf = ", ".join(f"{k} {v:.2f}x" for k, v in r.info["rtf"].items())
            console.print(
                f"{r.stage}: real-time factor (simulated s / wall s, one core) {rtf}; "
                f"us/step " + ", ".join(f"{k} {v:.1f}" for k, v in r.info["us_per_step"].items())
            )
    for r in records:
        if "solver_procs" in r.info:  # planning_batch: the pool's run against the threads' run
            i = r.info
            console.print(
                f"{r.stage}: {i['solver_procs']} solver processes; certified {i['certified_pool']} "
                f"(threads {i['certified_threads']}) of {i['nworld']}, same status {i['same_status']}, "
                f"max |k diff| {i['max_k_diff']:.1e}; last call [ms] "
                + ", ".join(f"{k} {1e3 * v:.1f}" for k, v in i["last_call_s"].items())
            )
    for r in records:
        if r.info.get("solver") == "device":  # planning_batch --solver device: against IPOPT on the same batch
            i = r.info
            console.print(
                f"{r.stage}: device solver certified {i['certified']} (IPOPT {i['certified_ipopt']}) of {i['nworld']}, "
                f"same status {i['same_status']}, max cost gap {i['max_cost_gap']:.2e} "
                f"(|gap| {i.get('max_abs_cost_gap', 0.0):.2e}), max |k diff| {i['max_k_diff']:.1e}; "
                f"solve {i['solve_ms']:.1f} ms (IPOPT {i['solve_ms_ipopt']:.1f} ms)"
            )
    for r in records:
        if "kernels_ms" in r.info:  # --kernel-times: time per call of each kernel (CUDA events; CPU wall)
            k = r.info["kernels_ms"]
            tail = f" nworld {r.info['nworld']}" if "nworld" in r.info else ""
            what = "GPU" if str(r.device).startswith("cuda") else "CPU launches"
            console.print(
                f"{r.stage} n_int {r.n_intervals}{tail}: {what} {sum(k.values()):.3f} ms of "
                f"{1e3 * r.median_s:.3f} ms wall per call; " + ", ".join(f"{n} {v:.3f}" for n, v in list(k.items())[:8]),
                style="dim",
            )


def print_tightness(rows: Sequence[TightnessRow], title: str = "tightness", console=None) -> None:
    from rich.console import Console

    console = console or Console()
    tab = _table(title, ("quantity", "PZ width", "sampled", "box ratio", "min", "slice ratio", "min", "outside"), 1)

    def f(x):
        return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.2f}"

    for r in rows:
        ratios = (f(r.box_ratio_mean), f(r.box_ratio_min), f(r.slice_ratio_mean), f(r.slice_ratio_min))
        tab.add_row(r.quantity, f"{r.pz_width:.3g}", f"{r.sampled_width:.3g}", *ratios, str(r.outside))
    console.print(tab)
    console.print(
        "box ratio: PZ width over all of K / sampled range; slice ratio: 2 r at fixed k / sampled "
        "spread over t and tracking error; >= 1 is consistent with soundness; outside must be 0",
        style="dim",
    )
