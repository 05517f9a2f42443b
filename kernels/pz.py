"""Polynomial-zonotope algebra as Warp functions (device code only).

A PZ lives in one *slot* of a per-thread arena (one thread per time interval). A slot holds a
scalar, a 3-vector or a 3x3 matrix (row-major) PZ as up to ``nmono`` terms that *share* packed
exponent keys (sorted, the centre key 0 first), each with a coefficient of up to 9 components,
plus a non-negative radius per component that soundly absorbs everything that is not a
polynomial in the factors k (time inside the interval, tracking error, interval inertias,
truncated terms). Sharing keys across components makes a matrix product one merge, not nine.

Rules (those of the numpy oracle ``tests/oracle/pz.py``, applied per component):
- sums merge terms and add radii; products are exact polynomial products with radius
  r = |P1| (x) r2 + r1 (x) |P2| + r1 (x) r2, where (x) is the same bilinear map on magnitudes and
  |P| the entrywise sum of |coefficients|;
- a product term whose exponent of some factor exceeds 15 goes to the radius (counted);
- terms below ``tol`` and, beyond the budget, the smallest (sum of |components|) go to the radius;
- every operation adds ROUND * (bound of its result) to the radius to cover float64 rounding.

Compile shape: ``pz_prod`` and ``pz_axpby`` are out of line (``@wp.func(inline=False)``), one copy each
with the sort/merge/reduce machinery inlined into it, called with a runtime op code; everything else is
left to the compiler. NVRTC otherwise inlines every product and sum of a kernel (the PZ-RNEA has
hundreds), which took the rnea module's first CUDA compile to minutes (``benchmarks/bench_compile.py``).
Out-of-line calls pass the Arena struct by value, so the small, frequent routines (copy, lin_const,
merge, sort, store) stay inlinable: the CPU path keeps its speed and its results bit for bit.

Flags per thread (``Arena.flags[t, :]``): [0] exponent overflows, [1] scratch overflows (must stay
0), [2] truncations (terms moved to the radius by the budget), [3] most terms seen before reduction.
"""

import warp as wp

wp.set_module_options({"enable_backward": False, "max_unroll": 1})

vec9d = wp.types.vector(length=9, dtype=wp.float64)

BITS = wp.constant(4)
EMAX = wp.constant(15)
# bit 4(i+1) receives the carry out of factor i's 4-bit field (i = 0..6)
CARRY_MASK = wp.constant(0x11111110)
# lowest bit of each field: a key with none of them set has only even exponents
ODD_MASK = wp.constant(0x1111111)
ROUND = wp.constant(wp.float64(8.881784197001252e-16))  # 2^-50
# Rounding of an *evaluation* (slicing a slot at k, a sup over K): the arena's sets are sound in
# exact arithmetic (ROUND above), but summing a slot's terms in float64 errs by at most
# gamma_n * (sum of |terms|), gamma_n ~ n u with u = 2^-53 and n the operations on the longest path:
# <= 64 terms, monomials of degree <= 7 * 15, the 14 dense error generators and a few additions,
# n < 200 so gamma_n < 2.3e-14. FP_REL = 2^-44 (5.7e-14) bounds it with a factor 2.5 to spare;
# FP_ABS covers underflow. Every certified value (the re-check's slices) and every screening sup
# carry this pad, so no rounding can flip a verdict. Every device computes in float64.
FP_REL = wp.constant(wp.float64(5.684341886080802e-14))  # 2^-44
FP_ABS = wp.constant(wp.float64(1e-300))
# dense affine error layer (opt-in, ``Arena.edense != 0``): per slot a fixed block of NE x NEC
# coefficients, ecoef[t, s, i * NEC + c]: c = 0 the constant, c = 1 + j the k_j coefficient of the
# generator G_i(k) of error factor x_i in [-1, 1] (i = 0..6: e_1..e_7, 7..13: e_dot_1..e_dot_7), so
# the slot is P(k) + sum_i G_i(k) x_i + [-rad, rad] with G_i affine in k. Products keep the part of
# P (x) G that is affine in k; the rest (k x k x e, e x e) goes to the radius. enz[t, s] is the
# mask of the factors present (0: no block).
NE = wp.constant(14)
NEC = wp.constant(8)
NEB = wp.constant(112)

FLAG_EXP_OVERFLOW = wp.constant(0)
FLAG_SCRATCH_OVERFLOW = wp.constant(1)
FLAG_TRUNCATED = wp.constant(2)
FLAG_MAX_TERMS = wp.constant(3)

# bilinear maps z = op(x, y) on coefficient vectors (s: scalar, v: 3-vector, m: 3x3 row-major)
OP_SS = wp.constant(0)  # s * s -> s
OP_SV = wp.constant(1)  # s * v -> v
OP_SM = wp.constant(2)  # s * m -> m
OP_MV = wp.constant(3)  # m v -> v
OP_MTV = wp.constant(4)  # m^T v -> v
OP_MM = wp.constant(5)  # m m -> m
OP_CROSS = wp.constant(6)  # v x v -> v
OP_DOT = wp.constant(7)  # v . v -> s
OP_VS = wp.constant(8)  # v * s -> v
OP_MTM = wp.constant(9)  # m^T m -> m


