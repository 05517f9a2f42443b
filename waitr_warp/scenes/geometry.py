"""Exact point geometry of the arm, tray and object among box obstacles (no set-based code here).

Used to validate scenarios, generate random worlds and print clearances. Everything is evaluated at
one configuration q with Pinocchio forward kinematics on the model built by
:func:`waitr_warp.model.pinocchio_model.build_model`.

Bodies checked against obstacles, in this row order (see :func:`body_names`):
    the n_q link capsules (in each link frame), the tray plate (a box in the tray frame), the
    object (its bounding box in the contact frame: a cylinder is replaced by its bounding box) and
    the gripper's collision box (``RobotDescription.gripper_box``, in the gripper frame).
The fixed base capsule (in the world frame) is handled apart by :func:`base_obstacle_distances`.

Obstacles are axis-aligned boxes in the world (robot base) frame, given by centre and full side
lengths [m]. Distances are exact Euclidean distances between the solids [m]; where solids overlap the
value is clipped: 0 between boxes and -radius between a capsule and a box (not a penetration depth).
"""

from __future__ import annotations

import weakref

import numpy as np
import pinocchio as pin

from waitr_warp.model.pinocchio_model import build_model, rnea_extended
from waitr_warp.model.robot import ExtendedArm

# --------------------------------------------------------------------------------------------------
# Exact primitives


def point_box_distance(p, lo, hi) -> np.ndarray:
    """Distance from points to axis-aligned boxes (0 inside).

    Args:
        p: (..., 3) points [m]; lo, hi: (..., 3) box corners [m] (broadcast against p).
    Returns:
        (...,) distances [m].
    """
    p, lo, hi = np.asarray(p, float), np.asarray(lo, float), np.asarray(hi, float)
    d = np.maximum(np.maximum(lo - p, p - hi), 0.0)
    return np.sqrt((d * d).sum(-1))


def segment_box_distance(a, b, lo, hi) -> np.ndarray:
    """Exact distance from segments a -> b to axis-aligned boxes [lo, hi] (0 where they meet).

    The squared distance f(t) from p(t) = a + t (b - a), t in [0, 1], to the box is convex and
    piecewise quadratic in t; its pieces change where some coordinate crosses a face plane. The
    minimum is at t = 0, t = 1, a crossing, or the stationary point of one piece's quadratic clamped
    to that piece; all candidates are evaluated (vectorised) and the smallest is returned.

    Args:
        a, b: (..., 3) segment end points [m]; lo, hi: (..., 3) box corners [m]; all broadcast.
    Returns:
        (...,) distances [m].
    """
    a, b, lo, hi = np.broadcast_arrays(*(np.asarray(x, float) for x in (a, b, lo, hi)))
    d = b - a
    with np.errstate(divide="ignore", invalid="ignore"):
        t_lo = (lo - a) / d
        t_hi = (hi - a) / d
    cross = np.concatenate([t_lo, t_hi], -1)
    cross = np.where(np.isfinite(cross), np.clip(cross, 0.0, 1.0), 0.0)
    knots = np.sort(np.concatenate([np.zeros(a.shape[:-1] + (1,)), cross, np.ones(a.shape[:-1] + (1,))], -1), -1)  # (..., 8)
    t0, t1 = knots[..., :-1], knots[..., 1:]  # pieces (..., 7)
    tm = 0.5 * (t0 + t1)
    pm = a[..., None, :] + tm[..., None] * d[..., None, :]  # (..., 7, 3)
    below = pm < lo[..., None, :]
    above = pm > hi[..., None, :]
    target = np.where(below, lo[..., None, :], np.where(above, hi[..., None, :], 0.0))
    act = below | above
    dd = np.where(act, d[..., None, :], 0.0)
    num = (dd * (target - a[..., None, :])).sum(-1)
    den = (dd * dd).sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = np.where(den > 0, num / den, tm)
    ts = np.clip(ts, t0, t1)
    cand = np.concatenate([knots, ts], -1)  # (..., 15)
    pts = a[..., None, :] + cand[..., None] * d[..., None, :]
    return point_box_distance(pts, lo[..., None, :], hi[..., None, :]).min(-1)


#: (8, 3) the corners of the cube [-1, 1]^3 (a box's corners: p + (UNIT_CORNERS * half) R^T)
UNIT_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
BOX_EDGES = np.array(
    [(i, j) for i in range(8) for j in range(i + 1, 8) if np.sum(UNIT_CORNERS[i] != UNIT_CORNERS[j]) == 1]
)  # (12, 2)


def box_edges(R, p, half) -> tuple[np.ndarray, np.ndarray]:
    """End points (12, 3), (12, 3) of the edges of the box R diag(half) [-1, 1]^3 + p."""
    corners = p + (UNIT_CORNERS * half) @ np.asarray(R).T
    return corners[BOX_EDGES[:, 0]], corners[BOX_EDGES[:, 1]]


