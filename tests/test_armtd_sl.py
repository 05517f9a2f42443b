"""ARMTD's straight-line high-level planner and the path measure of Table I (MNPD): the waypoint's
direction and length against a numpy reference with shortest angles on the continuous joints, the
trial's path length and start-goal distance against an independent computation over the executed
states (across the +-pi seam of a continuous joint), and the lookahead's effect on overshoot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from waitr_warp.armtd import model as M
from waitr_warp.armtd import run as R
from waitr_warp.armtd.scene import Scene, random_scene

CONT = np.array([False, False, True, False, True, False, True])  # fetch_arm.md: joints 3, 5, 7 continuous


def _short(d):
    """Shortest signed angle of d on the continuous joints, by atan2 (independent of wrap_diff)."""
    d = np.array(d, float)
    d[CONT] = np.arctan2(np.sin(d[CONT]), np.cos(d[CONT]))
    return d


@pytest.fixture(scope="module")
def model():
    return M.make_model(device="cpu")


def test_model_continuous_joints_are_the_fact_sheets(model):
    assert np.array_equal(~np.isfinite(model.arm.lower), CONT)
    assert np.array_equal(~np.isfinite(model.arm.upper), CONT)


def test_sl_waypoint_on_the_short_line_with_step(model):
    rng = np.random.default_rng(3)
    for step in (0.25, 0.5, 1.0):
        H = None
        for _ in range(200):
            q = rng.uniform(-3.0, 3.0, 7) + CONT * rng.integers(-2, 3, 7) * 2 * math.pi  # unwrapped copies
            goal = rng.uniform(-3.1, 3.1, 7)
            H = R.StraightLineHLP(goal, CONT, step)
            w = H.waypoint(q)
            d = _short(goal - q)
            u = w - q
            n = np.abs(d).max()
            assert np.abs(u).max() == pytest.approx(min(step, n), rel=1e-12)
            assert np.allclose(u, d * min(1.0, step / n), atol=1e-12)  # along the short way, same direction
            assert np.all(np.abs(u[CONT]) <= math.pi + 1e-12)
        assert H.step == step
    # across the seam: from 3.0 to -3.0 on joint 3 is +0.283 rad, never -6 rad
    q = np.zeros(7)
    q[2] = 3.0
    g = q.copy()
    g[2] = -3.0
    w = R.StraightLineHLP(g, CONT, 1.0).waypoint(q)
    assert w[2] - q[2] == pytest.approx(2 * math.pi - 6.0, abs=1e-12)
    assert np.allclose(np.delete(w - q, 2), 0.0)
    # a revolute joint never wraps: 3 -> -3 there is -6, clipped to the step
    g2 = np.zeros(7)
    g2[3] = -3.0
    q2 = np.zeros(7)
    q2[3] = 3.0
    assert R.StraightLineHLP(g2, CONT, 1.0).waypoint(q2)[3] == pytest.approx(2.0)
    for bad in (0.0, -1.0, float("nan"), float("inf"), "1"):
        with pytest.raises(ValueError, match="straight-line step"):
            R.StraightLineHLP(g, CONT, bad)


def _record(monkeypatch):
    Q = []
    orig = R.Playback.set

    def rec(self, q, qd, qdd):
        Q.append(np.array(q, float))
        orig(self, q, qd, qdd)

    monkeypatch.setattr(R.Playback, "set", rec)
    return Q


def test_path_length_and_distance_across_the_seam(model, monkeypatch):
    """A free-space trial whose goal is across the +-pi seam of joint 3: the arm goes the short way,
    the goal distance is the wrapped one, and the reported NPD is the executed states' path length
    (numpy, every 1 ms step) over the atan2 distance."""
    start = np.array([0.2, 0.3, 3.0, 1.0, -3.05, 0.4, 0.0])
    goal = np.array([0.5, 0.1, -2.9, 0.7, 3.0, 0.2, 0.0])
    Q = _record(monkeypatch)
    r = R.run_trial(Scene("seam", start, goal, []), settings=M.ArmtdSettings(time_limit=60.0))
    assert r["outcome"] == "goal", r["stop_reason"]
    Q = np.array(Q)
    assert np.allclose(Q[0], start)
    d = _short(goal - start)
    assert abs(d[2]) < 0.5 and abs(d[4]) < 0.5  # both seam crossings are short
    net = Q[-1] - Q[0]
    assert np.all(np.abs(net - d) <= R.GOAL_TOLERANCE + 1e-9)  # moved the short way (unwrapped coordinates)
    assert np.all(np.abs(Q[:, 2] - start[2]) < 1.0)  # never the long way round
    length = np.linalg.norm(np.diff(Q, axis=0), axis=1).sum()
    assert r["normalized_path_distance"] == pytest.approx(length / np.linalg.norm(d), rel=1e-9)
    assert length >= np.linalg.norm(net) - 1e-12


def _overshoot(Q, start, goal):
    """Per joint, the largest excursion past the goal along the start -> goal direction [rad]."""
    d = _short(goal - start)
    s = np.sign(d)
    past = (Q - (start + d)) * s  # > 0: beyond the goal
    return np.maximum(past.max(axis=0), 0.0) * (np.abs(d) > 1e-9)


def test_short_lookahead_does_not_overshoot_in_free_space(model, monkeypatch):
    """Scene 39's start and goal without boxes: with the default 1 rad lookahead every joint's plan is
    clipped to K^a (|k^v|/3 around 0, eq. 36-37), the arm builds speed that K^a cannot take off before
    the goal and overshoots by > 0.3 rad (NPD > 2); with a 0.25 rad lookahead every joint stays within
    the goal tolerance of the goal and the NPD is < 1.1."""
    assert R.SL_STEP == 1.0
    s = random_scene(39, 0, model)
    res = {}
    for step in (1.0, 0.25):
        Q = _record(monkeypatch)
        r = R.run_trial(Scene("free39", s.start, s.goal, []), settings=M.ArmtdSettings(time_limit=60.0), sl_step=step)
        assert r["outcome"] == "goal", r["stop_reason"]
        res[step] = (r["normalized_path_distance"], _overshoot(np.array(Q), s.start, s.goal).max())
        monkeypatch.undo()
    assert res[1.0][0] > 2.0 and res[1.0][1] > 0.3
    assert res[0.25][0] < 1.1 and res[0.25][1] <= R.GOAL_TOLERANCE + 1e-9


def test_sl_two_norm_waypoint_and_bad_norm(model):
    """norm="2" (the authors' code): the waypoint is ``step`` ahead in the 2-norm on the same short
    line as the max-norm one; the goal itself when nearer; an unknown norm is a clear error."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        q, g = rng.uniform(-3, 3, 7), rng.uniform(-3, 3, 7)
        d = _short(g - q)
        w2 = R.StraightLineHLP(g, CONT, 0.2, "2").waypoint(q)
        wm = R.StraightLineHLP(g, CONT, 0.2).waypoint(q)
        if np.linalg.norm(d) <= 0.2:
            assert np.allclose(w2, q + d)
            continue
        assert np.linalg.norm(w2 - q) == pytest.approx(0.2, rel=1e-12)
        u = d / np.linalg.norm(d)
        assert np.allclose((w2 - q) / 0.2, u, atol=1e-12)  # along the short line
        assert np.allclose((wm - q) / np.linalg.norm(wm - q), u, atol=1e-12)  # same direction as max norm
        assert np.abs(wm - q).max() == pytest.approx(0.2, rel=1e-12)
    with pytest.raises(ValueError, match="norm = 'l1'"):
        R.StraightLineHLP(np.zeros(7), CONT, 0.2, "l1")


def test_goal_rule_pass_ends_on_the_first_state_in_the_goal_box(model, monkeypatch):
    """goal_rule "pass" (the authors' count): the trial ends as a goal at the first executed state
    within the tolerance on every joint, moving or not (checked on the recorded 1 ms states against
    atan2 distances); "rest" ends later, at rest in the box; a bad rule is a clear error."""
    s = random_scene(39, 0, model)
    scene = Scene("free39", s.start, s.goal, [])
    out = {}
    for rule in ("pass", "rest"):
        Q = _record(monkeypatch)
        r = R.run_trial(scene, settings=M.ArmtdSettings(time_limit=60.0), goal_rule=rule)
        monkeypatch.undo()
        assert r["outcome"] == "goal" and r["goal_rule"] == rule, r["stop_reason"]
        err = np.abs(np.array([_short(s.goal - q) for q in Q])).max(axis=1)
        out[rule] = (r, np.array(Q), err)
    r, Q, err = out["pass"]
    first = int(np.argmax(err <= R.GOAL_TOLERANCE))
    assert err[first] <= R.GOAL_TOLERANCE and np.all(err[:first] > R.GOAL_TOLERANCE)
    assert len(Q) - 1 - first <= 500  # stopped within the half-second segment that entered the box
    assert r["goal_distance_rad"] <= R.GOAL_TOLERANCE + 1e-12
    assert "passed within the goal tolerance" in r["stop_reason"]
    rr, Qr, err_r = out["rest"]
    assert rr["sim_time_s"] > r["sim_time_s"]  # at rest in the box comes after the first pass
    assert err_r[-1] <= R.GOAL_TOLERANCE + 1e-12
    with pytest.raises(ValueError, match="goal_rule = 'near'"):
        R.run_trial(scene, goal_rule="near")


def test_fetch_arm_link_radius_changes_planning_volumes_and_crash_geoms_together(model):
    """fetch_arm(r): the [armtd] volumes and the MuJoCo cylinders both take r; a box 0.1 m from the
    forearm's axis touches the 0.146 m arm in MuJoCo and ARMTD's exact check but not the 0.073 m arm;
    bad radii are clear errors."""
    import mujoco

    thin = M.fetch_arm(0.073)
    assert [v.radius for v in M.load_volumes(thin)[0]] == [0.073] * 3
    assert [v.radius for v in M.load_volumes(M.fetch_arm())[0]] == [M.LINK_RADIUS] * 3
    q = np.zeros(7)
    hits = {}
    for name, arm in (("thick", M.fetch_arm()), ("thin", thin)):
        mm = M.make_model(arm, device="cpu")
        # a 2 cm box whose near face is 0.1 m above the elbow cylinder's centre (q = 0)
        pb = R.Playback(mm.arm, mm.volumes, mm.pairs, [], q)
        mid = pb.data.geom_xpos[mujoco.mj_name2id(pb.model, mujoco.mjtObj.mjOBJ_GEOM, "elbow_flex_link_capsule")]
        box = ((mid[0], mid[1], mid[2] + 0.1 + 0.01), (0.02, 0.02, 0.02))
        pb = R.Playback(mm.arm, mm.volumes, mm.pairs, [box], q)
        cyl = [
            pb.model.geom_size[g, 0] for g in range(pb.model.ngeom) if pb.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER
        ]
        assert cyl and np.allclose(cyl, 0.073 if name == "thin" else M.LINK_RADIUS)
        hits[name] = any(e["kind"] == "collision" for e in pb.events)
    assert hits == {"thick": True, "thin": False}
    for bad in (0.0, -0.1, float("nan"), 2.0):
        with pytest.raises(ValueError, match="link_radius"):
            M.fetch_arm(bad)
