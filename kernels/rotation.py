"""Rotation matrices from MuJoCo-Warp's quaternions (:class:`waitr_warp.sim.batch.BatchSim`).

mujoco-warp >= 4.2 keeps body, geom and site orientations as unit quaternions only (``xquat``,
``geom_xquat``, ``site_xquat``; 4.0 also had ``xmat``, ``geom_xmat``, ``site_xmat``). BatchSim and
the batched closed loop read body and site rotation matrices, so with 4.2 BatchSim fills its own
(nworld, n) mat33 arrays from the quaternions after every kinematics call (one launch per array,
capturable in a CUDA graph). The quaternion is (w, x, y, z), as in MuJoCo.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def quat_wxyz_to_mat(q: wp.quat) -> wp.mat33:
    """The rotation matrix of a unit quaternion stored as (w, x, y, z) (MuJoCo's mju_quat2Mat)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    return wp.mat33(
        ww + xx - yy - zz,
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        ww - xx + yy - zz,
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        ww - xx - yy + zz,
    )


@wp.kernel
def quat_to_mat_kernel(
    # Data in:
    quat: wp.array2d(dtype=wp.quat),
    # Data out:
    mat: wp.array2d(dtype=wp.mat33),
):
    """mat[w, i] = R(quat[w, i]) (dim (nworld, n))."""
    w, i = wp.tid()
    mat[w, i] = quat_wxyz_to_mat(quat[w, i])
