"""``waitr demo``: carry the object along a fixed smooth move in MuJoCo and report what happened.

No planning: a quintic rest-to-rest joint move tracked by the computed-torque controller
(:class:`waitr_warp.sim.control.ComputedTorque`), measured by :class:`waitr_warp.sim.monitor.TrialMonitor`.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from waitr_warp.errors import WaitrError
from waitr_warp.model.robot import ExtendedArm, load_robot
from waitr_warp.sim.configs import HOME_LEVEL
from waitr_warp.sim.control import ComputedTorque
from waitr_warp.sim.monitor import TrialMonitor
from waitr_warp.sim.rollout import run_tracking
from waitr_warp.sim.trajectory import Quintic
from waitr_warp.sim.world import SimWorld

#: Default move from HOME_LEVEL [rad]: joints 2 and 4 together keep the tray level, joint 6 tilts it
#: by 0.2 rad (below atan(mu) = 0.54 rad for mu = 0.6), joints 1 and 7 swing and turn it.
DEMO_DELTA = np.array([0.4, 0.3, 0.0, 0.3, 0.0, 0.2, 0.3])
MAX_STEP = 0.3  # with a scenario: per-joint move toward q_goal, at most this [rad]
SETTLE = 0.5  # hold at the end of the move [s]


def _load(scenario):
    """(arm, obstacles, q_start, q_end) for the demo."""
    if scenario is None:
        arm = ExtendedArm(load_robot())
        return arm, [], HOME_LEVEL.copy(), HOME_LEVEL + DEMO_DELTA
    from waitr_warp.scenes.scenario import load_scenario

    sc = load_scenario(Path(scenario))
    q0 = np.asarray(sc.q_start, float)
    q1 = q0 + np.clip(np.asarray(sc.q_goal, float) - q0, -MAX_STEP, MAX_STEP)
    return sc.arm, list(sc.obstacles), q0, q1


def run_demo(scenario=None, seconds: float = 3.0, quiet: bool = False) -> dict:
    """Simulate the demo move and print a summary table.

    Args:
        scenario: None (default world: no obstacles, level-tray start) or a scenario path (TOML/CSV);
            the arm then moves from ``q_start`` toward ``q_goal`` by at most 0.3 rad per joint.
        seconds: duration of the move [s] (a 0.5 s hold follows).
        quiet: do not print.
    Returns:
        dict with max_slip_mm, max_tilt_deg, max_gap_mm, max_tracking_error_rad, collisions (list of
        "geom - obstacle"), events ({kind: first time [s]}), first_event, sim_s, wall_s.
    """
    if not seconds > 0:
        raise WaitrError(f"seconds = {seconds!r}: must be > 0")
    t0 = time.perf_counter()
    arm, obstacles, q0, q1 = _load(scenario)
    world = SimWorld(arm, obstacles, q0)
    ctrl = ComputedTorque(arm)
    ref = Quintic(q0, q1, seconds)
    err = [0.0]

    def track(w, rep):
        err[0] = max(err[0], float(np.abs(rep.q - ref(rep.time)[0]).max()))

    mon = run_tracking(world, ctrl, ref, seconds + SETTLE, TrialMonitor(), on_step=track)
    s = mon.summary()
    out = {
        "max_slip_mm": 1e3 * mon.max_slip,
        "max_tilt_deg": float(np.degrees(mon.max_tilt)),
        "max_gap_mm": 1e3 * mon.max_gap,
        "max_tracking_error_rad": err[0],
        "collisions": s["collisions"],
        "events": {k: v["time"] for k, v in s["events"].items()},
        "first_event": s["first_event"],
        "sim_s": world.time,
        "wall_s": time.perf_counter() - t0,
    }
    if not quiet:
        _print(out, mon)
    return out


def _print(out: dict, mon: TrialMonitor):
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    t = Table(title="waitr demo: object on the tray under computed-torque tracking (MuJoCo)")
    t.add_column("measure")
    t.add_column("value", justify="right")
    t.add_column("event threshold", justify="right")
    t.add_row(escape("max slip [mm]"), f"{out['max_slip_mm']:.3f}", f"{1e3 * mon.slip_threshold:g}")
    t.add_row(escape("max tilt [deg]"), f"{out['max_tilt_deg']:.3f}", f"{np.degrees(mon.tilt_threshold):.2f}")
    t.add_row(escape("max gap [mm] (< 0: contact penetration)"), f"{out['max_gap_mm']:.3f}", f"{1e3 * mon.gap_threshold:g}")
    t.add_row(escape("max tracking error [rad]"), f"{out['max_tracking_error_rad']:.2e}", "")
    t.add_row("collisions", ", ".join(out["collisions"]) or "none", "")
    t.add_row("events", ", ".join(f"{k} @ {v:.3f} s" for k, v in out["events"].items()) or "none", "")
    t.add_row(escape("simulated / wall time [s]"), f"{out['sim_s']:.2f} / {out['wall_s']:.2f}", "")
    Console().print(t)
