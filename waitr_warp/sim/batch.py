"""Batched simulation of many arm worlds with MuJoCo-Warp, and the choice between it and MuJoCo C.

:class:`BatchSim` steps ``nworld`` worlds together (one ``mujoco_warp.step`` per step; on CUDA one
captured CUDA graph launch) and fills, per world, the measurements of
:meth:`waitr_warp.sim.world.SimWorld.report` (object slip, tilt, gap; contacts; limit breaches).

One model for all worlds
    MuJoCo-Warp steps nworld copies of ONE ``mujoco_warp.Model``; a field whose spec begins with ``"*"``
    may carry a leading per-world dimension (obstacle ``geom_*``, sampled inertial ``body_*``, ``qpos0``).
    :meth:`BatchSim.from_worlds` pads every world's obstacles to one count with placeholder boxes (1 mm
    cubes 10 m below the floor), compiles each world's MJCF with MuJoCo C and batches exactly the fields
    that differ; a batch that differs in a field that cannot be batched (contact bits, geom types,
    sizes, the option struct) raises ValueError naming the fields. Static geoms get their world pose
    once, when the data is made, so each world's obstacle ``geom_xpos`` / ``geom_xmat`` (mujoco-warp
    >= 4.2: ``geom_xquat``) is written into the data too; >= 4.2 has quaternions only, so
    :attr:`BatchSim.xmat` / ``site_xmat`` are filled from them.

Precision
    MuJoCo-Warp computes in float32 (MuJoCo C in float64), and clamps the solver tolerance to >= 1e-6.
    tests/test_batch_sim.py measures the agreement with MuJoCo C on the same world, state and torques.

Backend choice
    :func:`pick_backend`: "mujoco" (one ``mj_step`` per world in a loop) or "mujoco_warp"
    (:class:`BatchSim`), measured (``measure=True``) or by the rule below; :func:`make_batch` builds
    either behind one interface (:class:`LoopSim`: a list of :class:`SimWorld`).
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from typing import Sequence

import mujoco
import numpy as np

from waitr_warp.model.mjcf import obstacle_list, world_mjcf
from waitr_warp.model.robot import ExtendedArm

from .world import SimWorld, StepReport, bind_model_indices, limit_breaches, obstacle_contacts

BACKENDS = ("mujoco", "mujoco_warp")

# placeholder obstacle boxes that pad a world's obstacle list (far below the floor, never touched)
PLACEHOLDER_CENTER = np.array([0.0, 0.0, -10.0])
PLACEHOLDER_SIZE = np.array([1e-3, 1e-3, 1e-3])

# Model fields that may differ between worlds but are never read by mujoco_warp.step (keyframes).
_IGNORED_FIELDS = {"key_qpos", "key_qvel", "key_act", "key_time", "key_ctrl", "key_mpos", "key_mquat"}

# MjModel's bounding-volume trees (one per body, mesh and flex, nodes in the bvh_* arrays): mujoco-warp >= 4.2
# copies them without a per-world dimension but reads only the mesh and flex trees (its broadphase uses the
# per-world geom_aabb). The world body's tree spans the obstacles and differs between worlds, so body-tree
# nodes are left out of the comparison; should its Model ever carry body_bvhadr, none is (_unread_bvh_nodes).
_BVH_FIELDS = ("bvh_child", "bvh_nodeid", "bvh_aabb", "bvh_depth")

# Backend rule, world-steps per second of the default scenario (benchmarks/bench_batch_sim.py,
# `time_backends(n, "cpu", steps=20)` after a warm-up call; 2-core AMD EPYC, shared, +-40 % run to run;
# MuJoCo 4.0.1, mujoco-warp 4.0.0, warp 1.19). A MuJoCo-Warp CPU step costs ~10-20 ms up to ~32 worlds
# (launch overhead), then ~80 us per world (MuJoCo C: ~25 us); MuJoCo C steps alone at 30-60k whatever
# nworld. With reports (one Warp launch since 2026-12-16, sim/measure.py; measured 2026-12-17):
#
#   nworld                      8      64     256    512
#   MuJoCo C, step + report    -    22-27k   27k    26k
#   MuJoCo-Warp CPU, + reports 0.9k 5.5-5.8k 11.6k  13.2k
#
# So on CPU MuJoCo C is the faster at every size, with or without reports.
CPU_MIN_NWORLD_REPORT = None  # never
CPU_MIN_NWORLD_STEP = None  # never
# CUDA: NOT measured for this model in this work (no GPU here). Estimated from DESIGN.md's H100
# numbers for a smaller model (one world with a CUDA graph 3,900 steps/s, flat in nworld up to
# thousands): with reports MuJoCo-Warp beats MuJoCo C's ~2-3k world-steps/s from a few worlds on;
# stepping alone, from a few tens. pick_backend(measure=True) or benchmarks/bench_batch_sim.py
# --device cuda:0 measures it on the machine at hand.
CUDA_MIN_NWORLD_REPORT = 4
CUDA_MIN_NWORLD_STEP = 32


def pad_obstacles(obstacles, n: int) -> list:
    """The (center, size) boxes of ``obstacles`` followed by placeholder boxes up to ``n`` in all."""
    obs = obstacle_list(obstacles)
    if len(obs) > n:
        raise ValueError(f"{len(obs)} obstacles do not fit into {n} slots")
    return obs + [(PLACEHOLDER_CENTER.copy(), PLACEHOLDER_SIZE.copy()) for _ in range(n - len(obs))]


def _mjw():
    import mujoco_warp as mjw

    return mjw


def _field_specs():
    from mujoco_warp._src import types, warp_util

    return {f.name: f.type for f in dataclasses.fields(types.Model) if warp_util.is_array_spec(f.type)}


def _unread_bvh_nodes(m: mujoco.MjModel, specs: dict) -> np.ndarray:
    """(nbvh,) bool: the bvh_* nodes mujoco_warp never reads, i.e. those of body trees only (see
    _BVH_FIELDS); none when its Model has a body_bvhadr field."""
    unread = np.zeros(m.nbvh, bool)
    if "body_bvhadr" in specs:
        return unread
    for adr, num in zip(m.body_bvhadr, m.body_bvhnum):
        if adr >= 0:
            unread[adr : adr + num] = True
    for adr_f, num_f in (("mesh_bvhadr", "mesh_bvhnum"), ("flex_bvhadr", "flex_bvhnum")):
        for adr, num in zip(getattr(m, adr_f), getattr(m, num_f)):
            if adr >= 0:  # a node of a mesh or flex tree is read, whatever else it belongs to
                unread[adr : adr + num] = False
    return unread


def batched_fields(models: Sequence[mujoco.MjModel]) -> tuple[list[str], list[str]]:
    """Model fields that differ across ``models``: (batchable by MuJoCo-Warp, not batchable).

    Compared: the array fields ``mujoco_warp.Model`` copies from the MjModel by name, less the keyframes
    (the step never reads them) and the body-tree nodes of the bvh_* fields (_BVH_FIELDS)."""
    specs = _field_specs()
    ok, bad = [], []
    m0 = models[0]
    unread = [_unread_bvh_nodes(m, specs) for m in models]
    for name, spec in specs.items():
        a0 = getattr(m0, name, None)
        if not isinstance(a0, np.ndarray) or name in _IGNORED_FIELDS:
            continue
        for k, m in enumerate(models[1:], 1):
            a = getattr(m, name)
            if a.shape != a0.shape:
                differ = True
            elif name in _BVH_FIELDS:  # bvh_aabb: the nbvhstatic first nodes only
                n = len(a0)
                differ = (
                    unread[k].shape != unread[0].shape
                    or not np.array_equal(unread[k], unread[0])
                    or not np.array_equal(a[~unread[0][:n]], a0[~unread[0][:n]])
                )
            else:
                differ = not np.array_equal(a, a0)
            if differ:
                (ok if getattr(spec, "shape", ("",))[0] == "*" else bad).append(name)
                break
    return ok, bad


def _check_same_structure(models: Sequence[mujoco.MjModel]):
    m0 = models[0]
    for k, m in enumerate(models[1:], 1):
        for size in ("nq", "nv", "nu", "nbody", "ngeom", "nsite", "njnt", "npair", "nexclude", "neq"):
            if getattr(m, size) != getattr(m0, size):
                raise ValueError(
                    f"world {k}: {size} = {getattr(m, size)} but world 0 has {getattr(m0, size)}: "
                    f"MuJoCo-Warp batches copies of one model (pad obstacles with pad_obstacles)"
                )
        opt = "timestep integrator cone impratio solver iterations ls_iterations noslip_iterations tolerance"
        for f in (opt + " disableflags enableflags gravity").split():
            if not np.array_equal(getattr(m.opt, f), getattr(m0.opt, f)):
                raise ValueError(f"world {k}: opt.{f} differs from world 0's (one option struct per batch)")


def _per_world(arm: ExtendedArm, nw: int, q0s, params) -> tuple[np.ndarray, list]:
    """(nw, n_q) start configurations [rad] (zeros when None) and nw inertial parameter sets (None: nominal)."""
    q0s = np.zeros((nw, arm.n_q)) if q0s is None else np.broadcast_to(np.asarray(q0s, float), (nw, arm.n_q))
    return q0s, [None] * nw if params is None else list(params)


def _quat2mat(q) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(q, float))
    return out.reshape(3, 3)


class BatchSim:
    """``nworld`` worlds of the arm, tray, free object and box obstacles, stepped by MuJoCo-Warp.

    Args:
        arm: the extended arm the worlds were built from (joint names, object shape, limits).
        models: one MjModel or MJCF string per world, all of the same structure (same geoms: pad the
            obstacles, see :meth:`from_worlds`); fields that differ are batched per world.
        device: Warp device ("cpu", "cuda:0", ...).
        q0: (nworld, n_q) or (n_q,) initial arm configurations [rad] (each model's keyframe "q0" if
            None, see :meth:`start_q`).
        nconmax: contacts per world to allocate (all worlds share ``nconmax * nworld``).
        njmax: constraint rows per world (3 per elliptic condim-3 contact).
        graph: capture one step as a CUDA graph (default: on CUDA devices; never on CPU).
    Attributes:
        nworld, n_q, device, model (host MjModel of world 0), models (host MjModels),
        batched (names of the per-world model fields), mw / dw (``mujoco_warp`` Model / Data),
        xmat (nworld, nbody) / site_xmat (nworld, nsite) Warp mat33 arrays of body / site rotations
        (dw's own with mujoco-warp 4.0; with >= 4.2, which has quaternions only, filled from them by
        :meth:`update_rotations` after each kinematics call),
        time (nworld,) [s] (float64, counted on the host), tau (nworld, n_q) last torques [N m],
        compile_s (first-step time, kernel compile included [s]), overflow (an overflow was flagged).
    """

    def __init__(
        self,
        arm: ExtendedArm,
        models,
        device: str = "cpu",
        q0=None,
        nconmax: int = 48,
        njmax: int = 96,
        graph: bool | None = None,
    ):
        import warp as wp

        mjw = _mjw()
        self.arm = arm
        self.n_q = arm.n_q
        self.models = [mujoco.MjModel.from_xml_string(m) if isinstance(m, str) else m for m in models]
        if not self.models:
            raise ValueError("BatchSim needs at least one world")
        _check_same_structure(self.models)
        self.batched, bad = batched_fields(self.models)
        if bad:
            raise ValueError(f"worlds differ in model fields MuJoCo-Warp cannot batch: {bad}")
        self.nworld = nw = len(self.models)
        self.model = m = self.models[0]
        self.device = str(wp.get_device(device))
        self._wp = wp
        self._host = mujoco.MjData(m)  # scratch for rest states (kinematics only: same for all worlds)
        bind_model_indices(self, m, arm)
        self._lower, self._upper = arm.lower, arm.upper
        self._vlim, self._tlim = arm.velocity_limit, arm.torque_limit
        self.tau = np.zeros((nw, self.n_q))
        self.time = np.zeros(nw)
        self.overflow = False
        self._cuda = wp.get_device(device).is_cuda
        self._use_graph = self._cuda if graph is None else bool(graph and self._cuda)
        self._graph = None
        with wp.ScopedDevice(device):
            self.mw = mjw.put_model(m, batch_sizes={f: nw for f in self.batched})
            specs = _field_specs()
            for f in self.batched:
                arr = getattr(self.mw, f)
                vals = np.stack([np.asarray(getattr(mm, f)) for mm in self.models])
                tail = tuple(getattr(specs[f].dtype, "_shape_", ()))
                arr.assign(vals.reshape(tuple(arr.shape) + tail).astype(arr.numpy().dtype))
            mujoco.mj_forward(m, self._host)
            self.dw = mjw.put_data(m, self._host, nworld=nw, nconmax=nconmax, njmax=njmax)
            # mujoco-warp >= 4.2 keeps orientations as quaternions only: fill our own matrices
            self._quat_only = not hasattr(self.dw, "xmat")
            if self._quat_only:
                self.xmat = wp.zeros((nw, m.nbody), dtype=wp.mat33)
                self.site_xmat = wp.zeros((nw, m.nsite), dtype=wp.mat33)
            else:
                self.xmat, self.site_xmat = self.dw.xmat, self.dw.site_xmat
            self._set_static_geoms()
        q0 = np.stack([self.start_q(w) for w in range(nw)]) if q0 is None else q0
        self.reset(q0)
        # first step compiles the kernels (seconds per module when cold); then capture the graph
        t = time.perf_counter()
        saved = self._save()
        self._launch_eager()
        wp.synchronize_device(self.device)
        self.compile_s = time.perf_counter() - t
        if self._use_graph:
            with wp.ScopedDevice(self.device):
                with wp.ScopedCapture() as cap:
                    self._launch_eager()
            self._graph = cap.graph
        self._restore(saved)

    def start_q(self, world: int) -> np.ndarray:
        """(n_q,) start configuration of a world's model: its keyframe "q0" (world_mjcf), else qpos0."""
        mm = self.models[world]
        k = mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_KEY, "q0")
        return (mm.key_qpos[k] if k >= 0 else mm.qpos0)[self._qadr].copy()

    # --- construction ----------------------------------------------------------------------------
    @classmethod
    def from_worlds(
        cls,
        arm: ExtendedArm,
        obstacle_sets: Sequence,
        q0s=None,
        timestep: float = 0.001,
        params: Sequence | None = None,
        device: str = "cpu",
        n_obstacles: int | None = None,
        **kw,
    ) -> "BatchSim":
        """One world per obstacle set: obstacles padded to ``n_obstacles`` (default: the largest set).

        Args:
            obstacle_sets: per world, boxes as in :func:`waitr_warp.model.mjcf.world_mjcf` (Obstacle objects or
                (center, size) pairs).
            q0s: (nworld, n_q) or (n_q,) start configurations [rad] (zeros when None).
            params: per world, true inertial parameters (``arm.nominal`` where None).
        """
        q0s, params = _per_world(arm, len(obstacle_sets), q0s, params)
        n = max(len(list(o)) for o in obstacle_sets) if n_obstacles is None else n_obstacles
        xml = [
            world_mjcf(arm, pad_obstacles(obs, n), q0s[i], timestep, "free", params[i]) for i, obs in enumerate(obstacle_sets)
        ]
        return cls(arm, xml, device=device, q0=q0s, **kw)

    def _set_static_geoms(self):
        """World poses of static geoms (obstacles), per world (mujoco_warp sets them once, from world 0).

        mujoco-warp 4.0 keeps geom orientations as matrices (geom_xmat), >= 4.2 as quaternions
        (geom_xquat, (w, x, y, z))."""
        m, hd = self.model, self._host
        static = [g for g in range(m.ngeom) if m.body_weldid[m.geom_bodyid[g]] == 0]
        if not static:
            return
        rot_field = self.dw.geom_xquat if self._quat_only else self.dw.geom_xmat
        xpos, rot = self.dw.geom_xpos.numpy(), rot_field.numpy()
        for w, mm in enumerate(self.models):
            for g in static:
                b = m.geom_bodyid[g]
                Rb = hd.xmat[b].reshape(3, 3)
                xpos[w, g] = hd.xpos[b] + Rb @ mm.geom_pos[g]
                if self._quat_only:
                    q = np.zeros(4)
                    mujoco.mju_mulQuat(q, hd.xquat[b], np.asarray(mm.geom_quat[g], float))
                    mujoco.mju_normalize4(q)
                    rot[w, g] = q
                else:
                    rot[w, g] = Rb @ _quat2mat(mm.geom_quat[g])
        self.dw.geom_xpos.assign(xpos.astype(np.float32))
        rot_field.assign(rot.astype(np.float32))

    # --- state -----------------------------------------------------------------------------------
    def _rest_state(self, q0, qd0):
        """(qpos, qvel) of SimWorld.reset: arm at (q0, qd0), object at rest on the tray (float64)."""
        m, d = self.model, self._host
        mujoco.mj_resetData(m, d)
        d.qpos[self._qadr] = q0
        d.qvel[self._vadr] = qd0
        mujoco.mj_forward(m, d)
        p, R = d.site_xpos[self._site].copy(), d.site_xmat[self._site].reshape(3, 3).copy()
        d.qpos[self._oq : self._oq + 3] = p
        mujoco.mju_mat2Quat(d.qpos[self._oq + 3 : self._oq + 7], R.ravel())
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self._site, vel, 0)
        d.qvel[self._ov : self._ov + 3] = vel[3:]
        d.qvel[self._ov + 3 : self._ov + 6] = R.T @ vel[:3]
        return d.qpos.copy(), d.qvel.copy()

    def reset(self, q0, qd0=None, worlds=None):
        """Arm at (q0, qd0) (each (n_q,) or (len(worlds), n_q)), object at rest on the tray, time 0.

        ``worlds``: indices to reset (all when None); the others keep their state.
        """
        idx = np.arange(self.nworld) if worlds is None else np.atleast_1d(np.asarray(worlds, int))
        q0 = np.broadcast_to(np.asarray(q0, float), (len(idx), self.n_q))
        qd0 = np.zeros_like(q0) if qd0 is None else np.broadcast_to(np.asarray(qd0, float), q0.shape)
        d = self.dw
        state = {k: getattr(d, k).numpy() for k in ("qpos", "qvel", "qacc_warmstart", "ctrl", "time")}
        for k, w in enumerate(idx):
            state["qpos"][w], state["qvel"][w] = self._rest_state(q0[k], qd0[k])
        for key in ("qacc_warmstart", "ctrl", "time"):
            state[key][idx] = 0.0
        self.time[idx] = 0.0
        self.tau[idx] = 0.0
        for key, v in state.items():
            getattr(d, key).assign(v)
        with self._wp.ScopedDevice(self.device):
            _mjw().kinematics(self.mw, d)
            self.update_rotations()
        rel, _ = self._object_rel()
        if not hasattr(self, "_rel0"):
            self._rel0 = rel.copy()
        self._rel0[idx] = rel[idx]

    def _save(self):
        d = self.dw
        return {k: getattr(d, k).numpy().copy() for k in ("qpos", "qvel", "qacc_warmstart", "ctrl", "time", "act")}

    def _restore(self, s):
        for k, v in s.items():
            getattr(self.dw, k).assign(v)
        self.dw.overflow.zero_()
        with self._wp.ScopedDevice(self.device):
            _mjw().kinematics(self.mw, self.dw)
            self.update_rotations()

    def update_rotations(self):
        """Bring :attr:`xmat` / :attr:`site_xmat` to the data's orientations after a ``mujoco_warp.kinematics``
        (capturable; mujoco-warp >= 4.2 only: with 4.0 they are the data's own)."""
        if not self._quat_only:
            return
        from waitr_warp.kernels.rotation import quat_to_mat_kernel

        for quat, mat in ((self.dw.xquat, self.xmat), (self.dw.site_xquat, self.site_xmat)):
            if mat.shape[1]:
                self._wp.launch(quat_to_mat_kernel, dim=mat.shape, inputs=[quat], outputs=[mat], device=self.device)

    @property
    def q(self) -> np.ndarray:
        """(nworld, n_q) arm joint positions [rad]."""
        return self.dw.qpos.numpy()[:, self._qadr].astype(float)

    @property
    def qd(self) -> np.ndarray:
        """(nworld, n_q) arm joint velocities [rad/s]."""
        return self.dw.qvel.numpy()[:, self._vadr].astype(float)

    @property
    def qpos(self) -> np.ndarray:
        return self.dw.qpos.numpy().astype(float)

    # --- stepping --------------------------------------------------------------------------------
    def _launch_eager(self):
        mjw = _mjw()
        with self._wp.ScopedDevice(self.device):
            mjw.step(self.mw, self.dw)
            mjw.kinematics(self.mw, self.dw)  # positions at the new qpos, as SimWorld.report measures
            self.update_rotations()

    def step(self, tau, nsteps: int = 1):
        """Apply joint torques ``tau`` ((nworld, n_q) or (n_q,)) [N m] to every world for ``nsteps`` steps."""
        tau = np.broadcast_to(np.asarray(tau, float), (self.nworld, self.n_q))
        self.tau = tau.copy()
        ctrl = np.zeros((self.nworld, self.model.nu), np.float32)
        ctrl[:, : self.n_q] = tau  # actuators are the arm joints' motors, in joint order
        self.dw.ctrl.assign(ctrl)
        for _ in range(nsteps):
            if self._graph is not None:
                self._wp.capture_launch(self._graph)
            else:
                self._launch_eager()
        self.time += nsteps * self.model.opt.timestep

    def check_overflow(self) -> bool:
        """True (and a warning) if MuJoCo-Warp flagged a contact or constraint overflow in any world."""
        ov = self.dw.overflow.numpy()
        if ov.any():
            self.overflow = True
            warnings.warn(
                f"MuJoCo-Warp overflow flags {np.unique(ov[ov != 0]).tolist()} in worlds "
                f"{np.flatnonzero(ov).tolist()}: raise nconmax / njmax",
                RuntimeWarning,
                stacklevel=2,
            )
            self.dw.overflow.zero_()
            return True
        return False

    # --- measurements ----------------------------------------------------------------------------
    def _object_rel(self):
        d = self.dw
        p = d.site_xpos.numpy()[:, self._site].astype(float)
        R = self.site_xmat.numpy()[:, self._site].reshape(-1, 3, 3).astype(float)
        po = d.xpos.numpy()[:, self._obody].astype(float)
        Ro = self.xmat.numpy()[:, self._obody].reshape(-1, 3, 3).astype(float)
        rel = np.einsum("wji,wj->wi", R, po - p)
        Rrel = np.einsum("wji,wjk->wik", R, Ro)
        return rel, Rrel

    def measure(self) -> dict:
        """Vectorised measurements of every world now: arrays over worlds.

        Returns dict with time (nworld,) [s], q, qd (nworld, n_q), rel (nworld, 3) [m], slip [m],
        tilt [rad], gap [m] (nworld,), as in :class:`~waitr_warp.sim.world.StepReport`.
        """
        rel, Rrel = self._object_rel()
        slip = np.linalg.norm(rel[:, :2] - self._rel0[:, :2], axis=1)
        # = arccos(Rrel[2, 2]) for an exact rotation; atan2 keeps float32 matrices from quantising
        # small tilts (arccos near 1 resolves only ~3e-4 rad in float32)
        tilt = np.arctan2(np.hypot(Rrel[:, 0, 2], Rrel[:, 1, 2]), Rrel[:, 2, 2])
        gap = np.min(rel[:, 2:3] + np.einsum("kj,wj->wk", self._bottom, Rrel[:, 2]), axis=1)
        return {"time": self.time.copy(), "q": self.q, "qd": self.qd, "rel": rel, "slip": slip, "tilt": tilt, "gap": gap}

    def contacts(self) -> list[tuple[list, list]]:
        """Per world: (arm_contacts, object_contacts) of the last step, named as in StepReport."""
        d = self.dw
        n = min(int(d.nacon.numpy()[0]), d.naconmax)
        out = [([], []) for _ in range(self.nworld)]
        if n == 0:
            return out
        geom = d.contact.geom.numpy()[:n]
        dist = d.contact.dist.numpy()[:n]
        wid = d.contact.worldid.numpy()[:n]
        keep = (geom >= 0).all(axis=1)
        for w in range(self.nworld):
            sel = keep & (wid == w)
            out[w] = obstacle_contacts(self, zip(geom[sel, 0], geom[sel, 1], dist[sel]))
        return out

    def breaches(self, q, qd, tau) -> list:
        """Joint position, velocity and torque limits exceeded by one world's (q, qd, tau)."""
        return limit_breaches(q, qd, tau, self._lower, self._upper, self._vlim, self._tlim)

    def reports(self) -> list[StepReport]:
        """One :class:`StepReport` per world (same fields and meaning as ``SimWorld.report``)."""
        self.check_overflow()
        mm = self.measure()
        con = self.contacts()
        return [
            StepReport(
                time=float(mm["time"][w]),
                rel=mm["rel"][w],
                slip=float(mm["slip"][w]),
                tilt=float(mm["tilt"][w]),
                gap=float(mm["gap"][w]),
                arm_contacts=con[w][0],
                object_contacts=con[w][1],
                breaches=self.breaches(mm["q"][w], mm["qd"][w], self.tau[w]),
                q=mm["q"][w],
                qd=mm["qd"][w],
                tau=self.tau[w].copy(),
            )
            for w in range(self.nworld)
        ]

    def report(self, world: int) -> StepReport:
        """The :class:`StepReport` of one world."""
        return self.reports()[world]


