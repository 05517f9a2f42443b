"""Trajectory PZs per time interval (WAITR Sec. IV-B, Lemma 7; ARMOUR's degree-5 Bernstein family).

q_d,j(s; k) with s = t / t_f has Bernstein coefficients (q0, q0 + t_f qd0 / 5,
q0 + 2 t_f qd0 / 5 + t_f^2 qdd0 / 20, q0 + kr_j k_j, q0 + kr_j k_j, q0 + kr_j k_j): it matches
(q0, qd0, qdd0) at t = 0 and rests at q0 + kr k at t_f, and is affine in k_j:
q_d,j = A_j(s) + kr_j C(s) k_j. Over each interval the ranges of A, C and their derivatives come
from Bernstein coefficients on the sub-interval (a sound enclosure); the spread goes to the radius.
"""

import warp as wp

wp.set_module_options({"enable_backward": False, "max_unroll": 1})

from .layout import COS, QD, QDA, QDDA, SIN, TD, TP, Q  # noqa: E402 (module options first)
from .pz import Arena, pz_add_err, pz_cos_sin, pz_set_err, pz_set_factor  # noqa: E402

vec6d = wp.types.vector(length=6, dtype=wp.float64)


@wp.func
def bern_range(b: vec6d, deg: int, s0: wp.float64, s1: wp.float64) -> wp.vec2d:
    """Enclosure [lo, hi] of a degree-``deg`` Bernstein polynomial (coefficients b) on [s0, s1]."""
    one = wp.float64(1.0)
    c = b + vec6d()  # a copy: b stays untouched
    # right part at s0: the curve on [s0, 1]
    for r in range(1, deg + 1):
        for i in range(0, deg - r + 1):
            c[i] = (one - s0) * c[i] + s0 * c[i + 1]
    if s0 < one:
        tau = (s1 - s0) / (one - s0)
        # left part at tau: the curve on [s0, s1]
        for r in range(1, deg + 1):
            i = deg
            while i >= r:
                c[i] = (one - tau) * c[i - 1] + tau * c[i]
                i -= 1
    lo = c[0]
    hi = c[0]
    mx = wp.abs(c[0])
    for i in range(1, deg + 1):
        lo = wp.min(lo, c[i])
        hi = wp.max(hi, c[i])
        mx = wp.max(mx, wp.abs(c[i]))
    pad = wp.float64(1e-14) * (mx + one)  # rounding of the subdivision
    return wp.vec2d(lo - pad, hi + pad)


@wp.func
def _diff(b: vec6d, deg: int, scale: wp.float64) -> vec6d:
    """Bernstein coefficients of the derivative (degree deg - 1), times ``scale``."""
    d = vec6d()
    for i in range(deg):
        d[i] = scale * wp.float64(deg) * (b[i + 1] - b[i])
    return d


@wp.func
def _set_affine(A: Arena, t: int, s: int, j: int, ra: wp.vec2d, rc: wp.vec2d, kr: wp.float64, extra: wp.float64):
    half = wp.float64(0.5)
    pz_set_factor(
        A,
        t,
        s,
        half * (ra[0] + ra[1]),
        j,
        kr * half * (rc[0] + rc[1]),
        half * (ra[1] - ra[0]) + kr * half * (rc[1] - rc[0]) + extra,
    )


