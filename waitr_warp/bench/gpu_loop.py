"""The ``closed_loop_batch`` benchmark stage: simulated seconds per wall second of nworld worlds
tracking their plans together (:class:`waitr_warp.sim.segment.BatchTracker`: robust controller,
tracking check and contact monitor as kernels next to MuJoCo-Warp), beside bare MuJoCo-Warp stepping
of the same model, in the same run.

Workload: ``scenarios/default.toml`` copied into every world, each world with its own true inertial
parameters drawn in [Delta] (batched model fields) and its own plan (k drawn in [-0.5, 0.5] per joint,
t_f 1 s, then holding at rest). One timed call is one segment of ``seconds`` of simulation per world
(``seconds / timestep`` steps): on CUDA one captured graph launch plus the one result copy; on CPU
the same launches eagerly. The first segment (kernel compile/load and the graph capture) is timed
apart (``first_s``).

- ``loop``: BatchTracker.segment (controller + mujoco_warp.step + kinematics + contacts + monitor);
- ``bare``: mujoco_warp.step alone on the same worlds (constant torques), the same number of steps,
  on CUDA captured as one graph as well: the simulator's own limit.

Rate = nworld * simulated seconds / wall seconds (total over worlds). ``python -m
waitr_warp.bench.gpu_loop`` / ``benchmarks/bench_gpu_loop.py`` print the table; ``waitr bench
--stages closed_loop_batch --device cuda --nworld 1,16,300`` records it.
"""

from __future__ import annotations

import time
from functools import partial
from pathlib import Path

import numpy as np

from waitr_warp.bench.registry import BenchContext, register_stage
from waitr_warp.bench.timing import Timing

DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "default.toml"


class BatchLoopSetup:
    """nworld copies of the default world with their own true parameters and plans."""

    def __init__(self, nworld: int, device: str = "cpu", scenario=DEFAULT_SCENARIO, seed: int = 0, graph: str | None = None):
        from waitr_warp.model.uncertainty import sample_params
        from waitr_warp.scenes.scenario import load_scenario
        from waitr_warp.sim.batch import BatchSim
        from waitr_warp.sim.segment import BatchTracker

        self.world = w = load_scenario(scenario)
        self.nworld, self.device = nworld, device
        rng = np.random.default_rng(seed)
        self.params = [sample_params(w.intervals, rng) for _ in range(nworld)]
        t0 = time.perf_counter()
        self.sim = BatchSim.from_worlds(w.arm, [w.obstacles] * nworld, w.q_start, params=self.params, device=device)
        self.sim_build_s = time.perf_counter() - t0
        self.dt = float(self.sim.model.opt.timestep)
        k_scale = np.full(w.arm.n_q, np.pi / 24)
        self.tracker = BatchTracker(
            self.sim, w.intervals, w.controller, 0.05, 0.1, true_params=self.params, kr=k_scale, graph=graph
        )
        z = np.zeros(w.arm.n_q)
        self.k = rng.uniform(-0.5, 0.5, (nworld, w.arm.n_q))
        self.tracker.set_plans(None, w.q_start, z, z, self.k, 1.0)
        self._bare_graph = {}

    def loop(self, nsteps: int) -> float:
        """Wall seconds of one segment of nsteps (results copied back)."""
        t0 = time.perf_counter()
        self.tracker.segment(nsteps)
        return time.perf_counter() - t0

    def bare(self, nsteps: int) -> float:
        """Wall seconds of nsteps bare mujoco_warp.step calls (one graph on CUDA), synchronized."""
        import mujoco_warp as mjw
        import warp as wp

        s = self.sim
        dev = s.device

        def steps():
            for _ in range(nsteps):
                mjw.step(s.mw, s.dw)

        with wp.ScopedDevice(dev):
            run = steps
            if wp.get_device(dev).is_cuda:
                if nsteps not in self._bare_graph:
                    with wp.ScopedCapture(device=dev) as cap:
                        steps()
                    self._bare_graph[nsteps] = cap.graph
                run = partial(wp.capture_launch, self._bare_graph[nsteps])
                wp.synchronize_device(dev)
            t0 = time.perf_counter()
            run()
            wp.synchronize_device(dev)
            return time.perf_counter() - t0


