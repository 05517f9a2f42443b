"""Pinocchio model of the (extended) arm, generated from the one robot description.

The extended model has n_q + 1 joints: the arm's revolute joints and, last, a revolute joint about
the contact normal located at the contact frame and always held at q = qd = qdd = 0. It stands in for
WAITR's fixed object joint: Pinocchio's RNEA then returns, in ``data.f[n_q + 1]``, the wrench that the
tray applies to the object, expressed in the contact frame: w_o = (f_o, n_o).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from waitr_warp.model.robot import ExtendedArm, InertialParams


def _se3(R, p) -> pin.SE3:
    return pin.SE3(np.asarray(R, float), np.asarray(p, float))


def build_model(
    arm: ExtendedArm, params: InertialParams | None = None, extended: bool = True, armature: bool = True
) -> pin.Model:
    """Pinocchio model of the arm with the given inertial parameters (nominal when None).

    Args:
        arm: the extended arm (fixed transforms).
        params: n_q + 1 bodies (the last is the object); nominal when None.
        extended: add the object joint (nq = n_q + 1); otherwise the object is left out (nq = n_q).
        armature: include the motors' reflected inertia on the arm joints.
    Frames added: ``gripper_base``, ``tray``, ``contact`` on the last arm joint.
    """
    params = params or arm.nominal
    n = arm.n_q
    model = pin.Model()
    model.name = arm.robot.name + ("_extended" if extended else "")
    model.gravity = pin.Motion(np.array([0, 0, -arm.robot.gravity, 0, 0, 0]))
    parent = 0
    for j, spec in enumerate(arm.robot.joints):
        jid = model.addJoint(
            parent,
            pin.JointModelRZ(),
            _se3(arm.joint_R[j], arm.joint_p[j]),
            spec.name,
            np.array([1e3]),
            np.array([spec.velocity_limit]),
            np.array([spec.lower if np.isfinite(spec.lower) else -1e3]),
            np.array([spec.upper if np.isfinite(spec.upper) else 1e3]),
        )
        model.appendBodyToJoint(jid, pin.Inertia(params.mass[j], params.com[j], params.inertia[j]), pin.SE3.Identity())
        model.addFrame(pin.Frame(spec.child, jid, 0, pin.SE3.Identity(), pin.FrameType.BODY))
        parent = jid
    last = parent
    for name, T in (("gripper_base", arm.T_link_gripper), ("tray", arm.T_link_tray), ("contact", arm.T_link_contact)):
        model.addFrame(pin.Frame(name, last, 0, _se3(T[:3, :3], T[:3, 3]), pin.FrameType.OP_FRAME))
    if extended:
        jid = model.addJoint(last, pin.JointModelRZ(), _se3(arm.joint_R[n], arm.joint_p[n]), "object_joint")
        model.appendBodyToJoint(jid, pin.Inertia(params.mass[n], params.com[n], params.inertia[n]), pin.SE3.Identity())
        model.addFrame(pin.Frame("object", jid, 0, pin.SE3.Identity(), pin.FrameType.BODY))
    if armature:
        arm_vec = np.zeros(model.nv)
        arm_vec[:n] = arm.armature
        model.armature = arm_vec
    return model


def _pad(x, nq):
    x = np.asarray(x, float)
    return np.concatenate([x, np.zeros(nq - x.shape[0])]) if x.shape[0] < nq else x


def rnea_extended(model: pin.Model, data: pin.Data, q, qd, qdd):
    """Point RNEA of the extended arm.

    Args:
        q, qd, qdd: (n_q,) arm joint positions [rad], velocities [rad/s], accelerations [rad/s^2].
    Returns:
        tau: (n_q,) joint torques [N m] (object included, armature included if in the model).
        wrench: (6,) contact wrench w_o = (f_o [N], n_o [N m]) applied by the tray on the object,
            in the contact frame, about the contact-frame origin (p_CoM on the contact plane).
    """
    nq = model.nq
    tau = pin.rnea(model, data, _pad(q, nq), _pad(qd, nq), _pad(qdd, nq))
    f = data.f[model.njoints - 1]
    return np.array(tau[: nq - 1]), np.concatenate([f.linear, f.angular])


def rnea_passivity(model: pin.Model, data: pin.Data, q, qd, qd_a, qdd_a):
    """tau = M(q) qdd_a + C(q, qd) qd_a + G(q): the passivity form used by WAITR's Alg. 1 [N m].

    Computed exactly with Pinocchio's Coriolis matrix (C with M_dot - 2C skew). Shapes (nv,).
    """
    nv = model.nv
    q, qd, qd_a, qdd_a = (_pad(x, nv) for x in (q, qd, qd_a, qdd_a))
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    C = pin.computeCoriolisMatrix(model, data, q, qd)
    G = pin.computeGeneralizedGravity(model, data, q)
    return M @ qdd_a + C @ qd_a + G
