"""High-level planners (WAITR Sec. V-B.4): SL-HLP geometry and wrapping, GB-HLP roadmap and path checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from waitr_warp.planning import hlp
from waitr_warp.scenes import geometry, geometry_batch
from waitr_warp.scenes.scenario import make_world
from waitr_warp.scenes.worlds import generate_world

MAX_TILT = hlp.DEFAULT_MAX_TILT


@pytest.fixture(scope="module")
def worlds(arm):
    return [generate_world(i, 0, arm) for i in range(3)]


@pytest.fixture(scope="module")
def graphs(worlds):
    return [hlp.GraphHLP(w) for w in worlds]


def _dense(path, cont, step=0.01):
    """Configurations every <= step [rad] along the path's straight pieces; piece index of each."""
    out, piece = [], []
    for i in range(len(path) - 1):
        d = hlp.wrap_diff(path[i + 1] - path[i], cont)
        n = max(1, int(math.ceil(np.linalg.norm(d) / step)))
        s = np.linspace(0.0, 1.0, n + 1)[:-1]
        out.append(path[i] + s[:, None] * d)
        piece += [i] * n
    out.append(path[-1][None])
    piece.append(len(path) - 2)
    return np.concatenate(out), np.array(piece)


# --------------------------------------------------------------------------------------------------
# batched geometry against waitr_warp.scenes.geometry


def test_batched_kinematics_and_clearance_match_geometry(arm, worlds, rng):
    Q = rng.uniform(-math.pi, math.pi, (60, 7))
    R, p = geometry_batch.batch_link_frames(arm, Q)
    b = geometry_batch.batch_bodies(arm, Q)
    tilt = geometry_batch.batch_tilt(arm, Q)
    for i, q in enumerate(Q):
        R0, p0 = geometry.link_poses(arm, q)
        assert np.allclose(R[i], R0, atol=1e-12) and np.allclose(p[i], p0, atol=1e-12)
        a0, b0, _ = geometry.capsule_points(arm, q)
        assert np.allclose(b.cap_a[i], a0, atol=1e-12) and np.allclose(b.cap_b[i], b0, atol=1e-12)
        for k, fn in enumerate((geometry.tray_box, geometry.object_box)):
            Rk, ck, hk = fn(arm, q)
            assert np.allclose(b.box_R[i, k], Rk, atol=1e-12) and np.allclose(b.box_c[i, k], ck, atol=1e-12)
            assert np.allclose(b.box_half[k], hk)
        assert tilt[i] == pytest.approx(geometry.contact_normal_tilt(arm, q), abs=1e-9)
    # exact clearance test (sphere prefilter + pair distances) agrees with in_collision
    w = worlds[1]
    lo = np.array([o.lo for o in w.obstacles])
    hi = np.array([o.hi for o in w.obstacles])
    s = np.linspace(0, 1, 80)
    Q2 = w.q_start + s[:, None] * hlp.wrap_diff(w.q_goal - w.q_start, hlp.continuous_mask(arm))
    for margin in (0.0, 0.02):
        ok = geometry_batch.bodies_clear(geometry_batch.batch_bodies(arm, Q2), lo, hi, margin)
        ref = np.array([not geometry.in_collision(arm, q, w.obstacles, margin) for q in Q2])
        assert np.array_equal(ok, ref)
    assert not ok.all() and ok.any()  # the straight line of this world hits an obstacle


def test_reach_bounds_bound_point_motion(arm, rng):
    """Body points move no more than sum_i |dq_i| rho_i (the Lipschitz bound behind the edge checks)."""
    rho = geometry_batch.reach_bounds(arm)
    for _ in range(200):
        q = rng.uniform(-math.pi, math.pi, 7)
        dq = rng.normal(0, 1, 7) * 1e-4
        pts = []
        for x in (q, q + dq):
            b = geometry_batch.batch_bodies(arm, x[None])
            c = [b.cap_a[0], b.cap_b[0]]
            for k in range(2):
                c.append(b.box_c[0, k] + (geometry.UNIT_CORNERS * b.box_half[k]) @ b.box_R[0, k].T)
            pts.append(np.concatenate(c))
        assert np.linalg.norm(pts[1] - pts[0], axis=1).max() <= np.abs(dq) @ rho * (1 + 1e-6)


# --------------------------------------------------------------------------------------------------
# SL-HLP


def test_wrap_diff_returns_the_documented_range(arm):
    """Continuous joints to [-pi, pi) (an error of exactly +-pi reads -pi, as kernels/robust.py's floor
    modulo); the other joints untouched."""
    cont = hlp.continuous_mask(arm)
    d = np.array([math.pi, math.pi, -math.pi, 5.0, 3 * math.pi, -3.5, 2 * math.pi])
    w = hlp.wrap_diff(d, cont)
    assert np.all((w[cont] >= -math.pi) & (w[cont] < math.pi))
    assert w[0] == -math.pi and w[2] == -math.pi and w[4] == -math.pi and w[6] == 0.0
    assert np.array_equal(w[~cont], d[~cont])
    assert np.array_equal(hlp.wrap_diff(np.stack([d, d]), cont), np.stack([w, w]))


