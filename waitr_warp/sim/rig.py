"""Slip test rig: a level plate driven kinematically along x/y/z carrying the free object.

Used to check MuJoCo's friction model against Coulomb's law (slip onset at |a| = mu g for every
planar direction) with the same contact settings as the arm world (:func:`waitr_warp.model.mjcf.slip_rig_mjcf`).
A static tilted tray is the same plate held still under tilted gravity (:meth:`SlipRig.hold_tilted`
on MuJoCo C, :func:`hold_tilted_warp` on MuJoCo-Warp, several tilts batched); :meth:`RigResult.reports`
feeds a run to :class:`waitr_warp.sim.monitor.TrialMonitor`.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from waitr_warp.model.mjcf import RigSpec, slip_rig_mjcf
from waitr_warp.model.objects import ObjectSpec, TraySpec


@dataclass(frozen=True)
class RigResult:
    """Outcome of one rig run.

    Attributes:
        t: (n,) times [s]. slip: (n,) planar object displacement relative to the plate [m].
        tilt: (n,) object tilt [rad]. gap: (n,) height of the object's body origin above the plate
            surface [m] (negative = penetration). rel: (n, 3) object body origin relative to the plate
            surface centre, plate frame [m] (None where not recorded).
    """

    t: np.ndarray
    slip: np.ndarray
    tilt: np.ndarray
    gap: np.ndarray
    rel: np.ndarray | None = None

    @property
    def max_slip(self) -> float:
        return float(self.slip.max())

    def reports(self) -> list:
        """The run as :class:`~waitr_warp.sim.world.StepReport` s (time, rel, slip, tilt, gap)."""
        from .world import StepReport

        return [
            StepReport(time=float(t), rel=r, slip=float(s), tilt=float(a), gap=float(g))
            for t, r, s, a, g in zip(self.t, self.rel, self.slip, self.tilt, self.gap)
        ]


def tilted_gravity(tilt: float, gravity: float = 9.81) -> np.ndarray:
    """(3,) gravity [m/s^2] in the frame of a plate tilted by ``tilt`` [rad] about its y axis (downhill +x)."""
    return gravity * np.array([np.sin(tilt), 0.0, -np.cos(tilt)])


def _rig_sample(qpos, oq, plate, height):
    """(rel (3,), tilt) of the object relative to the plate from one world's qpos."""
    rel = qpos[oq : oq + 3] - qpos[plate] - [0.0, 0.0, height]
    qw = qpos[oq + 3 : oq + 7]
    zz = 1.0 - 2.0 * (qw[1] ** 2 + qw[2] ** 2)  # R[2, 2] of the object
    return rel, float(np.arctan2(2.0 * np.hypot(qw[1] * qw[3] + qw[0] * qw[2], qw[2] * qw[3] - qw[0] * qw[1]), zz))


def _result(ts, rels, tilts) -> RigResult:
    rels = np.array(rels)
    slip = np.linalg.norm(rels[:, :2] - rels[0, :2], axis=1)
    return RigResult(np.array(ts), slip, np.array(tilts), rels[:, 2].copy(), rels)


def hold_tilted_warp(
    tilts,
    duration: float,
    obj: ObjectSpec = ObjectSpec(),
    timestep: float = 0.001,
    every: int = 10,
    settle: float = 0.2,
    device: str = "cpu",
    gravity: float = 9.81,
    noslip_iterations: int | None = None,
) -> list[RigResult]:
    """:meth:`SlipRig.hold_tilted` on MuJoCo-Warp: one world per tilt [rad], all stepped together.

    The plate is held by a constant force (gravity is per world: ``Model.opt.gravity`` is batched).
    ``every`` steps are captured once as a Warp graph and replayed between samples (Warp >= 1.20
    replays CPU graphs in C++: ~0.1-0.2 ms per step of this 4-world model on this machine instead of
    ~6 ms when mujoco_warp.step is launched from Python). ``noslip_iterations`` overrides the
    model's (None keeps waitr_warp.model.mjcf's). Returns one RigResult per tilt.
    """
    import mujoco_warp as mjw
    import warp as wp

    rig = SlipRig(obj, timestep=timestep, gravity=gravity)
    m, d = rig.model, rig.data
    if noslip_iterations is not None:
        m.opt.noslip_iterations = noslip_iterations
    mujoco.mj_resetData(m, d)
    mujoco.mj_forward(m, d)
    nw = len(tilts)
    g = np.stack([tilted_gravity(a, gravity) for a in tilts])
    force = np.zeros((nw, m.nv))
    force[:, rig._pv] = -(rig.rig.tray_mass + obj.mass) * g
    n_settle, n_total = int(round(settle / timestep)), int(round((settle + duration) / timestep))
    out = [([], [], []) for _ in range(nw)]
    with wp.ScopedDevice(device):
        mw = mjw.put_model(m)
        mw.opt.gravity = wp.array(g.astype(np.float32), dtype=wp.vec3)
        dw = mjw.put_data(m, d, nworld=nw, nconmax=16, njmax=64)
        dw.qfrc_applied.assign(force.astype(np.float32))
        with wp.ScopedCapture() as cap:  # recording runs the steps once
            for _ in range(every):
                mjw.step(mw, dw)
        k = every
        while True:
            if k >= n_settle:
                qp = dw.qpos.numpy().astype(float)
                for w in range(nw):
                    rel, tilt = _rig_sample(qp[w], rig._oq, rig._plate, rig.rig.height)
                    out[w][0].append((k - n_settle) * timestep)
                    out[w][1].append(rel)
                    out[w][2].append(tilt)
            if k >= n_total:
                break
            wp.capture_launch(cap.graph)
            k += every
    return [_result(*o) for o in out]


