"""Smooth reference trajectories (q_d, qd_d, qdd_d) for the tracking controller."""

from __future__ import annotations

import numpy as np


class Quintic:
    """Rest-to-rest move q0 -> q1 in ``duration`` [s] with the quintic 10 s^3 - 15 s^4 + 6 s^5.

    Zero velocity and acceleration at both ends; holds q1 afterwards (and q0 before t = 0).
    Peak speed 1.875 |q1 - q0| / duration, peak acceleration 5.774 |q1 - q0| / duration^2.

    Args:
        q0, q1: (n,) start and end positions [rad]. duration: [s] (> 0).
    """

    def __init__(self, q0, q1, duration: float):
        if duration <= 0:
            raise ValueError(f"duration = {duration!r}: must be > 0")
        self.q0, self.q1 = np.asarray(q0, float), np.asarray(q1, float)
        self.duration = float(duration)

    def __call__(self, t: float):
        """(q_d [rad], qd_d [rad/s], qdd_d [rad/s^2]) at time t [s], each (n,)."""
        T = self.duration
        s = min(max(t / T, 0.0), 1.0)
        dq = self.q1 - self.q0
        p = s**3 * (10 - 15 * s + 6 * s * s)
        dp = 30 * s * s * (1 - s) ** 2 / T
        ddp = 60 * s * (1 - s) * (1 - 2 * s) / (T * T)
        return self.q0 + dq * p, dq * dp, dq * ddp
