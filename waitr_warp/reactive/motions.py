"""The paper's test motions (Sec. VI-A): quintic straight lines of the object along +Y.

Test motion 1: 0.6 m in 1 s; test motion 2: 0.6 m in 0.85 s. Zero boundary velocity and acceleration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

SQRT3 = np.sqrt(3.0)


def quintic(t: float, T: float, x0, x1):
    """Rest-to-rest quintic from x0 to x1 in T [s] at time t in [0, T]: (x, xd, xdd) (scalars or arrays)."""
    tau = min(max(t / T, 0.0), 1.0)
    s = tau**3 * (10 - 15 * tau + 6 * tau * tau)
    sd = 30 * tau * tau * (1 - tau) ** 2 / T
    sdd = 60 * tau * (1 - tau) * (1 - 2 * tau) / (T * T)
    d = np.asarray(x1, float) - np.asarray(x0, float)
    out = (np.asarray(x0, float) + s * d, sd * d, sdd * d)
    return tuple(float(v) if np.ndim(v) == 0 else v for v in out)


@dataclass(frozen=True)
class TestMotion:
    """A straight-line object motion.

    Attributes:
        name: "1" or "2". distance [m], duration [s], direction: (3,) unit vector (world).
        start: (3,) object COM start position [m] in the robot base frame (not given in the paper;
            chosen in the iiwa's workspace, tray level, 0.6 m in front of the base axis).
        settle: time simulated after the motion ends [s].
    """

    name: str
    distance: float
    duration: float
    direction: tuple = (0.0, 1.0, 0.0)
    start: tuple = (0.6, -0.3, 0.75)
    settle: float = 0.4

    @property
    def peak_acceleration(self) -> float:
        """|xdd| max of the quintic: 10 sqrt(3) / 3 * D / T^2 [m/s^2], at t = T (1/2 -+ sqrt(3)/6)."""
        return 10 * SQRT3 / 3 * self.distance / self.duration**2

    @property
    def peak_times(self) -> tuple[float, float]:
        return (self.duration * (0.5 - SQRT3 / 6), self.duration * (0.5 + SQRT3 / 6))

    def position(self, t: float):
        """Desired object COM (p (3,), v (3,), a (3,)) at time t [s]."""
        u = np.asarray(self.direction, float)
        p0 = np.asarray(self.start, float)
        s, sd, sdd = quintic(t, self.duration, 0.0, self.distance)
        return p0 + s * u, sd * u, sdd * u


MOTIONS = {"1": TestMotion("1", 0.6, 1.0), "2": TestMotion("2", 0.6, 0.85)}


def level_rotation() -> np.ndarray:
    """Object/tray frame at the start: z up (tray level), x along -X of the base (as at q = 0)."""
    return np.diag([-1.0, -1.0, 1.0])


SEED = np.array([0.0, 0.8, 0.0, -1.3, 0.0, -0.9, 0.0])


def start_configuration(model, motion: TestMotion, seed=SEED, iters: int = 200) -> np.ndarray:
    """Joint configuration (n,) [rad] putting the object COM at ``motion.start`` with the tray level.

    Damped least squares on the 6-D task error from ``seed`` (an elbow-up posture).
    """
    pm = model.pin_model
    pd = pm.createData()
    target = pin.SE3(level_rotation(), np.asarray(motion.start, float))
    q = np.asarray(seed, float).copy()
    for _ in range(iters):
        pin.forwardKinematics(pm, pd, q)
        pin.updateFramePlacements(pm, pd)
        T = pd.oMf[model.frame_task]
        err = np.concatenate([target.translation - T.translation, pin.log3(target.rotation @ T.rotation.T)])
        if np.linalg.norm(err) < 1e-12:
            break
        pin.computeJointJacobians(pm, pd, q)
        J = pin.getFrameJacobian(pm, pd, model.frame_task, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        q = q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(6), err)
    return q
