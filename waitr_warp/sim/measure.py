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

from waitr_warp.kernels.measure import M_BREACH, M_GAP, M_SLIP, M_SUSPECT, M_TILT, MeasureData, measure_kernel  # noqa: F401
from waitr_warp.launch import direct_launcher

wp.config.quiet = True

f64 = wp.float64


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
        bound = ((d.qpos, md.qpos), (d.xpos, md.xpos), (world.tau, md.tau), (self.q, md.q), (self._warning, md.warning))
        for src, dst in bound:
            assert src.ctypes.data == dst.ptr
        self._md = md
        self._cmd = wp.launch(measure_kernel, dim=1, inputs=[md], device="cpu", record_cmd=True)
        self._launch = direct_launcher(self._cmd)
        self.m, self.d = world.model, d

    def __call__(self):
        """Forward kinematics at the current qpos, then the launch; results in q, qd, rel, sc."""
        mujoco.mj_kinematics(self.m, self.d)
        self._launch()
