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
