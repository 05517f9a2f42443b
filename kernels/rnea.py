"""PZ-RNEA over the extended arm (WAITR Alg. 1), per time interval.

Passivity form: the forward pass carries w (from qd), w_a (from qd_a), w_dot (from qdd_a and the
coupling (R^T w_a) x qd z) and the origin acceleration a (gravity as a_0 = (0, 0, g)); each body
gives F = m a_c and N = I w_dot + w_a x (I w). The backward pass accumulates the wrench through
every joint; the object's fixed joint (the last) carries the contact wrench w_o, the arm joints the
torques tau_j = n_j . z + armature_j qdd_a,j. Two parameter sets share the forward kinematics: the
nominal point parameters Delta_0 (what the controller applies) and the interval parameters [Delta]
(masses, COMs, inertias with radii), whose PZs contain the values for every Delta in [Delta].
"""

import warp as wp

from .fk import rz_pz
from .layout import (CV, FB, FC, FO, FWD, IM, MS, NB, NBM, NC, NO, NQ, QD, QDA, QDDA, RL, RZ, T1, T2, T3,
                     T4, TAU, TG, WOF, WON, COS, SIN)
from .pz import (OP_CROSS, OP_MM, OP_MTV, OP_MV, OP_SV, OP_VS, Arena, mat9, pz_add, pz_axpby, pz_copy,
                 pz_lin_const, pz_prod, pz_set_mat, pz_set_scalar, pz_set_vec, vec9, vec9d)

wp.set_module_options({"enable_backward": False, "max_unroll": 1})


@wp.func
def pz_component(A: Arena, t: int, out: int, v: int, c: int):
    """out (scalar) = component c of the vector/matrix PZ v."""
    n = A.cnt[t, v]
    for m in range(n):
        A.key[t, out, m] = A.key[t, v, m]
        x = vec9d()
        x[0] = A.coef[t, v, m][c]
        A.coef[t, out, m] = x
    r = vec9d()
    r[0] = A.rad[t, v][c]
    A.rad[t, out] = r
    A.cnt[t, out] = n
    A.wid[t, out] = 1


@wp.func
def _ez_times(A: Arena, t: int, out: int, s: int):
    """out = s * z (s a scalar PZ)."""
    ez = vec9d()
    ez[2] = wp.float64(1.0)
    pz_lin_const(A, t, out, s, OP_SV, ez, 0)


@wp.func
def _forward_step(A: Arena, t: int, f: int, src: int, dst: int, p: wp.vec3d):
    """Frame f's [w, w_a, w_dot, a] (buffer dst) from its parent's (buffer src); RL + f is set."""
    one = wp.float64(1.0)
    w = src
    wa = src + 1
    wd = src + 2
    av = src + 3
    R = RL + f
    # a_f = R^T (a + w_dot x p + w x (w_a x p))
    pz_lin_const(A, t, T1, wa, OP_CROSS, vec9(p), 0)
    pz_prod(A, t, T2, w, T1, OP_CROSS, one, 0)
    pz_lin_const(A, t, T3, wd, OP_CROSS, vec9(p), 0)
    pz_add(A, t, T4, av, T3)
    pz_add(A, t, T4, T4, T2)
    pz_prod(A, t, dst + 3, R, T4, OP_MTV, one, 0)
    # w_a,f = R^T w_a + qd_a z ; w_f = R^T w + qd z
    pz_prod(A, t, T1, R, wa, OP_MTV, one, 0)
    pz_prod(A, t, dst, R, w, OP_MTV, one, 0)
    pz_prod(A, t, dst + 2, R, wd, OP_MTV, one, 0)
    if f < NQ:
        _ez_times(A, t, T2, QDA + f)
        pz_add(A, t, dst + 1, T1, T2)
        _ez_times(A, t, T2, QD + f)
        pz_add(A, t, dst, dst, T2)
        # w_dot,f = R^T w_dot + (R^T w_a) x (qd z) + qdd_a z
        ez = vec9d()
        ez[2] = wp.float64(1.0)
        pz_lin_const(A, t, T3, T1, OP_CROSS, ez, 0)
        pz_prod(A, t, dst + 2, T3, QD + f, OP_VS, one, 1)
        _ez_times(A, t, T2, QDDA + f)
        pz_add(A, t, dst + 2, dst + 2, T2)
    else:
        pz_copy(A, t, dst + 1, T1)


