"""ARMTD's Model/Data on the engine's PZ arena: settings, link volumes, joint reachable sets, volumes,
self-intersection and obstacle constraints for a batch of worlds.

Model = device constants shared by every world (kinematics of the arm, the volumes, the settings);
Data = ``nworld``-first state (initial states, the k^a boxes, the arena laid out world-major, row
``w * n_t + t``, the collision and self-intersection buffers). Every stage is one launch over
``dim=(nworld, n_t)``: trajectory/JRS (``kernels/armtd.py``), FK and volumes (``kernels/fk.py``),
self-intersection rows (``kernels/armtd.py``), obstacle rows (``kernels/collision.py``).
"""

from __future__ import annotations

import functools
import math
import os
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import warp as wp

from waitr_warp.errors import InputError
from waitr_warp.kernels import armtd as karmtd
from waitr_warp.kernels import layout as L
from waitr_warp.model.robot import DATA, ExtendedArm, load_arm
from waitr_warp.reachability import collision as col
from waitr_warp.reachability import reach as R

FETCH = DATA / "fetch.toml"
#: the radius [m] of ARMTD's link cylinders in ``data/fetch.toml`` (the paper's Sec. V-A value)
LINK_RADIUS = 0.146


def fetch_arm(link_radius: float = LINK_RADIUS, cache_dir: str | Path | None = None) -> ExtendedArm:
    """The Fetch of ``data/fetch.toml`` with ARMTD's link cylinders of ``link_radius`` [m]: the planning
    volumes ([armtd] volumes) and the MuJoCo geoms that find crashes change together.

    The paper gives "cylinders of radius 0.146 m" (the default); the authors' public code buffers
    each obstacle by 0.146 / 2 = 0.073 m per axis, i.e. links of radius 0.073 m
    (docs/armtd.md, protocol section). Another radius writes a derived copy of the file
    into ``cache_dir`` (default: a per-user temporary folder) and loads it. Cached: a radius
    gives the same (read-only) arm object on every call."""
    if not (isinstance(link_radius, (int, float)) and math.isfinite(link_radius) and 0 < link_radius < 1):
        raise ValueError(f"link_radius = {link_radius!r}: must be a number in (0, 1) m")
    return _fetch_arm(float(link_radius), None if cache_dir is None else str(cache_dir))


@functools.lru_cache(maxsize=8)
def _fetch_arm(link_radius: float, cache_dir: str | None) -> ExtendedArm:
    if link_radius == LINK_RADIUS:
        return load_arm(FETCH)
    import tempfile

    text = FETCH.read_text()
    key = f"radius = {LINK_RADIUS}"
    n = text.count(key + " ") + text.count(key + ",")
    if n != 9:  # 6 MuJoCo cylinders + 3 planning volumes
        raise RuntimeError(f"{FETCH}: expected 9 link cylinders of {key}, found {n}")
    text = text.replace(key + " ", f"radius = {float(link_radius)!r} ").replace(key + ",", f"radius = {float(link_radius)!r},")
    d = Path(cache_dir) if cache_dir else Path(tempfile.gettempdir()) / "waitr_warp_fetch"
    d.mkdir(parents=True, exist_ok=True)
    out = d / f"fetch_r{float(link_radius):.4f}.toml"
    if not out.exists() or out.read_text() != text:
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(out)
    return load_arm(out)


#: half-space rows of a self-intersection pair: 2 x C(9, 2)
SELF_ROWS = 72


