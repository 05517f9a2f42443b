"""PZ forward kinematics per time interval and link occupancy zonotopes (ARMTD Sec. IV-B, eq. 28).

Frame f's world rotation R0_f = R0_{f-1} Rfix_f Rz(q_f), with Rz's cos/sin PZs from the trajectory
kernel; origins P0_f = P0_{f-1} + R0_{f-1} pfix_f. The contact frame (f = 7) is fixed to link 7.

Each volume (a link capsule or the tray box) becomes, per interval, a zonotope split into
- a sliceable centre c(k) (3 PZ slots at VOLC, radius zero): evaluated at k by the optimizer,
- a buffer that does not depend on k: nominal generators G (3 x 3, columns; unused ones zero),
  a box of half-widths bounding every k-dependent generator part and every radius, and the
  capsule's ball radius (0 for the tray).
Then for every k, the volume is inside c(k) + G [-1, 1]^3 + box + ball.
"""

import warp as wp

wp.set_module_options({"enable_backward": False, "max_unroll": 1})

from .layout import COS, NQ, P0, R0, SIN, TA, TV, VOLC
from .pz import (Arena, pz_axpby, pz_copy, pz_dev_bound, pz_matmul_const, pz_matvec_const, pz_mul,
                 pz_set_const)


@wp.func
def _set_mat_const(A: Arena, t: int, s: int, M: wp.mat33d):
    for i in range(3):
        for j in range(3):
            pz_set_const(A, t, s + 3 * i + j, M[i, j])


@wp.kernel(enable_backward=False)
def fk_pz(A: Arena, rfix: wp.array(dtype=wp.mat33d), pfix: wp.array(dtype=wp.vec3d)):
    """World rotations R0 and origins P0 of the 7 link frames and the contact frame (thread = t).

    rfix, pfix: (8,) fixed rotation/translation of frame f in its parent at q = 0 (f = 7: contact).
    """
    t = wp.tid()
    one = wp.float64(1.0)
    for f in range(NQ):
        R = R0 + 9 * f
        if f == 0:
            _set_mat_const(A, t, TA, rfix[0])
            for i in range(3):
                pz_set_const(A, t, P0 + i, pfix[0][i])
        else:
            Rp = R0 + 9 * (f - 1)
            pz_matmul_const(A, t, TA, Rp, rfix[f])
            pz_matvec_const(A, t, TV, Rp, pfix[f])
            for i in range(3):
                pz_axpby(A, t, P0 + 3 * f + i, P0 + 3 * (f - 1) + i, one, TV + i, one)
        c = COS + f
        s = SIN + f
        for i in range(3):
            a0 = TA + 3 * i
            # [A0 A1 A2] Rz = [A0 c + A1 s, A1 c - A0 s, A2]
            pz_mul(A, t, R + 3 * i, a0, c, one, 0)
            pz_mul(A, t, R + 3 * i, a0 + 1, s, one, 1)
            pz_mul(A, t, R + 3 * i + 1, a0 + 1, c, one, 0)
            pz_mul(A, t, R + 3 * i + 1, a0, s, -one, 1)
            pz_copy(A, t, R + 3 * i + 2, a0 + 2)
    # contact frame, fixed to the last link
    Rl = R0 + 9 * (NQ - 1)
    pz_matmul_const(A, t, R0 + 9 * NQ, Rl, rfix[NQ])
    pz_matvec_const(A, t, TV, Rl, pfix[NQ])
    for i in range(3):
        pz_axpby(A, t, P0 + 3 * NQ + i, P0 + 3 * (NQ - 1) + i, one, TV + i, one)


@wp.kernel(enable_backward=False)
def volumes_pz(A: Arena, vol_frame: wp.array(dtype=wp.int32), vol_mid: wp.array(dtype=wp.vec3d),
               vol_gen: wp.array(dtype=wp.mat33d), gen_out: wp.array2d(dtype=wp.mat33d),
               box_out: wp.array2d(dtype=wp.vec3d)):
    """Occupancy zonotopes of the volumes (thread = t, loops over volumes).

    vol_frame: (n_vol,) frame index f carrying each volume; vol_mid: (n_vol,) centre in that frame [m];
    vol_gen: (n_vol,) generator columns in that frame [m]. Outputs per (t, v): gen_out nominal world
    generators (columns), box_out box half-widths [m]; the centre PZ goes to slots VOLC + 3 v.
    """
    t = wp.tid()
    one = wp.float64(1.0)
    for v in range(vol_frame.shape[0]):
        f = vol_frame[v]
        R = R0 + 9 * f
        out = VOLC + 3 * v
        pz_matvec_const(A, t, TV, R, vol_mid[v])
        box = wp.vec3d()
        for i in range(3):
            pz_axpby(A, t, out + i, P0 + 3 * f + i, one, TV + i, one)
            box[i] = A.rad[t, out + i]
            A.rad[t, out + i] = wp.float64(0.0)
        G = wp.mat33d()
        for g in range(3):
            col = wp.vec3d(vol_gen[v][0, g], vol_gen[v][1, g], vol_gen[v][2, g])
            if wp.length(col) > wp.float64(0.0):
                pz_matvec_const(A, t, TV, R, col)
                for i in range(3):
                    G[i, g] = A.coef[t, TV + i, 0]
                    box[i] = box[i] + pz_dev_bound(A, t, TV + i)
        gen_out[t, v] = G
        box_out[t, v] = box
