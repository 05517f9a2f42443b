"""The graph HLP's world-independent roadmap: level-tray nodes, k-nearest-neighbour edges checked for
tilt, floor and base along their samples (built once per arm and options, cached in memory), and
Dijkstra on it (see :mod:`waitr_warp.planning.hlp` for the whole method).
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field

import numpy as np

from waitr_warp.model.joint_space import config_distance, continuous_mask, wrap_diff
from waitr_warp.model.robot import ExtendedArm
from waitr_warp.options import MAX_TILT_DEG
from waitr_warp.scenes.geometry_batch import batch_bodies, batch_link_frames, reach_bounds, static_ok

DEFAULT_MAX_TILT = math.radians(MAX_TILT_DEG)  # = worlds.DEFAULT_MAX_TILT (start/goal tilt bound)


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
        act = err > tol**2
        if not np.any(act):
            break
        J = np.cross(z[:, idx], nrm[:, None, :]).transpose(0, 2, 1)  # (N, 3, m)
        H = J.transpose(0, 2, 1) @ J
        g = np.einsum("nim,ni->nm", J, r)
        Hd = H + lam[:, None, None] * (np.eye(len(idx)) * np.diagonal(H, 0, 1, 2)[:, None, :] + 1e-9 * np.eye(len(idx)))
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


def edge_samples(qa, d, nseg) -> tuple[np.ndarray, np.ndarray]:
    """Stack the samples q_a + (i / nseg) d, i = 0..nseg, of many edges; returns (S, n_q), owner (S,)."""
    owner = np.repeat(np.arange(len(nseg)), nseg + 1)
    start = np.concatenate([[0], np.cumsum(nseg + 1)[:-1]])
    t = (np.arange(len(owner)) - start[owner]) / nseg[owner]
    return qa[owner] + t[:, None] * d[owner], owner


def sample_chunks(nseg, chunk: int):
    """Consecutive (start, stop) index ranges of edges whose nseg + 1 samples sum to at most ``chunk``
    each (at least one edge per range)."""
    i0 = 0
    while i0 < len(nseg):
        i1, cnt = i0, 0
        while i1 < len(nseg) and (cnt == 0 or cnt + nseg[i1] + 1 <= chunk):
            cnt += nseg[i1] + 1
            i1 += 1
        yield i0, i1
        i0 = i1


def segment_counts(d, rho, res, margin, cont_margin=True):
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


def build_roadmap(
    arm: ExtendedArm,
    n_nodes: int = 1000,
    seed: int = 0,
    max_tilt: float = DEFAULT_MAX_TILT,
    k_neighbors: int = 10,
    margin: float = 0.02,
    resolution: float = 0.05,
    floor_z: float | None = 0.0,
    chunk: int = 20000,
    cache: bool = True,
) -> Roadmap:
    """The world-independent roadmap (cached in memory per arm and options).

    Nodes: joints uniform within the limits (continuous ones in [-pi, pi)), the wrist joints 5-7
    then turned until the tray is level (tilt < 1e-6 rad); kept when within the limits and clear of
    the floor and base (as the world generator's start/goal test). Edges: each node to its ``k_neighbors`` nearest
    (wrapped distance), straight in joint space, sampled every ``resolution`` [rad] at least and
    finely enough that no body point moves more than 2 * margin between samples; an edge is kept
    when every sample passes the floor/base checks and has tilt <= max_tilt - (half the largest
    frame rotation between samples), so the tilt stays <= max_tilt along the whole edge.
    """
    key = (_arm_key(arm), int(n_nodes), int(seed), float(max_tilt), int(k_neighbors), float(margin), float(resolution), floor_z)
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
        Q = wrap_diff(Q, cont) if cont.any() else Q  # continuous joints to [-pi, pi)
        ok = (tilt < 1e-6) & np.all((Q >= lo - 1e-12) & (Q <= hi + 1e-12), axis=1)
        Q = Q[ok]
        Q = Q[static_ok(arm, batch_bodies(arm, Q), floor_z)]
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
    rho = reach_bounds(arm)
    nseg = segment_counts(delta, rho, resolution, margin)
    tilt_slack = 0.5 * np.abs(delta).sum(1) / nseg  # frame rotation bound / 2

    # all samples, in chunks of edges: tilt, floor/base, swept per-body boxes
    E = len(edges)
    edge_ok = np.ones(E, bool)
    edge_lo = np.empty((E, n + 2, 3))
    edge_hi = np.empty((E, n + 2, 3))
    n_samples = 0
    for e0, e1 in sample_chunks(nseg, chunk):
        S, owner = edge_samples(nodes[edges[e0:e1, 0]], delta[e0:e1], nseg[e0:e1])
        n_samples += len(S)
        b = batch_bodies(arm, S)
        tilt = np.arccos(np.clip(b.normal[:, 2], -1.0, 1.0))
        bad = (tilt > max_tilt - tilt_slack[e0:e1][owner]) | ~static_ok(arm, b, floor_z)
        edge_ok[e0:e1] &= np.bincount(owner, weights=bad, minlength=e1 - e0) == 0
        c, r = b.spheres()
        starts = np.concatenate([[0], np.cumsum(nseg[e0:e1] + 1)[:-1]])
        edge_lo[e0:e1] = np.minimum.reduceat(c - r[:, None], starts, axis=0)
        edge_hi[e0:e1] = np.maximum.reduceat(c + r[:, None], starts, axis=0)
    keep = edge_ok
    rm = Roadmap(
        nodes=nodes,
        edges=edges[keep],
        delta=delta[keep],
        length=np.linalg.norm(delta[keep], axis=1),
        nseg=nseg[keep],
        node_lo=node_lo,
        node_hi=node_hi,
        edge_lo=edge_lo[keep],
        edge_hi=edge_hi[keep],
        options=dict(
            n_nodes=n_nodes,
            seed=seed,
            max_tilt=max_tilt,
            k_neighbors=k_neighbors,
            margin=margin,
            resolution=resolution,
            floor_z=floor_z,
        ),
        rho=rho,
        cont=cont,
    )
    rm.build_time = time.perf_counter() - t0
    rm.stats = {"draws": drawn, "edges_candidate": int(E), "edges_kept": int(keep.sum()), "samples": int(n_samples)}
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
