"""NoT reactive controller (Subburaman et al. 2023) on the KUKA iiwa 7: model, QP, tilting, closed loop, CLI."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from typer.testing import CliRunner

from waitr_warp import cli
from waitr_warp.model.mjcf import world_model
from waitr_warp.model.pinocchio_model import build_model
from waitr_warp.model.robot import DATA, load_arm
from waitr_warp.model.spatial import matrix_to_rpy, quat_to_matrix, rpy_to_matrix
from waitr_warp.reactive.experiment import run
from waitr_warp.reactive.model import dynamics_terms, iiwa_model
from waitr_warp.reactive.motions import MOTIONS, quintic, start_configuration
from waitr_warp.reactive.qp import NotQP, PaperQP
from waitr_warp.reactive.tilting import TiltProfile, lean_angle, tilt_angle


@pytest.fixture(scope="module")
def model():
    return iiwa_model()


@pytest.fixture(scope="module")
def configs(model):
    rng = np.random.default_rng(11)
    return rng.uniform(model.q_lower, model.q_upper, size=(15, 7))


# ---------------------------------------------------------------------------------------------------
# description and model agreement


def test_description_values():
    arm = load_arm(DATA / "kuka_iiwa7.toml")
    assert arm.n_q == 7 and arm.robot.name == "kuka_iiwa7"
    assert np.allclose(arm.torque_limit, [176, 176, 110, 110, 110, 40, 40])
    assert np.allclose(np.degrees(arm.velocity_limit), [98, 98, 100, 130, 140, 180, 180], atol=1e-4)
    assert arm.tray.mass == 0.15 and np.allclose(arm.tray.size, (0.35, 0.35, 0.0025))
    assert arm.obj.mass == 0.1 and arm.obj.mu == 0.35 and np.allclose(arm.obj.size, 0.04)
    # last link lumps link_7 (3.129 kg), the massless flange and the tray
    assert arm.nominal.mass[6] == pytest.approx(3.129 + 0.15)
    # principal inertia of link_1 rebuilt from (moments, axes): same eigenvalues
    I1 = arm.nominal.inertia[0]
    assert np.allclose(np.sort(np.linalg.eigvalsh(I1)), np.sort([0.0218946, 0.02183, 0.00663837]), atol=1e-6)
    # straight-up configuration: KUKA's 0.34 + 0.4 + 0.4 + 0.126 m (this model: 0.125 to the flange) + tray
    from waitr_warp.model.mjcf import contact_pose

    assert contact_pose(arm, np.zeros(7))[2, 3] == pytest.approx(0.34 + 0.4 + 0.4 + 0.125 + 0.0025, abs=1e-9)


def test_rotation_conversions_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.normal(size=4)
        R = quat_to_matrix(q)
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1)
        assert np.allclose(rpy_to_matrix(matrix_to_rpy(R)), R, atol=1e-12)
    for R in (
        quat_to_matrix([0, 0, 0.707107, 0.707107]),
        quat_to_matrix([0.707107, 0.707107, 0, 0]),
        rpy_to_matrix([0.3, np.pi / 2, 0.2]),
        rpy_to_matrix([0.3, -np.pi / 2, -1.0]),
    ):
        assert np.allclose(rpy_to_matrix(matrix_to_rpy(R)), R, atol=1e-9)
    # 180 deg about (0, 1, 1)/sqrt 2: x -> -x, y <-> z
    assert np.allclose(quat_to_matrix([0, 0, 1, 1]), [[-1, 0, 0], [0, 0, 1], [0, 1, 0]])


def test_pinocchio_agrees_with_mujoco(configs):
    arm = load_arm(DATA / "kuka_iiwa7.toml")
    m = world_model(arm, object_mode="welded")
    pm = build_model(arm, extended=True)
    pd = pm.createData()
    rng = np.random.default_rng(5)
    errM = errB = errT = 0.0
    tray = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tray")
    for q in configs:
        qd = rng.uniform(-1.5, 1.5, 7)
        d = mujoco.MjData(m)
        d.qpos[:7], d.qvel[:7] = q, qd
        mujoco.mj_forward(m, d)
        M = np.zeros((7, 7))
        mujoco.mj_fullM(m, d, M)
        qq, vv = np.append(q, 0.0), np.append(qd, 0.0)
        Mp = pin.crba(pm, pd, qq)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        errM = max(errM, np.abs(M - Mp[:7, :7]).max())
        errB = max(errB, np.abs(d.qfrc_bias - pin.nonLinearEffects(pm, pd, qq, vv)[:7]).max())
        pin.forwardKinematics(pm, pd, qq)
        pin.updateFramePlacements(pm, pd)
        oMt = pd.oMf[pm.getFrameId("tray")]
        errT = max(
            errT,
            np.abs(d.site_xpos[tray] - oMt.translation).max(),
            np.abs(d.site_xmat[tray].reshape(3, 3) - oMt.rotation).max(),
        )
    assert errM < 1e-6 and errB < 1e-6 and errT < 1e-9, (errM, errB, errT)


def test_task_dynamics_match_the_welded_object_model(model, configs):
    """Eq. (5): Mbar + M_o^s equals (J Mw^-1 J^T)^-1 of the arm with the object welded (independent model)."""
    arm = model.arm
    pw = build_model(arm, extended=True)
    pdw = pw.createData()
    fid = pw.getFrameId("object")
    d = model.make_data()
    rng = np.random.default_rng(2)
    for q in configs[:8]:
        qd = rng.uniform(-1, 1, 7)
        dynamics_terms(model, d, q, qd)
        qq, vv = np.append(q, 0.0), np.append(qd, 0.0)
        Mw = pin.crba(pw, pdw, qq)
        Mw = (np.triu(Mw) + np.triu(Mw, 1).T)[:7, :7]
        hw = pin.nonLinearEffects(pw, pdw, qq, vv)[:7]
        pin.computeJointJacobians(pw, pdw, qq)
        pin.updateFramePlacements(pw, pdw)
        # object frame is at the bottom face: shift the Jacobian to the COM (world axes)
        T = pdw.oMf[fid]
        com = T.translation + T.rotation @ arm.obj.com
        J = pin.getFrameJacobian(pw, pdw, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:, :7]
        J[:3] += pin.skew(com - T.translation).T @ J[3:]
        assert np.allclose(J, d.J, atol=1e-10)
        assert np.allclose(com, d.x_p, atol=1e-12)
        assert np.allclose(np.linalg.inv(J @ np.linalg.solve(Mw, J.T)), d.Mu, rtol=1e-7, atol=1e-8)
        # eq. (5)-(6) as the paper writes them: arm task dynamics (2) plus the object's (4)
        Mbar = np.linalg.inv(J @ np.linalg.solve(d.M, J.T))
        bbar = Mbar @ (J @ np.linalg.solve(d.M, d.h) - d.Jdqd)
        assert np.allclose(Mbar + d.Mo, d.Mu, rtol=1e-7, atol=1e-8)
        assert np.allclose(bbar + d.bo, d.bu, rtol=1e-7, atol=1e-7)
        assert np.allclose(Mw, d.Mw, atol=1e-9) and np.allclose(hw, d.hw, atol=1e-8)


# ---------------------------------------------------------------------------------------------------
# QP


def test_qp_solution_satisfies_its_constraints(model):
    qp = NotQP(model, eps_abs=1e-7, eps_rel=1e-7, max_iter=20000)
    d = model.make_data()
    rng = np.random.default_rng(3)
    q0 = start_configuration(model, MOTIONS["2"])
    nc = model.n_c
    for _ in range(12):
        q = np.clip(q0 + rng.normal(scale=0.3, size=7), model.q_lower + 0.05, model.q_upper - 0.05)
        qd = rng.uniform(-0.5, 0.5, 7) * model.qd_limit
        dynamics_terms(model, d, q, qd)
        xdd_c = rng.normal(scale=[4, 4, 2, 10, 10, 10])
        tau_n = rng.normal(scale=2.0, size=7)  # a posture torque the QP must account for
        r = qp.solve(d, xdd_c, d.xd, q, qd, tau_n)
        assert r.status == "solved", r.status
        A, lo, hi = qp.matrices(d, xdd_c, d.xd, q, qd, tau_n)
        names = ("s_dyn", "s_grasp", "s_lam", "s_qd", "s_q", "a_null")
        z = np.concatenate([r.xd, r.xdd, r.F, r.lam] + [r.slacks[k] for k in names])
        assert z.size == qp.nz
        Az = A @ z
        scale = 1 + np.abs(lo).clip(max=1e6)
        assert np.all(Az >= lo - 1e-4 * scale) and np.all(Az <= hi + 1e-4 * scale)
        # independent checks: hard torque limits on the whole torque, integration, friction faces
        tau = d.J.T @ r.F + tau_n + r.tau_null
        assert np.all(np.abs(tau) <= model.tau_limit + 1e-4)
        assert np.allclose(r.xd, d.xd + model.dt * r.xdd, atol=1e-5)
        lam = r.lam + r.slacks["s_lam"]
        assert np.all(lam >= -1e-4), lam.min()
        fc = (model.F_hat @ r.lam).reshape(nc, 3)
        soft = np.abs(r.slacks["s_lam"]).max()
        for f in fc:  # inside the pyramid (within what the Lambda slack allowed)
            assert abs(f[0]) <= model.mu * f[2] + 4 * soft + 1e-5 and abs(f[1]) <= model.mu * f[2] + 4 * soft + 1e-5
        # the self-motion torque moves no task coordinate
        assert np.allclose(d.J @ np.linalg.solve(d.Mw, r.tau_null), 0.0, atol=1e-8)
        # joint velocity h_v ahead under the whole torque (welded model), from an independent solve
        qdd = np.linalg.solve(d.Mw, tau - d.hw)
        v = qd + model.qd_horizon * qdd + r.slacks["s_qd"]
        assert np.all(np.abs(v) <= (1 - model.limit_margin) * model.qd_limit + 1e-3), np.abs(v) / model.qd_limit
        assert np.abs(r.slacks["s_qd"]).max() < 1e-3 and np.abs(r.slacks["s_q"]).max() < 1e-3


def test_qp_limits_lateral_force_to_friction(model):
    """Level tray at rest, a lateral command beyond mu g: the contact forces stay in the pyramid."""
    qp = NotQP(model, eps_abs=1e-7, eps_rel=1e-7, max_iter=20000)
    d = model.make_data()
    q0 = start_configuration(model, MOTIONS["2"])
    dynamics_terms(model, d, q0, np.zeros(7))
    r = qp.solve(d, np.array([0.0, 6.0, 0, 0, 0, 0]), d.xd, q0)
    # the friction rows are soft (W5: 5e4 on the Lambda slack): small violations are traded for tracking
    assert np.abs(r.slacks["s_lam"]).max() < 0.05
    a_y = r.xdd[1]
    mug = model.mu * model.gravity
    assert 0.8 * mug < a_y < 1.3 * mug, a_y  # reduced from 6 m/s^2 to about mu g


def test_paper_qp_solves_and_its_torques_satisfy_its_rows():
    """The paper-literal QP (eq. 7 as printed) at sampled states, torque limits at 1/4 of the iiwa's and
    joint speeds up to 1.1x their limits so that its torque and velocity rows bind: each row checked on
    the solution from independent quantities (the pseudo-inverse by numpy, the object wrench through G)."""
    model = iiwa_model()
    model.tau_limit = 0.25 * model.tau_limit
    kw = dict(eps_abs=1e-6, eps_rel=1e-6, max_iter=100000, polishing=True)
    qp, loose = PaperQP(model, **kw), PaperQP(model, system_constraints=False, **kw)
    assert qp.nz == 70 and qp.nrow == 67  # 18 task variables, 16 Lambda, the paper's 36 slacks
    d = model.make_data()
    rng = np.random.default_rng(5)
    q0 = start_configuration(model, MOTIONS["2"])
    tol = 1e-4
    over_tau = over_qd = 0
    for _ in range(12):
        q = np.clip(q0 + rng.normal(scale=0.3, size=7), model.q_lower + 0.05, model.q_upper - 0.05)
        qd = rng.uniform(-1.1, 1.1, 7) * model.qd_limit
        dynamics_terms(model, d, q, qd)
        xdd_c = rng.normal(scale=[15, 15, 10, 60, 60, 60])
        r, rl = qp.solve(d, xdd_c, d.xd, q, qd), loose.solve(d, xdd_c, d.xd, q, qd)
        assert r.status == "solved" and rl.status == "solved", (r.status, rl.status)
        assert set(r.slacks) == {"s_dyn", "s_lam", "s_tau", "s_qd"} and not np.any(r.tau_null)
        Jp = np.linalg.pinv(d.J)
        s = r.slacks
        # the application rows: integrated dynamics (soft), grasp (hard, as G F_c = F_o), Lambda >= 0 (soft)
        assert np.allclose(d.Mu @ r.xdd + d.bu + s["s_dyn"], r.F, atol=tol * (1 + np.abs(r.F).max()))
        wrench = d.Rb @ (d.Mo @ r.xdd + d.bo)  # the object's body-frame wrench this acceleration needs
        assert np.allclose(model.G @ (model.F_hat @ r.lam), wrench, atol=tol)
        assert np.all(r.lam + s["s_lam"] >= -tol)
        assert np.all(np.abs(r.xdd) <= np.asarray(model.xdd_limit) + tol)
        assert np.allclose(r.xd, d.xd + model.dt * r.xdd, atol=1e-6)
        # the system rows: J^T F (+ slack) within the torque limits, J^+ xd (+ slack) within the speed
        # limits, one step of J^+ xd within the position limits (hard)
        tau = d.J.T @ r.F
        assert np.all(np.abs(tau + s["s_tau"]) <= model.tau_limit * (1 + tol)), np.abs(tau) / model.tau_limit
        assert np.abs(s["s_tau"]).max() < 1e-2 * model.tau_limit.min()  # the slack is small: F obeys the row
        assert np.all(np.abs(Jp @ r.xd + s["s_qd"]) <= model.qd_limit * (1 + tol))
        qn = q + model.dt * (Jp @ r.xd)
        assert np.all(qn >= model.q_lower - tol) and np.all(qn <= model.q_upper + tol)
        over_tau += bool(np.any(np.abs(d.J.T @ rl.F) > model.tau_limit * 1.01))
        over_qd += bool(np.any(np.abs(Jp @ rl.xd) > model.qd_limit * 1.01))
    # the rows do act: without them the same problems exceed the limits
    assert over_tau >= 4 and over_qd >= 4, (over_tau, over_qd)


# ---------------------------------------------------------------------------------------------------
# tilting function


def test_tilt_angle_matches_eq10_hand_values():
    # eq. (10), mu = 0.35, g = 9.81: a = 0 -> atan(0.35) = 0.336675 rad
    assert tilt_angle(0.35, 0.0) == pytest.approx(0.3366748, abs=1e-6)
    # a = mu g = 3.4335 -> 0 (friction alone just holds)
    assert tilt_angle(0.35, 3.4335) == pytest.approx(0.0, abs=1e-12)
    # a = 4.7946 (peak of test motion 2): (3.4335 - 4.7946) / (9.81 + 1.67811) = -0.1184793 -> -0.1179295 rad
    assert tilt_angle(0.35, 4.7946) == pytest.approx(-0.1179295, abs=1e-6)
    # a = g: (0.35 g - g) / (1.35 g) = -0.481481 -> atan = -0.448723 rad
    assert tilt_angle(0.35, 9.81) == pytest.approx(-0.4487233, abs=1e-6)
    # vectorised
    assert np.allclose(tilt_angle(0.35, np.array([0.0, 3.4335])), [0.3366748, 0.0], atol=1e-6)


def test_lean_angle_saturates_friction():
    """At the commanded lean, the object's required force (gravity + inertia) sits on the cone boundary."""
    mu, g = 0.35, 9.81
    assert lean_angle(mu, 2.0) == 0.0 and lean_angle(mu, -2.0) == 0.0
    for a in (4.0, 4.7946, 7.0, -5.0):
        phi = lean_angle(mu, a)
        assert np.sign(phi) == -np.sign(a)
        R = pin.exp3(np.array([phi, 0.0, 0.0]))  # tray rotated about world X
        f = R.T @ np.array([0.0, a, g])  # force per unit mass the tray must apply, tray frame
        assert abs(f[1]) / f[2] == pytest.approx(mu, rel=1e-9)


