"""NoT on a study world (the ``not+graph`` / ``not+sl`` methods of ``waitr study``): one trial record.

The controller tracks the waypoints the high-level planner gives (:func:`waitr_warp.planning.hlp.make_hlp`),
with the carried object, in the same MuJoCo world, true parameters and monitor as a WAITR trial
(:func:`waitr_warp.trials.run.trial_process`); the record has the same fields. NoT has no certificate: a
trial's violations are only what the physics shows (slip, tip, lift-off, collisions with the
obstacles it does not know about, joint limits).

Each iteration asks the HLP for the next waypoint from the end of the current segment, and appends a
rest-to-rest quintic joint-space segment to it (:class:`JointPathReference`). The NoT task reference
is the object COM pose of that joint path (forward kinematics: position, orientation, twist and
acceleration), and the posture task in the null space holds the joint path itself (the 1-D
self-motion of the 7-joint arm would otherwise leave the HLP's collision-free path). A segment's
duration is the shortest that keeps every joint at <= ``SPEED_FRACTION`` of its velocity limit and
the object's horizontal acceleration at <= ``ACCEL_FRACTION`` mu g; below mu g the adaptive tilting
function (eq. 10) gives no tilt, so the tray is kept on the path's own orientation.

Outcomes: "goal" (at rest within the goal tolerance, no violation), "iteration_limit" (the protocol's
cap on waypoints reached), "violation" (a monitor event), "error" (the simulator diverged, the
controller returned a non-finite torque or the QP had no solution). NoT never stops on purpose, so
there is no "safe_stop".
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from waitr_warp.model.joint_space import wrap_diff
from waitr_warp.model.uncertainty import sample_params
from waitr_warp.planning.hlp import make_hlp
from waitr_warp.reactive.model import LWA, NotModel, Weights
from waitr_warp.reactive.motions import quintic
from waitr_warp.reactive.osc import NotController
from waitr_warp.sim.monitor import TrialMonitor
from waitr_warp.sim.world import SimWorld
from waitr_warp.trials.protocol import final_outcome
from waitr_warp.trials.run import TrialConfig, TrialFault, resolve_protocol, sim_fault, summary_stats

SPEED_FRACTION = 0.5  # peak joint speed of a segment / velocity limit
ACCEL_FRACTION = 0.5  # peak horizontal object acceleration of a segment / (mu g)
TORQUE_FRACTION = 0.7  # peak inverse-dynamics torque of a segment / torque limit
JOINT_GAINS = (100.0, 20.0)  # posture task on the joint path: kp [1/s^2], kd [1/s]
# W3 (task-force effort): Table I's 0.025 suits the iiwa; the Gen3's task inertia at the object reaches
# ~1e3 kg in the study's configurations, and 0.025 ||F||^2 then biases the task acceleration by up to
# 5 m/s^2 (measured: the object 0.15 m and the joints 1.5 rad off the path in 3 s); 1e-4 removes the bias
FORCE_WEIGHT = 1e-4
# singularity-robust task inertia (NotModel.task_damping): the graph HLP's Gen3 paths cross the
# elbow singularity (joint 4 through 0, arm stretched); with the exact task inertia the task force
# there holds the elbow on the wrong branch and the joints leave the path by 1.6 rad in 5 s
# (random_0_000, osc and not alike); 1e-3 caps the task inertia at 1e3 kg and hands the singular
# direction to the joint posture task (max joint error 0.017 rad on that path)
TASK_DAMPING = 1e-3
MIN_SEGMENT = 0.3  # [s]
SETTLE = 0.3  # [s] simulated at the goal after the last segment


class JointPathReference:
    """A chain of rest-to-rest quintic joint segments and the object COM trajectory along it.

    Args:
        model: NoT model (its Pinocchio model gives the forward kinematics). q0: (n,) start [rad].
    Call: ``ref(t)`` -> (p (3,), R (3, 3), twist (6,), acceleration (6,)) of the object COM at t [s],
    world axes; ``ref.joint(t)`` -> (q, qd, qdd) (n,) each. After the last segment: held at its end.
    """

    def __init__(self, model: NotModel, q0):
        self.model = model
        self._pd = model.pin_model.createData()
        self.starts = [0.0]  # segment start times [s]; the last entry is the path's end
        self.nodes = [np.asarray(q0, float).copy()]
        self._cache = (None, None)

    @property
    def end_time(self) -> float:
        return self.starts[-1]

    @property
    def end(self) -> np.ndarray:
        return self.nodes[-1]

    def append(self, q_next, duration: float):
        self.nodes.append(np.asarray(q_next, float).copy())
        self.starts.append(self.starts[-1] + float(duration))

    def joint(self, t: float):
        c = self._cache
        if c[0] == t:
            return c[1]
        st = self.starts
        if len(st) < 2 or t >= st[-1]:
            z = np.zeros_like(self.nodes[-1])
            out = (self.nodes[-1], z, z)
        else:
            i = max(0, int(np.searchsorted(st, t, side="right")) - 1)
            out = quintic(t - st[i], st[i + 1] - st[i], self.nodes[i], self.nodes[i + 1])
        self._cache = (t, out)
        return out

    def task_state(self, q, qd, qdd):
        """Object COM (p, R, twist, classical acceleration) at the joint state (q, qd, qdd)."""
        pm, pd, f = self.model.pin_model, self._pd, self.model.frame_task
        pin.forwardKinematics(pm, pd, q, qd, qdd)
        pin.updateFramePlacements(pm, pd)
        T = pd.oMf[f]
        tw = pin.getFrameVelocity(pm, pd, f, LWA).vector
        acc = pin.getFrameClassicalAcceleration(pm, pd, f, LWA).vector
        return T.translation.copy(), T.rotation.copy(), tw, acc

    def __call__(self, t: float):
        return self.task_state(*self.joint(t))


def segment_duration(model: NotModel, ref: JointPathReference, q_a, q_b, samples: int = 21) -> float:
    """Shortest duration [s] of the quintic q_a -> q_b (n,) within the speed, acceleration and torque
    fractions.

    Joint speed peaks at 1.875 |dq| / T. Along a time-scaled path the object's acceleration is exactly
    (its value at T = 1) / T^2, so the horizontal bound holds for T >= sqrt(a_1 / (ACCEL_FRACTION mu g)),
    a_1 the largest horizontal acceleration over ``samples`` points of the unit-time segment; likewise
    the inverse-dynamics torque is g(q) + d_1 / T^2 (d_1 its velocity/acceleration part at T = 1), within
    TORQUE_FRACTION of the limit L for T^2 >= |d_1| / (TORQUE_FRACTION L - |g|) (arm + tray model; a
    joint whose gravity load alone exceeds the fraction gets the time that keeps d_1 / T^2 below 5% of L).
    """
    dq = np.asarray(q_b, float) - np.asarray(q_a, float)
    t_v = 1.875 * float(np.max(np.abs(dq) / (SPEED_FRACTION * model.qd_limit)))
    pm, pd = model.pin_model, ref._pd
    a1, t2 = 0.0, 0.0
    L = model.tau_limit
    for s in np.linspace(0.0, 1.0, samples):
        q, qd, qdd = quintic(s, 1.0, q_a, q_b)
        a = ref.task_state(q, qd, qdd)[3]
        a1 = max(a1, float(np.hypot(a[0], a[1])))
        g = pin.computeGeneralizedGravity(pm, pd, q).copy()
        d1 = pin.rnea(pm, pd, q, qd, qdd) - g
        room = np.where(TORQUE_FRACTION * L - np.abs(g) > 0.05 * L, TORQUE_FRACTION * L - np.abs(g), 0.05 * L)
        t2 = max(t2, float(np.max(np.abs(d1) / room)))
    t_a = float(np.sqrt(a1 / (ACCEL_FRACTION * model.mu * model.gravity)))
    return max(MIN_SEGMENT, t_v, t_a, float(np.sqrt(t2)))


def run_not_trial(world, cfg: TrialConfig = TrialConfig(), log=None) -> dict:
    """One NoT trial on ``world`` (a :class:`waitr_warp.scenes.scenario.World`), MuJoCo C at cfg.timestep.

    The controller runs every simulator step (1 kHz at the default 1 ms). Returns the JSON-ready record
    (the fields of :func:`waitr_warp.trials.run.trial_process`; ``planning_times_s`` are the per-waypoint HLP
    + segment timing times, ``control_time_s`` the per-step controller times).
    """
    t_wall = time.perf_counter()
    arm = world.arm
    cont = ~np.isfinite(arm.lower)
    # nominal parameters (as WAITR's controller model)
    model = NotModel(arm, dt=cfg.timestep, weights=Weights(force=(FORCE_WEIGHT,) * 6), task_damping=TASK_DAMPING)
    hlp = make_hlp(cfg.hlp, world)
    rng = np.random.default_rng(world.seed if cfg.seed is None else cfg.seed)
    params = sample_params(world.intervals, rng) if cfg.true_params == "sample" else arm.nominal
    proto = resolve_protocol(world, cfg)
    max_it, tol = proto["max_iterations"], proto["goal_tolerance"]
    sim = SimWorld(arm, world.obstacles, q0=world.q_start, timestep=cfg.timestep, params=params)
    ref = JointPathReference(model, world.q_start)
    ctrl = NotController(model, ref, joint_posture=ref.joint, joint_gains=JOINT_GAINS)
    ctrl.reset(world.q_start)
    monitor = TrialMonitor()
    plan_times, ctrl_times = [], []
    iterations = 0
    outcome, stop_reason, error = "iteration_limit", "", None
    max_e = max_ed = max_v = 0.0
    rep = last = sim.report()
    try:
        why = sim_fault(rep)
        if why:
            raise TrialFault("sim_diverged", 0.0, why)
        reached = False
        while iterations < max_it:
            t0 = time.perf_counter()
            q_a = ref.end
            w = hlp.waypoint(q_a, world.q_goal)
            w = q_a + wrap_diff(w - q_a, cont)
            if np.abs(wrap_diff(world.q_goal - w, cont)).max() <= tol:
                w = q_a + wrap_diff(world.q_goal - q_a, cont)  # the last segment ends on the goal itself
                reached = True
            ref.append(w, segment_duration(model, ref, q_a, w))
            plan_times.append(time.perf_counter() - t0)
            iterations += 1
            if log:
                log(iterations, w)
            t_end = ref.end_time + (SETTLE if reached else 0.0)
            while rep.time < t_end - 0.5 * cfg.timestep:
                c0 = time.perf_counter()
                try:
                    tau = ctrl(rep.time, rep.q, rep.qd)
                except RuntimeError as e:  # the QP returned no solution
                    raise TrialFault("controller_nonfinite", rep.time, str(e)) from e
                ctrl_times.append(time.perf_counter() - c0)
                if not np.all(np.isfinite(tau)):
                    raise TrialFault("controller_nonfinite", rep.time, f"torque {tau.tolist()} at q {rep.q.tolist()}")
                q_r, qd_r, _ = ref.joint(rep.time)
                max_e = max(max_e, float(np.abs(wrap_diff(q_r - rep.q, cont)).max()))
                max_ed = max(max_ed, float(np.abs(qd_r - rep.qd).max()))
                try:
                    sim.step(tau)
                    rep = sim.report()
                except Exception as e:  # noqa: BLE001 - a simulator that raises ends the trial with its reason
                    raise TrialFault("sim_diverged", sim.time, f"the simulator raised {type(e).__name__}: {e}") from e
                why = sim_fault(rep, last.time)
                if why:
                    raise TrialFault("sim_diverged", last.time, why)
                last = rep
                max_v = max(max_v, float(np.max(np.abs(rep.qd) / model.qd_limit)))
                monitor.update(rep)
                if monitor.failed:
                    break
            if monitor.failed:
                break
            if reached:
                outcome = "goal"
                break
        if outcome == "iteration_limit":
            stop_reason = f"iteration limit ({max_it}) reached"
    except TrialFault as f:
        error = {"kind": f.kind, "time": f.time, "detail": f.detail}
        stop_reason = f"{f.kind} at t = {f.time:.4f} s: {f.detail}"
    violations = [{"kind": e.kind, "time": e.time, "detail": e.detail} for e in monitor.events.values()]
    goal_dist = float(np.abs(wrap_diff(last.q - world.q_goal, cont)).max())
    if outcome == "goal" and goal_dist > tol:  # the arm did not get there (tracking error)
        outcome, stop_reason = "iteration_limit", f"path ended {goal_dist:.3g} rad from the goal (tolerance {tol:.3g})"
    outcome, stop_reason = final_outcome(outcome, stop_reason, violations, error)
    mon = monitor.summary()
    qp = ctrl.qp
    return {
        "world": world.name,
        "planner": cfg.planner,
        "hlp": cfg.hlp,
        "device": "cpu",
        "outcome": outcome,
        "error": error,
        "violations": violations,
        "iterations": iterations,
        "braking_iterations": 0,
        "stop_reason": stop_reason if outcome != "goal" else "",
        "planning_time_s": summary_stats(plan_times),
        "planning_times_s": [float(x) for x in plan_times],
        "planning_breakdown_median_s": {},
        "control_time_s": summary_stats(ctrl_times),
        "qp_solve_time_s": summary_stats([]) if qp is None else summary_stats(qp.wall_times[1:]),
        "max_slip_m": mon["max_slip_m"],
        "total_slip_m": mon["total_slip_m"],
        "max_drift_m": mon["max_drift_m"],
        "max_tilt_rad": mon["max_tilt_rad"],
        "max_gap_m": mon["max_gap_m"],
        "max_tracking_error_rad": max_e,
        "max_tracking_velocity_error_rad_s": max_ed,
        "eps_p": None,
        "eps_v": None,
        "controller": "not",
        "max_qd_over_limit": max_v,
        "goal_distance_rad": goal_dist,
        "final_speed_rad_s": float(np.abs(last.qd).max()),
        "protocol": proto,
        "sim_time_s": last.time,
        "wall_time_s": time.perf_counter() - t_wall,
    }
