"""High-level planners (WAITR Sec. V-B.4): waypoints for the receding-horizon planner's cost.

Each planning iteration WAITR minimises ||q(t_p; k) - waypoint||^2 over the trajectory parameter k;
the waypoint comes from a high-level planner (HLP) given the current planned configuration. The
HLP need not be safe (WAITR's guarantees do not depend on it). Two planners, as in the paper:

* :class:`StraightLineHLP` (SL-HLP): a point on the straight joint-space line from q_now to the
  goal, ``step`` [rad] ahead, with no collision checking.
* :class:`GraphHLP` (GB-HLP): a roadmap of configurations with a level tray. The world-independent
  part (nodes levelled by damped Gauss-Newton on the wrist, edges between k nearest neighbours,
  tilt / floor / base checks along every edge) is built once per (arm, seed, options) and cached
  in memory (:func:`build_roadmap`); a world then only prunes the nodes and edges that meet its
  obstacles (cheap: swept bounding boxes per edge first, exact checks lazily for the edges a
  shortest path uses), connects its start and goal, runs Dijkstra and shortcuts the path. The
  waypoint is the path point ``lookahead`` [rad] of arc length beyond the path point nearest q_now.
  A disconnected graph falls back to the straight line (recorded in ``info``). The receding-horizon
  trials (WAITR, ARMOUR; ``run.GRAPH_RECEDING``) search at a clearance schedule (7, 5, 3.5, 2 cm:
  the first that connects) and recover from stalls (a detour around the route node ahead, or a
  target inside the goal region): the planner's reachable sets need 3-5 cm more than the arm's
  own clearance, and a path 2 cm from an obstacle leads it into certified plans that stop moving
  (docs/goals_gb_hlp.md). Edges pruned at a margin m >= the roadmap's margin m0 keep
  clearance > m - m0 >= 0 between their samples (the samples are at most 2 m0 of body motion apart).
  Typical (Gen3, 1000 nodes, 10-obstacle worlds of worlds.py): roadmap 2-5 s once per process,
  0.1-0.5 s per world; paths of 3-8 vertices, 5-12 rad (about 1.6 x the straight-line length, whose
  straight line usually collides or tilts the tray past 17 deg).

Continuous joints (infinite limits) wrap: differences are taken as the shortest angle, and every
waypoint is returned as q_now + (shortest difference), i.e. near q_now in unwrapped coordinates.

Edge checks are continuous, not only at the samples: an edge is sampled finely enough that no body
point moves more than 2 * margin between samples (a Lipschitz bound from the link lengths), so
"every sample clears the obstacles by more than margin" implies the whole straight motion clears
them; likewise the tilt at the samples is held below max_tilt minus half the largest rotation
between samples. (Edges to the start and goal, whose own clearance and tilt may already be at the
limits, use margin min(margin, clearance / 2) and the limit max(max_tilt, endpoint tilt + 0.5 deg).)
The floor and base checks are made at the samples only.

Everything is batched numpy (forward kinematics included; it agrees with Pinocchio to ~1e-15, see
tests/test_hlp.py) and deterministic for a seed.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field

import numpy as np

from waitr_warp.scenes.geometry import arm_obstacle_distances, point_box_distance, segment_box_distance
from waitr_warp.model.robot import ExtendedArm, load_robot

DEFAULT_MAX_TILT = math.radians(17.0)          # = worlds.DEFAULT_MAX_TILT (start/goal tilt bound)
DEFAULT_K_RANGE = (math.pi / 72,) * 7          # = scenario.PlannerSettings().k_range


def default_step(k_range=DEFAULT_K_RANGE, factor: float = 2.0) -> float:
    """``factor`` x the largest joint-space distance one plan can move: ||k_range||_2 [rad]."""
    return float(factor * np.linalg.norm(np.asarray(k_range, float)))


# --------------------------------------------------------------------------------------------------
# Wrapping


def continuous_mask(arm: ExtendedArm | None = None) -> np.ndarray:
    """(n_q,) True for joints without finite limits (they wrap)."""
    if arm is None:
        joints = load_robot().joints
        return np.array([not (math.isfinite(j.lower) and math.isfinite(j.upper)) for j in joints])
    return ~(np.isfinite(arm.lower) & np.isfinite(arm.upper))


def wrap_diff(d, cont) -> np.ndarray:
    """Joint differences ``d`` (..., n_q) with the continuous joints mapped to [-pi, pi)."""
    d = np.array(d, float, copy=True)
    d[..., cont] = np.mod(d[..., cont] + math.pi, 2.0 * math.pi) - math.pi
    return d


def config_distance(a, b, cont) -> np.ndarray:
    """Euclidean joint-space distance with shortest angles on the continuous joints."""
    return np.linalg.norm(wrap_diff(np.asarray(b, float) - np.asarray(a, float), cont), axis=-1)


# --------------------------------------------------------------------------------------------------
# Interface and SL-HLP


class HighLevelPlanner:
    """A source of waypoints: ``waypoint(q_now, q_goal)`` -> (n_q,) configuration [rad]."""

    info: dict

    def waypoint(self, q_now: np.ndarray, q_goal: np.ndarray) -> np.ndarray:
        raise NotImplementedError


def _straight(q_now, q_goal, step, cont) -> np.ndarray:
    q_now = np.asarray(q_now, float)
    d = wrap_diff(np.asarray(q_goal, float) - q_now, cont)
    n = float(np.linalg.norm(d))
    if n == 0.0:
        return q_now.copy()
    return q_now + min(step, n) * d / n


class StraightLineHLP(HighLevelPlanner):
    """SL-HLP: waypoint = q_now + min(step, |d|) d / |d|, d = q_goal - q_now (wrapped).

    Args:
        step: distance of the waypoint ahead of q_now [rad]; default 2 ||k_range|| of the default
            planner settings (about 0.23 rad: a bit more than one plan can move).
        arm: gives the continuous joints (default: the packaged Gen3); or ``continuous`` (n_q,) bool.
    """

    def __init__(self, step: float | None = None, arm: ExtendedArm | None = None, continuous=None):
        self.step = default_step() if step is None else float(step)
        if not self.step > 0:
            raise ValueError(f"step must be > 0, got {step}")
        self.cont = np.asarray(continuous, bool) if continuous is not None else continuous_mask(arm)
        self.info = {"kind": "straight_line", "step": self.step}

    def waypoint(self, q_now, q_goal) -> np.ndarray:
        return _straight(q_now, q_goal, self.step, self.cont)


# --------------------------------------------------------------------------------------------------
# Batched kinematics and exact clearance (same geometry as waitr_warp.scenes.geometry)

_UNIT = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
_E = np.array([(i, j) for i in range(8) for j in range(i + 1, 8) if np.sum(_UNIT[i] != _UNIT[j]) == 1])


def batch_link_frames(arm: ExtendedArm, Q) -> tuple[np.ndarray, np.ndarray]:
    """World poses of the link frames for many configurations.

    Args:
        Q: (N, n_q) [rad].
    Returns:
        R (N, n_q, 3, 3), p (N, n_q, 3) [m]; link j is moved by joint j + 1 (as geometry.link_poses).
    """
    Q = np.atleast_2d(np.asarray(Q, float))
    N, n = Q.shape
    Rs = np.empty((N, n, 3, 3))
    ps = np.empty((N, n, 3))
    R = np.broadcast_to(np.eye(3), (N, 3, 3))
    p = np.zeros((N, 3))
    c, s = np.cos(Q), np.sin(Q)
    for j in range(n):
        R2 = R.reshape(3 * N, 3)
        p = p + (R2 @ arm.joint_p[j]).reshape(N, 3)
        M = (R2 @ arm.joint_R[j]).reshape(N, 3, 3)
        R = np.empty((N, 3, 3))
        R[:, :, 0] = c[:, j, None] * M[:, :, 0] + s[:, j, None] * M[:, :, 1]
        R[:, :, 1] = -s[:, j, None] * M[:, :, 0] + c[:, j, None] * M[:, :, 1]
        R[:, :, 2] = M[:, :, 2]
        Rs[:, j], ps[:, j] = R, p
    return Rs, ps


@dataclass
class _Bodies:
    """Moving bodies at N configurations, rows as geometry.body_names (links, tray, object)."""

    cap_a: np.ndarray      # (N, n, 3)
    cap_b: np.ndarray      # (N, n, 3)
    cap_r: np.ndarray      # (n,)
    box_R: np.ndarray      # (N, 2, 3, 3) tray, object
    box_c: np.ndarray      # (N, 2, 3)
    box_half: np.ndarray   # (2, 3)
    z_axes: np.ndarray     # (N, n, 3) joint axes in the world

    @property
    def normal(self) -> np.ndarray:
        """(N, 3) contact normal."""
        return self.box_R[:, 1, :, 2]

    def spheres(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounding spheres: centres (N, n + 2, 3), radii (n + 2,)."""
        mid = 0.5 * (self.cap_a + self.cap_b)
        rc = 0.5 * np.linalg.norm(self.cap_b[0] - self.cap_a[0], axis=-1) + self.cap_r
        return (np.concatenate([mid, self.box_c], 1),
                np.concatenate([rc, np.linalg.norm(self.box_half, axis=-1)]))