@wp.kernel(enable_backward=False)
def trajectory_pz(
    # Model:
    kr: wp.array2d(dtype=wp.float64),
    t_f: wp.float64,
    eps_p: wp.float64,
    eps_v: wp.float64,
    k_r: wp.float64,
    taylor_order: int,
    err_mode: int,
    # Data in:
    q0_in: wp.array2d(dtype=wp.float64),
    qd0_in: wp.array2d(dtype=wp.float64),
    qdd0_in: wp.array2d(dtype=wp.float64),
    # Data out:
    A: Arena,
):
    """Per (world w, interval t): q, qd, qd_a, qdd_a PZs for every joint, and cos q, sin q.

    kr: (nkr, n_q) trajectory-parameter scale [rad], world w reads row w % nkr. q0_in, qd0_in,
    qdd0_in: (nworld, n_q) initial desired state. A: arena rows w * n_t + t (written).
    err_mode 0: the tracking errors as radii; 1: in the dense error layer (needs A.edense) in the
    controller's convention e = q_d - q, e_dot = qd_d - qd, qd_a = qd_d + K_r e, qdd_a = qdd_d + K_r e_dot,
    error factor j for e_j = eps_p x_j, 7 + j for e_dot_j = eps_v x_{7+j}; 2: dense with the factors
    (e, r), r = e_dot + K_r e (error factor j for e_j = eps_p x_j, 7 + j for r_j = K_r eps_p x_{7+j}).
    """
    w, t = wp.tid()
    nworld = q0_in.shape[0]
    n_t = A.cnt.shape[0] // nworld
    row = w * n_t + t
    krw = w % kr.shape[0]
    s0 = wp.float64(t) / wp.float64(n_t)
    s1 = wp.float64(t + 1) / wp.float64(n_t)
    inv_tf = wp.float64(1.0) / t_f
    for j in range(q0_in.shape[1]):
        q0 = q0_in[w, j]
        qd0 = qd0_in[w, j]
        qdd0 = qdd0_in[w, j]
        a = vec6d()
        a[0] = q0
        a[1] = q0 + t_f * qd0 / wp.float64(5.0)
        a[2] = q0 + wp.float64(2.0) * t_f * qd0 / wp.float64(5.0) + t_f * t_f * qdd0 / wp.float64(20.0)
        a[3] = q0
        a[4] = q0
        a[5] = q0
        c = vec6d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0), wp.float64(1.0), wp.float64(1.0), wp.float64(1.0))
        da = _diff(a, 5, inv_tf)
        dc = _diff(c, 5, inv_tf)
        dda = _diff(da, 4, inv_tf)
        ddc = _diff(dc, 4, inv_tf)
        ra = bern_range(a, 5, s0, s1)
        rc = bern_range(c, 5, s0, s1)
        rda = bern_range(da, 4, s0, s1)
        rdc = bern_range(dc, 4, s0, s1)
        rdda = bern_range(dda, 3, s0, s1)
        rddc = bern_range(ddc, 3, s0, s1)
        krj = kr[krw, j]
        if err_mode == 2:
            # (e, r) factors: e_j = eps_p x_j, r_j = e_dot_j + K_r e_j = eps_r x_{7+j} (eps_r = K_r eps_p),
            # so qd = qd_d - r + K_r e, qd_a = qd_d + K_r e, qdd_a = qdd_d + K_r r - K_r^2 e
            z = wp.float64(0.0)
            eps_r = k_r * eps_p
            _set_affine(A, row, Q + j, j, ra, rc, krj, z)
            pz_set_err(A, row, Q + j, j, -eps_p)
            _set_affine(A, row, QD + j, j, rda, rdc, krj, z)
            pz_set_err(A, row, QD + j, 7 + j, -eps_r)
            pz_add_err(A, row, QD + j, j, k_r * eps_p)
            _set_affine(A, row, QDA + j, j, rda, rdc, krj, z)
            pz_set_err(A, row, QDA + j, j, k_r * eps_p)
            _set_affine(A, row, QDDA + j, j, rdda, rddc, krj, z)
            pz_set_err(A, row, QDDA + j, 7 + j, k_r * eps_r)
            pz_add_err(A, row, QDDA + j, j, -k_r * k_r * eps_p)
        elif err_mode == 1:
            z = wp.float64(0.0)
            _set_affine(A, row, Q + j, j, ra, rc, krj, z)
            pz_set_err(A, row, Q + j, j, -eps_p)
            _set_affine(A, row, QD + j, j, rda, rdc, krj, z)
            pz_set_err(A, row, QD + j, 7 + j, -eps_v)
            _set_affine(A, row, QDA + j, j, rda, rdc, krj, z)
            pz_set_err(A, row, QDA + j, j, k_r * eps_p)
            _set_affine(A, row, QDDA + j, j, rdda, rddc, krj, z)
            pz_set_err(A, row, QDDA + j, 7 + j, k_r * eps_v)
        else:
            _set_affine(A, row, Q + j, j, ra, rc, krj, eps_p)
            _set_affine(A, row, QD + j, j, rda, rdc, krj, eps_v)
            _set_affine(A, row, QDA + j, j, rda, rdc, krj, k_r * eps_p)
            _set_affine(A, row, QDDA + j, j, rdda, rddc, krj, k_r * eps_v)
        pz_cos_sin(A, row, Q + j, COS + j, SIN + j, TD, TP, taylor_order)
