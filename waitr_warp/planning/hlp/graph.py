"""GB-HLP: the shortest path on the level-tray roadmap pruned for a world's obstacles, its waypoints
and stall recovery (see :mod:`waitr_warp.planning.hlp` for the method and its guarantees).
"""

from __future__ import annotations

import math
import time

import numpy as np

from waitr_warp.model.joint_space import config_distance, continuous_mask, wrap_diff
from waitr_warp.planning.hlp.roadmap import (
    DEFAULT_MAX_TILT,
    adjacency,
    build_roadmap,
    dijkstra,
    edge_samples,
    sample_chunks,
    segment_counts,
)
from waitr_warp.planning.hlp.straight_line import HighLevelPlanner, default_step, straight_waypoint
from waitr_warp.scenes.geometry import arm_obstacle_distances
from waitr_warp.scenes.geometry_batch import batch_bodies, batch_tilt, bodies_clear, min_clearance, static_ok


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

    def __init__(
        self,
        world,
        n_nodes: int = 1000,
        seed: int = 0,
        max_tilt: float = DEFAULT_MAX_TILT,
        k_neighbors: int = 10,
        margin: float = 0.02,
        resolution: float = 0.05,
        lookahead: float | None = None,
        k_terminal: int = 20,
        floor_z: float | None = 0.0,
        lazy: bool = True,
        shortcut: bool = True,
        margins=None,
        stall_patience: int | None = None,
        progress_tol: float = 0.02,
        max_replans: int = 8,
        goal_shrink: float = 0.7,
    ):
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
        self._status = {}  # margin -> (node_ok (N,), edge status (E,)): 1 clear, 0 unknown, -1 not
        self._n_flag = {}  # margin -> edges whose swept box met an obstacle
        self._dead = np.zeros(len(rm.edges), bool)  # edges dropped by stall recovery
        self._index = rm.edge_index()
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
            "kind": "graph",
            "fallback": self.fallback,
            "fallback_reason": "start and goal not connected in the roadmap" if self.fallback else "",
            "n_nodes": len(rm.nodes),
            "nodes_kept": int(st[0].sum()),
            "edges_roadmap": int(len(rm.edges)),
            "edges_flagged": found["n_flag"],
            "edges_checked": self._n_checked,
            "edges_removed": int((st[1] == -1).sum()),
            "searches": found["searches"],
            "start_edges": found["n_term"][0],
            "goal_edges": found["n_term"][1],
            "direct_edge": found["direct"],
            "route_nodes": 0 if self.route is None else len(self.route),
            "path_vertices": 0 if self.path is None else len(self.path),
            "shortcuts": found["n_short"],
            "path_length": float(self._cum[-1]) if self.path is not None else math.nan,
            "straight_length": float(config_distance(world.q_start, world.q_goal, self.cont)),
            "margin": found["margin"],
            "margins": list(self.margins),
            "roadmap_build_s": rm.build_time,
            "roadmap_cached": t1 - t0 < 0.5 * rm.build_time,
            "search_s": t2 - t1 - found["shortcut_s"],
            "shortcut_s": found["shortcut_s"],
            "world_s": t3 - t1,
            "total_s": time.perf_counter() - t0,
            "lookahead": self.lookahead,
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
                node_ok[near] = bodies_clear(batch_bodies(self.arm, rm.nodes[near]), olo, ohi, margin)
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
            order = np.argsort(d, kind="stable")[: self.k_terminal]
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
        return {"route": route, "margin": margin, "n_flag": n_flag, "n_term": n_term, "direct": direct, "searches": searches}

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
        for s0, s1 in sample_chunks(rm.nseg[idx], chunk):
            sel = idx[s0:s1]
            S, owner = edge_samples(rm.nodes[rm.edges[sel, 0]], rm.delta[sel], rm.nseg[sel])
            ok = bodies_clear(batch_bodies(self.arm, S), self._olo, self._ohi, margin)
            status[sel] = np.where(np.bincount(owner, weights=~ok, minlength=len(sel)) == 0, 1, -1)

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
        allow = [(self._allow.get(a, (self._m, 0.0)), self._allow.get(b, (self._m, 0.0))) for a, b in zip(va, vb)]
        m = np.array([min(x[0], y[0]) for x, y in allow])
        t_end = np.array([max(x[1], y[1]) for x, y in allow])
        good = m > 0
        nseg = np.ones(T, int)
        nseg[good] = segment_counts(d[good], self.roadmap.rho, self.resolution, 1.0, cont_margin=False)
        nseg[good] = np.maximum(nseg[good], np.ceil(np.abs(d[good]) @ self.roadmap.rho / (2.0 * m[good])))
        l1 = np.abs(d).sum(1)
        tight = good & (t_end + 0.5 * l1 / nseg > self.max_tilt)
        nseg[tight] = np.maximum(nseg[tight], np.ceil(0.5 * l1[tight] / self.TERMINAL_TILT_SLACK))
        lim = np.maximum(self.max_tilt - 0.5 * l1 / nseg, t_end)
        todo = np.nonzero(good)[0]
        for s0, s1 in sample_chunks(nseg[todo], chunk):
            sel = todo[s0:s1]
            S, owner = edge_samples(qa[sel], d[sel], nseg[sel])
            b = batch_bodies(self.arm, S)
            tilt = np.arccos(np.clip(b.normal[:, 2], -1.0, 1.0))
            ok = (
                (tilt <= lim[sel][owner])
                & static_ok(self.arm, b, self.floor_z)
                & bodies_clear(b, self._olo, self._ohi, m[sel][owner])
            )
            out[sel] = np.bincount(owner, weights=~ok, minlength=len(sel)) == 0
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
        x = a + wrap_diff(q_now - a, self.cont)  # nearest copy of q_now per segment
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
            return straight_waypoint(q_now, q_goal, self.lookahead, self.cont)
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
            if nxt is None:  # the arm is on the last leg: the goal is the problem
                kind = "goal_region"
            else:
                rm = self.roadmap
                self._dead |= (rm.edges[:, 0] == nxt) | (rm.edges[:, 1] == nxt)
        if kind == "goal_region":
            target = self.goal_region_target(q_now, seed=len(self.replans))
        found = self._search(q_now, target)
        rec = {
            "call": self._calls,
            "kind": kind,
            "q": q_now.tolist(),
            "target": target.tolist(),
            "connected": found["route"] is not None,
            "margin": found["margin"],
        }
        if found["route"] is not None:
            self._set_path(found)
            self.fallback = False
            rec["path_length"] = float(self._cum[-1])
        else:  # keep the old path; try again after another stall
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
        ok &= (tilt <= max(self.max_tilt, tilt[0] + 1e-9)) & static_ok(arm, b, self.floor_z)
        clr = min_clearance(b, self._olo, self._ohi, cap)
        score = np.where(ok, np.minimum(clr, cap), -np.inf)
        best = np.flatnonzero(score >= score.max() - 1e-4)
        if not np.isfinite(score.max()):
            return g
        i = best[np.argmin(config_distance(q_now, Q[best], self.cont))]
        return Q[i]