def batch_bodies(arm: ExtendedArm, Q) -> _Bodies:
    R, p = batch_link_frames(arm, Q)
    caps = arm.robot.capsules
    A = np.stack([c.a for c in caps])
    B = np.stack([c.b for c in caps])
    N, n = p.shape[:2]
    AB = np.stack([A, B], -1)                                                  # (n, 3, 2)
    cap = np.stack([(R[:, k].reshape(3 * N, 3) @ AB[k]).reshape(N, 3, 2) for k in range(n)], 1)
    cap_a = cap[..., 0] + p
    cap_b = cap[..., 1] + p
    Rl, pl = R[:, -1], p[:, -1]
    Tt, Tc = arm.T_link_tray, arm.T_link_contact
    Rt = Rl @ Tt[:3, :3]
    ct = pl + Rl @ Tt[:3, 3] + Rt @ np.asarray(arm.tray.center, float)
    Ro = Rl @ Tc[:3, :3]
    half_o = 0.5 * np.asarray(arm.obj.size, float)
    co = pl + Rl @ Tc[:3, 3] + Ro @ np.array([0.0, 0.0, half_o[2]])
    return _Bodies(cap_a, cap_b, np.array([c.radius for c in caps]), np.stack([Rt, Ro], 1),
                   np.stack([ct, co], 1), np.stack([0.5 * np.asarray(arm.tray.size, float), half_o]),
                   R[:, :, :, 2])


def batch_tilt(arm: ExtendedArm, Q) -> np.ndarray:
    """(N,) angle between the contact normal and world up [rad] (geometry.contact_normal_tilt)."""
    R, _ = batch_link_frames(arm, Q)
    nz = (R[:, -1] @ arm.T_link_contact[:3, 2])[:, 2]
    return np.arccos(np.clip(nz, -1.0, 1.0))


def _obb_aabb_distance(R, c, half, lo, hi) -> np.ndarray:
    """Exact distances between oriented boxes and axis-aligned boxes, pairwise (P,) (as geometry)."""
    corners = c[:, None] + np.einsum("pij,pkj->pki", R, _UNIT[None] * half[:, None])
    d1 = segment_box_distance(corners[:, _E[:, 0]], corners[:, _E[:, 1]], lo[:, None], hi[:, None]).min(-1)
    bc, bh = 0.5 * (lo + hi), 0.5 * (hi - lo)
    local = np.einsum("pki,pij->pkj", bc[:, None] + _UNIT[None] * bh[:, None] - c[:, None], R)
    d2 = segment_box_distance(local[:, _E[:, 0]], local[:, _E[:, 1]], -half[:, None], half[:, None]).min(-1)
    return np.minimum(d1, d2)


def _pair_distances(b: _Bodies, iq, ib, lo, hi) -> np.ndarray:
    """Exact distance of body ib at configuration iq to the box [lo, hi] (all (P,)); rows as geometry."""
    n = b.cap_a.shape[1]
    out = np.empty(len(iq))
    cap = ib < n
    if np.any(cap):
        i, k = iq[cap], ib[cap]
        out[cap] = segment_box_distance(b.cap_a[i, k], b.cap_b[i, k], lo[cap], hi[cap]) - b.cap_r[k]
    box = ~cap
    if np.any(box):
        i, k = iq[box], ib[box] - n
        out[box] = _obb_aabb_distance(b.box_R[i, k], b.box_c[i, k], b.box_half[k], lo[box], hi[box])
    return out


def _clear(b: _Bodies, lo, hi, margin, rows=None) -> np.ndarray:
    """(N,) True where every body (or the listed rows) is farther than ``margin`` (scalar or (N,))
    from every box [lo, hi] (n_obs, 3): bounding spheres first, exact distances for the near pairs."""
    N = b.cap_a.shape[0]
    ok = np.ones(N, bool)
    if len(lo) == 0 or N == 0:
        return ok
    margin = np.broadcast_to(np.asarray(margin, float), (N,))
    cen, rad = b.spheres()
    if rows is not None:
        cen, rad = cen[:, rows], rad[rows]
    rows = np.arange(cen.shape[1]) if rows is None else np.asarray(rows)
    near = (point_box_distance(cen[:, :, None], lo[None, None], hi[None, None]) - rad[None, :, None]
            <= margin[:, None, None])
    iq, ir, io = np.nonzero(near)
    if len(iq):
        d = _pair_distances(b, iq, rows[ir], lo[io], hi[io])
        ok[iq[d <= margin[iq]]] = False
    return ok