@dataclass(frozen=True)
class ArmtdSettings:
    """ARMTD's planning constants (paper, Sec. V-A 3): the only place their defaults live.

    Attributes:
        t_plan, t_final [s]: planning horizon and the time the plan is at rest; dt [s]: JRS interval.
        qd_lim [rad/s], qdd_lim [rad/s^2]: speed and acceleration limits of every joint.
        ka_center [rad/s^2]: centre of k^a; r_a1 [-], r_a2 [rad/s^2]: eq. 36,
            dk^a = max(r_a2, r_a1 |qd0|), clipped to [-qdd_lim, qdd_lim] by eq. 37.
        taylor_order: cos/sin Taylor order; nmono: PZ term budget.
        time_limit [s]: wall-time budget per iteration (default t_plan).
        sliced: obstacle constraints with the volumes' generators sliced at k and the cylinders'
            exact cross-section (``kernels.armtd.slice_obstacles_sliced``); False: the generators'
            k-dependence boxed over K and the square prism (``kernels.collision.slice_collision``).
        cube [m]: half-side of an axis-aligned cube swept along every volume (the authors' link
            volume: their obstacles buffered by ``buffer_dist / 2 * eye(3)``); added to each volume's
            k-independent box (``res`` and ``vol_box``) after every FK, so every obstacle and self row
            sees volume + cube (exactly the Minkowski sum). 0: none (the cylinders alone).
    """

    t_plan: float = 0.5
    t_final: float = 1.0
    dt: float = 0.01
    qd_lim: float = math.pi
    qdd_lim: float = math.pi / 3
    ka_center: float = 0.0
    r_a1: float = 1.0 / 3.0
    r_a2: float = math.pi / 24
    taylor_order: int = 3
    nmono: int = 8
    time_limit: float | None = None
    sliced: bool = True
    cube: float = 0.0

    def __post_init__(self):
        if not (isinstance(self.cube, (int, float)) and math.isfinite(self.cube) and 0 <= self.cube < 1):
            raise InputError("<settings>", "armtd.cube", self.cube, "must be a number in [0, 1) m")
        for name in ("t_plan", "t_final", "dt", "qd_lim", "qdd_lim", "r_a1", "r_a2"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError("<settings>", f"armtd.{name}", v, "must be a finite number > 0")
        if not self.t_plan < self.t_final:
            raise InputError("<settings>", "armtd.t_plan", self.t_plan, f"must be below t_final = {self.t_final}")
        n = self.t_final / self.dt
        if abs(n - round(n)) > 1e-9 or round(n) < 1 or round(n) > 1000:
            raise InputError("<settings>", "armtd.dt", self.dt, "t_final / dt must be a whole number in [1, 1000]")

    @property
    def n_intervals(self) -> int:
        return int(round(self.t_final / self.dt))

    def ka_box(self, qd0) -> tuple[np.ndarray, np.ndarray]:
        """(centre, half-width) of K^a per joint (eq. 36-37) at the current velocity qd0 (n_q,) [rad/s^2]."""
        dk = np.maximum(self.r_a2, self.r_a1 * np.abs(np.asarray(qd0, float)))
        lo = np.maximum(-self.qdd_lim, self.ka_center - dk)
        hi = np.minimum(self.qdd_lim, self.ka_center + dk)
        return 0.5 * (lo + hi), 0.5 * (hi - lo)


@dataclass(frozen=True)
class Volume:
    """A cylinder of ``radius`` [m] around the segment a -> b [m] in the frame of joint ``frame`` (the
    package's frame, joint about z). Planned as its circumscribed square prism (3 generators)."""

    name: str
    frame: int
    a: np.ndarray
    b: np.ndarray
    radius: float

    def prism(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre (3,), generators (3, 3) as columns): the square prism circumscribing the cylinder."""
        u = self.b - self.a
        h = np.linalg.norm(u)
        u = u / h
        ref = np.array([1.0, 0, 0]) if abs(u[0]) < 0.9 else np.array([0, 1.0, 0])
        e1 = ref - (ref @ u) * u
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        return 0.5 * (self.a + self.b), np.column_stack([0.5 * h * u, self.radius * e1, self.radius * e2])


def load_volumes(arm: ExtendedArm) -> tuple[list, list]:
    """ARMTD's volumes and self-intersection pairs from the ``[armtd]`` table of the robot's TOML."""
    src = arm.robot.source
    try:
        d = tomllib.loads(Path(src).read_bytes().decode("utf-8-sig"))
    except OSError as e:
        raise InputError(src, "armtd", None, f"cannot read the robot description: {e}") from None
    t = d.get("armtd")
    if not isinstance(t, dict) or not isinstance(t.get("volumes"), list) or not t["volumes"]:
        raise InputError(src, "armtd.volumes", t, "missing: ARMTD needs [armtd] volumes = [{name, link, a, b, radius}]")
    links = {j.child: i for i, j in enumerate(arm.robot.joints)}
    vols = []
    for i, v in enumerate(t["volumes"]):
        w = f"armtd.volumes[{i}]"
        if not isinstance(v, dict):
            raise InputError(src, w, v, "expected a table {name, link, a, b, radius}")
        if v.get("link") not in links:
            raise InputError(src, f"{w}.link", v.get("link"), f"not a link of the arm ({', '.join(links)})")
        f = links[v["link"]]
        Ra = arm.robot.joints[f].axis_R
        pts = []
        for key in ("a", "b"):
            x = v.get(key)
            if not (isinstance(x, list) and len(x) == 3 and all(isinstance(c, (int, float)) for c in x)):
                raise InputError(src, f"{w}.{key}", x, "expected a list of 3 numbers [m]")
            pts.append(Ra.T @ np.asarray(x, float))
        r = v.get("radius")
        if not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
            raise InputError(src, f"{w}.radius", r, "must be a finite number > 0 [m]")
        if np.linalg.norm(pts[1] - pts[0]) < 1e-9:
            raise InputError(src, f"{w}.b", v.get("b"), "must differ from a")
        vols.append(Volume(str(v.get("name", f"volume_{i}")), f, pts[0], pts[1], float(r)))
    names = [v.name for v in vols]
    pairs = []
    for i, p in enumerate(t.get("self_pairs", [])):
        if not (isinstance(p, list) and len(p) == 2 and all(x in names for x in p) and p[0] != p[1]):
            raise InputError(src, f"armtd.self_pairs[{i}]", p, f"expected two different volume names of {names}")
        pairs.append((names.index(p[0]), names.index(p[1])))
    if len(vols) + len(pairs) > L.NVOL:
        raise InputError(src, "armtd.volumes", len(vols), f"volumes + self pairs must fit the {L.NVOL} arena slots")
    return vols, pairs


@dataclass
class ArmtdModel:
    """Device constants of ARMTD for one arm.

    Attributes:
        arm: the robot (kinematics, limits). settings: ArmtdSettings. volumes: list of Volume.
        pairs: (n_p, 2) int self-intersection volume pairs. reach: the engine's ReachModel (rfix, pfix,
            vol_frame, vol_mid, vol_gen, vol_ball zeros; no dynamics fields).
        pair_a, pair_b: (n_p,) int32 device copies of ``pairs``.
        q_lo, q_hi: (n_q,) position limits [rad] (+-inf: continuous). qd_lim: (n_q,) [rad/s].
        diff_slot: arena slot of self pair 0's difference PZ (VOLC + n_vol).
        gen_slot: arena slot of volume 0's first kept generator PZ (volume v, generator g at
            gen_slot + 3 v + g); n_slots: arena slots (the FK layout plus 3 per volume).
    """

    arm: ExtendedArm
    settings: ArmtdSettings
    volumes: list
    pairs: np.ndarray
    reach: R.ReachModel
    pair_a: wp.array
    pair_b: wp.array
    q_lo: np.ndarray
    q_hi: np.ndarray
    qd_lim: np.ndarray
    diff_slot: int
    gen_slot: int = int(L.N_SLOTS_FK)

    @property
    def n_slots(self) -> int:
        return self.gen_slot + 3 * len(self.volumes)

    @property
    def n_q(self) -> int:
        return self.arm.n_q

    @property
    def device(self) -> str:
        return self.reach.device


def make_model(arm: ExtendedArm | None = None, settings: ArmtdSettings | None = None, device=None) -> ArmtdModel:
    """ARMTD's model of ``arm`` (default: the Fetch of ``data/fetch.toml``)."""
    arm = load_arm(FETCH) if arm is None else arm
    s = ArmtdSettings() if settings is None else settings
    if arm.n_q != L.NQ:
        raise ValueError(f"the kernels are laid out for {L.NQ} joints, got {arm.n_q}")
    device = device or wp.get_device().alias
    vols, pairs = load_volumes(arm)
    mids, gens = zip(*(v.prism() for v in vols))
    rm = R.ReachModel(
        arm=arm,
        rfix=wp.array(arm.joint_R, dtype=wp.mat33d, device=device),
        pfix=wp.array(arm.joint_p, dtype=wp.vec3d, device=device),
        kr=wp.zeros((1, arm.n_q), dtype=wp.float64, device=device),
        t_f=float(s.t_final),
        eps_p=0.0,
        eps_v=0.0,
        k_r=0.0,
        vol_frame=wp.array(np.array([v.frame for v in vols], np.int32), dtype=wp.int32, device=device),
        vol_mid=wp.array(np.array(mids), dtype=wp.vec3d, device=device),
        vol_gen=wp.array(np.array(gens), dtype=wp.mat33d, device=device),
        vol_ball=np.zeros(len(vols)),
        vol_names=[v.name for v in vols],
        taylor_order=int(s.taylor_order),
        device=device,
    )
    pa = np.array([p[0] for p in pairs] or [0], np.int32)[: len(pairs)]
    pb = np.array([p[1] for p in pairs] or [0], np.int32)[: len(pairs)]
    return ArmtdModel(
        arm=arm,
        settings=s,
        volumes=vols,
        pairs=np.array(pairs, int).reshape(-1, 2),
        reach=rm,
        pair_a=wp.array(pa, dtype=wp.int32, device=device),
        pair_b=wp.array(pb, dtype=wp.int32, device=device),
        q_lo=np.asarray(arm.lower, float),
        q_hi=np.asarray(arm.upper, float),
        qd_lim=np.full(arm.n_q, float(s.qd_lim)),
        diff_slot=int(L.VOLC) + len(vols),
    )


