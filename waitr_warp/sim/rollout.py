"""Closed-loop rollout: the controller tracks a reference in a SimWorld while a TrialMonitor watches.

:func:`simulate_plan` is the MuJoCo side of a plan's certificate check (``planning/certify.py`` has the
PZ side): the arm follows q_d(t; k) with the object as a free body on the tray, then holds.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from waitr_warp.model.robot import ExtendedArm
from waitr_warp.planning.plan import plan_reference

from .control import ComputedTorque
from .monitor import TrialMonitor
from .world import SimWorld


def run_tracking(world: SimWorld, controller: Callable, reference: Callable, duration: float,
                 monitor: TrialMonitor | None = None, on_step: Callable | None = None) -> TrialMonitor:
    """Step ``world`` for ``duration`` [s] from its current state.

    Args:
        controller: (q, qd, q_d, qd_d, qdd_d) -> tau (n_q,) [N m], e.g. ComputedTorque.
        reference: t [s] -> (q_d, qd_d, qdd_d), each (n_q,), e.g. Quintic.
        monitor: accumulates every step's report (a new TrialMonitor when None).
        on_step: optional callback(world, report) after each step.
    Returns:
        The monitor.
    """
    monitor = monitor if monitor is not None else TrialMonitor()
    n = int(round(duration / world.model.opt.timestep))
    for _ in range(n):
        q_d, qd_d, qdd_d = reference(world.time)
        world.step(controller(world.q, world.qd, q_d, qd_d, qdd_d))
        rep = world.report()
        monitor.update(rep)
        if on_step is not None:
            on_step(world, rep)
    return monitor


def tracking_error(world: SimWorld, reference: Callable) -> float:
    """max |q - q_d(t)| at the world's current time [rad]."""
    return float(np.abs(world.q - reference(world.time)[0]).max())


def simulate_plan(arm: ExtendedArm, q0, qd0, qdd0, kr, k, t_f, hold: float = 0.3, timestep: float = 0.001,
                  controller=None, obstacles=()) -> dict:
    """Follow the desired trajectory q_d(t; k) in MuJoCo with the object free on the tray, then hold.

    The arm starts on the plan (q0, qd0) with the object at rest relative to the tray; torques come
    from ``controller`` (default :class:`~waitr_warp.sim.control.ComputedTorque` on the nominal
    model with the object welded: it cancels the dynamics while the object does not slide).

    Returns:
        The TrialMonitor summary (max_slip_m, max_tilt_rad, max_gap_m, events, first_event, failed,
        ...) plus ``max_tracking_error_rad`` (max |q - q_d| over the run), ``max_velocity_error_rad_s``
        (max |qd - qd_d|), ``max_abs_tau`` (n_q,) [N m] and ``duration_s``.
    """
    ref = plan_reference(q0, qd0, qdd0, kr, k, t_f)
    world = SimWorld(arm, obstacles, np.asarray(q0, float), timestep=timestep)
    world.reset(np.asarray(q0, float), np.asarray(qd0, float))
    ctrl = controller if controller is not None else ComputedTorque(arm)
    err = [0.0, 0.0]
    tau_max = np.zeros(arm.n_q)

    def track(w, rep):
        q_d, qd_d, _ = ref(rep.time)
        err[0] = max(err[0], float(np.abs(rep.q - q_d).max()))
        err[1] = max(err[1], float(np.abs(rep.qd - qd_d).max()))
        np.maximum(tau_max, np.abs(rep.tau), out=tau_max)

    mon = run_tracking(world, ctrl, ref, t_f + hold, TrialMonitor(), on_step=track)
    s = mon.summary()
    s["max_tracking_error_rad"] = err[0]
    s["max_velocity_error_rad_s"] = err[1]
    s["max_abs_tau"] = tau_max.tolist()
    s["duration_s"] = world.time
    return s
