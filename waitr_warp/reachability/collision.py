"""Obstacle-avoidance constraints of one planning iteration (ARMTD Sec. IV-B, eq. 27-31).

For every interval t, volume v (link capsules 0..6, tray 7, object 8, gripper 9) and box obstacle o the build kernel
(``waitr_warp.kernels.collision``) buffers the obstacle by the k-independent part of the volume's
zonotope, stores the half-space representation (A, b) of the buffered obstacle and a sound
screening flag; the slice kernel evaluates h(k) = -max(A c(k) - b) and its subgradient for the
pairs the optimizer sees, in one launch.

Sign convention: h(k) < 0 certifies that volume v cannot touch obstacle o during interval t for
the plan k; the optimizer imposes h(k) <= -MARGIN (:data:`MARGIN`, 1e-6 m: ARMTD's strict
inequality made closed, and room for float64 rounding). Pairs screened out hold for every k in K.

Typical use, after :func:`waitr_warp.reachability.reach.reach_all`::

    cd = make_collision_data(m, d, world.obstacles)
    build(m, d, cd)
    slicer = CollisionSlicer(m, d, cd, active_rows(cd))
    h, dh = slicer(k)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from waitr_warp.errors import CapacityError
from waitr_warp.kernels import collision as kcol
from waitr_warp.kernels import layout as L
from waitr_warp.reachability.reach import ReachData, ReachModel

#: the optimizer requires h(k) <= -MARGIN [m] for every active pair
MARGIN = 1e-6
#: half-space rows per pair: 2 x C(6, 2) for the 3 axis generators and up to 3 volume generators
MAX_ROWS = 30


class CollisionCapacityError(CapacityError):
    """More half-space rows were needed than the buffers hold."""


def _obstacle_arrays(obstacles) -> tuple[np.ndarray, np.ndarray]:
    """(n_o, 3) centres and (n_o, 3) half side lengths from Obstacle objects or (center, size) pairs."""
    c, h = [], []
    for o in obstacles:
        center, size = (o.center, o.size) if hasattr(o, "center") else o
        center = np.asarray(center, float).reshape(3)
        size = np.asarray(size, float).reshape(3)
        if not (np.all(np.isfinite(center)) and np.all(np.isfinite(size)) and np.all(size > 0)):
            raise ValueError(f"obstacle needs a finite centre and positive finite sizes, got {center}, {size}")
        c.append(center)
        h.append(0.5 * size)
    return np.array(c, float).reshape(-1, 3), np.array(h, float).reshape(-1, 3)


def _world_obstacles(d: ReachData, obstacles) -> list:
    """One obstacle list per world: ``obstacles`` is one world's list when d.nworld == 1, else a
    sequence of d.nworld lists."""
    if d.nworld == 1:
        return [list(obstacles)]
    per = list(obstacles)
    if len(per) != d.nworld:
        raise ValueError(f"{d.nworld} worlds need {d.nworld} obstacle lists, got {len(per)}")
    return [list(o) for o in per]


@dataclass
class CollisionData:
    """Obstacles on the device and the per-pair buffers of ``nworld`` worlds (fixed capacities).

    A pair is (arena row r = w * n_t + t, volume v, obstacle slot o); each world's obstacles are
    padded to ``n_o`` = max_obstacles slots, the first ``obs_count[w]`` in use.

    Attributes:
        nworld, n_t, n_v, n_o: worlds, intervals, volumes, obstacle slots per world. max_rows: rows per pair.
        obs_c, obs_h: (nworld, n_o) vec3d obstacle centres / half side lengths [m] (padding: zeros).
        obs_n: (nworld,) int32 obstacles per world on the device; obs_count the same in numpy.
        ball: (n_v,) radii [m].
        A: (nworld * n_t, n_v, n_o, max_rows) vec3d unit normals; b: (..., max_rows) offsets [m].
        n_rows: (nworld * n_t, n_v, n_o) rows stored; need: rows required (checked against max_rows).
        active: (nworld * n_t, n_v, n_o) 1 where the pair may collide for some k (0: screened out or padding).
        aabb_active: the same for the axis-aligned-bounds test alone.
    """

    n_t: int
    n_v: int
    n_o: int
    max_rows: int
    obs_c: wp.array
    obs_h: wp.array
    ball: wp.array
    A: wp.array
    b: wp.array
    n_rows: wp.array
    need: wp.array
    active: wp.array
    aabb_active: wp.array
    nworld: int = 1
    obs_n: wp.array = None
    obs_count: np.ndarray = None

    @property
    def n_pairs(self) -> int:
        """Flattened pair slots of all worlds (padding included)."""
        return self.nworld * self.n_t * self.n_v * self.n_o

    @property
    def pairs_per_world(self) -> int:
        return self.n_t * self.n_v * self.n_o

    def pair_index(self, t, v, o, w=0):
        """Flattened pair index (r * n_v + v) * n_o + o with r = w * n_t + t (the rows of the slicer)."""
        r = np.asarray(w) * self.n_t + np.asarray(t)
        return (r * self.n_v + np.asarray(v)) * self.n_o + np.asarray(o)

    def unflatten(self, rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(interval t, v, o) of flattened pair indices (the world is ``world_of``)."""
        rows = np.asarray(rows)
        r = rows // (self.n_v * self.n_o)
        return r % self.n_t, (rows // self.n_o) % self.n_v, rows % self.n_o

    def world_of(self, rows) -> np.ndarray:
        return np.asarray(rows) // self.pairs_per_world


def make_collision_data(
    m: ReachModel, d: ReachData, obstacles, max_rows: int = MAX_ROWS, max_obstacles: int | None = None
) -> CollisionData:
    """Upload the obstacles and allocate the buffers.

    ``obstacles``: Obstacle objects or (center, size) pairs [m]; one list when d.nworld == 1, else one
    list per world. Every world gets ``max_obstacles`` slots (default: the largest count).
    """
    if max_rows < 1:
        raise ValueError(f"max_rows must be >= 1, got {max_rows}")
    dev = m.device
    per = [_obstacle_arrays(o) for o in _world_obstacles(d, obstacles)]
    counts = np.array([len(c) for c, _ in per], np.int32)
    n_o = int(counts.max()) if max_obstacles is None else int(max_obstacles)
    if n_o < counts.max():
        raise ValueError(f"max_obstacles = {n_o} is less than a world's {int(counts.max())} obstacles")
    cap = max(n_o, 1)
    c = np.zeros((d.nworld, cap, 3))
    h = np.zeros((d.nworld, cap, 3))
    for w, (cw, hw) in enumerate(per):
        c[w, : len(cw)] = cw
        h[w, : len(hw)] = hw
    n_t, n_v = d.n_t, int(m.vol_frame.shape[0])
    shape = (d.nworld * n_t, n_v, n_o)
    return CollisionData(
        n_t=n_t,
        n_v=n_v,
        n_o=n_o,
        max_rows=int(max_rows),
        nworld=d.nworld,
        obs_c=wp.array(c, dtype=wp.vec3d, device=dev),
        obs_h=wp.array(h, dtype=wp.vec3d, device=dev),
        obs_n=wp.array(counts, dtype=wp.int32, device=dev),
        obs_count=counts,
        ball=wp.array(np.asarray(m.vol_ball, float), dtype=wp.float64, device=dev),
        A=wp.zeros(shape + (max_rows,), dtype=wp.vec3d, device=dev),
        b=wp.zeros(shape + (max_rows,), dtype=wp.float64, device=dev),
        n_rows=wp.zeros(shape, dtype=wp.int32, device=dev),
        need=wp.zeros(shape, dtype=wp.int32, device=dev),
        active=wp.zeros(shape, dtype=wp.int32, device=dev),
        aabb_active=wp.zeros(shape, dtype=wp.int32, device=dev),
    )


def build(m: ReachModel, d: ReachData, cd: CollisionData, check: bool = True, far_rows: bool = True):
    """Half-space representations and screening flags of every (w, t, v, o) in one launch (after
    ``reach``/``reach_all``).

    ``far_rows=False``: pairs that the axis-aligned test separates over all of K get no half-space
    rows (their flags are still set; a slicer over them reads no rows), for callers that use only
    the flags (ARMTD's sliced constraints); it skips most of the kernel's work in sparse scenes.

    With ``check`` (one small copy to the host) raises :class:`CollisionCapacityError` when a pair
    needed more than ``cd.max_rows`` rows (the stored subset would still be sound, but incomplete).
    """
    if cd.n_t != d.n_t or cd.nworld != d.nworld or cd.n_v != int(m.vol_frame.shape[0]):
        raise ValueError("CollisionData was made for another ReachData/ReachModel")
    if cd.n_o == 0:
        return
    wp.launch(
        kcol.build_collision,
        dim=(cd.nworld, cd.n_t, cd.n_v, cd.n_o),
        device=m.device,
        inputs=[cd.ball, d.n_t, int(L.VOLC), d.arena, d.vol_gen, d.vol_box, cd.obs_c, cd.obs_h, cd.obs_n, int(bool(far_rows))],
        outputs=[cd.A, cd.b, cd.n_rows, cd.need, cd.active, cd.aabb_active],
    )
    if check:
        need = int(cd.need.numpy().max())
        if need > cd.max_rows:
            raise CollisionCapacityError(f"a pair needs {need} half-space rows, the buffers hold {cd.max_rows}")


def active_rows(cd: CollisionData) -> np.ndarray:
    """Flattened pair indices of every world that may collide somewhere in K (int32, world-major)."""
    if cd.n_o == 0:
        return np.zeros(0, np.int32)
    return np.flatnonzero(cd.active.numpy().ravel()).astype(np.int32)


def all_rows(cd: CollisionData, w: int | None = None) -> np.ndarray:
    """Every flattened pair index of real obstacles (int32): of world w, or of all worlds (None)."""
    worlds = range(cd.nworld) if w is None else [w]
    out = [
        cd.pair_index(
            *np.meshgrid(np.arange(cd.n_t), np.arange(cd.n_v), np.arange(cd.obs_count[i]), indexing="ij"), w=i
        ).ravel()
        for i in worlds
    ]
    return np.sort(np.concatenate(out)).astype(np.int32) if out else np.zeros(0, np.int32)


def screened_fraction(cd: CollisionData, w: int | None = None) -> dict:
    """Fractions of (real) pairs screened out: {"total": both tests, "aabb": the axis-aligned test
    alone}, of world w or of all worlds."""
    counts = cd.obs_count if w is None else cd.obs_count[w : w + 1]
    n_real = cd.n_t * cd.n_v * int(np.sum(counts))
    if cd.n_o == 0 or n_real == 0:
        return {"total": 1.0, "aabb": 1.0}
    sel = slice(None) if w is None else slice(w * cd.n_t, (w + 1) * cd.n_t)
    act, aabb = cd.active.numpy()[sel], cd.aabb_active.numpy()[sel]
    return {"total": 1.0 - float(act.sum() / n_real), "aabb": 1.0 - float(aabb.sum() / n_real)}


class CollisionSlicer:
    """h(k) and its subgradient for fixed pairs in one launch, into fixed buffers (cf. reach.ConstraintSlicer;
    ``nx`` slice points: 1 for all pairs, or one per world; ``jacobian=False``: values only, the
    Jacobian returned is None)."""

    def __init__(
        self,
        m: ReachModel,
        d: ReachData,
        cd: CollisionData,
        rows: np.ndarray,
        nx: int = 1,
        slot0: int | None = None,
        jacobian: bool = True,
    ):
        self.m, self.d, self.cd = m, d, cd
        self.jacobian = bool(jacobian)
        self.slot0 = int(L.VOLC) if slot0 is None else int(slot0)  # arena slot of volume / pair 0
        rows = np.asarray(rows, np.int32).ravel()
        if len(rows) and (rows.min() < 0 or rows.max() >= cd.n_pairs):
            raise ValueError(f"pair indices must lie in [0, {cd.n_pairs})")
        self.n = len(rows)
        n = max(self.n, 1)
        self.rows = wp.array(rows if self.n else np.zeros(1, np.int32), dtype=wp.int32, device=m.device)
        self.x = wp.zeros((nx, m.n_q), dtype=wp.float64, device=m.device)
        self.val = wp.zeros(n, dtype=wp.float64, device=m.device)
        self.jac = wp.zeros((n, m.n_q), dtype=wp.float64, device=m.device)

    def launch(self, k: np.ndarray):
        """Slice at k ((n_q,) or (nx, n_q)) without copying back (results stay in ``self.val`` / ``self.jac``)."""
        self.x.assign(np.ascontiguousarray(np.broadcast_to(np.asarray(k, float), self.x.shape)))
        self.relaunch()

    def relaunch(self):
        """Slice at the points already in ``self.x`` (written there by a device kernel; no copy either way)."""
        if self.n:
            cd = self.cd
            wp.launch(
                kcol.slice_collision,
                dim=self.n,
                device=self.m.device,
                inputs=[self.d.n_t, self.slot0, self.d.arena, self.x, self.rows, cd.A, cd.b, cd.n_rows, int(self.jacobian)],
                outputs=[self.val, self.jac],
            )

    def __call__(self, k: np.ndarray):
        """Returns (values (n,), jacobian (n, n_q) or None) of h at k in [-1, 1]^n_q (copies)."""
        self.launch(k)
        return self.val.numpy()[: self.n].copy(), self.jac.numpy()[: self.n].copy() if self.jacobian else None