def test_tilt_profile_knots_and_smoothness():
    mo = MOTIONS["2"]
    t1, t2 = mo.peak_times
    a = mo.peak_acceleration
    prof = TiltProfile.from_motion(0.35, t1, a, t2, -a, mo.duration)
    for t, want in ((0.0, 0.0), (t1, lean_angle(0.35, a)), (t2, lean_angle(0.35, -a)), (mo.duration, 0.0)):
        phi, phid, phidd = prof(t)
        assert phi == pytest.approx(want, abs=1e-12) and abs(phid) < 1e-9 and abs(phidd) < 1e-6
    # quintic helper: boundary values and the peak acceleration formula
    x, xd, xdd = quintic(t1, mo.duration, 0.0, mo.distance)
    assert xdd == pytest.approx(a, rel=1e-9)


# ---------------------------------------------------------------------------------------------------
# closed loop (test motion 2 in MuJoCo)


@pytest.fixture(scope="module")
def motion2(model):
    return {
        name: run("2", ctrl, tilt=tilt, constraints=cons, model=model)
        for name, ctrl, tilt, cons in (
            ("not", "not", True, True),
            ("not_no_tilt", "not", False, True),
            ("id", "id", False, True),
            ("not_woSC", "not", True, False),
        )
    }


def test_tilting_reduces_slip(motion2):
    s_t, s_n = motion2["not"].slip.max(), motion2["not_no_tilt"].slip.max()
    assert s_t < 5e-3, s_t  # the paper's < 5 mm
    assert s_n > 10e-3 and s_t < 0.25 * s_n, (s_t, s_n)
    # the tray really tilts, about -X while accelerating along +Y, then the other way
    r = motion2["not"]
    assert r.tilt_x.min() < -0.09 and r.tilt_x.max() > 0.09
    assert abs(motion2["not_no_tilt"].tilt_x).max() < 0.02