@wp.struct
class Arena:
    """Per-thread PZ storage. Row t of every array is one thread's: with a world axis the host lays
    the rows out world-major, t = w * n_t + interval (``waitr_warp.reachability.arena.make_arena``).

    key: (n_t, n_slots, nmono) int32 packed exponents (4 bits per factor); coef: (n_t, n_slots, nmono)
    vec9d coefficients; cnt: (n_t, n_slots) int32 terms (>= 1, the centre); rad: (n_t, n_slots)
    vec9d radii >= 0; wid: (n_t, n_slots) int32 components in use (1, 3 or 9);
    skey/scoef: (n_t, 2, n_scratch) ping-pong scratch; mag: (n_t, n_scratch) selection scratch;
    flags: (n_t, 4) int32; nmono: term budget (centre included); tol: terms whose components sum
    below it in magnitude go to the radius. Dense error layer (edense != 0, see NE): ecoef
    (n_t, n_slots, NEB) vec9d, enz (n_t, n_slots) int32 (mask of the factors in use), escr (n_t, NEB)
    scratch; with edense = 0 they are (1, ...) placeholders and never read.
    """

    key: wp.array3d(dtype=wp.int32)
    coef: wp.array3d(dtype=vec9d)
    cnt: wp.array2d(dtype=wp.int32)
    rad: wp.array2d(dtype=vec9d)
    wid: wp.array2d(dtype=wp.int32)
    skey: wp.array3d(dtype=wp.int32)
    scoef: wp.array3d(dtype=vec9d)
    mag: wp.array2d(dtype=wp.float64)
    flags: wp.array2d(dtype=wp.int32)
    nmono: int
    tol: wp.float64
    edense: int
    ecoef: wp.array3d(dtype=vec9d)
    enz: wp.array2d(dtype=wp.int32)
    escr: wp.array2d(dtype=vec9d)


@wp.func
def vabs(x: vec9d) -> vec9d:
    y = vec9d()
    for i in range(9):
        y[i] = wp.abs(x[i])
    return y


@wp.func
def op_width(op: int, wa: int, wb: int) -> int:
    if op == OP_SS or op == OP_DOT:
        return 1
    if op == OP_SM or op == OP_MM or op == OP_MTM:
        return 9
    return 3


@wp.func
def bil(op: int, x: vec9d, y: vec9d, sg: wp.float64) -> vec9d:
    """z = op(x, y); sg = -1 for the map itself, +1 for its magnitude bound (used on |x|, |y|)."""
    z = vec9d()
    if op == OP_SS:
        z[0] = x[0] * y[0]
    elif op == OP_SV:
        for i in range(3):
            z[i] = x[0] * y[i]
    elif op == OP_VS:
        for i in range(3):
            z[i] = x[i] * y[0]
    elif op == OP_SM:
        for i in range(9):
            z[i] = x[0] * y[i]
    elif op == OP_MV:
        for r in range(3):
            z[r] = x[3 * r] * y[0] + x[3 * r + 1] * y[1] + x[3 * r + 2] * y[2]
    elif op == OP_MTV:
        for r in range(3):
            z[r] = x[r] * y[0] + x[3 + r] * y[1] + x[6 + r] * y[2]
    elif op == OP_MM:
        for r in range(3):
            for c in range(3):
                z[3 * r + c] = x[3 * r] * y[c] + x[3 * r + 1] * y[3 + c] + x[3 * r + 2] * y[6 + c]
    elif op == OP_MTM:
        for r in range(3):
            for c in range(3):
                z[3 * r + c] = x[r] * y[c] + x[3 + r] * y[3 + c] + x[6 + r] * y[6 + c]
    elif op == OP_CROSS:
        z[0] = x[1] * y[2] + sg * x[2] * y[1]
        z[1] = x[2] * y[0] + sg * x[0] * y[2]
        z[2] = x[0] * y[1] + sg * x[1] * y[0]
    elif op == OP_DOT:
        z[0] = x[0] * y[0] + x[1] * y[1] + x[2] * y[2]
    return z


# ------------------------------------------------------------------------------------------------
# dense affine error layer (edense != 0; see NE). enz[t, s] is a bit mask of the error factors
# present: factor i's NEC coefficients are valid only when bit i is set (zero otherwise, whatever
# the array holds), so a slot that depends on few joints' errors costs little.


@wp.func
def has_err(A: Arena, t: int, s: int) -> int:
    """Mask of the error factors slot s carries (0: none, or the layer is off)."""
    if A.edense == 0:
        return 0
    return A.enz[t, s]


@wp.func
def _err_clear(A: Arena, t: int, s: int):
    if A.edense != 0:
        A.enz[t, s] = 0


@wp.func
def pz_err_box(A: Arena, t: int, s: int) -> vec9d:
    """Entrywise bound of |sum_i G_i(k) x_i| over the box: the sum of every |block coefficient|."""
    b = vec9d()
    mk = has_err(A, t, s)
    if mk != 0:
        for i in range(NE):
            if ((mk >> i) & 1) != 0:
                for c in range(NEC):
                    b = b + vabs(A.ecoef[t, s, i * NEC + c])
    return b


@wp.func
def pz_set_err(A: Arena, t: int, s: int, ie: int, g: wp.float64):
    """Give scalar slot s the dense error part g x_ie (ie in 0..13), replacing any block. Needs edense."""
    for c in range(NEC):
        A.ecoef[t, s, ie * NEC + c] = vec9d()
    v = vec9d()
    v[0] = g
    A.ecoef[t, s, ie * NEC] = v
    A.enz[t, s] = 1 << ie


@wp.func
def pz_add_err(A: Arena, t: int, s: int, ie: int, g: wp.float64):
    """Add g x_ie to the dense error part of scalar slot s. Needs edense."""
    mk = A.enz[t, s]
    if ((mk >> ie) & 1) == 0:
        for c in range(NEC):
            A.ecoef[t, s, ie * NEC + c] = vec9d()
    v = A.ecoef[t, s, ie * NEC]
    v[0] = v[0] + g
    A.ecoef[t, s, ie * NEC] = v
    A.enz[t, s] = mk | (1 << ie)


