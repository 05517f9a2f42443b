"""Batched point geometry of the arm, tray and object among box obstacles (numpy, many configurations at once).

The same bodies and exact distances as :mod:`waitr_warp.scenes.geometry` (which evaluates one
configuration with Pinocchio), vectorised over N configurations with its own forward kinematics (it
agrees with Pinocchio to ~1e-15, tests/test_hlp.py): link frames, the moving bodies (capsules, tray,
object), tray tilt, clearance against axis-aligned boxes, the world-independent floor/base checks and
the reach bounds of the continuous edge checks. Used by the graph high-level planner
(:mod:`waitr_warp.planning.hlp`), ARMTD's volumes (:mod:`waitr_warp.armtd.geometry`) and ``waitr show``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from waitr_warp.model.robot import ExtendedArm
from waitr_warp.scenes.geometry import BOX_EDGES, UNIT_CORNERS, point_box_distance, segment_box_distance


def batch_link_frames(arm: ExtendedArm, Q) -> tuple[np.ndarray, np.ndarray]:
    """World poses of the link frames for many configurations.

    Args:
        Q: (N, n_q) [rad].
    Returns:
        R (N, n_q, 3, 3), p (N, n_q, 3) [m]; link j is moved by joint j + 1 (as geometry.link_poses).
    """
    Q = np.atleast_2d(np.asarray(Q, float))
    N, n = Q.shape
    Rs = np.empty((N, n, 3, 3))
    ps = np.empty((N, n, 3))
    R = np.broadcast_to(np.eye(3), (N, 3, 3))
    p = np.zeros((N, 3))
    c, s = np.cos(Q), np.sin(Q)
    for j in range(n):
        R2 = R.reshape(3 * N, 3)
        p = p + (R2 @ arm.joint_p[j]).reshape(N, 3)
        M = (R2 @ arm.joint_R[j]).reshape(N, 3, 3)
        R = np.empty((N, 3, 3))
        R[:, :, 0] = c[:, j, None] * M[:, :, 0] + s[:, j, None] * M[:, :, 1]
        R[:, :, 1] = -s[:, j, None] * M[:, :, 0] + c[:, j, None] * M[:, :, 1]
        R[:, :, 2] = M[:, :, 2]
        Rs[:, j], ps[:, j] = R, p
    return Rs, ps


@dataclass
class Bodies:
    """Moving bodies at N configurations, rows as geometry.body_names (links, tray, object)."""

    cap_a: np.ndarray  # (N, n, 3)
    cap_b: np.ndarray  # (N, n, 3)
    cap_r: np.ndarray  # (n,)
    box_R: np.ndarray  # (N, 2, 3, 3) tray, object
    box_c: np.ndarray  # (N, 2, 3)
    box_half: np.ndarray  # (2, 3)

    @property
    def normal(self) -> np.ndarray:
        """(N, 3) contact normal."""
        return self.box_R[:, 1, :, 2]

    def spheres(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounding spheres: centres (N, n + 2, 3), radii (n + 2,)."""
        mid = 0.5 * (self.cap_a + self.cap_b)
        rc = 0.5 * np.linalg.norm(self.cap_b[0] - self.cap_a[0], axis=-1) + self.cap_r
        return (np.concatenate([mid, self.box_c], 1), np.concatenate([rc, np.linalg.norm(self.box_half, axis=-1)]))


def batch_bodies(arm: ExtendedArm, Q) -> Bodies:
    R, p = batch_link_frames(arm, Q)
    caps = arm.robot.capsules
    A = np.stack([c.a for c in caps])
    B = np.stack([c.b for c in caps])
    N, n = p.shape[:2]
    AB = np.stack([A, B], -1)  # (n, 3, 2)
    cap = np.stack([(R[:, k].reshape(3 * N, 3) @ AB[k]).reshape(N, 3, 2) for k in range(n)], 1)
    cap_a = cap[..., 0] + p
    cap_b = cap[..., 1] + p
    Rl, pl = R[:, -1], p[:, -1]
    Tt, Tc = arm.T_link_tray, arm.T_link_contact
    Rt = Rl @ Tt[:3, :3]
    ct = pl + Rl @ Tt[:3, 3] + Rt @ np.asarray(arm.tray.center, float)
    Ro = Rl @ Tc[:3, :3]
    half_o = 0.5 * np.asarray(arm.obj.size, float)
    co = pl + Rl @ Tc[:3, 3] + Ro @ np.array([0.0, 0.0, half_o[2]])
    box_half = np.stack([0.5 * np.asarray(arm.tray.size, float), half_o])
    return Bodies(cap_a, cap_b, np.array([c.radius for c in caps]), np.stack([Rt, Ro], 1), np.stack([ct, co], 1), box_half)


def batch_tilt(arm: ExtendedArm, Q) -> np.ndarray:
    """(N,) angle between the contact normal and world up [rad] (geometry.contact_normal_tilt)."""
    R, _ = batch_link_frames(arm, Q)
    nz = (R[:, -1] @ arm.T_link_contact[:3, 2])[:, 2]
    return np.arccos(np.clip(nz, -1.0, 1.0))


