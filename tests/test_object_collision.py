"""The object on the tray and the gripper are occupancy volumes of the planner (issue 10, part 1).

* A world where only the object can reach an obstacle: the planner refuses the plan that would carry
  the object into it, and every plan it certifies keeps the object clear.
* Sampled truth (Pinocchio FK at q = q_d(t; k) + eps, |eps| <= eps_p): the object's corners (box) or
  rim points (cylinder) and the gripper box's corners lie in their occupancy zonotopes for every
  sampled k in K and t in each interval; along certified plans the true object and gripper stay
  clear of every obstacle. Zero misses.
* The volumes are the MuJoCo collision geoms (same description), and MuJoCo reports gripper- and
  object-obstacle contacts as collisions.
"""

import mujoco
import numpy as np
import pytest
from oracle.reach import desired_state

from waitr_warp.kernels import layout as L
from waitr_warp.model.mjcf import world_model
from waitr_warp.model.objects import ObjectSpec
from waitr_warp.model.robot import ExtendedArm
from waitr_warp.options import PlannerOptions
from waitr_warp.planning.planner import Planner
from waitr_warp.reachability import collision as C
from waitr_warp.reachability import reach as R
from waitr_warp.reachability.arena import eval_batch, read_arena
from waitr_warp.scenes import geometry
from waitr_warp.scenes.scenario import Obstacle, load_scenario, make_world
from waitr_warp.sim.world import SimWorld


@pytest.fixture(scope="module")
def default_world():
    return load_scenario("scenarios/default.toml")


def _row(arm, name):
    return geometry.body_names(arm).index(name)


def _object_only_world(w0, gap=0.015, size=0.03):
    """A cube obstacle level with the object's top face, ``gap`` [m] ahead of the object in the
    direction that k = e_1 (joint 1 by its whole k range) moves it; the plan k = e_1 drives the
    object ~1 cm into it while every other body stays >= 4 cm away. (The gap is wider than the
    object volume's k-independent buffer at the start, so plans that stay clear exist.)"""
    arm = w0.arm
    q0 = w0.q_start.copy()
    q1 = q0.copy()
    q1[0] += w0.planner.k_range[0]
    R0, c0, h0 = geometry.object_box(arm, q0)
    c1 = geometry.object_box(arm, q1)[1]
    u = (c1 - c0) / np.linalg.norm(c1 - c0)
    top = c0 + R0[:, 2] * h0[2]
    ob = _row(arm, "object")
    lo, hi = 0.0, 0.2
    for _ in range(60):  # bisection on the start clearance of the object
        s = 0.5 * (lo + hi)
        d = geometry.arm_obstacle_distances(arm, q0, [Obstacle(top + u * s, [size] * 3)])[ob, 0]
        lo, hi = (s, hi) if d < gap else (lo, s)
    obs = [Obstacle(top + u * hi, [size] * 3)]
    goal = q0.copy()
    goal[0] += 0.2
    return make_world(q0, goal, obs, arm=arm, name="object_only", validate=False), q1


def _plan_samples(m, q0, qd0, qdd0, k, rng, per_interval=4, n_t=None):
    """(interval, q) samples along the plan k: t inside every interval (ends included), q = q_d + eps."""
    n_t = n_t or 40
    i = np.repeat(np.arange(n_t), per_interval)
    u = rng.uniform(0, 1, len(i))
    u[::per_interval] = 0.0
    u[1::per_interval] = 1.0
    t = (i + u) * m.t_f / n_t
    eps = rng.uniform(-1, 1, (len(i), m.n_q)) * m.eps_p
    eps[::3] = np.sign(eps[::3]) * m.eps_p
    q = desired_state(q0, qd0, qdd0, m.kr_np, k, t, m.t_f)[0].T + eps
    return i, q


def test_object_only_obstacle_is_never_certified_into_contact(default_world, rng):
    w, q_hit = _object_only_world(default_world)
    arm = w.arm
    ob = _row(arm, "object")
    # the setting: only the object meets the obstacle, and only when the plan moves it there
    d_start = geometry.arm_obstacle_distances(arm, w.q_start, w.obstacles)[:, 0]
    d_hit = geometry.arm_obstacle_distances(arm, q_hit, w.obstacles)[:, 0]
    others = np.arange(len(d_start)) != ob
    assert d_start[ob] > 0.01 and d_hit[ob] <= 0.0
    assert d_start[others].min() > 0.04 and d_hit[others].min() > 0.04
    p = Planner([w], PlannerOptions(time_limit=10.0))
    p.warmup(w.q_start)
    R.reach_all(p.m, p.d, w.q_start)
    C.build(p.m, p.d, p.cd)
    # the plan k = e_1 (rest at q_hit) is refused, for the object
    k_hit = np.zeros(7)
    k_hit[0] = 1.0
    ok, why = p.recheck(k_hit)[0]
    assert not ok and "collision of object" in why, why
    # the planner pulls joint 1 towards the obstacle; whatever it certifies keeps the object clear
    n_cert = 0
    for trial in range(4):
        q0 = w.q_start
        wp_ = w.q_goal + (0 if trial == 0 else rng.uniform(-0.1, 0.1, 7))
        res = p.plan(q0, np.zeros(7), np.zeros(7), wp_, k_init=k_hit[None] if trial == 1 else None)[0]
        if not res.ok:
            continue
        n_cert += 1
        assert res.k[0] < 1.0
        i, q = _plan_samples(p.m, q0, np.zeros(7), np.zeros(7), res.k, rng, n_t=p.d.n_t)
        clear = np.array([geometry.arm_obstacle_distances(arm, qq, w.obstacles)[:, 0].min() for qq in q])
        assert clear.min() > 0.0, clear.min()
    assert n_cert >= 1  # not vacuous: it does move, short of the obstacle


