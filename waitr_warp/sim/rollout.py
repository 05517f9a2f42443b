"""Closed-loop rollout: the controller tracks a reference in a SimWorld while a TrialMonitor watches."""

from __future__ import annotations

from typing import Callable

import numpy as np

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