def _min_clearance(b: _Bodies, lo, hi, cap: float) -> np.ndarray:
    """(N,) smallest exact distance [m] of any body to any box [lo, hi] (n_obs, 3), or ``cap`` when
    every body's bounding sphere stays farther than ``cap`` (no obstacles: cap)."""
    N = b.cap_a.shape[0]
    out = np.full(N, float(cap))
    if len(lo) == 0 or N == 0:
        return out
    cen, rad = b.spheres()
    near = point_box_distance(cen[:, :, None], lo[None, None], hi[None, None]) - rad[None, :, None] <= cap
    iq, ir, io = np.nonzero(near)
    if len(iq):
        d = _pair_distances(b, iq, ir, lo[io], hi[io])
        np.minimum.at(out, iq, d)
    return out


def _base_box(arm: ExtendedArm) -> tuple[np.ndarray, np.ndarray]:
    c = arm.robot.base_capsule
    return (np.minimum(c.a, c.b) - c.radius)[None], (np.maximum(c.a, c.b) + c.radius)[None]


def _static_ok(arm: ExtendedArm, b: _Bodies, floor_z) -> np.ndarray:
    """(N,) the world-independent checks of worlds.config_ok (bar tilt and rest): forearm onward,
    tray and object clear of the base capsule's box; everything from the elbow on above the floor."""
    n = arm.n_q
    lo, hi = _base_box(arm)
    ok = _clear(b, lo, hi, 0.0, rows=list(range(3, n + 2)))
    if floor_z is not None:
        zc = np.minimum(b.cap_a[:, 2:, 2], b.cap_b[:, 2:, 2]) - b.cap_r[2:]
        zb = b.box_c[:, :, 2] - np.einsum("nkj,kj->nk", np.abs(b.box_R[:, :, 2, :]), b.box_half)
        ok &= np.minimum(zc.min(1), zb.min(1)) >= floor_z
    return ok


def _reach_bounds(arm: ExtendedArm) -> np.ndarray:
    """(n_q,) rho_i: an upper bound on the distance of any moving body point from joint i's axis.

    Chain bound: |o_k - o_i| <= sum_{i < j <= k} |joint_p[j]| plus the extent of body k about its
    own frame origin (capsule end + radius; box corners for the tray and object)."""
    n = arm.n_q
    ext = np.array([max(np.linalg.norm(c.a), np.linalg.norm(c.b)) + c.radius for c in arm.robot.capsules])
    b = batch_bodies(arm, np.zeros((1, n)))
    R, p = batch_link_frames(arm, np.zeros((1, n)))
    Rl, pl = R[0, -1], p[0, -1]
    for k in range(2):
        corners = b.box_c[0, k] + (_UNIT * b.box_half[k]) @ b.box_R[0, k].T
        ext[-1] = max(ext[-1], np.linalg.norm((corners - pl) @ Rl, axis=1).max())
    step = np.linalg.norm(arm.joint_p[:n], axis=1)
    rho = np.empty(n)
    for i in range(n):
        rho[i] = max(step[i + 1:k + 1].sum() + ext[k] for k in range(i, n))
    return rho


# --------------------------------------------------------------------------------------------------
# Levelling (damped Gauss-Newton on the wrist joints, batched; cf. sim.configs.level_config)


def level_batch(arm: ExtendedArm, Q, joints=(4, 5, 6), iters: int = 40, tol: float = 1e-9):
    """Turn the listed joints of each row of Q until the contact normal points along +z.

    d n / d q_j = z_j x n (z_j: joint j's axis in the world). Returns (Q_levelled, tilt (N,))."""
    Q = np.array(np.atleast_2d(Q), float)
    idx = list(joints)
    lam = np.full(len(Q), 1e-3)
    ez = np.array([0.0, 0.0, 1.0])

    def eval_(X):
        R, _ = batch_link_frames(arm, X)
        nrm = R[:, -1] @ arm.T_link_contact[:3, 2]
        return nrm, R[:, :, :, 2]

    nrm, z = eval_(Q)
    r = nrm - ez
    for _ in range(iters):
        err = np.einsum("ni,ni->n", r, r)
        act = err > tol ** 2
        if not np.any(act):
            break
        J = np.cross(z[:, idx], nrm[:, None, :]).transpose(0, 2, 1)           # (N, 3, m)
        H = J.transpose(0, 2, 1) @ J
        g = np.einsum("nim,ni->nm", J, r)
        Hd = H + lam[:, None, None] * (np.eye(len(idx)) * np.diagonal(H, 0, 1, 2)[:, None, :]
                                        + 1e-9 * np.eye(len(idx)))
        step = -np.linalg.solve(Hd, g[..., None])[..., 0]
        Qn = Q.copy()
        Qn[:, idx] += np.where(act[:, None], step, 0.0)
        nn, zn = eval_(Qn)
        rn = nn - ez
        better = act & (np.einsum("ni,ni->n", rn, rn) < err)
        Q[better], nrm[better], z[better], r[better] = Qn[better], nn[better], zn[better], rn[better]
        lam = np.where(better, np.maximum(lam / 3, 1e-9), np.where(act, lam * 4, lam))
    return Q, np.arccos(np.clip(nrm[:, 2], -1.0, 1.0))


# --------------------------------------------------------------------------------------------------
# The world-independent roadmap


def _edge_samples(qa, d, nseg) -> tuple[np.ndarray, np.ndarray]:
    """Stack the samples q_a + (i / nseg) d, i = 0..nseg, of many edges; returns (S, n_q), owner (S,)."""
    owner = np.repeat(np.arange(len(nseg)), nseg + 1)
    start = np.concatenate([[0], np.cumsum(nseg + 1)[:-1]])
    t = (np.arange(len(owner)) - start[owner]) / nseg[owner]
    return qa[owner] + t[:, None] * d[owner], owner


def _nseg(d, rho, res, margin, cont_margin=True):
    length = np.linalg.norm(d, axis=-1)
    n = np.ceil(length / res)
    if cont_margin and margin > 0:
        n = np.maximum(n, np.ceil(np.abs(d) @ rho / (2.0 * margin)))
    return np.maximum(n, 1).astype(int)