def obb_box_distance(R, p, half, lo, hi) -> np.ndarray:
    """Exact distance from an oriented box to axis-aligned boxes (0 where they meet).

    For two convex polytopes a closest pair of points can always be chosen with one point on an
    edge of one of them, and two polytopes that meet have an edge of one touching the other (or one
    inside the other, whose edges then touch it). So the distance is the smallest segment-box
    distance over the 12 edges of each box against the other box (each box's edges taken in the
    other box's frame, where that box is axis-aligned).

    Args:
        R: (3, 3) orientation and p: (3,) centre of the oriented box in the world; half: (3,) its
            half side lengths [m]. lo, hi: (n, 3) corners of the axis-aligned boxes [m].
    Returns:
        (n,) distances [m].
    """
    R, p, half = np.asarray(R, float), np.asarray(p, float), np.asarray(half, float)
    lo, hi = np.atleast_2d(lo), np.atleast_2d(hi)
    ea, eb = box_edges(R, p, half)  # world frame
    d1 = segment_box_distance(ea[None], eb[None], lo[:, None], hi[:, None]).min(-1)
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
    ends = [box_edges(np.eye(3), c[i], h[i]) for i in range(len(c))]
    ua = np.stack([(e[0] - p) @ R for e in ends])  # (n, 12, 3) in OBB frame
    ub = np.stack([(e[1] - p) @ R for e in ends])
    d2 = segment_box_distance(ua, ub, -half, half).min(-1)
    return np.minimum(d1, d2)


# --------------------------------------------------------------------------------------------------
# Kinematics

_CACHE: dict[int, tuple] = {}


def _model(arm: ExtendedArm):
    """Pinocchio model/data of the arm (no object joint), cached per ExtendedArm object."""
    key = id(arm)
    hit = _CACHE.get(key)
    if hit is not None and hit[0]() is arm:
        return hit[1], hit[2], hit[3], hit[4]
    model = build_model(arm, extended=False, armature=False)
    data = model.createData()
    dyn = build_model(arm, extended=True, armature=False)
    _CACHE[key] = (weakref.ref(arm), model, data, dyn, dyn.createData())
    weakref.finalize(arm, _CACHE.pop, key, None)
    return model, data, dyn, _CACHE[key][4]


def link_poses(arm: ExtendedArm, q) -> tuple[np.ndarray, np.ndarray]:
    """World poses of the n_q link frames at q.

    Args:
        q: (n_q,) joint positions [rad].
    Returns:
        R: (n_q, 3, 3) rotations, p: (n_q, 3) origins [m] (link j is moved by joint j + 1).
    """
    model, data, _, _ = _model(arm)
    pin.forwardKinematics(model, data, np.asarray(q, float))
    R = np.stack([data.oMi[j].rotation for j in range(1, model.njoints)])
    p = np.stack([data.oMi[j].translation for j in range(1, model.njoints)])
    return R, p


def frame_pose(arm: ExtendedArm, q, name: str) -> tuple[np.ndarray, np.ndarray]:
    """World pose (R (3, 3), p (3,) [m]) of a frame: a link name, ``gripper_base``, ``tray`` or ``contact``."""
    model, data, _, _ = _model(arm)
    pin.framesForwardKinematics(model, data, np.asarray(q, float))
    M = data.oMf[model.getFrameId(name)]
    return M.rotation.copy(), M.translation.copy()