def test_inverse_dynamics_slips_more_than_not(motion2):
    s_id, s_not = motion2["id"].slip.max(), motion2["not"].slip.max()
    assert s_id > 25e-3 and s_id > 5 * s_not, (s_id, s_not)
    # ID tracks the tray path well: the object's error is its slip
    r = motion2["id"]
    err = np.linalg.norm(r.p - r.p_des, axis=1)
    assert np.abs(err - r.slip).max() < 5e-3


def test_not_tracks_the_motion(motion2):
    r = motion2["not"]
    assert np.linalg.norm(r.p[-1] - r.p_des[-1]) < 0.02
    assert np.all(np.isfinite(r.qp_solve_s)) and r.qp_solve_s.size == r.t.size


def test_system_constraints_hold_the_joint_limits_in_physics(model, motion2):
    """wSC: every simulated joint velocity and torque within its limit, positions inside their range;
    woSC (the same run without the rows) breaks the velocity limits, so the rows are what hold them."""
    for name in ("not", "not_no_tilt"):
        r = motion2[name]
        assert np.all(np.abs(r.qd) <= r.qd_limit), (name, (np.abs(r.qd) / r.qd_limit).max())
        assert np.all(np.abs(r.tau) <= r.tau_limit), (name, (np.abs(r.tau) / r.tau_limit).max())
        assert np.all(r.q >= model.q_lower) and np.all(r.q <= model.q_upper), name
    free = motion2["not_woSC"]
    assert 1.1 < (np.abs(free.qd) / free.qd_limit).max() < 2.0
    assert free.slip.max() < 5e-3
    # the limits cost no slip
    assert motion2["not"].slip.max() < 1.5 * free.slip.max() + 1e-3