@wp.func
def _lin_index(key: int) -> int:
    """j if key is the monomial k_j (exponent 1 of one factor j < NEC - 1), else -1."""
    for j in range(NEC - 1):
        if key == (1 << (BITS * j)):
            return j
    return -1


@wp.func
def _err_side(A: Arena, t: int, p: int, e: int, op: int, w: wp.float64, p_left: int) -> vec9d:
    """escr[t] += the part of w op(P_p(k), E_e(k) x) (p_left != 0) or w op(E_e(k) x, P_p(k)) that is
    affine in k, for the factors of e (escr zeroed there before); returns the entrywise bound of the
    dropped part (P's k_j terms times G's k_l terms, and P's terms of degree >= 2 times all of G:
    |k^alpha| <= 1 on the box)."""
    one = wp.float64(1.0)
    mk = A.enz[t, e]
    e0 = vec9d()
    el = vec9d()
    for i in range(NE):
        if ((mk >> i) & 1) != 0:
            e0 = e0 + vabs(A.ecoef[t, e, i * NEC])
            for c in range(1, NEC):
                el = el + vabs(A.ecoef[t, e, i * NEC + c])
    plin = vec9d()
    phi = vec9d()
    for m in range(A.cnt[t, p]):
        cf = w * A.coef[t, p, m]
        if m == 0:
            for i in range(NE):
                if ((mk >> i) & 1) != 0:
                    for c in range(NEC):
                        q = i * NEC + c
                        if p_left != 0:
                            A.escr[t, q] = A.escr[t, q] + bil(op, cf, A.ecoef[t, e, q], -one)
                        else:
                            A.escr[t, q] = A.escr[t, q] + bil(op, A.ecoef[t, e, q], cf, -one)
        else:
            j = _lin_index(A.key[t, p, m])
            if j >= 0:
                for i in range(NE):
                    if ((mk >> i) & 1) != 0:
                        q = i * NEC + 1 + j
                        if p_left != 0:
                            A.escr[t, q] = A.escr[t, q] + bil(op, cf, A.ecoef[t, e, i * NEC], -one)
                        else:
                            A.escr[t, q] = A.escr[t, q] + bil(op, A.ecoef[t, e, i * NEC], cf, -one)
                plin = plin + vabs(cf)
            else:
                phi = phi + vabs(cf)
    if p_left != 0:
        return bil(op, plin, el, one) + bil(op, phi, e0 + el, one)
    return bil(op, el, plin, one) + bil(op, e0 + el, phi, one)


@wp.func
def _err_zero_scr(A: Arena, t: int, mk: int):
    for i in range(NE):
        if ((mk >> i) & 1) != 0:
            for c in range(NEC):
                A.escr[t, i * NEC + c] = vec9d()


@wp.func
def _err_write(A: Arena, t: int, out: int, mk: int, mk_acc: int):
    """Slot out's block = escr[t] on the factors mk (+ out's own block on mk_acc); rounding to its radius."""
    eb = vec9d()
    for i in range(NE):
        bs = (mk >> i) & 1
        bo = (mk_acc >> i) & 1
        if bs != 0 or bo != 0:
            for c in range(NEC):
                q = i * NEC + c
                v = vec9d()
                if bs != 0:
                    v = A.escr[t, q]
                if bo != 0:
                    v = v + A.ecoef[t, out, q]
                A.ecoef[t, out, q] = v
                eb = eb + vabs(v)
    A.enz[t, out] = mk | mk_acc
    A.rad[t, out] = A.rad[t, out] + ROUND * eb


@wp.func
def err_component(A: Arena, t: int, out: int, v: int, c: int):
    """Block of scalar slot out = component c of slot v's block (out != v)."""
    mk = has_err(A, t, v)
    if mk != 0:
        for i in range(NE):
            if ((mk >> i) & 1) != 0:
                for cc in range(NEC):
                    x = vec9d()
                    x[0] = A.ecoef[t, v, i * NEC + cc][c]
                    A.ecoef[t, out, i * NEC + cc] = x
        A.enz[t, out] = mk
    else:
        _err_clear(A, t, out)


@wp.func
def pz_dense_sup(A: Arena, t: int, s: int, x: wp.array(dtype=wp.float64), c: int) -> wp.float64:
    """sup over the error factors of component c's dense error part at k = x: sum_i |G_i(x)|."""
    tot = wp.float64(0.0)
    mk = has_err(A, t, s)
    for i in range(NE):
        if ((mk >> i) & 1) != 0:
            g = A.ecoef[t, s, i * NEC][c]
            for j in range(NEC - 1):
                g += A.ecoef[t, s, i * NEC + 1 + j][c] * x[j]
            tot += wp.abs(g)
    return tot


@wp.func
def pz_dense_sup_dx(A: Arena, t: int, s: int, x: wp.array(dtype=wp.float64), c: int, d: int) -> wp.float64:
    """A subgradient in x_d of pz_dense_sup: sum_i sign(G_i(x)) dG_i/dx_d (0 for d >= NEC - 1)."""
    tot = wp.float64(0.0)
    mk = has_err(A, t, s)
    if d < NEC - 1:
        for i in range(NE):
            if ((mk >> i) & 1) != 0:
                g = A.ecoef[t, s, i * NEC][c]
                for j in range(NEC - 1):
                    g += A.ecoef[t, s, i * NEC + 1 + j][c] * x[j]
                tot += wp.sign(g) * A.ecoef[t, s, i * NEC + 1 + d][c]
    return tot


