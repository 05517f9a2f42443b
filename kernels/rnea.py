"""PZ-RNEA over the extended arm (WAITR Alg. 1), per time interval.

Passivity form: the forward pass carries w (from qd), w_a (from qd_a), w_dot (from qdd_a and the
coupling (R^T w_a) x qd z) and the origin acceleration a (gravity as a_0 = (0, 0, g)); each body
gives F = m a_c and N = I w_dot + w_a x (I w) with a_c = a + w_dot x c + w x (w_a x c). The backward
pass accumulates the wrench through every joint: the object's fixed joint (the last) carries the
contact wrench w_o, the arm joints the torques tau_j = n_j . z + armature_j qdd_a,j.

Three parameter uses share the forward kinematics:
- the nominal point Delta_0 -> tau(Delta_0) (what the controller applies), slots TAU + j;
- the intervals [Delta] -> the object's contact wrench WOF/WON, containing it for every Delta;
- the mismatch tau(Delta) - tau(Delta_0), slots TAU + 7 + j, from body force/moment differences
  dF = dm a_c([c]) + m_0 (w_dot x dc + w x (w_a x dc)) and
  dN = dI w_dot + w_a x (dI w) + dc x F([Delta]) + c_0 x dF (about the frame origin), which scale
  with the parameter deltas only: the tracking error does not inflate ARMOUR's bound w_M.
Parameter arrays are (nparam, 3, n_b) midpoint/radius: per parameter set (world w reads w % nparam)
rows nominal, interval, interval - nominal.
"""

import warp as wp

from .fk import rz_pz
from .layout import (
    COS,
    CV,
    DF,
    DN,
    FB,
    FC,
    FO,
    FWD,
    IM,
    MS,
    NB,
    NBM,
    NC,
    NO,
    NQ,
    QD,
    QDA,
    QDDA,
    RL,
    RZ,
    SIN,
    T1,
    T2,
    T3,
    T4,
    TAU,
    TG,
    WOF,
    WON,
)
from .pz import (
    OP_CROSS,
    OP_MM,
    OP_MTV,
    OP_MV,
    OP_SV,
    OP_VS,
    Arena,
    err_component,
    mat9,
    pz_add,
    pz_axpby,
    pz_copy,
    pz_flatten_err,
    pz_lin_const,
    pz_prod,
    pz_set_mat,
    pz_set_scalar,
    pz_set_vec,
    vec9,
    vec9d,
)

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
    err_component(A, t, out, v, c)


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
    """F = m a_c, N = I w_dot + w_a x (I w) with MS/CV/IM set; leaves a_c in T4."""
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
def _body_mismatch(A: Arena, t: int, st: int, f: int, m0: wp.float64, c0: wp.vec3d, F1: int):
    """dF, dN of body f (MS/CV/IM hold dm, dc, dI; T4 holds a_c with the interval COM)."""
    one = wp.float64(1.0)
    dF = DF + f
    dN = DN + f
    pz_prod(A, t, dF, MS, T4, OP_SV, one, 0)
    pz_prod(A, t, T1, st + 1, CV, OP_CROSS, one, 0)
    pz_prod(A, t, T2, st, T1, OP_CROSS, one, 0)
    pz_prod(A, t, T3, st + 2, CV, OP_CROSS, one, 0)
    pz_add(A, t, T3, T3, T2)
    pz_axpby(A, t, dF, dF, one, T3, m0)
    pz_prod(A, t, dN, IM, st + 2, OP_MV, one, 0)
    pz_prod(A, t, T1, IM, st, OP_MV, one, 0)
    pz_prod(A, t, dN, st + 1, T1, OP_CROSS, one, 1)
    pz_prod(A, t, dN, CV, F1, OP_CROSS, one, 1)
    pz_lin_const(A, t, T2, dF, OP_CROSS, vec9(c0), 1)
    pz_add(A, t, dN, dN, T2)


@wp.func
def _set_params(
    A: Arena,
    t: int,
    f: int,
    m_mid: wp.array3d(dtype=wp.float64),
    m_rad: wp.array3d(dtype=wp.float64),
    c_mid: wp.array3d(dtype=wp.vec3d),
    c_rad: wp.array3d(dtype=wp.vec3d),
    i_mid: wp.array3d(dtype=wp.mat33d),
    i_rad: wp.array3d(dtype=wp.mat33d),
    pw: int,
    ps: int,
):
    pz_set_scalar(A, t, MS, m_mid[pw, ps, f], m_rad[pw, ps, f])
    pz_set_vec(A, t, CV, c_mid[pw, ps, f], c_rad[pw, ps, f])
    pz_set_mat(A, t, IM, i_mid[pw, ps, f], i_rad[pw, ps, f])


