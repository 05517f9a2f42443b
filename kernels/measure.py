"""The per-step measurements of one MuJoCo C world as one Warp CPU kernel (device code).

Host side: :class:`waitr_warp.sim.measure.Measure` binds ``MeasureData`` to MjData's own arrays
(zero-copy) and records the launch. ``sc`` layout: slip [m], tilt [rad], gap [m], breach flag,
suspect flag (M_* below).
"""

import warp as wp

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
def measure_kernel(
    # Data out: MeasureData (MjData's arrays and the limits in, the measurements out)
    d: MeasureData,
):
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