class LoopSim:
    """The MuJoCo C backend behind BatchSim's interface: one :class:`SimWorld` per world, stepped in a loop.

    Args: as :meth:`BatchSim.from_worlds` (obstacles are not padded: each world is its own model).
    """

    def __init__(
        self, arm: ExtendedArm, obstacle_sets: Sequence, q0s=None, timestep: float = 0.001, params: Sequence | None = None
    ):
        nw = len(obstacle_sets)
        q0s, params = _per_world(arm, nw, q0s, params)
        self.worlds = [
            SimWorld(arm, obs, q0=q0s[i], timestep=timestep, params=params[i]) for i, obs in enumerate(obstacle_sets)
        ]
        self.nworld, self.n_q = nw, arm.n_q
        self.device = "cpu"

    @property
    def time(self) -> np.ndarray:
        return np.array([w.time for w in self.worlds])

    @property
    def q(self) -> np.ndarray:
        return np.stack([w.q for w in self.worlds])

    @property
    def qd(self) -> np.ndarray:
        return np.stack([w.qd for w in self.worlds])

    def reset(self, q0, qd0=None, worlds=None):
        idx = np.arange(self.nworld) if worlds is None else np.atleast_1d(np.asarray(worlds, int))
        q0 = np.broadcast_to(np.asarray(q0, float), (len(idx), self.n_q))
        for k, w in enumerate(idx):
            self.worlds[w].reset(q0[k], None if qd0 is None else np.broadcast_to(qd0, q0.shape)[k])

    def step(self, tau, nsteps: int = 1):
        tau = np.broadcast_to(np.asarray(tau, float), (self.nworld, self.n_q))
        for w, sim in enumerate(self.worlds):
            for _ in range(nsteps):
                sim.step(tau[w])

    def reports(self) -> list[StepReport]:
        return [w.report() for w in self.worlds]

    def report(self, world: int) -> StepReport:
        return self.worlds[world].report()


