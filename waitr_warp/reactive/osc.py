"""Controllers: NoT (QP (7) + multi-task OSC, paper Sec. V) and the baselines of Sec. VI-D.

All map (t [s], q (n,) [rad], qd (n,) [rad/s]) to joint torques tau (n,) [N m] at the control rate.

- :class:`NotController`: eq. (11) commanded acceleration from the (tilted) desired trajectory, the QP
  (7) gives F*, tau = J^T F* + (I - J^T Jbar^T) J_pos^T F_pos with the posture task (14)-(16) on the
  link-4 COM height. ``use_qp=False, tilt=False`` is the paper's OSC baseline: F = M_u xdd_c + b_u (6).
- :class:`IdController`: classical inverse dynamics (1) with tau_ext = 0 (no object model): joint
  references from closed-loop inverse kinematics of the same task trajectory, computed-torque tracking.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .model import LWA, NotModel, dynamics_terms
from .motions import TestMotion, level_rotation
from .qp import QP_FORMS
from .tilting import TiltProfile


def axis_rotation(k, angle: float) -> np.ndarray:
    """Rotation by ``angle`` [rad] about the unit axis k (3,)."""
    return pin.exp3(np.asarray(k, float) * angle)


@dataclass
class TaskReference:
    """Desired object COM trajectory: the test motion plus (optionally) the tilt about k = u x z.

    Attributes:
        motion: the straight-line motion. tilt: TiltProfile or None (tray kept level).
        R0: (3, 3) initial orientation. k: (3,) tilt axis (world).
    """

    motion: TestMotion
    tilt: TiltProfile | None
    R0: np.ndarray = field(default_factory=level_rotation)

    def __post_init__(self):
        u = np.asarray(self.motion.direction, float)
        self.k = np.cross(u, [0.0, 0.0, 1.0])
        self._table = None

    def tabulate(self, dt: float):
        """Evaluate the trajectory once on the grid t = i dt up to the motion's end (constant after):
        a call at a grid time then costs a lookup (the per-step budget of a 1 kHz loop)."""
        n = int(np.ceil(self.motion.duration / dt)) + 1
        self._table = None
        self._table = (dt, [self(i * dt) for i in range(n)])

    def __call__(self, t: float):
        """(p (3,), R (3, 3), twist (6,), acceleration (6,)) desired at t [s], world axes."""
        if self._table is not None:
            dt, rows = self._table
            f = t / dt
            i = int(round(f))
            if abs(f - i) < 1e-6:
                return rows[min(max(i, 0), len(rows) - 1)]
        p, v, a = self.motion.position(t)
        phi, phid, phidd = self.tilt(t) if self.tilt is not None else (0.0, 0.0, 0.0)
        R = axis_rotation(self.k, phi) @ self.R0
        return p, R, np.concatenate([v, phid * self.k]), np.concatenate([a, phidd * self.k])


def make_reference(model: NotModel, motion: TestMotion, tilt: bool) -> TaskReference:
    """The desired trajectory; with ``tilt`` the tilt knots come from eq. (10) at the peak accelerations."""
    prof = None
    if tilt:
        t1, t2 = motion.peak_times
        a = motion.peak_acceleration
        prof = TiltProfile.from_motion(model.mu, t1, a, t2, -a, motion.duration, model.gravity)
    return TaskReference(motion, prof)


class NotController:
    """NoT (or, with use_qp=False, the OSC-with-object-dynamics baseline).

    Args:
        model: constants. reference: desired task trajectory. use_qp: solve (7) for F (else eq. 6).
        system_constraints: the QP's joint limit rows (wSC / woSC).
        qp_form: "project" (:class:`~waitr_warp.reactive.qp.NotQP`) or "paper" (the paper-literal
            :class:`~waitr_warp.reactive.qp.PaperQP`: J^+ joint rows, torque slack, no self-motion
            variable; pair it with ``NotModel.nullspace_damping = 0``, as ``experiment.run`` does).
        joint_posture: None (the paper's posture task: link-4 COM height, eq. 14-16) or a callable
            t -> (q_r, qd_r, qdd_r) (n,) each: a joint-space posture task tau_pos = M_w (qdd_r +
            kp (q_r - q) + kd (qd_r - qd)) + h_w, in the same null space, with joint_gains = (kp
            [1/s^2], kd [1/s]) (used where the task comes from a joint-space path, e.g. the study).
    Attributes (last step): info: dict of xdd_c, xdd, F, the object's body-frame wrench from the QP
        (fo_opt) and from xdd_c (fo_des), the QP result.
    """

    def __init__(
        self,
        model: NotModel,
        reference: TaskReference,
        use_qp: bool = True,
        system_constraints: bool = True,
        joint_posture=None,
        joint_gains=(25.0, 10.0),
        qp_form: str = "project",
        **qp_settings,
    ):
        if qp_form not in QP_FORMS:
            raise ValueError(f"qp_form = {qp_form!r}: expected one of {', '.join(QP_FORMS)}")
        self.model, self.ref, self.use_qp = model, reference, use_qp
        self.joint_posture, self.joint_gains = joint_posture, joint_gains
        self.data = model.make_data()
        self.qp = QP_FORMS[qp_form](model, system_constraints, **qp_settings) if use_qp else None
        if hasattr(reference, "tabulate"):
            reference.tabulate(model.dt)
        self.posture_z = None
        self.info: dict = {}

    def reset(self, q0, t0: float = 0.0):
        """Start at rest at q0 (n,) [rad]: posture target, and the QP set up (OSQP's one-off set-up
        and factorisation happen here, before the control loop, not in its first step)."""
        d = dynamics_terms(self.model, self.data, q0, np.zeros(self.model.n))
        self.posture_z = d.xp_z
        if self.qp is not None and self.qp.solver is None:
            self.qp.solve(d, self.commanded_acceleration(t0, d), d.xd, q0, np.zeros(self.model.n))

    def commanded_acceleration(self, t: float, d) -> np.ndarray:
        """Eq. (11): xdd_c = xdd_d + K_p e + K_d e_dot (6,), errors in world axes (orientation: log3)."""
        g = self.model.gains
        p_d, R_d, v_d, a_d = self.ref(t)
        e = np.concatenate([p_d - d.x_p, pin.log3(R_d @ d.R.T)])
        ed = v_d - d.xd
        return a_d + np.asarray(g.kp) * e + np.asarray(g.kd) * ed

    def __call__(self, t: float, q, qd) -> np.ndarray:
        m = self.model
        if self.posture_z is None:
            self.reset(q)
        d = dynamics_terms(m, self.data, q, qd)
        xdd_c = self.commanded_acceleration(t, d)
        # posture task (14)-(16) projected into the null space of the transport task: fixed before the
        # QP, whose joint rows bound the motion of the whole torque J^T F + tau_null
        if self.joint_posture is not None:
            q_r, qd_r, qdd_r = self.joint_posture(t)
            kp, kd = self.joint_gains
            tau_pos = d.Mw @ (qdd_r + kp * (q_r - q) + kd * (qd_r - qd)) + d.hw
        else:
            g = m.gains
            Jp = d.Jp
            JpMi = Jp @ d.Mw_inv
            Mp = 1.0 / float((JpMi @ Jp.T)[0, 0])
            xr = g.kp_posture * (self.posture_z - d.xp_z) + g.kd_posture * (0.0 - d.xpd_z)
            F_pos = Mp * xr + Mp * float((JpMi @ d.hw)[0] - d.Jpdqd[0])
            tau_pos = Jp[0] * F_pos - m.nullspace_damping * (d.Mw @ qd)
        # N^T tau_pos with Jbar = Mw^-1 J^T Mu (dynamically consistent inverse; Mu = (J Mw^-1 J^T)^-1)
        tau_null = tau_pos - d.J.T @ (d.Mu @ (d.MwiJT.T @ tau_pos))
        info = {"xdd_c": xdd_c}
        if self.use_qp:
            r = self.qp.solve(d, xdd_c, d.xd, q, qd, tau_null)
            F, xdd = r.F, r.xdd
            tau_null = tau_null + r.tau_null
            info["qp"] = r
        else:
            xdd = xdd_c
            F = d.Mu @ xdd_c + d.bu
        info.update(xdd=xdd, F=F, fo_opt=d.Rb @ (d.Mo @ xdd + d.bo), fo_des=d.Rb @ (d.Mo @ xdd_c + d.bo))
        tau = d.J.T @ F + tau_null
        self.info = info
        return tau


class IdController:
    """Classical inverse dynamics (computed torque) on joint references from inverse kinematics.

    The references q_d(t), qd_d(t), qdd_d(t) come from closed-loop differential IK of the level (untilted)
    task trajectory at the control period: qd_d = J^+ (xd_d + K_ik e), integrated; qdd_d by differences.
    tau = M (qdd_d + K_d (qd_d - qd) + K_p (q_d - q)) + h, with the arm + tray model only (eq. 1 with
    tau_ext = 0: the object is not modelled).

    Args:
        kp [1/s^2], kd [1/s]: joint gains (the paper gives none; chosen stiff: 400 and 40).
    """

    def __init__(
        self,
        model: NotModel,
        reference: TaskReference,
        q0,
        horizon: float,
        kp: float = 400.0,
        kd: float = 40.0,
        k_ik: float = 50.0,
    ):
        self.model, self.ref, self.kp, self.kd = model, reference, kp, kd
        self.data = model.make_data()
        pm, pd = model.pin_model, model.pin_model.createData()
        dt = model.dt
        n_steps = int(round(horizon / dt)) + 2
        q = np.asarray(q0, float).copy()
        qs, qds = [q.copy()], []
        for i in range(n_steps):
            p_d, R_d, v_d, _ = reference(i * dt)
            pin.forwardKinematics(pm, pd, q)
            pin.updateFramePlacements(pm, pd)
            T = pd.oMf[model.frame_task]
            e = np.concatenate([p_d - T.translation, pin.log3(R_d @ T.rotation.T)])
            pin.computeJointJacobians(pm, pd, q)
            J = pin.getFrameJacobian(pm, pd, model.frame_task, LWA)
            qd = np.linalg.pinv(J) @ (v_d + k_ik * e)
            qds.append(qd)
            q = q + qd * dt
            qs.append(q.copy())
        self.q_ref = np.array(qs[:-1])
        self.qd_ref = np.array(qds)
        self.qdd_ref = np.gradient(self.qd_ref, dt, axis=0)
        self.info: dict = {}

    def __call__(self, t: float, q, qd) -> np.ndarray:
        i = min(int(round(t / self.model.dt)), len(self.q_ref) - 1)
        d = dynamics_terms(self.model, self.data, q, qd)
        a = self.qdd_ref[i] + self.kd * (self.qd_ref[i] - qd) + self.kp * (self.q_ref[i] - q)
        self.info = {"xdd": d.J @ a + d.Jdqd}
        return d.M @ a + d.h
