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

from .collision import H_NONE, row_inf
from .layout import COS, SIN, TD, TP, Q
from .pz import Arena, fp_pad, monomial_dx, pz_axpby, pz_cos_sin, pz_eval3, pz_set_factor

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
def _ranges(
    q0: wp.float64, v0: wp.float64, ca: wp.float64, t0: wp.float64, t1: wp.float64, t_p: wp.float64, t_b: wp.float64
) -> wp.vec4d:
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
                    if row_inf(A, t, s, nn) - off > SCREEN_TOL:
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


# ------------------------------------------------------------------------------------------------
# Obstacle rows with the volume's generators sliced at k (ARMTD Alg. 1-2: the k-sliceable generators
# evaluated at k instead of boxed over K) and the cylinder's exact cross-section.
#
# For every k the cylinder v lies in c(k) + g0(k) [-1, 1] + {g1(k) u + g2(k) w : u^2 + w^2 <= 1} + res
# (``volumes_pz`` with kept generators: g0 the half-axis, g1 g2 the radial pair, res the centre's and
# generators' radii). Its support function in a unit direction n is
#     s_V(n) = |n.g0| + sqrt((n.g1)^2 + (n.g2)^2) + sum_i |n_i| res_i
# (the disk's image under the linear map [g1 g2] is an ellipse). Any unit n with
#     e(n) = n.(c - c_o) - s_V(n) - sum_i |n_i| h_o,i > 0
# separates the volume from the box obstacle (c_o, h_o), so h(k) = -max_n e(n) over a finite candidate
# set is sound for any choice of candidates. Candidates: cross products of pairs of
# {e_x, e_y, e_z, g0, g1, g2, g1 + g2, g1 - g2} (the facet normals of the octagonal prism's buffered
# box) and the centre direction c - c_o.

NDIR = 8
mat83d = wp.types.matrix(shape=(8, 3), dtype=wp.float64)
# sqrt argument below which the disk term's derivative is dropped (subgradient; the value stays exact)
RHO_TOL = wp.constant(wp.float64(1e-12))


@wp.func
def _dirs(g0: wp.vec3d, g1: wp.vec3d, g2: wp.vec3d) -> mat83d:
    D = mat83d()
    D[0] = wp.vec3d(wp.float64(1.0), wp.float64(0.0), wp.float64(0.0))
    D[1] = wp.vec3d(wp.float64(0.0), wp.float64(1.0), wp.float64(0.0))
    D[2] = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(1.0))
    D[3] = g0
    D[4] = g1
    D[5] = g2
    D[6] = g1 + g2
    D[7] = g1 - g2
    return D


@wp.func
def _support_gap(n: wp.vec3d, dc: wp.vec3d, g0: wp.vec3d, g1: wp.vec3d, g2: wp.vec3d, hb: wp.vec3d) -> wp.float64:
    """e(n) for a unit n: n.dc - |n.g0| - |(n.g1, n.g2)| - sum |n_i| hb_i (hb = h_o + res)."""
    p1 = wp.dot(n, g1)
    p2 = wp.dot(n, g2)
    s = wp.abs(wp.dot(n, g0)) + wp.sqrt(p1 * p1 + p2 * p2)
    s += wp.abs(n[0]) * hb[0] + wp.abs(n[1]) * hb[1] + wp.abs(n[2]) * hb[2]
    return wp.dot(n, dc) - s


@wp.func
def _pz_vec(A: Arena, t: int, s: int, x: wp.array(dtype=wp.float64), nf: int) -> wp.vec3d:
    v = pz_eval3(A, t, s, x, nf)
    return wp.vec3d(v[0], v[1], v[2])


@wp.func
def _pz_dvec(A: Arena, t: int, s: int, x: wp.array(dtype=wp.float64), nf: int, d: int) -> wp.vec3d:
    """d/dx_d of the vector PZ in slot s at x."""
    g = wp.vec3d()
    for m in range(1, A.cnt[t, s]):
        cf = A.coef[t, s, m]
        md = monomial_dx(A.key[t, s, m], x, nf, d)
        g += wp.vec3d(cf[0], cf[1], cf[2]) * md
    return g


