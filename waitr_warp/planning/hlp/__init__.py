"""High-level planners (WAITR Sec. V-B.4): waypoints for the receding-horizon planner's cost.

Each planning iteration WAITR minimises ||q(t_p; k) - waypoint||^2 over the trajectory parameter k;
the waypoint comes from a high-level planner (HLP) given the current planned configuration. The
HLP need not be safe (WAITR's guarantees do not depend on it). Two planners, as in the paper:

* :class:`StraightLineHLP` (SL-HLP): a point on the straight joint-space line from q_now to the
  goal, ``step`` [rad] ahead, with no collision checking.
* :class:`GraphHLP` (GB-HLP): a roadmap of configurations with a level tray, built once per (arm, seed,
  options) and cached (:func:`build_roadmap`); a world prunes the nodes and edges that meet its
  obstacles, connects start and goal, runs Dijkstra and shortcuts the path; the waypoint is the path
  point ``lookahead`` [rad] of arc length beyond the point nearest q_now (a disconnected graph falls
  back to the straight line). The receding-horizon trials add a clearance schedule and stall
  recovery (:data:`GRAPH_RECEDING`; docs/goals_gb_hlp.md). Typical (Gen3, 1000 nodes, 10-obstacle
  worlds of worlds.py): roadmap 2-5 s once per process, 0.1-0.5 s per world; paths of 3-8 vertices,
  5-12 rad (about 1.6 x the straight-line length, whose straight line usually collides or tilts the
  tray past 17 deg).

Continuous joints (infinite limits) wrap: differences are taken as the shortest angle, and every
waypoint is returned as q_now + (shortest difference), i.e. near q_now in unwrapped coordinates.

Edge checks are continuous, not only at the samples: an edge is sampled finely enough that no body
point moves more than 2 * margin between samples (a Lipschitz bound from the link lengths), so
"every sample clears the obstacles by more than margin" implies the whole straight motion clears
them; likewise the tilt at the samples is held below max_tilt minus half the largest rotation
between samples. (Edges to the start and goal, whose own clearance and tilt may already be at the
limits, use margin min(margin, clearance / 2) and the limit max(max_tilt, endpoint tilt + 0.5 deg).)
Edges pruned at a margin m >= the roadmap's margin m0 keep clearance > m - m0 >= 0 between their samples
(the samples are at most 2 m0 of body motion apart). The floor and base checks are made at the samples only.

Everything is batched numpy (forward kinematics included, :mod:`waitr_warp.scenes.geometry_batch`; it
agrees with Pinocchio to ~1e-15, see tests/test_hlp.py) and deterministic for a seed.

Modules: :mod:`.straight_line` (the interface, SL-HLP), :mod:`.roadmap` (the world-independent roadmap,
Dijkstra), :mod:`.graph` (GB-HLP); :func:`make_hlp` builds the one a trial names.
"""

from __future__ import annotations

from waitr_warp.model.joint_space import config_distance, continuous_mask, wrap_diff
from waitr_warp.planning.hlp.graph import GraphHLP
from waitr_warp.planning.hlp.roadmap import DEFAULT_MAX_TILT, Roadmap, adjacency, build_roadmap, dijkstra, level_batch
from waitr_warp.planning.hlp.straight_line import DEFAULT_K_RANGE, HighLevelPlanner, StraightLineHLP, default_step

__all__ = [
    "DEFAULT_K_RANGE",
    "DEFAULT_MAX_TILT",
    "GRAPH_RECEDING",
    "GraphHLP",
    "HighLevelPlanner",
    "Roadmap",
    "StraightLineHLP",
    "adjacency",
    "build_roadmap",
    "config_distance",
    "continuous_mask",
    "default_step",
    "dijkstra",
    "level_batch",
    "make_hlp",
    "wrap_diff",
]

GRAPH_RECEDING = {"margins": (0.07, 0.05, 0.035, 0.02), "stall_patience": 10}
"""GraphHLP options of the receding-horizon trials (WAITR, ARMOUR): a clearance schedule the
reachable sets can follow, and stall recovery (see :class:`GraphHLP`)."""


def make_hlp(kind: str, world, receding: bool = False) -> HighLevelPlanner:
    """The trial's HLP: "sl" (:class:`StraightLineHLP`, default step) or "graph" (:class:`GraphHLP` of
    ``world``); ``receding`` (the WAITR/ARMOUR trials) adds :data:`GRAPH_RECEDING`."""
    if kind == "sl":
        return StraightLineHLP()
    if kind == "graph":
        return GraphHLP(world, **(GRAPH_RECEDING if receding else {}))
    raise ValueError(f"unknown high-level planner {kind!r} (sl or graph)")