# ------------------------------------------------------------------------------------------------
# setters and queries


@wp.func
def pz_set_const(A: Arena, t: int, s: int, c: vec9d, w: int):
    A.key[t, s, 0] = 0
    A.coef[t, s, 0] = c
    A.cnt[t, s] = 1
    A.rad[t, s] = vec9d()
    A.wid[t, s] = w
    _err_clear(A, t, s)


@wp.func
def pz_set_scalar(A: Arena, t: int, s: int, c: wp.float64, r: wp.float64):
    """Scalar c + [-r, r] (interval conversion)."""
    v = vec9d()
    v[0] = c
    pz_set_const(A, t, s, v, 1)
    rr = vec9d()
    rr[0] = r
    A.rad[t, s] = rr


@wp.func
def pz_set_factor(A: Arena, t: int, s: int, c: wp.float64, i: int, g: wp.float64, r: wp.float64):
    """Scalar c + g x_i + [-r, r] (exact)."""
    pz_set_scalar(A, t, s, c, r)
    if g != wp.float64(0.0):
        A.key[t, s, 1] = 1 << (BITS * i)
        v = vec9d()
        v[0] = g
        A.coef[t, s, 1] = v
        A.cnt[t, s] = 2


@wp.func
def pz_flatten_err(A: Arena, t: int, s: int):
    """Move the dense error block of slot s into its radius (|coefficients|): a k-only PZ again."""
    A.rad[t, s] = A.rad[t, s] + pz_err_box(A, t, s)
    _err_clear(A, t, s)


@wp.func
def pz_set_vec(A: Arena, t: int, s: int, c: wp.vec3d, r: wp.vec3d):
    v = vec9d()
    rr = vec9d()
    for i in range(3):
        v[i] = c[i]
        rr[i] = r[i]
    pz_set_const(A, t, s, v, 3)
    A.rad[t, s] = rr


@wp.func
def pz_set_mat(A: Arena, t: int, s: int, c: wp.mat33d, r: wp.mat33d):
    v = vec9d()
    rr = vec9d()
    for i in range(3):
        for j in range(3):
            v[3 * i + j] = c[i, j]
            rr[3 * i + j] = r[i, j]
    pz_set_const(A, t, s, v, 9)
    A.rad[t, s] = rr


@wp.func
def pz_copy(A: Arena, t: int, dst: int, src: int):
    n = A.cnt[t, src]
    for m in range(n):
        A.key[t, dst, m] = A.key[t, src, m]
        A.coef[t, dst, m] = A.coef[t, src, m]
    A.cnt[t, dst] = n
    A.rad[t, dst] = A.rad[t, src]
    A.wid[t, dst] = A.wid[t, src]
    if A.edense != 0 and dst != src:
        mk = A.enz[t, src]
        A.enz[t, dst] = mk
        for i in range(NE):
            if ((mk >> i) & 1) != 0:
                for c in range(NEC):
                    A.ecoef[t, dst, i * NEC + c] = A.ecoef[t, src, i * NEC + c]


@wp.func
def pz_add_rad(A: Arena, t: int, s: int, c: int, r: wp.float64):
    v = A.rad[t, s]
    v[c] = v[c] + r
    A.rad[t, s] = v


@wp.func
def pz_poly_bound(A: Arena, t: int, s: int) -> vec9d:
    """Entrywise sum of |coefficients| (centre included), radius excluded."""
    b = vec9d()
    for m in range(A.cnt[t, s]):
        b = b + vabs(A.coef[t, s, m])
    return b


@wp.func
def pz_dev_bound(A: Arena, t: int, s: int) -> vec9d:
    """Entrywise bound of |P - centre|: non-centre |coefficients|, the dense error block and the radius."""
    b = A.rad[t, s] + pz_err_box(A, t, s)
    for m in range(1, A.cnt[t, s]):
        b = b + vabs(A.coef[t, s, m])
    return b


@wp.func
def mono_hi(key: int, g: wp.float64) -> wp.float64:
    """sup over the box [-1, 1]^nf of g x^alpha (key = alpha, not the centre): g^+ when every exponent
    is even (x^alpha in [0, 1]), |g| otherwise (x^alpha in [-1, 1]). The one even/odd rule of the engine."""
    if (key & ODD_MASK) == 0:
        return wp.max(g, wp.float64(0.0))
    return wp.abs(g)


@wp.func
def mono_lo(key: int, g: wp.float64) -> wp.float64:
    """inf over the box of g x^alpha: -(-g)^+ for even exponents, -|g| otherwise (see mono_hi)."""
    if (key & ODD_MASK) == 0:
        return wp.min(g, wp.float64(0.0))
    return -wp.abs(g)


@wp.func
def pz_sup(A: Arena, t: int, s: int, c: int) -> wp.float64:
    v = A.coef[t, s, 0][c] + A.rad[t, s][c] + pz_err_box(A, t, s)[c]
    for m in range(1, A.cnt[t, s]):
        v += mono_hi(A.key[t, s, m], A.coef[t, s, m][c])
    return v


@wp.func
def pz_inf(A: Arena, t: int, s: int, c: int) -> wp.float64:
    v = A.coef[t, s, 0][c] - A.rad[t, s][c] - pz_err_box(A, t, s)[c]
    for m in range(1, A.cnt[t, s]):
        v += mono_lo(A.key[t, s, m], A.coef[t, s, m][c])
    return v


@wp.func
def monomial(key: int, x: wp.array(dtype=wp.float64), nf: int) -> wp.float64:
    v = wp.float64(1.0)
    for i in range(nf):
        e = (key >> (BITS * i)) & EMAX
        for _ in range(e):
            v = v * x[i]
    return v