@dataclass
class Roadmap:
    """Nodes with a level tray, and their k-nearest-neighbour edges that pass the world-independent
    checks (tilt along the edge, floor, base). Built by :func:`build_roadmap`.

    Attributes:
        nodes: (N, n_q) [rad], continuous joints in [-pi, pi). edges: (E, 2) node indices (a < b).
        delta: (E, n_q) wrapped difference nodes[b] - nodes[a]. length: (E,) [rad]. nseg: (E,)
            samples - 1 along each edge. node_lo/hi: (N, n_q + 2, 3) per-body bounding-sphere boxes at
            the nodes; edge_lo/hi: (E, n_q + 2, 3) per-body boxes over every sample of an edge [m].
        options: the build options; rho: (n_q,) reach bounds [m]; build_time [s]; stats: counts.
    """

    nodes: np.ndarray
    edges: np.ndarray
    delta: np.ndarray
    length: np.ndarray
    nseg: np.ndarray
    node_lo: np.ndarray
    node_hi: np.ndarray
    edge_lo: np.ndarray
    edge_hi: np.ndarray
    options: dict
    rho: np.ndarray
    cont: np.ndarray
    build_time: float = 0.0
    stats: dict = field(default_factory=dict)

    def edge_index(self) -> dict:
        """{(a, b): edge index} of the edges (a < b); built once per roadmap (roadmaps are cached)."""
        idx = self.__dict__.get("_edge_index")
        if idx is None:
            idx = self.__dict__["_edge_index"] = {(a, b): i for i, (a, b) in enumerate(self.edges.tolist())}
        return idx


_ROADMAPS: dict = {}


def _arm_key(arm: ExtendedArm) -> tuple:
    return (arm.robot.source, arm.tray, arm.obj, arm.joint_p.tobytes(), arm.joint_R.tobytes())


def build_roadmap(arm: ExtendedArm, n_nodes: int = 1000, seed: int = 0, max_tilt: float = DEFAULT_MAX_TILT,
                  k_neighbors: int = 10, margin: float = 0.02, resolution: float = 0.05,
                  floor_z: float | None = 0.0, chunk: int = 20000, cache: bool = True) -> Roadmap:
    """The world-independent roadmap (cached in memory per arm and options).

    Nodes: joints uniform within the limits (continuous ones in [-pi, pi)), the wrist joints 5-7
    then turned until the tray is level (tilt < 1e-6 rad); kept when within the limits and clear of
    the floor and base (as worlds.config_ok). Edges: each node to its ``k_neighbors`` nearest
    (wrapped distance), straight in joint space, sampled every ``resolution`` [rad] at least and
    finely enough that no body point moves more than 2 * margin between samples; an edge is kept
    when every sample passes the floor/base checks and has tilt <= max_tilt - (half the largest
    frame rotation between samples), so the tilt stays <= max_tilt along the whole edge.
    """
    key = (_arm_key(arm), int(n_nodes), int(seed), float(max_tilt), int(k_neighbors), float(margin),
           float(resolution), floor_z)
    if cache and key in _ROADMAPS:
        return _ROADMAPS[key]
    t0 = time.perf_counter()
    n = arm.n_q
    cont = continuous_mask(arm)
    lo = np.where(cont, -math.pi, arm.lower)
    hi = np.where(cont, math.pi, arm.upper)
    rng = np.random.default_rng([int(seed), 0x484C50])
    nodes, drawn = [], 0
    while sum(len(x) for x in nodes) < n_nodes:
        if drawn > 50 * n_nodes + 1000:
            raise RuntimeError(f"could not find {n_nodes} level, admissible nodes in {drawn} draws")
        G = rng.uniform(lo, hi, (max(64, int(1.5 * n_nodes)), n))
        drawn += len(G)
        Q, tilt = level_batch(arm, G)
        Q = wrap_diff(Q, cont) if cont.any() else Q                 # continuous joints to [-pi, pi)
        ok = (tilt < 1e-6) & np.all((Q >= lo - 1e-12) & (Q <= hi + 1e-12), axis=1)
        Q = Q[ok]
        Q = Q[_static_ok(arm, batch_bodies(arm, Q), floor_z)]
        nodes.append(Q)
    nodes = np.concatenate(nodes)[:n_nodes]
    cen, rad = batch_bodies(arm, nodes).spheres()
    node_lo, node_hi = cen - rad[:, None], cen + rad[:, None]

    # k nearest neighbours (wrapped), undirected, deterministic order
    D = np.stack([config_distance(nodes[i], nodes, cont) for i in range(len(nodes))])
    np.fill_diagonal(D, np.inf)
    k = min(k_neighbors, len(nodes) - 1)
    nn = np.argsort(D, axis=1, kind="stable")[:, :k]
    pairs = np.sort(np.stack([np.repeat(np.arange(len(nodes)), k), nn.ravel()], 1), axis=1)
    edges = np.unique(pairs, axis=0)
    delta = wrap_diff(nodes[edges[:, 1]] - nodes[edges[:, 0]], cont)
    rho = _reach_bounds(arm)
    nseg = _nseg(delta, rho, resolution, margin)
    tilt_slack = 0.5 * np.abs(delta).sum(1) / nseg                  # frame rotation bound / 2

    # all samples, in chunks of edges: tilt, floor/base, swept per-body boxes
    E = len(edges)
    edge_ok = np.ones(E, bool)
    edge_lo = np.empty((E, n + 2, 3))
    edge_hi = np.empty((E, n + 2, 3))
    e0 = 0
    n_samples = 0
    while e0 < E:
        e1 = e0
        cnt = 0
        while e1 < E and (cnt == 0 or cnt + nseg[e1] + 1 <= chunk):
            cnt += nseg[e1] + 1
            e1 += 1
        S, owner = _edge_samples(nodes[edges[e0:e1, 0]], delta[e0:e1], nseg[e0:e1])
        n_samples += len(S)
        b = batch_bodies(arm, S)
        tilt = np.arccos(np.clip(b.normal[:, 2], -1.0, 1.0))
        bad = (tilt > max_tilt - tilt_slack[e0:e1][owner]) | ~_static_ok(arm, b, floor_z)
        edge_ok[e0:e1] &= np.bincount(owner, weights=bad, minlength=e1 - e0) == 0
        c, r = b.spheres()
        starts = np.concatenate([[0], np.cumsum(nseg[e0:e1] + 1)[:-1]])
        edge_lo[e0:e1] = np.minimum.reduceat(c - r[:, None], starts, axis=0)
        edge_hi[e0:e1] = np.maximum.reduceat(c + r[:, None], starts, axis=0)
        e0 = e1
    keep = edge_ok
    rm = Roadmap(nodes=nodes, edges=edges[keep], delta=delta[keep], length=np.linalg.norm(delta[keep], axis=1),
                 nseg=nseg[keep], node_lo=node_lo, node_hi=node_hi, edge_lo=edge_lo[keep],
                 edge_hi=edge_hi[keep],
                 options=dict(n_nodes=n_nodes, seed=seed, max_tilt=max_tilt, k_neighbors=k_neighbors,
                              margin=margin, resolution=resolution, floor_z=floor_z),
                 rho=rho, cont=cont)
    rm.build_time = time.perf_counter() - t0
    rm.stats = {"draws": drawn, "edges_candidate": int(E), "edges_kept": int(keep.sum()),
                "samples": int(n_samples)}
    if cache:
        _ROADMAPS[key] = rm
    return rm


