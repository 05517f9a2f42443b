"""Joint-space arithmetic with continuous joints (no position limits: their angles wrap).

One convention everywhere (planners, trials, the tracking-bound kernel, ``kernels/robust.py``): a
difference on a continuous joint is the shortest angle, in [-pi, pi) (numpy's floor modulo, so an
error of exactly +-pi reads -pi; only its magnitude enters the tracking checks).
"""

from __future__ import annotations

import math

import numpy as np


def continuous_mask(arm=None) -> np.ndarray:
    """(n_q,) True for the joints without finite limits (they wrap); ``arm``: an ExtendedArm
    (default: the packaged robot)."""
    if arm is None:
        from waitr_warp.model.robot import load_robot

        return np.array([j.continuous for j in load_robot().joints])
    return ~(np.isfinite(arm.lower) & np.isfinite(arm.upper))


def wrap_diff(d, cont) -> np.ndarray:
    """Joint differences ``d`` (..., n_q) with the continuous joints (mask ``cont`` (n_q,)) mapped to
    [-pi, pi); a copy."""
    d = np.array(d, float, copy=True)
    d[..., cont] = np.mod(d[..., cont] + math.pi, 2.0 * math.pi) - math.pi
    return d


def config_distance(a, b, cont) -> np.ndarray:
    """Euclidean joint-space distance with shortest angles on the continuous joints."""
    return np.linalg.norm(wrap_diff(np.asarray(b, float) - np.asarray(a, float), cont), axis=-1)