@wp.kernel
def slice_obstacles_sliced(
    # Data in:
    n_t: int,
    n_v: int,
    n_o: int,
    slot0: int,
    gen_slot0: int,
    A: Arena,
    res: wp.array2d(dtype=wp.vec3d),
    obs_c: wp.array2d(dtype=wp.vec3d),
    obs_h: wp.array2d(dtype=wp.vec3d),
    x: wp.array2d(dtype=wp.float64),
    rows: wp.array(dtype=wp.int32),
    need_jac: int,
    fixed: wp.array(dtype=wp.int32),
    use_fixed: int,
    # Data out:
    val: wp.array(dtype=wp.float64),
    jac: wp.array2d(dtype=wp.float64),
    cand: wp.array(dtype=wp.int32),
):
    """h(k) = -max_n e(n) (see the section comment) and its gradient at the maximising candidate.

    rows: (n_rows,) flattened pairs (r * n_v + v) * n_o + o, r = w * n_t + interval (as
    ``kernels/collision.py``); the centre of volume v in slot slot0 + v, its generators in
    gen_slot0 + 3 v + (0, 1, 2) (half-axis, radial, radial); res (nworld * n_t, n_v) [m];
    obs_c, obs_h (nworld, n_o) obstacle centres and half sides [m]; x (nx, n_q) slice points, world w
    at x[w % nx]. need_jac 1: outputs val (n_rows,) [m] (h < 0: certified apart) and jac
    (n_rows, n_q) [m]; 0: val only (jac untouched); 2: sign only, for the re-check: the search over
    the normals stops at the first that certifies the pair (val < 0 then is that normal's value, a
    sound certificate >= the full search's h; h >= 0 only where no normal certifies, as with 0/1).
    cand (n_rows,) out: the candidate the value belongs to, a * 2 NDIR + b (a = NDIR: the centre
    direction). use_fixed 1 (need_jac 0/1 only): row i evaluates the one candidate fixed[i] instead of
    the search (a smooth row for the optimiser: h_fixed(k) = -(e_fixed(k) - pad) >= the search's h(k),
    so h_fixed <= 0 still certifies the pair); a fixed candidate that is degenerate at k (parallel
    directions, dc = 0) or negative falls back to the search.
    """
    i = wp.tid()
    r = rows[i]
    o = r % n_o
    tv = r // n_o
    v = tv % n_v
    t = tv // n_v
    w = t // n_t
    xw = x[w % x.shape[0]]
    nf = xw.shape[0]
    sc = slot0 + v
    sg = gen_slot0 + 3 * v
    c4 = pz_eval3(A, t, sc, xw, nf)
    g04 = pz_eval3(A, t, sg, xw, nf)
    g14 = pz_eval3(A, t, sg + 1, xw, nf)
    g24 = pz_eval3(A, t, sg + 2, xw, nf)
    c = wp.vec3d(c4[0], c4[1], c4[2])
    g0 = wp.vec3d(g04[0], g04[1], g04[2])
    g1 = wp.vec3d(g14[0], g14[1], g14[2])
    g2 = wp.vec3d(g24[0], g24[1], g24[2])
    co = obs_c[w, o]
    hb = obs_h[w, o] + res[t, v]
    dc = c - co
    # rounding pad: float64 error of the dot products and sums (relative, about 20 ulp)
    scale = wp.abs(c[0]) + wp.abs(c[1]) + wp.abs(c[2]) + wp.abs(co[0]) + wp.abs(co[1]) + wp.abs(co[2])
    scale += wp.length(g0) + wp.length(g1) + wp.length(g2) + hb[0] + hb[1] + hb[2]
    # + the rounding of slicing c(k) and the generators at k (unit normals: |n_i| <= 1)
    pad = B_PAD * scale + fp_pad(c4[3] + g04[3] + g14[3] + g24[3])
    ldc = wp.length(dc)
    if need_jac == 2 and ldc > wp.float64(0.0):
        # sign only: the centre direction certifies most far pairs at once
        e = _support_gap(dc / ldc, dc, g0, g1, g2, hb)
        if e > pad:
            val[i] = -(e - pad)
            return
    D = _dirs(g0, g1, g2)
    best = -H_NONE
    bi = int(-1)
    bj = int(-1)
    done = int(0)
    fc = int(-1)
    if use_fixed == 1 and need_jac != 2:
        fc = fixed[i]
    if fc >= 0:
        fa = fc // (2 * NDIR)
        fb = fc - fa * 2 * NDIR
        if fa == NDIR:
            if ldc > wp.float64(0.0):
                best = _support_gap(dc / ldc, dc, g0, g1, g2, hb)
                bi = NDIR
                bj = 0
                done = 1
        elif fa < NDIR and fb < 2 * NDIR:
            fb0 = fb % NDIR
            n = wp.cross(D[fa], D[fb0])
            ln = wp.length(n)
            if fb0 > fa and ln > PARALLEL_TOL * wp.length(D[fa]) * wp.length(D[fb0]) and ln > wp.float64(0.0):
                n = n / ln
                if fb >= NDIR:
                    n = -n
                best = _support_gap(n, dc, g0, g1, g2, hb)
                bi = fa
                bj = fb
                done = 1
    for a in range(NDIR):
        if done == 1:
            break
        for b in range(a + 1, NDIR):
            if done == 1:
                break
            n = wp.cross(D[a], D[b])
            ln = wp.length(n)
            if ln <= PARALLEL_TOL * wp.length(D[a]) * wp.length(D[b]) or ln == wp.float64(0.0):
                continue
            n = n / ln
            for sgn in range(2):
                nn = n
                if sgn == 1:
                    nn = -n
                e = _support_gap(nn, dc, g0, g1, g2, hb)
                if e > best:
                    best = e
                    bi = a
                    bj = b + NDIR * sgn
                    if need_jac == 2 and best > pad:
                        done = 1
    if ldc > wp.float64(0.0) and done == 0:
        e = _support_gap(dc / ldc, dc, g0, g1, g2, hb)
        if e > best:
            best = e
            bi = NDIR
            bj = 0
    val[i] = -(best - pad)
    cand[i] = bi * 2 * NDIR + bj
    if need_jac != 1:
        return
    for d in range(nf):
        jac[i, d] = wp.float64(0.0)
    if bi < 0:
        return
    # gradient of e at the chosen candidate (normal a function of k through the generators)
    sgf = wp.float64(1.0)
    b = bj
    if b >= NDIR:
        b = b - NDIR
        sgf = wp.float64(-1.0)
    for d in range(nf):
        ddc = _pz_dvec(A, t, sc, xw, nf, d)
        dg0 = _pz_dvec(A, t, sg, xw, nf, d)
        dg1 = _pz_dvec(A, t, sg + 1, xw, nf, d)
        dg2 = _pz_dvec(A, t, sg + 2, xw, nf, d)
        n = wp.vec3d()
        dn = wp.vec3d()
        if bi == NDIR:
            n = dc
            dn = ddc
        else:
            dD = _dirs(dg0, dg1, dg2)
            for l in range(3):
                dD[l] = wp.vec3d()
            n = wp.cross(D[bi], D[b]) * sgf
            dn = (wp.cross(dD[bi], D[b]) + wp.cross(D[bi], dD[b])) * sgf
        ln = wp.length(n)
        u = n / ln
        du = (dn - u * wp.dot(u, dn)) / ln
        de = wp.dot(du, dc) + wp.dot(u, ddc)
        p0 = wp.dot(u, g0)
        dp0 = wp.dot(du, g0) + wp.dot(u, dg0)
        if p0 >= wp.float64(0.0):
            de -= dp0
        else:
            de += dp0
        p1 = wp.dot(u, g1)
        p2 = wp.dot(u, g2)
        rho = wp.sqrt(p1 * p1 + p2 * p2)
        if rho > RHO_TOL:
            de -= (p1 * (wp.dot(du, g1) + wp.dot(u, dg1)) + p2 * (wp.dot(du, g2) + wp.dot(u, dg2))) / rho
        for l in range(3):
            if u[l] >= wp.float64(0.0):
                de -= du[l] * hb[l]
            else:
                de += du[l] * hb[l]
        jac[i, d] = -de


