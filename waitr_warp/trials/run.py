"""One closed-loop trial (WAITR Alg. 3): receding-horizon planning, robust tracking in MuJoCo.

Each iteration plans the next trajectory from the current plan's desired state at t_p (Remark 6)
while the arm tracks the current plan for t_p. When no plan is certified in time, the arm executes
the current plan's braking tail (every plan ends at rest at t_f) and the trial counts a safe stop;
it then plans again from rest, and ends after ``max_failures`` consecutive failures. Violations are
measured in the physics (object pose relative to the tray, contacts, limits, tracking bounds), never
taken from the planner's model.

Outcomes (``OUTCOMES``): "goal", "safe_stop", "violation" (a physics-measured failure, in
``violations``) and "error": the trial could not be completed as an experiment, and its result
says why in ``error`` = {"kind", "time", "detail"} and ``stop_reason``. Error kinds (``ERROR_KINDS``):

- "sim_diverged": the simulator's state stopped being physics (NaN/inf/huge values, MuJoCo's
  instability warnings and auto-reset, time running backwards; see :func:`sim_fault`). The trial
  ends at that step; everything measured before it (violations included) is kept, but the trial
  counts as an error, not as a goal, safe stop or violation: the physics after the fault is unknown.
- "controller_nonfinite": the controller returned a NaN/inf torque from a finite state.
- "exception" / "worker_crashed" / "trial_timeout": set by the study driver
  (:mod:`waitr_warp.trials.study`) when a trial raised, its worker process died or it overran its time.

A planner that raises inside an iteration does not end the trial: that iteration fails with status
"planner_error" (the arm brakes as for any failed iteration), since an uncertified plan is never
executed.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from waitr_warp.checks import GOAL_TOLERANCE_MIN
from waitr_warp.errors import InputError, reject_removed
from waitr_warp.kernels.robust import S_E, S_ED, S_FINITE, S_R
from waitr_warp.model.joint_space import wrap_diff
from waitr_warp.model.uncertainty import sample_params
from waitr_warp.options import CONTROLLER, PLANNER, ControllerOptions, PlannerOptions
from waitr_warp.planning.hlp import make_hlp
from waitr_warp.planning.plan import desired_state
from waitr_warp.planning.planner import Planner
from waitr_warp.sim.monitor import TrialMonitor
from waitr_warp.sim.world import SimWorld
from waitr_warp.tracking.control import BatchController
from waitr_warp.trials.protocol import final_outcome

OUTCOMES = ("goal", "safe_stop", "violation", "error")
ERROR_KINDS = ("sim_diverged", "controller_nonfinite", "exception", "worker_crashed", "trial_timeout")
VIOLATION_KINDS = ("slip", "tip", "lift_off", "collision", "torque_limit", "joint_limit", "velocity_limit", "tracking_bound")


@dataclass
class TrialConfig:
    """Settings of one trial.

    Attributes:
        planner: "waitr" or "armour" (no contact constraints). hlp: "sl" or "graph".
        device: Warp device. max_failures: consecutive failed iterations that end the trial with a
            safe stop, max_iterations: planning iterations before the trial ends at its cap (each None:
            the world's [planner] value, else the protocol's for the HLP, waitr_warp.trials.protocol).
        goal_tolerance [rad]: largest per-joint distance (wrapped) to q_goal, at rest, that counts as
            reached (None: the world's).
        V_M: planner/controller Lyapunov bound override (None keeps the world's).
        time_limit: per-iteration planning budget [s] (None: the world's t_plan).
        true_params: "sample" (drawn in [Delta] from the world's seed) or "nominal".
        timestep: MuJoCo step [s]. nmono: PZ term budget of the planner (8 suits k ranges of a few
            degrees; larger k ranges keep more k-monomials sliceable with 16-32).
        error_layer: the tracking errors in the PZ-RNEA: "off" (independent radii), "er" or "box"
            (the dense affine error layer, (e, r) or (e, e_dot) factors; see
            :func:`waitr_warp.reachability.reach.make_data`): "er" with nmono 10 certifies V_M = 0.015
            with the authors' k range (docs/error_factors.md).
        hessian: the planner's IPOPT Hessian, "cost" or "lbfgs" (waitr_warp.planning.nlp.HESSIANS).
        solver: the planner's NLP solver, "ipopt" or "device" (waitr_warp.planning.device_solver).
    """

    planner: str = "waitr"
    hlp: str = "sl"
    device: str = "cpu"
    max_failures: int | None = None
    max_iterations: int | None = None
    goal_tolerance: float | None = None
    V_M: float | None = PLANNER.V_M
    time_limit: float | None = PLANNER.time_limit
    true_params: str = "sample"
    timestep: float = 0.001
    seed: int | None = None
    nmono: int = PLANNER.nmono
    error_layer: str = PLANNER.error_layer
    hessian: str = PLANNER.hessian
    solver: str = PLANNER.solver

    def __post_init__(self):
        from waitr_warp import api_checks

        api_checks.trial_config(self)  # every field in its range, InputError naming it

    def planner_options(self) -> PlannerOptions:
        """The trial's planner options, resolved once (its planner, the lockstep groups and the record take them)."""
        return PlannerOptions(
            nmono=self.nmono,
            error_layer=self.error_layer,
            hessian=self.hessian,
            solver=self.solver,
            V_M=self.V_M,
            time_limit=self.time_limit,
            contact=self.planner == "waitr",
        )


class TrialFault(Exception):
    """Ends a trial as outcome "error" (raised inside :func:`trial_process`, never escapes it)."""

    def __init__(self, kind: str, time: float, detail: str):
        super().__init__(f"{kind} at t = {time:.4f} s: {detail}")
        self.kind, self.time, self.detail = kind, float(time), detail


def sim_fault(rep, t_prev: float | None = None) -> str:
    """Why the StepReport ``rep`` is not a usable state ("" if it is): the simulator's own ``fault``
    (MuJoCo warnings), a non-finite time, q, qd or object measurement, or time not advancing
    (MuJoCo's auto-reset sets it back to 0)."""
    why = getattr(rep, "fault", "") or ""
    if why:
        return why
    q, qd, rel = rep.q, rep.qd, rep.rel
    # fast path: everything finite (a sum of squares overflowing is decided by the detailed check)
    if not (
        isinstance(q, np.ndarray)
        and isinstance(qd, np.ndarray)
        and isinstance(rel, np.ndarray)
        and math.isfinite(rep.time + rep.slip + rep.tilt + rep.gap + (q @ q) + (qd @ qd) + (rel @ rel))
    ):
        why = _nonfinite(rep)
        if why:
            return why
    if t_prev is not None and not rep.time > t_prev:
        return f"time went from {t_prev:.4f} s to {rep.time:.4f} s (a simulator reset)"
    return ""


def _nonfinite(rep) -> str:
    """sim_fault's detailed finiteness checks."""
    if rep.q is None or rep.qd is None:
        return "the report carries no joint state"
    for name in ("q", "qd"):
        x = np.asarray(getattr(rep, name), float)
        if not np.all(np.isfinite(x)):
            return f"non-finite {name} {x.tolist()}"
    for name in ("time", "slip", "tilt", "gap"):
        if not np.isfinite(getattr(rep, name)):
            return f"non-finite {name}"
    if rep.rel is not None and not np.all(np.isfinite(rep.rel)):
        return "non-finite object pose"
    return ""


def failed_plan(status: str, reason: str):
    """A PlanResult with no plan: ``status`` and ``reason`` (a planner that raised, in the trial and lockstep drivers)."""
    from waitr_warp.planning.nlp import PlanResult

    return PlanResult(k=None, status=status, reason=reason)


def make_controller(world, params, options: ControllerOptions = CONTROLLER):
    """The robust passivity controller (Lemma 5) of one world: (controller, kind).

    A :class:`~waitr_warp.tracking.control.BatchController` of nworld = 1 with the world's intervals and
    controller settings (``options``' V_M override): a callable (q, qd, q_d, qd_d, qdd_d) -> u with
    ``set_plan``/``track``, the closed-loop path of :func:`trial_process`. ``params`` (the true inertial
    parameters) are the simulator's, not the controller's."""
    if not isinstance(options, ControllerOptions):
        raise TypeError(
            f"make_controller: options must be a ControllerOptions, got {options!r} (the V_M override is ControllerOptions.V_M)"
        )
    return BatchController(world.arm, world.intervals, options.settings(world.controller), options=options), "robust"


def summary_stats(x):
    """{median, p95, max} of a list of times [s] (None each when empty), as the trial records store them."""
    if not x:
        return {"median": None, "p95": None, "max": None}
    a = np.asarray(x)
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def plan_timing_fields(compute, latency=(), batch_size=(), batch_s=()) -> dict:
    """A trial record's planning-time fields (issue 25 item 6), from per-iteration lists.

    ``planning_time_s`` / ``planning_times_s``: the compute the trial's own plans took [s] (its share of
    a batched call, see :func:`waitr_warp.trials.lockstep.share_times`; a one-trial planner's whole
    call): what one robot's planner would take, the figure beside the paper's. Apart from it:
    ``planning_latency_s`` / ``planning_latencies_s``, the wall time [s] the driver made the trial wait
    from its request to the answer (queueing and the whole batch included); ``planning_batch_size``
    (median, max worlds planned together) and ``planning_batch_time_s`` (the batch calls' wall [s]).
    A PlanResult whose ``times`` carry no ``compute`` / ``latency`` / ``batch_s`` (one trial's own
    planner) counts its ``total`` for each, batch size 1.
    """
    sizes = [float(x) for x in batch_size]
    return {
        "planning_time_s": summary_stats(compute),
        "planning_times_s": [float(x) for x in compute],
        "planning_latency_s": summary_stats(latency),
        "planning_latencies_s": [float(x) for x in latency],
        "planning_batch_size": {"median": float(np.median(sizes)) if sizes else None, "max": max(sizes, default=None)},
        "planning_batch_time_s": summary_stats(batch_s),
    }


def resolve_protocol(world, cfg: TrialConfig, planner=None, k_scale=None) -> dict:
    """The settings a trial runs with: the config's overrides, else the world's [planner] values, else
    the protocol's (waitr_warp.trials.protocol). Stored in the trial record as ``result["protocol"]``.
    k_range: ``k_scale`` (n_q,), else the planner model's, else the world's."""
    from waitr_warp.trials.protocol import method_protocol

    p, c, mp = world.planner, world.controller, method_protocol(cfg.hlp)
    pick = lambda *vals: next(v for v in vals if v is not None)  # noqa: E731
    for name in ("max_iterations", "max_failures"):
        v = getattr(cfg, name)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1):
            raise InputError("<api>", f"TrialConfig.{name}", v, "must be an integer >= 1")
    if cfg.goal_tolerance is not None and not (GOAL_TOLERANCE_MIN <= cfg.goal_tolerance <= np.pi):
        raise InputError(
            "<api>", "TrialConfig.goal_tolerance", cfg.goal_tolerance, f"must be in [{GOAL_TOLERANCE_MIN:g}, pi] rad"
        )
    return {
        "planner": cfg.planner,
        "hlp": cfg.hlp,
        "max_iterations": int(pick(cfg.max_iterations, p.max_iterations, mp.max_iterations)),
        "max_failures": int(pick(cfg.max_failures, p.max_failures, mp.max_failures)),
        "goal_tolerance": float(pick(cfg.goal_tolerance, p.goal_tolerance)),
        "t_plan": float(p.t_plan),
        "t_final": float(p.t_final),
        "n_intervals": int(p.n_intervals),
        "k_range": [
            float(x) for x in (k_scale if k_scale is not None else planner.m.kr_np if planner is not None else p.k_range)
        ],
        "V_M": float(pick(cfg.V_M, c.V_M)),
        "K_r": float(c.K_r),
        "sigma_m": float(c.sigma_m),
        "time_limit": float(pick(cfg.time_limit, p.t_plan)),
        "timestep": float(cfg.timestep),
        "nmono": int(cfg.nmono),
        "true_params": cfg.true_params,
        "hessian": cfg.hessian,
    }


class PlanTracker:
    """The per-step loop of a trial: track one plan at a time in the simulator (a generator protocol
    step per simulator step, see :func:`trial_process`), check the tracking bound and fold the
    reports into the monitor.

    Args:
        controller: a :class:`~waitr_warp.tracking.control.BatchController` of nworld = 1 (``set_plan``,
            ``track``, ``sc``); the numpy oracle of this loop is the tests' (tests/oracle/loop.py).
        monitor: the TrialMonitor. cont: (n_q,) continuous-joint mask (tracking errors wrapped).
        eps_p, eps_v: the tracking bounds. k_scale, t_f: the plans' k scale and final time.
        timestep [s]. rep: the current StepReport (already checked by sim_fault).
        eps_r: the bound on |r_j| = |e_dot_j + K_r e_j| that the dense (e, r) error layer assumes
            (inf: not checked; see :func:`tracking_eps_r`). K_r [1/s]: the controller's gain (TrialSetup's).
    Attributes:
        rep: the latest report; last: the latest that passed sim_fault; tracking: {"max_e",
        "max_edot", "event"} (the first tracking-bound breach, or None).
    """

    def __init__(
        self, controller, monitor, cont, eps_p, eps_v, k_scale, t_f, timestep, rep, eps_r: float = math.inf, K_r: float = 0.0
    ):
        self.controller, self.monitor, self.cont = controller, monitor, cont
        self.eps_r, self.K_r = float(eps_r), float(K_r)
        self.eps_p, self.eps_v, self.k_scale, self.t_f, self.timestep = eps_p, eps_v, k_scale, t_f, timestep
        self.rep = self.last = rep
        self.tracking = {"max_e": 0.0, "max_edot": 0.0, "max_r": 0.0, "event": None}
        self.fault: TrialFault | None = None  # how the last segment ended, when in a fault (drivers set it)
        self.controller_kind = "robust"

    def execute(self, state, k, duration, t_in=0.0):
        """Track the plan (state, k) from its time ``t_in`` for ``duration`` seconds of simulation: the plan
        evaluated, the tracking bound checked and the torque computed in one controller launch per step."""
        fast, tracking, eps_p, eps_v = self.controller, self.tracking, self.eps_p, self.eps_v
        fast.set_plan(*state, self.k_scale, k, self.t_f)
        sc = fast.sc[0]
        rep = self.rep
        t0 = rep.time - t_in
        self.monitor.new_plan(rep.time)
        steps = int(round(duration / self.timestep))
        max_e, max_ed, max_r, eps_r = tracking["max_e"], tracking["max_edot"], tracking["max_r"], self.eps_r
        update = self.monitor.update
        last = self.last
        try:
            for _ in range(steps):
                q = rep.q
                u = fast.track(rep.time - t0, q, rep.qd)
                e, ed, rr, finite = sc[S_E], sc[S_ED], sc[S_R], sc[S_FINITE]
                if e > max_e:
                    max_e = float(e)
                if ed > max_ed:
                    max_ed = float(ed)
                if rr > max_r:
                    max_r = float(rr)
                if (e > eps_p or ed > eps_v or rr > eps_r) and tracking["event"] is None:
                    tracking["event"] = tracking_event(rep.time, e, ed, rr, eps_p, eps_v, eps_r)
                if finite == 0.0:
                    raise TrialFault("controller_nonfinite", rep.time, f"torque {u.tolist()} at q {q.tolist()}")
                rep = self.rep = yield u.copy()
                why = sim_fault(rep, last.time)
                if why:
                    raise TrialFault("sim_diverged", last.time, why)
                last = self.last = rep
                update(rep)
        finally:
            tracking["max_e"], tracking["max_edot"], tracking["max_r"] = max_e, max_ed, max_r


def tracking_event(t: float, e, ed, rr, eps_p: float, eps_v: float, eps_r: float) -> dict:
    """The tracking_bound event of a step whose |e|, |e_dot| or |r| is over its bound."""
    detail = f"|e| = {e:.4g} (eps_p {eps_p:.4g}), |e_dot| = {ed:.4g} (eps_v {eps_v:.4g})"
    if math.isfinite(eps_r):
        detail += f", |r| = {rr:.4g} (eps {eps_r:.4g}, the er error layer's bound)"
    return {"kind": "tracking_bound", "time": t, "detail": detail}


@dataclass
class TrialSetup:
    """A trial's first request: build its simulator and tracker (:class:`PlanTracker` or a batched one).

    Attributes:
        world, cfg: the trial's World and TrialConfig. params: the true inertial parameters the
            simulator must use. eps_p [rad], eps_v [rad/s]: tracking bounds. k_scale: (n_q,) plan k scale
            [rad]. t_f: plan duration [s]. cont: (n_q,) continuous-joint mask. eps_r, K_r: the
            bound on |r| the trial's error layer assumes (inf: none) and the controller's gain
            (:func:`tracking_eps_r`).
    The answer is the trial's tracking state (a PlanTracker or the same attributes: ``rep``,
    ``last``, ``monitor``, ``tracking``, ``fault``, ``controller_kind``), ``rep`` the initial report.
    """

    world: object
    cfg: TrialConfig
    params: object
    eps_p: float
    eps_v: float
    k_scale: np.ndarray
    t_f: float
    cont: np.ndarray
    eps_r: float = math.inf
    K_r: float = 0.0


@dataclass
class PlanRequest:
    """Plan from the desired state (q0, qd0, qdd0) (n_q,) each towards ``waypoint`` (n_q,) [rad];
    answered with a :class:`~waitr_warp.planning.planner.PlanResult` (:func:`answer_plan` for one planner)."""

    q0: np.ndarray
    qd0: np.ndarray
    qdd0: np.ndarray
    waypoint: np.ndarray


@dataclass
class TrackRequest:
    """Track the plan (state = (q0, qd0, qdd0), k) from its time ``t_in`` [s] for ``duration`` [s] of
    simulation; answered with the trial's tracking state once the segment ran (its ``fault`` set,
    a TrialFault, when the segment ended in one)."""

    state: tuple
    k: np.ndarray
    duration: float
    t_in: float = 0.0


def answer_plan(planner, req: PlanRequest):
    """A one-world planner's answer to a PlanRequest (``plan(...)[0]``); a planner that raises fails the iteration
    ("planner_error")."""
    try:
        return planner.plan(req.q0, req.qd0, req.qdd0, req.waypoint, k_init=None)[0]
    except Exception as e:  # noqa: BLE001 - a planner that fails brakes, it never ends the trial unsafely
        return failed_plan("planner_error", f"{type(e).__name__}: {e}")


def tracking_bounds(world, cfg: TrialConfig) -> tuple[float, float, np.ndarray]:
    """(eps_p [rad], eps_v [rad/s], k_scale (n_q,) [rad]) of a trial: what its planner's model holds."""
    cs = ControllerOptions.for_trial(cfg).settings(world.controller)
    k_scale = np.array(np.broadcast_to(np.asarray(world.planner.k_range, float), (world.arm.n_q,)))
    return float(cs.eps_p), float(cs.eps_v), k_scale


def tracking_eps_r(world, cfg: TrialConfig) -> tuple[float, float]:
    """(eps_r, K_r): the bound on |r_j| = |e_dot_j + K_r e_j| [rad/s] the trial's planner assumes
    and the controller's K_r [1/s]. The dense (e, r) error layer (``error_layer="er"``) bounds the
    sets for |e_j| <= eps_p and |r_j| <= eps (ARMOUR eq. 10), which |e| <= eps_p, |e_dot| <= eps_v
    alone do not imply, so its trials check it (``ControllerOptions.check_r``); inf for the other layers."""
    opts = ControllerOptions.for_trial(cfg)
    return opts.eps_r(world.controller), float(opts.settings(world.controller).K_r)


def make_tracker(setup: TrialSetup, rep) -> PlanTracker:
    """The per-trial tracking state of :class:`TrialSetup` on a per-step simulator whose first report is ``rep``."""
    controller, kind = make_controller(setup.world, setup.params, ControllerOptions.for_trial(setup.cfg))
    trk = PlanTracker(
        controller,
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
    trk.controller_kind = kind
    return trk


def trial_logic(world, cfg: TrialConfig = TrialConfig(), log=None):
    """One trial (WAITR Alg. 3) as a generator of requests, the one trial logic of every driver.

    Protocol: yields a :class:`TrialSetup` (answer: the tracking state), then :class:`PlanRequest`
    (answer: a PlanResult) and :class:`TrackRequest` (answer: the tracking state after the segment)
    until it returns the JSON-ready result (StopIteration.value). Per iteration it asks for one plan
    and then tracks the current plan for t_p (the plan was computed while the arm moved on), so a
    driver can answer every live trial's PlanRequest in one batched call and then run every
    trial's segment together (:mod:`waitr_warp.trials.lockstep`); :func:`trial_process` answers one trial.
    """
    t_wall = time.perf_counter()
    arm = world.arm
    cont = ~np.isfinite(arm.lower)
    hlp = make_hlp(cfg.hlp, world, receding=True)
    rng = np.random.default_rng(world.seed if cfg.seed is None else cfg.seed)
    params = sample_params(world.intervals, rng) if cfg.true_params == "sample" else arm.nominal
    eps_p, eps_v, k_scale = tracking_bounds(world, cfg)
    t_p, t_f = world.planner.t_plan, world.planner.t_final
    proto = resolve_protocol(world, cfg, k_scale=k_scale)
    eps_r, K_r = tracking_eps_r(world, cfg)
    trk = yield TrialSetup(world, cfg, params, eps_p, eps_v, k_scale, t_f, cont, eps_r, K_r)
    max_it, max_fail, tol = proto["max_iterations"], proto["max_failures"], proto["goal_tolerance"]

    def execute(state, k, duration, t_in=0.0):
        done = yield TrackRequest(state, k, duration, t_in)
        if done.fault is not None:
            raise done.fault

    plan_times, latencies, batch_sizes, batch_times, breakdown = [], [], [], [], []
    iterations = braking = failures = 0
    outcome = "iteration_limit"
    stop_reason = ""
    z = np.zeros(arm.n_q)
    state = (world.q_start.copy(), z.copy(), z.copy())
    k_cur = None
    error = None
    monitor = trk.monitor
    try:
        why = sim_fault(trk.rep)
        if why:
            raise TrialFault("sim_diverged", trk.rep.time if np.isfinite(trk.rep.time) else 0.0, why)
        while iterations < max_it:
            q_from = desired_state(*state, k_scale, k_cur, t_p, t_f) if k_cur is not None else state
            q_now = q_from[0]
            waypoint = hlp.waypoint(q_now, world.q_goal)
            # unwrap the waypoint of continuous joints next to the current configuration
            waypoint = q_now + wrap_diff(waypoint - q_now, cont)
            res = yield PlanRequest(*q_from, waypoint)
            iterations += 1
            plan_times.append(res.times.get("compute", res.times.get("total", 0.0)))  # see plan_timing_fields
            latencies.append(res.times.get("latency", res.times.get("total", 0.0)))
            batch_sizes.append(res.times.get("batch_size", 1))
            batch_times.append(res.times.get("batch_s", res.times.get("total", 0.0)))
            breakdown.append(res.times)
            if log:
                log(iterations, res)
            if k_cur is not None:
                yield from execute(state, k_cur, t_p)  # the arm tracks the current plan while the next was planned
            if res.ok:
                failures = 0
                state, k_cur = tuple(np.array(x) for x in q_from), res.k
                q_end = desired_state(*state, k_scale, k_cur, t_f, t_f)[0]
                if np.abs(wrap_diff(q_end - world.q_goal, cont)).max() <= tol:
                    yield from execute(state, k_cur, t_f + 0.2)  # run the plan to rest at the goal
                    outcome = "goal"
                    break
            else:
                failures += 1
                braking += 1
                stop_reason = f"iteration {iterations}: {res.status} ({res.reason})"
                if k_cur is not None:
                    yield from execute(state, k_cur, t_f - t_p + 0.1, t_in=t_p)  # braking tail: the plan ends at rest
                    state = (desired_state(*state, k_scale, k_cur, t_f, t_f)[0], z.copy(), z.copy())
                    k_cur = None
                if failures >= max_fail:
                    outcome = "safe_stop"
                    stop_reason = f"{max_fail} consecutive failed plans; last: {stop_reason}"
                    break
            if monitor.failed:
                break
        if outcome == "iteration_limit" and iterations >= max_it:
            stop_reason = f"iteration limit ({max_it}) reached"
        if k_cur is not None and outcome != "goal" and not monitor.failed:
            yield from execute(state, k_cur, t_f + 0.1)  # the last certified plan, unexecuted so far, to rest
    except TrialFault as f:
        error = {"kind": f.kind, "time": f.time, "detail": f.detail}
        stop_reason = f"{f.kind} at t = {f.time:.4f} s: {f.detail}"
    last, tracking = trk.last, trk.tracking
    violations = [{"kind": e.kind, "time": e.time, "detail": e.detail} for e in monitor.events.values()]
    if tracking["event"] is not None:
        violations.append(tracking["event"])
    outcome, stop_reason = final_outcome(outcome, stop_reason, violations, error)
    q_final = last.q
    mon = monitor.summary()
    keys = sorted({k for b in breakdown for k in b})
    return {
        "world": world.name,
        "planner": cfg.planner,
        "hlp": cfg.hlp,
        "device": cfg.device,
        "outcome": outcome,
        "error": error,
        "violations": violations,
        "iterations": iterations,
        "braking_iterations": braking,
        "stop_reason": stop_reason if outcome != "goal" else "",
        **plan_timing_fields(plan_times, latencies, batch_sizes, batch_times),
        "planning_breakdown_median_s": {k: float(np.median([b.get(k, 0.0) for b in breakdown])) for k in keys},
        "max_slip_m": mon["max_slip_m"],
        "total_slip_m": mon["total_slip_m"],
        "max_drift_m": mon["max_drift_m"],
        "max_tilt_rad": mon["max_tilt_rad"],
        "max_gap_m": mon["max_gap_m"],
        "max_tracking_error_rad": tracking["max_e"],
        "max_tracking_velocity_error_rad_s": tracking["max_edot"],
        "eps_p": eps_p,
        "eps_v": eps_v,
        "controller": trk.controller_kind,
        "goal_distance_rad": float(np.abs(wrap_diff(q_final - world.q_goal, cont)).max())
        if q_final is not None
        else float("nan"),
        "final_speed_rad_s": float(np.abs(last.qd).max()) if q_final is not None else float("nan"),
        "protocol": proto,
        "options": {
            "planner": dataclasses.asdict(cfg.planner_options()),
            "controller": dataclasses.asdict(ControllerOptions.for_trial(cfg)),
        },
        "sim_time_s": last.time,
        "wall_time_s": time.perf_counter() - t_wall,
    }


def trial_process(world, cfg: TrialConfig = TrialConfig(), log=None, on_plan=None):
    """One trial as a per-step generator: :func:`trial_logic` answered by its own one-world Planner and
    :class:`PlanTracker`, so that a driver steps the simulator.

    Protocol: the first ``next()`` yields ("init", params) with the true inertial parameters the
    simulator must use; the driver then sends the initial StepReport. From then on the generator
    yields joint torques (n_q,) and receives the StepReport after each step (its ``q``, ``qd`` and
    ``time`` fields are read). Planning iterations run between steps. The generator returns the
    JSON-ready result (StopIteration.value). ``on_plan(planner, res, t)`` sees every iteration.

    Each plan is tracked with one Warp launch per step (``BatchController.track``: desired state, tracking
    measurements and torque); the numpy oracle of the same loop is the tests' (tests/oracle/).
    """
    planner = Planner([world], cfg.planner_options(), device=cfg.device)
    planner.warmup(world.q_start)  # kernel loads/compiles happen before the clock starts
    logic = trial_logic(world, cfg, log)
    setup = next(logic)
    rep = yield ("init", setup.params)
    trk = make_tracker(setup, rep)
    try:
        req = logic.send(trk)
        while True:
            if isinstance(req, PlanRequest):
                res = answer_plan(planner, req)
                if on_plan is not None:
                    on_plan(planner, res, trk.rep.time)
                req = logic.send(res)
            else:
                trk.fault = None
                try:
                    yield from trk.execute(req.state, req.k, req.duration, req.t_in)
                except TrialFault as f:
                    trk.fault = f
                req = logic.send(trk)
    except StopIteration as stop:
        return stop.value


def run_trial(world, cfg: TrialConfig = TrialConfig(), log=None, recorder=None, **removed) -> dict:
    """Run one trial in its own MuJoCo world; returns the JSON-ready result (outcome, violations,
    timing, maxima). ``recorder`` (waitr_warp.trials.record.Recorder) sees every step and iteration."""
    reject_removed("run_trial", removed)
    gen = trial_process(world, cfg, log, on_plan=None if recorder is None else recorder.plan)
    _, params = next(gen)
    sim = SimWorld(world.arm, world.obstacles, q0=world.q_start, timestep=cfg.timestep, params=params)
    report = sim.report
    try:
        u = gen.send(report())
        while True:
            try:
                sim.step(u)
                rep = report()
            except Exception as e:  # noqa: BLE001 - a simulator that raises ends the trial with its reason
                gen.throw(TrialFault("sim_diverged", sim.time, f"the simulator raised {type(e).__name__}: {e}"))
                raise  # unreachable: trial_process returns on a TrialFault
            if recorder is not None:
                recorder.step(sim)
            u = gen.send(rep)
    except StopIteration as stop:
        return stop.value