def batch_loop_rates(
    nworld: int, device: str = "cpu", seconds: float = 1.0, repeats: int = 3, graph: str | None = None, bare: bool = True
) -> dict:
    """Rates of the batched closed loop and of bare stepping for ``nworld`` worlds on ``device``.

    Returns {"nworld", "device", "steps", "sim_s" (per world per segment), "first_s" (first segment:
    compile/load + capture), "loop_wall_s" (list), "loop_rate" (total simulated s per wall s, best
    repeat), "bare_wall_s", "bare_rate", "ratio" (loop / bare), "graph", "ok" (every world finite)}.
    """
    s = BatchLoopSetup(nworld, device, graph=graph)
    nsteps = max(1, int(round(seconds / s.dt)))
    first = s.loop(nsteps)
    walls = [s.loop(nsteps) for _ in range(repeats)]
    res = s.tracker.segment(1)
    out = {
        "nworld": nworld,
        "device": str(s.sim.device),
        "steps": nsteps,
        "sim_s": nsteps * s.dt,
        "first_s": first,
        "loop_wall_s": walls,
        "loop_rate": nworld * nsteps * s.dt / min(walls),
        "graph": s.tracker.graph_mode,
        "ok": bool(np.all(np.isfinite(res.q)) and not res.faulted.any()),
        "max_e": float(res.max_e.max()),
        "sim_build_s": s.sim_build_s,
    }
    if bare:
        s.bare(nsteps)  # capture / warm
        bw = [s.bare(nsteps) for _ in range(repeats)]
        out["bare_wall_s"] = bw
        out["bare_rate"] = nworld * nsteps * s.dt / min(bw)
        out["ratio"] = out["loop_rate"] / out["bare_rate"]
    return out


def format_rates(rows) -> str:
    lines = [
        "closed loop, batched (controller + tracking check + monitor as kernels next to MuJoCo-Warp): "
        "simulated s per wall s, all worlds together"
    ]
    lines.append(
        f"  {'device':8s} {'nworld':>6s} {'steps':>6s} {'graph':>7s} {'first s':>8s} {'loop s':>8s} "
        f"{'loop sim/wall':>14s} {'bare s':>8s} {'bare sim/wall':>14s} {'loop/bare':>9s}"
    )
    for r in rows:
        lines.append(
            f"  {r['device']:8s} {r['nworld']:6d} {r['steps']:6d} {str(r['graph']):>7s} {r['first_s']:8.2f} "
            f"{min(r['loop_wall_s']):8.3f} {r['loop_rate']:14.4g} "
            f"{min(r.get('bare_wall_s', [np.nan])):8.3f} {r.get('bare_rate', np.nan):14.4g} "
            f"{r.get('ratio', np.nan):9.2f}" + ("" if r["ok"] else "  (NON-FINITE STATE)")
        )
    return "\n".join(lines)


@register_stage(
    "closed_loop_batch",
    "nworld worlds tracking together: robust controller, tracking check and "
    "monitor as kernels next to MuJoCo-Warp (one CUDA graph per segment), vs bare MuJoCo-Warp stepping",
)
def stage_closed_loop_batch(ctx: BenchContext) -> list:
    import warp as wp

    cuda = wp.get_device(ctx.device).is_cuda
    seconds = 1.0 if cuda else 0.1
    repeats = max(1, min(ctx.cfg.repeats, 5))
    out = []
    for nw in ctx.cfg.nworld:
        r = batch_loop_rates(int(nw), ctx.device, seconds=seconds, repeats=repeats)
        timing = Timing(np.asarray(sorted(r["loop_wall_s"])))
        ref = "bare mujoco_warp.step, same worlds and steps" if "bare_rate" in r else None
        ref_s = min(r["bare_wall_s"]) if "bare_wall_s" in r else None
        info = {k: r[k] for k in ("nworld", "steps", "sim_s", "graph")}
        info.update(sim_s_per_wall_s={"loop": r["loop_rate"], "bare": r.get("bare_rate")}, ok=r["ok"])
        out.append(ctx.record("closed_loop_batch", 0, 0, timing, r["first_s"], False, ref, ref_s, **info))
    return out


def main(argv=None) -> int:
    import argparse
    import json

    p = argparse.ArgumentParser(description="Batched closed loop vs bare MuJoCo-Warp (see waitr_warp/bench/gpu_loop.py).")
    p.add_argument("--device", default="cpu", help="cpu or cuda:0")
    p.add_argument("--nworld", default=None, help="comma-separated world counts (default: 1,16,300 on CUDA, 1,4 on CPU)")
    p.add_argument("--seconds", type=float, default=None, help="simulated seconds per segment (default 1.0 CUDA, 0.1 CPU)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--graph", default=None, choices=("unroll", "while"), help="CUDA graph of a segment (default unroll)")
    p.add_argument("--no-bare", action="store_true", help="skip the bare-stepping reference")
    p.add_argument("--json", default=None, help="write the rows to this file")
    a = p.parse_args(argv)
    from waitr_warp.checks import resolve_device

    dev = resolve_device(a.device)
    import warp as wp

    cuda = wp.get_device(dev).is_cuda
    nws = [int(x) for x in (a.nworld or ("1,16,300" if cuda else "1,4")).split(",")]
    seconds = a.seconds if a.seconds is not None else (1.0 if cuda else 0.1)
    rows = []
    for nw in nws:
        rows.append(batch_loop_rates(nw, dev, seconds, a.repeats, a.graph, not a.no_bare))
        print(format_rates(rows[-1:]).splitlines()[-1], flush=True)
    print(format_rates(rows))
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