# Self-intersection with both volumes sliced at k: volumes a and b can meet only if
# d(k) = c_a(k) - c_b(k) lies in Z_a(k) (+) Z_b(k) (+) (res_a + res_b) (both zero-centred and symmetric),
# so any unit n with n.d - s_a(n) - s_b(n) - sum |n_i| (res_a + res_b)_i > 0 certifies the pair.
# Candidates: cross products of pairs of {e_x, e_y, e_z, a0, a1, a2, a1 +- a2, b0, b1, b2, b1 +- b2}
# and the direction of d.

NDIR_SELF = 13
mat133d = wp.types.matrix(shape=(13, 3), dtype=wp.float64)


@wp.func
def _disk_support(n: wp.vec3d, g0: wp.vec3d, g1: wp.vec3d, g2: wp.vec3d) -> wp.float64:
    p1 = wp.dot(n, g1)
    p2 = wp.dot(n, g2)
    return wp.abs(wp.dot(n, g0)) + wp.sqrt(p1 * p1 + p2 * p2)


@wp.func
def _disk_support_d(
    u: wp.vec3d, du: wp.vec3d, g0: wp.vec3d, g1: wp.vec3d, g2: wp.vec3d, dg0: wp.vec3d, dg1: wp.vec3d, dg2: wp.vec3d
) -> wp.float64:
    """Directional derivative of _disk_support along (du, dg) (subgradient at the kinks)."""
    p0 = wp.dot(u, g0)
    dp0 = wp.dot(du, g0) + wp.dot(u, dg0)
    out = dp0
    if p0 < wp.float64(0.0):
        out = -dp0
    p1 = wp.dot(u, g1)
    p2 = wp.dot(u, g2)
    rho = wp.sqrt(p1 * p1 + p2 * p2)
    if rho > RHO_TOL:
        out += (p1 * (wp.dot(du, g1) + wp.dot(u, dg1)) + p2 * (wp.dot(du, g2) + wp.dot(u, dg2))) / rho
    return out


