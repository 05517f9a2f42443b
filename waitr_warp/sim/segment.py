"""Every world of a MuJoCo-Warp batch tracks its plan for one segment (e.g. t_p) in one call.

:class:`BatchTracker` runs, next to :class:`waitr_warp.sim.batch.BatchSim`, the closed loop of
:class:`waitr_warp.trials.run.PlanTracker` for all worlds at once as Warp kernels
(:mod:`waitr_warp.kernels.closed_loop`): the robust passivity controller (exact w_M and sup V over
[Delta] per step, :func:`waitr_warp.kernels.robust.robust_law`), the tracking-bound check
(|wrap(q_d - q)| <= eps_p, |qd_d - qd| <= eps_v) and the contact monitor (creep-tolerant slide,
drift, tilt, gap, obstacle contacts, joint limits: :class:`waitr_warp.sim.monitor.TrialMonitor`'s
events). Per-world true parameters, [Delta], Delta_0, gains, plans and states are arrays with a
leading nworld axis; the controller's are those of one :class:`waitr_warp.tracking.control.BatchController`
(the controller of the MuJoCo C trials too), whose StepData the loop's kernels carry.

:meth:`BatchTracker.segment` (``nsteps`` simulator steps) touches the host only before (plan and
time uploads, done by :meth:`set_plans`/:meth:`start`) and after (one copy of the packed results):

- on CUDA the whole segment is ONE CUDA graph (``wp.ScopedCapture`` around ``nsteps`` unrolled steps,
  mujoco_warp's own conditional solver loop inside; ``graph="while"`` instead captures one step
  under ``wp.capture_while``, a device-side loop whose graph size does not grow with nsteps),
  captured once per nsteps and replayed;
- on CPU the same launches run eagerly (Warp CPU kernels; no graphs there).

Step semantics (those of PlanTracker): step k of a segment measures the tracking errors and computes
u at the state before the step (time t_k), applies u for one step, then folds the new state (time
t_k + dt) into the monitor. A non-finite torque (``controller_nonfinite``) or state
(``sim_diverged``) ends that world's segment: its ctrl is zeroed and nothing after the fault counts.

:class:`SegmentResult` holds the per-world results; :meth:`SegmentResult.fold` adds one world's into
a TrialMonitor and a PlanTracker-style tracking dict, so a lockstep driver keeps the per-trial
records of :func:`waitr_warp.trials.run.trial_process`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from waitr_warp.kernels import robust as R
from waitr_warp.options import CONTROLLER, GRAPH_MODES, ControllerOptions
from waitr_warp.tracking.control import BatchController, per_world, theta_of

from . import monitor as _mon

__all__ = ["GRAPH_MODES", "BatchTracker", "SegmentResult", "make_tracker"]


def _kernels():
    from waitr_warp.kernels import closed_loop as K

    return K


def _mask(worlds, nw: int) -> np.ndarray:
    """World indices from None (all), a boolean mask (nworld,) or indices."""
    if worlds is None:
        return np.arange(nw)
    a = np.asarray(worlds)
    if a.dtype == bool:
        if a.shape != (nw,):
            raise ValueError(f"world mask of shape {a.shape}, expected ({nw},)")
        return np.flatnonzero(a)
    return np.atleast_1d(a.astype(int))


@dataclass
class SegmentResult:
    """Per-world results of one segment (arrays over worlds; steps counted from 0 in the segment).

    Attributes:
        nsteps: steps simulated. t_start (nworld,) [s]: simulator time at the start.
        max_e [rad], max_edot [rad/s] (nworld,): max |wrap(q_d - q)| and
            max |qd_d - qd| over the segment's pre-step states. breach_step (nworld,) int: first step
            with |e| > eps_p or |e_dot| > eps_v (-1: none); breach_time [s], breach_e, breach_edot.
        max_V_ratio (nworld,): max V(true parameters) / V_M; lyapunov_step: first step above 1 (-1).
        max_slip, total_slip, slip [m]: the creep-tolerant slide (max, summed increases, at the end);
            max_drift [m], max_tilt [rad], max_gap [m] (-inf if no state was monitored),
            max_penetration [m], collision_steps (nworld,) int.
        events: {kind: {"step" (int, -1 none), "time" [s], "value", "count", "aux", "aux2", "extra"}}
            per TrialMonitor kind (arrays over worlds): aux is the joint (limits) or the arm-side geom
            (-1: the object, collisions), aux2 the obstacle geom, extra the drift [m] at a slip.
        ctrl_fault_step, sim_fault_step (nworld,) int (-1 none), fault_time [s].
        time (nworld,) [s] simulator time at the end; plan_time [s]; q, qd, u (nworld, n_q) final
            state and last torque; overflow (nworld,) MuJoCo-Warp overflow bits.
        pairs: per world the set of (geom, obstacle) index pairs in contact (filled only for worlds
            with collision_steps > 0).
    """

    nsteps: int
    t_start: np.ndarray
    max_e: np.ndarray
    max_edot: np.ndarray
    breach_step: np.ndarray
    breach_time: np.ndarray
    breach_e: np.ndarray
    breach_edot: np.ndarray
    max_V_ratio: np.ndarray
    lyapunov_step: np.ndarray
    max_slip: np.ndarray
    total_slip: np.ndarray
    slip: np.ndarray
    max_drift: np.ndarray
    max_tilt: np.ndarray
    max_gap: np.ndarray
    max_penetration: np.ndarray
    collision_steps: np.ndarray
    events: dict
    ctrl_fault_step: np.ndarray
    sim_fault_step: np.ndarray
    fault_time: np.ndarray
    time: np.ndarray
    plan_time: np.ndarray
    steps_monitored: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    u: np.ndarray
    overflow: np.ndarray
    pairs: list

    @classmethod
    def unpack(cls, out: np.ndarray, n_q: int, nsteps: int, pairs: list, t_start) -> "SegmentResult":
        K = _kernels()
        c = lambda i: out[:, i].copy()  # noqa: E731
        ci = lambda i: out[:, i].astype(int)  # noqa: E731
        base = K.N_FIXED + 3 * n_q
        events = {}
        for kind_i, kind in enumerate(_mon.KINDS):
            o = base + K.EVF * kind_i
            events[kind] = {
                "step": ci(o + K.E_STEP),
                "time": c(o + K.E_TIME),
                "value": c(o + K.E_VAL),
                "count": ci(o + K.E_CNT),
                "aux": ci(o + K.E_AUX),
                "aux2": ci(o + K.E_AUX2),
                "extra": c(o + K.E_EXTRA),
            }
        f = K.N_FIXED
        return cls(
            nsteps=nsteps,
            t_start=np.array(t_start, float),
            max_e=c(K.O_MAX_E),
            max_edot=c(K.O_MAX_ED),
            breach_step=ci(K.O_BREACH_STEP),
            breach_time=c(K.O_BREACH_T),
            breach_e=c(K.O_BREACH_E),
            breach_edot=c(K.O_BREACH_ED),
            max_V_ratio=c(K.O_MAX_V),
            lyapunov_step=ci(K.O_LYAP_STEP),
            max_slip=c(K.O_MAX_SLIP),
            total_slip=c(K.O_TOTAL_SLIP),
            slip=c(K.O_SLIP),
            max_drift=c(K.O_MAX_DRIFT),
            max_tilt=c(K.O_MAX_TILT),
            max_gap=c(K.O_MAX_GAP),
            max_penetration=c(K.O_MAX_PEN),
            collision_steps=ci(K.O_NCOLL),
            events=events,
            ctrl_fault_step=ci(K.O_CTRL_FAULT),
            sim_fault_step=ci(K.O_SIM_FAULT),
            fault_time=c(K.O_FAULT_T),
            time=c(K.O_TIME),
            plan_time=c(K.O_PLAN_T),
            steps_monitored=ci(K.O_STEPS),
            q=out[:, f : f + n_q].copy(),
            qd=out[:, f + n_q : f + 2 * n_q].copy(),
            u=out[:, f + 2 * n_q : f + 3 * n_q].copy(),
            overflow=ci(K.O_OVERFLOW),
            pairs=pairs,
        )

    @property
    def breached(self) -> np.ndarray:
        """(nworld,) bool: the tracking bound was exceeded in the segment."""
        return self.breach_step >= 0

    @property
    def faulted(self) -> np.ndarray:
        """(nworld,) bool: a non-finite torque or state ended the world's segment."""
        return (self.ctrl_fault_step >= 0) | (self.sim_fault_step >= 0)

    def failed(self, w: int) -> bool:
        """World ``w`` saw a monitor event, a tracking breach or a fault."""
        return bool(any(ev["step"][w] >= 0 for ev in self.events.values()) or self.breach_step[w] >= 0 or self.faulted[w])

    def fault(self, w: int):
        """(kind, time [s], detail) of world ``w``'s fault (run.TrialFault's fields), or None."""
        if self.ctrl_fault_step[w] >= 0:
            return (
                "controller_nonfinite",
                float(self.fault_time[w]),
                f"non-finite torque at segment step {int(self.ctrl_fault_step[w])}",
            )
        if self.sim_fault_step[w] >= 0:
            return (
                "sim_diverged",
                float(self.fault_time[w]),
                f"non-finite qpos/qvel after segment step {int(self.sim_fault_step[w])}",
            )
        return None

    def fold(
        self, w: int, monitor: _mon.TrialMonitor, tracking: dict | None = None, geom_names=None, limits=None, eps=None
    ) -> None:
        """Add world ``w``'s segment into ``monitor`` (what its per-step updates would have done) and
        into ``tracking`` ({"max_e", "max_edot", "event"} of PlanTracker). Plan windows stay the
        caller's: call ``monitor.new_plan(t)`` at a plan boundary, as PlanTracker does; the segment's
        largest slide goes into the current window.

        geom_names: BatchSim.geom_names (collision details); limits: (lower, upper, vlim, tlim) of
        the arm (breach details); eps: (eps_p, eps_v) (the tracking event's detail)."""
        m = monitor
        ends = [int(x) for x in (self.ctrl_fault_step[w], self.sim_fault_step[w]) if x >= 0]
        m.steps += min(ends) if ends else int(self.steps_monitored[w])  # reports folded before a fault
        m.total_slip += float(self.total_slip[w])
        m.slip = float(self.slip[w])
        m.max_slip = max(m.max_slip, float(self.max_slip[w]))
        if not m.plan_slips:
            m.plan_starts.append(float(self.t_start[w]))
            m.plan_slips.append(0.0)
        m.plan_slips[-1] = max(m.plan_slips[-1], float(self.max_slip[w]))
        m.max_drift = max(m.max_drift, float(self.max_drift[w]))
        m.max_tilt = max(m.max_tilt, float(self.max_tilt[w]))
        m.max_gap = max(m.max_gap, float(self.max_gap[w]))
        m.max_penetration = max(m.max_penetration, float(self.max_penetration[w]))
        name = (lambda g: f"geom_{g}") if geom_names is None else (lambda g: geom_names[g])
        for a, b in self.pairs[w]:
            m.collisions.add(("object" if geom_names is not None and geom_names[a] == "object" else name(a), name(b)))
        for kind, ev in self.events.items():
            if ev["step"][w] < 0:
                continue
            cnt = int(ev["count"][w])
            if kind in m.events:
                m.events[kind].count += cnt
                continue
            val, aux = float(ev["value"][w]), int(ev["aux"][w])
            detail = ""
            if kind == "slip":
                detail = f"drift from start {1e3 * float(ev['extra'][w]):.3g} mm"
            elif kind == "collision":
                a = "object" if aux < 0 or (geom_names is not None and geom_names[aux] == "object") else name(aux)
                detail = f"{a} - {name(int(ev['aux2'][w]))}"
            elif limits is not None and aux >= 0:
                lower, upper, vlim, tlim = limits
                lim = {
                    "joint_limit": lower[aux] if val < lower[aux] else upper[aux],
                    "velocity_limit": np.sign(val) * vlim[aux],
                    "torque_limit": np.sign(val) * tlim[aux],
                }[kind]
                detail = f"joint {aux + 1} limit {float(lim):g}"
            m.events[kind] = _mon.Event(kind, float(ev["time"][w]), val, detail, cnt)
        if tracking is not None:
            tracking["max_e"] = max(tracking["max_e"], float(self.max_e[w]))
            tracking["max_edot"] = max(tracking["max_edot"], float(self.max_edot[w]))
            if tracking["event"] is None and self.breach_step[w] >= 0:
                e, ed = float(self.breach_e[w]), float(self.breach_edot[w])
                ep, ev = (np.nan, np.nan) if eps is None else eps
                tracking["event"] = {
                    "kind": "tracking_bound",
                    "time": float(self.breach_time[w]),
                    "detail": f"|e| = {e:.4g} (eps_p {ep:.4g}), |e_dot| = {ed:.4g} (eps_v {ev:.4g})",
                }


