"""rnea_extended's contact wrench w_o: statics in closed form, and MuJoCo's measured tray-object
contact forces along a slow motion in which the object does not slip."""

from __future__ import annotations

import numpy as np
import pytest

from waitr_warp.model.mjcf import contact_pose
from waitr_warp.model.pinocchio_model import build_model, rnea_extended
from waitr_warp.model.robot import ExtendedArm, load_robot
from waitr_warp.sim.configs import HOME_LEVEL
from waitr_warp.sim.control import ComputedTorque
from waitr_warp.sim.trajectory import Quintic
from waitr_warp.sim.world import SimWorld


@pytest.fixture(scope="module")
def arm():
    return ExtendedArm(load_robot())


@pytest.fixture(scope="module")
def pin_ext(arm):
    model = build_model(arm, extended=True)
    return model, model.createData()


def test_static_wrench_is_the_weight(arm, pin_ext):
    """At rest the tray carries the weight: f = R^T (m g e_z) in the contact frame, n = c x f."""
    model, data = pin_ext
    m, g, c = arm.obj.mass, arm.robot.gravity, arm.obj.com
    rng = np.random.default_rng(11)
    z = np.zeros(7)
    for q in rng.uniform(-np.pi, np.pi, size=(25, 7)):
        _, w = rnea_extended(model, data, q, z, z)
        R = contact_pose(arm, q)[:3, :3]
        f = R.T @ np.array([0.0, 0.0, m * g])
        assert np.allclose(w[:3], f, atol=1e-9)
        assert np.linalg.norm(w[:3]) == pytest.approx(m * g, rel=1e-12)
        assert np.allclose(w[3:], np.cross(c, f), atol=1e-9)
        assert w[5] == pytest.approx(0.0, abs=1e-12)  # no moment about the normal from gravity


@pytest.mark.parametrize("duration", [2.0, 1.0])
def test_wrench_matches_mujoco_contact_forces(arm, pin_ext, duration):
    """Sum of MuJoCo's tray->object contact forces (mj_contactForce, moved to the contact frame origin),
    averaged over 50 ms windows, vs w_o from RNEA on the desired trajectory."""
    model, data = pin_ext
    ref = Quintic(HOME_LEVEL, HOME_LEVEL + [0.4, 0.3, 0.0, 0.3, 0.0, 0.2, 0.3], duration)
    world = SimWorld(arm, q0=HOME_LEVEL)
    ctrl = ComputedTorque(arm)
    h = world.model.opt.timestep
    w_mj, w_ref, w_static, max_slip = [], [], [], 0.0
    z = np.zeros(7)
    for _ in range(int(round((duration + 0.3) / h))):
        q_d, qd_d, qdd_d = ref(world.time)
        world.step(ctrl(world.q, world.qd, q_d, qd_d, qdd_d))
        w_mj.append(world.tray_object_wrench())  # contacts and frame of the state before the step
        w_ref.append(rnea_extended(model, data, q_d, qd_d, qdd_d)[1])
        w_static.append(rnea_extended(model, data, q_d, z, z)[1])
        max_slip = max(max_slip, world.report().slip)
    assert max_slip < 1e-3
    w_mj, w_ref, w_static = map(np.array, (w_mj, w_ref, w_static))
    n_win = int(round(0.05 / h))
    worst_f = worst_n = dyn = 0.0
    for start in range(int(0.05 / h), len(w_mj) - n_win, n_win):
        sl = slice(start, start + n_win)
        a, b, s = w_mj[sl].mean(0), w_ref[sl].mean(0), w_static[sl].mean(0)
        worst_f = max(worst_f, np.abs(a[:3] - b[:3]).max())
        worst_n = max(worst_n, np.abs(a[3:] - b[3:]).max())
        dyn = max(dyn, np.abs(b[:3] - s[:3]).max())
    print(
        f"\n{duration} s move: |f_mj - f_rnea| <= {worst_f:.2e} N, |n_mj - n_rnea| <= {worst_n:.2e} N m, "
        f"dynamic part of f up to {dyn:.3f} N"
    )
    assert dyn > 0.02  # the motion's inertial forces are visible, so the comparison is not just statics
    assert worst_f < 0.01  # N (weight 1.69 N)
    assert worst_n < 1e-3  # N m