@wp.func
def _dirs_self(a0: wp.vec3d, a1: wp.vec3d, a2: wp.vec3d, b0: wp.vec3d, b1: wp.vec3d, b2: wp.vec3d, axes: wp.float64) -> mat133d:
    """Candidate directions (axes = 1: e_x, e_y, e_z first; 0: zeros there, for derivatives)."""
    D = mat133d()
    D[0] = wp.vec3d(axes, wp.float64(0.0), wp.float64(0.0))
    D[1] = wp.vec3d(wp.float64(0.0), axes, wp.float64(0.0))
    D[2] = wp.vec3d(wp.float64(0.0), wp.float64(0.0), axes)
    D[3] = a0
    D[4] = a1
    D[5] = a2
    D[6] = a1 + a2
    D[7] = a1 - a2
    D[8] = b0
    D[9] = b1
    D[10] = b2
    D[11] = b1 + b2
    D[12] = b1 - b2
    return D


@wp.func
def _gap_self(
    n: wp.vec3d, dd: wp.vec3d, a0: wp.vec3d, a1: wp.vec3d, a2: wp.vec3d, b0: wp.vec3d, b1: wp.vec3d, b2: wp.vec3d, hb: wp.vec3d
) -> wp.float64:
    s = _disk_support(n, a0, a1, a2) + _disk_support(n, b0, b1, b2)
    s += wp.abs(n[0]) * hb[0] + wp.abs(n[1]) * hb[1] + wp.abs(n[2]) * hb[2]
    return wp.dot(n, dd) - s


