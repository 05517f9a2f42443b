"""Point dynamics of the extended arm in numpy: the passivity-form RNEA of WAITR Alg. 1.

tau(q, qd, qd_a, qdd_a; Delta) = M(q) qdd_a + C(q, qd) qd_a + G(q) (with the motors' armature) and
the contact wrench through the object's fixed joint, computed with the same recursion the PZ kernels
evaluate on sets. With qd_a = qd and qdd_a = qdd it is the ordinary Newton-Euler recursion (tested
against Pinocchio). This is the controller's model and the independent point reference of the
PZ-RNEA tests.
"""

from __future__ import annotations

import numpy as np

from .robot import ExtendedArm, InertialParams
from .spatial import rot_z

Z = np.array([0.0, 0.0, 1.0])


def passivity_rnea(arm: ExtendedArm, params: InertialParams, q, qd, qd_a, qdd_a, gravity: float | None = None):
    """Passivity-form RNEA over the extended arm (n_q links + the object on its fixed joint).

    Args:
        params: n_q + 1 bodies (last: the object, in the contact frame).
        q, qd, qd_a, qdd_a: (n_q,) [rad], [rad/s], [rad/s], [rad/s^2].
    Returns:
        tau: (n_q,) joint torques [N m] including armature * qdd_a.
        wrench: (6,) (f_o [N], n_o [N m]) the tray applies to the object, in the contact frame,
            about its origin.
    """
    n = arm.n_q
    g = arm.robot.gravity if gravity is None else gravity
    q, qd, qd_a, qdd_a = (np.asarray(x, float) for x in (q, qd, qd_a, qdd_a))
    w = np.zeros(3)
    wa = np.zeros(3)
    wd = np.zeros(3)
    a = np.array([0.0, 0.0, g])
    Rl, F, N = [], [], []
    for f in range(n + 1):
        R = arm.joint_R[f] @ (rot_z(q[f]) if f < n else np.eye(3))
        p = arm.joint_p[f]
        qj, qaj, qddj = (qd[f], qd_a[f], qdd_a[f]) if f < n else (0.0, 0.0, 0.0)
        a_new = R.T @ (a + np.cross(wd, p) + np.cross(w, np.cross(wa, p)))
        w_prev_a = R.T @ wa
        w_new = R.T @ w + qj * Z
        wa_new = w_prev_a + qaj * Z
        wd_new = R.T @ wd + np.cross(w_prev_a, qj * Z) + qddj * Z
        w, wa, wd, a = w_new, wa_new, wd_new, a_new
        c, m, I = params.com[f], params.mass[f], params.inertia[f]
        ac = a + np.cross(wd, c) + np.cross(w, np.cross(wa, c))
        F.append(m * ac)
        N.append(I @ wd + np.cross(wa, I @ w))
        Rl.append(R)
    tau = np.zeros(n)
    fc = np.zeros(3)
    nc = np.zeros(3)
    wrench = None
    for f in range(n, -1, -1):
        c = params.com[f]
        if f == n:
            fo, no = F[f], N[f] + np.cross(c, F[f])
            wrench = np.concatenate([fo, no])
        else:
            Rc, pc = Rl[f + 1], arm.joint_p[f + 1]
            rf = Rc @ fc
            fo = F[f] + rf
            no = N[f] + np.cross(c, F[f]) + Rc @ nc + np.cross(pc, rf)
            tau[f] = no[2] + arm.armature[f] * qdd_a[f]
        fc, nc = fo, no
    return tau, wrench


def contact_constraints(wrench, mu: float, r: float):
    """WAITR eq. 3-5 at a point wrench: (h_sep, h_slip, h_tip); all <= 0 means no relative motion."""
    f, n = wrench[:3], wrench[3:]
    return np.array([-f[2], f[0] ** 2 + f[1] ** 2 - (mu * f[2]) ** 2, n[0] ** 2 + n[1] ** 2 - (r * f[2]) ** 2])
