"""Exact point geometry: distances against dense sampling, FK against an independent numpy chain,
static rest checks against the closed-form tilt thresholds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from waitr_warp.model.robot import ExtendedArm, load_robot
from waitr_warp.model.spatial import rot_z, rpy_to_matrix
from waitr_warp.scenes import geometry as g
from waitr_warp.scenes.scenario import Obstacle


@pytest.fixture(scope="module")
def arm():
    return ExtendedArm(load_robot())


def _random_q(arm, rng):
    lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    return rng.uniform(lo, hi)


# ---------------------------------------------------------------------------------------------- primitives


def test_segment_box_distance_matches_dense_sampling():
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 1.0, 20001)[:, None]
    for i in range(200):
        a, b = rng.uniform(-1, 1, (2, 3))
        if i % 4 == 0:  # axis-parallel segments (zero direction components)
            b = a.copy()
            b[i % 3] += rng.uniform(0.1, 0.8)
        c, h = rng.uniform(-0.5, 0.5, 3), rng.uniform(0.01, 0.4, 3)
        exact = float(g.segment_box_distance(a, b, c - h, c + h))
        sampled = float(g.point_box_distance(a + t * (b - a), c - h, c + h).min())
        assert exact <= sampled + 1e-12
        # sampling step along the segment bounds the gap
        assert sampled - exact <= np.linalg.norm(b - a) / 20000 + 1e-12


def test_segment_box_distance_special_cases():
    lo, hi = -np.ones(3), np.ones(3)
    assert g.segment_box_distance([-5, 0, 0], [5, 0, 0], lo, hi) == 0.0  # passes through
    assert g.segment_box_distance([0, 0, 0], [0.5, 0, 0], lo, hi) == 0.0  # inside
    assert g.segment_box_distance([3, 0, 0], [3, 0, 0], lo, hi) == pytest.approx(2.0)  # a point
    assert g.segment_box_distance([2, 2, -5], [2, 2, 5], lo, hi) == pytest.approx(math.sqrt(2))  # edge
    # closest to the box corner (1, 1) at the segment point (4.5, 4.5)
    assert g.segment_box_distance([4, 5, 0], [5, 4, 0], lo, hi) == pytest.approx(math.sqrt(2 * 3.5**2))
    # broadcasting: (n, 1, 3) segments against (1, m, 3) boxes
    a = np.zeros((4, 1, 3))
    b = np.ones((4, 1, 3))
    lo2 = np.full((1, 5, 3), 2.0)
    assert g.segment_box_distance(a, b, lo2, lo2 + 1).shape == (4, 5)


def test_obb_box_distance_matches_bounded_least_squares_and_sampling():
    rng = np.random.default_rng(1)
    lsq = pytest.importorskip("scipy.optimize").lsq_linear
    for _ in range(100):
        R = rpy_to_matrix(rng.uniform(-3, 3, 3))
        p, half = rng.uniform(-0.4, 0.4, 3), rng.uniform(0.001, 0.2, 3)
        c, h = rng.uniform(-0.4, 0.4, (3, 3)), rng.uniform(0.01, 0.2, (3, 3))
        exact = g.obb_box_distance(R, p, half, c - h, c + h)
        for k in range(3):
            # min |p + R u - y| over u in [-half, half], y in the box: a bounded least squares
            A = np.hstack([R, -np.eye(3)])
            res = lsq(A, -p, bounds=(np.r_[-half, c[k] - h[k]], np.r_[half, c[k] + h[k]]), method="bvls", tol=1e-14)
            assert exact[k] == pytest.approx(np.linalg.norm(A @ res.x + p), abs=1e-9)
        # points sampled on the oriented box never come closer than the exact distance
        u = rng.uniform(-1, 1, (2000, 3)) * half
        pts = p + u @ R.T
        for k in range(3):
            assert exact[k] <= g.point_box_distance(pts, c[k] - h[k], c[k] + h[k]).min() + 1e-12


def test_obb_box_distance_overlap_and_containment_are_zero():
    R = rot_z(0.3)
    # thin plate crossing a box without any plate vertex inside it
    assert g.obb_box_distance(R, np.zeros(3), np.array([1.0, 1.0, 0.01]), -np.full((1, 3), 0.1), np.full((1, 3), 0.1))[0] == 0
    # small box entirely inside
    assert g.obb_box_distance(R, np.zeros(3), np.full(3, 0.01), -np.ones((1, 3)), np.ones((1, 3)))[0] == 0
    # separated along x by 1 m
    d = g.obb_box_distance(np.eye(3), np.zeros(3), np.full(3, 0.5), np.array([[1.5, -1, -1]]), np.array([[2, 1, 1]]))
    assert d[0] == pytest.approx(1.0)


# ---------------------------------------------------------------------------------------------- kinematics


def _numpy_chain(arm, q):
    """World poses of the link frames from arm.joint_R / joint_p (no Pinocchio)."""
    R, p = np.eye(3), np.zeros(3)
    out = []
    for j in range(arm.n_q):
        p = p + R @ arm.joint_p[j]
        R = R @ arm.joint_R[j] @ rot_z(q[j])
        out.append((R, p))
    return out


def test_link_poses_match_an_independent_numpy_chain(arm):
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = _random_q(arm, rng)
        R, p = g.link_poses(arm, q)
        for j, (Rn, pn) in enumerate(_numpy_chain(arm, q)):
            np.testing.assert_allclose(R[j], Rn, atol=1e-12)
            np.testing.assert_allclose(p[j], pn, atol=1e-12)
        Rl, pl = _numpy_chain(arm, q)[-1]
        Rt, pt = g.frame_pose(arm, q, "tray")
        np.testing.assert_allclose(Rt, Rl @ arm.T_link_tray[:3, :3], atol=1e-12)
        np.testing.assert_allclose(pt, Rl @ arm.T_link_tray[:3, 3] + pl, atol=1e-12)


def test_capsules_chain_joint_to_joint_and_arm_upright_at_zero(arm):
    q = np.random.default_rng(3).uniform(-1, 1, 7)
    a, b, r = g.capsule_points(arm, q)
    _, p = g.link_poses(arm, q)
    # each link's capsule ends at the next joint's origin (as the robot file describes)
    np.testing.assert_allclose(b[:-1], p[1:], atol=1e-12)
    assert np.all(r > 0)
    # at q = 0 the Gen3 stands straight up: every capsule point has x, y ~ 0 (joint offsets are mm)
    a0, b0, _ = g.capsule_points(arm, np.zeros(7))
    assert np.all(np.abs(np.r_[a0[:, :2], b0[:, :2]]) < 0.03)
    assert b0[-1, 2] > 1.1


def test_tilt_at_zero_is_ninety_degrees(arm):
    # arm straight up: the tray hangs vertical, its normal horizontal
    assert g.contact_normal_tilt(arm, np.zeros(7)) == pytest.approx(math.pi / 2, abs=1e-6)


def test_distances_match_sampling_and_collision_flags(arm):
    rng = np.random.default_rng(4)
    q = _random_q(arm, rng)
    obstacles = [Obstacle(rng.uniform([-0.6, -0.6, 0.0], [0.6, 0.6, 1.0]), rng.uniform(0.01, 0.1, 3)) for _ in range(8)]
    d = g.arm_obstacle_distances(arm, q, obstacles)
    assert d.shape == (arm.n_q + 3, 8) and len(g.body_names(arm)) == d.shape[0]
    a, b, r = g.capsule_points(arm, q)
    t = np.linspace(0, 1, 4001)[:, None]
    for j in range(arm.n_q):
        pts = a[j] + t * (b[j] - a[j])
        for i, o in enumerate(obstacles):
            s = g.point_box_distance(pts, o.lo, o.hi).min() - r[j]
            assert d[j, i] <= s + 1e-12 and s - d[j, i] < 1e-3
    # an obstacle at the middle of the forearm capsule collides; the same box moved 2 m away does not
    mid = 0.5 * (a[3] + b[3])
    hit = Obstacle(mid, [0.02, 0.02, 0.02])
    assert g.in_collision(arm, q, [hit])
    far = Obstacle(mid + [0, 0, 5.0], [0.02, 0.02, 0.02])
    assert not g.in_collision(arm, q, [far])
    # margin: a box 3 cm from the tray surface is free at margin 0 but not at margin 0.05
    Rt, ct, half = g.tray_box(arm, q)
    n = Rt[:, 2]
    near = Obstacle(ct + n * (half[2] + 0.03 + 0.005 + arm.obj.height), [0.01, 0.01, 0.01])
    dn = g.arm_obstacle_distances(arm, q, [near])
    assert dn.min() > 0
    assert g.in_collision(arm, q, [near], margin=dn.min() + 1e-6)


def test_base_distance(arm):
    c = arm.robot.base_capsule
    inside = Obstacle(0.5 * (c.a + c.b), [0.01, 0.01, 0.01])
    away = Obstacle([0.5, 0.0, 0.05], [0.02, 0.02, 0.02])
    d = g.base_obstacle_distances(arm, [inside, away])
    assert d[0] < 0 and d[1] == pytest.approx(0.5 - 0.01 - c.radius)


# ---------------------------------------------------------------------------------------------- static rest


def test_static_wrench_is_weight_and_moment_about_contact_origin(arm):
    m, h, grav = arm.obj.mass, arm.obj.com_height, arm.robot.gravity
    # q = 0: contact normal horizontal, contact y points down (gravity along +y of the contact frame)
    w = g.static_wrench(arm, np.zeros(7))
    Rc, _ = g.frame_pose(arm, np.zeros(7), "contact")
    f_expected = -m * Rc.T @ np.array([0, 0, -grav])
    np.testing.assert_allclose(w[:3], f_expected, atol=1e-9)
    # moment about the contact-frame origin: the COM (0, 0, h) crossed with the weight it carries
    np.testing.assert_allclose(w[3:], np.cross([0, 0, h], f_expected), atol=1e-9)


def test_rest_checks_follow_the_tilt_thresholds(arm):
    """Object at rest on a still tray tilted by theta: slips iff tan(theta) > mu, tips iff
    tan(theta) > r / h, separates iff theta > 90 deg (WAITR eq. 3-5 on the weight)."""
    rng = np.random.default_rng(5)
    o = arm.obj
    seen = set()
    for _ in range(400):
        q = _random_q(arm, rng)
        th = g.contact_normal_tilt(arm, q)
        ok, why = g.rests(arm, q)
        if abs(math.tan(th) - o.mu) < 1e-3 or abs(math.tan(th) - o.contact_radius / o.com_height) < 1e-3:
            continue
        expected = th < math.pi / 2 and math.tan(th) < o.mu and math.tan(th) < o.contact_radius / o.com_height
        assert ok == expected, (th, why)
        seen.add(why)
        m = g.rest_margins(arm, q)
        assert (m["separation"] < 0) == (th < math.pi / 2)
    assert {"", "separation", "slip"} <= seen
