"""ARMTD's joint reachable sets and self-intersection constraints (ARMTD Sec. III-IV; device code only).

Trajectory family (ARMTD eq. 11), per joint, from the current state (q0, qd0) and the acceleration
parameter k^a = c_a + dk_a x (x in [-1, 1], the factor IPOPT slices):

    t in [0, t_p]:    q(t) = q0 + qd0 t + k^a t^2 / 2
    t in [t_p, t_f]:  q(t) = q_p + v_p g(t - t_p),  g(tau) = tau - tau^2 / (2 (t_f - t_p))

with q_p, v_p the position and velocity at t_p: the plan brakes to rest at t_f with constant
deceleration. q is affine in x for every t: q = A(t) + dk_a C(t) x with A(t) = q(t; x = 0) and
C(t) = 0.5 t^2 (t <= t_p), 0.5 t_p^2 + t_p g(t - t_p) (t >= t_p). Over an interval [t0, t1] the
ranges of A and C are attained at the interval's ends, at t_p and at the stationary point of the
first quadratic piece (both pieces are monotone or quadratic in t), so the enclosure

    q in  mid(A) + dk_a mid(C) x + [-(rad(A) + dk_a rad(C)), +(...)]   for every t in [t0, t1], |x| <= 1

is sound (plus a rounding pad). The JRS of cos q and sin q per interval (the paper's zonotopes J_i(t))
follow with the rigorous Taylor enclosure ``pz_cos_sin``. The paper precomputes JRSs offline over
velocity bins and slices them at the current k^v; here the set is computed at run time from the exact
current velocity, which is the sliced set without the bin's width.

Self-intersection (ARMTD Sec. IV-B, as eq. 27-31 for a pair of volumes): volume i lies in
c_i(x) + G_i [-1, 1]^3 + box_i for every x (``volumes_pz``), so volumes 1 and 2 can meet during the
interval only if d(x) = c_1(x) - c_2(x) lies in the zero-centred zonotope Z = G_1 (+) G_2 (+) box_1+2
(<= 9 generators: 3 + 3 columns and 3 axis generators). Rows of Z's half-space representation come
from cross products of generator pairs as in ``kernels/collision.py``; the slice kernel of that
module evaluates h(x) = -max(A d(x) - b) on the difference PZ's slot (h < 0: certified apart).
"""

import warp as wp

from .collision import _row_inf
from .layout import COS, Q, SIN, TD, TP
from .pz import Arena, pz_axpby, pz_cos_sin, pz_set_factor

wp.set_module_options({"enable_backward": False, "max_unroll": 1})

NGEN_SELF = 9
mat93d = wp.types.matrix(shape=(9, 3), dtype=wp.float64)

PARALLEL_TOL = wp.constant(wp.float64(1e-9))
B_PAD = wp.constant(wp.float64(4.0e-15))
SCREEN_TOL = wp.constant(wp.float64(1e-9))
PAD = wp.constant(wp.float64(4.0e-15))


@wp.func
def _pos(q0: wp.float64, v0: wp.float64, a: wp.float64, t: wp.float64, t_p: wp.float64, t_b: wp.float64) -> wp.float64:
    """q(t) of the plan with acceleration a (eq. 11 integrated, q(0) = q0)."""
    half = wp.float64(0.5)
    if t <= t_p:
        return q0 + v0 * t + half * a * t * t
    tau = t - t_p
    g = tau - half * tau * tau / t_b
    return q0 + v0 * t_p + half * a * t_p * t_p + (v0 + a * t_p) * g


@wp.func
def _range_at(lo: wp.vec2d, x: wp.float64) -> wp.vec2d:
    return wp.vec2d(wp.min(lo[0], x), wp.max(lo[1], x))


@wp.func
def _ranges(q0: wp.float64, v0: wp.float64, ca: wp.float64, t0: wp.float64, t1: wp.float64,
            t_p: wp.float64, t_b: wp.float64) -> wp.vec4d:
    """[lo A, hi A, lo C, hi C] over [t0, t1]: A = q(t; c_a), C = dq/da (exact ranges, see module doc)."""
    zero = wp.float64(0.0)
    one = wp.float64(1.0)
    a0 = _pos(q0, v0, ca, t0, t_p, t_b)
    ra = wp.vec2d(a0, a0)
    ra = _range_at(ra, _pos(q0, v0, ca, t1, t_p, t_b))
    c0 = _pos(zero, zero, one, t0, t_p, t_b)
    rc = wp.vec2d(c0, c0)
    rc = _range_at(rc, _pos(zero, zero, one, t1, t_p, t_b))
    if t0 < t_p and t_p < t1:
        ra = _range_at(ra, _pos(q0, v0, ca, t_p, t_p, t_b))
        rc = _range_at(rc, _pos(zero, zero, one, t_p, t_p, t_b))
    if ca != zero:  # stationary point of the first (quadratic) piece
        ts = -v0 / ca
        if ts > t0 and ts < t1 and ts < t_p:
            ra = _range_at(ra, _pos(q0, v0, ca, ts, t_p, t_b))
    return wp.vec4d(ra[0], ra[1], rc[0], rc[1])


