"""Reachable sets of one planning iteration for a batch of worlds: trajectory PZs, PZ forward
kinematics, link volumes, PZ-RNEA and the constraint rows.

Model/Data split as in MuJoCo-Warp: :class:`ReachModel` holds the constants on the device
(kinematics, trajectory family, tracking-error bounds), with per-world fields (trajectory parameter
boxes ``kr``, inertial intervals) on a leading axis read as ``f[w % f.shape[0]]``, so one shared
copy serves every world; :class:`ReachData` is ``nworld``-first: per-world initial states and an
arena whose rows are laid out world-major, row ``w * n_t + t`` for world w and interval t (every
per-interval output array shares that first axis). Every stage is one launch over
``dim=(nworld, n_t)`` for all worlds; the host functions never copy to the host.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from waitr_warp.errors import reject_removed
from waitr_warp.kernels import constraints as kcon
from waitr_warp.kernels import fk as kfk
from waitr_warp.kernels import layout as L
from waitr_warp.kernels import rnea as krnea
from waitr_warp.kernels import rows as ROWS
from waitr_warp.kernels import trajectory as ktraj
from waitr_warp.kernels.pz import Arena
from waitr_warp.model.robot import ExtendedArm
from waitr_warp.model.uncertainty import InertialIntervals
from waitr_warp.options import PLANNER, REACH_NMONO, error_layer_alias
from waitr_warp.reachability.arena import make_arena, read_arena
from waitr_warp.scenes.scenario import ControllerSettings, PlannerSettings


#: MuJoCo geom of each planner volume (``ReachModel.vol_names`` -> geom name in :mod:`waitr_warp.model.mjcf`)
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
        kr: (nkr, n_q) trajectory-parameter scale [rad] (final position q0 + kr * k); world w uses
            row w % nkr (``kr_of(w)``; ``kr_np`` is row 0).
        t_f: trajectory duration [s]. eps_p [rad], eps_v [rad/s]: tracking-error bounds. k_r: K_r [1/s].
        vol_frame (n_vol,) int32, vol_mid (n_vol,) vec3d, vol_gen (n_vol,) mat33d: volumes in frame f.
        vol_ball: (n_vol,) numpy, ball radius of each volume [m]. vol_names: (n_vol,) the link names,
            then ``tray``, ``object``, ``gripper`` (:func:`vol_geom_name` gives the MuJoCo geom).
        taylor_order: order of the cos/sin Taylor enclosures.
        intervals: the InertialIntervals of world 0; intervals_all: (nparam,) list, one per set.
        m_mid, m_rad (nparam, 3, n_b), c_mid, c_rad (nparam, 3, n_b) vec3d, i_mid, i_rad
            (nparam, 3, n_b) mat33d: inertial parameters as midpoint/radius; per set (world w reads
            w % nparam) rows the nominal point Delta_0, the intervals [Delta], and [Delta] - Delta_0.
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
    intervals_all: list = None
    planner: PlannerSettings = None
    controller: ControllerSettings = None

    @property
    def n_q(self) -> int:
        return self.arm.n_q

    @property
    def kr_np(self) -> np.ndarray:
        """(n_q,) world 0's trajectory-parameter scale [rad]."""
        return self.kr.numpy()[0]

    def kr_of(self, w: int) -> np.ndarray:
        """(n_q,) world w's trajectory-parameter scale [rad]."""
        k = self.kr.numpy()
        return k[w % k.shape[0]]


def _param_sets(iv: InertialIntervals):
    """numpy (3, n_b) midpoint/radius of one parameter set: rows nominal point, intervals, intervals - nominal."""
    nom = iv.nominal
    n = iv.n_bodies
    lo_i, hi_i = iv.inertia_matrix_bounds()
    mm, cm, im = 0.5 * (iv.mass_lo + iv.mass_hi), 0.5 * (iv.com_lo + iv.com_hi), 0.5 * (lo_i + hi_i)
    mr, cr, ir = 0.5 * (iv.mass_hi - iv.mass_lo), 0.5 * (iv.com_hi - iv.com_lo), 0.5 * (hi_i - lo_i)
    return (
        np.stack([nom.mass, mm, mm - nom.mass]),
        np.stack([np.zeros(n), mr, mr]),
        np.stack([nom.com, cm, cm - nom.com]),
        np.stack([np.zeros((n, 3)), cr, cr]),
        np.stack([nom.inertia, im, im - nom.inertia]),
        np.stack([np.zeros((n, 3, 3)), ir, ir]),
    )