@dataclass
class ArmtdData:
    """Per-iteration state of ``nworld`` worlds.

    Attributes:
        rd: the engine's ReachData (arena (nworld * n_t, n_slots, nmono), vol_gen / vol_box
            (nworld * n_t, n_vol)). res: (nworld * n_t, n_vol) vec3d k-independent buffer of the
            sliced volumes [m] (``volumes_pz`` with kept generators).
        q0, qd0: (nworld, n_q) numpy initial states [rad, rad/s]; ca, dka: (nworld, n_q) K^a centre and
            half-width [rad/s^2] (host copies; device copies in ca_dev / dka_dev).
        cd: obstacle CollisionData (pairs (row, volume, obstacle)); sd: self-intersection
            CollisionData (pairs (row, self pair, 0), rows of ``kernels.armtd.build_self``).
    """

    rd: R.ReachData
    nworld: int
    q0: np.ndarray
    qd0: np.ndarray
    ca: np.ndarray
    dka: np.ndarray
    ca_dev: wp.array
    dka_dev: wp.array
    res: wp.array = None
    cd: col.CollisionData = None
    sd: col.CollisionData = None

    @property
    def n_t(self) -> int:
        return self.rd.n_t


def _self_data(m: ArmtdModel, n_t: int, nworld: int) -> col.CollisionData:
    dev, n_p = m.device, max(len(m.pairs), 1)
    shape = (nworld * n_t, n_p, 1)
    z3 = wp.zeros((nworld, 1), dtype=wp.vec3d, device=dev)
    return col.CollisionData(
        n_t=n_t,
        n_v=n_p,
        n_o=1,
        max_rows=SELF_ROWS,
        obs_c=z3,
        obs_h=z3,
        ball=wp.zeros(n_p, dtype=wp.float64, device=dev),
        A=wp.zeros(shape + (SELF_ROWS,), dtype=wp.vec3d, device=dev),
        b=wp.zeros(shape + (SELF_ROWS,), dtype=wp.float64, device=dev),
        n_rows=wp.zeros(shape, dtype=wp.int32, device=dev),
        need=wp.zeros(shape, dtype=wp.int32, device=dev),
        active=wp.zeros(shape, dtype=wp.int32, device=dev),
        aabb_active=wp.zeros(shape, dtype=wp.int32, device=dev),
        nworld=nworld,
        obs_n=wp.ones(nworld, dtype=wp.int32, device=dev),
        obs_count=np.full(nworld, 1 if len(m.pairs) else 0, np.int32),
    )


