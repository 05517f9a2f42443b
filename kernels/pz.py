"""Polynomial-zonotope algebra as Warp functions (device code only).

A scalar PZ lives in one *slot* of a per-thread arena (one thread per time interval): up to
``nmono`` terms (packed exponent key, float64 coefficient), sorted by key with the centre (key 0)
first, plus a non-negative radius that soundly absorbs all other uncertainty. Vector PZs are 3
consecutive slots, matrices 9 (row-major). The rules are those of ``waitr_warp.reference.pz``:
exact polynomial arithmetic, radius propagation r = r1 B2 + r2 B1 + r1 r2, exponent overflow and
truncation moved into the radius by |coefficient|, and a relative rounding inflation per operation.

Flags per thread (``Arena.flags[t, :]``): [0] exponent overflows, [1] scratch overflows (must stay
0), [2] truncations (terms moved to the radius by the budget), [3] most terms seen before reduction.
"""

import warp as wp

wp.set_module_options({"enable_backward": False, "max_unroll": 1})

BITS = wp.constant(4)
EMAX = wp.constant(15)
# bit 4(i+1) receives the carry out of factor i's 4-bit field (i = 0..6)
CARRY_MASK = wp.constant(0x11111110)
# lowest bit of each field: a key with none of them set has only even exponents
ODD_MASK = wp.constant(0x1111111)
ROUND = wp.constant(wp.float64(8.881784197001252e-16))  # 2^-50

FLAG_EXP_OVERFLOW = wp.constant(0)
FLAG_SCRATCH_OVERFLOW = wp.constant(1)
FLAG_TRUNCATED = wp.constant(2)
FLAG_MAX_TERMS = wp.constant(3)


@wp.struct
class Arena:
    """Per-thread storage of scalar PZs.

    key: (n_t, n_slots, cap) int32 packed exponents; coef: (n_t, n_slots, cap) float64;
    cnt: (n_t, n_slots) int32 number of terms (>= 1, the centre); rad: (n_t, n_slots) float64 >= 0;
    skey/scoef: (n_t, 2, n_scratch) ping-pong scratch; mag: (n_t, n_scratch) selection scratch;
    flags: (n_t, 4) int32; nmono: term budget per PZ (centre included, <= cap); tol: terms with
    |coefficient| below it go to the radius.
    """

    key: wp.array3d(dtype=wp.int32)
    coef: wp.array3d(dtype=wp.float64)
    cnt: wp.array2d(dtype=wp.int32)
    rad: wp.array2d(dtype=wp.float64)
    skey: wp.array3d(dtype=wp.int32)
    scoef: wp.array3d(dtype=wp.float64)
    mag: wp.array2d(dtype=wp.float64)
    flags: wp.array2d(dtype=wp.int32)
    nmono: int
    tol: wp.float64


# ------------------------------------------------------------------------------------------------
# setters and queries


@wp.func
def pz_set_const(A: Arena, t: int, s: int, c: wp.float64):
    A.key[t, s, 0] = 0
    A.coef[t, s, 0] = c
    A.cnt[t, s] = 1
    A.rad[t, s] = wp.float64(0.0)


@wp.func
def pz_set_factor(A: Arena, t: int, s: int, c: wp.float64, i: int, g: wp.float64, r: wp.float64):
    """c + g x_i + [-r, r] (exact)."""
    A.key[t, s, 0] = 0
    A.coef[t, s, 0] = c
    n = int(1)
    if g != wp.float64(0.0):
        A.key[t, s, 1] = 1 << (BITS * i)
        A.coef[t, s, 1] = g
        n = 2
    A.cnt[t, s] = n
    A.rad[t, s] = r


@wp.func
def pz_copy(A: Arena, t: int, dst: int, src: int):
    n = A.cnt[t, src]
    for m in range(n):
        A.key[t, dst, m] = A.key[t, src, m]
        A.coef[t, dst, m] = A.coef[t, src, m]
    A.cnt[t, dst] = n
    A.rad[t, dst] = A.rad[t, src]


