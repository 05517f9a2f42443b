"""Obstacle-avoidance constraints (ARMTD eq. 27-31): soundness against exact geometry, screening,
subgradients, the half-space representation, and simple geometric cases.

The truth is ``waitr_warp.scenes.geometry`` (Pinocchio FK of the link capsules, the tray plate, the object's
box and the gripper's box, exact segment-box and box-box distances), independent of the PZ code. A sample is (k, t,
eps_p): the arm at
q = q_d(t; k) + eps_p; wherever a true volume meets an obstacle (distance <= 0) the constraint of
that (interval, volume, obstacle) at k must not certify (h >= 0), and the pair must not be screened.
"""

import numpy as np
import pytest
from oracle.reach import desired_state

from waitr_warp.kernels import layout as L
from waitr_warp.reachability import collision as C
from waitr_warp.reachability import reach as R
from waitr_warp.reachability.arena import eval_batch, read_arena
from waitr_warp.scenes import geometry
from waitr_warp.scenes.scenario import Obstacle

N_T = 40
NMONO = 16


def _true_q(m, q0, qd0, qdd0, k, t, ep):
    """(n, 7) q = q_d(t; k) + ep for one k and times t (n,) [s]."""
    qd = desired_state(q0, qd0, qdd0, m.kr_np, k, np.asarray(t, float), m.t_f)[0]  # (7, n)
    return qd.T + ep


def _true_dist(arm, q, obstacles):
    """(10, n_o) exact clearance of the 7 capsules, the tray, the object and the gripper to each
    obstacle (<= 0: they meet); rows in the order of the planner's volumes."""
    return geometry.arm_obstacle_distances(arm, q, obstacles)


def _world(arm, m, q0, qd0, qdd0, rng, n_hit=7, n_rand=5):
    """Obstacles that the swept volumes hit (boxes around true body points at random (k, t, eps)) and
    random boxes around the arm."""
    obs = []
    for h in range(n_hit + n_rand):
        k = rng.uniform(-1, 1, 7)
        t = rng.uniform(0, m.t_f)
        q = _true_q(m, q0, qd0, qdd0, k, [t], rng.uniform(-1, 1, 7) * m.eps_p)[0]
        v = rng.integers(0, L.NVOL)
        if v < 7:
            a, b, r = geometry.capsule_points(arm, q)
            p = a[v] + rng.uniform() * (b[v] - a[v])
        else:
            box = (geometry.tray_box, geometry.object_box, geometry.gripper_box)[v - 7]
            Rt, c, half = box(arm, q)
            p = c + Rt @ (half * rng.uniform(-1, 1, 3))
        sigma = 0.04 if h < n_hit else 0.25
        obs.append(Obstacle(p + rng.normal(0, sigma, 3), rng.uniform(0.01, 0.08, 3)))
    return obs


def _states(rng, n):
    out = [(np.array([0.0, 0.5, 0.0, 1.5, 0.0, 1.0, 0.0]), np.zeros(7), np.zeros(7))]
    for _ in range(n - 1):
        out.append((rng.uniform(-2, 2, 7), rng.uniform(-0.6, 0.6, 7), rng.uniform(-1.0, 1.0, 7)))
    return out


def _setup(arm, q0, qd0, qdd0, obstacles, **kw):
    m = R.model_with(arm, device="cpu", **kw)
    d = R.make_data(m, n_t=N_T, nmono=NMONO)
    R.reach(m, d, q0, qd0, qdd0)
    cd = C.make_collision_data(m, d, obstacles)
    C.build(m, d, cd)
    return m, d, cd


