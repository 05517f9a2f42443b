"""PZ forward kinematics per time interval and link occupancy zonotopes (ARMTD Sec. IV-B, eq. 28).

Frame f's world rotation R0_f = (R0_{f-1} Rfix_f) Rz(q_f), with Rz assembled from the cos/sin PZs of
the trajectory kernel; origins P0_f = P0_{f-1} + R0_{f-1} pfix_f. The contact frame (f = 7) is fixed
to link 7.

Each volume (a link capsule, or the tray, object or gripper box) becomes, per interval, a zonotope split into
- a sliceable centre c(k) (a vector PZ at VOLC + v, radius zero), evaluated at k by the optimizer;
- a buffer independent of k: nominal generators G (columns, unused ones zero), a box of half-widths
  bounding every k-dependent part of the generators and every radius, and the capsule's ball
  radius (0 for the boxes).
For every k the volume lies inside c(k) + G [-1, 1]^3 + box + ball.
"""

import warp as wp

from .layout import COS, NQ, P0, R0, RZ, SIN, TA, TG, TV, VOLC
from .pz import (
    OP_MM,
    OP_MV,
    OP_SM,
    Arena,
    mat9,
    pz_add,
    pz_add_const,
    pz_dev_bound,
    pz_flatten_err,
    pz_lin_const,
    pz_prod,
    pz_set_mat,
    pz_set_vec,
    vec9,
    vec9d,
)

wp.set_module_options({"enable_backward": False, "max_unroll": 1})


@wp.func
def rz_pz(A: Arena, t: int, out: int, c: int, s: int, tmp: int):
    """out = Rz(q) = [[c, -s, 0], [s, c, 0], [0, 0, 1]] from the cos/sin PZs c, s."""
    e1 = vec9d()
    e1[0] = wp.float64(1.0)
    e1[4] = wp.float64(1.0)
    e2 = vec9d()
    e2[1] = wp.float64(-1.0)
    e2[3] = wp.float64(1.0)
    e3 = vec9d()
    e3[8] = wp.float64(1.0)
    pz_lin_const(A, t, out, c, OP_SM, e1, 0)
    pz_lin_const(A, t, tmp, s, OP_SM, e2, 0)
    pz_add(A, t, out, out, tmp)
    pz_add_const(A, t, out, e3)


@wp.kernel
def fk_pz(
    # Model:
    rfix: wp.array(dtype=wp.mat33d),
    pfix: wp.array(dtype=wp.vec3d),
    # Data in:
    n_t: int,
    # Data out:
    A: Arena,
):
    """World rotations R0 and origins P0 of the 7 link frames and the contact frame (thread = (w, t)).

    rfix, pfix: (8,) fixed rotation/translation of frame f in its parent at q = 0 (f = 7: contact).
    A: arena rows w * n_t + t (reads COS/SIN, writes R0/P0).
    """
    w, it = wp.tid()
    t = w * n_t + it
    one = wp.float64(1.0)
    for f in range(NQ):
        if f == 0:
            pz_set_mat(A, t, TA, rfix[0], wp.mat33d())
            pz_set_vec(A, t, P0, pfix[0], wp.vec3d())
        else:
            pz_lin_const(A, t, TA, R0 + f - 1, OP_MM, mat9(rfix[f]), 0)
            pz_lin_const(A, t, TV, R0 + f - 1, OP_MV, vec9(pfix[f]), 0)
            pz_add(A, t, P0 + f, P0 + f - 1, TV)
        rz_pz(A, t, RZ, COS + f, SIN + f, TG)
        pz_prod(A, t, R0 + f, TA, RZ, OP_MM, one, 0)
    # contact frame, fixed to the last link
    pz_lin_const(A, t, R0 + NQ, R0 + NQ - 1, OP_MM, mat9(rfix[NQ]), 0)
    pz_lin_const(A, t, TV, R0 + NQ - 1, OP_MV, vec9(pfix[NQ]), 0)
    pz_add(A, t, P0 + NQ, P0 + NQ - 1, TV)
    # the occupancy/collision kernels read k-only PZs: tracking-error terms (if any) become radius
    for f in range(NQ + 1):
        pz_flatten_err(A, t, R0 + f)
        pz_flatten_err(A, t, P0 + f)


@wp.kernel
def volumes_pz(
    # Model:
    vol_frame: wp.array(dtype=wp.int32),
    vol_mid: wp.array(dtype=wp.vec3d),
    vol_gen: wp.array(dtype=wp.mat33d),
    # Data in:
    n_t: int,
    gen_slot0: int,
    # Data out:
    A: Arena,
    gen_out: wp.array2d(dtype=wp.mat33d),
    box_out: wp.array2d(dtype=wp.vec3d),
    res_out: wp.array2d(dtype=wp.vec3d),
):
    """Occupancy zonotopes of the volumes (thread = (w, t), loops over volumes).

    vol_frame: (n_vol,) frame f carrying each volume; vol_mid: (n_vol,) centre in that frame [m];
    vol_gen: (n_vol,) generator columns in that frame [m]. Outputs per (row w * n_t + t, v): gen_out
    (nworld * n_t, n_vol) nominal world generators (columns) and box_out (nworld * n_t, n_vol) box
    half-widths [m]; the centre PZ goes to arena slot VOLC + v.

    With gen_slot0 >= 0 the world generator PZs R0_f g (g = 0..2) are kept, sliceable, in arena slots
    gen_slot0 + 3 v + g, and res_out (nworld * n_t, n_vol) receives the k-independent part of the
    buffer [m]: the centre's radius plus the generators' radii (so for every k the volume lies in
    c(k) + sum_g G_g(k) [-1, 1] + res, G_g(k) sliced from those slots). With gen_slot0 < 0 the
    generators go through scratch and res_out is not written (it may be a (1, 1) placeholder).
    """
    w, it = wp.tid()
    t = w * n_t + it
    for v in range(vol_frame.shape[0]):
        f = vol_frame[v]
        out = VOLC + v
        pz_lin_const(A, t, TV, R0 + f, OP_MV, vec9(vol_mid[v]), 0)
        pz_add(A, t, out, P0 + f, TV)
        r = A.rad[t, out]
        box = wp.vec3d(r[0], r[1], r[2])
        res = box
        A.rad[t, out] = vec9d()
        G = wp.mat33d()
        for g in range(3):
            col = wp.vec3d(vol_gen[v][0, g], vol_gen[v][1, g], vol_gen[v][2, g])
            gs = TG
            if gen_slot0 >= 0:
                gs = gen_slot0 + 3 * v + g
            # a zero column still writes its (zero) slot when kept, so slicing it is defined
            if wp.length(col) > wp.float64(0.0) or gen_slot0 >= 0:
                pz_lin_const(A, t, gs, R0 + f, OP_MV, vec9(col), 0)
                c0 = A.coef[t, gs, 0]
                dev = pz_dev_bound(A, t, gs)
                rg = A.rad[t, gs]
                for i in range(3):
                    G[i, g] = c0[i]
                    box[i] = box[i] + dev[i]
                    res[i] = res[i] + rg[i]
        gen_out[t, v] = G
        box_out[t, v] = box
        if gen_slot0 >= 0:
            res_out[t, v] = res
