"""The robust passivity controller of :mod:`waitr_warp.tracking.control` as one Warp CPU kernel per step.

Same math as :class:`waitr_warp.tracking.control.RobustController` (the reference and test oracle), written
once as :func:`waitr_warp.kernels.robust.robust_law` (shared with the batched GPU loop): the
passivity-RNEA forward pass and body Jacobians, the torque and energy regressors contracted on the
fly with Delta_0 and with the interval box (exact w_M and sup V over [Delta], as
``BoxBound.range``), and the law u = tau(Delta_0) + v. Results agree with the reference to
rounding (~1e-15 relative; tests/test_control_fast.py asserts 1e-9).

Why a kernel: the per-step numbers are ~10^4 flops on (8, 7, 3) arrays in an 8-step recursion; in
numpy that is hundreds of tiny calls (the reference: ~500 us a step), while a Warp CPU kernel does
it in a few microseconds, and a *recorded* launch (``wp.launch(..., record_cmd=True)``) costs ~2 us
from Python (a plain ``wp.launch`` ~20 us). All inputs and outputs are numpy buffers shared
zero-copy with the kernel, allocated once: a step is a few buffer writes, one launch and reads.

Two modes per launch: desired state given (``step``: q_d, qd_d, qdd_d copied into the input
buffers) or evaluated in the kernel from the Bernstein plan of the current segment (``set_plan`` +
``track``: the plan's coefficients are computed once per segment as
:func:`waitr_warp.planning.plan.desired_state` does, then q_d(t) is evaluated at the measured time,
holding the final position at rest for t >= t_f, like :func:`waitr_warp.planning.plan.plan_reference`).
``track`` also returns the tracking-bound measurements of :func:`waitr_warp.trials.run.trial_process`
(max |wrap(q_d - q)|, max |qd_d - qd|) and whether u is finite.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from waitr_warp.kernels.robust import (
    B_CHI,
    B_CLO,
    B_IHI,
    B_ILO,
    B_MHI,
    B_MLO,
    B_PHI,
    B_PLO,
    N_BOX,
    N_PRM,
    N_SC,
    P_ALPHA,
    P_G,
    P_KR,
    P_MODE,
    P_RMIN,
    P_ROBUST,
    P_T,
    P_TF,
    P_VM,
    S_E,
    S_ED,
    S_FINITE,
    S_H,
    S_LAM,
    S_NR,
    S_R,
    S_VNOM,
    S_VNORM,
    S_VSUP,
    S_WN,
    StepData,
    robust_step_kernel,
)
from waitr_warp.launch import direct_launcher
from waitr_warp.planning.plan import bernstein_coefficients
from waitr_warp.tracking.control import BoxBound, theta_of

# the controller's layout constants (kernels/robust.py) are re-exported here for the trial loop and tests
__all__ = [
    "FastRobustController",
    "N_SC",
    "N_BOX",
    "B_CHI",
    "B_CLO",
    "B_IHI",
    "B_ILO",
    "B_MHI",
    "B_MLO",
    "B_PHI",
    "B_PLO",
    "S_E",
    "S_ED",
    "S_FINITE",
    "S_NR",
    "S_R",
    "S_WN",
]

wp.config.quiet = True

f64 = wp.float64


def box_table(box: BoxBound) -> np.ndarray:
    """(n_b, N_BOX) the BoxBound's per-body intervals in the kernel's column layout."""
    return np.ascontiguousarray(
        np.concatenate([box.m_lo[:, None], box.m_hi[:, None], box.c_lo, box.c_hi, box.p_lo, box.p_hi, box.i_lo, box.i_hi], 1)
    )


class FastRobustController:
    """:class:`waitr_warp.tracking.control.RobustController` (same arguments, same results) as one recorded
    Warp CPU launch per step.

    :meth:`step` returns (u, info) like the reference (info without ``kin``; numpy copies);
    :meth:`set_plan` + :meth:`track` is the closed-loop path (u and the tracking measurements).
    """

    def __init__(self, arm, intervals, settings, robust: bool = True, nominal=None):
        self.arm, self.intervals, self.settings, self.robust = arm, intervals, settings, robust
        n = self.n = arm.n_q
        nb = n + 1
        dev = "cpu"
        self.armature = np.ascontiguousarray(arm.armature, float)
        self.theta0 = np.ascontiguousarray(theta_of(intervals.nominal if nominal is None else nominal))
        self.box = BoxBound(intervals)
        self._prm = np.zeros(N_PRM)
        self._prm[[P_KR, P_ALPHA, P_VM, P_ROBUST, P_G]] = [
            settings.K_r,
            settings.alpha,
            settings.V_M,
            1.0 if robust else 0.0,
            arm.robot.gravity,
        ]
        self._prm[P_TF] = 1.0
        self._prm[P_RMIN] = 1e-12  # ||r|| below which v = 0 (RobustController.step)
        self._beta = np.zeros((n, 6))
        self._cont = np.ascontiguousarray((~np.isfinite(arm.lower)).astype(np.int32))
        z = lambda *s: np.zeros(s)  # noqa: E731
        self.q, self.qd, self.q_d, self.qd_d, self.qdd_d = z(n), z(n), z(n), z(n), z(n)
        self.e, self.e_dot, self.r, self.qd_a, self.qdd_a = z(n), z(n), z(n), z(n), z(n)
        self.u, self.tau0, self.w_M, self.v = z(n), z(n), z(n), z(n)
        self.E, self.sc = z(nb, 16), z(N_SC)
        self._keep = []  # numpy buffers the kernel arrays alias

        def arr(x, dtype=wp.float64):
            self._keep.append(x)
            return wp.array(x, dtype=dtype, device=dev, copy=False)

        jr = np.ascontiguousarray(arm.joint_R, float)
        jp = np.ascontiguousarray(arm.joint_p, float)
        sd = StepData()
        vals = dict(
            joint_R=arr(jr, wp.mat33d),
            joint_p=arr(jp, wp.vec3d),
            theta0=arr(self.theta0),
            box=arr(box_table(self.box)),
            armature=arr(self.armature),
            cont=arr(self._cont, wp.int32),
            prm=arr(self._prm),
            beta=arr(self._beta),
            q=arr(self.q),
            qd=arr(self.qd),
            q_d=arr(self.q_d),
            qd_d=arr(self.qd_d),
            qdd_d=arr(self.qdd_d),
            RW=arr(np.zeros((nb, 3, 3)), wp.mat33d),
            Jv=arr(np.zeros((nb, n, 3)), wp.vec3d),
            Jw=arr(np.zeros((nb, n, 3)), wp.vec3d),
            Y=arr(np.zeros((nb, 16))),
            e=arr(self.e),
            e_dot=arr(self.e_dot),
            r=arr(self.r),
            qd_a=arr(self.qd_a),
            qdd_a=arr(self.qdd_a),
            u=arr(self.u),
            tau0=arr(self.tau0),
            w_M=arr(self.w_M),
            v=arr(self.v),
            E=arr(self.E),
            sc=arr(self.sc),
        )
        for name in ("PW", "A", "W", "WA", "WD"):
            vals[name] = arr(np.zeros((nb, 3)), wp.vec3d)
        for name, val in vals.items():
            setattr(sd, name, val)
        self._data = sd
        args = [sd]
        self._cmd = wp.launch(robust_step_kernel, dim=1, inputs=args, device=dev, record_cmd=True)
        self._launch = direct_launcher(self._cmd)

    # --- per step --------------------------------------------------------------------------------
    def _info(self) -> dict:
        sc = self.sc
        return dict(
            e=self.e.copy(),
            e_dot=self.e_dot.copy(),
            r=self.r.copy(),
            qd_a=self.qd_a.copy(),
            qdd_a=self.qdd_a.copy(),
            tau0=self.tau0.copy(),
            w_M=self.w_M.copy(),
            V_nominal=float(sc[S_VNOM]),
            V_sup=float(sc[S_VSUP]),
            h=float(sc[S_H]),
            lam=float(sc[S_LAM]),
            v=self.v.copy(),
            v_norm=float(sc[S_VNORM]),
            E=self.E.copy(),
        )

    def step(self, q, qd, q_d, qd_d, qdd_d):
        """One control step with the desired state given: (u (n_q,), info) as RobustController.step
        (info has no ``kin``; ``E`` is the energy regressor at r)."""
        self.q[:], self.qd[:] = q, qd
        self.q_d[:], self.qd_d[:], self.qdd_d[:] = q_d, qd_d, qdd_d
        self._prm[P_MODE] = 0.0
        self._launch()
        return self.u.copy(), self._info()

    def __call__(self, q, qd, q_d, qd_d, qdd_d) -> np.ndarray:
        """u only (the ``run_tracking`` controller signature)."""
        self.q[:], self.qd[:] = q, qd
        self.q_d[:], self.qd_d[:], self.qdd_d[:] = q_d, qd_d, qdd_d
        self._prm[P_MODE] = 0.0
        self._launch()
        return self.u.copy()

    def lyapunov(self, info, params) -> float:
        """V = 1/2 r^T M(q; params) r at the state of ``info`` (as RobustController.lyapunov)."""
        r = info["r"]
        th = params if isinstance(params, np.ndarray) else theta_of(params)
        return 0.5 * (float(np.sum(info["E"] * th)) + float(self.armature @ (r * r)))

    # --- closed loop: the desired state from the segment's plan -----------------------------------
    def set_plan(self, q0, qd0, qdd0, k_scale, k, t_f):
        """Track the Bernstein plan (q0, qd0, qdd0; k scaled by k_scale) of final time t_f from now on:
        its coefficients, as :func:`waitr_warp.planning.plan.desired_state` forms them."""
        a, c = bernstein_coefficients(q0, qd0, qdd0, t_f)
        self._beta[:] = a + np.outer(np.asarray(k_scale, float) * np.asarray(k, float), c)
        self._prm[P_TF] = float(t_f)

    def track(self, t: float, q, qd) -> np.ndarray:
        """u (a buffer, overwritten by the next call) at plan time t [s] and the measured (q, qd);
        afterwards ``sc[S_E]``, ``sc[S_ED]``, ``sc[S_R]`` hold max |wrap(q_d - q)|, max |qd_d - qd|,
        max |qd_d - qd + K_r wrap(q_d - q)| and
        ``sc[S_FINITE]`` is 1.0 when u is finite; q_d, qd_d, qdd_d hold the desired state."""
        self.q[:], self.qd[:] = q, qd
        prm = self._prm
        prm[P_MODE] = 1.0
        prm[P_T] = t
        self._launch()
        return self.u