def _k_samples(rng, n):
    k = rng.uniform(-1, 1, (n, 7))
    k[: n // 4] = np.sign(k[: n // 4])
    return k


# planner models of the worlds: WAITR's controller bound (V_M = 0.015, eps_p = 12 mrad) with the
# default k range (2.5 deg), and a wider k range (0.1 rad) for larger motion per plan
MODEL_KW = [dict(V_M=0.015), dict(V_M=0.015), dict(V_M=0.015, k_range=0.1)]


@pytest.fixture(scope="module")
def worlds(arm):
    rng = np.random.default_rng(7)
    out = []
    for (q0, qd0, qdd0), kw in zip(_states(rng, len(MODEL_KW)), MODEL_KW):
        obs = _world(arm, R.model_with(arm, device="cpu", **kw), q0, qd0, qdd0, rng)
        m, d, cd = _setup(arm, q0, qd0, qdd0, obs, **kw)
        out.append((q0, qd0, qdd0, obs, m, d, cd))
    return out


def test_sampled_collisions_are_never_certified(arm, worlds, capsys):
    """>= 50,000 (sample, pair) checks with many real collisions: zero misses (h < 0 or screened out
    while the true volume meets the obstacle); far pairs are mostly certified (not vacuous)."""
    rng = np.random.default_rng(99)
    # 3 worlds x n_k x 40 intervals x 2 times = 1,920 arm states, each against 10 volumes x 12
    # obstacles: 230,400 checks with ~19,000 true collisions (measured), over 4x and 38x the bounds
    # asserted below (n_k was 16, twice the checks for twice the time: ~25 s of Pinocchio FK and
    # exact distances per state in Python)
    n_k, per_interval = 8, 2
    checks = hits = misses = far = far_cert = 0
    for q0, qd0, qdd0, obs, m, d, cd in worlds:
        active = cd.active.numpy()
        slicer = C.CollisionSlicer(m, d, cd, C.all_rows(cd))
        for k in _k_samples(rng, n_k):
            h = slicer(k)[0].reshape(cd.n_t, cd.n_v, cd.n_o)
            i = np.repeat(np.arange(N_T), per_interval)
            u = rng.uniform(0, 1, len(i))
            u[::5] = rng.choice([0.0, 1.0], len(u[::5]))
            t = (i + u) * m.t_f / N_T
            ep = rng.uniform(-1, 1, (len(i), 7)) * m.eps_p
            ep[::3] = np.sign(ep[::3]) * m.eps_p
            q = _true_q(m, q0, qd0, qdd0, k, t, ep)
            for s in range(len(i)):
                dist = _true_dist(arm, q[s], obs)  # (10, n_o)
                hit = dist <= 0.0
                bad = hit & ((h[i[s]] < 0.0) | (active[i[s]] == 0))
                checks += dist.size
                hits += int(hit.sum())
                misses += int(bad.sum())
                f = dist > 0.15
                far += int(f.sum())
                far_cert += int((f & (h[i[s]] < 0.0)).sum())
    with capsys.disabled():
        print(
            f"\n[collision soundness] {checks} checks, {hits} true collisions, {misses} misses; "
            f"pairs > 15 cm apart certified: {far_cert}/{far}"
        )
    assert checks >= 50_000
    assert hits >= 500
    assert misses == 0
    assert far_cert >= 0.98 * far


def test_screened_pairs_hold_everywhere(worlds):
    """Pairs screened out (either test) have h < 0 at 100 random k (corners included); both kinds of
    pairs occur; the AABB-screened pairs are a subset of the screened ones."""
    rng = np.random.default_rng(3)
    n_scr = n_act = 0
    for *_, m, d, cd in worlds:
        act = cd.active.numpy().ravel()
        aabb = cd.aabb_active.numpy().ravel()
        assert np.all(act <= aabb)
        n_scr += int((act == 0).sum())
        n_act += int((act == 1).sum())
        slicer = C.CollisionSlicer(m, d, cd, np.flatnonzero(act == 0))
        rows = C.active_rows(cd)
        np.testing.assert_array_equal(rows, np.flatnonzero(act == 1))
        for k in _k_samples(rng, 100):
            h = slicer(k)[0]
            assert np.all(h < 0.0)
    assert n_scr > 0 and n_act > 0


def _host_h(cd, H, rows, k):
    """h, the gap between the two largest rows, and the argmax, recomputed on the host."""
    t, v, o = cd.unflatten(rows)
    A, b, nr = cd.A.numpy(), cd.b.numpy(), cd.n_rows.numpy()
    h, gap, arg = [], [], []
    for r in range(len(rows)):
        c, rad = eval_batch(H, np.array([t[r]]), L.VOLC + v[r], k[None])
        assert np.all(rad == 0.0)
        e = A[t[r], v[r], o[r], : nr[t[r], v[r], o[r]]] @ c[0] - b[t[r], v[r], o[r], : nr[t[r], v[r], o[r]]]
        srt = np.sort(e)
        h.append(-srt[-1])
        gap.append(srt[-1] - srt[-2])
        arg.append(int(np.argmax(e)))
    return np.array(h), np.array(gap), np.array(arg)


def test_values_and_subgradient(worlds):
    """Kernel h equals the host recomputation; the Jacobian matches central finite differences where
    the maximising row is unique (gap > 1e-4)."""
    rng = np.random.default_rng(5)
    n_checked = 0
    for *_, m, d, cd in worlds:
        H = read_arena(d.arena)
        rows = C.active_rows(cd)
        if len(rows) > 150:
            rows = rng.choice(rows, 150, replace=False)
        slicer = C.CollisionSlicer(m, d, cd, rows)
        for k in rng.uniform(-0.9, 0.9, (3, 7)):
            h, J = slicer(k)
            hh, gap, _ = _host_h(cd, H, rows, k)
            np.testing.assert_allclose(h, hh, atol=1e-12)
            step = 1e-6
            fd = np.empty_like(J)
            for j in range(7):
                e = np.zeros(7)
                e[j] = step
                fd[:, j] = (slicer(k + e)[0] - slicer(k - e)[0]) / (2 * step)
            ok = gap > 1e-4
            n_checked += int(ok.sum())
            np.testing.assert_allclose(J[ok], fd[ok], atol=1e-7, rtol=1e-5)
            assert np.abs(J[ok]).max() > 1e-3  # the motion in k does move the volumes
    assert n_checked >= 100


def test_halfspaces_describe_the_buffered_obstacle(arm, worlds):
    """Every row is the support plane of O_buf (its support point is on the row's plane and inside
    every other row), and points just outside O_buf in random directions are outside some row
    (no facet missing): the representation is exactly the zonotope."""
    rng = np.random.default_rng(11)
    *_, m, d, cd = worlds[1]
    A, b, nr = cd.A.numpy(), cd.b.numpy(), cd.n_rows.numpy()
    gen, box = d.vol_gen.numpy(), d.vol_box.numpy()
    co, ho = cd.obs_c.numpy()[0], cd.obs_h.numpy()[0]  # world 0's obstacles
    for _ in range(60):
        t, v, o = rng.integers(0, cd.n_t), rng.integers(0, cd.n_v), rng.integers(0, cd.n_o)
        g = [e * (ho[o][i] + box[t, v][i] + m.vol_ball[v]) for i, e in enumerate(np.eye(3))]
        g += [gen[t, v][:, j] for j in range(3) if np.linalg.norm(gen[t, v][:, j]) > 0]
        g = np.array(g)
        n = nr[t, v, o]
        assert n == (30 if v >= 7 else 12)  # boxes (tray, object, gripper): 6 generators; capsules 4
        An, bn = A[t, v, o, :n], b[t, v, o, :n]
        np.testing.assert_allclose(np.linalg.norm(An, axis=1), 1.0, atol=1e-14)
        sup_pts = co[o] + np.sign(An @ g.T) @ g  # (n, 3) support points
        e = sup_pts @ An.T - bn  # e[r, s]: row s at point r
        np.testing.assert_allclose(np.diag(e), 0.0, atol=1e-12)
        assert e.max() <= 1e-12
        u = rng.normal(size=(200, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        outside = co[o] + np.sign(u @ g.T) @ g + 1e-4 * u
        inside = co[o] + rng.uniform(-1, 1, (200, len(g))) @ g
        assert np.all((outside @ An.T - bn).max(1) > 0.0)
        assert np.all((inside @ An.T - bn).max(1) <= 1e-12)


def test_far_obstacle_screened_and_obstacle_on_a_link_not_certified(arm, rng):
    """An obstacle 3 m away is screened out everywhere; small boxes at the forearm capsule's midpoint
    and at the tray centre of the start configuration give h >= 0 in the first interval for every
    sampled k (corners included)."""
    q0, qd0, qdd0 = np.array([0.2, 0.6, -0.3, 1.4, 0.2, 1.1, 0.3]), np.full(7, 0.2), np.full(7, -0.1)
    a, b, _ = geometry.capsule_points(arm, q0)
    _, tray_c, _ = geometry.tray_box(arm, q0)
    obs = [
        Obstacle([3.0, 3.0, 3.0], [0.1, 0.1, 0.1]),
        Obstacle(0.5 * (a[3] + b[3]), [0.02, 0.02, 0.02]),
        Obstacle(tray_c, [0.01, 0.01, 0.01]),
    ]
    m, d, cd = _setup(arm, q0, qd0, qdd0, obs)
    act = cd.active.numpy()
    assert np.all(act[:, :, 0] == 0) and np.all(cd.aabb_active.numpy()[:, :, 0] == 0)
    assert act[0, 3, 1] == 1 and act[0, 7, 2] == 1
    rows = cd.pair_index([0, 0], [3, 7], [1, 2])
    slicer = C.CollisionSlicer(m, d, cd, rows)
    for k in _k_samples(rng, 200):
        h, _ = slicer(k)
        assert np.all(h >= 0.0), h
    # the far obstacle: h < 0 everywhere, well beyond the margin
    far = C.CollisionSlicer(m, d, cd, cd.pair_index(np.arange(N_T).repeat(8), np.tile(np.arange(8), N_T), 0))
    assert far(np.zeros(7))[0].max() < -1.0


def test_no_obstacles_and_capacity(arm):
    q0 = np.array([0.0, 0.5, 0.0, 1.5, 0.0, 1.0, 0.0])
    m, d, cd = _setup(arm, q0, None, None, [])
    assert cd.n_o == 0 and len(C.active_rows(cd)) == 0
    h, J = C.CollisionSlicer(m, d, cd, C.active_rows(cd))(np.zeros(7))
    assert h.shape == (0,) and J.shape == (0, 7)
    assert np.all(h <= -C.MARGIN)
    # (center, size) pairs are accepted; the tray needs 30 rows, so 12 is too few
    obs = [(np.array([0.4, 0.0, 0.4]), np.array([0.05, 0.05, 0.05]))]
    cd = C.make_collision_data(m, d, obs, max_rows=12)
    with pytest.raises(C.CollisionCapacityError):
        C.build(m, d, cd)
    with pytest.raises(ValueError):
        C.make_collision_data(m, d, [(np.zeros(3), np.array([0.1, 0.0, 0.1]))])