@wp.func
def pz_add_rad(A: Arena, t: int, s: int, r: wp.float64):
    A.rad[t, s] = A.rad[t, s] + r


@wp.func
def pz_center(A: Arena, t: int, s: int) -> wp.float64:
    return A.coef[t, s, 0]


@wp.func
def pz_poly_bound(A: Arena, t: int, s: int) -> wp.float64:
    """sum |g_m| over the terms (centre included), radius excluded."""
    b = wp.float64(0.0)
    for m in range(A.cnt[t, s]):
        b += wp.abs(A.coef[t, s, m])
    return b


@wp.func
def pz_dev_bound(A: Arena, t: int, s: int) -> wp.float64:
    """Bound of |P - centre|: non-centre |g_m| plus the radius."""
    b = A.rad[t, s]
    for m in range(1, A.cnt[t, s]):
        b += wp.abs(A.coef[t, s, m])
    return b


@wp.func
def pz_sup(A: Arena, t: int, s: int) -> wp.float64:
    v = A.coef[t, s, 0] + A.rad[t, s]
    for m in range(1, A.cnt[t, s]):
        g = A.coef[t, s, m]
        if (A.key[t, s, m] & ODD_MASK) == 0:
            v += wp.max(g, wp.float64(0.0))
        else:
            v += wp.abs(g)
    return v


@wp.func
def pz_inf(A: Arena, t: int, s: int) -> wp.float64:
    v = A.coef[t, s, 0] - A.rad[t, s]
    for m in range(1, A.cnt[t, s]):
        g = A.coef[t, s, m]
        if (A.key[t, s, m] & ODD_MASK) == 0:
            v += wp.min(g, wp.float64(0.0))
        else:
            v -= wp.abs(g)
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
def pz_eval(A: Arena, t: int, s: int, x: wp.array(dtype=wp.float64), nf: int) -> wp.float64:
    """Polynomial part at the slice point x (radius excluded)."""
    v = wp.float64(0.0)
    for m in range(A.cnt[t, s]):
        v += A.coef[t, s, m] * monomial(A.key[t, s, m], x, nf)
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
    w = width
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
def _store(A: Arena, t: int, buf: int, n: int, out: int, rad_in: wp.float64):
    """Combine equal keys of sorted scratch ``buf`` [0, n), reduce to the budget, write slot ``out``.

    Terms below ``A.tol`` and, beyond the budget, the smallest ones go to the radius by |g|.
    """
    rad = rad_in
    i = int(0)
    center = wp.float64(0.0)
    while i < n and A.skey[t, buf, i] == 0:
        center += A.scoef[t, buf, i]
        i += 1
    # compact the non-centre terms into the other buffer
    dst = 1 - buf
    nk = int(0)
    j = i
    while j < n:
        k = A.skey[t, buf, j]
        c = A.scoef[t, buf, j]
        j += 1
        while j < n and A.skey[t, buf, j] == k:
            c += A.scoef[t, buf, j]
            j += 1
        if c == wp.float64(0.0):
            continue
        if wp.abs(c) < A.tol:
            rad += wp.abs(c)
            continue
        A.skey[t, dst, nk] = k
        A.scoef[t, dst, nk] = c
        nk += 1
    if nk + 1 > A.flags[t, FLAG_MAX_TERMS]:
        A.flags[t, FLAG_MAX_TERMS] = nk + 1
    keep = A.nmono - 1
    thr = wp.float64(-1.0)
    n_at_thr = int(0)
    if nk > keep:
        for q in range(nk):
            A.mag[t, q] = wp.abs(A.scoef[t, dst, q])
        thr = _kth_largest(A, t, nk, keep)
        above = int(0)
        for q in range(nk):
            if wp.abs(A.scoef[t, dst, q]) > thr:
                above += 1
        n_at_thr = keep - above
        A.flags[t, FLAG_TRUNCATED] = A.flags[t, FLAG_TRUNCATED] + 1
    A.key[t, out, 0] = 0
    A.coef[t, out, 0] = center
    bound = wp.abs(center)
    cnt = int(1)
    for q in range(nk):
        c = A.scoef[t, dst, q]
        a = wp.abs(c)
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
            bound += a
        else:
            rad += a
    A.cnt[t, out] = cnt
    A.rad[t, out] = rad + ROUND * (bound + rad)