@wp.kernel
def armtd_trajectory_pz(
    # Model:
    t_p: wp.float64,
    t_f: wp.float64,
    taylor_order: int,
    # Data in:
    q0_in: wp.array2d(dtype=wp.float64),
    qd0_in: wp.array2d(dtype=wp.float64),
    ca_in: wp.array2d(dtype=wp.float64),
    dka_in: wp.array2d(dtype=wp.float64),
    # Data out:
    A: Arena,
):
    """Per (world w, interval t): the joint-angle PZs q_j (factor j) and their cos/sin JRS.

    q0_in [rad], qd0_in [rad/s], ca_in (centre of k^a) [rad/s^2], dka_in (half-width of k^a, >= 0)
    [rad/s^2]: (nworld, n_q). The n_t intervals split [0, t_f] evenly. A: arena rows w * n_t + t
    (writes Q + j, COS + j, SIN + j).
    """
    w, it = wp.tid()
    nworld = q0_in.shape[0]
    n_t = A.cnt.shape[0] // nworld
    row = w * n_t + it
    dt = t_f / wp.float64(n_t)
    t0 = wp.float64(it) * dt
    t1 = wp.float64(it + 1) * dt
    if it == n_t - 1:
        t1 = t_f
    t_b = t_f - t_p
    half = wp.float64(0.5)
    for j in range(q0_in.shape[1]):
        q0 = q0_in[w, j]
        dk = dka_in[w, j]
        r = _ranges(q0, qd0_in[w, j], ca_in[w, j], t0, t1, t_p, t_b)
        cen = half * (r[0] + r[1])
        g = dk * half * (r[2] + r[3])
        rad = half * (r[1] - r[0]) + dk * half * (r[3] - r[2])
        rad = rad + PAD * (wp.abs(r[0]) + wp.abs(r[1]) + dk * r[3] + wp.float64(1.0))
        pz_set_factor(A, row, Q + j, cen, j, g, rad)
        pz_cos_sin(A, row, Q + j, COS + j, SIN + j, TD, TP, taylor_order)


@wp.kernel
def build_self(
    # Model:
    pair_a: wp.array(dtype=wp.int32),
    pair_b: wp.array(dtype=wp.int32),
    # Data in:
    n_t: int,
    vol_slot0: int,
    diff_slot0: int,
    gen: wp.array2d(dtype=wp.mat33d),
    box: wp.array2d(dtype=wp.vec3d),
    # Data out:
    A: Arena,
    hn: wp.array4d(dtype=wp.vec3d),
    hb: wp.array4d(dtype=wp.float64),
    nrow: wp.array3d(dtype=wp.int32),
    need: wp.array3d(dtype=wp.int32),
    active: wp.array3d(dtype=wp.int32),
):
    """Difference PZs d = c_a - c_b and half-space rows of their buffers, per (w, t), loop over pairs.

    pair_a, pair_b: (n_p,) volume indices; gen, box: (nworld * n_t, n_vol) from ``volumes_pz``.
    Writes the arena slot diff_slot0 + p and, per (row, p, 0): hn/hb rows (cap = hn.shape[3]), nrow
    stored, need required, active 1 unless some row separates d from the buffer for every x in K.
    """
    w, it = wp.tid()
    t = w * n_t + it
    cap = hn.shape[3]
    zero = wp.float64(0.0)
    one = wp.float64(1.0)
    for p in range(pair_a.shape[0]):
        va = pair_a[p]
        vb = pair_b[p]
        s = diff_slot0 + p
        pz_axpby(A, t, s, vol_slot0 + va, one, vol_slot0 + vb, -one)
        rc = A.rad[t, s]
        Ga = gen[t, va]
        Gb = gen[t, vb]
        bx = box[t, va] + box[t, vb]
        gm = mat93d()
        ng = int(0)
        for i in range(3):
            g = wp.vec3d()
            g[i] = bx[i] + rc[i]
            if g[i] > zero:
                gm[ng] = g
                ng += 1
        for j in range(3):
            ca = wp.vec3d(Ga[0, j], Ga[1, j], Ga[2, j])
            if wp.length(ca) > zero:
                gm[ng] = ca
                ng += 1
            cb = wp.vec3d(Gb[0, j], Gb[1, j], Gb[2, j])
            if wp.length(cb) > zero:
                gm[ng] = cb
                ng += 1
        cnt = int(0)
        req = int(0)
        sep = int(0)
        for i in range(ng):
            gi = gm[i]
            for j in range(i + 1, ng):
                gj = gm[j]
                n = wp.cross(gi, gj)
                ln = wp.length(n)
                if ln <= PARALLEL_TOL * wp.length(gi) * wp.length(gj):
                    continue
                n = n / ln
                spread = zero
                for l in range(ng):
                    spread += wp.abs(wp.dot(n, gm[l]))
                off = spread + B_PAD * spread
                req += 2
                for sg in range(2):
                    nn = n
                    if sg == 1:
                        nn = -n
                    if _row_inf(A, t, s, nn) - off > SCREEN_TOL:
                        sep = 1
                    if cnt < cap:
                        hn[t, p, 0, cnt] = nn
                        hb[t, p, 0, cnt] = off
                        cnt += 1
        nrow[t, p, 0] = cnt
        need[t, p, 0] = req
        if sep == 0:
            active[t, p, 0] = 1
        else:
            active[t, p, 0] = 0