def _volume_misses(m, d, H, v, i, k, q, pts_fn):
    """Points of the true body (pts_fn(q) -> (P, 3) world points and (P, 3) coordinates lambda in the
    volume's generators) that fall outside c(k) + G lambda + box of interval i. Returns the count."""
    c, rad = eval_batch(H, i, L.VOLC + v, np.repeat(k[None], len(i), 0))
    assert np.all(rad == 0.0)
    gen, box = d.vol_gen.numpy(), d.vol_box.numpy()
    misses = 0
    for s in range(len(i)):
        x, lam = pts_fn(q[s])
        assert np.all(np.abs(lam) <= 1.0 + 1e-12)
        resid = x - c[s] - lam @ gen[i[s], v].T
        misses += int((np.abs(resid) > box[i[s], v] + 1e-12).any(axis=1).sum())
    return misses


def _object_points(arm, m):
    """True object points (box corners / cylinder rim) and their coordinates in the padded volume."""
    v = m.vol_names.index("object")
    hv = np.linalg.norm(m.vol_gen.numpy()[v], axis=0)  # generator lengths = padded half sizes
    obj = arm.obj
    if obj.shape == "box":
        loc = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]) * obj.box_half
    else:
        th = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        r, hh = 0.5 * obj.size[0], 0.5 * obj.height
        loc = np.array([[r * np.cos(a), r * np.sin(a), z] for a in th for z in (-hh, hh)])
    lam = loc / hv

    def fn(q):
        Rw, cw, _ = geometry.object_box(arm, q)
        return cw + loc @ Rw.T, lam

    return v, fn


def _gripper_points(arm, m):
    v = m.vol_names.index("gripper")
    s = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], float)
    half = arm.robot.gripper_box.half

    def fn(q):
        Rw, cw, _ = geometry.gripper_box(arm, q)
        return cw + (s * half) @ Rw.T, s

    return v, fn


CYLINDER = ObjectSpec(shape="cylinder", size=(0.07, 0.07, 0.1), inertia=None, com_height=0.05)


@pytest.mark.parametrize("obj", [ObjectSpec(), CYLINDER], ids=["box", "cylinder"])
def test_object_and_gripper_points_inside_their_volumes(arm, obj, rng, capsys):
    """Random k in K (corners included) and the certified plans of the object-only world: every
    sampled object point and gripper corner lies in its occupancy zonotope (zero misses)."""
    a = ExtendedArm(arm.robot, arm.tray, obj)
    states = [
        (np.array([0.0, 0.5, 0.0, 1.5, 0.0, 1.0, 0.0]), np.zeros(7), np.zeros(7)),
        (rng.uniform(-2, 2, 7), rng.uniform(-0.6, 0.6, 7), rng.uniform(-1, 1, 7)),
    ]
    n_pts = misses = 0
    for q0, qd0, qdd0 in states:
        m = R.model_with(a, device="cpu", V_M=0.015, k_range=0.1)
        d = R.make_data(m, n_t=40, nmono=16)
        R.reach(m, d, q0, qd0, qdd0)
        H = read_arena(d.arena)
        ks = rng.uniform(-1, 1, (6, 7))
        ks[:2] = np.sign(ks[:2])
        for k in ks:
            i, q = _plan_samples(m, q0, qd0, qdd0, k, rng, per_interval=2)
            for v, fn in (_object_points(a, m), _gripper_points(a, m)):
                misses += _volume_misses(m, d, H, v, i, k, q, fn)
                n_pts += len(i) * len(fn(q[0])[0])
    with capsys.disabled():
        print(f"\n[object/gripper volumes, {obj.shape}] {n_pts} points, {misses} misses")
    assert n_pts >= 10_000 and misses == 0