# ------------------------------------------------------------------------------------------------
# arithmetic


@wp.func
def pz_axpby(A: Arena, t: int, out: int, a: int, wa: wp.float64, b: int, wb: wp.float64):
    """out = wa * a + wb * b (out may alias a or b)."""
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
    _store(A, t, 1, na + nb, out, rad)


@wp.func
def pz_scale(A: Arena, t: int, out: int, a: int, w: wp.float64):
    """out = w * a (out may alias a)."""
    n = A.cnt[t, a]
    bound = wp.float64(0.0)
    for m in range(n):
        A.key[t, out, m] = A.key[t, a, m]
        c = w * A.coef[t, a, m]
        A.coef[t, out, m] = c
        bound += wp.abs(c)
    A.cnt[t, out] = n
    r = wp.abs(w) * A.rad[t, a]
    A.rad[t, out] = r + ROUND * (bound + r)


@wp.func
def pz_add_const(A: Arena, t: int, s: int, c: wp.float64):
    """s += c (centre shift)."""
    A.coef[t, s, 0] = A.coef[t, s, 0] + c
    A.rad[t, s] = A.rad[t, s] + ROUND * wp.abs(A.coef[t, s, 0])


@wp.func
def pz_mul(A: Arena, t: int, out: int, a: int, b: int, w: wp.float64, acc: int):
    """out = w * a * b (+ out when acc != 0). out may alias a or b when acc == 0."""
    na = A.cnt[t, a]
    nb = A.cnt[t, b]
    nscr = A.mag.shape[1]
    no = int(0)
    if acc != 0:
        no = A.cnt[t, out]
    ba = pz_poly_bound(A, t, a)
    bb = pz_poly_bound(A, t, b)
    ra = A.rad[t, a]
    rb = A.rad[t, b]
    rad = wp.abs(w) * (ra * bb + rb * ba + ra * rb)
    if na * nb + no > nscr:
        # cannot happen with n_scratch >= cap^2 + cap; stay sound anyway: centre product only
        A.flags[t, FLAG_SCRATCH_OVERFLOW] = A.flags[t, FLAG_SCRATCH_OVERFLOW] + 1
        ca = A.coef[t, a, 0]
        cb = A.coef[t, b, 0]
        da = pz_dev_bound(A, t, a)
        db = pz_dev_bound(A, t, b)
        extra = wp.abs(w) * (wp.abs(ca) * db + wp.abs(cb) * da + da * db)
        if acc != 0:
            A.coef[t, out, 0] = A.coef[t, out, 0] + w * ca * cb
            A.rad[t, out] = A.rad[t, out] + extra
        else:
            pz_set_const(A, t, out, w * ca * cb)
            A.rad[t, out] = extra
        return
    n = int(0)
    overflow = int(0)
    for i in range(na):
        ka = A.key[t, a, i]
        ca = w * A.coef[t, a, i]
        for j in range(nb):
            kb = A.key[t, b, j]
            k = ka + kb
            c = ca * A.coef[t, b, j]
            if ((ka ^ kb ^ k) & CARRY_MASK) != 0:
                rad += wp.abs(c)
                overflow += 1
            else:
                A.skey[t, 0, n] = k
                A.scoef[t, 0, n] = c
                n += 1
    width = nb
    if overflow > 0:
        A.flags[t, FLAG_EXP_OVERFLOW] = A.flags[t, FLAG_EXP_OVERFLOW] + overflow
        width = 1
    if acc != 0:
        # out's terms are sorted; its aligned chunks stay sorted when it starts at a run boundary
        if n % width != 0:
            width = 1
        for m in range(no):
            A.skey[t, 0, n + m] = A.key[t, out, m]
            A.scoef[t, 0, n + m] = A.coef[t, out, m]
        n += no
        rad += A.rad[t, out]
    buf = _sort(A, t, n, width)
    _store(A, t, buf, n, out, rad)


