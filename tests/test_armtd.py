"""ARMTD on the Fetch: the description (URDF numbers -> Pinocchio/MuJoCo), the JRS and volume containment
against independent point computations, exact joint-limit rows, certified constraints against exact
geometry, scenes, a closed-loop trial and the CLI."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from waitr_warp.armtd import geometry as G
from waitr_warp.armtd import model as M
from waitr_warp.armtd import trajectory as T
from waitr_warp.armtd.planner import ArmtdPlanner
from waitr_warp.armtd.scene import load_scene, random_scene, scene_from_dict, scene_to_toml
from waitr_warp.errors import InputError
from waitr_warp.kernels import layout as L
from waitr_warp.model.pinocchio_model import build_model
from waitr_warp.model.robot import load_arm
from waitr_warp.reachability.arena import read_arena

# fetch_arm.md, URDF form: origin xyz in the parent link, axis in the child link
URDF = [
    ((0.03265, 0, 0.72601), (0, 0, 1)),
    ((0.117, 0, 0.06), (0, 1, 0)),
    ((0.219, 0, 0), (1, 0, 0)),
    ((0.133, 0, 0), (0, 1, 0)),
    ((0.197, 0, 0), (1, 0, 0)),
    ((0.1245, 0, 0), (0, 1, 0)),
    ((0.1385, 0, 0), (1, 0, 0)),
]
CYL = [(2, (-0.219, 0, 0), (0.133, 0, 0)), (4, (-0.197, 0, 0), (0.1245, 0, 0)), (6, (-0.1385, 0, 0), (0.16645, 0, 0))]
R_CYL = 0.146


def _rot(axis, a):
    k = np.asarray(axis, float)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


def urdf_fk(q):
    """URDF link poses (R, p) from the fact sheet's numbers (independent of the loader)."""
    R, p, out = np.eye(3), np.zeros(3), []
    for (xyz, axis), qj in zip(URDF, q):
        p = p + R @ np.asarray(xyz, float)
        R = R @ _rot(axis, qj)
        out.append((R.copy(), p.copy()))
    return out


@pytest.fixture(scope="module")
def arm():
    return load_arm(M.FETCH)


@pytest.fixture(scope="module")
def model():
    return M.make_model(device="cpu")


def _rand_q(arm, rng):
    lo = np.where(np.isfinite(arm.lower), arm.lower, -math.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, math.pi)
    return rng.uniform(lo, hi)


def test_fetch_description_matches_urdf_in_pinocchio_and_mujoco(arm):
    import mujoco

    from waitr_warp.model.mjcf import world_model

    pm = build_model(arm, extended=False)
    pd = pm.createData()
    mm = world_model(arm, object_mode="none")
    md = mujoco.MjData(mm)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = _rand_q(arm, rng)
        pin.forwardKinematics(pm, pd, q)
        md.qpos[:7] = q
        mujoco.mj_kinematics(mm, md)
        for j, (Ru, pu) in enumerate(urdf_fk(q)):
            Tp = pd.oMi[j + 1]
            assert np.allclose(Tp.translation, pu, atol=1e-12)
            # same link: our frame is the URDF link turned by axis_R
            assert np.allclose(Tp.rotation, Ru @ arm.robot.joints[j].axis_R, atol=1e-12)
            b = mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_BODY, arm.robot.joints[j].child)
            assert np.allclose(md.xpos[b], pu, atol=1e-9)
    # inertia: the link's COM lands on the same world point
    q = _rand_q(arm, rng)
    pin.forwardKinematics(pm, pd, q)
    com_urdf = urdf_fk(q)[1][0] @ np.array([0.1432, 0.0072, -0.0001]) + urdf_fk(q)[1][1]
    assert np.allclose(pd.oMi[2].act(pm.inertias[2].lever), com_urdf, atol=1e-12)


def test_ka_box_eq_36_37():
    s = M.ArmtdSettings()
    c, d = s.ka_box([0.0, 0.3, -1.0, 3.0, math.pi, -0.05, 0.0])
    assert np.allclose(c, 0.0)
    assert np.allclose(d, [math.pi / 24, math.pi / 24, 1 / 3, 1.0, math.pi / 3, math.pi / 24, math.pi / 24])


def _eval(H, r, s, x):
    """Value (components) and radius of arena PZ (row r, slot s) at x (numpy evaluator)."""
    n, w = H.cnt[r, s], H.wid[r, s]
    val = np.zeros(w)
    for m in range(n):
        k = int(H.key[r, s, m])
        mono = np.prod([x[i] ** ((k >> (4 * i)) & 15) for i in range(7)])
        val += H.coef[r, s, m, :w] * mono
    return val, H.rad[r, s, :w]


def _in_zonotope(p, c, gens, tol=1e-9):
    """p in c + sum_l g_l [-1, 1] (3-D: facet normals are cross products of generator pairs)."""
    gens = [g for g in gens if np.linalg.norm(g) > 0]
    d = p - c
    for i in range(len(gens)):
        for j in range(i + 1, len(gens)):
            nrm = np.cross(gens[i], gens[j])
            if np.linalg.norm(nrm) < 1e-12:
                continue
            nrm /= np.linalg.norm(nrm)
            if abs(nrm @ d) > sum(abs(nrm @ g) for g in gens) + tol:
                return False
    return True


