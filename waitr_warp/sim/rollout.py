"""Closed-loop rollout: the controller tracks a reference in a SimWorld while a TrialMonitor watches.

:func:`simulate_plan` is the MuJoCo side of a plan's certificate check (``planning/certify.py`` has the
PZ side): the arm follows q_d(t; k) with the object as a free body on the tray, then holds.
:func:`run_robust_tracking` tracks a reference with the robust controller of ``tracking/control.py`` and
checks Lemma 5's bounds at every step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from waitr_warp.model.robot import ExtendedArm, InertialParams
from waitr_warp.model.uncertainty import InertialIntervals
from waitr_warp.planning.plan import plan_reference
from waitr_warp.scenes.scenario import ControllerSettings
from waitr_warp.tracking.control import BatchController, armour_input_bound, derived_input_bound, theta_of

from .control import ComputedTorque
from .monitor import TrialMonitor
from .world import SimWorld


def run_tracking(
    world: SimWorld,
    controller: Callable,
    reference: Callable,
    duration: float,
    monitor: TrialMonitor | None = None,
    on_step: Callable | None = None,
) -> TrialMonitor:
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


def simulate_plan(
    arm: ExtendedArm, q0, qd0, qdd0, k_scale, k, t_f, hold: float = 0.3, timestep: float = 0.001, controller=None, obstacles=()
) -> dict:
    """Follow the desired trajectory q_d(t; k) in MuJoCo with the object free on the tray, then hold.

    The arm starts on the plan (q0, qd0) with the object at rest relative to the tray; torques come
    from ``controller`` (default :class:`~waitr_warp.sim.control.ComputedTorque` on the nominal
    model with the object welded: it cancels the dynamics while the object does not slide).

    Returns:
        The TrialMonitor summary (max_slip_m, max_tilt_rad, max_gap_m, events, first_event, failed,
        ...) plus ``max_tracking_error_rad`` (max |q - q_d| over the run), ``max_velocity_error_rad_s``
        (max |qd - qd_d|), ``max_abs_tau`` (n_q,) [N m] and ``duration_s``.
    """
    ref = plan_reference(q0, qd0, qdd0, k_scale, k, t_f)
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


# --------------------------------------------------------------------------------------------------
# MuJoCo rollout with true parameters


@dataclass
class TrackingBoundEvent:
    """A breach of Lemma 5's guarantees at one step.

    Attributes:
        kind: "position" (|e_j| > eps_p), "velocity" (|e_dot_j| > eps_v) or "lyapunov" (V > V_M, true M).
        time [s]; joint (-1 for "lyapunov"); value; limit.
    """

    kind: str
    time: float
    joint: int
    value: float
    limit: float


@dataclass
class RobustTrackingResult:
    """Per-step records of :func:`run_robust_tracking` (index k: the state at t[k], before step k).

    Attributes:
        t (K,); e, e_dot, v, w_M, u (K, n_q); V (true M), V_sup, V_nominal, v_norm, lam (K,).
        events: TrackingBoundEvent list (every breaching step and joint). monitor: TrialMonitor of
            the object (slip/tip/lift-off, limits). settings: the ControllerSettings checked.
    """

    t: np.ndarray
    e: np.ndarray
    e_dot: np.ndarray
    V: np.ndarray
    V_sup: np.ndarray
    V_nominal: np.ndarray
    v: np.ndarray
    v_norm: np.ndarray
    lam: np.ndarray
    w_M: np.ndarray
    u: np.ndarray
    settings: ControllerSettings
    events: list = field(default_factory=list)
    monitor: object = None

    @property
    def tracking_bound(self) -> list:
        """The breach events (alias of ``events``)."""
        return self.events

    @property
    def ok(self) -> bool:
        return not self.events

    def ratios(self) -> dict:
        """max |e|/eps_p, max |e_dot|/eps_v, max V/V_M, max |v_j| / ARMOUR bound, max lambda / derived bound."""
        s = self.settings
        ab = np.stack([armour_input_bound(s, w) for w in self.w_M])
        db = np.array([derived_input_bound(s, w) for w in self.w_M])
        return dict(
            e=float(np.abs(self.e).max() / s.eps_p),
            e_dot=float(np.abs(self.e_dot).max() / s.eps_v),
            V=float(self.V.max() / s.V_M),
            v_armour=float((np.abs(self.v) / ab).max()),
            v_derived=float((np.abs(self.v).max(1) / db).max()),
        )


def run_robust_tracking(
    world_or_arm,
    intervals: InertialIntervals,
    settings: ControllerSettings,
    reference: Callable,
    duration: float,
    true_params: InertialParams | None = None,
    dt: float = 0.001,
    controller=None,
    obstacles=(),
    stop_on_breach: bool = False,
) -> RobustTrackingResult:
    """Track ``reference`` in MuJoCo with the robust controller and check Lemma 5 at every step.

    Args:
        world_or_arm: an ExtendedArm (a SimWorld with ``true_params`` is built, step ``dt``) or a
            SimWorld (its ``params`` are the truth unless ``true_params`` is given; ``dt`` ignored).
        reference: t [s] -> (q_d, qd_d, qdd_d), each (n_q,). The arm starts on it: q(0) = q_d(0),
            qd(0) = qd_d(0), the object at rest on the tray.
        true_params: the parameters MuJoCo simulates (arm.nominal when None) and V is evaluated with.
        controller: one with ``step`` and ``lyapunov`` (default: BatchController(arm, intervals, settings)).
        stop_on_breach: end the rollout at the first step with a tracking_bound event.
    Returns:
        RobustTrackingResult; its events list breaches of |e_j| <= eps_p, |e_dot_j| <= eps_v and
        V <= V_M (``settings``' eps_p, eps_v, V_M).
    """
    q0, qd0, _ = reference(0.0)
    if isinstance(world_or_arm, SimWorld):
        world = world_or_arm
        arm = world.arm
        true_params = true_params if true_params is not None else world.params
    else:
        arm = world_or_arm
        true_params = true_params if true_params is not None else arm.nominal
        world = SimWorld(arm, obstacles, q0=q0, timestep=dt, params=true_params)
    world.reset(np.asarray(q0, float), np.asarray(qd0, float))
    ctrl = controller or BatchController(arm, intervals, settings)
    mon = TrialMonitor()
    n_steps = int(round(duration / world.model.opt.timestep))
    rec = {k: [] for k in ("t", "e", "e_dot", "V", "V_sup", "V_nominal", "v", "v_norm", "lam", "w_M", "u")}
    events = []
    theta_true = theta_of(true_params)
    for k in range(n_steps + 1):
        t = world.time
        q_d, qd_d, qdd_d = reference(t)
        u, info = ctrl.step(world.q, world.qd, q_d, qd_d, qdd_d)
        V = ctrl.lyapunov(info, theta_true)
        row = {**info, "t": t, "V": V, "u": u}
        for key, vals in rec.items():
            vals.append(row[key])
        for j in np.flatnonzero(np.abs(info["e"]) > settings.eps_p):
            events.append(TrackingBoundEvent("position", t, int(j), float(info["e"][j]), settings.eps_p))
        for j in np.flatnonzero(np.abs(info["e_dot"]) > settings.eps_v):
            events.append(TrackingBoundEvent("velocity", t, int(j), float(info["e_dot"][j]), settings.eps_v))
        if V > settings.V_M:
            events.append(TrackingBoundEvent("lyapunov", t, -1, V, settings.V_M))
        if k == n_steps or (stop_on_breach and events):
            break
        world.step(u)
        mon.update(world.report())
    arr = {k: np.asarray(v) for k, v in rec.items()}
    return RobustTrackingResult(settings=settings, events=events, monitor=mon, **arr)