@wp.func
def monomial_dx(key: int, x: wp.array(dtype=wp.float64), nf: int, d: int) -> wp.float64:
    """d/dx_d of x^alpha."""
    ed = (key >> (BITS * d)) & EMAX
    if ed == 0:
        return wp.float64(0.0)
    v = wp.float64(ed)
    for i in range(nf):
        e = (key >> (BITS * i)) & EMAX
        if i == d:
            e = e - 1
        for _ in range(e):
            v = v * x[i]
    return v


@wp.func
def pz_eval_mag(A: Arena, t: int, s: int, x: wp.array(dtype=wp.float64), nf: int) -> vec9d:
    """Entrywise sum of |coefficient * monomial| at x: the magnitude that bounds the rounding of
    :func:`pz_eval` (see FP_REL)."""
    v = vec9d()
    for m in range(A.cnt[t, s]):
        v = v + vabs(A.coef[t, s, m]) * wp.abs(monomial(A.key[t, s, m], x, nf))
    return v


@wp.func
def pz_eval_c(A: Arena, t: int, s: int, x: wp.array(dtype=wp.float64), nf: int, c: int) -> wp.vec2d:
    """(value, magnitude) of component c's polynomial part at x: the value as :func:`pz_eval` sums
    it (the same operations, so the same bits) and the sum of |coefficient * monomial| that bounds
    its rounding (see FP_REL), in one pass over the terms."""
    v = wp.float64(0.0)
    mag = wp.float64(0.0)
    for m in range(A.cnt[t, s]):
        term = A.coef[t, s, m][c] * monomial(A.key[t, s, m], x, nf)
        v = v + term
        mag = mag + wp.abs(term)
    return wp.vec2d(v, mag)


@wp.func
def pz_eval3(A: Arena, t: int, s: int, x: wp.array(dtype=wp.float64), nf: int) -> wp.vec4d:
    """(x, y, z, magnitude) of a vector slot's polynomial part at x: the components as :func:`pz_eval`
    sums them (same bits) and the sum over the 3 components of |coefficient * monomial| (FP_REL)."""
    v = wp.vec4d()
    for m in range(A.cnt[t, s]):
        mono = monomial(A.key[t, s, m], x, nf)
        cf = A.coef[t, s, m]
        for c in range(3):
            term = cf[c] * mono
            v[c] = v[c] + term
            v[3] = v[3] + wp.abs(term)
    return v


@wp.func
def pz_dense_mag(A: Arena, t: int, s: int, x: wp.array(dtype=wp.float64), c: int) -> wp.float64:
    """sum_i (|G_i0| + sum_j |G_ij x_j|) of component c: the magnitude that bounds the rounding of
    :func:`pz_dense_sup` (see FP_REL)."""
    tot = wp.float64(0.0)
    mk = has_err(A, t, s)
    for i in range(NE):
        if ((mk >> i) & 1) != 0:
            tot += wp.abs(A.ecoef[t, s, i * NEC][c])
            for j in range(NEC - 1):
                tot += wp.abs(A.ecoef[t, s, i * NEC + 1 + j][c] * x[j])
    return tot


@wp.func
def fp_pad(mag: wp.float64) -> wp.float64:
    """Bound on the float64 rounding error of a value evaluated from terms of total magnitude ``mag``
    (FP_REL * mag + FP_ABS): added to every certified value and every screening sup."""
    return FP_REL * mag + FP_ABS


@wp.func
def pz_sup_padded(A: Arena, t: int, s: int, c: int) -> wp.float64:
    """:func:`pz_sup` plus the bound of its own rounding: a row screened out on it (<= 0) holds for
    every k in exact arithmetic."""
    mag = pz_poly_bound(A, t, s)[c] + A.rad[t, s][c] + pz_err_box(A, t, s)[c]
    return pz_sup(A, t, s, c) + fp_pad(mag)


@wp.func
def pz_eval(A: Arena, t: int, s: int, x: wp.array(dtype=wp.float64), nf: int) -> vec9d:
    """Polynomial part at the slice point x (radius and dense error block excluded: see pz_dense_sup), all
    components."""
    v = vec9d()
    for m in range(A.cnt[t, s]):
        v = v + A.coef[t, s, m] * monomial(A.key[t, s, m], x, nf)
    return v


# ------------------------------------------------------------------------------------------------
# scratch handling: sort by key, combine duplicates, reduce to the budget, store


@wp.func
def _merge(A: Arena, t: int, src: int, lo: int, mid: int, hi: int):
    """Merge sorted scratch runs [lo, mid) and [mid, hi) of buffer src into buffer 1 - src."""
    dst = 1 - src
    i = lo
    j = mid
    o = lo
    while o < hi:
        take_i = False
        if i < mid:
            if j >= hi:
                take_i = True
            elif A.skey[t, src, i] <= A.skey[t, src, j]:
                take_i = True
        if take_i:
            A.skey[t, dst, o] = A.skey[t, src, i]
            A.scoef[t, dst, o] = A.scoef[t, src, i]
            i += 1
        else:
            A.skey[t, dst, o] = A.skey[t, src, j]
            A.scoef[t, dst, o] = A.scoef[t, src, j]
            j += 1
        o += 1