class SlipRig:
    """The plate + object model; :meth:`run` drives the plate at a constant acceleration.

    Args:
        obj: the object (mu, size, mass); tray: plate size; timestep [s]; gravity [m/s^2].
    """

    def __init__(
        self,
        obj: ObjectSpec = ObjectSpec(),
        tray: TraySpec = TraySpec(),
        timestep: float = 0.001,
        gravity: float = 9.81,
        rig: RigSpec = RigSpec(),
    ):
        self.obj, self.gravity, self.rig = obj, gravity, rig
        tray = TraySpec(size=(rig.plate_size, rig.plate_size, tray.size[2]))
        self.model = mujoco.MjModel.from_xml_string(slip_rig_mjcf(obj, tray, timestep, gravity, rig))
        self.data = mujoco.MjData(self.model)
        m = self.model
        slides = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"rig_{a}") for a in "xyz"]
        self._plate, self._pv = [m.jnt_qposadr[j] for j in slides], [m.jnt_dofadr[j] for j in slides]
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
        ts, slips, tilts, gaps, rels = [], [], [], [], []
        rel0 = None
        for k in range(n_settle + n_run):
            acc = a if k >= n_settle else np.zeros(3)
            d.qfrc_applied[self._pv] = mass * (acc + [0.0, 0.0, self.gravity])
            mujoco.mj_step(m, d)
            rel = d.qpos[self._oq : self._oq + 3] - d.qpos[self._plate] - [0.0, 0.0, self.rig.height]
            if k == n_settle - 1 or (n_settle == 0 and k == 0):
                rel0 = rel.copy()
            if k >= n_settle:
                qw = d.qpos[self._oq + 3 : self._oq + 7]
                zz = 1.0 - 2.0 * (qw[1] ** 2 + qw[2] ** 2)  # R[2, 2] of the object
                ts.append((k - n_settle + 1) * h)
                slips.append(float(np.linalg.norm((rel - rel0)[:2])))
                tilts.append(float(np.arccos(np.clip(zz, -1, 1))))
                gaps.append(float(rel[2]))
                rels.append(rel.copy())
        return RigResult(np.array(ts), np.array(slips), np.array(tilts), np.array(gaps), np.array(rels))

    def hold_tilted(
        self, tilt, duration: float, settle: float = 0.2, every: int = 1, noslip_iterations: int | None = None
    ) -> RigResult:
        """Hold the plate still under gravity tilted by ``tilt`` [rad] (a float, or t [s] -> rad with
        t from the end of the settling phase): the static tilted tray of the arm world, without an arm.

        The plate's actuating force cancels gravity on the plate and the object, so it stays at rest.
        Samples every ``every`` steps from the end of ``settle``; slip is measured from the first
        sample. ``noslip_iterations`` overrides the model's (None keeps waitr_warp.model.mjcf's).
        """
        m, d = self.model, self.data
        saved = m.opt.noslip_iterations
        if noslip_iterations is not None:
            m.opt.noslip_iterations = noslip_iterations
        mujoco.mj_resetData(m, d)
        h = m.opt.timestep
        n_settle, n_run = int(round(settle / h)), int(round(duration / h))
        mass = self.rig.tray_mass + self.obj.mass
        fn = tilt if callable(tilt) else (lambda t: tilt)
        ts, rels, tilts = [], [], []
        try:
            for k in range(n_settle + n_run):
                t = max(0.0, (k - n_settle) * h)
                m.opt.gravity[:] = tilted_gravity(fn(t), self.gravity)
                d.qfrc_applied[self._pv] = -mass * m.opt.gravity
                mujoco.mj_step(m, d)
                k1 = k + 1 - n_settle
                if k1 >= 0 and k1 % every == 0:
                    rel, tl = _rig_sample(d.qpos, self._oq, self._plate, self.rig.height)
                    ts.append(k1 * h)
                    rels.append(rel)
                    tilts.append(tl)
        finally:
            m.opt.noslip_iterations = saved
            m.opt.gravity[:] = [0.0, 0.0, -self.gravity]
        return _result(ts, rels, tilts)

    def slips(self, ratio: float, direction_deg: float, duration: float = 0.5, threshold: float = 0.002) -> bool:
        """True when planar acceleration ``ratio * mu * g`` along ``direction_deg`` moves the object
        more than ``threshold`` [m] relative to the plate within ``duration`` [s]."""
        th = np.radians(direction_deg)
        a = ratio * self.obj.mu * self.gravity * np.array([np.cos(th), np.sin(th), 0.0])
        return self.run(a, duration).max_slip > threshold

    def onset_ratio(
        self,
        direction_deg: float,
        lo: float = 0.8,
        hi: float = 1.2,
        iters: int = 8,
        duration: float = 0.5,
        threshold: float = 0.002,
    ) -> float:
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