def capsule_points(arm: ExtendedArm, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Link capsules in the world at q: a (n_q, 3), b (n_q, 3) end points [m] and radii (n_q,) [m]."""
    R, p = link_poses(arm, q)
    caps = arm.robot.capsules
    a = np.stack([R[j] @ c.a + p[j] for j, c in enumerate(caps)])
    b = np.stack([R[j] @ c.b + p[j] for j, c in enumerate(caps)])
    return a, b, np.array([c.radius for c in caps])


def tray_box(arm: ExtendedArm, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tray plate in the world at q: rotation (3, 3), centre (3,) [m], half side lengths (3,) [m]."""
    R, p = frame_pose(arm, q, "tray")
    return R, p + R @ np.asarray(arm.tray.center, float), 0.5 * np.asarray(arm.tray.size, float)


def object_box(arm: ExtendedArm, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The object's bounding box in the world at q: rotation, centre [m], half side lengths [m].

    The box stands on the contact plane (contact-frame z from 0 to the object's height)."""
    R, p = frame_pose(arm, q, "contact")
    return R, p + R @ arm.obj.box_center, arm.obj.box_half


def gripper_box(arm: ExtendedArm, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The gripper's collision box in the world at q: rotation, centre [m], half side lengths [m]."""
    R, p = frame_pose(arm, q, "gripper_base")
    b = arm.robot.gripper_box
    return R, p + R @ np.asarray(b.center, float), b.half


def body_names(arm: ExtendedArm) -> list[str]:
    """Row names of :func:`arm_obstacle_distances`: the links, then ``tray``, ``object``, ``gripper``
    (the order of the planner's volumes, ``ReachModel.vol_names``)."""
    return [j.child for j in arm.robot.joints] + ["tray", "object", "gripper"]


def _obstacle_bounds(obstacles):
    if len(obstacles) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    c = np.array([np.asarray(o.center, float) for o in obstacles])
    s = np.array([np.asarray(o.size, float) for o in obstacles])
    return c - 0.5 * s, c + 0.5 * s


def arm_obstacle_distances(arm: ExtendedArm, q, obstacles) -> np.ndarray:
    """Exact clearance of every moving body to every obstacle at q.

    Args:
        q: (n_q,) joint positions [rad]; obstacles: sequence with ``center`` (3,) and ``size`` (3,) [m].
    Returns:
        (n_q + 3, n_obs) distances [m]; rows as in :func:`body_names` (links, tray, object, gripper).
        Capsule rows are segment distance minus radius (clipped at -radius when the segment
        enters the box); box rows are clipped at 0.
    """
    lo, hi = _obstacle_bounds(obstacles)
    n = arm.n_q
    out = np.empty((n + 3, len(lo)))
    if len(lo) == 0:
        return out
    a, b, r = capsule_points(arm, q)
    out[:n] = segment_box_distance(a[:, None], b[:, None], lo[None], hi[None]) - r[:, None]
    out[n] = obb_box_distance(*tray_box(arm, q), lo, hi)
    out[n + 1] = obb_box_distance(*object_box(arm, q), lo, hi)
    out[n + 2] = obb_box_distance(*gripper_box(arm, q), lo, hi)
    return out


def base_obstacle_distances(arm: ExtendedArm, obstacles) -> np.ndarray:
    """(n_obs,) clearance [m] of each obstacle to the fixed base capsule (world frame)."""
    lo, hi = _obstacle_bounds(obstacles)
    c = arm.robot.base_capsule
    return segment_box_distance(c.a[None], c.b[None], lo, hi) - c.radius


def in_collision(arm: ExtendedArm, q, obstacles, margin: float = 0.0) -> bool:
    """True when a link capsule, the tray, the object or the gripper is within ``margin`` [m] of an obstacle."""
    if len(obstacles) == 0:
        return False
    return bool(np.any(arm_obstacle_distances(arm, q, obstacles) <= margin))


def min_height(arm: ExtendedArm, q) -> float:
    """Lowest world z [m] reached by the link capsules (from the elbow on), tray, object and gripper at q.

    The first two links are left out: they hang from the base and never reach below it."""
    a, b, r = capsule_points(arm, q)
    z = [np.minimum(a[2:, 2], b[2:, 2]) - r[2:]]
    for R, p, half in (tray_box(arm, q), object_box(arm, q), gripper_box(arm, q)):
        ca, cb = box_edges(R, p, half)
        z.append(np.array([min(ca[:, 2].min(), cb[:, 2].min())]))
    return float(np.concatenate(z).min())


def contact_normal(arm: ExtendedArm, q) -> np.ndarray:
    """(3,) unit contact normal (contact-frame z) in the world at q."""
    return frame_pose(arm, q, "contact")[0][:, 2]


def contact_normal_tilt(arm: ExtendedArm, q) -> float:
    """Angle [rad] between the contact normal and world up (0 = tray level, object on top)."""
    return float(np.arccos(np.clip(contact_normal(arm, q)[2], -1.0, 1.0)))


# --------------------------------------------------------------------------------------------------
# Static rest of the object (WAITR eq. 3-5 at qd = qdd = 0)


def static_wrench(arm: ExtendedArm, q) -> np.ndarray:
    """(6,) contact wrench (f [N], n [N m]) in the contact frame holding the object still at q.

    From :func:`rnea_extended` at (q, 0, 0) with the nominal parameters; the moment is about the
    contact-frame origin, which lies on the contact plane under the object's COM: the same point
    about which WAITR's tip constraint (eq. 5) measures the moment."""
    _, _, dyn, ddata = _model(arm)
    z = np.zeros(arm.n_q)
    return rnea_extended(dyn, ddata, np.asarray(q, float), z, z)[1]


def rest_margins(arm: ExtendedArm, q, wrench=None) -> dict[str, float]:
    """WAITR's contact constraints (eq. 3-5) on a wrench; each value must be <= 0 for the object to rest.

    Returns a dict with ``separation`` = -f_z [N], ``slip`` = f_x^2 + f_y^2 - (mu f_z)^2 [N^2] and
    ``tip`` = n_x^2 + n_y^2 - (r f_z)^2 [N^2 m^2] (mu, r: the object's friction and contact radius).
    The wrench defaults to :func:`static_wrench` at q."""
    w = static_wrench(arm, q) if wrench is None else np.asarray(wrench, float)
    f, n = w[:3], w[3:]
    mu, r = arm.obj.mu, arm.obj.contact_radius
    return {
        "separation": float(-f[2]),
        "slip": float(f[0] ** 2 + f[1] ** 2 - (mu * f[2]) ** 2),
        "tip": float(n[0] ** 2 + n[1] ** 2 - (r * f[2]) ** 2),
    }


def rests(arm: ExtendedArm, q) -> tuple[bool, str]:
    """(True, "") when the object can rest on the still tray at q, else (False, which check fails)."""
    m = rest_margins(arm, q)
    for key in ("separation", "slip", "tip"):
        if not m[key] < 0.0:
            return False, key
    return True, ""
