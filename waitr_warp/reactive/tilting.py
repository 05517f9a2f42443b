"""The adaptive tilting function (paper Sec. IV, eq. 10) and the tilt trajectory built from it (Sec. V).

Sign convention (the paper's): for a tray accelerating at ``a`` along +Y, eq. (10)
``theta = atan((mu g - a) / (g + mu a))`` is the rotation about the world X axis at which static
friction is exactly saturated; theta < 0 (the tray normal leaning towards +Y) once a > mu g. For
a <= mu g no tilt is needed, so the lean commanded is ``min(0, theta)`` (mirrored for deceleration).
"""

from __future__ import annotations

import numpy as np

from .motions import quintic


def tilt_angle(mu: float, a, g: float = 9.81):
    """Eq. (10): theta = atan((mu g - a) / (g + mu a)) [rad] for acceleration a [m/s^2] (scalar or array)."""
    a = np.asarray(a, float)
    return np.arctan((mu * g - a) / (g + mu * a))


def lean_angle(mu: float, a: float, g: float = 9.81) -> float:
    """Signed lean about k = u x z (u: motion direction) needed for a signed acceleration ``a`` along u.

    Negative (normal towards +u) while accelerating beyond mu g, positive while braking beyond it,
    zero when friction alone holds the object: ``-sign(a) max(0, -theta(|a|))`` [rad].
    """
    th = float(tilt_angle(mu, abs(a), g))
    return float(-np.sign(a) * max(0.0, -th))


class TiltProfile:
    """Tilt angle phi(t) about a fixed horizontal axis, planned from the motion's extreme accelerations.

    Knots: phi = 0 at t = 0, lean(a_max) at the time of peak acceleration, lean(a_min) at the time of
    peak deceleration, 0 at the motion's end; quintic segments with zero rate and acceleration at
    every knot (the single-axis case of quaternion-polynomial orientation planning).

    Args:
        times: (4,) knot times [s], increasing. angles: (4,) knot angles [rad].
    """

    def __init__(self, times, angles):
        self.times = np.asarray(times, float)
        self.angles = np.asarray(angles, float)

    @classmethod
    def from_motion(
        cls, mu: float, t_peak_acc: float, a_max: float, t_peak_dec: float, a_min: float, duration: float, g: float = 9.81
    ) -> "TiltProfile":
        return cls([0.0, t_peak_acc, t_peak_dec, duration], [0.0, lean_angle(mu, a_max, g), lean_angle(mu, a_min, g), 0.0])

    def __call__(self, t: float) -> tuple[float, float, float]:
        """(phi [rad], phi_dot [rad/s], phi_ddot [rad/s^2]) at time t [s]; held constant outside the knots."""
        ts, ph = self.times, self.angles
        if t <= ts[0]:
            return float(ph[0]), 0.0, 0.0
        if t >= ts[-1]:
            return float(ph[-1]), 0.0, 0.0
        i = int(np.searchsorted(ts, t, side="right") - 1)
        return quintic(t - ts[i], ts[i + 1] - ts[i], ph[i], ph[i + 1])
