"""The ``closed_loop`` benchmark stage: real-time factor of a trial's per-step loop on one core.

One certified plan of ``scenarios/default.toml`` (planned once, untimed) is tracked to rest
(t_f + 0.2 s of simulation) by the trial's own loop (:class:`waitr_warp.trials.run.PlanTracker` driven as
:func:`waitr_warp.trials.run.run_trial` drives it: SimWorld.step, report, generator send, monitor,
tracking check, robust controller), in two ways, all in this process, pinned to one core:

- ``fast``: the trial's path (BatchController.track and the Warp-measured report);
- ``bare``: MuJoCo C alone (``mj_step`` of the same model replaying the fast run's torques): the
  ceiling of any closed loop on this simulator.

Real-time factor = simulated seconds / wall seconds. ``python -m waitr_warp.bench.loop`` (or
``benchmarks/bench_closed_loop.py``, ``waitr bench --stages closed_loop``) prints them;
``--profile`` adds a cProfile of the fast loop.
"""

from __future__ import annotations

import os
import time
from contextlib import contextmanager
from pathlib import Path

import mujoco
import numpy as np

from waitr_warp.bench.registry import BenchContext, register_stage
from waitr_warp.bench.timing import Timing

DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "default.toml"


@contextmanager
def one_core():
    """Pin this process to one CPU (the one it runs on) for the block, where the OS allows it."""
    if not hasattr(os, "sched_getaffinity"):
        yield None
        return
    old = os.sched_getaffinity(0)
    cpu = min(old)
    try:
        os.sched_setaffinity(0, {cpu})
    except OSError:
        cpu = None
    try:
        yield cpu
    finally:
        if cpu is not None:
            os.sched_setaffinity(0, old)


class LoopSetup:
    """A world, its true parameters and one certified plan from the start pose (planned here)."""

    def __init__(self, scenario=DEFAULT_SCENARIO, timestep: float = 0.001):
        from waitr_warp.model.uncertainty import sample_params
        from waitr_warp.planning.hlp import StraightLineHLP
        from waitr_warp.planning.planner import Planner
        from waitr_warp.scenes.scenario import load_scenario

        self.world = w = load_scenario(scenario)
        self.timestep = timestep
        self.params = sample_params(w.intervals, np.random.default_rng(w.seed))
        planner = Planner([w], device="cpu")
        planner.warmup(w.q_start)
        z = np.zeros(w.arm.n_q)
        self.state = (w.q_start.copy(), z.copy(), z.copy())
        res = planner.plan(*self.state, StraightLineHLP().waypoint(w.q_start, w.q_goal))[0]
        if not res.ok:
            raise RuntimeError(f"no certified plan for the closed-loop benchmark: {res.status} ({res.reason})")
        self.k = res.k
        self.k_scale, self.t_f = planner.m.kr_np, planner.t_final
        self.eps_p, self.eps_v = planner.m.eps_p, planner.m.eps_v
        self.duration = self.t_f + 0.2

    def run(self, record_u: bool = False) -> dict:
        """Track the plan once; {"sim_s", "wall_s", "rtf", "steps", "tracking", "monitor", "u"}."""
        from waitr_warp.sim.monitor import TrialMonitor
        from waitr_warp.sim.world import SimWorld
        from waitr_warp.trials.run import PlanTracker, make_controller

        w = self.world
        sim = SimWorld(w.arm, w.obstacles, q0=w.q_start, timestep=self.timestep, params=self.params)
        ctrl, _ = make_controller(w, self.params)
        report = sim.report
        mon = TrialMonitor()
        cont = ~np.isfinite(w.arm.lower)
        rep = report()
        trk = PlanTracker(ctrl, mon, cont, self.eps_p, self.eps_v, self.k_scale, self.t_f, self.timestep, rep)
        gen = trk.execute(self.state, self.k, self.duration)
        us = []
        t0 = time.perf_counter()
        try:
            u = next(gen)
            while True:
                if record_u:
                    us.append(np.array(u))
                sim.step(u)
                u = gen.send(report())
        except StopIteration:
            pass
        wall = time.perf_counter() - t0
        sim_s = sim.time
        return {
            "sim_s": sim_s,
            "wall_s": wall,
            "rtf": sim_s / wall,
            "steps": mon.steps,
            "tracking": dict(trk.tracking),
            "monitor": mon.summary(),
            "u": us,
        }

    def bare(self, torques) -> dict:
        """mj_step alone on the same model, replaying ``torques``: {"sim_s", "wall_s", "rtf"}."""
        from waitr_warp.sim.world import SimWorld

        w = self.world
        sim = SimWorld(w.arm, w.obstacles, q0=w.q_start, timestep=self.timestep, params=self.params)
        m, d = sim.model, sim.data
        ctrl = d.ctrl
        t0 = time.perf_counter()
        for u in torques:
            ctrl[:] = u
            mujoco.mj_step(m, d)
        wall = time.perf_counter() - t0
        return {"sim_s": d.time, "wall_s": wall, "rtf": d.time / wall}