# ---------------------------------------------------------------------------------------------------
# CLI


@pytest.mark.parametrize(
    "args,field",
    [
        (["not", "3"], "MOTION"),
        (["not", "2", "--controller", "mpc"], "--controller"),
        (["not", "2", "--controller", "id", "--no-tilt"], "--no-tilt"),
        (["not", "2", "--qp", "literal"], "--qp"),
        (["not", "2", "--controller", "osc", "--qp", "paper"], "--qp"),
        (["not", "2", "--json", "{tmp}/out.txt"], "--json"),
        (["not", "2", "--png", "{tmp}"], "--png"),
    ],
)
def test_bad_cli_inputs(tmp_path, args, field):
    res = CliRunner().invoke(cli.app, [a.format(tmp=tmp_path) for a in args])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and field in lines[0], res.output


def test_cli_writes_json_and_png(tmp_path):
    import json

    res = CliRunner().invoke(
        cli.app, ["not", "1", "--controller", "osc", "--json", str(tmp_path / "r.json"), "--png", str(tmp_path / "r.png")]
    )
    assert res.exit_code == 0, res.output
    j = json.loads((tmp_path / "r.json").read_text())
    assert j["summary"]["controller"] == "osc" and len(j["curves"]["slip"]) == len(j["curves"]["t"])
    assert (tmp_path / "r.png").stat().st_size > 1000


