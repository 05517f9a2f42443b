"""A sampling-based high-level planner for ARMTD: RRT-Connect in joint space, shortcutting, and a
path follower that hands ARMTD's receding-horizon planner one waypoint per iteration.

The path is only a guide (ARMTD certifies every plan it executes), but it is collision-free for the
cylinders by construction, conservatively:

* each configuration is checked with the octagonal prisms (two square prisms, one turned by pi/4) that
  contain ARMTD's cylinders (``geometry.config_checks(octagon=True)``) against the boxes grown by
  ``margin`` on every side, and the self-intersection pair with one prism grown by 2 ``margin``
  (``turns=4``: four turned prisms, a 16-gon, for starts and goals nearer the boxes); with the authors'
  volume (``cube``) exactly by ``geometry.cube_checks``, the cube grown by ``margin``;
* an edge q_a -> q_b (straight in joint space, shortest angle on the continuous joints) is checked at
  samples spaced so that no volume point moves more than 2 ``margin`` [m] between two samples: moving
  joint j by dq_j moves a point at most r_j |dq_j|, with r_j [m] a bound on the distance of every
  volume point beyond joint j from joint j's axis (``lever_arms``); so every intermediate configuration
  is within ``margin`` of a checked one.

RRT-Connect (Kuffner and LaValle, 2000): two trees, from the start and from the goal, grow in turn
toward uniform samples; after each extension the other tree is pulled greedily toward the new node, and
the search ends when they meet. Shortcutting: random pairs of points along the path are joined by a
straight edge where that edge is free. Everything is driven by one ``numpy`` generator of ``seed``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields

import numpy as np

from waitr_warp.errors import InputError
from waitr_warp.model.joint_space import wrap_diff

from .geometry import CLEARANCE, config_checks, cube_checks


@dataclass(frozen=True)
class RrtOptions:
    """Options of the RRT high-level planner (``waitr run ... --hlp rrt --hlp-options k=v,...``).

    seed: generator seed (>= 0); the path depends only on it and the scene.
    step: largest extension of a tree per step [rad], Euclidean over the planned joints.
    margin: clearance [m] of the prisms from the boxes (and of the self pair), see the module doc.
    max_samples: random samples before the search gives up.
    shortcut: shortcut attempts on the found path.
    lookahead: distance along the path [rad] (Euclidean, all joints) of the waypoint past the point
        of the path nearest the arm.
    planned: how many leading joints are sampled (6: the wrist roll, which only turns the wrist
        cylinder about its axis, moves linearly from its start to its goal value, as ARMTD plans 6).
    max_time: wall-time budget of the search [s] (0: none); past it the search gives up as after
        ``max_samples`` (no path: the trial follows the straight line).
    """

    seed: int = 0
    step: float = 0.3
    margin: float = CLEARANCE
    max_samples: int = 20000
    shortcut: int = 300
    lookahead: float = 0.6
    planned: int = 6
    max_time: float = 0.0

    _RANGES = {
        "seed": (0, 2**63 - 1),
        "step": (1e-3, math.pi),
        "margin": (0.0, 0.2),
        "max_samples": (1, 10**7),
        "shortcut": (0, 10**6),
        "lookahead": (1e-3, 10.0),
        "planned": (1, 64),
        "max_time": (0.0, 1e6),
    }

    @classmethod
    def parse(cls, text: str | None, src: str = "<cli>", field: str = "--hlp-options") -> "RrtOptions":
        """``key=value`` pairs separated by commas (``seed=3,step=0.2``); InputError on a bad key or value."""
        kw = {}
        names = {f.name: f.type for f in fields(cls)}
        for item in [s.strip() for s in (text or "").split(",") if s.strip()]:
            key, eq, val = (x.strip() for x in item.partition("="))
            if key not in names or not eq:
                raise InputError(src, field, item, f"expected key=value with key one of {', '.join(names)}")
            kw[key] = val
        return cls.from_dict(kw, src, field)

    @classmethod
    def from_dict(cls, d: dict, src: str = "<api>", field: str = "rrt") -> "RrtOptions":
        out = {}
        for f in fields(cls):
            if f.name not in d:
                continue
            v, integer = d[f.name], f.type in ("int", int)
            try:
                x = int(v) if integer and not isinstance(v, float) else float(v)
            except (TypeError, ValueError):
                raise InputError(src, f"{field}.{f.name}", v, f"expected {'an integer' if integer else 'a number'}") from None
            if isinstance(v, bool) or (integer and x != int(x)) or not math.isfinite(x):
                raise InputError(src, f"{field}.{f.name}", v, f"expected {'an integer' if integer else 'a finite number'}")
            lo, hi = cls._RANGES[f.name]
            if not lo <= x <= hi:
                raise InputError(src, f"{field}.{f.name}", v, f"must be in [{lo}, {hi}]")
            out[f.name] = int(x) if integer else x
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise InputError(
                src, field, sorted(unknown)[0], f"unknown option (known: {', '.join(f.name for f in fields(cls))})"
            )
        return cls(**out)


def lever_arms(arm, volumes, cube: float = 0.0) -> np.ndarray:
    """(n_q,) [m]: r_j >= the distance from joint j's axis of every point of the prisms moved by joint j
    (frames >= j), bounded by the link offsets along the chain plus the prism's farthest corner (plus the
    half diagonal sqrt(3) ``cube`` of the cube that sweeps each segment, for the cube volume)."""
    link = np.linalg.norm(np.asarray(arm.joint_p, float), axis=1)  # joint_p[j]: frame j-1 -> joint j [m]
    r = np.zeros(arm.n_q)
    for v in volumes:
        mid, G = v.prism()
        far = np.linalg.norm(mid) + np.linalg.norm(np.linalg.norm(G, axis=0)) + math.sqrt(3.0) * cube
        for j in range(v.frame + 1):
            r[j] = max(r[j], link[j + 1 : v.frame + 1].sum() + far)
    return r


class ConfigChecker:
    """Collision and self-intersection checks of configurations and straight edges (module doc).

    ``cube`` > 0 [m]: the volumes are the authors' (each segment of ``m``'s volumes swept by the
    axis-aligned cube of that half-side): configurations are checked exactly by
    ``geometry.cube_checks`` with the cube grown by ``margin`` (a point moved by at most ``margin`` in
    any norm stays inside the grown volume), obstacles and self pairs alike. Else the cylinders are
    bounded by ``turns`` turned prisms (``geometry.config_checks``: 2, the octagonal prism)."""

    def __init__(self, m, obstacles, margin: float, cube: float = 0.0, turns: int = 2):
        self.arm, self.vols, self.pairs = m.arm, m.volumes, m.pairs
        self.obstacles = [(np.asarray(c, float), np.asarray(s, float)) for c, s in obstacles]
        self.margin, self.cube, self.turns = float(margin), float(cube), int(turns)
        self.cont = ~np.isfinite(m.arm.lower)
        self.r = lever_arms(m.arm, m.volumes, self.cube)
        self.n_checks = 0

    def free(self, Q) -> np.ndarray:
        """(N,) bool: configurations Q (N, n_q) [rad] clear by ``margin``."""
        Q = np.atleast_2d(Q)
        self.n_checks += len(Q)
        if self.cube > 0:
            hit, selfx = cube_checks(self.arm, self.vols, self.pairs, Q, self.obstacles, self.cube + self.margin)
        else:
            hit, selfx = config_checks(self.arm, self.vols, self.pairs, Q, self.obstacles, self.margin, turns=self.turns)
        return ~(hit | selfx)

    def n_samples(self, d) -> int:
        """Samples on an edge of joint difference d (n_q,) [rad] so that points move <= 2 margin between them."""
        sweep = float(self.r @ np.abs(d))
        if self.margin <= 0.0:  # no clearance to rely on: a fixed fine spacing (5 mm of sweep), not conservative
            return max(int(math.ceil(sweep / 0.005)), 1)
        return max(int(math.ceil(sweep / (2.0 * self.margin))), 1)

    def edge_free(self, qa, qb, chunk: int = 64) -> bool:
        """True when the edge qa -> qb (shortest angles on continuous joints) is clear; qa itself is
        assumed checked. Samples are tested coarse-first so that blocked edges fail early."""
        d = wrap_diff(np.asarray(qb) - qa, self.cont)
        n = self.n_samples(d)
        order = _coarse_first(n)  # sample indices 1..n
        for i in range(0, n, chunk):
            t = order[i : i + chunk] / n
            if not self.free(qa + t[:, None] * d).all():
                return False
        return True


def _coarse_first(n: int) -> np.ndarray:
    """1..n in the order n, n/2, n/4, 3n/4, ... (bit-reversal-like), as floats."""
    out, seen, step = [n], {n}, n
    while step > 1:
        step = max(step // 2, 1)
        for k in range(step, n, step):
            if k not in seen:
                seen.add(k)
                out.append(k)
    return np.array(out, float)


class _Tree:
    def __init__(self, q0, cap):
        self.Q = np.empty((cap, q0.size))
        self.parent = np.empty(cap, np.int64)
        self.Q[0], self.parent[0], self.n = q0, -1, 1

    def nearest(self, q, dist) -> int:
        return int(np.argmin(dist(self.Q[: self.n], q)))

    def add(self, q, parent) -> int:
        if self.n == len(self.Q):
            self.Q = np.concatenate([self.Q, np.empty_like(self.Q)])
            self.parent = np.concatenate([self.parent, np.empty_like(self.parent)])
        self.Q[self.n], self.parent[self.n] = q, parent
        self.n += 1
        return self.n - 1

    def branch(self, i) -> list:
        out = []
        while i >= 0:
            out.append(self.Q[i].copy())
            i = self.parent[i]
        return out


class RrtPlanner:
    """RRT-Connect plus shortcutting from ``start`` to ``goal`` (n_q,) [rad] for model ``m``
    (waitr_warp.armtd.model.ArmtdModel) among box ``obstacles`` [(center, size)] [m]; ``cube`` > 0 [m]:
    the authors' cube-swept segments; ``turns``: the cylinders' bounding prisms (ConfigChecker)."""

    def __init__(self, m, obstacles, options: RrtOptions | None = None, cube: float = 0.0, turns: int = 2):
        self.opt = options or RrtOptions()
        self.check = ConfigChecker(m, obstacles, self.opt.margin, cube, turns)
        arm = m.arm
        self.cont = self.check.cont
        self.lo = np.where(np.isfinite(arm.lower), arm.lower, -math.pi)
        self.hi = np.where(np.isfinite(arm.upper), arm.upper, math.pi)
        self.n_q = arm.n_q
        self.planned = np.arange(min(self.opt.planned, arm.n_q))
        self.rest = np.arange(self.planned.size, arm.n_q)

    def _dist(self, Q, q):
        return np.linalg.norm(wrap_diff(Q - q, self.cont)[..., self.planned], axis=-1)

    def _hold(self, q, start):
        """q with the unplanned joints at their start values."""
        q = q.copy()
        q[self.rest] = start[self.rest]
        return q

    def _extend(self, tree, target, start):
        """One step of ``tree`` toward ``target``: (status, new index), status in trapped/advanced/reached.
        A blocked step is retried at a quarter of its length (helps in narrow passages)."""
        i = tree.nearest(target, self._dist)
        qn = tree.Q[i]
        d = wrap_diff(target - qn, self.cont)
        d[self.rest] = 0.0
        L = float(np.linalg.norm(d))
        for step in (self.opt.step, 0.25 * self.opt.step):
            reached = L <= step
            q = qn + (d if reached else d * (step / L))
            if self.check.edge_free(qn, q):  # its samples include q itself (t = 1, checked first)
                return ("reached" if reached else "advanced"), tree.add(q, i)
            if reached and L <= 0.25 * self.opt.step:
                break
        return "trapped", -1

    def plan(self, start, goal) -> dict:
        """Search, shortcut; returns {found, path (K, n_q) [rad] (continuous, unwrapped; None if not
        found), samples, timed_out (the search stopped at ``max_time``), checks, time_s, length_rad}.
        Raises InputError if start or goal is not clear."""
        t0 = time.perf_counter()
        start, goal = np.asarray(start, float), np.asarray(goal, float)
        for name, q in (("start", start), ("goal", goal)):
            if not self.check.free(q)[0]:
                raise InputError(
                    "<scene>",
                    name,
                    [round(float(x), 4) for x in q],
                    f"not clear of the obstacles/self-intersection by margin {self.opt.margin} m (RRT)",
                )
        rng = np.random.default_rng(self.opt.seed)
        # the unplanned joints (wrist roll) stay at their start values; a last edge turns them to the goal's
        g0 = self._hold(goal, start)
        if not (self.check.free(g0)[0] and self.check.edge_free(g0, goal)):
            raise InputError(
                "<scene>",
                "goal",
                [round(float(x), 4) for x in goal],
                "the unplanned joints cannot turn to their goal values here (RRT planned joints too few)",
            )
        A, B = _Tree(start, 1024), _Tree(g0, 1024)
        sA, sB = 0.0, 1.0
        path, k, timed_out = None, 0, False
        if self.check.edge_free(start, g0):
            path = [start, g0]
        while path is None and k < self.opt.max_samples:
            if self.opt.max_time > 0 and time.perf_counter() - t0 > self.opt.max_time:
                timed_out = True
                break
            k += 1
            x = self._hold(rng.uniform(self.lo, self.hi), start)
            st, ia = self._extend(A, x, start)
            if st != "trapped":
                qa = A.Q[ia]
                while True:  # connect: pull B toward the new node of A
                    st2, ib = self._extend(B, qa, start)
                    if st2 != "advanced":
                        break
                if st2 == "reached":
                    pa, pb = A.branch(ia)[::-1], B.branch(B.parent[ib])
                    path = pa + pb if sA == 0.0 else (pb[::-1] + pa[::-1])
                    break
            A, B, sA, sB = B, A, sB, sA
        found = path is not None
        if found:
            path = self._shortcut(self._unwrap(np.array(path)), rng)
            if np.abs(wrap_diff(goal - path[-1], self.cont)).max() > 1e-12:
                path = self._unwrap(np.concatenate([path, goal[None]]))
        return {
            "found": found,
            "path": path,
            "samples": k,
            "timed_out": timed_out,
            "checks": self.check.n_checks,
            "nodes": A.n + B.n,
            "time_s": time.perf_counter() - t0,
            "length_rad": float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if found else None,
        }

    def _unwrap(self, P):
        """Consecutive configurations joined by shortest angles (the edges that were checked)."""
        P = P.copy()
        for i in range(1, len(P)):
            P[i] = P[i - 1] + wrap_diff(P[i] - P[i - 1], self.cont)
        return P

    def _shortcut(self, P, rng):
        """Join random points a < b along the path (by arc length) by a straight edge where it is clear."""
        for _ in range(self.opt.shortcut):
            s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
            if len(P) < 3 or s[-1] <= 0:
                break
            a, b = np.sort(rng.uniform(0.0, s[-1], 2))
            ia, ib = np.searchsorted(s, a, "right") - 1, np.searchsorted(s, b, "right") - 1
            if ib <= ia:
                continue
            qa, qb = _at(P, s, a), _at(P, s, b)
            if self.check.free(qa)[0] and self.check.edge_free(qa, qb):  # the edge's samples include qb
                # the checked edge is the shortest-angle one: re-join (shifts later points by 2 pi k)
                P = self._unwrap(np.concatenate([P[: ia + 1], [qa, qb], P[ib + 1 :]]))
        keep = [0]  # drop repeated points
        for i in range(1, len(P)):
            if np.linalg.norm(P[i] - P[keep[-1]]) > 1e-9:
                keep.append(i)
        return P[keep]


def _at(P, s, x):
    """Point at arc length x on the polyline P (K, n) with cumulative lengths s (K,)."""
    i = min(max(int(np.searchsorted(s, x, "right")) - 1, 0), len(P) - 2)
    L = s[i + 1] - s[i]
    t = 0.0 if L <= 0 else (x - s[i]) / L
    return P[i] + t * (P[i + 1] - P[i])


class PathFollowerHLP:
    """Waypoints along a joint-space path: the point ``lookahead`` [rad] (arc length) past the path
    point nearest the arm; progress along the path never goes back."""

    def __init__(self, path, cont, lookahead: float):
        self.P = np.asarray(path, float)
        self.cont, self.la = cont, float(lookahead)
        self.s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.P, axis=0), axis=1))])
        self.prog = 0.0

    def _nearest(self, q) -> float:
        best, arg = np.inf, self.prog
        for i in range(len(self.P) - 1):
            if self.s[i + 1] < self.prog:
                continue
            a, b = self.P[i], self.P[i + 1]
            ab = b - a
            L2 = float(ab @ ab)
            qa = a + wrap_diff(q - a, self.cont)  # q unwrapped near the segment
            t = 0.0 if L2 <= 0 else float(np.clip((qa - a) @ ab / L2, 0.0, 1.0))
            x = self.s[i] + t * (self.s[i + 1] - self.s[i])
            if x < self.prog:
                continue
            dd = float(np.linalg.norm(qa - (a + t * ab)))
            if dd < best - 1e-12:
                best, arg = dd, x
            if x > self.prog + 2.0 * self.la and best < np.inf:
                break  # only look a little ahead of the progress
        return arg

    def waypoint(self, q):
        self.prog = max(self.prog, self._nearest(q))
        w = _at(self.P, self.s, min(self.prog + self.la, self.s[-1])) if len(self.P) > 1 else self.P[0]
        return q + wrap_diff(w - q, self.cont)