def make_data(m: ArmtdModel, obstacles, nworld: int = 1, max_obstacles: int | None = None) -> ArmtdData:
    """Allocate the arena and buffers; ``obstacles``: one world's list of boxes (nworld 1) or one list
    per world (Obstacle objects or (center, size) pairs [m])."""
    n_t = m.settings.n_intervals
    rd = R.make_data(m.reach, n_t=n_t, nmono=m.settings.nmono, n_slots=m.n_slots, nworld=nworld)
    z = np.zeros((nworld, m.n_q))
    d = ArmtdData(
        rd=rd,
        nworld=nworld,
        q0=z.copy(),
        qd0=z.copy(),
        ca=z.copy(),
        dka=z.copy(),
        ca_dev=wp.zeros((nworld, m.n_q), dtype=wp.float64, device=m.device),
        dka_dev=wp.zeros((nworld, m.n_q), dtype=wp.float64, device=m.device),
        res=wp.zeros((nworld * n_t, len(m.volumes)), dtype=wp.vec3d, device=m.device),
    )
    d.cd = col.make_collision_data(m.reach, rd, obstacles, max_obstacles=max_obstacles)
    d.sd = _self_data(m, n_t, nworld)
    return d


def set_state(m: ArmtdModel, d: ArmtdData, q0, qd0):
    """Initial states (n_q,) or (nworld, n_q) [rad, rad/s] and the K^a boxes they imply (eq. 36-37)."""
    shape = (d.nworld, m.n_q)
    q0 = np.ascontiguousarray(np.broadcast_to(np.asarray(q0, float), shape))
    qd0 = np.ascontiguousarray(np.broadcast_to(np.asarray(qd0, float), shape))
    if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(qd0))):
        raise ValueError("initial state must be finite")
    d.q0[:], d.qd0[:] = q0, qd0
    d.ca[:], d.dka[:] = m.settings.ka_box(qd0)
    R.set_initial_state(m.reach, d.rd, q0, qd0)
    d.ca_dev.assign(d.ca)
    d.dka_dev.assign(d.dka)