# ---------------------------------------------------------------------------------------------------
# NoT as a study method (not+graph on a Gen3 world)


def test_not_trial_on_a_study_world(tmp_path):
    """One Gen3 world, 2 waypoints: the trial record has the WAITR trial's fields, measured in physics."""
    from waitr_warp.reactive.model import NotModel
    from waitr_warp.trials import study as S
    from waitr_warp.trials.reactive import JointPathReference, segment_duration

    world_dir = tmp_path / "worlds"
    world_dir.mkdir()
    src = DATA.parent.parent / "scenarios" / "main" / "random_0_000.toml"
    (world_dir / "w0.toml").write_text(src.read_text())
    assert S.parse_methods("not+graph,waitr+graph") == [("not", "graph"), ("waitr", "graph")]
    specs = S.make_specs(tmp_path / "out", S.parse_methods("not+graph"), worlds_dir=world_dir, max_iterations=2)
    res = S.run_study(specs)[0]
    assert res["method"] == "not+graph" and res["controller"] == "not" and res["planner"] == "not"
    assert res["outcome"] in ("goal", "iteration_limit", "violation"), res["stop_reason"]
    assert res["iterations"] == 2 and len(res["planning_times_s"]) == 2
    for k in ("violations", "max_slip_m", "max_tilt_rad", "goal_distance_rad", "sim_time_s", "wall_time_s", "error"):
        assert k in res, k
    if res["outcome"] == "violation":
        assert res["violations"] and res["stop_reason"]
    else:  # two waypoints tracked within the limits; the object stays put on the tray
        assert res["max_qd_over_limit"] <= 1.0 and res["max_slip_m"] < 2.5e-4
        assert res["sim_time_s"] > 2 * 0.3
    assert 0 < res["control_time_s"]["median"] < 0.01
    summary = S.summarize([res], [("not", "graph")])
    assert summary["not+graph"]["trials"] == 1
    # segment timing: the object's horizontal acceleration along a segment scales as 1 / T^2
    world = S.load_world(specs[0])
    m = NotModel(world.arm)
    ref = JointPathReference(m, world.q_start)
    q_b = world.q_start + 0.2
    T = segment_duration(m, ref, world.q_start, q_b)
    a = max(np.hypot(*ref.task_state(*quintic(s * T, T, world.q_start, q_b))[3][:2]) for s in np.linspace(0, 1, 21))
    assert a <= 0.5 * m.mu * m.gravity * (1 + 1e-6)
    ref.append(q_b, T)
    p, R, tw, acc = ref(T + 1.0)  # held at the end
    assert np.allclose(tw, 0.0) and np.allclose(acc[:3], 0.0, atol=1e-12)


