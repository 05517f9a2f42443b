"""The numpy oracle of a trial's per-step tracking loop, for tests only.

:class:`ReferenceTracker` is :class:`waitr_warp.trials.run.PlanTracker` with the loop written plainly:
the plan from :func:`waitr_warp.planning.plan.plan_reference`, the tracking-bound check in numpy and any
controller callable (q, qd, q_d, qd_d, qdd_d) -> u, e.g. the numpy :class:`oracle.control.RobustController`.
The production loop (one ``BatchController.track`` launch per step) is compared against it.
"""

from __future__ import annotations

import numpy as np

from waitr_warp.model.joint_space import wrap_diff
from waitr_warp.options import ControllerOptions
from waitr_warp.planning.plan import plan_reference
from waitr_warp.sim.monitor import TrialMonitor
from waitr_warp.trials.run import PlanTracker, TrialFault, sim_fault, tracking_event

from .control import RobustController


class ReferenceTracker(PlanTracker):
    """PlanTracker's per-step loop on any controller callable (PlanTracker's arguments)."""

    def execute(self, state, k, duration, t_in=0.0):
        cont, eps_p, eps_v, tracking, monitor = self.cont, self.eps_p, self.eps_v, self.tracking, self.monitor
        controller = self.controller
        ref = plan_reference(*state, self.k_scale, k, self.t_f)
        rep = self.rep
        t0 = rep.time - t_in
        monitor.new_plan(rep.time)  # plan boundary: per-plan slide reporting (TrialMonitor.plan_slips)
        for _ in range(int(round(duration / self.timestep))):
            rep = self.rep
            q_d, qd_d, qdd_d = ref(rep.time - t0)
            q, qd = rep.q, rep.qd
            ew = wrap_diff(q_d - q, cont)
            e = np.abs(ew).max()
            ed = np.abs(qd_d - qd).max()
            rr = np.abs(qd_d - qd + self.K_r * ew).max()
            tracking["max_e"] = max(tracking["max_e"], float(e))
            tracking["max_edot"] = max(tracking["max_edot"], float(ed))
            tracking["max_r"] = max(tracking["max_r"], float(rr))
            if tracking["event"] is None and (e > eps_p or ed > eps_v or rr > self.eps_r):
                tracking["event"] = tracking_event(rep.time, e, ed, rr, eps_p, eps_v, self.eps_r)
            u = controller(q, qd, q_d, qd_d, qdd_d)
            if not np.all(np.isfinite(u)):
                raise TrialFault("controller_nonfinite", rep.time, f"torque {np.asarray(u).tolist()} at q {q.tolist()}")
            rep = self.rep = yield u
            why = sim_fault(rep, self.last.time)
            if why:
                raise TrialFault("sim_diverged", self.last.time, why)
            self.last = rep
            monitor.update(rep)


def numpy_controller(world, options=None):
    """The world's numpy RobustController (``options``' V_M override) as a callable -> u."""
    opts = ControllerOptions() if options is None else options
    ctrl = RobustController(world.arm, world.intervals, opts.settings(world.controller))
    return lambda *x: ctrl.step(*x)[0]


def make_reference_tracker(setup, rep) -> ReferenceTracker:
    """trials.run.make_tracker with the oracle: the numpy controller and loop (monkeypatch it in)."""
    return ReferenceTracker(
        numpy_controller(setup.world, ControllerOptions.for_trial(setup.cfg)),
        TrialMonitor(),
        setup.cont,
        setup.eps_p,
        setup.eps_v,
        setup.k_scale,
        setup.t_f,
        setup.cfg.timestep,
        rep,
        eps_r=setup.eps_r,
        K_r=setup.K_r,
    )