def _param_arrays(ivs, device):
    """(nparam, 3, n_b) midpoint/radius device arrays of the parameter sets ``ivs``."""
    sets = [_param_sets(iv) for iv in ivs]
    f = lambda i, dt: wp.array(np.ascontiguousarray(np.stack([s[i] for s in sets])), dtype=dt, device=device)  # noqa: E731
    return (f(0, wp.float64), f(1, wp.float64), f(2, wp.vec3d), f(3, wp.vec3d), f(4, wp.mat33d), f(5, wp.mat33d))


def make_model(
    arm: ExtendedArm,
    planner: PlannerSettings | None = None,
    controller: ControllerSettings | None = None,
    *,
    intervals=None,
    k_range=None,
    taylor_order: int = 3,
    object_pad: float | None = None,
    device=None,
) -> ReachModel:
    """Build the device constants from the extended arm and the planner/controller settings.

    The settings objects are the only source of defaults (``PlannerSettings()`` and
    ``ControllerSettings()`` when None): t_f and k_range from ``planner``, the tracking-error
    bounds eps_p, eps_v (``ControllerSettings.eps_p`` / ``eps_v``), K_r and the robust-input term
    alpha eps (sigma_M - sigma_m) from ``controller``.

    Per-world fields (read as ``f[w % f.shape[0]]`` by the kernels):
        intervals: one InertialIntervals or a sequence (one per world, or fewer to cycle); default
            ``UncertaintySpec().intervals(arm)`` (+-3 % on every body's mass and inertia).
        k_range: (n_q,) or (nkr, n_q) trajectory parameter half-widths [rad]; default planner.k_range.

    Volumes (``vol_names``; every body that moves, WAITR's and ARMOUR's guarantee alike): the n_q
    link capsules, then three boxes fixed to the last link: the tray plate, the object's enclosing
    box at its nominal pose on the contact frame (``ExtendedArm.object_box_in_link``; every half
    size grown by ``object_pad``, default :data:`OBJECT_PAD`) and the gripper's collision box
    (``RobotDescription.gripper_box``). The boxes are exactly the MuJoCo collision geoms of
    :mod:`waitr_warp.model.mjcf` (the object's: its geom or, for a cylinder, the circumscribed prism).
    """
    from waitr_warp.scenes.scenario import UncertaintySpec

    ps = planner if planner is not None else PlannerSettings()
    cs = controller if controller is not None else ControllerSettings()
    object_pad = OBJECT_PAD if object_pad is None else float(object_pad)
    if not (math.isfinite(object_pad) and object_pad >= 0.0):
        raise ValueError(f"object_pad must be a finite length >= 0, got {object_pad}")
    if arm.n_q != L.NQ:
        raise ValueError(f"the kernels are laid out for {L.NQ} joints, got {arm.n_q}")
    device = device or wp.get_device().alias
    k_scale = np.asarray(ps.k_range if k_range is None else k_range, float)
    k_scale = np.broadcast_to(k_scale, (arm.n_q,) if k_scale.ndim < 2 else k_scale.shape).reshape(-1, arm.n_q).copy()
    if k_scale.shape[0] < 1 or not np.all(np.isfinite(k_scale)):
        raise ValueError(f"k_range must be finite, shape (n_q,) or (nkr, n_q), got {k_scale.shape}")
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
    boxes = [
        ("tray", T[:3, :3], T[:3, :3] @ np.asarray(arm.tray.center) + T[:3, 3], 0.5 * np.asarray(arm.tray.size, float)),
        ("object", Ro, co, ho + float(object_pad)),
        ("gripper", *arm.gripper_box_in_link()),
    ]
    for name, Rb, cb, hb in boxes:
        frames.append(arm.n_q - 1)
        mids.append(cb)
        gens.append(Rb @ np.diag(hb))
        balls.append(0.0)
        names.append(name)
    if len(frames) != L.NVOL:
        raise ValueError(f"{len(frames)} volumes, the arena layout has slots for {L.NVOL}")
    if intervals is None:
        ivs = [UncertaintySpec().intervals(arm)]
    elif isinstance(intervals, InertialIntervals):
        ivs = [intervals]
    else:
        ivs = list(intervals)
    if not ivs:
        raise ValueError("intervals: at least one parameter set is needed")
    for iv in ivs:
        if iv.n_bodies != arm.n_q + 1:
            raise ValueError(f"intervals have {iv.n_bodies} bodies, the extended arm {arm.n_q + 1}")
    m_mid, m_rad, c_mid, c_rad, i_mid, i_rad = _param_arrays(ivs, device)
    return ReachModel(
        intervals=ivs[0],
        intervals_all=ivs,
        planner=ps,
        controller=cs,
        m_mid=m_mid,
        m_rad=m_rad,
        c_mid=c_mid,
        c_rad=c_rad,
        i_mid=i_mid,
        i_rad=i_rad,
        armature=wp.array(arm.armature, dtype=wp.float64, device=device),
        gravity=arm.robot.gravity,
        u_lim=wp.array(arm.torque_limit, dtype=wp.float64, device=device),
        mu=float(arm.obj.mu),
        contact_radius=float(arm.obj.contact_radius),
        alpha_eps_dsigma=float(cs.alpha * cs.eps * (cs.sigma_M - cs.sigma_m)),
        # continuous joints keep their +-inf limits: the constraint kernel makes those rows never bind
        q_lo=wp.array(np.asarray(arm.lower, float), dtype=wp.float64, device=device),
        q_hi=wp.array(np.asarray(arm.upper, float), dtype=wp.float64, device=device),
        qd_lim=wp.array(arm.velocity_limit, dtype=wp.float64, device=device),
        arm=arm,
        rfix=wp.array(arm.joint_R, dtype=wp.mat33d, device=device),
        pfix=wp.array(arm.joint_p, dtype=wp.vec3d, device=device),
        kr=wp.array(k_scale, dtype=wp.float64, device=device),
        t_f=float(ps.t_final),
        eps_p=cs.eps_p,
        eps_v=cs.eps_v,
        k_r=float(cs.K_r),
        vol_frame=wp.array(np.array(frames, np.int32), dtype=wp.int32, device=device),
        vol_mid=wp.array(np.array(mids), dtype=wp.vec3d, device=device),
        vol_gen=wp.array(np.array(gens), dtype=wp.mat33d, device=device),
        vol_ball=np.array(balls),
        vol_names=names,
        taylor_order=int(taylor_order),
        device=device,
    )