# --------------------------------------------------------------------------------------------------
# Backend choice


def _default_world(arm: ExtendedArm):
    """Obstacles and start of the packaged default scenario (the timing workload), or none."""
    from pathlib import Path

    from waitr_warp.scenes.scenario import load_scenario

    path = Path(__file__).resolve().parents[2] / "scenarios" / "default.toml"
    if path.exists():
        w = load_scenario(path)
        return w.obstacles, w.q_start
    return [], np.zeros(arm.n_q)


def gravity_torque(arm: ExtendedArm, q) -> np.ndarray:
    """(n_q,) joint torques [N m] that hold the arm with the object welded at q (nominal, MuJoCo C)."""
    m = mujoco.MjModel.from_xml_string(world_mjcf(arm, (), q, object_mode="welded"))
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(q, float)
    mujoco.mj_forward(m, d)
    return d.qfrc_bias[: arm.n_q].copy()


def time_backends(
    nworld: int,
    device: str = "cpu",
    steps: int = 50,
    arm: ExtendedArm | None = None,
    obstacles=None,
    q0=None,
    backends=BACKENDS,
    report: bool = True,
) -> dict:
    """Measured world-steps per second of each backend for ``nworld`` worlds on ``device``.

    MuJoCo C: ``steps`` ``mj_step`` calls on each of ``nworld`` worlds in a loop (host CPU, whatever
    ``device`` is; at most 64 distinct worlds are built, the rate is per world-step). MuJoCo-Warp:
    ``steps`` batched steps of ``nworld`` worlds on ``device``; the first step (kernel load, or
    compile when the cache is cold) is excluded and returned as ``compile_s``. The torque is gravity
    compensation at q0 (the arm holds still, the object rests on the tray: its contacts are active).
    Each is timed stepping only (``<backend>``) and, with ``report``, stepping plus every world's
    :class:`StepReport` after every step (``<backend>_report``: what a closed-loop trial needs).

    Returns:
        {"mujoco": world-steps/s, "mujoco_report": ..., "mujoco_warp": ..., "mujoco_warp_report": ...,
        "compile_s": s, "nworld": n, "device": str}.
    """
    from waitr_warp.model.robot import load_robot

    arm = arm or ExtendedArm(load_robot())
    if obstacles is None:
        obstacles, q0d = _default_world(arm)
        q0 = q0d if q0 is None else q0
    q0 = np.zeros(arm.n_q) if q0 is None else np.asarray(q0, float)
    g = gravity_torque(arm, q0)
    out = {"nworld": int(nworld), "device": str(device), "steps": int(steps)}
    if "mujoco" in backends:
        sims = [SimWorld(arm, obstacles, q0=q0) for _ in range(min(nworld, 64))]
        for s in sims:
            s.step(g)
        for rep in (False, True) if report else (False,):
            t = time.perf_counter()
            for s in sims:
                for _ in range(steps):
                    s.step(g)
                    if rep:
                        s.report()
            out["mujoco_report" if rep else "mujoco"] = len(sims) * steps / (time.perf_counter() - t)
    if "mujoco_warp" in backends:
        import warp as wp

        b = BatchSim.from_worlds(arm, [obstacles] * nworld, q0, device=device)
        out["compile_s"] = b.compile_s
        b.step(g)
        wp.synchronize_device(b.device)
        t = time.perf_counter()
        b.step(g, nsteps=steps)
        wp.synchronize_device(b.device)
        out["mujoco_warp"] = nworld * steps / (time.perf_counter() - t)
        if report:
            t = time.perf_counter()
            for _ in range(steps):
                b.step(g)
                b.reports()
            out["mujoco_warp_report"] = nworld * steps / (time.perf_counter() - t)
    return out