def reach(m: ArmtdModel, d: ArmtdData, q0, qd0, times: dict | None = None, half_spaces: bool | None = None):
    """JRS (cos/sin per joint), FK, volumes, self-intersection rows and obstacle rows of every world.

    ``half_spaces``: the boxed obstacle half-space rows of every pair (default: only with
    ``settings.sliced`` False; the sliced constraints read only the screening flags, so pairs the
    axis-aligned test separates then get no boxed rows).

    ``times``, when given, receives the wall time [s] of the sets ("sets": JRS, FK, volumes, self
    rows) and of the obstacle half-spaces with their screening flags ("screen")."""
    t0 = time.perf_counter()
    set_state(m, d, q0, qd0)
    rd, s = d.rd, m.settings
    rd.arena.flags.zero_()
    wp.launch(
        karmtd.armtd_trajectory_pz,
        dim=(d.nworld, rd.n_t),
        device=m.device,
        inputs=[float(s.t_plan), float(s.t_final), int(s.taylor_order), rd.q0, rd.qd0, d.ca_dev, d.dka_dev],
        outputs=[rd.arena],
    )
    R.fk(m.reach, rd)
    R.volumes(m.reach, rd, m.gen_slot, d.res)
    if s.cube > 0:  # the authors' cube swept along each volume: Minkowski sum with its axis-aligned box
        for a in (d.res, rd.vol_box):
            a.assign(a.numpy() + s.cube)
    if len(m.pairs):
        sd = d.sd
        wp.launch(
            karmtd.build_self,
            dim=(d.nworld, rd.n_t),
            device=m.device,
            inputs=[m.pair_a, m.pair_b, rd.n_t, int(L.VOLC), m.diff_slot, rd.vol_gen, rd.vol_box],
            outputs=[rd.arena, sd.A, sd.b, sd.n_rows, sd.need, sd.active],
        )
    t1 = time.perf_counter()
    col.build(m.reach, rd, d.cd, far_rows=(not s.sliced) if half_spaces is None else bool(half_spaces))
    if times is not None:
        times["sets"], times["screen"] = t1 - t0, time.perf_counter() - t1