def settings_with(
    planner: PlannerSettings | None = None, controller: ControllerSettings | None = None, **fields
) -> tuple[PlannerSettings, ControllerSettings]:
    """Copies of the settings with fields replaced by name (each name a field of PlannerSettings or
    ControllerSettings, e.g. ``t_final``, ``k_range``, ``V_M``); a scalar k_range is broadcast."""
    import dataclasses

    ps = planner if planner is not None else PlannerSettings()
    cs = controller if controller is not None else ControllerSettings()
    pf = {f.name for f in dataclasses.fields(PlannerSettings)}
    cf = {f.name for f in dataclasses.fields(ControllerSettings)}
    bad = sorted(set(fields) - pf - cf)
    if bad:
        raise TypeError(f"not a planner or controller setting: {', '.join(bad)}")
    p_kw = {k: v for k, v in fields.items() if k in pf}
    if "k_range" in p_kw:
        p_kw["k_range"] = tuple(np.broadcast_to(np.asarray(p_kw["k_range"], float), (L.NQ,)).tolist())
    return (dataclasses.replace(ps, **p_kw), dataclasses.replace(cs, **{k: v for k, v in fields.items() if k in cf}))


def model_with(
    arm: ExtendedArm, *, intervals=None, taylor_order: int = 3, object_pad: float | None = None, device=None, **fields
) -> ReachModel:
    """:func:`make_model` with default settings but the named fields replaced (see :func:`settings_with`);
    a ``k_range`` of shape (nkr, n_q) gives per-world boxes."""
    k_scale = fields.pop("k_range", None)
    ps, cs = settings_with(**fields)
    return make_model(
        arm, ps, cs, intervals=intervals, k_range=k_scale, taylor_order=taylor_order, object_pad=object_pad, device=device
    )


