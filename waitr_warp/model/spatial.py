"""Small rigid-body helpers on numpy arrays (float64): rotations, inertia packing."""

from __future__ import annotations

import numpy as np


def rpy_to_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw [rad] -> rotation matrix R = Rz(yaw) Ry(pitch) Rx(roll), shape (3, 3)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def matrix_to_rpy(R) -> np.ndarray:
    """Rotation matrix (3, 3) -> URDF roll-pitch-yaw [rad] with ``rpy_to_matrix(matrix_to_rpy(R)) == R``.

    At gimbal lock (pitch = +-pi/2) yaw is set to 0 and roll absorbs the remaining rotation.
    """
    R = np.asarray(R, float)
    sp = -R[2, 0]
    if abs(sp) < 1.0 - 1e-12:
        return np.array([np.arctan2(R[2, 1], R[2, 2]), np.arcsin(sp), np.arctan2(R[1, 0], R[0, 0])])
    pitch = np.copysign(np.pi / 2, sp)
    # R = Ry(+-pi/2) Rx(roll): R[0, 1] = +-sin(roll), R[1, 1] = cos(roll)
    return np.array([np.arctan2(np.sign(sp) * R[0, 1], R[1, 1]), pitch, 0.0])


def quat_to_matrix(wxyz) -> np.ndarray:
    """Quaternion (w, x, y, z), normalised first (MuJoCo's convention) -> rotation matrix (3, 3)."""
    w, x, y, z = np.asarray(wxyz, float) / np.linalg.norm(wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rot_z(angle: float) -> np.ndarray:
    """Rotation about z by ``angle`` [rad], shape (3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def inertia_matrix(six) -> np.ndarray:
    """[ixx, iyy, izz, ixy, ixz, iyz] -> symmetric (3, 3) inertia tensor [kg m^2]."""
    ixx, iyy, izz, ixy, ixz, iyz = (float(v) for v in six)
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def inertia_six(mat: np.ndarray) -> np.ndarray:
    """(3, 3) symmetric inertia -> [ixx, iyy, izz, ixy, ixz, iyz]."""
    return np.array([mat[0, 0], mat[1, 1], mat[2, 2], mat[0, 1], mat[0, 2], mat[1, 2]])


def is_physical_inertia(mat: np.ndarray, tol: float = 0.0) -> bool:
    """True when a COM inertia is positive semi-definite and meets the triangle inequalities."""
    ev = np.linalg.eigvalsh(0.5 * (mat + mat.T))
    if ev.min() < -tol:
        return False
    a, b, c = sorted(ev)
    return a + b >= c - tol


def combine_bodies(masses, coms, inertias):
    """Lump rigid bodies expressed in one frame into one.

    Args:
        masses: (n,) [kg]; coms: (n, 3) [m]; inertias: (n, 3, 3) about each COM [kg m^2].
    Returns:
        (mass, com (3,), inertia about the combined COM (3, 3)).
    """
    m = np.asarray(masses, float)
    c = np.asarray(coms, float)
    inert = np.asarray(inertias, float)
    mt = m.sum()
    ct = (m[:, None] * c).sum(0) / mt
    it = np.zeros((3, 3))
    for mi, ci, ii in zip(m, c, inert):
        d = ci - ct
        it += ii + mi * (d @ d * np.eye(3) - np.outer(d, d))
    return mt, ct, it