def closed_loop_rtf(repeats: int = 3, setup: LoopSetup | None = None) -> dict:
    """Real-time factors (best of ``repeats`` runs each) of the trial's loop and of bare mj_step,
    measured pinned to one core."""
    s = setup or LoopSetup()
    with one_core() as cpu:
        s.run()  # warm: kernel loads, first-call costs
        fast = [s.run(record_u=(i == 0)) for i in range(repeats)]
        torques = fast[0]["u"]
        bare = [s.bare(torques) for _ in range(repeats)]
    best = lambda runs: min(runs, key=lambda r: r["wall_s"])  # noqa: E731
    out = {
        "cpu": cpu,
        "sim_s": fast[0]["sim_s"],
        "steps": fast[0]["steps"],
        "fast": {k: best(fast)[k] for k in ("wall_s", "rtf")},
        "fast_wall_s": [r["wall_s"] for r in fast],
        "bare": {k: best(bare)[k] for k in ("wall_s", "rtf")},
        "bare_wall_s": [r["wall_s"] for r in bare],
    }
    us = 1e6 / out["steps"]
    out["us_per_step"] = {"fast": out["fast"]["wall_s"] * us, "bare": out["bare"]["wall_s"] * us}
    return out


def format_rtf(r: dict) -> str:
    lines = [
        f"closed loop, scenarios/default.toml, one certified plan to rest: {r['sim_s']:.3f} s simulated, "
        f"{r['steps']} steps, pinned to cpu {r['cpu']}"
    ]
    for name in ("fast", "bare"):
        if name in r:
            lines.append(
                f"  {name:9s}  wall {r[name]['wall_s']:7.3f} s   {r['us_per_step'][name]:8.1f} us/step   "
                f"real-time factor {r[name]['rtf']:7.2f}x"
            )
    return "\n".join(lines)


@register_stage(
    "closed_loop",
    "one trial's closed loop (controller, report, monitor, mj_step) and bare mj_step: real-time factors on one core",
    devices=("cpu",),
)
def stage_closed_loop(ctx: BenchContext) -> list:
    repeats = max(1, min(ctx.cfg.repeats, 5))
    r = closed_loop_rtf(repeats=repeats)
    timing = Timing(np.asarray(sorted(r["fast_wall_s"])))
    return [
        ctx.record(
            "closed_loop",
            0,
            0,
            timing,
            0.0,
            False,
            sim_s=r["sim_s"],
            steps=r["steps"],
            rtf={k: r[k]["rtf"] for k in ("fast", "bare")},
            us_per_step=r["us_per_step"],
            cpu=r["cpu"],
        )
    ]


def profile_fast(setup: LoopSetup | None = None, top: int = 18) -> str:
    """cProfile of one fast run (tottime order, the top entries)."""
    import cProfile
    import io
    import pstats

    s = setup or LoopSetup()
    s.run()
    pr = cProfile.Profile()
    with one_core():
        pr.enable()
        s.run()
        pr.disable()
    buf = io.StringIO()
    pstats.Stats(pr, stream=buf).sort_stats("tottime").print_stats(top)
    return buf.getvalue()


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(description="Real-time factor of the closed loop (see waitr_warp/bench/loop.py).")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--profile", action="store_true", help="also print a cProfile of the fast loop")
    p.add_argument("--no-reference", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.no_reference:
        p.error("--no-reference was removed with the reference loop (its numpy oracle is in tests/oracle/): nothing to skip")
    setup = LoopSetup()
    print(format_rtf(closed_loop_rtf(a.repeats, setup)))
    if a.profile:
        print(profile_fast(setup))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