@wp.func
def _body_wrench(A: Arena, t: int, st: int, outF: int, outN: int):
    """F = m a_c, N = I w_dot + w_a x (I w) with a_c = a + w_dot x c + w x (w_a x c); MS/CV/IM set."""
    one = wp.float64(1.0)
    pz_prod(A, t, T1, st + 1, CV, OP_CROSS, one, 0)
    pz_prod(A, t, T2, st, T1, OP_CROSS, one, 0)
    pz_prod(A, t, T3, st + 2, CV, OP_CROSS, one, 0)
    pz_add(A, t, T4, st + 3, T3)
    pz_add(A, t, T4, T4, T2)
    pz_prod(A, t, outF, MS, T4, OP_SV, one, 0)
    pz_prod(A, t, outN, IM, st + 2, OP_MV, one, 0)
    pz_prod(A, t, T1, IM, st, OP_MV, one, 0)
    pz_prod(A, t, outN, st + 1, T1, OP_CROSS, one, 1)


@wp.func
def _set_params(A: Arena, t: int, f: int, m_mid: wp.array2d(dtype=wp.float64), m_rad: wp.array2d(dtype=wp.float64),
                c_mid: wp.array2d(dtype=wp.vec3d), c_rad: wp.array2d(dtype=wp.vec3d),
                i_mid: wp.array2d(dtype=wp.mat33d), i_rad: wp.array2d(dtype=wp.mat33d), ps: int):
    pz_set_scalar(A, t, MS, m_mid[ps, f], m_rad[ps, f])
    pz_set_vec(A, t, CV, c_mid[ps, f], c_rad[ps, f])
    pz_set_mat(A, t, IM, i_mid[ps, f], i_rad[ps, f])


@wp.kernel
def rnea_pz(A: Arena, rfix: wp.array(dtype=wp.mat33d), pfix: wp.array(dtype=wp.vec3d), gravity: wp.float64,
            m_mid: wp.array2d(dtype=wp.float64), m_rad: wp.array2d(dtype=wp.float64),
            c_mid: wp.array2d(dtype=wp.vec3d), c_rad: wp.array2d(dtype=wp.vec3d),
            i_mid: wp.array2d(dtype=wp.mat33d), i_rad: wp.array2d(dtype=wp.mat33d),
            armature: wp.array(dtype=wp.float64)):
    """PZ-RNEA for both parameter sets (ps = 0 nominal, 1 interval). Thread = time interval.

    Parameter arrays are (2, n_b): mass [kg], COM [m] (body frame), COM inertia [kg m^2], each as
    midpoint and radius. Needs the trajectory kernel's slots (q, qd, qd_a, qdd_a, cos, sin).
    Writes TAU (2 x 7 scalars) and the contact wrench WOF/WON (interval set).
    """
    t = wp.tid()
    one = wp.float64(1.0)
    # local rotations
    for f in range(NQ):
        rz_pz(A, t, RZ, COS + f, SIN + f, TG)
        pz_lin_const(A, t, RL + f, RZ, OP_MM, mat9(rfix[f]), 1)
    pz_set_mat(A, t, RL + NQ, rfix[NQ], wp.mat33d())
    # forward pass, with body wrenches for both parameter sets
    src = FWD
    dst = FWD + 4
    z3 = wp.vec3d()
    for i in range(3):
        pz_set_vec(A, t, src + i, z3, z3)
    pz_set_vec(A, t, src + 3, wp.vec3d(wp.float64(0.0), wp.float64(0.0), gravity), z3)
    for f in range(NB):
        _forward_step(A, t, f, src, dst, pfix[f])
        for ps in range(2):
            _set_params(A, t, f, m_mid, m_rad, c_mid, c_rad, i_mid, i_rad, ps)
            _body_wrench(A, t, dst, FB + 8 * ps + f, NBM + 8 * ps + f)
        tmp = src
        src = dst
        dst = tmp
    # backward pass per parameter set
    for ps in range(2):
        f = int(NB - 1)
        while f >= 0:
            F = FB + 8 * ps + f
            N = NBM + 8 * ps + f
            pz_set_vec(A, t, CV, c_mid[ps, f], c_rad[ps, f])
            if f == NB - 1:
                pz_copy(A, t, FO, F)
                pz_copy(A, t, NO, N)
            else:
                pz_prod(A, t, T1, RL + f + 1, FC, OP_MV, one, 0)
                pz_add(A, t, FO, F, T1)
                pz_prod(A, t, NO, RL + f + 1, NC, OP_MV, one, 0)
                pz_add(A, t, NO, NO, N)
                pz_lin_const(A, t, T2, T1, OP_CROSS, vec9(pfix[f + 1]), 1)
                pz_add(A, t, NO, NO, T2)
            pz_prod(A, t, NO, CV, F, OP_CROSS, one, 1)
            if f == NB - 1:
                if ps == 1:
                    pz_copy(A, t, WOF, FO)
                    pz_copy(A, t, WON, NO)
            else:
                s = TAU + 7 * ps + f
                pz_component(A, t, s, NO, 2)
                pz_axpby(A, t, s, s, one, QDDA + f, armature[f])
            pz_copy(A, t, FC, FO)
            pz_copy(A, t, NC, NO)
            f -= 1