def _obb_aabb_distance(R, c, half, lo, hi) -> np.ndarray:
    """Exact distances between oriented boxes and axis-aligned boxes, pairwise (P,) (as geometry)."""
    corners = c[:, None] + np.einsum("pij,pkj->pki", R, UNIT_CORNERS[None] * half[:, None])
    d1 = segment_box_distance(corners[:, BOX_EDGES[:, 0]], corners[:, BOX_EDGES[:, 1]], lo[:, None], hi[:, None]).min(-1)
    bc, bh = 0.5 * (lo + hi), 0.5 * (hi - lo)
    local = np.einsum("pki,pij->pkj", bc[:, None] + UNIT_CORNERS[None] * bh[:, None] - c[:, None], R)
    d2 = segment_box_distance(local[:, BOX_EDGES[:, 0]], local[:, BOX_EDGES[:, 1]], -half[:, None], half[:, None]).min(-1)
    return np.minimum(d1, d2)


def _pair_distances(b: Bodies, iq, ib, lo, hi) -> np.ndarray:
    """Exact distance of body ib at configuration iq to the box [lo, hi] (all (P,)); rows as geometry."""
    n = b.cap_a.shape[1]
    out = np.empty(len(iq))
    cap = ib < n
    if np.any(cap):
        i, k = iq[cap], ib[cap]
        out[cap] = segment_box_distance(b.cap_a[i, k], b.cap_b[i, k], lo[cap], hi[cap]) - b.cap_r[k]
    box = ~cap
    if np.any(box):
        i, k = iq[box], ib[box] - n
        out[box] = _obb_aabb_distance(b.box_R[i, k], b.box_c[i, k], b.box_half[k], lo[box], hi[box])
    return out


def bodies_clear(b: Bodies, lo, hi, margin, rows=None) -> np.ndarray:
    """(N,) True where every body (or the listed rows) is farther than ``margin`` (scalar or (N,))
    from every box [lo, hi] (n_obs, 3): bounding spheres first, exact distances for the near pairs."""
    N = b.cap_a.shape[0]
    ok = np.ones(N, bool)
    if len(lo) == 0 or N == 0:
        return ok
    margin = np.broadcast_to(np.asarray(margin, float), (N,))
    cen, rad = b.spheres()
    if rows is not None:
        cen, rad = cen[:, rows], rad[rows]
    rows = np.arange(cen.shape[1]) if rows is None else np.asarray(rows)
    near = point_box_distance(cen[:, :, None], lo[None, None], hi[None, None]) - rad[None, :, None] <= margin[:, None, None]
    iq, ir, io = np.nonzero(near)
    if len(iq):
        d = _pair_distances(b, iq, rows[ir], lo[io], hi[io])
        ok[iq[d <= margin[iq]]] = False
    return ok


def min_clearance(b: Bodies, lo, hi, cap: float) -> np.ndarray:
    """(N,) smallest exact distance [m] of any body to any box [lo, hi] (n_obs, 3), or ``cap`` when
    every body's bounding sphere stays farther than ``cap`` (no obstacles: cap)."""
    N = b.cap_a.shape[0]
    out = np.full(N, float(cap))
    if len(lo) == 0 or N == 0:
        return out
    cen, rad = b.spheres()
    near = point_box_distance(cen[:, :, None], lo[None, None], hi[None, None]) - rad[None, :, None] <= cap
    iq, ir, io = np.nonzero(near)
    if len(iq):
        d = _pair_distances(b, iq, ir, lo[io], hi[io])
        np.minimum.at(out, iq, d)
    return out


def _base_box(arm: ExtendedArm) -> tuple[np.ndarray, np.ndarray]:
    c = arm.robot.base_capsule
    return (np.minimum(c.a, c.b) - c.radius)[None], (np.maximum(c.a, c.b) + c.radius)[None]


def static_ok(arm: ExtendedArm, b: Bodies, floor_z) -> np.ndarray:
    """(N,) the world-independent start/goal checks of the world generator (bar tilt and rest): forearm onward,
    tray and object clear of the base capsule's box; everything from the elbow on above the floor."""
    n = arm.n_q
    lo, hi = _base_box(arm)
    ok = bodies_clear(b, lo, hi, 0.0, rows=list(range(3, n + 2)))
    if floor_z is not None:
        zc = np.minimum(b.cap_a[:, 2:, 2], b.cap_b[:, 2:, 2]) - b.cap_r[2:]
        zb = b.box_c[:, :, 2] - np.einsum("nkj,kj->nk", np.abs(b.box_R[:, :, 2, :]), b.box_half)
        ok &= np.minimum(zc.min(1), zb.min(1)) >= floor_z
    return ok


def reach_bounds(arm: ExtendedArm) -> np.ndarray:
    """(n_q,) rho_i: an upper bound on the distance of any moving body point from joint i's axis.

    Chain bound: |o_k - o_i| <= sum_{i < j <= k} |joint_p[j]| plus the extent of body k about its
    own frame origin (capsule end + radius; box corners for the tray and object)."""
    n = arm.n_q
    ext = np.array([max(np.linalg.norm(c.a), np.linalg.norm(c.b)) + c.radius for c in arm.robot.capsules])
    b = batch_bodies(arm, np.zeros((1, n)))
    R, p = batch_link_frames(arm, np.zeros((1, n)))
    Rl, pl = R[0, -1], p[0, -1]
    for k in range(2):
        corners = b.box_c[0, k] + (UNIT_CORNERS * b.box_half[k]) @ b.box_R[0, k].T
        ext[-1] = max(ext[-1], np.linalg.norm((corners - pl) @ Rl, axis=1).max())
    step = np.linalg.norm(arm.joint_p[:n], axis=1)
    rho = np.empty(n)
    for i in range(n):
        rho[i] = max(step[i + 1 : k + 1].sum() + ext[k] for k in range(i, n))
    return rho
