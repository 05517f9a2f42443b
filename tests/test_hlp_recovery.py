"""GB-HLP clearance schedule and stall recovery (the receding-horizon trials' graph planner).

Every claim is checked against waitr_warp.scenes.geometry (the independent point clearance), not against
the batched numpy of hlp.py: paths and targets clear the obstacles, the schedule picks the largest
margin that connects, a stalled arm gets a new path that leaves from where it is and avoids the
node it was heading for, and near the goal the target moves inside the goal region.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from waitr_warp.planning import hlp
from waitr_warp.scenes import geometry
from waitr_warp.scenes.worlds import generate_world

SCHEDULE = hlp.GRAPH_RECEDING["margins"]


@pytest.fixture(scope="module")
def worlds(arm):
    # 11: a path at 2 cm stalls mid-way in the study; 60: the goal lies 1 cm from an obstacle
    return {i: generate_world(i, 0, arm) for i in (0, 1, 11, 60)}


def _dense(path, cont, step=0.01):
    out = []
    for i in range(len(path) - 1):
        d = hlp.wrap_diff(path[i + 1] - path[i], cont)
        n = max(1, int(math.ceil(np.linalg.norm(d) / step)))
        out.append(path[i] + np.linspace(0.0, 1.0, n + 1)[:-1, None] * d)
    out.append(path[-1][None])
    return np.concatenate(out)


def _clearance(arm, w, q) -> float:
    return float(geometry.arm_obstacle_distances(arm, q, w.obstacles).min())


# ~15-20 s on 2 cores: "the largest margin that connects" needs, per world, the roadmap at every
# margin of the schedule above the one taken (each must fail to connect), and the path's exact
# clearance (waitr_warp.scenes.geometry) at 1 cm steps; the four worlds are the study's hard cases.
def test_schedule_takes_the_largest_margin_that_connects(arm, worlds):
    cont = hlp.continuous_mask(arm)
    for i, w in worlds.items():
        g = hlp.GraphHLP(w, margins=SCHEDULE)
        assert not g.fallback, (i, g.info)
        m = g.info["margin"]
        assert m in SCHEDULE
        for larger in [x for x in SCHEDULE if x > m]:  # every larger margin leaves them apart
            assert hlp.GraphHLP(w, margins=(larger,)).fallback, (i, larger)
        # clear everywhere along the path, and by more than the margin at the roadmap vertices
        Q = _dense(g.path, cont)
        assert min(_clearance(arm, w, q) for q in Q) > 0.0, i
        for q in g.path[1:-1]:
            assert _clearance(arm, w, q) > m, (i, m)
    # the schedule keeps world 11's path (between its first and last roadmap vertex) farther from
    # the obstacles than the 2 cm roadmap does
    w = worlds[11]
    near = lambda g: min(_clearance(arm, w, q) for q in _dense(g.path[1:-1], cont))  # noqa: E731
    assert near(hlp.GraphHLP(w, margins=SCHEDULE)) > near(hlp.GraphHLP(w)) + 0.02


def test_bad_schedule_options_are_refused(worlds):
    w = worlds[0]
    with pytest.raises(ValueError, match="margins"):
        hlp.GraphHLP(w, margin=0.02, margins=(0.05, 0.01))
    with pytest.raises(ValueError, match="stall_patience"):
        hlp.GraphHLP(w, stall_patience=0)
    with pytest.raises(ValueError, match="goal_shrink"):
        hlp.GraphHLP(w, goal_shrink=1.5)


def test_waypoints_never_in_collision_before_and_after_a_replan(arm, worlds):
    cont = hlp.continuous_mask(arm)
    w = worlds[11]
    g = hlp.GraphHLP(w, margins=SCHEDULE, stall_patience=4)
    for s in np.linspace(0.0, g.info["path_length"], 60):
        wp = g.waypoint(g.point_at(s), w.q_goal)
        assert _clearance(arm, w, wp) > 0.0
    # stall mid-way: the same q for patience + 1 calls
    q_stuck = g.point_at(0.5 * g.info["path_length"])
    old_vertices = list(g.path_vertices)
    heading = g._next_route_node(q_stuck)
    assert heading is not None
    for _ in range(g.stall_patience + 1):
        g.waypoint(q_stuck, w.q_goal)
    assert len(g.replans) == 1 and g.replans[0]["kind"] == "detour" and g.replans[0]["connected"]
    assert np.allclose(g.path[0], q_stuck)  # the new path leaves from the arm
    assert heading not in g._route_full  # and avoids the node it headed for
    assert g.path_vertices != old_vertices
    assert np.allclose(hlp.wrap_diff(g.path[-1] - w.q_goal, cont), 0.0, atol=1e-12)
    Q = _dense(g.path, cont)
    assert min(_clearance(arm, w, q) for q in Q) > 0.0
    for s in np.linspace(0.0, g._cum[-1], 40):
        assert _clearance(arm, w, g.waypoint(g.point_at(s), w.q_goal)) > 0.0


def test_progress_resets_the_stall_count(worlds):
    w = worlds[0]
    g = hlp.GraphHLP(w, margins=SCHEDULE, stall_patience=3)
    L = g.info["path_length"]
    for s in np.linspace(0.0, L, 30):  # steady progress: never a replan
        g.waypoint(g.point_at(s), w.q_goal)
    assert g.replans == []
    off = hlp.GraphHLP(w, margins=SCHEDULE)  # stall_patience None: never a replan
    q = off.point_at(0.3 * L)
    for _ in range(50):
        off.waypoint(q, w.q_goal)
    assert off.replans == []


def test_goal_region_target_clears_the_obstacles_inside_the_goal_region(arm, worlds):
    w = worlds[60]
    cont = hlp.continuous_mask(arm)
    g = hlp.GraphHLP(w, margins=SCHEDULE, stall_patience=3)
    tol = g.goal_tolerance
    c_goal = _clearance(arm, w, w.q_goal)
    assert c_goal < 0.015  # the case: the goal is 1 cm from an obstacle
    q_near = w.q_goal + np.array([0.12, 0.14, 0.0, 0.0, 0.0, 0.0, 0.0])  # where the study's trial stalled
    t = g.goal_region_target(q_near)
    d = hlp.wrap_diff(t - w.q_goal, cont)
    assert np.abs(d).max() <= g.goal_shrink * tol + 1e-12
    assert np.all(t[~cont] >= arm.lower[~cont]) and np.all(t[~cont] <= arm.upper[~cont])
    assert _clearance(arm, w, t) > c_goal + 0.003  # farther than the goal (by ~4.5 mm here: at most 1.5 cm fits)
    assert geometry.contact_normal_tilt(arm, t) <= max(hlp.DEFAULT_MAX_TILT, geometry.contact_normal_tilt(arm, w.q_goal)) + 1e-9
    assert np.abs(t - q_near).max() < 1.0  # expressed near q_now (continuous joints)
    # the stalled arm near the goal: the path is searched again toward the target
    for _ in range(g.stall_patience + 1):
        g.waypoint(q_near, w.q_goal)
    assert [r["kind"] for r in g.replans] == ["goal_region"] and g.replans[0]["connected"]
    assert np.allclose(g.path[0], q_near) and np.allclose(g.path[-1], t)
    assert min(_clearance(arm, w, q) for q in _dense(g.path, cont)) > 0.0
    # the goal test holds at the target: every joint within the tolerance
    assert np.abs(hlp.wrap_diff(g.path[-1] - w.q_goal, cont)).max() <= tol


def test_receding_trials_use_the_schedule_and_recovery(worlds):
    w = worlds[0]
    g = hlp.make_hlp("graph", w, receding=True)
    assert g.margins == tuple(sorted(SCHEDULE, reverse=True)) and g.stall_patience == hlp.GRAPH_RECEDING["stall_patience"]
    plain = hlp.make_hlp("graph", w)  # NoT's reactive trials: the plain roadmap
    assert plain.margins == (plain.margin,) and plain.stall_patience is None