def test_straight_line_waypoints_on_segment_with_step_and_wrapping(arm, rng):
    cont = hlp.continuous_mask(arm)
    assert cont.tolist() == [True, False, True, False, True, False, True]
    sl = hlp.StraightLineHLP(step=0.3, arm=arm)
    for _ in range(50):
        q = rng.uniform(-math.pi, math.pi, 7)
        g = rng.uniform(-math.pi, math.pi, 7)
        d = hlp.wrap_diff(g - q, cont)
        w = sl.waypoint(q, g)
        u = w - q
        assert np.linalg.norm(u) == pytest.approx(min(0.3, np.linalg.norm(d)), rel=1e-12)
        assert np.allclose(u / np.linalg.norm(u), d / np.linalg.norm(d), atol=1e-12)  # on the segment
        assert np.all(np.abs(d[cont]) <= math.pi + 1e-12)
    # wrapping: joint 1 from 3.0 to -3.0 goes forward through pi (0.283 rad), not back 6 rad
    q = np.zeros(7)
    q[0] = 3.0
    g = np.zeros(7)
    g[0] = -3.0
    w = sl.waypoint(q, g)
    assert w[0] == pytest.approx(3.0 + (2 * math.pi - 6.0))  # the whole (shorter) way: 0.283 < 0.3
    assert np.allclose(np.delete(w, 0), 0.0)
    # limited joint 2: no wrapping
    q = np.zeros(7)
    q[1] = 2.0
    g = np.zeros(7)
    g[1] = -2.0
    assert sl.waypoint(q, g)[1] == pytest.approx(1.7)
    # short distance: exactly the goal; at the goal: the goal
    g = np.full(7, 0.01)
    assert np.allclose(sl.waypoint(np.zeros(7), g), g)
    assert np.allclose(sl.waypoint(g, g), g)
    # default step: 2 ||k_range|| of the default planner settings
    assert hlp.StraightLineHLP().step == pytest.approx(2 * math.sqrt(7) * math.pi / 72)


# --------------------------------------------------------------------------------------------------
# GB-HLP


def test_graph_paths_avoid_obstacles_and_keep_the_tray_level(arm, worlds, graphs):
    cont = hlp.continuous_mask(arm)
    for w, g in zip(worlds, graphs):
        assert not g.fallback and g.path is not None, g.info
        P = g.path
        assert np.allclose(P[0], w.q_start)
        assert np.allclose(hlp.wrap_diff(P[-1] - w.q_goal, cont), 0.0, atol=1e-12)
        assert np.all(P[:, ~cont] >= arm.lower[~cont]) and np.all(P[:, ~cont] <= arm.upper[~cont])
        # interior vertices are level roadmap nodes
        assert all(geometry.contact_normal_tilt(arm, q) < 1e-6 for q in P[1:-1])
        Q, piece = _dense(P, cont, 0.01)
        hits = [i for i, q in enumerate(Q) if geometry.in_collision(arm, q, w.obstacles, 0.0)]
        assert not hits, f"{w.name}: collision at dense points {hits[:5]}"
        tilt = np.array([geometry.contact_normal_tilt(arm, q) for q in Q[::3]])
        t_end = max(geometry.contact_normal_tilt(arm, w.q_start), geometry.contact_normal_tilt(arm, w.q_goal))
        assert tilt.max() <= max(MAX_TILT, t_end + math.radians(0.5)) + 1e-9
        inner = (piece[::3] > 0) & (piece[::3] < len(P) - 2)
        if inner.any():
            assert tilt[inner].max() <= MAX_TILT + 1e-9
        # clearance > margin at the vertices (roadmap nodes were pruned with the margin)
        for q in P[1:-1]:
            assert not geometry.in_collision(arm, q, w.obstacles, g.margin)


def test_graph_detours_where_the_straight_line_fails(arm, worlds, graphs):
    """World 1's straight joint-space line hits an obstacle and tilts the tray beyond 17 deg; the
    graph path is longer than the straight line and clear."""
    w, g = worlds[1], graphs[1]
    cont = hlp.continuous_mask(arm)
    s = np.linspace(0, 1, 101)
    Q = w.q_start + s[:, None] * hlp.wrap_diff(w.q_goal - w.q_start, cont)
    assert any(geometry.in_collision(arm, q, w.obstacles) for q in Q)
    assert not g.info["direct_edge"]
    assert g.info["path_length"] > g.info["straight_length"]
    assert g.info["nodes_kept"] < g.info["n_nodes"]  # some nodes pruned for the obstacles
    # the same roadmap blind to the obstacles leads through one of them: pruning matters here
    blind = hlp.GraphHLP(make_world(w.q_start, w.q_goal, [], arm=arm))
    Q, _ = _dense(blind.path, cont, 0.01)
    assert any(geometry.in_collision(arm, q, w.obstacles) for q in Q)


