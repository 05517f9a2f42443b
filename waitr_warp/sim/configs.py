"""Arm configurations with a level tray (contact normal along world +z)."""

from __future__ import annotations

import numpy as np

from waitr_warp.model.mjcf import contact_pose
from waitr_warp.model.robot import ExtendedArm

#: Kinova's "home" posture with joint 7 turned so that the tray is level (normal within 5e-6 rad of +z) [rad].
_EZ = np.array([0.0, 0.0, 1.0])
HOME_LEVEL = np.array([0.0, 0.2618, 3.1416, -2.2689, 0.0, 0.9599, 0.0])


def tray_tilt(arm: ExtendedArm, q) -> float:
    """Angle between the contact normal at q and world +z [rad]."""
    n = contact_pose(arm, q)[:3, 2]
    return float(np.arccos(np.clip(n[2], -1.0, 1.0)))


def level_config(arm: ExtendedArm, q_guess, joints=(4, 5, 6), tol: float = 1e-10, iters: int = 200) -> np.ndarray:
    """Adjust the listed joints of ``q_guess`` (n_q,) until the contact normal points along +z.

    Levenberg-Marquardt on r(q) = n(q) - e_z with a finite-difference Jacobian. Raises RuntimeError
    when the remaining tilt exceeds 1e-6 rad (e.g. the joints cannot level the tray).
    """
    q = np.array(q_guess, float)
    idx = list(joints)

    def resid(x):
        return contact_pose(arm, x)[:3, 2] - _EZ

    r, lam = resid(q), 1e-3
    for _ in range(iters):
        if r @ r < tol**2:
            break
        J = np.empty((3, len(idx)))
        for c, j in enumerate(idx):
            dq = np.zeros_like(q)
            dq[j] = 1e-7
            J[:, c] = (resid(q + dq) - r) / 1e-7
        H = J.T @ J
        step = np.linalg.solve(H + lam * (np.diag(np.diag(H)) + 1e-9 * np.eye(len(idx))), -J.T @ r)
        qn = q.copy()
        qn[idx] += step
        rn = resid(qn)
        if rn @ rn < r @ r:
            q, r, lam = qn, rn, max(lam / 3, 1e-9)
        else:
            lam *= 4
    if tray_tilt(arm, q) > 1e-6:
        raise RuntimeError(f"could not level the tray from q = {np.round(q_guess, 4).tolist()} with joints {idx}")
    return q
