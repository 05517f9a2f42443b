"""Point dynamics of the extended arm in numpy: the passivity-form RNEA of WAITR Alg. 1.

tau(q, qd, qd_a, qdd_a; Delta) = M(q) qdd_a + C(q, qd) qd_a + G(q) (with the motors' armature) and
the contact wrench through the object's fixed joint, computed with the same recursion the PZ kernels
evaluate on sets. With qd_a = qd and qdd_a = qdd it is the ordinary Newton-Euler recursion (tested
against Pinocchio), and its C makes M_dot - 2C skew-symmetric (tested). This is the controller's
model and the independent point reference of the PZ-RNEA tests; it is vectorised over samples.
"""

from __future__ import annotations

import numpy as np

from waitr_warp.model.robot import ExtendedArm, InertialParams


def _rz(q):
    c, s = np.cos(q), np.sin(q)
    R = np.zeros(q.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def _mv(R, v):
    return np.einsum("...ij,...j->...i", R, v)


def _mtv(R, v):
    return np.einsum("...ji,...j->...i", R, v)


def passivity_rnea_batch(arm: ExtendedArm, mass, com, inertia, q, qd, qd_a, qdd_a, gravity: float | None = None):
    """Vectorised passivity-form RNEA.

    Args:
        mass (N, n_b) [kg], com (N, n_b, 3) [m], inertia (N, n_b, 3, 3) [kg m^2]: per-sample parameters
            of the n_q links and the object (broadcastable, e.g. (n_b,) for shared parameters).
        q, qd, qd_a, qdd_a: (N, n_q).
    Returns:
        tau (N, n_q) [N m] with armature * qdd_a; wrench (N, 6): (f_o, n_o) on the object in the
        contact frame, about its origin.
    """
    n = arm.n_q
    g = arm.robot.gravity if gravity is None else gravity
    q, qd, qd_a, qdd_a = (np.atleast_2d(np.asarray(x, float)) for x in (q, qd, qd_a, qdd_a))
    N = q.shape[0]
    mass = np.broadcast_to(mass, (N, n + 1))
    com = np.broadcast_to(com, (N, n + 1, 3))
    inertia = np.broadcast_to(inertia, (N, n + 1, 3, 3))
    w, wa, wd = np.zeros((N, 3)), np.zeros((N, 3)), np.zeros((N, 3))
    a = np.zeros((N, 3))
    a[:, 2] = g
    z = np.array([0.0, 0.0, 1.0])
    Rl, F, Nm = [], [], []
    for f in range(n + 1):
        R = arm.joint_R[f] @ _rz(q[:, f]) if f < n else np.broadcast_to(arm.joint_R[f], (N, 3, 3))
        p = arm.joint_p[f]
        a = _mtv(R, a + np.cross(wd, p) + np.cross(w, np.cross(wa, p)))
        wa_prev = _mtv(R, wa)
        if f < n:
            w = _mtv(R, w) + qd[:, f : f + 1] * z
            wa = wa_prev + qd_a[:, f : f + 1] * z
            wd = _mtv(R, wd) + np.cross(wa_prev, qd[:, f : f + 1] * z) + qdd_a[:, f : f + 1] * z
        else:
            w, wa, wd = _mtv(R, w), wa_prev, _mtv(R, wd)
        c, m, I = com[:, f], mass[:, f : f + 1], inertia[:, f]
        ac = a + np.cross(wd, c) + np.cross(w, np.cross(wa, c))
        F.append(m * ac)
        Nm.append(_mv(I, wd) + np.cross(wa, _mv(I, w)))
        Rl.append(R)
    tau = np.zeros((N, n))
    fc = nc = None  # the child body's force and moment, carried down the chain
    for f in range(n, -1, -1):
        c = com[:, f]
        if f == n:
            fo, no = F[f], Nm[f] + np.cross(c, F[f])
            wrench = np.concatenate([fo, no], axis=1)
        else:
            rf = _mv(Rl[f + 1], fc)
            fo = F[f] + rf
            no = Nm[f] + np.cross(c, F[f]) + _mv(Rl[f + 1], nc) + np.cross(arm.joint_p[f + 1], rf)
            tau[:, f] = no[:, 2] + arm.armature[f] * qdd_a[:, f]
        fc, nc = fo, no
    return tau, wrench


def passivity_rnea(arm: ExtendedArm, params: InertialParams, q, qd, qd_a, qdd_a, gravity: float | None = None):
    """One state: tau (n_q,) [N m] and the contact wrench (6,) (see :func:`passivity_rnea_batch`)."""
    tau, w = passivity_rnea_batch(arm, params.mass, params.com, params.inertia, q, qd, qd_a, qdd_a, gravity)
    return tau[0], w[0]


def contact_constraints(wrench, mu: float, r: float):
    """WAITR eq. 3-5 at point wrenches (..., 6): (h_sep, h_slip, h_tip); all <= 0 means no relative motion."""
    w = np.asarray(wrench, float)
    f, n = w[..., :3], w[..., 3:]
    return np.stack(
        [
            -f[..., 2],
            f[..., 0] ** 2 + f[..., 1] ** 2 - (mu * f[..., 2]) ** 2,
            n[..., 0] ** 2 + n[..., 1] ** 2 - (r * f[..., 2]) ** 2,
        ],
        axis=-1,
    )