@dataclass
class ReachData:
    """Per-iteration state of ``nworld`` worlds: the arena and the per-interval outputs.

    Every per-interval array has the arena's first axis, ``nworld * n_t`` rows laid out world-major
    (row ``w * n_t + t``); :meth:`rows_of` gives a world's rows.

    Attributes:
        arena: PZ storage, (nworld * n_t, n_slots, nmono) (see waitr_warp.kernels.layout for the slots).
        nworld: worlds. n_t: time intervals over [0, t_f] per world. nmono: PZ term budget.
        dense_err: "" (off), "er" or "box": the tracking errors in the dense affine error layer (see ``make_data``).
        q0, qd0, qdd0: (nworld, n_q) initial desired states [rad, rad/s, rad/s^2].
        vol_gen: (nworld * n_t, n_vol) mat33d nominal world generators [m]; vol_box: (nworld * n_t, n_vol)
            vec3d box half-widths [m].
        wm: (nworld * n_t, n_q) model-mismatch bounds w_M [N m].
        con_sup: (nworld * n_t, NCON) sup over K of every constraint row (table: kernels/rows.py).
        block: CUDA threads per block of the per-(world, interval) kernels (trajectory, FK, volumes,
            PZ-RNEA, constraints): 0 spreads them over the GPU's SMs (see :func:`block_dim`), N > 0
            fixes it (256 is Warp's default). Ignored on the CPU; results are the same either way.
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
    nworld: int = 1
    dense_err: str = ""
    block: int = 0

    @property
    def n_rows(self) -> int:
        """Arena rows, nworld * n_t."""
        return self.nworld * self.n_t

    def rows_of(self, w: int) -> slice:
        """Arena rows of world w."""
        return slice(w * self.n_t, (w + 1) * self.n_t)

    def flags(self) -> dict:
        return read_arena(self.arena).flag_dict()


def make_data(
    m: ReachModel,
    n_t: int | None = None,
    nmono: int = REACH_NMONO,
    tol: float = 0.0,
    n_slots: int = L.N_SLOTS,
    nworld: int = 1,
    error_layer: bool | str = PLANNER.error_layer,
    layout: str = "auto",
    block: int = 0,
    dense_err: bool | str | None = None,
    **removed,
) -> ReachData:
    """Allocate the arena for ``nworld`` worlds x ``n_t`` intervals (default the planner settings'
    n_intervals) with ``nmono`` terms per PZ (fixed capacities). The tracking errors are radii by
    default; ``error_layer`` (``dense_err``: its deprecated alias) keeps them in the dense affine error
    layer (per PZ 14 generators affine in k, kernels/pz.py NE): "er" (or True) with the factors (e, r),
    r = e_dot + K_r e the controller's composite error (|e_j| <= eps_p, |r_j| <= eps = K_r eps_p, ARMOUR
    eq. 10), "box" with (e, e_dot) in their box (|e_dot_j| <= eps_v), "off" (or False / "") off.
    ``layout``: the arena's memory order ("auto": interleaved on CUDA, thread on the CPU; or one of
    ``arena.LAYOUTS``; "interleaved" coalesces a GPU warp's accesses; results are bitwise the same).
    ``block``: CUDA threads per block of the per-interval kernels (0: spread over the SMs; see
    :class:`ReachData`)."""
    reject_removed("make_data", removed)
    if block < 0 or block > 1024 or block % 32:
        raise ValueError(f"block must be 0 (spread over the SMs) or a multiple of 32 up to 1024, got {block}")
    dense_err = dense_mode(error_layer_alias(error_layer, dense_err, "make_data"))
    n_t = m.planner.n_intervals if n_t is None else n_t
    if n_t < 1:
        raise ValueError(f"n_t must be >= 1, got {n_t}")
    if nworld < 1:
        raise ValueError(f"nworld must be >= 1, got {nworld}")
    dev = m.device
    nv = int(m.vol_frame.shape[0])
    nr = nworld * n_t
    z = lambda: wp.zeros((nworld, m.n_q), dtype=wp.float64, device=dev)  # noqa: E731
    return ReachData(
        arena=make_arena(nr, n_slots, nmono, tol, device=dev, dense_err=bool(dense_err), layout=layout),
        n_t=n_t,
        nmono=nmono,
        nworld=nworld,
        dense_err=dense_err,
        block=int(block),
        q0=z(),
        qd0=z(),
        qdd0=z(),
        vol_gen=wp.zeros((nr, nv), dtype=wp.mat33d, device=dev),
        vol_box=wp.zeros((nr, nv), dtype=wp.vec3d, device=dev),
        n_slots=n_slots,
        wm=wp.zeros((nr, m.n_q), dtype=wp.float64, device=dev),
        con_sup=wp.zeros((nr, L.NCON), dtype=wp.float64, device=dev),
    )


def dense_mode(dense_err) -> str:
    """Normalise a ``dense_err`` setting: False / None / "" / "off" -> "", True -> "er", "er", "box"."""
    if dense_err is None or dense_err is False or dense_err in ("", "off"):
        return ""
    if dense_err is True:
        return "er"
    if dense_err in ("er", "box"):
        return dense_err
    raise ValueError(f"error_layer must be off, er or box (or a bool), got {dense_err!r}")


def _err_mode(m: ReachModel, d: ReachData) -> int:
    """The trajectory kernel's err_mode (0 radii, 1 dense (e, e_dot), 2 dense (e, r))."""
    if d.dense_err == "er":
        # the (e, r) factors need the bounds of ARMOUR eq. 10: eps_p = eps / K_r, eps_v = 2 eps
        if not abs(m.eps_v - 2.0 * m.k_r * m.eps_p) <= 1e-9 * max(m.eps_v, 1e-300):
            raise ValueError(
                f"error_layer='er' needs eps_v = 2 K_r eps_p, got eps_p {m.eps_p}, eps_v {m.eps_v}, "
                f"K_r {m.k_r}: use error_layer='box'"
            )
        return 2
    return int(d.dense_err == "box")


