"""The high-level planner interface and the straight-line HLP (SL-HLP, WAITR Sec. V-B.4).

SL-HLP: a point on the straight joint-space line from q_now to the goal, ``step`` [rad] ahead, with no
collision checking; continuous joints wrap (the shortest angle, :func:`~waitr_warp.model.joint_space.wrap_diff`).
"""

from __future__ import annotations

import numpy as np

from waitr_warp.model.joint_space import continuous_mask, wrap_diff
from waitr_warp.model.robot import ExtendedArm
from waitr_warp.options import K_RANGE

DEFAULT_K_RANGE = (K_RANGE,) * 7  # = scenario.PlannerSettings().k_range


def default_step(k_range=DEFAULT_K_RANGE, factor: float = 2.0) -> float:
    """``factor`` x the largest joint-space distance one plan can move: ||k_range||_2 [rad]."""
    return float(factor * np.linalg.norm(np.asarray(k_range, float)))


class HighLevelPlanner:
    """A source of waypoints: ``waypoint(q_now, q_goal)`` -> (n_q,) configuration [rad]."""

    info: dict

    def waypoint(self, q_now: np.ndarray, q_goal: np.ndarray) -> np.ndarray:
        raise NotImplementedError


def straight_waypoint(q_now, q_goal, step, cont) -> np.ndarray:
    """q_now + min(step, |d|) d / |d|, d = q_goal - q_now with the continuous joints (``cont``) wrapped."""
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
        self.info = {"kind": "sl", "step": self.step}

    def waypoint(self, q_now, q_goal) -> np.ndarray:
        return straight_waypoint(q_now, q_goal, self.step, self.cont)