@wp.func
def _backward(
    A: Arena,
    t: int,
    Fb: int,
    Nb: int,
    tau: int,
    c_mid: wp.array3d(dtype=wp.vec3d),
    pw: int,
    pfix: wp.array(dtype=wp.vec3d),
    with_cf: int,
    armature: wp.array(dtype=wp.float64),
):
    """Backward pass over body forces/moments Fb + f, Nb + f into joint torques tau + j.

    with_cf != 0 adds the moment c x F of each body (row 0 COMs) and the armature term; otherwise
    Nb already holds moments about the frame origins.
    """
    one = wp.float64(1.0)
    f = int(NB - 1)
    while f >= 0:
        F = Fb + f
        N = Nb + f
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
        if with_cf != 0:
            pz_lin_const(A, t, T3, F, OP_CROSS, vec9(c_mid[pw, 0, f]), 1)
            pz_add(A, t, NO, NO, T3)
        if f < NB - 1:
            s = tau + f
            pz_component(A, t, s, NO, 2)
            if with_cf != 0:
                pz_axpby(A, t, s, s, one, QDDA + f, armature[f])
        pz_copy(A, t, FC, FO)
        pz_copy(A, t, NC, NO)
        f -= 1


@wp.kernel
def rnea_pz(
    # Model:
    rfix: wp.array(dtype=wp.mat33d),
    pfix: wp.array(dtype=wp.vec3d),
    gravity: wp.float64,
    m_mid: wp.array3d(dtype=wp.float64),
    m_rad: wp.array3d(dtype=wp.float64),
    c_mid: wp.array3d(dtype=wp.vec3d),
    c_rad: wp.array3d(dtype=wp.vec3d),
    i_mid: wp.array3d(dtype=wp.mat33d),
    i_rad: wp.array3d(dtype=wp.mat33d),
    armature: wp.array(dtype=wp.float64),
    # Data in:
    n_t: int,
    # Data out:
    A: Arena,
):
    """PZ-RNEA of world w, interval t (thread): nominal torques, torque mismatch and the contact wrench.

    m_mid ... i_rad: (nparam, 3, n_b) inertial parameters, world w reads w % nparam. A: arena rows
    w * n_t + t; needs the trajectory kernel's slots (q, qd, qd_a, qdd_a, cos, sin).
    """
    w, it = wp.tid()
    t = w * n_t + it
    pw = w % m_mid.shape[0]
    one = wp.float64(1.0)
    for f in range(NQ):
        rz_pz(A, t, RZ, COS + f, SIN + f, TG)
        pz_lin_const(A, t, RL + f, RZ, OP_MM, mat9(rfix[f]), 1)
    pz_set_mat(A, t, RL + NQ, rfix[NQ], wp.mat33d())
    src = FWD
    dst = FWD + 4
    z3 = wp.vec3d()
    for i in range(3):
        pz_set_vec(A, t, src + i, z3, z3)
    pz_set_vec(A, t, src + 3, wp.vec3d(wp.float64(0.0), wp.float64(0.0), gravity), z3)
    for f in range(NB):
        _forward_step(A, t, f, src, dst, pfix[f])
        _set_params(A, t, f, m_mid, m_rad, c_mid, c_rad, i_mid, i_rad, pw, 0)
        _body_wrench(A, t, dst, FB + f, NBM + f)
        _set_params(A, t, f, m_mid, m_rad, c_mid, c_rad, i_mid, i_rad, pw, 1)
        _body_wrench(A, t, dst, FB + 8 + f, NBM + 8 + f)
        if f == NB - 1:
            # the object's wrench through its fixed joint, for every Delta in [Delta]
            pz_copy(A, t, WOF, FB + 8 + f)
            pz_copy(A, t, WON, NBM + 8 + f)
            pz_prod(A, t, WON, CV, WOF, OP_CROSS, one, 1)
        _set_params(A, t, f, m_mid, m_rad, c_mid, c_rad, i_mid, i_rad, pw, 2)
        ms = dst
        if A.edense != 0:
            # the mismatch only feeds w_M, a sup over the whole set: its inputs drop the dense error
            # layer into their radii (the parent's buffer src is free now), which saves its cost
            for i in range(4):
                pz_copy(A, t, src + i, dst + i)
                pz_flatten_err(A, t, src + i)
            pz_flatten_err(A, t, T4)
            pz_flatten_err(A, t, FB + 8 + f)
            ms = src
        _body_mismatch(A, t, ms, f, m_mid[pw, 0, f], c_mid[pw, 0, f], FB + 8 + f)
        tmp = src
        src = dst
        dst = tmp
    _backward(A, t, FB, NBM, TAU, c_mid, pw, pfix, 1, armature)
    if A.edense != 0:
        # the mismatch's backward pass as its forward inputs: the rotations' error layer to their radii
        for f in range(NB):
            pz_flatten_err(A, t, RL + f)
    _backward(A, t, DF, DN, TAU + 7, c_mid, pw, pfix, 0, armature)