@wp.func
def pz_cos_sin(A: Arena, t: int, a: int, out_c: int, out_s: int, tmp_d: int, tmp_p: int, order: int):
    """Taylor enclosures of cos(a), sin(a) about a's centre with the Lagrange remainder.

    Uses two scratch slots (tmp_d: deviation a - centre, tmp_p: its powers).
    """
    c0 = A.coef[t, a, 0]
    cs = wp.cos(c0)
    sn = wp.sin(c0)
    # d = a - centre
    pz_copy(A, t, tmp_d, a)
    A.coef[t, tmp_d, 0] = wp.float64(0.0)
    dmax = pz_dev_bound(A, t, tmp_d)
    pz_set_const(A, t, out_c, cs)
    pz_set_const(A, t, out_s, sn)
    pz_set_const(A, t, tmp_p, wp.float64(1.0))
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
    rem = rem / (fact * wp.float64(order + 1))
    A.rad[t, out_c] = A.rad[t, out_c] + rem * (wp.float64(1.0) + ROUND)
    A.rad[t, out_s] = A.rad[t, out_s] + rem * (wp.float64(1.0) + ROUND)


@wp.func
def pz_lincomb3(A: Arena, t: int, out: int, a: int, wa: wp.float64, b: int, wb: wp.float64,
                c: int, wc: wp.float64):
    """out = wa a + wb b + wc c (out must not alias c)."""
    pz_axpby(A, t, out, a, wa, b, wb)
    pz_axpby(A, t, out, out, wp.float64(1.0), c, wc)


@wp.func
def pz_set_vec_const(A: Arena, t: int, s: int, v: wp.vec3d):
    for i in range(3):
        pz_set_const(A, t, s + i, v[i])


@wp.func
def pz_matvec_const(A: Arena, t: int, out: int, R: int, v: wp.vec3d):
    """out (3 slots) = R (9 slots, PZ) @ v (constant vector)."""
    for i in range(3):
        pz_lincomb3(A, t, out + i, R + 3 * i, v[0], R + 3 * i + 1, v[1], R + 3 * i + 2, v[2])


@wp.func
def pz_matmul_const(A: Arena, t: int, out: int, R: int, C: wp.mat33d):
    """out (9 slots) = R (9 slots, PZ) @ C (constant matrix). out must not alias R."""
    for i in range(3):
        for j in range(3):
            pz_lincomb3(A, t, out + 3 * i + j, R + 3 * i, C[0, j], R + 3 * i + 1, C[1, j],
                        R + 3 * i + 2, C[2, j])


@wp.func
def pz_matvec(A: Arena, t: int, out: int, R: int, v: int, transpose: int):
    """out (3) = R @ v (or R^T @ v when transpose != 0), PZ x PZ. out must not alias v or R."""
    for i in range(3):
        for j in range(3):
            r = R + 3 * i + j
            if transpose != 0:
                r = R + 3 * j + i
            pz_mul(A, t, out + i, r, v + j, wp.float64(1.0), wp.where(j == 0, 0, 1))


@wp.func
def pz_cross(A: Arena, t: int, out: int, a: int, b: int, w: wp.float64, acc: int):
    """out (3) = w (a x b) (+ out when acc != 0). out must not alias a or b."""
    for i in range(3):
        j = (i + 1) % 3
        k = (i + 2) % 3
        pz_mul(A, t, out + i, a + j, b + k, w, acc)
        pz_mul(A, t, out + i, a + k, b + j, -w, 1)