@pytest.mark.parametrize("body", ["object", "gripper"])
def test_certified_plans_keep_object_and_gripper_clear(default_world, body, rng):
    """Obstacles 4 cm from the object (or the gripper) at the start (the volumes grow by up to ~3 cm
    over the plan: nmono = 8 truncation and the spread of orientations over K): plans certified towards
    random waypoints keep the true body clear of every obstacle at sampled t, eps (zero misses), and
    its points stay inside its volume."""
    w0 = default_world
    arm = w0.arm
    q0 = w0.q_start
    box = geometry.object_box if body == "object" else geometry.gripper_box
    Rb, cb, hb = box(arm, q0)
    obs = []
    for e in (Rb[:, 0], -Rb[:, 1], Rb[:, 2]):  # three sides of the body, 4 cm off
        j = np.argmax(np.abs(Rb.T @ e))
        obs.append(Obstacle(cb + e * (hb[j] + 0.04 + 0.015), [0.03, 0.03, 0.03]))
    obs = [o for o in obs if geometry.arm_obstacle_distances(arm, q0, [o]).min() > 0.002]
    assert obs
    w = make_world(q0, w0.q_goal, obs, arm=arm, name=f"{body}_close", validate=False)
    p = Planner([w], PlannerOptions(time_limit=10.0))
    p.warmup(q0)
    row = _row(arm, body)
    R.reach_all(p.m, p.d, q0)
    C.build(p.m, p.d, p.cd)
    assert p.cd.active.numpy()[:, p.m.vol_names.index(body)].any()  # its pairs reach the optimizer
    n_cert = n_samples = 0
    for _ in range(6):
        wp_ = q0 + rng.uniform(-0.3, 0.3, 7)
        res = p.plan(q0, np.zeros(7), np.zeros(7), wp_)[0]
        if not res.ok:
            continue
        n_cert += 1
        i, q = _plan_samples(p.m, q0, np.zeros(7), np.zeros(7), res.k, rng, n_t=p.d.n_t)
        dist = np.array([geometry.arm_obstacle_distances(arm, qq, obs)[row].min() for qq in q])
        n_samples += len(q)
        assert dist.min() > 0.0, dist.min()
        H = read_arena(p.d.arena)
        v, fn = (_object_points if body == "object" else _gripper_points)(arm, p.m)
        assert _volume_misses(p.m, p.d, H, v, i, res.k, q, fn) == 0
    assert n_cert >= 1 and n_samples >= 100


def test_volumes_are_the_mujoco_geoms(arm):
    """The tray, object and gripper volumes are exactly the MuJoCo geoms in the last link's frame
    (object: its welded geom; a cylinder's volume is its circumscribed prism), up to the object pad."""
    for obj in (ObjectSpec(), CYLINDER):
        a = ExtendedArm(arm.robot, arm.tray, obj)
        m = R.model_with(a, device="cpu")
        mj = world_model(a, object_mode="welded")
        dm = mujoco.MjData(mj)
        mujoco.mj_kinematics(mj, dm)
        link = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, a.robot.joints[-1].child)
        Rl, pl = dm.xmat[link].reshape(3, 3), dm.xpos[link]
        for name in ("tray", "object", "gripper"):
            v = m.vol_names.index(name)
            assert m.vol_frame.numpy()[v] == a.n_q - 1 and m.vol_ball[v] == 0.0
            g = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_GEOM, R.vol_geom_name(name))
            Rg = Rl.T @ dm.geom_xmat[g].reshape(3, 3)
            cg = Rl.T @ (dm.geom_xpos[g] - pl)
            np.testing.assert_allclose(m.vol_mid.numpy()[v], cg, atol=1e-9)
            size = mj.geom_size[g]
            half = size.copy() if mj.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX else np.array([size[0], size[0], size[1]])
            pad = R.OBJECT_PAD if name == "object" else 0.0
            np.testing.assert_allclose(m.vol_gen.numpy()[v], Rg @ np.diag(half + pad), atol=1e-9)
            if name != "object":  # the welded object has no contact bits; the free one, below
                assert mj.geom_contype[g] != 0  # a collision geom, not a visual one
        free = world_model(a)
        assert free.geom_contype[mujoco.mj_name2id(free, mujoco.mjtObj.mjOBJ_GEOM, "object")] != 0


def test_mujoco_reports_gripper_and_object_contacts(arm):
    """An obstacle on the gripper is an arm contact ('gripper'), one on the object an object contact."""
    q0 = np.array([0.0, 0.5, 0.0, 1.5, 0.0, 1.0, 0.0])
    for box, key in ((geometry.gripper_box, "gripper"), (geometry.object_box, "object")):
        _, c, _ = box(arm, q0)
        sim = SimWorld(arm, obstacles=[(c, (0.02, 0.02, 0.02))], q0=q0)
        sim.step(np.zeros(7))
        rep = sim.report()
        if key == "gripper":
            assert ("gripper", "obstacle_0") in {(a_, b_) for a_, b_, _ in rep.arm_contacts}
        else:
            assert "obstacle_0" in {b_ for b_, _ in rep.object_contacts}
