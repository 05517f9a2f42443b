"""The MuJoCo MJCF and the Pinocchio model come from one description and must agree."""

from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from waitr_warp.model.mjcf import (
    BIT_ARM,
    BIT_OBJECT,
    BIT_OBSTACLE,
    BIT_TRAY,
    contact_pose,
    link_poses,
    object_pose,
    world_mjcf,
    world_model,
)
from waitr_warp.model.objects import ObjectSpec
from waitr_warp.model.pinocchio_model import build_model
from waitr_warp.model.robot import ExtendedArm, load_robot
from waitr_warp.sim.world import SimWorld

N_CONFIGS = 25


@pytest.fixture(scope="module")
def arm():
    return ExtendedArm(load_robot())


@pytest.fixture(scope="module")
def configs():
    rng = np.random.default_rng(7)
    return rng.uniform(-np.pi, np.pi, size=(N_CONFIGS, 7))


def _pin(arm, extended=True):
    model = build_model(arm, extended=extended)
    return model, model.createData()


def _pad(q, nq):
    return np.concatenate([q, np.zeros(nq - len(q))])


def _mj(model, q, qd=None):
    d = mujoco.MjData(model)
    d.qpos[:7] = q
    if qd is not None:
        d.qvel[:7] = qd
    mujoco.mj_forward(model, d)
    return d


def test_forward_kinematics_links_and_contact(arm, configs):
    m = world_model(arm, object_mode="welded")
    pm, pd = _pin(arm)
    names = [j.child for j in arm.robot.joints]
    worst = 0.0
    for q in configs:
        d = _mj(m, q)
        pin.forwardKinematics(pm, pd, _pad(q, pm.nq))
        pin.updateFramePlacements(pm, pd)
        Tn = link_poses(arm, q)
        for j, name in enumerate(names):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
            oMf = pd.oMf[pm.getFrameId(name)]
            for p_mj, R_mj in ((d.xpos[b], d.xmat[b].reshape(3, 3)), (Tn[j, :3, 3], Tn[j, :3, :3])):
                worst = max(worst, np.abs(p_mj - oMf.translation).max(), np.abs(R_mj - oMf.rotation).max())
        for site in ("gripper_base", "tray", "contact"):
            s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
            oMf = pd.oMf[pm.getFrameId(site)]
            worst = max(
                worst, np.abs(d.site_xpos[s] - oMf.translation).max(), np.abs(d.site_xmat[s].reshape(3, 3) - oMf.rotation).max()
            )
        Tc = contact_pose(arm, q)
        oMc = pd.oMf[pm.getFrameId("contact")]
        worst = max(worst, np.abs(Tc[:3, 3] - oMc.translation).max(), np.abs(Tc[:3, :3] - oMc.rotation).max())
    assert worst < 1e-9, worst


def test_mass_matrix_and_gravity_welded(arm, configs):
    """Object welded at the contact frame == Pinocchio's extended model (arm block)."""
    m = world_model(arm, object_mode="welded")
    assert m.nv == 7
    pm, pd = _pin(arm)
    errM = errG = 0.0
    for q in configs:
        d = _mj(m, q)
        M = np.zeros((7, 7))
        mujoco.mj_fullM(m, d, M)
        Mp = pin.crba(pm, pd, _pad(q, pm.nq))
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        errM = max(errM, np.abs(M - Mp[:7, :7]).max())
        G = pin.computeGeneralizedGravity(pm, pd, _pad(q, pm.nq))[:7]
        errG = max(errG, np.abs(d.qfrc_bias - G).max())
    assert errM < 1e-6, errM
    assert errG < 1e-6, errG


def test_bias_forces_with_velocity_welded(arm, configs):
    """C(q, qd) qd + G(q): MuJoCo qfrc_bias vs Pinocchio nonLinearEffects."""
    m = world_model(arm, object_mode="welded")
    pm, pd = _pin(arm)
    rng = np.random.default_rng(3)
    err = 0.0
    for q in configs:
        qd = rng.uniform(-1.2, 1.2, 7)
        d = _mj(m, q, qd)
        nle = pin.nonLinearEffects(pm, pd, _pad(q, pm.nq), _pad(qd, pm.nv))[:7]
        err = max(err, np.abs(d.qfrc_bias - nle).max())
    assert err < 1e-6, err