@wp.kernel
def slice_self_sliced(
    # Model:
    pair_a: wp.array(dtype=wp.int32),
    pair_b: wp.array(dtype=wp.int32),
    # Data in:
    slot0: int,
    gen_slot0: int,
    n_t: int,
    A: Arena,
    res: wp.array2d(dtype=wp.vec3d),
    x: wp.array2d(dtype=wp.float64),
    rows: wp.array(dtype=wp.int32),
    need_jac: int,
    # Data out:
    val: wp.array(dtype=wp.float64),
    jac: wp.array2d(dtype=wp.float64),
):
    """h(k) of self pairs with both volumes sliced at k (see the comment above) and its gradient.

    rows: (n_rows,) flattened r * n_p + p (r = w * n_t + interval, the ``sd`` layout with one
    obstacle slot); volume centres in slot0 + v, generators in gen_slot0 + 3 v + g; res
    (nworld * n_t, n_vol) [m]; x (nx, n_q). Outputs val (n_rows,) [m], h < 0 certified; jac (n_rows, n_q) only with need_jac 1.
    """
    i = wp.tid()
    r = rows[i]
    n_p = pair_a.shape[0]
    p = r % n_p
    t = r // n_p
    xw = x[(t // n_t) % x.shape[0]]
    nf = xw.shape[0]
    va = pair_a[p]
    vb = pair_b[p]
    sa = gen_slot0 + 3 * va
    sb = gen_slot0 + 3 * vb
    # each slot evaluated once: its value and the magnitude bounding its rounding (pz_eval3)
    ca4 = pz_eval3(A, t, slot0 + va, xw, nf)
    cb4 = pz_eval3(A, t, slot0 + vb, xw, nf)
    a04 = pz_eval3(A, t, sa, xw, nf)
    a14 = pz_eval3(A, t, sa + 1, xw, nf)
    a24 = pz_eval3(A, t, sa + 2, xw, nf)
    b04 = pz_eval3(A, t, sb, xw, nf)
    b14 = pz_eval3(A, t, sb + 1, xw, nf)
    b24 = pz_eval3(A, t, sb + 2, xw, nf)
    dd = wp.vec3d(ca4[0], ca4[1], ca4[2]) - wp.vec3d(cb4[0], cb4[1], cb4[2])
    a0 = wp.vec3d(a04[0], a04[1], a04[2])
    a1 = wp.vec3d(a14[0], a14[1], a14[2])
    a2 = wp.vec3d(a24[0], a24[1], a24[2])
    b0 = wp.vec3d(b04[0], b04[1], b04[2])
    b1 = wp.vec3d(b14[0], b14[1], b14[2])
    b2 = wp.vec3d(b24[0], b24[1], b24[2])
    hb = res[t, va] + res[t, vb]
    D = _dirs_self(a0, a1, a2, b0, b1, b2, wp.float64(1.0))
    best = -H_NONE
    bi = int(-1)
    bj = int(-1)
    for a in range(NDIR_SELF):
        for b in range(a + 1, NDIR_SELF):
            n = wp.cross(D[a], D[b])
            ln = wp.length(n)
            if ln <= PARALLEL_TOL * wp.length(D[a]) * wp.length(D[b]) or ln == wp.float64(0.0):
                continue
            n = n / ln
            for sgn in range(2):
                nn = n
                if sgn == 1:
                    nn = -n
                e = _gap_self(nn, dd, a0, a1, a2, b0, b1, b2, hb)
                if e > best:
                    best = e
                    bi = a
                    bj = b + NDIR_SELF * sgn
    ld = wp.length(dd)
    if ld > wp.float64(0.0):
        e = _gap_self(dd / ld, dd, a0, a1, a2, b0, b1, b2, hb)
        if e > best:
            best = e
            bi = NDIR_SELF
            bj = 0
    scale = wp.abs(dd[0]) + wp.abs(dd[1]) + wp.abs(dd[2]) + hb[0] + hb[1] + hb[2]
    scale += wp.length(a0) + wp.length(a1) + wp.length(a2) + wp.length(b0) + wp.length(b1) + wp.length(b2)
    smag = ca4[3] + cb4[3] + a04[3] + a14[3] + a24[3] + b04[3] + b14[3] + b24[3]
    val[i] = -(best - B_PAD * scale - fp_pad(smag))
    if need_jac != 1:
        return
    for d in range(nf):
        jac[i, d] = wp.float64(0.0)
    if bi < 0:
        return
    sgf = wp.float64(1.0)
    b = bj
    if b >= NDIR_SELF:
        b = b - NDIR_SELF
        sgf = wp.float64(-1.0)
    for d in range(nf):
        ddd = _pz_dvec(A, t, slot0 + va, xw, nf, d) - _pz_dvec(A, t, slot0 + vb, xw, nf, d)
        da0 = _pz_dvec(A, t, sa, xw, nf, d)
        da1 = _pz_dvec(A, t, sa + 1, xw, nf, d)
        da2 = _pz_dvec(A, t, sa + 2, xw, nf, d)
        db0 = _pz_dvec(A, t, sb, xw, nf, d)
        db1 = _pz_dvec(A, t, sb + 1, xw, nf, d)
        db2 = _pz_dvec(A, t, sb + 2, xw, nf, d)
        n = wp.vec3d()
        dn = wp.vec3d()
        if bi == NDIR_SELF:
            n = dd
            dn = ddd
        else:
            dD = _dirs_self(da0, da1, da2, db0, db1, db2, wp.float64(0.0))
            n = wp.cross(D[bi], D[b]) * sgf
            dn = (wp.cross(dD[bi], D[b]) + wp.cross(D[bi], dD[b])) * sgf
        ln = wp.length(n)
        u = n / ln
        du = (dn - u * wp.dot(u, dn)) / ln
        de = wp.dot(du, dd) + wp.dot(u, ddd)
        de -= _disk_support_d(u, du, a0, a1, a2, da0, da1, da2)
        de -= _disk_support_d(u, du, b0, b1, b2, db0, db1, db2)
        for l in range(3):
            if u[l] >= wp.float64(0.0):
                de -= du[l] * hb[l]
            else:
                de += du[l] * hb[l]
        jac[i, d] = -de
