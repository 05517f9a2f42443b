"""Slip test rig: a level plate driven kinematically along x/y/z carrying the free object.

Used to check MuJoCo's friction model against Coulomb's law (slip onset at |a| = mu g for every
planar direction) with the same contact settings as the arm world (:func:`waitr_warp.mjcf.slip_rig_mjcf`).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..mjcf import RigSpec, slip_rig_mjcf
from ..objects import ObjectSpec, TraySpec


@dataclass(frozen=True)
class RigResult:
    """Outcome of one rig run.

    Attributes:
        t: (n,) times [s]. slip: (n,) planar object displacement relative to the plate [m].
        tilt: (n,) object tilt [rad]. gap: (n,) height of the object's body origin above the plate
            surface [m] (negative = penetration).
    """

    t: np.ndarray
    slip: np.ndarray
    tilt: np.ndarray
    gap: np.ndarray

    @property
    def max_slip(self) -> float:
        return float(self.slip.max())


class SlipRig:
    """The plate + object model; :meth:`run` drives the plate at a constant acceleration.

    Args:
        obj: the object (mu, size, mass); tray: plate size; timestep [s]; gravity [m/s^2].
    """

    def __init__(self, obj: ObjectSpec = ObjectSpec(), tray: TraySpec = TraySpec(), timestep: float = 0.001,
                 gravity: float = 9.81, rig: RigSpec = RigSpec()):
        self.obj, self.gravity, self.rig = obj, gravity, rig
        tray = TraySpec(size=(rig.plate_size, rig.plate_size, tray.size[2]))
        self.model = mujoco.MjModel.from_xml_string(slip_rig_mjcf(obj, tray, timestep, gravity, rig))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._plate = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"rig_{a}")] for a in "xyz"]
        self._pv = [m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"rig_{a}")] for a in "xyz"]
        self._oq = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object_free")]

    def run(self, accel, duration: float = 0.5, settle: float = 0.2) -> RigResult:
        """Hold the plate still for ``settle`` s, then accelerate it at ``accel`` (3,) [m/s^2] from rest.

        The plate is heavy and its actuating force includes the object's share, so it follows the
        prescribed acceleration while the object sticks (and to within m_obj / m_plate while it slides).
        (Overwriting the plate state with the exact parabola each step would shift it by a h^2 / 2 per
        step relative to MuJoCo's semi-implicit Euler update: a fake creep of a h / 2 [m/s].)
        Slip is measured from the object's position at the end of the settling phase.
        """
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        a = np.asarray(accel, float)
        mass = self.rig.tray_mass + self.obj.mass
        h = m.opt.timestep
        n_settle, n_run = int(round(settle / h)), int(round(duration / h))
        ts, slips, tilts, gaps = [], [], [], []
        rel0 = None
        for k in range(n_settle + n_run):
            t = max(0.0, (k - n_settle) * h)
            acc = a if k >= n_settle else np.zeros(3)
            d.qfrc_applied[self._pv] = mass * (acc + [0.0, 0.0, self.gravity])
            mujoco.mj_step(m, d)
            rel = d.qpos[self._oq:self._oq + 3] - d.qpos[self._plate] - [0.0, 0.0, self.rig.height]
            if k == n_settle - 1 or (n_settle == 0 and k == 0):
                rel0 = rel.copy()
            if k >= n_settle:
                qw = d.qpos[self._oq + 3:self._oq + 7]
                zz = 1.0 - 2.0 * (qw[1] ** 2 + qw[2] ** 2)  # R[2, 2] of the object
                ts.append((k - n_settle + 1) * h)
                slips.append(float(np.linalg.norm((rel - rel0)[:2])))
                tilts.append(float(np.arccos(np.clip(zz, -1, 1))))
                gaps.append(float(rel[2]))
        return RigResult(np.array(ts), np.array(slips), np.array(tilts), np.array(gaps))

    def slips(self, ratio: float, direction_deg: float, duration: float = 0.5, threshold: float = 0.002) -> bool:
        """True when planar acceleration ``ratio * mu * g`` along ``direction_deg`` moves the object
        more than ``threshold`` [m] relative to the plate within ``duration`` [s]."""
        th = np.radians(direction_deg)
        a = ratio * self.obj.mu * self.gravity * np.array([np.cos(th), np.sin(th), 0.0])
        return self.run(a, duration).max_slip > threshold

    def onset_ratio(self, direction_deg: float, lo: float = 0.8, hi: float = 1.2, iters: int = 8,
                    duration: float = 0.5, threshold: float = 0.002) -> float:
        """Bisection for the smallest a / (mu g) that slips (see :meth:`slips`); resolution (hi-lo)/2^iters."""
        if self.slips(lo, direction_deg, duration, threshold) or not self.slips(hi, direction_deg, duration, threshold):
            raise RuntimeError(f"onset not bracketed in [{lo}, {hi}] at {direction_deg} deg")
        for _ in range(iters):
            mid = 0.5 * (lo + hi)
            if self.slips(mid, direction_deg, duration, threshold):
                hi = mid
            else:
                lo = mid
        return 0.5 * (lo + hi)
