"""The robust passivity-based tracking controller of WAITR Lemma 5 (ARMOUR Sec. VII) and its sound
per-step bounds: :class:`BatchController`, the controllers of nworld worlds as one Warp state with a world
axis (:class:`waitr_warp.kernels.robust.StepData`) and one launch per step. The MuJoCo C trials
(:class:`waitr_warp.trials.run.PlanTracker`, nworld = 1) and the MuJoCo-Warp batch
(:class:`waitr_warp.sim.segment.BatchTracker`, whose kernels carry the same StepData) use it; the numpy
oracle of the same law is tests/oracle/control.py. The MuJoCo rollout that checks the lemma's guarantees
is :func:`waitr_warp.sim.rollout.run_robust_tracking` (the simulator sits above tracking).

Control law (q, qd measured; q_d, qd_d, qdd_d desired)::

    e = q_d - q,  e_dot = qd_d - qd,  qd_a = qd_d + K_r e,  qdd_a = qdd_d + K_r e_dot,  r = qd_a - qd
    u = tau(q, qd, qd_a, qdd_a; Delta_0) + v,   v = lambda r / ||r||,
    lambda = max(0, ||w_M|| - alpha h / ||r||),  h = V_M - sup_{Delta in [Delta]} 1/2 r^T M(q; Delta) r

with tau the passivity-form RNEA (M qdd_a + C(q, qd) qd_a + G, armature included; the recursion of
:mod:`waitr_warp.model.dynamics`). Why it works (checked numerically by tests/test_control.py): with the
true dynamics M qdd + C qd + G = u (C the passivity-RNEA's, M_dot - 2C skew), subtracting
tau(Delta) = M qdd_a + C qd_a + G gives M r_dot + C r = w - v, w = tau(.; Delta) - tau(.; Delta_0).
For V = 1/2 r^T M(q; Delta) r, V_dot = r^T (w - v). If lambda > 0, V_dot <= ||w|| ||r|| - ||w_M|| ||r||
+ alpha h <= alpha h <= alpha (V_M - V) because |w_j| <= w_M,j and h <= V_M - V; if lambda = 0 then
h >= 0, i.e. V <= V_M already. So V(0) <= V_M keeps V <= V_M; then sigma_m ||r||^2 / 2 <= V_M gives
|r_j| <= eps = sqrt(2 V_M / sigma_m), and e_dot + K_r e = r with e(0) = 0 gives |e_j| <= eps / K_r,
|e_dot_j| <= 2 eps (Lemma 5).

The bounds the controller needs at each step are exact functions of the parameters, because every
RNEA body term is *linear* in the per-body parameter vector

    theta_b = [m, h = m c (3), I_c (6: ixx iyy izz ixy ixz iyz, about the COM), P = m c c^T (6)]

(16 entries). Per body, F_b = m a + wd x h + w x (wa x h) and the moment about the body origin
n_b = I_c wd + wa x (I_c w) + h x a + (tr P 1 - P) wd - wa x (P w) (expand c x m a_c with
a_c = a + wd x c + w x (wa x c)); tau_j = sum_b Jv_bj . F_b + Jw_bj . n_b (body Jacobians). Likewise
r^T M_rigid r = sum_b m |v_b|^2 + 2 h . (v_b x w_b) + w_b^T (I_c + tr P 1 - P) w_b with (v_b, w_b) the
body twist for qd = r. So any quantity here is y . theta = sum_b [m g_b(c) + y_I,b . I_c] with
g_b(c) = y_m + y_h . c + y_P . vec(c c^T). Its range over the box [Delta] (mass, COM and COM-inertia
intervals, all bodies independent) is bounded by interval arithmetic on g_b over the COM box, times
the mass interval, plus the inertia term at the box vertex that maximises it. This is an enclosure
(sound); when the COM intervals are points (the default UncertaintySpec) it is the exact range over
the box. The box contains non-physical inertias too, so it over-covers Assumption 3's set. Armature
terms do not depend on Delta and are exact.

w_M,j = max(sup tau_j - tau_j(Delta_0), tau_j(Delta_0) - inf tau_j), and sup V is the box sup of the
energy functional plus 1/2 sum armature_j r_j^2.

Input bound (ARMOUR; used by the torque constraints): ``armour_input_bound`` is
alpha eps (sigma_M - sigma_m) + (||w_M|| + w_M,j) / 2. What follows from the law itself, given
V <= V_M and sigma_m <= lambda(M) <= sigma_M on the box, is |v_j| <= lambda <= ||w_M|| +
alpha eps (sigma_M - sigma_m) / 2 (``derived_input_bound``): sup V - V_M <= (sigma_M - sigma_m) ||r||^2 / 2
and ||r|| <= eps. ARMOUR's form is implied by it only when alpha eps (sigma_M - sigma_m) >=
||w_M|| - w_M,j; otherwise (e.g. a small alpha and r along joint j) it can be exceeded
(tests/test_control.py constructs such a state).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from waitr_warp.kernels import robust as R
from waitr_warp.kernels.robust import P_MODE, P_T
from waitr_warp.model.robot import ExtendedArm, InertialParams
from waitr_warp.model.spatial import inertia_six
from waitr_warp.model.uncertainty import InertialIntervals
from waitr_warp.options import CONTROLLER, ControllerOptions
from waitr_warp.planning.plan import bernstein_coefficients
from waitr_warp.scenes.scenario import ControllerSettings

#: the per-world outputs of a step (nworld, n_q) that :meth:`BatchController.step`'s info carries
OUTPUTS = ("e", "e_dot", "r", "qd_a", "qdd_a", "tau0", "w_M", "v")


# --------------------------------------------------------------------------------------------------
# Parameters and their interval box in the kernel's layout


def theta_of(params: InertialParams) -> np.ndarray:
    """(n_b, 16) linear parameter coordinates [m, m c, six(I_c), m six(c c^T)] of point parameters."""
    m, c = np.asarray(params.mass, float), np.asarray(params.com, float)
    six = np.stack([inertia_six(i) for i in params.inertia])
    cc = np.stack([c[:, 0] ** 2, c[:, 1] ** 2, c[:, 2] ** 2, c[:, 0] * c[:, 1], c[:, 0] * c[:, 2], c[:, 1] * c[:, 2]], 1)
    return np.concatenate([m[:, None], m[:, None] * c, six, m[:, None] * cc], 1)


def box_table(iv: InertialIntervals) -> np.ndarray:
    """(n_b, N_BOX) the box [Delta] per body in the kernel's columns (kernels.robust.B_*): mass, COM,
    the intervals of the COM products c_i c_k (exact for each single entry) and the COM inertia."""
    m_lo, m_hi = np.asarray(iv.mass_lo, float), np.asarray(iv.mass_hi, float)
    if np.any(m_lo <= 0):
        raise ValueError("mass intervals must be positive")
    clo, chi = np.asarray(iv.com_lo, float), np.asarray(iv.com_hi, float)
    sq_lo = np.where((clo <= 0) & (chi >= 0), 0.0, np.minimum(clo**2, chi**2))
    sq_hi = np.maximum(clo**2, chi**2)
    pl, ph = [sq_lo[:, 0], sq_lo[:, 1], sq_lo[:, 2]], [sq_hi[:, 0], sq_hi[:, 1], sq_hi[:, 2]]
    for i, k in ((0, 1), (0, 2), (1, 2)):
        cand = np.stack([clo[:, i] * clo[:, k], clo[:, i] * chi[:, k], chi[:, i] * clo[:, k], chi[:, i] * chi[:, k]])
        pl.append(cand.min(0))
        ph.append(cand.max(0))
    i_lo, i_hi = np.asarray(iv.inertia_lo, float), np.asarray(iv.inertia_hi, float)
    cols = [m_lo[:, None], m_hi[:, None], clo, chi, np.stack(pl, 1), np.stack(ph, 1), i_lo, i_hi]
    return np.ascontiguousarray(np.concatenate(cols, 1))


# --------------------------------------------------------------------------------------------------
# Input bounds


def armour_input_bound(settings: ControllerSettings, w_M) -> np.ndarray:
    """ARMOUR's per-joint bound on |v_j|: alpha eps (sigma_M - sigma_m) + (||w_M|| + w_M,j) / 2."""
    w_M = np.asarray(w_M, float)
    s = settings
    return s.alpha * s.eps * (s.sigma_M - s.sigma_m) + 0.5 * (np.linalg.norm(w_M) + w_M)