@pytest.mark.parametrize("mode", ["free", "none"])
def test_arm_block_without_object(arm, configs, mode):
    """A free object adds nothing to the arm's mass matrix; 'none' and 'free' match extended=False."""
    m = world_model(arm, q0=configs[0], object_mode=mode)
    pm, pd = _pin(arm, extended=False)
    err = 0.0
    for q in configs[:10]:
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        d.qpos[:7] = q
        mujoco.mj_forward(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        Mp = pin.crba(pm, pd, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        err = max(err, np.abs(M[:7, :7] - Mp).max(), np.abs(M[:7, 7:]).max() if m.nv > 7 else 0.0)
        err = max(err, np.abs(d.qfrc_bias[:7] - pin.computeGeneralizedGravity(pm, pd, q)).max())
    assert err < 1e-6, err


def test_armature_and_inertials_copied(arm):
    m = world_model(arm, object_mode="none")
    assert np.allclose(m.dof_armature[:7], arm.armature)
    assert np.all(m.dof_damping == 0) and not np.any(m.jnt_limited)
    assert np.all(m.actuator_gear[:, 0] == 1) and not np.any(m.actuator_ctrllimited)
    for j, spec in enumerate(arm.robot.joints):
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, spec.child)
        assert m.body_mass[b] == pytest.approx(arm.nominal.mass[j], rel=1e-12)
    # the lumped last link carries bracelet + gripper + tray
    last = arm.robot.joints[-1]
    assert arm.nominal.mass[6] == pytest.approx(last.mass + arm.robot.gripper.mass + arm.tray.mass)


def test_free_object_placed_on_contact_frame(arm, configs):
    for q in configs[:5]:
        m = world_model(arm, q0=q)
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        mujoco.mj_forward(m, d)
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
        Tc = contact_pose(arm, q)
        assert np.abs(d.xpos[b] - Tc[:3, 3]).max() < 1e-9
        assert np.abs(d.xmat[b].reshape(3, 3) - Tc[:3, :3]).max() < 1e-9
        pos, quat = object_pose(arm, q)
        assert np.allclose(pos, Tc[:3, 3]) and np.isclose(np.linalg.norm(quat), 1.0)
        # SimWorld.reset re-places it at any other configuration
        w = SimWorld(arm, q0=configs[0])
        w.reset(q)
        r = w.report()
        assert r.slip < 1e-9 and r.tilt < 1e-6 and abs(r.gap) < 1e-9
        # ... and moving with the tray when the arm starts with a velocity
        w.reset(q, qd0=np.linspace(-0.8, 0.8, 7))
        v_site, v_obj = np.zeros(6), np.zeros(6)
        mujoco.mj_objectVelocity(w.model, w.data, mujoco.mjtObj.mjOBJ_SITE, w._site, v_site, 0)
        mujoco.mj_objectVelocity(w.model, w.data, mujoco.mjtObj.mjOBJ_XBODY, w._obody, v_obj, 0)
        assert np.abs(v_site - v_obj).max() < 1e-12 and np.abs(v_site).max() > 0.1


def _collides(m, i, j):
    return bool((m.geom_contype[i] & m.geom_conaffinity[j]) or (m.geom_contype[j] & m.geom_conaffinity[i]))


def test_contact_masks_and_pair_friction(arm):
    obj = ObjectSpec(mu=0.37)
    a2 = ExtendedArm(arm.robot, arm.tray, obj)
    m = world_model(a2, obstacles=[((0.5, 0.0, 0.2), (0.1, 0.1, 0.1)), ((-0.5, 0.0, 0.2), (0.1, 0.2, 0.3))])
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(m.ngeom)]
    kind = {}
    for i, n in enumerate(names):
        kind[i] = (
            "arm"
            if n.endswith("_capsule") or n == "gripper"
            else "tray"
            if n == "tray"
            else "object"
            if n == "object"
            else "obstacle"
            if n.startswith("obstacle_")
            else "visual"
        )
    expected = {("arm", "obstacle"), ("tray", "obstacle"), ("object", "obstacle")}
    for i, j in itertools.combinations(range(m.ngeom), 2):
        pair = tuple(sorted((kind[i], kind[j])))
        want = pair in {tuple(sorted(p)) for p in expected}
        assert _collides(m, i, j) == want, (names[i], names[j])
    # tray-object only through the explicit pair, with the object's mu exactly and condim 3
    assert m.npair == 1
    pg = {names[m.pair_geom1[0]], names[m.pair_geom2[0]]}
    assert pg == {"tray", "object"}
    assert m.pair_dim[0] == 3 and np.allclose(m.pair_friction[0, :2], 0.37)
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and m.opt.impratio == pytest.approx(10.0)
    # obstacle sizes are half lengths in MJCF
    o1 = names.index("obstacle_1")
    assert np.allclose(m.geom_size[o1], [0.05, 0.1, 0.15]) and np.allclose(m.geom_pos[o1], [-0.5, 0, 0.2])
    for bits in (BIT_ARM, BIT_TRAY, BIT_OBJECT, BIT_OBSTACLE):
        assert bits & (bits - 1) == 0


def test_cylinder_object_and_bad_mode(arm):
    cyl = ExtendedArm(arm.robot, arm.tray, ObjectSpec(shape="cylinder", size=(0.06, 0.06, 0.08), inertia=None, com_height=0.04))
    m = world_model(cyl)
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object")
    assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER
    assert np.allclose(m.geom_size[g][:2], [0.03, 0.04])
    with pytest.raises(ValueError):
        world_mjcf(arm, object_mode="glued")
