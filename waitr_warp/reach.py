"""Reachable sets of one planning iteration: trajectory PZs, PZ forward kinematics, link volumes.

Model/Data split as in MuJoCo-Warp: :class:`ReachModel` holds the constants on the device
(kinematics, trajectory family, tracking-error bounds); :class:`ReachData` holds the arena and
outputs for a fixed number of time intervals and a fixed PZ term budget. The host functions launch
one kernel each and never copy to the host.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from .arena import make_arena, read_arena
from .kernels import constraints as kcon
from .kernels import fk as kfk
from .kernels import layout as L
from .kernels import rnea as krnea
from .kernels import trajectory as ktraj
from .kernels.pz import Arena
from .robot import ExtendedArm
from .uncertainty import InertialIntervals, intervals_from_percent


def tracking_bounds(V_M: float = 0.001, sigma_m: float = 8.03, K_r: float = 5.0):
    """Ultimate tracking-error bounds of the robust controller (WAITR Lemma 5, eq. 10).

    Returns (eps_p [rad], eps_v [rad/s]) with eps = sqrt(2 V_M / sigma_m), eps_p = eps / K_r, eps_v = 2 eps.
    """
    eps = math.sqrt(2.0 * V_M / sigma_m)
    return eps / K_r, 2.0 * eps


#: MuJoCo geom of each planner volume (``ReachModel.vol_names`` -> geom name in :mod:`waitr_warp.mjcf`)
def vol_geom_name(name: str) -> str:
    return name if name in ("tray", "object", "gripper") else f"{name}_capsule"


#: growth of the object's volume [m] on every side. WAITR's contact constraints rule out relative
#: motion, so the object sits at its nominal pose on the contact frame; MuJoCo's soft contacts do
#: not hold it exactly there: the resting contact penetrates ~0.11 mm along the normal and the
#: regularised friction lets it creep ~0.1 mm per 0.5 rad swing (numbers of waitr_warp.sim.monitor,
#: re-measured by tests/test_sim_physics.py). 1 mm covers both with a wide margin; the obstacle
#: buffer itself adds nothing (collision.MARGIN is 1e-6 m).
OBJECT_PAD = 1e-3


@dataclass
class ReachModel:
    """Device constants of the reachability computation.

    Attributes:
        rfix, pfix: (8,) mat33d / vec3d: frame f in its parent at q = 0 (f = 7 is the contact frame).
        kr: (n_q,) trajectory-parameter scale [rad] (final position q0 + kr * k).
        t_f: trajectory duration [s]. eps_p [rad], eps_v [rad/s]: tracking-error bounds. k_r: K_r [1/s].
        vol_frame (n_vol,) int32, vol_mid (n_vol,) vec3d, vol_gen (n_vol,) mat33d: volumes in frame f.
        vol_ball: (n_vol,) numpy, ball radius of each volume [m]. vol_names: (n_vol,) the link names,
            then ``tray``, ``object``, ``gripper`` (:func:`vol_geom_name` gives the MuJoCo geom).
        taylor_order: order of the cos/sin Taylor enclosures.
        m_mid, m_rad (3, n_b), c_mid, c_rad (3, n_b) vec3d, i_mid, i_rad (3, n_b) mat33d: inertial
            parameters as midpoint/radius: rows the nominal point Delta_0, the intervals [Delta], and
            [Delta] - Delta_0.
        armature: (n_q,) [kg m^2]. gravity [m/s^2]. u_lim: (n_q,) torque limits [N m].
        mu, contact_radius: the object's friction coefficient and contact radius [m].
        alpha_eps_dsigma: alpha * eps * (sigma_M - sigma_m), the first term of ARMOUR's input bound [N m].
    """

    arm: ExtendedArm
    rfix: wp.array
    pfix: wp.array
    kr: wp.array
    t_f: float
    eps_p: float
    eps_v: float
    k_r: float
    vol_frame: wp.array
    vol_mid: wp.array
    vol_gen: wp.array
    vol_ball: np.ndarray
    vol_names: list
    taylor_order: int
    device: str
    intervals: InertialIntervals = None
    m_mid: wp.array = None
    m_rad: wp.array = None
    c_mid: wp.array = None
    c_rad: wp.array = None
    i_mid: wp.array = None
    i_rad: wp.array = None
    armature: wp.array = None
    gravity: float = 9.81
    u_lim: wp.array = None
    mu: float = 0.6
    contact_radius: float = 0.029
    alpha_eps_dsigma: float = 0.0
    q_lo: wp.array = None
    q_hi: wp.array = None
    qd_lim: wp.array = None

    @property
    def n_q(self) -> int:
        return self.arm.n_q

    @property
    def kr_np(self) -> np.ndarray:
        return self.kr.numpy()


def _param_arrays(iv: InertialIntervals, device):
    """(3, n_b) midpoint/radius arrays: rows nominal point, intervals, intervals - nominal."""
    from .spatial import inertia_matrix

    nom = iv.nominal
    n = iv.n_bodies
    lo_i, hi_i = iv.inertia_matrix_bounds()
    mm, cm, im = 0.5 * (iv.mass_lo + iv.mass_hi), 0.5 * (iv.com_lo + iv.com_hi), 0.5 * (lo_i + hi_i)
    mr, cr, ir = 0.5 * (iv.mass_hi - iv.mass_lo), 0.5 * (iv.com_hi - iv.com_lo), 0.5 * (hi_i - lo_i)
    m_mid = np.stack([nom.mass, mm, mm - nom.mass])
    m_rad = np.stack([np.zeros(n), mr, mr])
    c_mid = np.stack([nom.com, cm, cm - nom.com])
    c_rad = np.stack([np.zeros((n, 3)), cr, cr])
    i_mid = np.stack([nom.inertia, im, im - nom.inertia])
    i_rad = np.stack([np.zeros((n, 3, 3)), ir, ir])
    f = lambda a, dt: wp.array(np.ascontiguousarray(a), dtype=dt, device=device)  # noqa: E731
    return (f(m_mid, wp.float64), f(m_rad, wp.float64), f(c_mid, wp.vec3d), f(c_rad, wp.vec3d),
            f(i_mid, wp.mat33d), f(i_rad, wp.mat33d))


def make_model(arm: ExtendedArm, k_range=math.pi / 72, t_f: float = 2.0, V_M: float = 0.001,
               sigma_m: float = 8.03, K_r: float = 5.0, taylor_order: int = 3, device=None,
               intervals: InertialIntervals | None = None, alpha: float = 10.0,
               sigma_M: float = 18.2726, object_pad: float = None) -> ReachModel:
    """Build the device constants from the extended arm and the planner/controller settings.

    ``intervals`` defaults to +-3 % on every body's mass and inertia (the WAITR simulation setup).

    Volumes (``vol_names``; every body that moves, WAITR's and ARMOUR's guarantee alike): the n_q
    link capsules, then three boxes fixed to the last link: the tray plate, the object's enclosing
    box at its nominal pose on the contact frame (``ExtendedArm.object_box_in_link``; every half
    size grown by ``object_pad``, default :data:`OBJECT_PAD`) and the gripper's collision box
    (``RobotDescription.gripper_box``). The boxes are exactly the MuJoCo collision geoms of
    :mod:`waitr_warp.mjcf` (the object's: its geom or, for a cylinder, the circumscribed prism).
    """
    object_pad = OBJECT_PAD if object_pad is None else float(object_pad)
    if not (math.isfinite(object_pad) and object_pad >= 0.0):
        raise ValueError(f"object_pad must be a finite length >= 0, got {object_pad}")
    if arm.n_q != L.NQ:
        raise ValueError(f"the kernels are laid out for {L.NQ} joints, got {arm.n_q}")
    device = device or wp.get_device().alias
    kr = np.broadcast_to(np.asarray(k_range, float), (arm.n_q,)).copy()
    eps_p, eps_v = tracking_bounds(V_M, sigma_m, K_r)
    frames, mids, gens, balls, names = [], [], [], [], []
    for j, cap in enumerate(arm.robot.capsules):
        frames.append(j)
        mids.append(0.5 * (cap.a + cap.b))
        g = np.zeros((3, 3))
        g[:, 0] = 0.5 * (cap.b - cap.a)
        gens.append(g)
        balls.append(cap.radius)
        names.append(arm.robot.joints[j].child)
    # boxes fixed to the last link (3 generators each: the half sizes along the box axes)
    T = arm.T_link_tray
    Ro, co, ho = arm.object_box_in_link()
    boxes = [("tray", T[:3, :3], T[:3, :3] @ np.asarray(arm.tray.center) + T[:3, 3],
              0.5 * np.asarray(arm.tray.size, float)),
             ("object", Ro, co, ho + float(object_pad)),
             ("gripper", *arm.gripper_box_in_link())]
    for name, Rb, cb, hb in boxes:
        frames.append(arm.n_q - 1)
        mids.append(cb)
        gens.append(Rb @ np.diag(hb))
        balls.append(0.0)
        names.append(name)
    if len(frames) != L.NVOL:
        raise ValueError(f"{len(frames)} volumes, the arena layout has slots for {L.NVOL}")
    iv = intervals if intervals is not None else intervals_from_percent(arm.nominal, 3.0)
    if iv.n_bodies != arm.n_q + 1:
        raise ValueError(f"intervals have {iv.n_bodies} bodies, the extended arm {arm.n_q + 1}")
    m_mid, m_rad, c_mid, c_rad, i_mid, i_rad = _param_arrays(iv, device)
    eps = math.sqrt(2.0 * V_M / sigma_m) if V_M > 0 else 0.0
    return ReachModel(
        intervals=iv, m_mid=m_mid, m_rad=m_rad, c_mid=c_mid, c_rad=c_rad, i_mid=i_mid, i_rad=i_rad,
        armature=wp.array(arm.armature, dtype=wp.float64, device=device), gravity=arm.robot.gravity,
        u_lim=wp.array(arm.torque_limit, dtype=wp.float64, device=device), mu=float(arm.obj.mu),
        contact_radius=float(arm.obj.contact_radius), alpha_eps_dsigma=float(alpha * eps * (sigma_M - sigma_m)),
        # continuous joints keep their +-inf limits: the constraint kernel makes those rows never bind
        q_lo=wp.array(np.asarray(arm.lower, float), dtype=wp.float64, device=device),
        q_hi=wp.array(np.asarray(arm.upper, float), dtype=wp.float64, device=device),
        qd_lim=wp.array(arm.velocity_limit, dtype=wp.float64, device=device),
        arm=arm,
        rfix=wp.array(arm.joint_R, dtype=wp.mat33d, device=device),
        pfix=wp.array(arm.joint_p, dtype=wp.vec3d, device=device),
        kr=wp.array(kr, dtype=wp.float64, device=device),
        t_f=float(t_f), eps_p=eps_p, eps_v=eps_v, k_r=float(K_r),
        vol_frame=wp.array(np.array(frames, np.int32), dtype=wp.int32, device=device),
        vol_mid=wp.array(np.array(mids), dtype=wp.vec3d, device=device),
        vol_gen=wp.array(np.array(gens), dtype=wp.mat33d, device=device),
        vol_ball=np.array(balls), vol_names=names, taylor_order=int(taylor_order), device=device)


@dataclass
class ReachData:
    """Per-iteration state: the arena (n_t threads) and the volume buffers.

    Attributes:
        arena: PZ storage (see waitr_warp.kernels.layout for the slots).
        n_t: number of time intervals over [0, t_f].
        q0, qd0, qdd0: (n_q,) initial desired state on the device.
        vol_gen: (n_t, n_vol) mat33d nominal world generators [m]; vol_box: (n_t, n_vol) vec3d [m].
    """

    arena: Arena
    n_t: int
    nmono: int
    q0: wp.array
    qd0: wp.array
    qdd0: wp.array
    vol_gen: wp.array
    vol_box: wp.array
    n_slots: int = L.N_SLOTS
    wm: wp.array = None
    con_sup: wp.array = None

    def flags(self) -> dict:
        return read_arena(self.arena).flag_dict()


def make_data(m: ReachModel, n_t: int = 40, nmono: int = 16, tol: float = 0.0, n_slots: int = L.N_SLOTS) -> ReachData:
    """Allocate the arena for ``n_t`` intervals with ``nmono`` terms per PZ (fixed capacities)."""
    if n_t < 1:
        raise ValueError(f"n_t must be >= 1, got {n_t}")
    dev = m.device
    nv = int(m.vol_frame.shape[0])
    return ReachData(
        arena=make_arena(n_t, n_slots, nmono, tol, device=dev), n_t=n_t, nmono=nmono,
        q0=wp.zeros(m.n_q, dtype=wp.float64, device=dev), qd0=wp.zeros(m.n_q, dtype=wp.float64, device=dev),
        qdd0=wp.zeros(m.n_q, dtype=wp.float64, device=dev),
        vol_gen=wp.zeros((n_t, nv), dtype=wp.mat33d, device=dev),
        vol_box=wp.zeros((n_t, nv), dtype=wp.vec3d, device=dev), n_slots=n_slots,
        wm=wp.zeros((n_t, m.n_q), dtype=wp.float64, device=dev),
        con_sup=wp.zeros((n_t, L.NCON), dtype=wp.float64, device=dev))


def set_initial_state(m: ReachModel, d: ReachData, q0, qd0=None, qdd0=None):
    """Copy the initial desired state (n_q,) [rad, rad/s, rad/s^2] to the device."""
    z = np.zeros(m.n_q)
    for dst, src in ((d.q0, q0), (d.qd0, z if qd0 is None else qd0), (d.qdd0, z if qdd0 is None else qdd0)):
        a = np.asarray(src, float)
        if a.shape != (m.n_q,) or not np.all(np.isfinite(a)):
            raise ValueError(f"initial state must be {m.n_q} finite numbers, got {a!r}")
        wp.copy(dst, wp.array(a, dtype=wp.float64, device=m.device))


def trajectory(m: ReachModel, d: ReachData):
    """Trajectory PZs (q, qd, qd_a, qdd_a) and cos/sin q per interval."""
    d.arena.flags.zero_()
    wp.launch(ktraj.trajectory_pz, dim=d.n_t, device=m.device,
              inputs=[d.arena, d.q0, d.qd0, d.qdd0, m.kr, m.t_f, m.eps_p, m.eps_v, m.k_r, m.taylor_order])


def fk(m: ReachModel, d: ReachData):
    """World rotations/origins of the link frames and the contact frame per interval."""
    wp.launch(kfk.fk_pz, dim=d.n_t, device=m.device, inputs=[d.arena, m.rfix, m.pfix])


def volumes(m: ReachModel, d: ReachData):
    """Occupancy zonotopes of the link capsules, the tray, the object and the gripper per interval."""
    wp.launch(kfk.volumes_pz, dim=d.n_t, device=m.device,
              inputs=[d.arena, m.vol_frame, m.vol_mid, m.vol_gen, d.vol_gen, d.vol_box])


def reach(m: ReachModel, d: ReachData, q0, qd0=None, qdd0=None):
    """All stages of the kinematic reachable set from the initial desired state."""
    set_initial_state(m, d, q0, qd0, qdd0)
    trajectory(m, d)
    fk(m, d)
    volumes(m, d)


def interval_times(m: ReachModel, d: ReachData) -> np.ndarray:
    """(n_t, 2) start and end time of each interval [s]."""
    e = np.linspace(0.0, m.t_f, d.n_t + 1)
    return np.stack([e[:-1], e[1:]], axis=1)


def rnea(m: ReachModel, d: ReachData):
    """PZ-RNEA (nominal and interval parameters): joint torques and the contact wrench per interval."""
    if d.n_slots < L.N_SLOTS:
        raise ValueError(f"the arena has {d.n_slots} slots, PZ-RNEA needs {L.N_SLOTS}")
    wp.launch(krnea.rnea_pz, dim=d.n_t, device=m.device,
              inputs=[d.arena, m.rfix, m.pfix, m.gravity, m.m_mid, m.m_rad, m.c_mid, m.c_rad, m.i_mid, m.i_rad,
                      m.armature])


def constraints(m: ReachModel, d: ReachData):
    """Constraint PZs (separation, slip, tip, torque limits with the robust-input bound) and their
    sup over the whole box K (``d.con_sup``, (n_t, NCON))."""
    wp.launch(kcon.constraints_pz, dim=d.n_t, device=m.device,
              inputs=[d.arena, m.mu, m.contact_radius, m.u_lim, m.alpha_eps_dsigma, d.wm, m.q_lo, m.q_hi, m.qd_lim])
    wp.launch(kcon.constraint_sup, dim=(d.n_t, L.NCON), device=m.device, inputs=[d.arena, d.con_sup])


def reach_all(m: ReachModel, d: ReachData, q0, qd0=None, qdd0=None):
    """Every set of one planning iteration: trajectory, FK, volumes, PZ-RNEA, constraints."""
    reach(m, d, q0, qd0, qdd0)
    rnea(m, d)
    constraints(m, d)


CONSTRAINT_NAMES = ["h_sep", "h_slip", "h_tip"] + [
    f"{kind}_{j + 1}" for kind in ("tau_hi", "tau_lo", "q_hi", "q_lo", "qd_hi", "qd_lo") for j in range(7)]


def screen(d: ReachData) -> np.ndarray:
    """Flattened rows t * NCON + c of the constraints that may bind somewhere in K (sup > 0).

    The others hold for every k and are dropped soundly before the optimizer sees them.
    """
    sup = d.con_sup.numpy()
    return np.flatnonzero(sup.ravel() > 0.0).astype(np.int32)


class ConstraintSlicer:
    """Evaluates the active constraints and their Jacobian at k in one launch, into fixed buffers.

    The launch is recorded once (``record_cmd``) and replayed per call; on the CPU the slice point
    is written through a zero-copy view and the results are copied out, on CUDA they travel by
    pinned host buffers.
    """

    def __init__(self, m: ReachModel, d: ReachData, rows: np.ndarray):
        self.m, self.d = m, d
        self.rows = wp.array(np.asarray(rows, np.int32), dtype=wp.int32, device=m.device)
        n = max(len(rows), 1)
        self.n = len(rows)
        self.x = wp.zeros(m.n_q, dtype=wp.float64, device=m.device)
        self.val = wp.zeros(n, dtype=wp.float64, device=m.device)
        self.jac = wp.zeros((n, m.n_q), dtype=wp.float64, device=m.device)
        self._cpu = wp.get_device(m.device).is_cpu
        self._xv = self.x.numpy() if self._cpu else None
        self._cmd = None
        if self.n:
            self._cmd = wp.launch(kcon.slice_constraints, dim=self.n, device=m.device, record_cmd=True,
                                  inputs=[d.arena, self.x, self.rows, self.val, self.jac])

    def __call__(self, k: np.ndarray):
        """Returns (values (n,), jacobian (n, n_q)) of sup h(k) for the active rows."""
        if self._cpu:
            self._xv[:] = k
        else:
            self.x.assign(np.asarray(k, float))
        if self._cmd is not None:
            self._cmd.launch()
        return self.val.numpy()[: self.n].copy(), self.jac.numpy()[: self.n].copy()