def set_initial_state(m: ReachModel, d: ReachData, q0, qd0=None, qdd0=None):
    """Copy the initial desired states to the device: (n_q,) for every world or (nworld, n_q) [rad,
    rad/s, rad/s^2]; None: zeros."""
    z = np.zeros(m.n_q)
    for dst, src in ((d.q0, q0), (d.qd0, z if qd0 is None else qd0), (d.qdd0, z if qdd0 is None else qdd0)):
        a = np.asarray(src, float)
        if a.shape not in ((m.n_q,), (d.nworld, m.n_q)) or not np.all(np.isfinite(a)):
            raise ValueError(f"initial state must be {m.n_q} finite numbers (or {d.nworld} rows of them), got {a!r}")
        a = np.ascontiguousarray(np.broadcast_to(a, (d.nworld, m.n_q)))
        wp.copy(dst, wp.array(a, dtype=wp.float64, device=m.device))


def block_dim(m: ReachModel, d: ReachData) -> int | None:
    """Threads per CUDA block for the kernels with one long serial thread per (world, interval).

    With Warp's default of 256, the 40 threads of one world fill one block on one SM and 100 worlds
    x 40 intervals fill 16 blocks, i.e. 16 of an H100's 132 SMs, each thread's local memory shared
    by 8 warps of one SM. ``d.block`` = 0 picks the smallest multiple of 32 (at most 256) that
    spreads the ``nworld * n_t`` threads over every SM; None on the CPU (no blocks)."""
    dev = wp.get_device(m.device)
    if not dev.is_cuda:
        return None
    return int(d.block) if d.block else spread_block(d.nworld * d.n_t, int(dev.sm_count))