def pick_backend(device: str = "cpu", nworld: int = 1, measure: bool = False, report: bool = True, **kw) -> str:
    """ "mujoco" (MuJoCo C in a loop) or "mujoco_warp" (BatchSim) for ``nworld`` worlds on ``device``.

    Args:
        report: the caller reads every world's StepReport after every step (a closed-loop trial
            does); False when only stepping counts.
        measure: time both with :func:`time_backends` (``kw`` go to it, e.g. ``steps``) and take the
            faster; costs MuJoCo-Warp's kernel compile when the cache is cold (~40-70 s on CPU,
            minutes on CUDA). Without it, the rule measured on CPU / estimated on CUDA (see
            :data:`CPU_MIN_NWORLD_REPORT`, :data:`CUDA_MIN_NWORLD_REPORT` and the table above them).
    """
    import warp as wp

    if measure:
        r = time_backends(nworld, device, report=report, **kw)
        key = "_report" if report else ""
        return "mujoco_warp" if r["mujoco_warp" + key] > r["mujoco" + key] else "mujoco"
    if wp.get_device(device).is_cuda:
        n_min = CUDA_MIN_NWORLD_REPORT if report else CUDA_MIN_NWORLD_STEP
    else:
        n_min = CPU_MIN_NWORLD_REPORT if report else CPU_MIN_NWORLD_STEP
    return "mujoco_warp" if n_min is not None and nworld >= n_min else "mujoco"


