"""MuJoCo world of the arm carrying a free object on its tray, and per-step measurements.

:class:`SimWorld` wraps ``mujoco.MjModel``/``MjData`` built by :func:`waitr_warp.model.mjcf.world_mjcf`;
:meth:`SimWorld.report` measures the object relative to the tray's contact frame, arm-obstacle
contacts and limit breaches. :class:`waitr_warp.sim.monitor.TrialMonitor` accumulates reports.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from waitr_warp.model.mjcf import world_mjcf
from waitr_warp.model.robot import ExtendedArm


@dataclass(frozen=True)
class Breach:
    """A joint limit exceeded at one step.

    Attributes:
        joint: joint index (0-based). kind: "position" [rad], "velocity" [rad/s] or "torque" [N m].
        value: the measured value; limit: the bound it crossed (signed: lower/upper, -/+ limit).
    """

    joint: int
    kind: str
    value: float
    limit: float


@dataclass
class StepReport:
    """Measurements at one instant.

    Attributes:
        time: simulation time [s].
        rel: (3,) object bottom-face centre in the contact frame [m] (z: along the contact normal).
        slip: planar distance of the bottom-face centre from its initial contact point, in the contact
            plane [m]: the drift since the start pose, creep included. The slip event is not decided
            on it but on TrialMonitor's creep-tolerant slide, computed from ``rel`` (see
            waitr_warp.sim.monitor).
        tilt: angle between the object's z axis and the contact normal [rad].
        gap: normal height of the object's lowest bottom point above the contact plane [m]; negative
            while the soft contact penetrates, ~0 while tipping on an edge, > 0 only after lift-off.
        arm_contacts: (arm or tray geom name, obstacle geom name, penetration [m]) per contact.
        object_contacts: (obstacle geom name, penetration [m]) per object-obstacle contact.
        breaches: joint position/velocity/torque limits exceeded.
        q, qd: (n_q,) arm joint positions [rad], velocities [rad/s]; tau: (n_q,) last torques [N m].
        fault: why the simulation can no longer be trusted ("" while it can): MuJoCo's instability
            warnings (NaN, inf or huge qpos/qvel/qacc/ctrl, after which MuJoCo resets the state or
            zeroes the controls) or a non-finite state; sticky from the first step it is seen.
    """

    time: float
    rel: np.ndarray
    slip: float
    tilt: float
    gap: float
    arm_contacts: list = field(default_factory=list)
    object_contacts: list = field(default_factory=list)
    breaches: list = field(default_factory=list)
    q: np.ndarray | None = None
    qd: np.ndarray | None = None
    tau: np.ndarray | None = None
    fault: str = ""


def bind_model_indices(obj, m: mujoco.MjModel, arm: ExtendedArm):
    """Set the MuJoCo addresses and geom tables a simulator reads on ``obj``: arm joint qpos/dof
    addresses, the object's free joint, the contact site, geom names and the obstacle, arm/tray and
    object geom masks, and the object's bottom points (shared by SimWorld and the batched sims)."""
    name = lambda kind, i: mujoco.mj_id2name(m, kind, i)  # noqa: E731
    jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j.name) for j in arm.robot.joints]
    obj._qadr = np.array([m.jnt_qposadr[j] for j in jids])
    obj._vadr = np.array([m.jnt_dofadr[j] for j in jids])
    fj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object_free")
    obj._oq, obj._ov = m.jnt_qposadr[fj], m.jnt_dofadr[fj]
    obj._site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "contact")
    obj._obody = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
    obj.geom_names = [name(mujoco.mjtObj.mjOBJ_GEOM, i) or f"geom_{i}" for i in range(m.ngeom)]
    obj._obstacle = np.array([g.startswith("obstacle_") for g in obj.geom_names])
    obj._armside = np.array([bool(m.geom_contype[i] & 3) for i in range(m.ngeom)])  # arm + tray bits
    obj._object_geom = obj.geom_names.index("object")
    obj._bottom = object_bottom_points(arm.obj)