def spread_block(n_threads: int, sm_count: int) -> int:
    """The smallest multiple of 32 in [32, 256] with ceil(n_threads / block) >= sm_count blocks
    when there are enough threads (one block per SM), else 32."""
    per_sm = -(-int(n_threads) // max(1, int(sm_count)))
    return int(min(256, max(32, 32 * -(-per_sm // 32))))


def _launch(m: ReachModel, d: ReachData, kernel, inputs: list, outputs: list):
    """One launch of ``kernel`` over (nworld, n_t), threads per block by :func:`block_dim`."""
    wp.launch(kernel, dim=(d.nworld, d.n_t), device=m.device, block_dim=block_dim(m, d), inputs=inputs, outputs=outputs)


def trajectory(m: ReachModel, d: ReachData):
    """Trajectory PZs (q, qd, qd_a, qdd_a) and cos/sin q per world and interval: one launch."""
    d.arena.flags.zero_()
    inputs = [m.kr, m.t_f, m.eps_p, m.eps_v, m.k_r, m.taylor_order, _err_mode(m, d), d.q0, d.qd0, d.qdd0]
    _launch(m, d, ktraj.trajectory_pz, inputs, [d.arena])


def fk(m: ReachModel, d: ReachData):
    """World rotations/origins of the link frames and the contact frame per world and interval."""
    _launch(m, d, kfk.fk_pz, [m.rfix, m.pfix, d.n_t], [d.arena])


def volumes(m: ReachModel, d: ReachData, gen_slot0: int = -1, res=None):
    """Occupancy zonotopes of the link capsules, the tray, the object and the gripper per world and interval.

    ``gen_slot0`` >= 0 keeps the rotated generators as sliceable PZs in arena slots gen_slot0 + 3 v + g
    and writes their k-independent buffer to ``res`` ((nworld * n_t, n_vol) vec3d), see ``volumes_pz``."""
    if res is None:
        if gen_slot0 >= 0:
            raise ValueError("gen_slot0 >= 0 needs a res array")
        res = wp.zeros((1, 1), dtype=wp.vec3d, device=m.device)
    inputs = [m.vol_frame, m.vol_mid, m.vol_gen, d.n_t, int(gen_slot0)]
    _launch(m, d, kfk.volumes_pz, inputs, [d.arena, d.vol_gen, d.vol_box, res])


def reach(m: ReachModel, d: ReachData, q0, qd0=None, qdd0=None):
    """All stages of the kinematic reachable set from the initial desired state(s)."""
    set_initial_state(m, d, q0, qd0, qdd0)
    trajectory(m, d)
    fk(m, d)
    volumes(m, d)


def interval_times(m: ReachModel, d: ReachData) -> np.ndarray:
    """(n_t, 2) start and end time of each interval [s] (the same for every world)."""
    e = np.linspace(0.0, m.t_f, d.n_t + 1)
    return np.stack([e[:-1], e[1:]], axis=1)


def rnea(m: ReachModel, d: ReachData):
    """PZ-RNEA (nominal and interval parameters): joint torques and the contact wrench per world and interval."""
    if d.n_slots < L.N_SLOTS:
        raise ValueError(f"the arena has {d.n_slots} slots, PZ-RNEA needs {L.N_SLOTS}")
    inputs = [m.rfix, m.pfix, m.gravity, m.m_mid, m.m_rad, m.c_mid, m.c_rad, m.i_mid, m.i_rad, m.armature, d.n_t]
    _launch(m, d, krnea.rnea_pz, inputs, [d.arena])


def constraints(m: ReachModel, d: ReachData):
    """Constraint PZs (separation, slip, tip, torque limits with the robust-input bound, joint limits)
    and their sup over the whole box K (``d.con_sup``, (nworld * n_t, NCON)): two launches."""
    inputs = [m.mu, m.contact_radius, m.u_lim, m.alpha_eps_dsigma, m.q_lo, m.q_hi, m.qd_lim, d.n_t]
    _launch(m, d, kcon.constraints_pz, inputs, [d.arena, d.wm])
    wp.launch(kcon.constraint_sup, dim=(d.nworld, d.n_t, L.NCON), device=m.device, inputs=[d.n_t, d.arena], outputs=[d.con_sup])


def reach_all(m: ReachModel, d: ReachData, q0, qd0=None, qdd0=None):
    """Every set of one planning iteration: trajectory, FK, volumes, PZ-RNEA, constraints."""
    reach(m, d, q0, qd0, qdd0)
    rnea(m, d)
    constraints(m, d)


#: names of the NCON constraint columns (the table: waitr_warp.kernels.rows)
CONSTRAINT_NAMES = list(ROWS.NAMES)


def screen(d: ReachData) -> np.ndarray:
    """Flattened rows r * NCON + c (arena row r = w * n_t + t) of the constraints that may bind
    somewhere in K (sup > 0), every world's, world-major.

    The others hold for every k and are dropped soundly before the optimizer sees them.
    """
    sup = d.con_sup.numpy()
    return np.flatnonzero(sup.ravel() > 0.0).astype(np.int32)


def split_rows(rows: np.ndarray, nworld: int, per_world: int) -> list:
    """Split sorted flattened rows into one array per world (``per_world`` flattened rows each)."""
    rows = np.asarray(rows)
    cuts = np.searchsorted(rows, np.arange(1, nworld) * per_world)
    return np.split(rows, cuts)


class ConstraintSlicer:
    """Evaluates the listed constraints and their Jacobian at k in one launch, into fixed buffers.

    ``nx`` slice points: with nx = 1 every row is sliced at the same k; with nx = nworld the rows of
    world w at ``k[w]`` (one launch and one copy for all worlds). The launch is recorded once
    (``record_cmd``) and replayed per call; on the CPU the slice point is written through a
    zero-copy view and the results are copied out, on CUDA they travel by pinned host buffers.
    ``jacobian=False``: values only (the re-check's slicers; ``__call__`` returns None for the
    Jacobian).
    """

    def __init__(self, m: ReachModel, d: ReachData, rows: np.ndarray, nx: int = 1, jacobian: bool = True):
        self.m, self.d = m, d
        self.jacobian = bool(jacobian)
        self.rows = wp.array(np.asarray(rows, np.int32), dtype=wp.int32, device=m.device)
        n = max(len(rows), 1)
        self.n = len(rows)
        self.x = wp.zeros((nx, m.n_q), dtype=wp.float64, device=m.device)
        self.val = wp.zeros(n, dtype=wp.float64, device=m.device)
        self.jac = wp.zeros((n, m.n_q), dtype=wp.float64, device=m.device)
        self._cpu = wp.get_device(m.device).is_cpu
        self._xv = self.x.numpy() if self._cpu else None
        self._cmd = None
        if self.n:
            self._cmd = wp.launch(
                kcon.slice_constraints,
                dim=self.n,
                device=m.device,
                record_cmd=True,
                inputs=[d.n_t, d.arena, self.x, self.rows, int(self.jacobian)],
                outputs=[self.val, self.jac],
            )

    def relaunch(self):
        """Slice at the points already in ``self.x`` (written there by a device kernel; no copy either way):
        the results stay in ``self.val`` / ``self.jac``."""
        if self._cmd is not None:
            self._cmd.launch()

    def __call__(self, k: np.ndarray):
        """Returns (values (n,), jacobian (n, n_q) or None) of sup h(k) for the rows; k (n_q,) or (nx, n_q)."""
        if self._cpu:
            self._xv[:] = k
        else:
            self.x.assign(np.ascontiguousarray(np.broadcast_to(np.asarray(k, float), self.x.shape)))
        if self._cmd is not None:
            self._cmd.launch()
        return self.val.numpy()[: self.n].copy(), self.jac.numpy()[: self.n].copy() if self.jacobian else None