def test_bad_study_method():
    from waitr_warp.errors import InputError
    from waitr_warp.trials import study as S

    with pytest.raises(InputError, match="--methods"):
        S.parse_methods("nott+graph")


def test_not_follows_the_joint_path_through_the_elbow_singularity():
    """NoT on the first 6 graph-HLP segments of random_0_000 (3.7 s): the path takes Gen3 joint 4
    through 0 (the arm stretched, J rank-deficient); with the exact task inertia NoT (and OSC) left
    it there by > 0.25 rad (1.6 rad by 7 s); the joints must stay within 0.05 rad of it."""
    from waitr_warp.scenes.scenario import load_scenario
    from waitr_warp.trials import reactive as T
    from waitr_warp.trials.run import TrialConfig

    world = load_scenario(DATA.parent.parent / "scenarios" / "main" / "random_0_000.toml")
    seen = []
    res = T.run_not_trial(
        world, TrialConfig(planner="not", hlp="graph", max_iterations=6), log=lambda i, w: seen.append(np.array(w))
    )
    assert res["error"] is None and res["iterations"] == 6, res["stop_reason"]
    assert res["sim_time_s"] > 3.0
    q4 = np.array([world.q_start[3]] + [w[3] for w in seen])
    assert q4.max() > 0.05 and q4.min() < -0.05  # the segments do cross the singularity
    assert res["max_tracking_error_rad"] < 0.05, res["max_tracking_error_rad"]
    assert res["max_slip_m"] < 1e-3 and res["max_qd_over_limit"] <= 1.0