@pytest.mark.parametrize("speed", [0.0, 1.0, 3.0])
def test_jrs_and_volumes_contain_sampled_motion(model, arm, speed):
    """Sampled x, t in every interval, points in each cylinder via Pinocchio FK: 0 misses."""
    rng = np.random.default_rng(int(10 * speed) + 1)
    d = M.make_data(model, [])
    s = model.settings
    pm = build_model(arm, extended=False)
    pd = pm.createData()
    q0 = _rand_q(arm, rng)
    qd0 = rng.uniform(-1, 1, 7) * speed
    M.reach(model, d, q0, qd0)
    H = read_arena(d.rd.arena)
    gen, box = d.rd.vol_gen.numpy(), d.rd.vol_box.numpy()
    res = d.res.numpy()
    n_t = d.n_t
    misses = checks = 0
    sl_misses = sl_checks = 0
    dirs = rng.normal(size=(48, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    width = []
    for it in rng.choice(n_t, 16, replace=False).tolist() + [0, n_t - 1]:
        for _ in range(6):
            x = rng.uniform(-1, 1, 7)
            x[rng.random(7) < 0.3] = rng.choice([-1.0, 1.0])
            t = (it + rng.random()) * s.dt
            q, _, _ = T.state(q0, qd0, d.ca[0] + d.dka[0] * x, t, s.t_plan, s.t_final)
            for j in range(7):
                for slot, val in ((L.Q + j, q[j]), (L.COS + j, math.cos(q[j])), (L.SIN + j, math.sin(q[j]))):
                    v, r = _eval(H, it, int(slot), x)
                    checks += 1
                    misses += not (abs(val - v[0]) <= r[0] + 1e-12)
                    width.append(r[0])
            pin.forwardKinematics(pm, pd, q)
            for v_i, (f, a, b) in enumerate(CYL):
                c, _ = _eval(H, it, int(L.VOLC) + v_i, x)
                gens = [gen[it, v_i][:, k] for k in range(3)] + [box[it, v_i][k] * np.eye(3)[k] for k in range(3)]
                # the sliced set: generators evaluated at x, the disk's ellipse, the k-independent res
                g0, g1, g2 = (_eval(H, it, model.gen_slot + 3 * v_i + k, x)[0] for k in range(3))
                Ru, pu = urdf_fk(q)[f]
                for _ in range(8):  # points of the cylinder (URDF frame of link f)
                    u = rng.random()
                    ang = rng.uniform(0, 2 * math.pi)
                    rad = R_CYL * math.sqrt(rng.random()) if rng.random() < 0.5 else R_CYL
                    pl = (1 - u) * np.asarray(a) + u * np.asarray(b) + rad * np.array([0, math.cos(ang), math.sin(ang)])
                    pw = pd.oMi[f + 1].act(arm.robot.joints[f].axis_R.T @ pl)
                    assert np.allclose(pw, pu + Ru @ pl, atol=1e-12)
                    checks += 1
                    misses += not _in_zonotope(pw, c, gens)
                    # support-function test of the sliced set in 48 random directions and along pw - c
                    dv = pw - c
                    nn = np.vstack([dirs, dv / max(np.linalg.norm(dv), 1e-300)])
                    sup = np.abs(nn @ g0) + np.hypot(nn @ g1, nn @ g2) + np.abs(nn) @ res[it, v_i]
                    sl_checks += 1
                    sl_misses += bool(np.any(nn @ dv > sup + 1e-12))
    assert checks > 3000
    assert misses == 0, f"{misses} of {checks} samples outside the sets"
    assert sl_checks > 1000 and sl_misses == 0, f"{sl_misses} of {sl_checks} samples outside the sliced sets"
    assert d.rd.arena.flags.numpy()[:, 1].max() == 0


def test_limit_rows_are_exact_and_differentiate(model):
    rng = np.random.default_rng(3)
    s = model.settings
    lo, hi = model.q_lo, model.q_hi
    tt = np.linspace(0, s.t_final, 4001)
    agree = 0
    for _ in range(200):
        q0 = rng.uniform(np.where(np.isfinite(lo), lo + 0.02, -3), np.where(np.isfinite(hi), hi - 0.02, 3))
        qd0 = rng.uniform(-2.5, 2.5, 7)
        ca, dk = s.ka_box(qd0)
        rows = T.LimitRows(q0, qd0, ca, dk, lo, hi, model.qd_lim, s.t_plan, s.t_final)
        x = rng.uniform(-1, 1, 7)
        v, J = rows(x)
        q, qd, _ = T.state(q0, qd0, ca + dk * x, tt, s.t_plan, s.t_final)
        L_ = rows.lim
        dense = np.concatenate(
            [
                q[:, L_].max(0) - hi[L_],
                q[-1, L_] - hi[L_],
                lo[L_] - q[:, L_].min(0),
                lo[L_] - q[-1, L_],
                qd.max(0) - model.qd_lim,
                -model.qd_lim - qd.min(0),
            ]
        )
        n = len(L_)
        # the plan-phase rows bound the whole plan together with the final rows
        assert np.all(np.maximum(v[:n], v[n : 2 * n]) >= dense[:n] - 1e-9)
        assert np.all(np.maximum(v[2 * n : 3 * n], v[3 * n : 4 * n]) >= dense[2 * n : 3 * n] - 1e-9)
        assert np.all(np.abs(np.maximum(v[:n], v[n : 2 * n]) - dense[:n]) < 1e-5)
        # speed: max over the plan is max(qd0, v_p, 0) (rest at t_f); the rows bound v_p, |qd0| <= qd_lim is the state's
        lim = model.qd_lim
        assert np.allclose(np.maximum(v[4 * n : 4 * n + 7], np.maximum(qd0, 0) - lim), dense[4 * n : 4 * n + 7], atol=1e-9)
        assert np.allclose(np.maximum(v[4 * n + 7 :], -lim - np.minimum(qd0, 0)), dense[4 * n + 7 :], atol=1e-9)
        agree += 1
        e = 1e-6
        for i in range(7):
            dx = np.zeros(7)
            dx[i] = e
            fd = (rows(x + dx)[0] - rows(x - dx)[0]) / (2 * e)
            ok = np.abs(fd - J[:, i]) < 1e-4 * (1 + np.abs(fd))
            assert ok.mean() > 0.97  # kinks (argmax switches) may sit between the two points
    assert agree == 200


def test_certified_plans_clear_obstacles_and_self_exactly(model):
    """Where the sliced constraints certify x, the exact cylinders (MuJoCo contacts, every 1 ms of the
    whole plan to rest) clear every box and each other; a moving start included."""
    from waitr_warp.armtd.run import Playback

    rng = np.random.default_rng(7)
    s = model.settings
    scene = random_scene(2, 0, model)
    pl = ArmtdPlanner(scene.obstacles, settings=M.ArmtdSettings(time_limit=60.0))  # wall budget: not under test here
    q0 = scene.start
    n_cert = 0
    for qd0 in (np.zeros(7), 0.4 * (scene.goal - scene.start) / np.abs(scene.goal - scene.start).max()):
        res = pl.plan(q0, qd0, scene.goal)[0]
        assert res.ok, res.reason
        for i in range(8):
            x = res.k if i == 0 else np.clip(res.k + rng.uniform(-0.5, 0.5, 7), -1, 1)
            ok, _ = pl.recheck(0, x)
            if not ok:
                continue
            n_cert += 1
            sim = Playback(pl.m.arm, pl.m.volumes, pl.m.pairs, scene.obstacles, q0)
            sim.follow(q0, qd0, pl.ka(0, x), 0.0, s.t_final, s.t_plan, s.t_final)
            assert not [e for e in sim.events if e["kind"] != "joint_limit"], sim.events
    assert n_cert >= 4


def test_sliced_constraints_tighter_sound_and_differentiable(model):
    """The sliced obstacle and self rows are never looser than the boxed ones, certify no sampled
    cylinder point inside a box, and their Jacobians match central differences."""
    from waitr_warp.reachability import collision as col

    rng = np.random.default_rng(11)
    s = model.settings
    arm = model.arm
    pm = build_model(arm, extended=False)
    pd = pm.createData()
    scene = random_scene(40, 0, model)
    d = M.make_data(model, scene.obstacles)
    qd0 = rng.uniform(-1, 1, 7)
    M.reach(model, d, scene.start, qd0, half_spaces=True)
    rows = col.all_rows(d.cd)
    boxed = col.CollisionSlicer(model.reach, d.rd, d.cd, rows)
    sliced = M.SlicedObstacleSlicer(model, d, rows)
    srows = col.all_rows(d.sd)
    sboxed = col.CollisionSlicer(model.reach, d.rd, d.sd, srows, slot0=model.diff_slot)
    ssliced = M.SlicedSelfSlicer(model, d, srows)
    t_idx, v_idx, o_idx = d.cd.unflatten(rows)
    n_gain = n_cert = 0
    for _ in range(3):
        x = rng.uniform(-1, 1, 7)
        hb, _ = boxed(x)
        hs, J = sliced(x)
        assert np.all(hs <= hb + 1e-12)
        n_gain += int(np.sum((hs < 0) & (hb >= 0)))
        sb, _ = sboxed(x)
        ss, SJ = ssliced(x)
        assert np.all(ss <= sb + 1e-12)
        e = 1e-6
        for i in range(7):
            dx = e * np.eye(7)[i]
            fd = (sliced(x + dx)[0] - sliced(x - dx)[0]) / (2 * e)
            assert np.mean(np.abs(fd - J[:, i]) < 1e-5) > 0.97
            fd = (ssliced(x + dx)[0] - ssliced(x - dx)[0]) / (2 * e)
            assert np.mean(np.abs(fd - SJ[:, i]) < 1e-5) > 0.97
        # certified pairs: points of the cylinder at sampled times in the interval stay out of the box
        ka = d.ca[0] + d.dka[0] * x
        cert = np.flatnonzero(hs < 0)
        for j in rng.choice(cert, min(40, len(cert)), replace=False):
            t, v, o = int(t_idx[j]), int(v_idx[j]), int(o_idx[j])
            oc, osz = (np.asarray(a, float) for a in scene.obstacles[o])
            f, a, b = CYL[v]
            for tt in (t + rng.random(4)) * s.dt:
                q, _, _ = T.state(scene.start, qd0, ka, tt, s.t_plan, s.t_final)
                pin.forwardKinematics(pm, pd, q)
                u = rng.random(200)
                ang = rng.uniform(0, 2 * math.pi, 200)
                rad = R_CYL * np.sqrt(rng.random(200))
                pl = (1 - u)[:, None] * np.asarray(a) + u[:, None] * np.asarray(b)
                pl = pl + rad[:, None] * np.stack([0 * ang, np.cos(ang), np.sin(ang)], 1)
                M_ = pd.oMi[f + 1]
                pw = (M_.rotation @ (arm.robot.joints[f].axis_R.T @ pl.T)).T + M_.translation
                assert not np.any(np.all(np.abs(pw - oc) <= 0.5 * osz, axis=1))
            n_cert += 1
    assert n_gain > 0 and n_cert > 20


def test_scene_validation_and_round_trip(tmp_path, model):
    s = random_scene(3, 0, model)
    assert len(s.obstacles) == 4
    hit, selfx = G.config_checks(model.arm, model.volumes, model.pairs, np.stack([s.start, s.goal]), s.obstacles)
    assert not hit.any() and not selfx.any()
    p = tmp_path / "s.toml"
    p.write_text(scene_to_toml(s))
    s2 = load_scene(p)
    assert np.allclose(s2.start, s.start) and len(s2.obstacles) == 4
    base = {"robot": "fetch", "start": [0.0] * 7, "goal": [0.0] * 7}
    with pytest.raises(InputError, match=r"start\[0\]"):
        scene_from_dict({**base, "start": [2.0] + [0.0] * 6}, "f.toml")
    with pytest.raises(InputError, match=r"obstacles\[0\]\.size"):
        scene_from_dict({**base, "obstacles": [{"center": [1, 0, 1], "size": [0.1, -1, 0.1]}]}, "f.toml")
    with pytest.raises(InputError, match="goal"):
        scene_from_dict({**base, "goal": [0.0] * 6}, "f.toml")


def _cylinder_points(q, radius, n=24):
    """Points [m] (N, 3) on the axes, surfaces and end caps of ARMTD's three link cylinders at q,
    from the fact sheet's URDF numbers (urdf_fk), independent of the loader and the prisms."""
    fk = urdf_fk(q)
    u, ang = np.linspace(0, 1, n), np.linspace(0, 2 * math.pi, n, endpoint=False)
    U, A = (g.ravel() for g in np.meshgrid(u, ang))
    out = []
    for f, a, b in CYL:
        R, p = fk[f]
        for rad in (0.0, 0.5 * radius, radius):
            loc = (1 - U)[:, None] * np.asarray(a) + U[:, None] * np.asarray(b)
            loc = loc + rad * np.stack([0 * A, np.cos(A), np.sin(A)], 1)
            out.append(loc @ R.T + p)
    return np.concatenate(out)


def _box_distance(P, c, size):
    """Euclidean distance [m] of points P (N, 3) to the solid axis-aligned box (c, size) (0 inside)."""
    return np.linalg.norm(np.maximum(np.abs(P - c) - 0.5 * np.asarray(size), 0.0), axis=1)


def test_authors_style_scenes_follow_their_rules(tmp_path):
    """random_scene(style="authors"): box counts, centres and sizes in range, 5 cm between boxes and
    from the 0.073 m arm at start and goal (checked on sampled cylinder points with the fact sheet's
    FK), start and goal >= 2.912 rad apart over the planned joints, the four fixed obstacles last and
    clear of the arm; deterministic; the CLI writes loadable scenes and names a bad --style."""
    from typer.testing import CliRunner

    from waitr_warp.armtd import scene as S
    from waitr_warp.cli import app
    from waitr_warp.model.joint_space import wrap_diff

    lo, hi = S.AUTHORS_CENTRES
    fixed = [(np.array(c), np.array(sz)) for _, c, sz in S.AUTHORS_FIXED]
    cont = np.array([False, False, True, False, True, False, True])
    n_near = 0
    for i in (0, 47, 93):
        s = S.random_scene(i, 5, style="authors")
        n_box = 4 * (1 + i // 10)
        assert s.name == f"authors_5_{i:03d}" and len(s.obstacles) == n_box + 4
        boxes = s.obstacles[:n_box]
        for (c, sz), (fc, fsz) in zip(s.obstacles[n_box:], fixed):
            assert np.array_equal(c, fc) and np.array_equal(sz, fsz)
        C, Z = np.array([b[0] for b in boxes]), np.array([b[1] for b in boxes])
        assert np.all((C >= lo) & (C <= hi)) and np.all((Z >= 0.01) & (Z <= 0.5))
        gap = np.abs(C[:, None] - C[None]) - 0.5 * (Z[:, None] + Z[None])  # (n, n, 3) axis gaps
        off = ~np.eye(n_box, dtype=bool)
        assert np.all(gap.max(-1)[off] >= S.AUTHORS_GAP - 1e-12)
        assert s.goal[6] == s.start[6]
        assert np.linalg.norm(wrap_diff(s.goal - s.start, cont)[:6]) >= S.AUTHORS_MIN_DIST
        for q in (s.start, s.goal):
            P = _cylinder_points(q, S.AUTHORS_RADIUS)
            d = np.array([_box_distance(P, c, sz).min() for c, sz in boxes])
            assert d.min() >= S.AUTHORS_GAP - 1e-9, (i, d.min())
            n_near += int(d.min() < 0.15)
            assert all(_box_distance(P, c, sz).min() > 0 for c, sz in fixed)
    assert n_near > 0  # the gap rule binds somewhere, not only far-away boxes
    a, b = S.random_scene(47, 5, style="authors"), S.random_scene(47, 5, style="authors")
    assert np.array_equal(a.start, b.start) and all(np.array_equal(x[0], y[0]) for x, y in zip(a.obstacles, b.obstacles))
    with pytest.raises(ValueError, match="style"):
        S.random_scene(0, 0, style="nope")
    r = CliRunner().invoke(
        app,
        [
            "worlds",
            "generate",
            "--robot",
            "fetch",
            "--style",
            "authors",
            "--n",
            "2",
            "--seed",
            "5",
            "--out",
            str(tmp_path / "w"),
        ],
    )
    assert r.exit_code == 0, r.output
    w = load_scene(tmp_path / "w" / "world_001.toml")
    assert len(w.obstacles) == 8 and np.allclose(w.goal, S.random_scene(1, 5, style="authors").goal)
    assert w.link_radius == S.AUTHORS_RADIUS and S.random_scene(1, 5).link_radius is None
    with pytest.raises(InputError, match="link_radius"):
        scene_from_dict({"robot": "fetch", "start": [0.0] * 7, "goal": [0.0] * 7, "link_radius": 2.0}, "f.toml")
    r = CliRunner().invoke(
        app, ["worlds", "generate", "--robot", "fetch", "--style", "nope", "--n", "1", "--out", str(tmp_path / "x")]
    )
    assert r.exit_code != 0 and "--style" in r.output
    r = CliRunner().invoke(app, ["worlds", "generate", "--style", "authors", "--n", "1", "--out", str(tmp_path / "y")])
    assert r.exit_code != 0 and "--style" in r.output


def test_closed_loop_reaches_goal_without_crash(model):
    from waitr_warp.armtd.run import run_trial

    r = run_trial(random_scene(2, 0, model), settings=M.ArmtdSettings(time_limit=60.0))  # outcome independent of load
    assert r["outcome"] == "goal", r["stop_reason"]
    assert not r["violations"] and not r["crashed"]
    assert r["normalized_path_distance"] >= 1.0 - 1e-9
    assert r["link_radius"] == 0.146


def test_closed_loop_on_an_authors_scene_plans_with_its_link_radius():
    """An authors-style scene (fixed base, tower, head and floor among its boxes) carries its 0.073 m
    links: run_trial plans and detects crashes with them, and reaches the goal without a crash."""
    from waitr_warp.armtd.run import run_trial

    r = run_trial(random_scene(0, 0, style="authors"), settings=M.ArmtdSettings(time_limit=60.0))
    assert r["link_radius"] == 0.073
    assert r["outcome"] == "goal", r["stop_reason"]
    assert not r["violations"] and not r["crashed"]


def test_playback_detects_a_crash(model):
    """The crash detector can fail: an obstacle on the arm's path is reported."""
    from waitr_warp.armtd.run import Playback

    q0 = np.zeros(7)
    cs, _, _ = G.prisms(model.arm, model.volumes, q0[None])
    sim = Playback(model.arm, model.volumes, model.pairs, [(cs[0, 1], np.full(3, 0.05))], q0)
    assert sim.events and sim.events[0]["kind"] == "collision"


def test_cli_errors_are_one_line(tmp_path):
    from typer.testing import CliRunner

    from waitr_warp.cli import app

    p = tmp_path / "bad.toml"
    p.write_text('robot = "fetch"\nstart = [0, 0, 0, 0, 0, 0, 0]\ngoal = [0, 0, 0, 0, 0, 0]\n')
    r = CliRunner().invoke(app, ["run", str(p), "--planner", "armtd"])
    assert r.exit_code != 0 and "goal" in r.output
    r = CliRunner().invoke(app, ["study", "--methods", "armtd+graph", "--random", "1", "--out", str(tmp_path / "s")])
    assert r.exit_code != 0 and "armtd+sl" in r.output


def test_value_only_and_sign_modes_agree_with_full_evaluation(model):
    """The kernels' values-only mode returns the full evaluation's values; the re-check's sign mode
    makes the same h <= 0 decisions on every row and never reports below the full value; the
    obstacle screening flags do not depend on whether far pairs get boxed half-spaces."""
    from waitr_warp.reachability import collision as col

    rng = np.random.default_rng(5)
    scene = random_scene(45, 0, model)
    d = M.make_data(model, scene.obstacles)
    n_diff = n_pos = 0
    for _ in range(2):
        q0, qd0 = scene.start + rng.uniform(-0.3, 0.3, 7), rng.uniform(-1.5, 1.5, 7)
        M.reach(model, d, q0, qd0, half_spaces=True)
        act, aabb, nrow = d.cd.active.numpy().copy(), d.cd.aabb_active.numpy().copy(), d.cd.n_rows.numpy().copy()
        M.reach(model, d, q0, qd0)  # sliced default: no rows for AABB-separated pairs
        assert np.array_equal(act, d.cd.active.numpy()) and np.array_equal(aabb, d.cd.aabb_active.numpy())
        far = aabb == 0
        assert far.any() and np.all(d.cd.n_rows.numpy()[far] == 0) and np.all(nrow[far] > 0)
        assert np.array_equal(d.cd.n_rows.numpy()[~far], nrow[~far])
        sl = M.SlicedObstacleSlicer(model, d, col.all_rows(d.cd))
        ss = M.SlicedSelfSlicer(model, d, col.all_rows(d.sd))
        for _ in range(3):
            x = rng.uniform(-1, 1, 7)
            full, _ = sl(x)
            v, s = sl.values(x), sl.signs(x)
            assert np.array_equal(v, full)
            assert np.array_equal(s <= 0, full <= 0) and np.all(s >= full)
            assert np.array_equal(s[full >= 0], full[full >= 0])
            n_diff += int(np.sum(s != full))
            n_pos += int(np.sum(full > 0))
            assert np.array_equal(ss.values(x), ss(x)[0])
    assert n_diff > 0 and n_pos > 0  # the early exit happened, and some rows are not certified


def test_interval_local_max():
    from waitr_warp.armtd.planner import _interval_local_max

    period = 4  # rows r * 4 + pair
    rows = np.array([0 * 4 + 1, 1 * 4 + 1, 2 * 4 + 1, 3 * 4 + 1, 5 * 4 + 1, 1 * 4 + 2, 2 * 4 + 2])
    v = np.array([0.1, 0.3, 0.2, 0.0, -0.5, -1.0, -2.0])
    got = _interval_local_max(rows[::-1], v[::-1], period)[::-1]
    # pair 1: r 1 is the peak; r 3 is above its absent r 4 but below r 2; r 5 stands alone; pair 2: r 1
    assert got.tolist() == [False, True, False, False, True, True, False]


def test_working_set_plans_pass_every_row(model):
    """With the working set (rows that are interval-wise maxima, grown after each solve) IPOPT sees
    fewer rows than screening leaves, and the certified plans satisfy every screened row and the
    re-check of all rows; the planner without the working set certifies the same states."""
    from waitr_warp.reachability import collision as col

    scene = random_scene(52, 0, model)
    st = M.ArmtdSettings(time_limit=60.0)  # wall budget: not under test here
    fast = ArmtdPlanner(scene.obstacles, settings=st)
    full = ArmtdPlanner(
        scene.obstacles, settings=st, select_pad=None, lazy=False, ipopt_tol=1e-6, half_spaces=True, acceptable=False
    )
    n_cert = n_fewer = 0
    u = (scene.goal - scene.start) / np.abs(scene.goal - scene.start).max()
    for i in range(4):
        # along the way to the goal, moving towards it
        q0 = scene.start + 0.1 * i * u
        qd0 = 0.3 * i * u
        wp_ = q0 + 0.5 * (scene.goal - q0) / max(np.abs(scene.goal - q0).max(), 1e-9)
        r_full = full.plan(q0, qd0, wp_)[0]
        r = fast.plan(q0, qd0, wp_)[0]
        screened = len(col.active_rows(fast.d.cd)) + len(col.active_rows(fast.d.sd))
        n_fewer += int(r.n_active < r_full.n_active and screened > 0)
        assert r.ok == r_full.ok, (i, r.reason, r_full.reason)
        if r.ok:
            n_cert += 1
            assert fast.recheck(0, r.k)[0] and full.recheck(0, r.k)[0]
            geo, _, _ = fast._slicers(col.active_rows(fast.d.cd), col.active_rows(fast.d.sd))
            assert geo.n == 0 or geo(r.k)[0].max() <= 0.0
    assert n_cert >= 2 and n_fewer >= 1


def _cylinder_hits_box(pm, pd, arm, q, v, box, rng, n=200) -> bool:
    """True when any of n random points of volume v's cylinder at configuration q (Pinocchio FK, an
    independent point computation) lies inside the box (centre, size) [m]."""
    f, a, b = CYL[v]
    oc, osz = (np.asarray(c, float) for c in box)
    u = rng.random(n)
    ang = rng.uniform(0, 2 * math.pi, n)
    rad = R_CYL * np.sqrt(rng.random(n))
    p = (1 - u)[:, None] * np.asarray(a) + u[:, None] * np.asarray(b)
    p = p + rad[:, None] * np.stack([0 * ang, np.cos(ang), np.sin(ang)], 1)
    pin.forwardKinematics(pm, pd, q)
    Mf = pd.oMi[f + 1]
    pw = (Mf.rotation @ (arm.robot.joints[f].axis_R.T @ p.T)).T + Mf.translation
    return bool(np.any(np.all(np.abs(pw - oc) <= 0.5 * osz, axis=1)))


def test_fixed_normal_rows_sound_agree_and_smooth(model):
    """Obstacle rows at one fixed candidate normal (the optimiser's smooth form): equal to the
    max-form rows at the point where each row's candidate was chosen, never below the max form
    elsewhere (so h_fixed <= 0 implies h <= 0), certify no sampled cylinder point inside a box, and
    their Jacobians match central differences; the sign mode (re-check) ignores the fixed normals."""
    from waitr_warp.reachability import collision as col

    rng = np.random.default_rng(13)
    s, arm = model.settings, model.arm
    pm = build_model(arm, extended=False)
    pd = pm.createData()
    scene = random_scene(40, 0, model)
    d = M.make_data(model, scene.obstacles)
    qd0 = rng.uniform(-1, 1, 7)
    M.reach(model, d, scene.start, qd0)
    rows = col.all_rows(d.cd)
    ref = M.SlicedObstacleSlicer(model, d, rows)  # max form
    fx = M.SlicedObstacleSlicer(model, d, rows)
    t_idx, v_idx, o_idx = d.cd.unflatten(rows)
    n_above = n_cert = 0
    for _ in range(2):
        x0 = rng.uniform(-1, 1, 7)
        v0 = fx.values(x0)
        cand = fx.candidates()
        fx.fix(cand)
        assert np.array_equal(fx.values(x0), v0) and np.array_equal(fx.candidates(), cand)
        for _ in range(3):
            x = np.clip(x0 + rng.uniform(-0.4, 0.4, 7), -1, 1)
            h, hf = ref.values(x), fx.values(x)
            assert np.all(hf >= h)
            assert np.array_equal(fx.signs(x) <= 0, h <= 0)  # sign mode searches every normal
            n_above += int(np.sum(hf > h + 1e-9))
            hf_, J = fx(x)
            assert np.array_equal(hf_, hf)
            e = 1e-6
            for i in range(7):
                dx = e * np.eye(7)[i]
                fd = (fx.values(x + dx) - fx.values(x - dx)) / (2 * e)
                assert np.mean(np.abs(fd - J[:, i]) < 1e-5) > 0.98
            ka = d.ca[0] + d.dka[0] * x
            cert = np.flatnonzero(hf < 0)
            for j in rng.choice(cert, min(15, len(cert)), replace=False):
                t, v, o = int(t_idx[j]), int(v_idx[j]), int(o_idx[j])
                for tt in (t + rng.random(3)) * s.dt:
                    q, _, _ = T.state(scene.start, qd0, ka, tt, s.t_plan, s.t_final)
                    assert not _cylinder_hits_box(pm, pd, arm, q, v, scene.obstacles[o], rng)
                n_cert += 1
        fx.fix(None)
        assert np.array_equal(fx.values(x0), v0)
    assert n_above > 0 and n_cert > 40
    with pytest.raises(ValueError, match="candidates"):
        fx.fix(np.zeros(3, np.int32))


def test_fallback_plans_certified_and_clear(model, monkeypatch):
    """When IPOPT's returned point fails the re-check (here: made NaN after a real solve), the planner
    falls back to the best row-feasible point IPOPT visited: every plan it then accepts passes the
    re-check of all rows and, played in MuJoCo (exact cylinders, every 1 ms to rest), touches no box;
    without the fallback no state gets a plan."""
    import waitr_warp.armtd.planner as P
    from waitr_warp.armtd.run import Playback

    real = P._solve

    def bad_end(*a, **k):
        x = real(*a, **k)
        return None if x is None else np.full_like(x, np.nan)

    monkeypatch.setattr(P, "_solve", bad_end)
    scene = random_scene(22, 0, model)
    s = M.ArmtdSettings(time_limit=60.0)  # wall budget: not under test here
    on = ArmtdPlanner(scene.obstacles, settings=s)
    off = ArmtdPlanner(scene.obstacles, settings=s, fallback=False)
    u = (scene.goal - scene.start) / np.abs(scene.goal - scene.start).max()
    n_on = n_off = 0
    for i in range(4):
        q0, qd0 = scene.start + 0.1 * i * u, 0.5 * i * u
        wp_ = q0 + u
        r, r_off = on.plan(q0, qd0, wp_)[0], off.plan(q0, qd0, wp_)[0]
        n_on, n_off = n_on + r.ok, n_off + r_off.ok
        if r.ok:
            assert r.fallback and np.all(np.isfinite(r.k)) and on.recheck(0, r.k)[0]
            geo, _, _ = on._slicers(P.col.active_rows(on.d.cd), P.col.active_rows(on.d.sd))
            assert geo(r.k)[0].max() <= 0.0  # the max-form rows themselves, not only the fixed ones
            sim = Playback(on.m.arm, on.m.volumes, on.m.pairs, scene.obstacles, q0)
            sim.follow(q0, qd0, on.ka(0, r.k), 0.0, s.t_final, s.t_plan, s.t_final)
            assert not [e for e in sim.events if e["kind"] != "joint_limit"], sim.events
    assert n_on >= 2 and n_off == 0


def test_restart_after_a_stalled_solve(model, monkeypatch):
    """When IPOPT ends unsolved (here: the first solve of each plan is reported as an iteration cap at
    a NaN point), one more solve runs from the lowest-cost random point whose rows hold; its plans
    pass the re-check of all rows and clear the boxes in MuJoCo; with neither restart nor fallback
    no state gets a plan."""
    import waitr_warp.armtd.planner as P
    from waitr_warp.armtd.run import Playback

    real, calls = P._solve, []

    def stall_first(nlp, *a, **k):
        x = real(nlp, *a, **k)
        calls.append(1)
        if len(calls) == 1 and x is not None:
            nlp.ipopt_code = -1  # Maximum_Iterations_Exceeded
            return np.full_like(x, np.nan)
        return x

    monkeypatch.setattr(P, "_solve", stall_first)
    scene = random_scene(22, 0, model)
    s = M.ArmtdSettings(time_limit=60.0)  # wall budget: not under test here
    on = ArmtdPlanner(scene.obstacles, settings=s, fallback=False)
    off = ArmtdPlanner(scene.obstacles, settings=s, fallback=False, restarts=0)
    u = (scene.goal - scene.start) / np.abs(scene.goal - scene.start).max()
    n_on = n_off = 0
    for i in range(3):
        q0, qd0 = scene.start + 0.1 * i * u, 0.3 * i * u
        calls.clear()
        r = on.plan(q0, qd0, q0 + u)[0]
        assert len(calls) >= 2 or not r.ok
        calls.clear()
        n_off += off.plan(q0, qd0, q0 + u)[0].ok
        n_on += r.ok
        if r.ok:
            assert np.all(np.isfinite(r.k)) and on.recheck(0, r.k)[0]
            sim = Playback(on.m.arm, on.m.volumes, on.m.pairs, scene.obstacles, q0)
            sim.follow(q0, qd0, on.ka(0, r.k), 0.0, s.t_final, s.t_plan, s.t_final)
            assert not [e for e in sim.events if e["kind"] != "joint_limit"], sim.events
    assert n_on >= 2 and n_off == 0


def test_stall_stop_callback_and_plans_certified(model, monkeypatch):
    """IPOPT's stall stop (ArmtdPlanner(stall_iters)): the per-iteration callback keeps IPOPT going
    while the best row-feasible cost drops by a relative 1e-4 and stops it after ``stall_iters`` flat
    iterations (never without a feasible point, never when off); on real states with an aggressive
    setting (1 iteration) the stop fires (User_Requested_Stop) and every plan still passes the
    re-check and clears the boxes in MuJoCo playback (exact cylinders, 1 ms steps)."""
    import waitr_warp.armtd.planner as P
    from waitr_warp.armtd.run import Playback

    nlp = P._LazyNLP.__new__(P._LazyNLP)
    nlp.stall_iters = 3
    assert nlp.intermediate(0, 0)  # no feasible point yet
    nlp.best_x, nlp.best_cost = np.zeros(7), 1.0
    got = []
    for it, c in enumerate([1.0, 0.5, 0.4999999, 0.4999999, 0.4999999, 0.4999999]):
        nlp.best_cost = c
        got.append(nlp.intermediate(0, it))
    assert got == [True, True, True, True, False, False], got
    off = P._LazyNLP.__new__(P._LazyNLP)
    off.best_x, off.best_cost = np.zeros(7), 1.0
    assert all(off.intermediate(0, it) for it in range(50))
    with pytest.raises(ValueError, match="stall_iters"):
        ArmtdPlanner([], stall_iters=-1)

    real, codes = P._solve, []

    def record(nlp, *a, **k):
        x = real(nlp, *a, **k)
        codes.append(getattr(nlp, "ipopt_code", None))
        return x

    monkeypatch.setattr(P, "_solve", record)
    scene = random_scene(22, 0, model)
    s = M.ArmtdSettings(time_limit=60.0)  # wall budget: not under test here
    pl = ArmtdPlanner(scene.obstacles, settings=s, stall_iters=1, shortcut=False)  # IPOPT runs on every state
    u = (scene.goal - scene.start) / np.abs(scene.goal - scene.start).max()
    n_ok = 0
    for i in range(4):
        q0, qd0 = scene.start + 0.1 * i * u, 0.3 * i * u
        r = pl.plan(q0, qd0, q0 + u)[0]
        if r.ok:
            n_ok += 1
            assert pl.recheck(0, r.k)[0]
            sim = Playback(pl.m.arm, pl.m.volumes, pl.m.pairs, scene.obstacles, q0)
            sim.follow(q0, qd0, pl.ka(0, r.k), 0.0, s.t_final, s.t_plan, s.t_final)
            assert not [e for e in sim.events if e["kind"] != "joint_limit"], sim.events
    assert 5 in codes, codes  # User_Requested_Stop: the callback stopped IPOPT
    assert n_ok >= 1
    # stall_first=False: the restart follows every stall stop, so more solves for the same states
    n_first = len(codes)
    codes.clear()
    late = ArmtdPlanner(scene.obstacles, settings=s, stall_iters=1, stall_first=False, shortcut=False)
    for i in range(4):
        q0, qd0 = scene.start + 0.1 * i * u, 0.3 * i * u
        r = late.plan(q0, qd0, q0 + u)[0]
        assert not r.ok or late.recheck(0, r.k)[0]
    assert n_first < len(codes), (n_first, len(codes))


def test_separable_minimiser_shortcut_is_the_optimum_and_certified(model):
    """ArmtdPlanner(shortcut=True): where every row holds at the cost's box minimiser (the clipped
    per-joint minimiser of ||q(t_f; k) - q_des||^2, computed here from final_affine) the plan is that
    point, IPOPT (shortcut off) finds no lower cost, and the plan passes the re-check and MuJoCo
    playback; with a box put where that plan's wrist ends, the shortcut is not taken and any plan is
    certified and clear."""
    from waitr_warp.armtd.run import Playback
    from waitr_warp.armtd.trajectory import final_affine

    s = M.ArmtdSettings(time_limit=60.0)  # wall budget: not under test here
    scene = random_scene(2, 0, model)
    u = (scene.goal - scene.start) / np.abs(scene.goal - scene.start).max()
    q0, qd0 = scene.start, 1.0 * u

    def minimiser(pl, wp):
        f0, f1 = final_affine(pl.d.q0[0], pl.d.qd0[0], pl.d.ca[0], pl.d.dka[0], s.t_plan, s.t_final)
        return np.clip((wp - f0) / f1, -1, 1), f0 + f1 * np.clip((wp - f0) / f1, -1, 1)

    def clear(pl, obstacles, r):
        assert pl.recheck(0, r.k)[0]
        sim = Playback(pl.m.arm, pl.m.volumes, pl.m.pairs, obstacles, q0)
        sim.follow(q0, qd0, pl.ka(0, r.k), 0.0, s.t_final, s.t_plan, s.t_final)
        assert not [e for e in sim.events if e["kind"] != "joint_limit"], sim.events

    on = ArmtdPlanner(scene.obstacles, settings=s)
    off = ArmtdPlanner(scene.obstacles, settings=s, shortcut=False)
    wp = q0 + u
    r_on, r_off = on.plan(q0, qd0, wp)[0], off.plan(q0, qd0, wp)[0]
    assert r_on.ok and r_off.ok
    assert r_on.ipopt_status.startswith("separable"), r_on.ipopt_status
    xs, q_end = minimiser(on, wp)
    np.testing.assert_allclose(r_on.k, xs, atol=1e-12)
    assert r_off.cost >= r_on.cost - 1e-9
    clear(on, scene.obstacles, r_on)
    # a box where the shortcut plan's wrist cylinder ends (its centre, URDF frame of wrist_roll_link)
    R, p = urdf_fk(q_end)[6]
    box = (p + R @ np.array([0.0139, 0.0, 0.0]), np.array([0.1, 0.1, 0.1]))
    obstacles = list(scene.obstacles) + [box]
    blocked = ArmtdPlanner(obstacles, settings=s)
    r_b = blocked.plan(q0, qd0, wp)[0]
    assert not r_b.ipopt_status.startswith("separable"), r_b.ipopt_status
    assert not blocked.recheck(0, xs)[0]
    if r_b.ok:
        clear(blocked, obstacles, r_b)


def test_bench_armtd_script_runs_an_authors_scene(tmp_path):
    """benchmarks/bench_armtd.py end to end on one authors-style scene (2 iterations): it runs, prints
    its table and writes the trial to --json with the scene's 0.073 m links."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "b.json"
    p = subprocess.run(
        [
            sys.executable,
            str(root / "benchmarks" / "bench_armtd.py"),
            "--scenes",
            "3",
            "--max-iterations",
            "2",
            "--scene-style",
            "authors",
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=root,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert "scene style authors" in p.stdout and "this engine" in p.stdout
    (r,) = json.loads(out.read_text())
    assert r["world"] == "authors_0_003" and r["link_radius"] == 0.073 and r["iterations"] == 2