class SlicedObstacleSlicer:
    """Obstacle constraints with the generators sliced at k (``kernels.armtd.slice_obstacles_sliced``),
    the face of ``collision.CollisionSlicer`` (``n``, ``launch``, ``__call__(k) -> (values, jacobian)``)
    over the same flattened pairs of ``d.cd``; h < 0 certifies the pair at k."""

    def __init__(self, m: ArmtdModel, d: ArmtdData, rows: np.ndarray, nx: int = 1):
        self.m, self.d = m, d
        rows = np.asarray(rows, np.int32).ravel()
        if len(rows) and (rows.min() < 0 or rows.max() >= d.cd.n_pairs):
            raise ValueError(f"pair indices must lie in [0, {d.cd.n_pairs})")
        self.n = len(rows)
        n, dev = max(self.n, 1), m.device
        self.rows = wp.array(rows if self.n else np.zeros(1, np.int32), dtype=wp.int32, device=dev)
        self.x = wp.zeros((nx, m.n_q), dtype=wp.float64, device=dev)
        self.val = wp.zeros(n, dtype=wp.float64, device=dev)
        self.jac = wp.zeros((n, m.n_q), dtype=wp.float64, device=dev)
        # on the CPU the slice point is written through a zero-copy view; launches are recorded once
        # per mode (``record_cmd``) and replayed (a plain wp.launch packs every argument each call)
        self._xv = self.x.numpy() if wp.get_device(dev).is_cpu else None
        self._cmds = {}
        # per-row fixed candidate normals (:meth:`fix`) and the candidate of each value (:meth:`candidates`)
        self.fixed = wp.full(n, -1, dtype=wp.int32, device=dev)
        self.cand = wp.full(n, -1, dtype=wp.int32, device=dev)
        self.use_fixed = 0

    def _record(self, mode: int):
        d, cd = self.d, self.d.cd
        return wp.launch(
            karmtd.slice_obstacles_sliced,
            dim=self.n,
            device=self.m.device,
            record_cmd=True,
            inputs=[
                d.n_t,
                cd.n_v,
                cd.n_o,
                int(L.VOLC),
                self.m.gen_slot,
                d.rd.arena,
                d.res,
                cd.obs_c,
                cd.obs_h,
                self.x,
                self.rows,
                mode,
                self.fixed,
                self.use_fixed,
            ],
            outputs=[self.val, self.jac, self.cand],
        )

    def candidates(self) -> np.ndarray:
        """(n,) int: the candidate normal of each row's last value (a * 16 + b, ``kernels.armtd``)."""
        return self.cand.numpy()[: self.n].copy()

    def fix(self, cand: np.ndarray | None):
        """Evaluate each row at its one candidate normal ``cand`` (n,) from now on (values and Jacobian
        modes; the re-check's sign mode always searches): a smooth row h_fixed(k) >= h(k), so
        h_fixed <= 0 still certifies the pair. None: back to the search over all candidates."""
        self.use_fixed = 0 if cand is None else 1
        if cand is not None:
            c = np.asarray(cand, np.int32).ravel()
            if c.shape != (self.n,):
                raise ValueError(f"fix: {c.shape[0]} candidates for {self.n} rows")
            if self.n:
                self.fixed.assign(c)
        self._cmds = {}

    def launch(self, k: np.ndarray, jac: bool | int = True):
        """One launch over every row at k ((n_q,) or (nx, n_q)): values, and the Jacobian with ``jac``
        (the kernel's need_jac: 1/True, 0/False, or 2: certificate signs only, see :meth:`signs`)."""
        if self._xv is not None:
            self._xv[:] = k
        else:
            self.x.assign(np.ascontiguousarray(np.broadcast_to(np.asarray(k, float), self.x.shape)))
        if self.n:
            mode = int(jac)
            cmd = self._cmds.get(mode)
            if cmd is None:
                cmd = self._cmds[mode] = self._record(mode)
            cmd.launch()

    def __call__(self, k: np.ndarray):
        """(values (n,) [m], Jacobian (n, n_q) [m]) at k."""
        self.launch(k)
        return self.val.numpy()[: self.n].copy(), self.jac.numpy()[: self.n].copy()

    def values(self, k: np.ndarray) -> np.ndarray:
        """Values (n,) [m] at k only (the Jacobian is not computed: about half the kernel's work)."""
        self.launch(k, jac=False)
        return self.val.numpy()[: self.n].copy()

    def signs(self, k: np.ndarray) -> np.ndarray:
        """(n,) [m] for the re-check: < 0 exactly where :meth:`values` is < 0 (the search stops at the
        first certifying normal, so a negative entry may be above the full value), otherwise the value."""
        self.launch(k, jac=2)
        return self.val.numpy()[: self.n].copy()


class SlicedSelfSlicer(SlicedObstacleSlicer):
    """Self-intersection constraints with both volumes sliced at k (``kernels.armtd.slice_self_sliced``)
    over the flattened pairs of ``d.sd`` (r * n_p + p); h < 0 certifies the pair at k."""

    def __init__(self, m: ArmtdModel, d: ArmtdData, rows: np.ndarray, nx: int = 1):
        rows = np.asarray(rows, np.int32).ravel()
        if len(rows) and (rows.min() < 0 or rows.max() >= d.sd.n_pairs):
            raise ValueError(f"pair indices must lie in [0, {d.sd.n_pairs})")
        super().__init__(m, d, np.zeros(0, np.int32), nx)
        self.n = len(rows)
        self.rows = wp.array(rows if self.n else np.zeros(1, np.int32), dtype=wp.int32, device=m.device)
        self.val = wp.zeros(max(self.n, 1), dtype=wp.float64, device=m.device)
        self.jac = wp.zeros((max(self.n, 1), m.n_q), dtype=wp.float64, device=m.device)

    def fix(self, cand):
        if cand is not None:
            raise NotImplementedError("fixed normals exist for the obstacle rows only")

    def _record(self, mode: int):
        m, d = self.m, self.d
        return wp.launch(
            karmtd.slice_self_sliced,
            dim=self.n,
            device=m.device,
            record_cmd=True,
            inputs=[m.pair_a, m.pair_b, int(L.VOLC), m.gen_slot, d.n_t, d.rd.arena, d.res, self.x, self.rows, mode],
            outputs=[self.val, self.jac],
        )