def test_start_inside_the_limit_margin_band_keeps_the_torque_within_limits():
    """Issue 14: random world 41 of seed 0 starts with Gen3 joint 6 at 2.203 rad, between the QP's
    shrunk limit (2.163, limit_margin 3%) and the true one (2.23). The position row then demanded the
    joint back inside 2.163 within its h_q h_v horizon (~40 rad/s^2); at rest and with no commanded
    task acceleration, the QP drove joint 5 to its 29.4 N m torque bound and OSQP's tolerance put it
    past (29.4018): a torque_limit violation at t = 1 ms. At rest the torque must be ~ gravity, and
    the first segment tracked in physics without a torque_limit event."""
    from waitr_warp.reactive.model import NotModel, Weights
    from waitr_warp.scenes.worlds import generate_world
    from waitr_warp.trials import reactive as T
    from waitr_warp.trials.run import TrialConfig

    world = generate_world(41, 0)
    m = NotModel(world.arm, weights=Weights(force=(T.FORCE_WEIGHT,) * 6), task_damping=T.TASK_DAMPING)
    q = world.q_start
    assert m.q_upper_m[5] < q[5] < m.q_upper[5]  # the world still has the start in the band
    ref = T.JointPathReference(m, q)
    ref.append(q + 0.1, 1.0)
    ctrl = T.NotController(m, ref, joint_posture=ref.joint, joint_gains=T.JOINT_GAINS)
    ctrl.reset(q)
    tau = ctrl(0.0, q, np.zeros(7))
    d = dynamics_terms(m, m.make_data(), q, np.zeros(7))
    assert np.all(np.abs(tau) < m.tau_limit), tau
    assert np.allclose(tau, d.hw, atol=0.5), tau - d.hw  # ~ gravity (was 27.7 N m off on joint 5)
    res = T.run_not_trial(world, TrialConfig(planner="not", hlp="graph", max_iterations=1))
    kinds = [v["kind"] for v in res["violations"]]
    assert "torque_limit" not in kinds and "joint_limit" not in kinds, res["violations"]
    assert res["error"] is None and res["sim_time_s"] > 0.5, res["stop_reason"]