class BatchTracker:
    """The closed loop (controller + tracking check + monitor) of every world of ``sim`` as kernels.

    Args:
        sim: the BatchSim (its ``models`` carry each world's true parameters for the physics).
        intervals: [Delta] (InertialIntervals), one or one per world; Delta_0 is its ``nominal``
            unless ``nominal`` is given.
        settings: ControllerSettings (K_r, alpha, V_M), one or one per world.
        eps_p [rad], eps_v [rad/s]: the tracking bounds (scalars or (nworld,)), e.g. planner.m.eps_p.
        true_params: InertialParams per world (or one) for V(true) (default: Delta_0); the physics
            uses the BatchSim's models, so pass the parameters they were built with.
        robust: bool or (nworld,) bools (None: ``options.robust``); False drops v (a weakened controller).
        nominal: override Delta_0 (one or per world; None entries keep intervals.nominal).
        kr: (n_q,) default k scale of :meth:`set_plans`.
        graph: "unroll" or "while" (device-side loop; None: ``options.graph``); ignored on CPU.
        eps_r [rad/s]: bound on |r_j| = |e_dot_j + K_r e_j| (scalar or (nworld,)): the dense (e, r)
            error layer's assumption, checked with eps_p and eps_v (None: ``options.eps_r`` of each
            world's settings, inf unless ``options.check_r``).
        options: ControllerOptions (robust, graph, check_r, r_min).
    Every world is stepped in every segment (MuJoCo-Warp steps the whole batch): a world without a
    plan holds its pose at construction (or :meth:`hold`), and one whose plan ended holds the plan's
    final position at rest; a driver simply ignores the results of worlds whose trials are over.
    Attributes:
        nworld, n_q, device, ctl (the BatchController), data (kernels.closed_loop.LoopData; data.ctl is
        ctl.data), compile_s (first-segment kernel
        load/compile time [s]), graphs ({nsteps: captured graph}).
    """

    def __init__(
        self,
        sim,
        intervals,
        settings,
        eps_p,
        eps_v,
        true_params=None,
        robust=None,
        nominal=None,
        kr=None,
        graph: str | None = None,
        eps_r=None,
        options: ControllerOptions = CONTROLLER,
    ):
        import warp as wp

        K = _kernels()
        self.sim, self.K, self._wp = sim, K, wp
        arm = sim.arm
        self.arm = arm
        nw = self.nworld = sim.nworld
        n = self.n_q = arm.n_q
        self.device = sim.device
        self._cuda = wp.get_device(self.device).is_cuda
        graph = options.graph if graph is None else graph
        if graph not in GRAPH_MODES:
            raise ValueError(f"graph {graph!r}: expected one of {GRAPH_MODES}")
        self.graph_mode = graph if self._cuda else None
        self.graphs: dict = {}
        self.kr = None if kr is None else np.asarray(kr, float)
        self.dt = float(sim.model.opt.timestep)
        sets = per_world(settings, nw, "settings")
        self.ctl = ctl = BatchController(arm, intervals, sets, robust, nominal, nworld=nw, options=options, device=self.device)
        trues = per_world(true_params, nw, "true_params")
        theta_true = np.stack([theta_of(tp) if tp is not None else th for tp, th in zip(trues, ctl.theta0)])
        if eps_r is None:
            eps_r = [options.eps_r(s) for s in sets]
        eps = np.stack(
            [
                np.broadcast_to(np.asarray(eps_p, float), (nw,)),
                np.broadcast_to(np.asarray(eps_v, float), (nw,)),
                np.broadcast_to(np.asarray(eps_r, float), (nw,)),
            ],
            1,
        )
        self.eps = eps
        m = sim.model
        gkind = sim._obstacle.astype(np.int32) * K.G_OBSTACLE + sim._armside.astype(np.int32) * K.G_ARMSIDE
        gkind[sim._object_geom] |= K.G_OBJECT
        thr = np.zeros(K.N_THR)
        thr[[K.T_SLIP, K.T_TILT, K.T_GAP, K.T_CREEP, K.T_DT]] = [
            _mon.SLIP_THRESHOLD,
            _mon.TILT_THRESHOLD,
            _mon.GAP_THRESHOLD,
            _mon.CREEP_SPEED,
            self.dt,
        ]
        dev = self.device
        f64 = wp.float64
        A = lambda x, dtype=f64: wp.array(np.ascontiguousarray(x), dtype=dtype, device=dev)  # noqa: E731
        Z = lambda shape, dtype=f64: wp.zeros(shape, dtype=dtype, device=dev)  # noqa: E731
        d = K.LoopData()
        ctl.beta[:] = sim.q[:, :, None]  # hold the current pose until a plan is set
        ctl.prm[:, R.P_MODE] = 1.0
        ctl.push("beta", "prm")
        d.ctl = ctl.data
        d.theta_true, d.eps = A(theta_true), A(eps)
        d.lower, d.upper = A(np.asarray(arm.lower, float)), A(np.asarray(arm.upper, float))
        d.vlim, d.tlim = A(np.asarray(arm.velocity_limit, float)), A(np.asarray(arm.torque_limit, float))
        d.thr = A(thr)
        d.qadr, d.vadr = A(sim._qadr.astype(np.int32), wp.int32), A(sim._vadr.astype(np.int32), wp.int32)
        d.site, d.obody = int(sim._site), int(sim._obody)
        d.bottom = A(np.asarray(sim._bottom, float), wp.vec3d)
        d.gkind = A(gkind.astype(np.int32), wp.int32)
        d.time, d.plan_t = A(sim.time), Z(nw)
        d.rel0 = A(sim._rel0)
        d.anchor, d.anchor_ok, d.last_t, d.slip = Z((nw, 2)), Z(nw, wp.int32), Z(nw), Z(nw)
        d.dead = Z(nw, wp.int32)
        d.step_hit, d.step_pen = Z(nw, wp.int32), Z(nw, wp.float32)
        d.res = Z((nw, K.N_FIXED))
        for name in ("ev_step", "ev_cnt", "ev_aux", "ev_aux2"):
            setattr(d, name, Z((nw, K.N_EV), wp.int32))
        d.ev_time, d.ev_val, d.ev_extra = Z((nw, K.N_EV)), Z((nw, K.N_EV)), Z((nw, K.N_EV))
        d.pair_hit = Z((nw, m.ngeom, m.ngeom), wp.int32)
        self.data = d
        self._out = Z((nw, K.n_out(n)))
        self._cond = Z(1, wp.int32)
        self._remaining = Z(1, wp.int32)
        self.compile_s = None

    # --- plans and trials ------------------------------------------------------------------------
    def set_plans(self, worlds, q0, qd0, qdd0, k, t_f, kr=None, t_in=0.0) -> None:
        """Worlds ``worlds`` (indices or an (nworld,) mask; None: all) track the Bernstein plans
        (q0, qd0, qdd0; k scaled by kr; final time t_f [s]) from plan time ``t_in`` [s] on.

        q0, qd0, qdd0, k: (n_q,) or (len(worlds), n_q); kr: (n_q,) or per world (default: the
        constructor's); t_f, t_in: scalars or per world (BatchController.set_plans)."""
        idx = _mask(worlds, self.nworld)
        if idx.size == 0:
            return
        m = len(idx)
        b = lambda x: np.broadcast_to(np.asarray(x, float), (m, self.n_q))  # noqa: E731
        kr = self.kr if kr is None else kr
        if kr is None:
            raise ValueError("set_plans needs kr (or BatchTracker(kr=...))")
        # (not range-checked: a non-finite k is how tests/test_gpu_loop.py injects a controller fault,
        # and a negative t_in starts a world before its plan's time 0)
        q0, qd0, qdd0, k, kr = b(q0), b(qd0), b(qdd0), b(k), b(kr)
        t_f = np.broadcast_to(np.asarray(t_f, float), (m,))
        t_in = np.broadcast_to(np.asarray(t_in, float), (m,))
        self.ctl.set_plans(idx, q0, qd0, qdd0, kr, k, t_f)
        plan_t = self.data.plan_t.numpy()
        plan_t[idx] = t_in
        self.data.plan_t.assign(plan_t)

    def hold(self, worlds, q=None) -> None:
        """Worlds ``worlds`` hold ``q`` ((n_q,) or per world; default: their current q) at rest."""
        idx = _mask(worlds, self.nworld)
        q = self.sim.q[idx] if q is None else np.broadcast_to(np.asarray(q, float), (len(idx), self.n_q))
        z = np.zeros_like(q)
        self.set_plans(idx, q, z, z, z, 1.0, kr=np.zeros(self.n_q))

    def start(self, worlds, q0, qd0=None) -> None:
        """New trials in ``worlds``: BatchSim.reset (arm at q0, object at rest, time 0), a fresh
        monitor (slip anchor, slide) and a hold plan at q0 until :meth:`set_plans`."""
        idx = _mask(worlds, self.nworld)
        self.sim.reset(q0, qd0, worlds=idx)
        self.reset_monitor(idx)
        self.hold(idx, q0)

    def reset_monitor(self, worlds=None) -> None:
        """Forget the slip anchor and the current slide of ``worlds`` (a new trial's monitor)."""
        idx = _mask(worlds, self.nworld)
        d = self.data
        ok, slip = d.anchor_ok.numpy(), d.slip.numpy()
        ok[idx] = 0
        slip[idx] = 0.0
        d.anchor_ok.assign(ok)
        d.slip.assign(slip)

    # --- the segment -----------------------------------------------------------------------------
    def _step_launches(self):
        """One simulator step of the closed loop: controller, mujoco_warp step + kinematics,
        contacts, monitor (all device work, no host sync)."""
        import mujoco_warp as mjw

        wp, K, d, s = self._wp, self.K, self.data, self.sim
        dw, nw = s.dw, self.nworld
        wp.launch(K.controller_kernel, dim=nw, inputs=[d, dw.qpos, dw.qvel], outputs=[dw.ctrl], device=self.device)
        mjw.step(s.mw, dw)
        mjw.kinematics(s.mw, dw)
        s.update_rotations()  # s.xmat / s.site_xmat (mujoco-warp >= 4.2 has quaternions only)
        c = dw.contact
        wp.launch(K.contact_kernel, dim=dw.naconmax, inputs=[d, dw.nacon, c.geom, c.dist, c.worldid], device=self.device)
        wp.launch(
            K.monitor_kernel,
            dim=nw,
            inputs=[d, dw.qpos, dw.qvel, dw.site_xpos, s.site_xmat, dw.xpos, s.xmat, dw.nacon, c.geom, c.dist, c.worldid],
            device=self.device,
        )

    def _loop_body(self):
        self._step_launches()
        self._wp.launch(self.K.countdown_kernel, dim=1, inputs=[self._remaining, self._cond], device=self.device)

    def _segment_launches(self, nsteps: int, device_loop: bool = False):
        wp, K, d, dw = self._wp, self.K, self.data, self.sim.dw
        wp.launch(K.segment_reset_kernel, dim=self.nworld, inputs=[d], device=self.device)
        if device_loop:
            wp.capture_while(self._cond, self._loop_body)
        else:
            for _ in range(nsteps):
                self._step_launches()
        wp.launch(
            K.pack_kernel, dim=self.nworld, inputs=[d, dw.qpos, dw.qvel, dw.overflow], outputs=[self._out], device=self.device
        )

    def capture(self, nsteps: int):
        """The CUDA graph of an ``nsteps`` segment (captured once, then cached)."""
        wp = self._wp
        key = nsteps if self.graph_mode == "unroll" else "while"
        if key not in self.graphs:
            with wp.ScopedDevice(self.device):
                wp.load_module(self.K, device=self.device)
                try:
                    with wp.ScopedCapture(device=self.device) as cap:
                        self._segment_launches(nsteps, device_loop=(self.graph_mode == "while"))
                except RuntimeError as e:
                    if self.graph_mode == "while" and "memory allocation" in str(e):
                        import mujoco_warp as mjw

                        raise RuntimeError(
                            f"graph='while': mujoco_warp {getattr(mjw, '__version__', '?')} allocates device memory "
                            "inside its step (the Euler integrator's implicit damping), which a CUDA conditional "
                            "graph cannot hold; use graph='unroll' (the default)"
                        ) from e
                    raise
            self.graphs[key] = cap.graph
        return self.graphs[key]

    def segment(self, nsteps: int) -> SegmentResult:
        """Every world tracks its plan for ``nsteps`` steps; one copy of the results at the end.

        Before: the simulator time and start poses (BatchSim.time, BatchSim._rel0, changed by
        resets) are uploaded. After: BatchSim.time and BatchSim.tau are those of the segment's end."""
        import time as _time

        wp, d, s = self._wp, self.data, self.sim
        nsteps = int(nsteps)
        if nsteps < 1:
            raise ValueError("nsteps must be >= 1")
        t_start = s.time.copy()
        d.time.assign(t_start)
        d.rel0.assign(s._rel0)
        first = self.compile_s is None
        t0 = _time.perf_counter()
        with wp.ScopedDevice(self.device):
            if self._cuda:
                if self.graph_mode == "while":
                    self._remaining.fill_(nsteps)
                    self._cond.fill_(1)
                wp.capture_launch(self.capture(nsteps))
            else:
                self._segment_launches(nsteps)
            out = self._out.numpy()  # the one device-to-host copy (synchronizes)
        if first:
            self.compile_s = _time.perf_counter() - t0
        n = self.n_q
        pairs = [set() for _ in range(self.nworld)]
        K = self.K
        if np.any(out[:, K.O_NCOLL] > 0):  # rare: which (geom, obstacle) pairs touched
            ph = d.pair_hit.numpy()
            for w in np.flatnonzero(out[:, K.O_NCOLL] > 0):
                pairs[w] = {(int(a), int(b)) for a, b in np.argwhere(ph[w])}
        res = SegmentResult.unpack(out, n, nsteps, pairs, t_start)
        s.time[:] = res.time
        s.tau[:] = res.u
        if np.any(res.overflow):
            s.overflow = True
        return res

    def control(self) -> dict:
        """One controller launch at the worlds' current states, nothing stepped (tests, debugging):
        numpy copies of q, qd, q_d, qd_d, qdd_d, u, tau0, w_M, v, r (nworld, n_q), sc (nworld, N_SC)
        and the ctrl written (nworld, nu; float32)."""
        wp, K, d, dw = self._wp, self.K, self.data, self.sim.dw
        d.time.assign(self.sim.time)
        with wp.ScopedDevice(self.device):
            wp.launch(K.segment_reset_kernel, dim=self.nworld, inputs=[d], device=self.device)
            wp.launch(K.controller_kernel, dim=self.nworld, inputs=[d, dw.qpos, dw.qvel], outputs=[dw.ctrl], device=self.device)
        out = {
            k: getattr(d.ctl, k).numpy().copy() for k in ("q", "qd", "q_d", "qd_d", "qdd_d", "u", "tau0", "w_M", "v", "r", "sc")
        }
        out["res"] = d.res.numpy().copy()
        out["ctrl"] = dw.ctrl.numpy().copy()
        return out

    def limits(self):
        """(lower, upper, vlim, tlim) of the arm, for SegmentResult.fold's details."""
        a = self.arm
        return a.lower, a.upper, a.velocity_limit, a.torque_limit


def make_tracker(sim, worlds: Sequence, eps_p, eps_v, kr, params=None, V_M=None, options: ControllerOptions = CONTROLLER, **kw):
    """A BatchTracker for scenario worlds (waitr_warp.scenes.scenario.World, one per BatchSim world):
    their intervals and controller settings (``options``' V_M override, or ``V_M`` when given), true ``params``."""
    opts = options if V_M is None else dataclasses.replace(options, V_M=V_M)
    sets = [opts.settings(w.controller) for w in worlds]
    return BatchTracker(sim, [w.intervals for w in worlds], sets, eps_p, eps_v, true_params=params, kr=kr, options=opts, **kw)