def test_obstacle_free_world_connects_start_and_goal(arm, worlds):
    w0 = worlds[0]
    w = make_world(w0.q_start, w0.q_goal, [], arm=arm)
    g = hlp.GraphHLP(w)
    assert not g.fallback and g.info["nodes_kept"] == g.info["n_nodes"]
    assert g.info["edges_flagged"] == 0 and g.info["edges_removed"] == 0
    assert g.info["start_edges"] > 0 and g.info["goal_edges"] > 0
    assert np.allclose(g.path[0], w.q_start)


def test_roadmap_deterministic_per_seed(arm):
    a = hlp.build_roadmap(arm, n_nodes=200, seed=3, cache=False)
    b = hlp.build_roadmap(arm, n_nodes=200, seed=3, cache=False)
    c = hlp.build_roadmap(arm, n_nodes=200, seed=4, cache=False)
    assert np.array_equal(a.nodes, b.nodes) and np.array_equal(a.edges, b.edges)
    assert np.array_equal(a.edge_lo, b.edge_lo) and np.array_equal(a.nseg, b.nseg)
    assert not np.array_equal(a.nodes, c.nodes)
    assert np.all(geometry_batch.batch_tilt(arm, a.nodes) < 1e-6)
    assert all(geometry.min_height(arm, q) >= 0.0 for q in a.nodes[:50])
    # cache: same object for the same options
    assert hlp.build_roadmap(arm, n_nodes=200, seed=3) is hlp.build_roadmap(arm, n_nodes=200, seed=3)


def test_graph_hlp_deterministic_and_lazy_equals_full(arm, worlds, graphs):
    w = worlds[2]
    g2 = hlp.GraphHLP(w)
    assert np.array_equal(g2.path, graphs[2].path) and g2.route == graphs[2].route
    lazy = hlp.GraphHLP(w, n_nodes=300)
    full = hlp.GraphHLP(w, n_nodes=300, lazy=False)
    assert not lazy.fallback
    assert full.route == lazy.route  # same shortest route before shortcuts
    assert np.array_equal(full.path, lazy.path)
    assert lazy.info["edges_checked"] < full.info["edges_checked"] == full.info["edges_flagged"]


def test_waypoints_progress_along_the_path(arm, worlds, graphs):
    cont = hlp.continuous_mask(arm)
    for w, g in zip(worlds, graphs):
        L = g.info["path_length"]
        prev_rem = math.inf
        for s in np.linspace(0.0, L, 41):
            q = g.point_at(s)
            wp = g.waypoint(q, w.q_goal)
            s_now, dist = g.project(q)
            assert dist < 1e-9 and s_now == pytest.approx(s, abs=1e-9)
            s_wp, d_wp = g.project(wp)
            assert d_wp < 1e-9
            assert s_wp == pytest.approx(min(s + g.lookahead, L), abs=1e-9)
            assert np.linalg.norm(wp - q) <= g.lookahead + 1e-9
            rem = L - s_wp
            assert rem <= prev_rem + 1e-12
            prev_rem = rem
        assert np.allclose(hlp.wrap_diff(g.waypoint(g.path[-1], w.q_goal) - w.q_goal, cont), 0.0, atol=1e-12)
        # waypoints are expressed near q_now: a wrapped copy of q_now gives the same waypoint, shifted
        q = g.point_at(0.3 * L)
        shift = np.where(cont, 2 * math.pi, 0.0)
        assert np.allclose(g.waypoint(q + shift, w.q_goal), g.waypoint(q, w.q_goal) + shift, atol=1e-9)


def test_disconnected_graph_falls_back_to_the_straight_line(arm, worlds):
    w = worlds[1]
    g = hlp.GraphHLP(w, k_terminal=0)  # start and goal joined to nothing; the direct edge collides
    assert g.fallback and g.path is None and g.info["fallback_reason"]
    sl = hlp.StraightLineHLP(step=g.lookahead, arm=arm)
    assert np.allclose(g.waypoint(w.q_start, w.q_goal), sl.waypoint(w.q_start, w.q_goal))


def test_world_pruning_is_cheap_with_a_cached_roadmap(graphs):
    for g in graphs:
        assert g.info["roadmap_cached"] or g is graphs[0]
        assert g.info["world_s"] < 10.0
    assert graphs[0].info["n_nodes"] == 1000


def test_make_hlp(arm, worlds):
    w = worlds[0]
    assert isinstance(hlp.make_hlp("sl", w), hlp.StraightLineHLP)
    assert isinstance(hlp.make_hlp("graph", w), hlp.GraphHLP)
    with pytest.raises(ValueError):
        hlp.make_hlp("straight_line", w)