# --------------------------------------------------------------------------------------------------
# Graph search


def dijkstra(n: int, edges, weights, source: int, target: int, alive=None, adj=None) -> list[int] | None:
    """Shortest path (node list) from source to target on an undirected graph, None if unreachable.

    Args:
        n: node count. edges: (E, 2) node pairs; weights: (E,) lengths. alive: optional (E,) bools,
            the edges to use (the others are skipped: the same path as a search on the alive edges
            alone, their order kept). adj: :func:`adjacency` of (n, edges, weights), reused across
            searches (then edges and weights are not read).
    """
    if adj is None:
        adj = adjacency(n, edges, weights)
    ok = [True] * len(adj.edges) if alive is None else list(alive)
    dist = [math.inf] * n
    prev = [-1] * n
    dist[source] = 0.0
    heap = [(0.0, source)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        if u == target:
            break
        for v, w, e in adj[u]:
            if not ok[e]:
                continue
            nd = d + w
            if nd < dist[v]:
                dist[v], prev[v] = nd, u
                heapq.heappush(heap, (nd, v))
    if not math.isfinite(dist[target]):
        return None
    path = [target]
    while path[-1] != source:
        path.append(prev[path[-1]])
    return path[::-1]


class _Adjacency(list):
    """Per node, the (neighbour, weight, edge index) of its edges in edge order; ``edges``: (E, 2)."""

    edges: np.ndarray


def adjacency(n: int, edges, weights) -> _Adjacency:
    """The adjacency lists of the undirected graph (edges (E, 2), weights (E,)) for :func:`dijkstra`."""
    adj = _Adjacency([] for _ in range(n))
    adj.edges = np.asarray(edges).reshape(-1, 2)
    for e, ((a, b), w) in enumerate(zip(adj.edges.tolist(), np.asarray(weights, float).tolist())):
        adj[a].append((b, w, e))
        adj[b].append((a, w, e))
    return adj


def _boxes_overlap(lo, hi, olo, ohi, margin) -> np.ndarray:
    """(..., n_obs) True where the boxes [lo, hi] (..., 3) come within margin of obstacle boxes."""
    return np.all((lo[..., None, :] <= ohi + margin) & (hi[..., None, :] >= olo - margin), axis=-1)


class GraphHLP(HighLevelPlanner):
    """GB-HLP: shortest path on a level-tray roadmap pruned for the world's obstacles.

    Per world: roadmap nodes within ``margin`` of an obstacle are removed (exact clearance for the
    nodes whose bounding spheres come near one); an edge whose swept bounding box stays clear of
    every obstacle is kept at once, the others ("flagged") are checked at every sample, either all
    of them (``lazy=False``) or only those that a shortest path uses (``lazy=True``, Lazy-PRM: search,
    check the path's unchecked edges, drop the colliding ones, search again; the same path as full
    pruning at a fraction of the cost). The start and goal are joined to their ``k_terminal``
    nearest kept nodes (and to each other) by checked straight edges; Dijkstra gives the path,
    which ``shortcut`` then shortens greedily (a vertex is skipped when the straight motion past
    it passes the same checks).

    Clearance schedule: with ``margins`` (descending, [m]) the search is run at each margin in turn
    and the first that connects start and goal gives the path; the planner's reachable sets need a
    few centimetres more than the arm's own clearance (they hold the tracking error and the whole
    k box), so a path that keeps 5 cm is one the planner can follow where a 2 cm one stalls.

    Stall recovery (``stall_patience`` iterations, None: off): :meth:`waypoint` watches the
    remaining path length (arc length left plus the distance to the path). When it has not
    shrunk by ``progress_tol`` [rad] for ``stall_patience`` calls, the arm is stuck (certified
    plans that no longer move it: the obstacle the path passes is closer than the reachable sets
    allow, or a plan cannot turn past it). Near the goal (every joint within 3 goal tolerances)
    the target becomes the configuration of the goal region (every joint within ``goal_shrink``
    goal tolerances of the goal, tray tilt no more than the goal's) farthest from the obstacles;
    elsewhere the path edges ahead of the arm are dropped and the path is searched again from
    q_now. At most ``max_replans`` times per trial; each is recorded in ``replans``.

    Args:
        world: a scenario.World (arm, obstacles, q_start, q_goal, planner.k_range, goal_tolerance).
        n_nodes, seed, max_tilt [rad], k_neighbors, margin [m], resolution [rad], floor_z [m]:
            roadmap options (see :func:`build_roadmap`; the roadmap is cached per arm and options);
            ``margin`` is also the smallest clearance of the schedule.
        margins: clearance schedule [m] (None: ``(margin,)``); every entry >= margin.
        lookahead: arc length of the waypoint beyond the path point nearest q_now [rad]; default
            2 ||k_range|| of the world's planner settings.
        k_terminal: roadmap nodes tried as neighbours of the start and of the goal.
    Attributes:
        path: (m, n_q) path from q_start to q_goal (continuous joints unwrapped along it), or None
            when start and goal are not connected (then ``fallback`` is True and waypoints come from
            the straight line, step = lookahead).
        info: record of the build (nodes/edges kept, path length, margin used, fallback, timings [s]).
        replans: one dict per stall recovery (iteration, kind, q, margin, path length).
    Guarantees on the path (edge checks are continuous, see the module docstring): every body
    clears every obstacle along it; clearance > margin at the samples, tilt <= max_tilt (within
    0.5 deg of max(max_tilt, tilt at start/goal) on motions that leave the start or reach the goal).
    """

    TERMINAL_TILT_SLACK = math.radians(0.5)

    def __init__(self, world, n_nodes: int = 1000, seed: int = 0, max_tilt: float = DEFAULT_MAX_TILT,
                 k_neighbors: int = 10, margin: float = 0.02, resolution: float = 0.05,
                 lookahead: float | None = None, k_terminal: int = 20, floor_z: float | None = 0.0,
                 lazy: bool = True, shortcut: bool = True, margins=None, stall_patience: int | None = None,
                 progress_tol: float = 0.02, max_replans: int = 8, goal_shrink: float = 0.7):
        t0 = time.perf_counter()
        arm = world.arm
        self.arm = arm
        self.cont = continuous_mask(arm)
        self.max_tilt, self.margin, self.resolution, self.floor_z = max_tilt, margin, resolution, floor_z
        self.margins = tuple(sorted({float(m) for m in ((margin,) if margins is None else margins)}, reverse=True))
        if not self.margins or self.margins[-1] < margin or not margin > 0:
            raise ValueError(f"margins must be >= margin = {margin} > 0, got {margins}")
        if stall_patience is not None and not (int(stall_patience) == stall_patience and stall_patience >= 1):
            raise ValueError(f"stall_patience must be None or an integer >= 1, got {stall_patience}")
        if not 0 < goal_shrink <= 1:
            raise ValueError(f"goal_shrink must be in (0, 1], got {goal_shrink}")
        self.stall_patience, self.progress_tol, self.max_replans = stall_patience, progress_tol, max_replans
        self.goal_shrink = goal_shrink
        self.goal_tolerance = float(getattr(world.planner, "goal_tolerance", math.pi / 30))
        self.lookahead = default_step(world.planner.k_range) if lookahead is None else float(lookahead)
        self.k_terminal, self.lazy, self.shortcut = k_terminal, lazy, shortcut
        rm = build_roadmap(arm, n_nodes, seed, max_tilt, k_neighbors, margin, resolution, floor_z)
        self.roadmap = rm
        t1 = time.perf_counter()
        self._obstacles = list(world.obstacles)
        olo = np.array([o.lo for o in world.obstacles]).reshape(-1, 3)
        ohi = np.array([o.hi for o in world.obstacles]).reshape(-1, 3)
        self._olo, self._ohi = olo, ohi
        self._n_checked = 0
        self._status = {}                     # margin -> (node_ok (N,), edge status (E,)): 1 clear, 0 unknown, -1 not
        self._n_flag = {}                     # margin -> edges whose swept box met an obstacle
        self._dead = np.zeros(len(rm.edges), bool)  # edges dropped by stall recovery
        self._index = rm.edge_index()
        self._adj = None
        self.q_goal = np.asarray(world.q_goal, float)
        self.replans: list[dict] = []
        self._calls = 0
        self._best, self._since = math.inf, 0

        found = self._search(np.asarray(world.q_start, float), self.q_goal)
        t2 = time.perf_counter()
        self.route = found["route"]
        self._set_path(found)
        t3 = time.perf_counter()
        self.fallback = self.path is None
        st = self._status[found["margin"]]
        self.info = {
            "kind": "graph", "fallback": self.fallback,
            "fallback_reason": "start and goal not connected in the roadmap" if self.fallback else "",
            "n_nodes": len(rm.nodes), "nodes_kept": int(st[0].sum()), "edges_roadmap": int(len(rm.edges)),
            "edges_flagged": found["n_flag"], "edges_checked": self._n_checked,
            "edges_removed": int((st[1] == -1).sum()), "searches": found["searches"],
            "start_edges": found["n_term"][0], "goal_edges": found["n_term"][1], "direct_edge": found["direct"],
            "route_nodes": 0 if self.route is None else len(self.route),
            "path_vertices": 0 if self.path is None else len(self.path), "shortcuts": found["n_short"],
            "path_length": float(self._cum[-1]) if self.path is not None else math.nan,
            "straight_length": float(config_distance(world.q_start, world.q_goal, self.cont)),
            "margin": found["margin"], "margins": list(self.margins),
            "roadmap_build_s": rm.build_time, "roadmap_cached": t1 - t0 < 0.5 * rm.build_time,
            "search_s": t2 - t1 - found["shortcut_s"], "shortcut_s": found["shortcut_s"], "world_s": t3 - t1,
            "total_s": time.perf_counter() - t0, "lookahead": self.lookahead,
        }

    # ----------------------------------------------------------------------------------------------
    # search

    def _prune(self, margin: float):
        """(node_ok (N,), edge status (E,)) of the roadmap at ``margin`` (cached; lazily refined)."""
        if margin in self._status:
            return self._status[margin]
        rm, olo, ohi = self.roadmap, self._olo, self._ohi
        N = len(rm.nodes)
        # nodes: bounding-sphere boxes first, exact clearance for the few that come close
        node_ok = np.ones(N, bool)
        if len(olo):
            near = np.nonzero(_boxes_overlap(rm.node_lo, rm.node_hi, olo, ohi, margin).any((1, 2)))[0]
            if len(near):
                node_ok[near] = _clear(batch_bodies(self.arm, rm.nodes[near]), olo, ohi, margin)
        # edges: 1 known clear, 0 unknown (swept box meets an obstacle), -1 collides or dead node
        status = np.where(node_ok[rm.edges[:, 0]] & node_ok[rm.edges[:, 1]], 1, -1)
        if len(olo):
            flag = (status == 1) & _boxes_overlap(rm.edge_lo, rm.edge_hi, olo, ohi, margin).any((1, 2))
            status[flag] = 0
        self._n_flag[margin] = int((status == 0).sum())
        if not self.lazy:
            self._check_roadmap_edges(np.nonzero(status == 0)[0], status, margin)
        self._status[margin] = (node_ok, status)
        return node_ok, status

    def _search(self, q_from, q_to) -> dict:
        """The shortest checked route from q_from (vertex N) to q_to (N + 1) at the first margin of
        the schedule that connects them, shortcut. Returns a dict (route or None, margin, stats)."""
        out = None
        for margin in self.margins:
            out = self._search_at(q_from, q_to, margin)
            if out["route"] is not None:
                break
        t = time.perf_counter()
        out["n_short"] = 0
        if out["route"] is not None and self.shortcut:
            out["route_short"], out["n_short"] = self._shortcut(out["route"])
        else:
            out["route_short"] = out["route"]
        out["shortcut_s"] = time.perf_counter() - t
        return out

    def _search_at(self, q_from, q_to, margin: float) -> dict:
        rm, arm = self.roadmap, self.arm
        N = len(rm.nodes)
        self._m = margin
        node_ok, status = self._prune(margin)
        n_flag = self._n_flag[margin]
        # start (index N) and goal (N + 1): their own margin and tilt allowance
        self._allow = {}
        for v, q in ((N, q_from), (N + 1, q_to)):
            clr = float(arm_obstacle_distances(arm, q, self._obstacles).min()) if len(self._olo) else math.inf
            self._allow[v] = (min(margin, 0.5 * clr), float(batch_tilt(arm, q[None])[0]))
        self._ends = (q_from, q_to)
        term_edges, term_w, n_term = [], [], [0, 0]
        cand = np.nonzero(node_ok)[0]
        for t, v in enumerate((N, N + 1)):
            if not len(cand):
                break
            d = config_distance(self._q(v), rm.nodes[cand], self.cont)
            order = np.argsort(d, kind="stable")[:self.k_terminal]
            nb = cand[order]
            ok = self._check_motions([v] * len(nb), nb.tolist())
            n_term[t] = int(ok.sum())
            term_edges += [(v, int(u)) for u in nb[ok]]
            term_w += list(d[order][ok])
        direct = bool(self._check_motions([N], [N + 1])[0])
        if direct:
            term_edges.append((N, N + 1))
            term_w.append(float(config_distance(q_from, q_to, self.cont)))
        term_edges = np.array(term_edges, int).reshape(-1, 2)
        term_w = np.array(term_w, float)

        # search (lazy: check the unknown edges of each candidate path, repeat); one adjacency of
        # roadmap + terminal edges; each search skips the dead roadmap edges
        adj = adjacency(N + 2, np.concatenate([rm.edges, term_edges]), np.concatenate([rm.length, term_w]))
        term_alive = [True] * len(term_edges)
        searches = 0
        while True:
            alive = ((status >= 0) & ~self._dead).tolist() + term_alive
            route = dijkstra(N + 2, None, None, N, N + 1, alive=alive, adj=adj)
            searches += 1
            if route is None:
                break
            on = [self._index[(min(a, b), max(a, b))] for a, b in zip(route[:-1], route[1:]) if a < N and b < N]
            unknown = np.array([e for e in on if status[e] == 0], int)
            if not len(unknown):
                break
            self._check_roadmap_edges(unknown, status, margin)
        return {"route": route, "margin": margin, "n_flag": n_flag, "n_term": n_term, "direct": direct,
                "searches": searches}

    def _q(self, v):
        N = len(self.roadmap.nodes)
        return self._ends[0] if v == N else self._ends[1] if v == N + 1 else self.roadmap.nodes[v]

    def _set_path(self, found: dict):
        """Path (continuous joints unwrapped along it) and its arc lengths from a search result."""
        route = found["route_short"]
        self.path = None
        self.path_vertices = None
        if route is None:
            return
        self._m = found["margin"]
        pts = [self._ends[0]]
        for v in route[1:]:
            pts.append(pts[-1] + wrap_diff(self._q(v) - pts[-1], self.cont))
        self.path = np.array(pts)
        self.path_vertices = list(route)
        self._route_full = found["route"]
        self._seg = np.linalg.norm(np.diff(self.path, axis=0), axis=1)
        self._cum = np.concatenate([[0.0], np.cumsum(self._seg)])
        self._best, self._since = math.inf, 0

    # ----------------------------------------------------------------------------------------------
    # checks

    def _check_roadmap_edges(self, idx, status, margin: float | None = None, chunk: int = 40000):
        """Clearance (> margin) of roadmap edges ``idx`` at every sample (tilt/floor/base were checked at build)."""
        rm = self.roadmap
        margin = rm.options["margin"] if margin is None else margin
        idx = np.asarray(idx, int)
        self._n_checked += len(idx)
        s0 = 0
        while s0 < len(idx):
            s1, cnt = s0, 0
            while s1 < len(idx) and (cnt == 0 or cnt + rm.nseg[idx[s1]] + 1 <= chunk):
                cnt += rm.nseg[idx[s1]] + 1
                s1 += 1
            sel = idx[s0:s1]
            S, owner = _edge_samples(rm.nodes[rm.edges[sel, 0]], rm.delta[sel], rm.nseg[sel])
            ok = _clear(batch_bodies(self.arm, S), self._olo, self._ohi, margin)
            status[sel] = np.where(np.bincount(owner, weights=~ok, minlength=len(sel)) == 0, 1, -1)
            s0 = s1

    def _check_motions(self, va, vb, chunk: int = 40000) -> np.ndarray:
        """Straight motions between vertices (roadmap nodes, or start/goal ids N, N + 1), checked
        continuously: clearance (margin: the smaller allowance of the two ends), tilt (limit
        max(max_tilt - slack, endpoint tilts)), floor and base. Returns ok (T,)."""
        T = len(va)
        out = np.zeros(T, bool)
        if T == 0:
            return out
        qa = np.array([self._q(v) for v in va])
        d = wrap_diff(np.array([self._q(v) for v in vb]) - qa, self.cont)
        allow = [(self._allow.get(a, (self._m, 0.0)), self._allow.get(b, (self._m, 0.0)))
                 for a, b in zip(va, vb)]
        m = np.array([min(x[0], y[0]) for x, y in allow])
        t_end = np.array([max(x[1], y[1]) for x, y in allow])
        good = m > 0
        nseg = np.ones(T, int)
        nseg[good] = _nseg(d[good], self.roadmap.rho, self.resolution, 1.0, cont_margin=False)
        nseg[good] = np.maximum(nseg[good], np.ceil(np.abs(d[good]) @ self.roadmap.rho / (2.0 * m[good])))
        l1 = np.abs(d).sum(1)
        tight = good & (t_end + 0.5 * l1 / nseg > self.max_tilt)
        nseg[tight] = np.maximum(nseg[tight], np.ceil(0.5 * l1[tight] / self.TERMINAL_TILT_SLACK))
        lim = np.maximum(self.max_tilt - 0.5 * l1 / nseg, t_end)
        todo = np.nonzero(good)[0]
        s0 = 0
        while s0 < len(todo):
            s1, cnt = s0, 0
            while s1 < len(todo) and (cnt == 0 or cnt + nseg[todo[s1]] + 1 <= chunk):
                cnt += nseg[todo[s1]] + 1
                s1 += 1
            sel = todo[s0:s1]
            S, owner = _edge_samples(qa[sel], d[sel], nseg[sel])
            b = batch_bodies(self.arm, S)
            tilt = np.arccos(np.clip(b.normal[:, 2], -1.0, 1.0))
            ok = ((tilt <= lim[sel][owner]) & _static_ok(self.arm, b, self.floor_z)
                  & _clear(b, self._olo, self._ohi, m[sel][owner]))
            out[sel] = np.bincount(owner, weights=~ok, minlength=len(sel)) == 0
            s0 = s1
        return out

    def _shortcut(self, route):
        """Greedy: from each kept vertex jump to the farthest later vertex reachable by a checked
        straight motion. Returns (new route, number of vertices skipped)."""
        out, i = [route[0]], 0
        while i < len(route) - 1:
            later = list(range(len(route) - 1, i + 1, -1))
            ok = self._check_motions([route[i]] * len(later), [route[j] for j in later]) if later else []
            j = next((j for j, g in zip(later, ok) if g), i + 1)
            out.append(route[j])
            i = j
        return out, len(route) - len(out)

    # ----------------------------------------------------------------------------------------------
    # waypoints

    def project(self, q_now) -> tuple[float, float]:
        """(arc length [rad] of the path point nearest q_now, its distance [rad])."""
        q_now = np.asarray(q_now, float)
        P = self.path
        a, d = P[:-1], np.diff(P, axis=0)
        x = a + wrap_diff(q_now - a, self.cont)                       # nearest copy of q_now per segment
        L2 = np.einsum("ij,ij->i", d, d)
        t = np.clip(np.einsum("ij,ij->i", x - a, d) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
        dist = np.linalg.norm(x - a - t[:, None] * d, axis=1)
        i = int(np.argmin(dist))
        return float(self._cum[i] + t[i] * self._seg[i]), float(dist[i])

    def point_at(self, s: float) -> np.ndarray:
        """Path point at arc length s (clipped to [0, path length])."""
        s = min(max(s, 0.0), self._cum[-1])
        i = int(np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self._seg) - 1))
        t = 0.0 if self._seg[i] == 0 else (s - self._cum[i]) / self._seg[i]
        return self.path[i] + min(t, 1.0) * (self.path[i + 1] - self.path[i])

    def waypoint(self, q_now, q_goal) -> np.ndarray:
        q_now = np.asarray(q_now, float)
        self._calls += 1
        if self.stall_patience is not None:
            self._watch(q_now)
        if self.path is None or len(self.path) < 2:
            return _straight(q_now, q_goal, self.lookahead, self.cont)
        s, _ = self.project(q_now)
        w = self.point_at(s + self.lookahead)
        return q_now + wrap_diff(w - q_now, self.cont)

    # ----------------------------------------------------------------------------------------------
    # stall recovery

    def remaining(self, q_now) -> float:
        """Arc length [rad] left to the path's end from the point nearest q_now, plus its distance
        (without a path: the wrapped distance to the goal)."""
        if self.path is None:
            return float(config_distance(q_now, self.q_goal, self.cont))
        s, d = self.project(q_now)
        return float(self._cum[-1] - s + d)

    def _watch(self, q_now):
        """Count the calls without progress; recover (see the class docstring) after stall_patience."""
        rem = self.remaining(q_now)
        if rem < self._best - self.progress_tol:
            self._best, self._since = rem, 0
            return
        self._since += 1
        if self._since < self.stall_patience or len(self.replans) >= self.max_replans:
            return
        near = np.abs(wrap_diff(self.q_goal - q_now, self.cont)).max() <= 3.0 * self.goal_tolerance
        kind = "goal_region" if near else "detour"
        target = self.q_goal
        if self.path is not None and not near:
            nxt = self._next_route_node(q_now)
            if nxt is None:                              # the arm is on the last leg: the goal is the problem
                kind = "goal_region"
            else:
                rm = self.roadmap
                self._dead |= (rm.edges[:, 0] == nxt) | (rm.edges[:, 1] == nxt)
        if kind == "goal_region":
            target = self.goal_region_target(q_now, seed=len(self.replans))
        found = self._search(q_now, target)
        rec = {"call": self._calls, "kind": kind, "q": q_now.tolist(), "target": target.tolist(),
               "connected": found["route"] is not None, "margin": found["margin"]}
        if found["route"] is not None:
            self._set_path(found)
            self.fallback = False
            rec["path_length"] = float(self._cum[-1])
        else:                                            # keep the old path; try again after another stall
            self._best, self._since = rem, 0
        self.replans.append(rec)
        self.info["replans"] = len(self.replans)

    def _next_route_node(self, q_now):
        """The roadmap node of the full route the arm heads for: the one after the route node
        nearest q_now (None when that is the goal, or no route node is left)."""
        N = len(self.roadmap.nodes)
        route = self._route_full
        Q = np.array([self._q(v) for v in route])
        j = int(np.argmin(config_distance(q_now, Q, self.cont)))
        nxt = route[j + 1] if j + 1 < len(route) else N + 1
        return int(nxt) if nxt < N else None

    def goal_region_target(self, q_now, n: int = 512, seed: int = 0, cap: float = 0.1) -> np.ndarray:
        """A configuration of the goal region (every joint within goal_shrink * goal_tolerance of
        the goal, within the joint limits, tray tilt <= max(max_tilt, the goal's), floor and base
        clear) with the largest obstacle clearance (capped at ``cap`` [m]; ties: nearest q_now),
        expressed near q_now. The goal itself when no sample qualifies."""
        arm = self.arm
        g = np.asarray(q_now, float) + wrap_diff(self.q_goal - q_now, self.cont)
        a = self.goal_shrink * self.goal_tolerance
        rng = np.random.default_rng([int(seed), 0x474F414C])
        Q = np.concatenate([g[None], g + rng.uniform(-a, a, (n, arm.n_q))])
        lo, hi = np.where(self.cont, -np.inf, arm.lower), np.where(self.cont, np.inf, arm.upper)
        ok = np.all((Q >= lo) & (Q <= hi), axis=1)
        b = batch_bodies(arm, Q)
        tilt = np.arccos(np.clip(b.normal[:, 2], -1.0, 1.0))
        ok &= (tilt <= max(self.max_tilt, tilt[0] + 1e-9)) & _static_ok(arm, b, self.floor_z)
        clr = _min_clearance(b, self._olo, self._ohi, cap)
        score = np.where(ok, np.minimum(clr, cap), -np.inf)
        best = np.flatnonzero(score >= score.max() - 1e-4)
        if not np.isfinite(score.max()):
            return g
        i = best[np.argmin(config_distance(q_now, Q[best], self.cont))]
        return Q[i]


def make_hlp(world, **options) -> HighLevelPlanner:
    """The HLP named by ``world.planner.hlp`` ("straight_line" or "graph"), options passed on."""
    kind = world.planner.hlp
    if kind == "straight_line":
        options.setdefault("step", default_step(world.planner.k_range))
        return StraightLineHLP(arm=world.arm, **options)
    if kind == "graph":
        return GraphHLP(world, **options)
    raise ValueError(f"unknown high-level planner {kind!r} (expected straight_line or graph)")