def derived_input_bound(settings: ControllerSettings, w_M) -> float:
    """Bound on lambda >= |v_j| implied by the law: ||w_M|| + alpha eps (sigma_M - sigma_m) / 2.

    Holds while V <= V_M and sigma_m ||r||^2 <= r^T M r, sup_[Delta] r^T M r <= sigma_M ||r||^2
    (module docstring)."""
    s = settings
    return float(np.linalg.norm(w_M) + 0.5 * s.alpha * s.eps * (s.sigma_M - s.sigma_m))


def per_world(x, nw: int, what: str) -> list:
    """``x`` (one value or a list/tuple of nworld values) as a list of nworld values."""
    if isinstance(x, (list, tuple)):
        if len(x) != nw:
            raise ValueError(f"{what}: {len(x)} values for {nw} worlds")
        return list(x)
    return [x] * nw


# --------------------------------------------------------------------------------------------------
# Controller


class BatchController:
    """u = tau(q, qd, qd_a, qdd_a; Delta_0) + v (WAITR Lemma 5 / ARMOUR Sec. VII) for nworld worlds: one
    :class:`waitr_warp.kernels.robust.StepData` with a world axis, one launch of ``robust_step_kernel``
    (dim nworld) per step.

    Args:
        arm: the extended arm (object rigid on the tray).
        intervals: [Delta] (InertialIntervals), one or a list of one per world; its ``nominal`` is Delta_0
            unless ``nominal`` is given.
        settings: ControllerSettings (K_r, alpha, V_M), one or a list per world.
        robust: bool or (nworld,) bools (None: ``options.robust``); False drops v (a weakened controller).
        nominal: override Delta_0 (one or a list per world; None entries keep intervals.nominal).
        nworld: worlds (None: the length of a list argument, else 1).
        options: ControllerOptions (r_min, robust).
        device: Warp device. On CPU the host buffers below are the kernel's own (numpy arrays shared
            zero-copy) and a step is one recorded launch (~2 us from Python); on CUDA they are mirrors,
            copied to / from the device around a host-driven step.
    Attributes (numpy, world axis first): q, qd, q_d, qd_d, qdd_d, e, e_dot, r, qd_a, qdd_a, u [N m], tau0,
        w_M, v (nworld, n_q); E (nworld, n_b, 16); sc (nworld, N_SC) (kernels.robust.S_*); prm (nworld,
        N_PRM); beta (nworld, n_q, 6) [rad]; theta0 (nworld, n_b, 16); data: the StepData.
    With nworld = 1, :meth:`step`, :meth:`__call__` and :meth:`track` take and return (n_q,) vectors.
    """

    def __init__(
        self,
        arm: ExtendedArm,
        intervals: InertialIntervals | Sequence[InertialIntervals],
        settings: ControllerSettings | Sequence[ControllerSettings],
        robust=None,
        nominal: InertialParams | Sequence | None = None,
        nworld: int | None = None,
        options: ControllerOptions = CONTROLLER,
        device: str = "cpu",
    ):
        import warp as wp

        from waitr_warp.launch import direct_launcher

        lists = [len(x) for x in (intervals, settings, nominal) if isinstance(x, (list, tuple))]
        nw = self.nworld = int(nworld if nworld is not None else (lists[0] if lists else 1))
        ivs, sets, noms = (
            per_world(intervals, nw, "intervals"),
            per_world(settings, nw, "settings"),
            per_world(nominal, nw, "nominal"),
        )
        rob = np.broadcast_to(np.asarray(options.robust if robust is None else robust, bool), (nw,))
        self.arm, self.intervals, self.settings, self.device = arm, ivs, sets, device
        n = self.n = arm.n_q
        nb = n + 1
        self.armature = np.ascontiguousarray(arm.armature, float)
        self.theta0 = np.ascontiguousarray(np.stack([theta_of(iv.nominal if nm is None else nm) for iv, nm in zip(ivs, noms)]))
        prm = np.zeros((nw, R.N_PRM))
        for w, s in enumerate(sets):
            prm[w, [R.P_KR, R.P_ALPHA, R.P_VM, R.P_ROBUST, R.P_G, R.P_TF, R.P_RMIN]] = [
                s.K_r,
                s.alpha,
                s.V_M,
                1.0 if rob[w] else 0.0,
                arm.robot.gravity,
                1.0,
                options.r_min,
            ]
        z = np.zeros
        f64, v3, m33 = wp.float64, wp.vec3d, wp.mat33d
        host = {
            "joint_R": (np.ascontiguousarray(arm.joint_R, float), m33),
            "joint_p": (np.ascontiguousarray(arm.joint_p, float), v3),
            "armature": (self.armature, f64),
            "cont": (np.ascontiguousarray((~np.isfinite(arm.lower)).astype(np.int32)), wp.int32),
            "theta0": (self.theta0, f64),
            "box": (np.ascontiguousarray(np.stack([box_table(iv) for iv in ivs])), f64),
            "prm": (prm, f64),
            "beta": (z((nw, n, 6)), f64),
            "RW": (z((nw, nb, 3, 3)), m33),
            "Jv": (z((nw, nb, n, 3)), v3),
            "Jw": (z((nw, nb, n, 3)), v3),
            "Y": (z((nw, nb, 16)), f64),
            "E": (z((nw, nb, 16)), f64),
            "sc": (z((nw, R.N_SC)), f64),
        }
        for name in ("q", "qd", "q_d", "qd_d", "qdd_d", "u") + OUTPUTS:
            host[name] = (z((nw, n)), f64)
        for name in ("PW", "A", "W", "WA", "WD"):
            host[name] = (z((nw, nb, 3)), v3)
        self._cuda = wp.get_device(device).is_cuda
        sd = R.StepData()
        for name, (x, dtype) in host.items():
            setattr(self, name, x)
            setattr(sd, name, wp.array(x, dtype=dtype, device=device, copy=self._cuda))
        self.data = sd
        if self._cuda:
            self._launch = lambda: wp.launch(R.robust_step_kernel, dim=nw, inputs=[sd], device=device)
        else:
            self._launch = direct_launcher(wp.launch(R.robust_step_kernel, dim=nw, inputs=[sd], device=device, record_cmd=True))
        # world 0's rows: one world on the CPU tracks through _track_one (the trial's per-step hot path)
        self._q0, self._qd0, self._prm0, self._u0 = self.q[0], self.qd[0], self.prm[0], self.u[0]
        if nw == 1 and not self._cuda:
            self.track = self._track_one

    # --- host <-> device (CUDA only; on CPU the host arrays are the kernel's) ---------------------
    def push(self, *names) -> None:
        """Copy the named host arrays to the device (no-op on CPU)."""
        if self._cuda:
            for name in names:
                getattr(self.data, name).assign(getattr(self, name))

    def pull(self, *names) -> None:
        """Copy the named device arrays into the host arrays (no-op on CPU)."""
        if self._cuda:
            for name in names:
                getattr(self, name)[:] = getattr(self.data, name).numpy()

    def _run(self, inputs) -> None:
        self.push(*inputs)
        self._launch()
        self.pull("q_d", "qd_d", "qdd_d", "u", "E", "sc", *OUTPUTS)

    # --- plans -----------------------------------------------------------------------------------
    def set_plans(self, worlds, q0, qd0, qdd0, k_scale, k, t_f) -> None:
        """Worlds ``worlds`` (indices) track the Bernstein plans (q0, qd0, qdd0 (len(worlds), n_q); k
        scaled by k_scale (len(worlds), n_q); final time t_f (len(worlds),) [s]): their coefficients, as
        :func:`waitr_warp.planning.plan.desired_state` forms them."""
        for i, w in enumerate(worlds):
            a, c = bernstein_coefficients(q0[i], qd0[i], qdd0[i], t_f[i])
            self.beta[w] = a + np.outer(np.asarray(k_scale[i], float) * np.asarray(k[i], float), c)
            self.prm[w, R.P_TF] = float(t_f[i])
        self.push("beta", "prm")

    def set_plan(self, q0, qd0, qdd0, k_scale, k, t_f) -> None:
        """Every world tracks the one Bernstein plan (q0, qd0, qdd0 (n_q,); k scaled by k_scale; final
        time t_f [s]) from now on."""
        nw = self.nworld
        self.set_plans(range(nw), [q0] * nw, [qd0] * nw, [qdd0] * nw, [k_scale] * nw, [k] * nw, [t_f] * nw)

    # --- per step --------------------------------------------------------------------------------
    def track(self, t, q, qd) -> np.ndarray:
        """u at plan time t [s] (scalar or (nworld,)) and the measured (q, qd) ((n_q,) with one world, else
        (nworld, n_q)); a buffer, overwritten by the next call. Afterwards ``sc[:, S_E]``, ``sc[:, S_ED]``,
        ``sc[:, S_R]`` hold max |wrap(q_d - q)|, max |qd_d - qd|, max |qd_d - qd + K_r wrap(q_d - q)|,
        ``sc[:, S_FINITE]`` is 1.0 when u is finite, and q_d, qd_d, qdd_d the desired state."""
        self.q[:], self.qd[:] = q, qd
        self.prm[:, R.P_MODE] = 1.0
        self.prm[:, R.P_T] = t
        self._run(("q", "qd", "prm"))
        return self.u[0] if self.nworld == 1 else self.u

    def _track_one(self, t: float, q, qd) -> np.ndarray:
        """:meth:`track` of one world on the CPU: buffer writes, one recorded launch, u's buffer."""
        self._q0[:], self._qd0[:] = q, qd
        prm = self._prm0
        prm[P_MODE] = 1.0
        prm[P_T] = t
        self._launch()
        return self._u0

    def _given(self, q, qd, q_d, qd_d, qdd_d) -> None:
        self.q[:], self.qd[:] = q, qd
        self.q_d[:], self.qd_d[:], self.qdd_d[:] = q_d, qd_d, qdd_d
        self.prm[:, R.P_MODE] = 0.0
        self._run(("q", "qd", "q_d", "qd_d", "qdd_d", "prm"))

    def step(self, q, qd, q_d, qd_d, qdd_d):
        """One control step with the desired state given: (u, info), copies; info: e, e_dot, r, qd_a,
        qdd_a, tau0, w_M, v, E (the energy regressor at r), V_nominal, V_sup [J], h, lam, v_norm. With one
        world the arrays are (n_q,) (E (n_b, 16)) and the scalars floats, else world axis first."""
        self._given(q, qd, q_d, qd_d, qdd_d)
        one = self.nworld == 1
        pick = (lambda x: x[0].copy()) if one else (lambda x: x.copy())  # noqa: E731
        info = {name: pick(getattr(self, name)) for name in OUTPUTS + ("E",)}
        for key, col in (("V_nominal", R.S_VNOM), ("V_sup", R.S_VSUP), ("h", R.S_H), ("lam", R.S_LAM), ("v_norm", R.S_VNORM)):
            info[key] = float(self.sc[0, col]) if one else self.sc[:, col].copy()
        return pick(self.u), info

    def __call__(self, q, qd, q_d, qd_d, qdd_d) -> np.ndarray:
        """u only (the ``run_tracking`` controller signature)."""
        self._given(q, qd, q_d, qd_d, qdd_d)
        return self.u[0].copy() if self.nworld == 1 else self.u.copy()

    def lyapunov(self, info, params) -> float:
        """V = 1/2 r^T M(q; params) r [J] at the one-world state of ``info`` (:meth:`step`'s); ``params``:
        InertialParams or its (n_b, 16) :func:`theta_of`."""
        r = info["r"]
        th = params if isinstance(params, np.ndarray) else theta_of(params)
        return 0.5 * (float(np.sum(info["E"] * th)) + float(self.armature @ (r * r)))