@wp.func
def _sort(A: Arena, t: int, n: int, width: int) -> int:
    """Bottom-up merge sort of buffer 0 [0, n) whose aligned runs of ``width`` are sorted.

    Returns the buffer (0 or 1) that holds the sorted sequence.
    """
    src = int(0)
    w = wp.max(width, 1)
    while w < n:
        lo = int(0)
        while lo < n:
            mid = wp.min(lo + w, n)
            hi = wp.min(lo + 2 * w, n)
            _merge(A, t, src, lo, mid, hi)
            lo += 2 * w
        src = 1 - src
        w = 2 * w
    return src


@wp.func
def _kth_largest(A: Arena, t: int, n: int, k: int) -> wp.float64:
    """k-th largest (1-based) of mag[t, 0:n] by quickselect (reorders mag)."""
    lo = int(0)
    hi = n - 1
    target = k - 1
    while lo < hi:
        pivot = A.mag[t, (lo + hi) // 2]
        i = lo
        j = hi
        while i <= j:
            while A.mag[t, i] > pivot:
                i += 1
            while A.mag[t, j] < pivot:
                j -= 1
            if i <= j:
                tmp = A.mag[t, i]
                A.mag[t, i] = A.mag[t, j]
                A.mag[t, j] = tmp
                i += 1
                j -= 1
        if target <= j:
            hi = j
        elif target >= i:
            lo = i
        else:
            lo = target
            hi = target
    return A.mag[t, target]


@wp.func
def _mag(c: vec9d, w: int) -> wp.float64:
    a = wp.float64(0.0)
    for i in range(w):
        a += wp.abs(c[i])
    return a


@wp.func
def _select(A: Arena, t: int, dst: int, n: int, keep: int, w: int) -> wp.vec2d:
    """Budget of the scratch terms [0, n) of buffer dst, keep >= 1 of them: (threshold, how many at
    it to keep); threshold -1: keep all."""
    if n <= keep:
        return wp.vec2d(wp.float64(-1.0), wp.float64(0.0))
    A.flags[t, FLAG_TRUNCATED] = A.flags[t, FLAG_TRUNCATED] + 1
    for q in range(n):
        A.mag[t, q] = _mag(A.scoef[t, dst, q], w)
    thr = _kth_largest(A, t, n, keep)
    above = int(0)
    for q in range(n):
        if _mag(A.scoef[t, dst, q], w) > thr:
            above += 1
    return wp.vec2d(thr, wp.float64(keep - above))


@wp.func
def _store(A: Arena, t: int, buf: int, n: int, out: int, rad_in: vec9d, w: int):
    """Combine equal keys of sorted scratch ``buf`` [0, n), reduce to the budget, write slot ``out``."""
    rad = rad_in
    i = int(0)
    center = vec9d()
    while i < n and A.skey[t, buf, i] == 0:
        center = center + A.scoef[t, buf, i]
        i += 1
    dst = 1 - buf
    nk = int(0)
    j = i
    while j < n:
        k = A.skey[t, buf, j]
        c = A.scoef[t, buf, j]
        j += 1
        while j < n and A.skey[t, buf, j] == k:
            c = c + A.scoef[t, buf, j]
            j += 1
        a = _mag(c, w)
        if a == wp.float64(0.0):
            continue
        if a < A.tol:
            rad = rad + vabs(c)
            continue
        A.skey[t, dst, nk] = k
        A.scoef[t, dst, nk] = c
        nk += 1
    if nk + 1 > A.flags[t, FLAG_MAX_TERMS]:
        A.flags[t, FLAG_MAX_TERMS] = nk + 1
    s0 = _select(A, t, dst, nk, A.nmono - 1, w)
    A.key[t, out, 0] = 0
    A.coef[t, out, 0] = center
    bound = vabs(center)
    cnt = int(1)
    thr = s0[0]
    n_at_thr = int(s0[1])
    for q in range(nk):
        c = A.scoef[t, dst, q]
        a = _mag(c, w)
        take = True
        if thr >= wp.float64(0.0):
            if a < thr:
                take = False
            elif a == thr:
                if n_at_thr > 0:
                    n_at_thr -= 1
                else:
                    take = False
        if take:
            A.key[t, out, cnt] = A.skey[t, dst, q]
            A.coef[t, out, cnt] = c
            cnt += 1
            bound = bound + vabs(c)
        else:
            rad = rad + vabs(c)
    A.cnt[t, out] = cnt
    A.wid[t, out] = w
    A.rad[t, out] = rad + ROUND * (bound + rad)


# ------------------------------------------------------------------------------------------------
# arithmetic


@wp.func(inline=False)
def pz_axpby(A: Arena, t: int, out: int, a: int, wa: wp.float64, b: int, wb: wp.float64):
    """out = wa a + wb b for PZs of equal width (out may alias a or b)."""
    na = A.cnt[t, a]
    nb = A.cnt[t, b]
    for m in range(na):
        A.skey[t, 0, m] = A.key[t, a, m]
        A.scoef[t, 0, m] = wa * A.coef[t, a, m]
    for m in range(nb):
        A.skey[t, 0, na + m] = A.key[t, b, m]
        A.scoef[t, 0, na + m] = wb * A.coef[t, b, m]
    _merge(A, t, 0, 0, na, na + nb)
    rad = wp.abs(wa) * A.rad[t, a] + wp.abs(wb) * A.rad[t, b]
    _store(A, t, 1, na + nb, out, rad, wp.max(A.wid[t, a], A.wid[t, b]))
    ha = has_err(A, t, a)
    hb = has_err(A, t, b)
    if ha != 0 or hb != 0:
        eb = vec9d()
        for i in range(NE):
            ba = (ha >> i) & 1
            bb = (hb >> i) & 1
            if ba != 0 or bb != 0:
                for cc in range(NEC):
                    q = i * NEC + cc
                    c = vec9d()
                    if ba != 0:
                        c = wa * A.ecoef[t, a, q]
                    if bb != 0:
                        c = c + wb * A.ecoef[t, b, q]
                    A.ecoef[t, out, q] = c
                    eb = eb + vabs(c)
        A.enz[t, out] = ha | hb
        A.rad[t, out] = A.rad[t, out] + ROUND * eb
    else:
        _err_clear(A, t, out)


@wp.func
def pz_add(A: Arena, t: int, out: int, a: int, b: int):
    pz_axpby(A, t, out, a, wp.float64(1.0), b, wp.float64(1.0))


@wp.func
def pz_scale(A: Arena, t: int, out: int, a: int, w: wp.float64):
    """out = w a (out may alias a)."""
    n = A.cnt[t, a]
    bound = vec9d()
    for m in range(n):
        A.key[t, out, m] = A.key[t, a, m]
        c = w * A.coef[t, a, m]
        A.coef[t, out, m] = c
        bound = bound + vabs(c)
    A.cnt[t, out] = n
    A.wid[t, out] = A.wid[t, a]
    r = wp.abs(w) * A.rad[t, a]
    mk = has_err(A, t, a)
    if mk != 0:
        for i in range(NE):
            if ((mk >> i) & 1) != 0:
                for cc in range(NEC):
                    c = w * A.ecoef[t, a, i * NEC + cc]
                    A.ecoef[t, out, i * NEC + cc] = c
                    bound = bound + vabs(c)
        A.enz[t, out] = mk
    else:
        _err_clear(A, t, out)
    A.rad[t, out] = r + ROUND * (bound + r)


@wp.func
def pz_add_const(A: Arena, t: int, s: int, c: vec9d):
    """s += c (centre shift)."""
    v = A.coef[t, s, 0] + c
    A.coef[t, s, 0] = v
    A.rad[t, s] = A.rad[t, s] + ROUND * vabs(v)


@wp.func
def pz_lin_const(A: Arena, t: int, out: int, a: int, op: int, C: vec9d, const_left: int):
    """out = op(C, a) (const_left != 0) or op(a, C) with a constant C: keys unchanged, no merge.

    out may alias a.
    """
    n = A.cnt[t, a]
    w = op_width(op, 9, 9)
    Cabs = vabs(C)
    one = wp.float64(1.0)
    bound = vec9d()
    for m in range(n):
        c = vec9d()
        if const_left != 0:
            c = bil(op, C, A.coef[t, a, m], -one)
        else:
            c = bil(op, A.coef[t, a, m], C, -one)
        A.key[t, out, m] = A.key[t, a, m]
        A.coef[t, out, m] = c
        bound = bound + vabs(c)
    r = vec9d()
    if const_left != 0:
        r = bil(op, Cabs, A.rad[t, a], one)
    else:
        r = bil(op, A.rad[t, a], Cabs, one)
    mk = has_err(A, t, a)
    if mk != 0:
        for i in range(NE):
            if ((mk >> i) & 1) != 0:
                for cc in range(NEC):
                    q = i * NEC + cc
                    c = vec9d()
                    if const_left != 0:
                        c = bil(op, C, A.ecoef[t, a, q], -one)
                    else:
                        c = bil(op, A.ecoef[t, a, q], C, -one)
                    A.ecoef[t, out, q] = c
                    bound = bound + vabs(c)
        A.enz[t, out] = mk
    else:
        _err_clear(A, t, out)
    A.cnt[t, out] = n
    A.wid[t, out] = w
    A.rad[t, out] = r + ROUND * (bound + r)


@wp.func
def _prod_finish(A: Arena, t: int, out: int, he: int, acc: int, acc_e: int, csq: wp.float64):
    """After a product's _store: write its dense error block (escr on the factors he, out's own on
    acc_e) and a square's centre shift."""
    if he != 0:
        _err_write(A, t, out, he, acc_e)
        if csq != wp.float64(0.0):
            c = vec9d()
            c[0] = csq
            pz_add_const(A, t, out, c)
    elif acc == 0:
        _err_clear(A, t, out)


@wp.func(inline=False)
def pz_prod(A: Arena, t: int, out: int, a: int, b: int, op: int, w: wp.float64, acc: int):
    """out = w op(a, b) (+ out when acc != 0): exact polynomial product, sound radius.

    out may alias a or b.
    """
    na = A.cnt[t, a]
    nb = A.cnt[t, b]
    nscr = A.mag.shape[1]
    wout = op_width(op, A.wid[t, a], A.wid[t, b])
    one = wp.float64(1.0)
    no = int(0)
    if acc != 0:
        no = A.cnt[t, out]
    ha = has_err(A, t, a)
    hb = has_err(A, t, b)
    ea = pz_err_box(A, t, a)
    eb = pz_err_box(A, t, b)
    pa = pz_poly_bound(A, t, a)
    ba = pa + ea
    bb = pz_poly_bound(A, t, b) + eb
    ra = A.rad[t, a]
    rb = A.rad[t, b]
    square = int(0)
    if ha != 0 and a == b and op == OP_SS:
        square = 1
    rad = vec9d()
    csq = wp.float64(0.0)
    if square != 0:
        # a^2 = P^2 + 2 P D + D^2 with D = E x + rho: D^2 in [0, (|E| + r)^2] (centre shift csq)
        dd = ea + ra
        half = wp.float64(0.5)
        rad = wp.abs(w) * (wp.float64(2.0) * bil(op, pa, ra, one) + half * bil(op, dd, dd, one))
        csq = w * half * bil(op, dd, dd, one)[0]
    else:
        rad = wp.abs(w) * (bil(op, ba, rb, one) + bil(op, ra, bb, one) + bil(op, ra, rb, one) + bil(op, ea, eb, one))
    if na * nb + no > nscr:
        # cannot happen with n_scratch >= nmono^2 + nmono; stay sound anyway: centre product only
        A.flags[t, FLAG_SCRATCH_OVERFLOW] = A.flags[t, FLAG_SCRATCH_OVERFLOW] + 1
        ca = A.coef[t, a, 0]
        cb = A.coef[t, b, 0]
        da = pz_dev_bound(A, t, a)
        db = pz_dev_bound(A, t, b)
        extra = wp.abs(w) * (bil(op, vabs(ca), db, one) + bil(op, da, vabs(cb), one) + bil(op, da, db, one))
        cc = w * bil(op, ca, cb, -one)
        if acc != 0:
            A.coef[t, out, 0] = A.coef[t, out, 0] + cc
            A.rad[t, out] = A.rad[t, out] + extra
        else:
            pz_set_const(A, t, out, cc, wout)
            A.rad[t, out] = extra
        return
    # dense error layer: the affine-in-k part of P_a (x) E_b and E_a (x) P_b, the rest to the radius
    he = int(0)
    acc_e = int(0)
    if ha != 0 or hb != 0:
        he = ha | hb
        if acc != 0:
            acc_e = has_err(A, t, out)
        _err_zero_scr(A, t, he)
        if hb != 0:
            rad = rad + _err_side(A, t, a, b, op, w, 1)
        if ha != 0:
            rad = rad + _err_side(A, t, b, a, op, w, 0)
    n = int(0)
    overflow = int(0)
    for i in range(na):
        ka = A.key[t, a, i]
        ca = w * A.coef[t, a, i]
        for j in range(nb):
            kb = A.key[t, b, j]
            k = ka + kb
            c = bil(op, ca, A.coef[t, b, j], -one)
            if ((ka ^ kb ^ k) & CARRY_MASK) != 0:
                rad = rad + vabs(c)
                overflow += 1
            else:
                A.skey[t, 0, n] = k
                A.scoef[t, 0, n] = c
                n += 1
    # aligned runs of width nb are sorted (a's term i times b's sorted terms), unless a term overflowed
    width = nb
    if overflow > 0:
        A.flags[t, FLAG_EXP_OVERFLOW] = A.flags[t, FLAG_EXP_OVERFLOW] + overflow
        width = 1
    if acc != 0:
        # out's terms are sorted; its aligned chunks stay sorted as it starts at a run boundary
        for m in range(no):
            A.skey[t, 0, n + m] = A.key[t, out, m]
            A.scoef[t, 0, n + m] = A.coef[t, out, m]
        n += no
        rad = rad + A.rad[t, out]
    buf = _sort(A, t, n, width)
    _store(A, t, buf, n, out, rad, wout)
    _prod_finish(A, t, out, he, acc, acc_e, csq)


@wp.func
def pz_mul(A: Arena, t: int, out: int, a: int, b: int, w: wp.float64, acc: int):
    """Scalar product out = w a b (+ out)."""
    pz_prod(A, t, out, a, b, OP_SS, w, acc)


@wp.func
def pz_cos_sin(A: Arena, t: int, a: int, out_c: int, out_s: int, tmp_d: int, tmp_p: int, order: int):
    """Taylor enclosures of cos(a), sin(a) (scalar) about a's centre with the Lagrange remainder.

    cos(c + d) = sum_{m <= order} cos^(m)(c) d^m / m! + R, |R| <= |d|^(order+1) / (order+1)!.
    Uses two scratch slots (tmp_d: deviation a - centre, tmp_p: its powers).
    """
    c0 = A.coef[t, a, 0][0]
    cs = wp.cos(c0)
    sn = wp.sin(c0)
    pz_copy(A, t, tmp_d, a)
    A.coef[t, tmp_d, 0] = vec9d()
    dmax = pz_dev_bound(A, t, tmp_d)[0]
    z = wp.float64(0.0)
    pz_set_scalar(A, t, out_c, cs, z)
    pz_set_scalar(A, t, out_s, sn, z)
    pz_set_scalar(A, t, tmp_p, wp.float64(1.0), z)
    fact = wp.float64(1.0)
    for m in range(1, order + 1):
        pz_mul(A, t, tmp_p, tmp_p, tmp_d, wp.float64(1.0), 0)
        fact = fact * wp.float64(m)
        r = m % 4
        dc = cs
        ds = sn
        if r == 1:
            dc = -sn
            ds = cs
        elif r == 2:
            dc = -cs
            ds = -sn
        elif r == 3:
            dc = sn
            ds = -cs
        pz_axpby(A, t, out_c, out_c, wp.float64(1.0), tmp_p, dc / fact)
        pz_axpby(A, t, out_s, out_s, wp.float64(1.0), tmp_p, ds / fact)
    rem = wp.float64(1.0)
    for _ in range(order + 1):
        rem = rem * dmax
    rem = rem / (fact * wp.float64(order + 1)) * (wp.float64(1.0) + ROUND)
    pz_add_rad(A, t, out_c, 0, rem)
    pz_add_rad(A, t, out_s, 0, rem)


@wp.func
def mat9(M: wp.mat33d) -> vec9d:
    v = vec9d()
    for i in range(3):
        for j in range(3):
            v[3 * i + j] = M[i, j]
    return v


@wp.func
def vec9(v3: wp.vec3d) -> vec9d:
    v = vec9d()
    for i in range(3):
        v[i] = v3[i]
    return v
