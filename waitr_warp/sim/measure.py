"""The per-step measurements of :meth:`waitr_warp.sim.world.SimWorld.report` as one recorded Warp
CPU launch on MuJoCo's own arrays (zero-copy views of ``MjData``: site/body poses, qpos, qvel).

One launch gives the arm state (q, qd), the object's bottom-face centre in the contact frame (rel),
slip (planar distance from the start point), tilt, gap, one flag for "some joint limit is
exceeded" (the report then builds the Breach list by the reference code) and one for "the last
step may have diverged" (an unstable MuJoCo warning counted or a non-finite qpos/qvel: then
:func:`waitr_warp.sim.world.divergence` gives the reason).
:meth:`SimWorld.report_reference` is the plain numpy version (the test oracle).
"""

from __future__ import annotations

import mujoco
import numpy as np
import warp as wp

wp.config.quiet = True
wp.set_module_options({"enable_backward": False})

f64 = wp.float64
M_SLIP, M_TILT, M_GAP, M_BREACH, M_SUSPECT = range(5)


@wp.struct
class MeasureData:
    site_xpos: wp.array(dtype=wp.vec3d)
    site_xmat: wp.array(dtype=wp.mat33d)
    xpos: wp.array(dtype=wp.vec3d)
    xmat: wp.array(dtype=wp.mat33d)
    qpos: wp.array(dtype=f64)
    qvel: wp.array(dtype=f64)
    tau: wp.array(dtype=f64)
    warning: wp.array(dtype=wp.int32)  # MjData.warning[:].number (strided view)
    warn_idx: wp.array(dtype=wp.int32)  # the unstable warnings (world.UNSTABLE_WARNINGS)
    qadr: wp.array(dtype=wp.int32)
    vadr: wp.array(dtype=wp.int32)
    idx: wp.array(dtype=wp.int32)  # [contact site, object body]
    rel0: wp.array(dtype=f64)  # world._rel0 (rewritten by reset)
    bottom: wp.array(dtype=wp.vec3d)
    lower: wp.array(dtype=f64)
    upper: wp.array(dtype=f64)
    vlim: wp.array(dtype=f64)
    tlim: wp.array(dtype=f64)
    q: wp.array(dtype=f64)
    qd: wp.array(dtype=f64)
    rel: wp.array(dtype=f64)
    sc: wp.array(dtype=f64)


@wp.kernel
def measure_kernel(d: MeasureData):
    site = d.idx[0]
    ob = d.idx[1]
    R = d.site_xmat[site]
    Ro = d.xmat[ob]
    rel = wp.transpose(R) * (d.xpos[ob] - d.site_xpos[site])
    d.rel[0] = rel[0]
    d.rel[1] = rel[1]
    d.rel[2] = rel[2]
    dx = rel[0] - d.rel0[0]
    dy = rel[1] - d.rel0[1]
    d.sc[M_SLIP] = wp.sqrt(dx * dx + dy * dy)
    r2 = wp.vec3d(R[0, 2], R[1, 2], R[2, 2])  # row 2 of R^T Ro = R[:, 2]^T Ro
    z = wp.transpose(Ro) * r2
    d.sc[M_TILT] = wp.acos(wp.clamp(z[2], f64(-1.0), f64(1.0)))
    gap = rel[2] + wp.dot(d.bottom[0], z)
    for i in range(1, d.bottom.shape[0]):
        gap = wp.min(gap, rel[2] + wp.dot(d.bottom[i], z))
    d.sc[M_GAP] = gap
    breach = f64(0.0)
    for j in range(d.q.shape[0]):
        qj = d.qpos[d.qadr[j]]
        vj = d.qvel[d.vadr[j]]
        d.q[j] = qj
        d.qd[j] = vj
        if qj < d.lower[j] or qj > d.upper[j] or wp.abs(vj) > d.vlim[j] or wp.abs(d.tau[j]) > d.tlim[j]:
            breach = f64(1.0)
    d.sc[M_BREACH] = breach
    # the pre-check of world.divergence for the last step: an unstable warning counted, a non-finite state
    suspect = f64(0.0)
    for i in range(d.warn_idx.shape[0]):
        if d.warning[d.warn_idx[i]] != 0:
            suspect = f64(1.0)
    for i in range(d.qpos.shape[0]):
        if not wp.isfinite(d.qpos[i]):
            suspect = f64(1.0)
    for i in range(d.qvel.shape[0]):
        if not wp.isfinite(d.qvel[i]):
            suspect = f64(1.0)
    d.sc[M_SUSPECT] = suspect


class Measure:
    """The recorded measurement launch of one SimWorld (its MjData arrays bound at construction)."""

    def __init__(self, world):
        d = world.data
        n = world.n_q
        self.q, self.qd, self.rel, self.sc = np.zeros(n), np.zeros(n), np.zeros(3), np.zeros(5)
        self._keep = []

        def arr(x, dtype=f64):
            x = np.ascontiguousarray(x) if dtype is not wp.int32 else np.ascontiguousarray(x, np.int32)
            self._keep.append(x)
            return wp.array(x, dtype=dtype, device="cpu", copy=False)

        for name in ("site_xpos", "site_xmat", "xpos", "xmat", "qpos", "qvel"):
            x = getattr(d, name)
            if not x.flags.c_contiguous:
                raise ValueError(f"MjData.{name} is not contiguous")
        md = MeasureData()
        md.site_xpos = arr(d.site_xpos, wp.vec3d)
        md.site_xmat = arr(d.site_xmat, wp.mat33d)
        md.xpos = arr(d.xpos, wp.vec3d)
        md.xmat = arr(d.xmat, wp.mat33d)
        md.qpos, md.qvel = arr(d.qpos), arr(d.qvel)
        md.tau = arr(world.tau)
        self._warning = d.warning.number  # strided view into MjData (kept alive here)
        md.warning = wp.array(self._warning, dtype=wp.int32, device="cpu", copy=False)
        md.warn_idx = arr(world._warn_idx, wp.int32)
        md.qadr, md.vadr = arr(world._qadr, wp.int32), arr(world._vadr, wp.int32)
        md.idx = arr(np.array([world._site, world._obody]), wp.int32)
        md.rel0 = arr(world._rel0)
        md.bottom = arr(np.asarray(world._bottom, float), wp.vec3d)
        md.lower, md.upper = arr(np.asarray(world._lower, float)), arr(np.asarray(world._upper, float))
        md.vlim, md.tlim = arr(np.asarray(world._vlim, float)), arr(np.asarray(world._tlim, float))
        md.q, md.qd, md.rel, md.sc = arr(self.q), arr(self.qd), arr(self.rel), arr(self.sc)
        # every bound array must alias the buffer it came from (no silent copies)
        for src, dst in ((d.qpos, md.qpos), (d.xpos, md.xpos), (world.tau, md.tau), (self.q, md.q),
                         (self._warning, md.warning)):
            assert src.ctypes.data == dst.ptr
        self._md = md
        self._cmd = wp.launch(measure_kernel, dim=1, inputs=[md], device="cpu", record_cmd=True)
        from ..control_fast import direct_launcher

        self._launch = direct_launcher(self._cmd)
        self.m, self.d = world.model, d

    def __call__(self):
        """Forward kinematics at the current qpos, then the launch; results in q, qd, rel, sc."""
        mujoco.mj_kinematics(self.m, self.d)
        self._launch()