def obstacle_contacts(sim, contacts) -> tuple[list, list]:
    """StepReport's (arm_contacts, object_contacts) of ``contacts``: (geom1, geom2, distance [m]) triples;
    ``sim`` holds the tables of :func:`bind_model_indices`."""
    arm_c, obj_c = [], []
    for g1, g2, dist in contacts:
        g1, g2 = int(g1), int(g2)
        pen = max(0.0, -float(dist))
        for a, b in ((g1, g2), (g2, g1)):
            if sim._obstacle[b]:
                if sim._armside[a]:
                    arm_c.append((sim.geom_names[a], sim.geom_names[b], pen))
                elif a == sim._object_geom:
                    obj_c.append((sim.geom_names[b], pen))
    return arm_c, obj_c


#: MuJoCo warnings after which a state is no longer physics: (warning, what was bad, what MuJoCo did)
UNSTABLE_WARNINGS = (
    (mujoco.mjtWarning.mjWARN_BADQPOS, "qpos", "reset the simulation"),
    (mujoco.mjtWarning.mjWARN_BADQVEL, "qvel", "reset the simulation"),
    (mujoco.mjtWarning.mjWARN_BADQACC, "qacc", "reset the simulation"),
    (mujoco.mjtWarning.mjWARN_BADCTRL, "ctrl", "zeroed the controls"),
    (mujoco.mjtWarning.mjWARN_CONTACTFULL, "contacts", "dropped contacts (buffer full)"),
    (mujoco.mjtWarning.mjWARN_CNSTRFULL, "constraints", "dropped constraints (buffer full)"),
)


def divergence(d: mujoco.MjData) -> str:
    """Why ``d`` no longer holds a trustworthy state ("" if it does): an instability warning
    (MuJoCo's NaN/inf/huge-value checks, counted in ``d.warning`` and kept across its auto-reset)
    or a non-finite qpos/qvel."""
    for w, what, action in UNSTABLE_WARNINGS:
        info = d.warning[w]
        if info.number:
            return f"MuJoCo: NaN, inf or huge value in {what} (index {info.lastinfo}); MuJoCo {action}"
    for name, x in (("qpos", d.qpos), ("qvel", d.qvel)):
        bad = np.flatnonzero(~np.isfinite(x))
        if bad.size:
            return f"non-finite {name} at index {int(bad[0])}"
    return ""


def limit_breaches(q, qd, tau, lower, upper, vlim, tlim) -> list:
    """Breaches of joint position [rad], velocity [rad/s] and torque [N m] limits, each (n_q,)."""
    out = []
    for j in np.flatnonzero(q < lower):
        out.append(Breach(int(j), "position", float(q[j]), float(lower[j])))
    for j in np.flatnonzero(q > upper):
        out.append(Breach(int(j), "position", float(q[j]), float(upper[j])))
    for j in np.flatnonzero(np.abs(qd) > vlim):
        out.append(Breach(int(j), "velocity", float(qd[j]), float(np.sign(qd[j]) * vlim[j])))
    for j in np.flatnonzero(np.abs(tau) > tlim):
        out.append(Breach(int(j), "torque", float(tau[j]), float(np.sign(tau[j]) * tlim[j])))
    return out