def describe_backend(backend: str, device: str = "cpu", nworld: int = 1) -> str:
    """One line for logs: e.g. 'simulator: MuJoCo-Warp (cuda:0, 64 worlds, float32)'."""
    if backend == "mujoco":
        return f"simulator: MuJoCo C (host CPU, {nworld} world{'s' * (nworld != 1)} in a loop, float64)"
    return f"simulator: MuJoCo-Warp ({device}, {nworld} world{'s' * (nworld != 1)} batched, float32)"


def make_batch(
    arm: ExtendedArm,
    obstacle_sets: Sequence,
    q0s=None,
    timestep: float = 0.001,
    params: Sequence | None = None,
    device: str = "cpu",
    backend: str | None = None,
    **kw,
):
    """BatchSim or LoopSim for these worlds; ``backend`` None picks with :func:`pick_backend`.

    Both have ``step(tau (nworld, n_q))``, ``reports()``, ``report(i)``, ``reset(q0, qd0, worlds)``,
    ``q``, ``qd``, ``time``; the returned object's ``backend`` attribute names the one used.
    """
    backend = backend or pick_backend(device, len(obstacle_sets))
    if backend == "mujoco":
        sim = LoopSim(arm, obstacle_sets, q0s, timestep, params)
    elif backend == "mujoco_warp":
        sim = BatchSim.from_worlds(arm, obstacle_sets, q0s, timestep, params, device=device, **kw)
    else:
        raise ValueError(f"backend {backend!r}: expected one of {BACKENDS}")
    sim.backend = backend
    return sim