def object_bottom_points(obj, n_rim: int = 16) -> np.ndarray:
    """(k, 3) points of the object's bottom outline in its body frame (box corners / cylinder rim) [m]."""
    if obj.shape == "box":
        hx, hy = obj.size[0] / 2, obj.size[1] / 2
        return np.array([[sx * hx, sy * hy, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    a = np.linspace(0, 2 * np.pi, n_rim, endpoint=False)
    r = obj.size[0] / 2
    return np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(a)], 1)


class SimWorld:
    """The arm, tray, free object and box obstacles in MuJoCo, torque-controlled.

    Args:
        arm: the extended arm (one description for both models).
        obstacles: boxes (center (3,), full size (3,)) [m] in the base frame, or objects with
            ``.center``/``.size``.
        q0: (n_q,) initial configuration [rad] (zeros when None).
        timestep: [s].
        params: inertial parameters simulated (``arm.nominal`` when None; see ``mjcf.world_mjcf``).
    Attributes:
        model, data: the MuJoCo structures. n_q: number of arm joints.
    """

    def __init__(self, arm: ExtendedArm, obstacles=(), q0=None, timestep: float = 0.001, params=None):
        self.arm = arm
        self.n_q = arm.n_q
        q0 = np.zeros(self.n_q) if q0 is None else np.asarray(q0, float)
        self.params = arm.nominal if params is None else params
        self.xml = world_mjcf(arm, obstacles, q0, timestep, object_mode="free", params=params)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        bind_model_indices(self, self.model, arm)
        self._lower, self._upper = arm.lower, arm.upper
        self._vlim, self._tlim = arm.velocity_limit, arm.torque_limit
        self.tau = np.zeros(self.n_q)  # one buffer for the run (the measurement kernel reads it)
        self._rel0 = np.zeros(3)
        self._measure = None  # the Warp measurement launch (built on the first report)
        self._warn_idx = np.array([int(w) for w, _, _ in UNSTABLE_WARNINGS])
        self._obstacle_ids = frozenset(np.flatnonzero(self._obstacle).tolist())
        self._pending = None  # time before the last step while its divergence check is pending
        self.fault = ""
        self.reset(q0)

    @property
    def fault(self) -> str:
        """Why the simulation can no longer be trusted ("" while it can; sticky): see StepReport."""
        if self._pending is not None:
            self._check_step(None)
        return self._fault

    @fault.setter
    def fault(self, why: str):
        self._fault = why

    def _check_step(self, suspect):
        """The divergence check of the last step (``suspect``: the measurement kernel's pre-check,
        None: compute it here)."""
        t, self._pending = self._pending, None
        if self._fault:
            return
        if suspect is None:
            suspect = self._suspect(self.data)
        if suspect:
            why = divergence(self.data)
            if why:  # MuJoCo may have reset the time: name the step's
                self._fault = f"{why}, in the step from t = {t:.4f} s"

    # --- state ---------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos[self._qadr].copy()

    @property
    def qd(self) -> np.ndarray:
        return self.data.qvel[self._vadr].copy()

    def contact_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Contact frame origin (3,) [m] and rotation (3, 3) in the world at the current qpos."""
        d = self.data
        return d.site_xpos[self._site].copy(), d.site_xmat[self._site].reshape(3, 3).copy()

    def reset(self, q0, qd0=None):
        """Arm at (q0, qd0); the object at rest relative to the tray, its bottom on the contact plane."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self._qadr] = q0
        d.qvel[self._vadr] = 0.0 if qd0 is None else qd0
        mujoco.mj_forward(m, d)
        p, R = self.contact_frame()
        d.qpos[self._oq : self._oq + 3] = p
        mujoco.mju_mat2Quat(d.qpos[self._oq + 3 : self._oq + 7], R.ravel())
        vel = np.zeros(6)  # [angular, linear] of the contact site, world orientation
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self._site, vel, 0)
        d.qvel[self._ov : self._ov + 3] = vel[3:]  # free joint: linear velocity in the world frame
        d.qvel[self._ov + 3 : self._ov + 6] = R.T @ vel[:3]  # angular velocity in the body frame
        mujoco.mj_forward(m, d)
        self.tau[:] = 0.0
        self._pending = None
        self.fault = ""
        self._rel0[:] = self._object_rel()[0]

    def step(self, tau):
        """Apply joint torques ``tau`` (n_q,) [N m] for one step."""
        if self._pending is not None:  # the previous step was not reported: check it now
            self._check_step(None)
        d = self.data
        self.tau[:] = tau
        d.ctrl[:] = self.tau
        self._pending = d.time  # checked by the next report (its kernel's pre-check) or access to fault
        mujoco.mj_step(self.model, d)

    def _suspect(self, d) -> bool:
        """Cheap pre-check of :func:`divergence`: an unstable warning counted, or a non-finite sum of
        qpos and qvel (a huge finite state can overflow the sum: then divergence() decides)."""
        return bool(d.warning.number[self._warn_idx].any()) or not np.isfinite(d.qpos.sum() + d.qvel.sum())

    # --- measurements --------------------------------------------------------------------------
    def _object_rel(self):
        d = self.data
        p, R = self.contact_frame()
        po, Ro = d.xpos[self._obody], d.xmat[self._obody].reshape(3, 3)
        rel = R.T @ (po - p)
        Rrel = R.T @ Ro
        return rel, Rrel

    def report(self) -> StepReport:
        """Measure the current state (positions consistent with qpos; contacts of the last step).

        The same fields as :meth:`report_reference` (the plain numpy version, kept as the test
        oracle), measured by one Warp launch (:mod:`waitr_warp.sim.measure`); the contact list is
        built only when some contact touches an obstacle, the breach list only when a limit is
        exceeded."""
        ms = self._measure
        if ms is None:
            from .measure import Measure

            ms = self._measure = Measure(self)
        ms()
        if self._pending is not None:
            self._check_step(ms.sc[4] != 0.0)
        d = self.data
        arm_c = obj_c = ()
        ncon = d.ncon
        if ncon and self._obstacle_ids and not self._obstacle_ids.isdisjoint(d.contact.geom.ravel().tolist()):
            arm_c, obj_c = self._obstacle_contacts()
        slip, tilt, gap, breach, _ = ms.sc.tolist()
        q, qd, tau = ms.q.copy(), ms.qd.copy(), self.tau.copy()
        return StepReport(
            time=float(d.time),
            rel=ms.rel.copy(),
            slip=slip,
            tilt=tilt,
            gap=gap,
            arm_contacts=list(arm_c),
            object_contacts=list(obj_c),
            breaches=self.breaches(q, qd, tau) if breach else [],
            q=q,
            qd=qd,
            tau=tau,
            fault=self._fault,
        )

    def _obstacle_contacts(self):
        """(arm_contacts, object_contacts) of the last step (StepReport's fields)."""
        d = self.data
        return obstacle_contacts(self, ((c.geom1, c.geom2, c.dist) for c in d.contact[: d.ncon]))

    def report_reference(self) -> StepReport:
        """:meth:`report` in plain numpy (the reference implementation; same fields)."""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        rel, Rrel = self._object_rel()
        slip = float(np.linalg.norm(rel[:2] - self._rel0[:2]))
        tilt = float(np.arccos(np.clip(Rrel[2, 2], -1.0, 1.0)))
        gap = float(np.min(rel[2] + self._bottom @ Rrel[2]))
        arm_c, obj_c = self._obstacle_contacts()  # the same contact listing as report()
        q, qd = self.q, self.qd
        return StepReport(
            time=float(d.time),
            rel=rel,
            slip=slip,
            tilt=tilt,
            gap=gap,
            arm_contacts=arm_c,
            object_contacts=obj_c,
            breaches=self.breaches(q, qd, self.tau),
            q=q,
            qd=qd,
            tau=self.tau.copy(),
            fault=self.fault,
        )

    def breaches(self, q, qd, tau) -> list:
        """Joint position, velocity and torque limits exceeded by (q, qd, tau)."""
        return limit_breaches(q, qd, tau, self._lower, self._upper, self._vlim, self._tlim)

    def tray_object_wrench(self) -> np.ndarray:
        """Total tray -> object contact wrench of the last step, in the contact frame, about its origin.

        Returns (6,) = (force [N], moment [N m]), comparable with ``rnea_extended``'s w_o.
        Uses the contact frame pose at the state the contacts were computed for (call before
        :meth:`report`, which moves the kinematics to the new qpos — or after ``mj_forward``).
        """
        return contact_wrench(self.model, self.data, self.geom_names.index("tray"), self._object_geom, *self.contact_frame())


def contact_wrench(m: mujoco.MjModel, d: mujoco.MjData, geom_a: int, geom_b: int, origin, R) -> np.ndarray:
    """Sum of the contact wrenches that geom_a applies to geom_b, in frame (origin (3,), R (3, 3)).

    Returns (6,) = (force [N], moment about ``origin`` [N m]), both expressed in frame R.
    """
    f6 = np.zeros(6)
    F, N = np.zeros(3), np.zeros(3)
    for i in range(d.ncon):
        c = d.contact[i]
        g1, g2 = int(c.geom1), int(c.geom2)
        if {g1, g2} != {geom_a, geom_b}:
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        fw = c.frame.reshape(3, 3).T @ f6[:3]  # force on geom2 from geom1, world frame
        if g1 == geom_b:
            fw = -fw
        F += fw
        N += np.cross(c.pos - origin, fw)
    return np.concatenate([R.T @ F, R.T @ N])
