"""The batched planning NLP on the device (device code only): SQP with a trust region, each QP solved by a
dense primal-dual interior point (Mehrotra predictor-corrector), one block of threads per world (``qp_step``,
launched tiled: the world's rows strided over the block's lanes, the row sums and extrema tile reductions in a
fixed order; one lane per block on the CPU).

The NLP of world w (``waitr_warp.planning.nlp.NLP``): min_k f(k) = ||q0 + g k - wp||^2 + we ||e0 + ge k - wp||^2
s.t. h_i(k) <= -margin for its rows i, k in [-1, 1]^7. The rows' values c_i and Jacobians J_i at the current
point come from the slicers (``slice_constraints``, ``slice_collision``) and are gathered per world into
one row range (``gather_rows``). Each row is scaled by sc_i = 1 / max(||J_i||, JFLOOR) (a positive scale:
feasibility is unchanged, the QP sees unit gradients and the elastic variable is a distance in k).

The QP at x (8 variables z = (d, t), t the one elastic variable that keeps it always feasible):
    min 0.5 d^T H d + grad^T d + rho t       (solved divided by rho)
    s.t. sc_i (c_i + margin + J_i d) - t <= 0, lo <= d <= hi, t >= 0,
with H = diag(2 (g^2 + we ge^2)) the cost's exact Hessian and lo / hi = the box [-1, 1] - x cut by the
trust region |d|_inf <= Delta. Rows that cannot reach zero inside the trust region (scaled rhs above
sqrt(7) Delta) are left out of the QP: they are strictly inactive there, the QP's solution is the same.
The merit is f + rho max(0, max_i sc_i (c_i + margin)) (the l-inf penalty the elastic t models); a step
is accepted on sufficient decrease (``accept_step``). No host round trip: every buffer stays on the device.
"""

import warp as wp

from .layout import NQ

wp.set_module_options({"enable_backward": False, "max_unroll": 1})

NV = wp.constant(8)  # QP variables: d (7) and the elastic t
vec8d = wp.types.vector(length=NV, dtype=wp.float64)
mat88d = wp.types.matrix(shape=(NV, NV), dtype=wp.float64)
NB = wp.constant(15)  # bounds: d_j <= hi_j (0..6), -d_j <= -lo_j (7..13), -t <= 0 (14)
vec15d = wp.types.vector(length=NB, dtype=wp.float64)
vec16d = wp.types.vector(length=16, dtype=wp.float64)  # the corrector's two sums
vec45d = wp.types.vector(length=45, dtype=wp.float64)  # the normal matrix's lower triangle (36), rhs (8), mu's sum

JFLOOR = wp.constant(wp.float64(1.0e-3))  # smallest row gradient norm a row is scaled by
TAU = wp.constant(wp.float64(0.995))  # fraction to the boundary
BIG = wp.constant(wp.float64(1.0e300))


@wp.func
def row_value(src: int, con_val: wp.array(dtype=wp.float64), col_val: wp.array(dtype=wp.float64)) -> wp.float64:
    """The slicer value of a gathered row: src >= 0 the constraint slicer's row src, else the collision slicer's -src - 1."""
    if src >= 0:
        return con_val[src]
    return col_val[-src - 1]


@wp.kernel
def gather_rows(
    # Data in:
    src: wp.array(dtype=wp.int32),
    row_world: wp.array(dtype=wp.int32),
    take: wp.array(dtype=wp.int32),
    con_val: wp.array(dtype=wp.float64),
    con_jac: wp.array2d(dtype=wp.float64),
    col_val: wp.array(dtype=wp.float64),
    col_jac: wp.array2d(dtype=wp.float64),
    # Data out:
    cval: wp.array(dtype=wp.float64),
    cjac: wp.array2d(dtype=wp.float64),
):
    """Thread r: gathered row r (world row_world[r]) takes the slicers' value and Jacobian when take[world] != 0."""
    r = wp.tid()
    if take[row_world[r]] == 0:
        return
    s = src[r]
    if s >= 0:
        cval[r] = con_val[s]
        for j in range(NQ):
            cjac[r, j] = con_jac[s, j]
    else:
        cval[r] = col_val[-s - 1]
        for j in range(NQ):
            cjac[r, j] = col_jac[-s - 1, j]


@wp.kernel
def write_points(
    # Data in:
    x: wp.array2d(dtype=wp.float64),
    step: wp.array2d(dtype=wp.float64),
    use_step: int,
    # Data out:
    xc: wp.array2d(dtype=wp.float64),
    xl: wp.array2d(dtype=wp.float64),
):
    """Thread (w, j): the slice point of world w, x + step clipped to [-1, 1] (use_step != 0) or x, into
    both slicers' point buffers xc and xl (nworld, 7)."""
    w, j = wp.tid()
    v = x[w, j]
    if use_step != 0:
        v = wp.clamp(v + step[w, j], wp.float64(-1.0), wp.float64(1.0))
    xc[w, j] = v
    xl[w, j] = v


@wp.func
def cost(
    w: int,
    x: vec8d,
    q0: wp.array2d(dtype=wp.float64),
    g: wp.array2d(dtype=wp.float64),
    wpt: wp.array2d(dtype=wp.float64),
    e0: wp.array2d(dtype=wp.float64),
    ge: wp.array2d(dtype=wp.float64),
    we: wp.float64,
) -> wp.float64:
    """World w's cost at k = x[:7]."""
    f = wp.float64(0.0)
    for j in range(NQ):
        r = q0[w, j] + g[w, j] * x[j] - wpt[w, j]
        re = e0[w, j] + ge[w, j] * x[j] - wpt[w, j]
        f += r * r + we * re * re
    return f


@wp.func
def row_vec(r: int, cjac: wp.array2d(dtype=wp.float64), sc: wp.float64) -> vec8d:
    """QP row a_r = (sc J_r, -1)."""
    a = vec8d()
    for j in range(NQ):
        a[j] = sc * cjac[r, j]
    a[NQ] = wp.float64(-1.0)
    return a


@wp.func
def max_step(s: wp.float64, ds: wp.float64, alpha: wp.float64) -> wp.float64:
    """Largest step <= alpha keeping s + step ds >= 0."""
    if ds < wp.float64(0.0):
        return wp.min(alpha, -s / ds)
    return alpha


@wp.func
def bound_dot(i: int, d: vec8d) -> wp.float64:
    """a_i . d for bound row i (vec15d order): d_j (i = j < NQ), -d_j (i = NQ + j), -t (i = 2 NQ)."""
    if i < NQ:
        return d[i]
    if i < 2 * NQ:
        return -d[i - NQ]
    return -d[NQ]


@wp.func
def bound_res(i: int, z: vec8d, bs: vec15d, lo: vec8d, hi: vec8d) -> wp.float64:
    """Primal residual a_i . z + s_i - b_i of bound row i."""
    if i < NQ:
        return z[i] + bs[i] - hi[i]
    if i < 2 * NQ:
        return -z[i - NQ] + bs[i] + lo[i - NQ]
    return -z[NQ] + bs[i]


@wp.func
def affine_dir(rp: wp.float64, ad: wp.float64, s: wp.float64, lam: wp.float64):
    """(ds, dlam) of the affine (predictor) step of a row with residual rp and a . dz_aff = ad."""
    return -rp - ad, (lam / s) * (ad + rp) - lam


@wp.func
def combined_dir(rp: wp.float64, ad: wp.float64, ada: wp.float64, s: wp.float64, lam: wp.float64, smu: wp.float64):
    """(ds, dlam) of the combined (corrector + centring) step: a . dz = ad, a . dz_aff = ada."""
    dsa, dla = affine_dir(rp, ada, s, lam)
    return -rp - ad, (lam / s) * (ad + rp) - lam - (dsa * dla - smu) / s


@wp.func
def chol_solve(M: mat88d, b: vec8d) -> vec8d:
    """M^-1 b for a symmetric positive definite M by Cholesky (the lower factor kept in L; pivots floored)."""
    L = mat88d()
    for i in range(NV):
        for j in range(i + 1):
            acc = M[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = wp.sqrt(wp.max(acc, wp.float64(1.0e-300)))
            else:
                L[i, j] = acc / L[j, j]
    y = vec8d()
    for i in range(NV):
        acc = b[i]
        for k in range(i):
            acc -= L[i, k] * y[k]
        y[i] = acc / L[i, i]
    z = vec8d()
    for ii in range(NV):
        i = NV - 1 - ii
        acc = y[i]
        for k in range(i + 1, NV):
            acc -= L[k, i] * z[k]
        z[i] = acc / L[i, i]
    return z


@wp.func
def block_sum(v: wp.float64) -> wp.float64:
    """The sum of v over the block's lanes (a fixed-order tile reduction, broadcast to every lane)."""
    return wp.tile_extract(wp.tile_sum(wp.tile(v)), 0)


@wp.func
def block_max(v: wp.float64) -> wp.float64:
    """The largest v over the block's lanes (broadcast to every lane)."""
    return wp.tile_extract(wp.tile_max(wp.tile(v)), 0)


@wp.func
def block_min(v: wp.float64) -> wp.float64:
    """The smallest v over the block's lanes (broadcast to every lane)."""
    return wp.tile_extract(wp.tile_min(wp.tile(v)), 0)


@wp.func
def block_sum45(v: vec45d) -> vec45d:
    """The element-wise sum of v over the block's lanes (fixed order, broadcast to every lane)."""
    return wp.tile_extract(wp.tile_sum(wp.tile(v, preserve_type=True)), 0)


@wp.func
def block_sum16(v: vec16d) -> vec16d:
    """The element-wise sum of v over the block's lanes (fixed order, broadcast to every lane)."""
    return wp.tile_extract(wp.tile_sum(wp.tile(v, preserve_type=True)), 0)


@wp.func
def block_max_nan(v: wp.float64) -> wp.float64:
    """The largest v (>= 0 or NaN per lane) over the block's lanes; NaN when any lane's is."""
    nan = wp.float64(0.0)
    vc = v
    if not (v == v):
        nan = wp.float64(1.0)
        vc = wp.float64(0.0)
    out = block_max(vc)
    if block_sum(nan) > wp.float64(0.0):
        out = v - v + wp.float64(wp.nan)
    return out


@wp.func
def block_normal(M: mat88d, rhs: vec8d, mus: wp.float64) -> vec45d:
    """The block's sums of the lanes' normal matrices (lower triangle, 36), right-hand sides (8) and
    complementarity sums (1), packed in one vector."""
    p = vec45d()
    k = int(0)
    for i in range(NV):
        for j in range(i + 1):
            p[k] = M[i, j]
            k += 1
    for j in range(NV):
        p[36 + j] = rhs[j]
    p[44] = mus
    return block_sum45(p)


@wp.kernel
def qp_step(
    # Model:
    we: wp.float64,
    margin: wp.float64,
    rho: wp.float64,
    n_ip: int,
    # Data in:
    live: wp.array(dtype=wp.int32),
    done: wp.array(dtype=wp.int32),
    row_off: wp.array(dtype=wp.int32),
    q0: wp.array2d(dtype=wp.float64),
    g: wp.array2d(dtype=wp.float64),
    wpt: wp.array2d(dtype=wp.float64),
    e0: wp.array2d(dtype=wp.float64),
    ge: wp.array2d(dtype=wp.float64),
    x: wp.array2d(dtype=wp.float64),
    delta: wp.array(dtype=wp.float64),
    cval: wp.array(dtype=wp.float64),
    cjac: wp.array2d(dtype=wp.float64),
    # Data out:
    scale: wp.array(dtype=wp.float64),
    qb: wp.array(dtype=wp.float64),
    s: wp.array(dtype=wp.float64),
    lam: wp.array(dtype=wp.float64),
    step: wp.array2d(dtype=wp.float64),
    merit0: wp.array(dtype=wp.float64),
    viol0: wp.array(dtype=wp.float64),
    pred: wp.array(dtype=wp.float64),
):
    """Block w (``wp.launch_tiled``, one block per world): world w's QP at x[w] by a primal-dual interior
    point (Mehrotra, n_ip iterations at most).

    Rows row_off[w] .. row_off[w + 1] of cval (values) / cjac (Jacobians, (cap, 7)); the block's lanes take
    them strided (lane l: rows a0 + l, a0 + l + block_dim, ...; each lane owns its rows' s and lam) and
    every per-row sum, max and min is a tile reduction of the lanes' partials, in a fixed order (lane 0's
    partial starts from the rows-free terms, so one lane, as on the CPU, sums in the one-thread order).
    The 8x8 factorisation and the scalar logic run on every lane, redundantly. Writes the rows' scale and
    scaled rhs qb = -sc (c + margin) (BIG: left out), the IP's slacks s and multipliers lam (per row),
    step[w] = (d, t), the merit at x (merit0), its scaled max violation (viol0) and the predicted merit
    decrease of the step (pred). A world with live[w] == 0 gets a zero step and pred 0; one with
    done[w] != 0 (converged: x, the trust radius and its rows unchanged since its last QP) keeps every
    output as it is, the same as solving again. n_ip < 0: only the merit and violation at x (no step).
    """
    w, lane = wp.tid()
    nb = wp.block_dim()
    zero = wp.float64(0.0)
    one = wp.float64(1.0)
    if done[w] != 0:
        return
    if live[w] == 0:
        if lane == 0:
            for j in range(NV):
                step[w, j] = zero
            pred[w] = zero
        return
    a0 = row_off[w] + lane
    a1 = row_off[w + 1]
    dl = delta[w]
    xv = vec8d()
    for j in range(NQ):
        xv[j] = x[w, j]
    # cost: gradient and the exact (diagonal) Hessian at x; t's diagonal a tiny regularisation
    hd = vec8d()
    gq = vec8d()
    for j in range(NQ):
        r = q0[w, j] + g[w, j] * xv[j] - wpt[w, j]
        re = e0[w, j] + ge[w, j] * xv[j] - wpt[w, j]
        gq[j] = wp.float64(2.0) * (g[w, j] * r + we * ge[w, j] * re)
        hd[j] = wp.float64(2.0) * (g[w, j] * g[w, j] + we * ge[w, j] * ge[w, j]) + wp.float64(1.0e-9)
    # the QP's objective divided by rho: t costs 1, the multipliers are O(1) (a centred start suits them)
    for j in range(NQ):
        gq[j] = gq[j] / rho
        hd[j] = hd[j] / rho
    gq[NQ] = one
    hd[NQ] = wp.float64(1.0e-12)
    # the box cut by the trust region; bounds: 0..6 upper d_j <= hi_j, 7..13 lower -d_j <= -lo_j, 14: -t <= 0
    lo = vec8d()
    hi = vec8d()
    for j in range(NQ):
        lo[j] = wp.max(-one - xv[j], -dl)
        hi[j] = wp.min(one - xv[j], dl)
        if hi[j] < lo[j]:  # (x outside the box by rounding)
            hi[j] = lo[j]
    # rows: scale, scaled rhs, violation at x, the start point
    lim = wp.sqrt(wp.float64(7.0)) * dl * wp.float64(1.01) + wp.float64(1.0e-12)
    viol = zero
    z = vec8d()
    for j in range(NQ):
        z[j] = wp.float64(0.5) * (lo[j] + hi[j])
    tneed = zero
    nrow = zero
    for r in range(a0, a1, nb):
        nrm = zero
        for j in range(NQ):
            nrm += cjac[r, j] * cjac[r, j]
        sc = one / wp.max(wp.sqrt(nrm), JFLOOR)
        v = sc * (cval[r] + margin)
        if not (v <= viol):  # NaN sticks
            viol = v
        scale[r] = sc
        b = -v
        if b > lim or not (b == b):
            qb[r] = BIG
        else:
            qb[r] = b
            nrow += one
            a = row_vec(r, cjac, sc)
            tneed = wp.max(tneed, wp.dot(a, z) + z[NQ] - b)
    viol = block_max_nan(viol)
    tneed = block_max(tneed)
    nrow = block_sum(nrow)
    z[NQ] = tneed + one
    f0 = cost(w, xv, q0, g, wpt, e0, ge, we)
    if lane == 0:
        merit0[w] = f0 + rho * wp.max(viol, zero)
        viol0[w] = viol
    if n_ip < 0:
        return
    if not (viol == viol):
        if lane == 0:
            for j in range(NV):
                step[w, j] = zero
            pred[w] = zero
        return
    # centred start: s from the start point, lam = 1 / s
    for r in range(a0, a1, nb):
        b = qb[r]
        if b < BIG:
            a = row_vec(r, cjac, scale[r])
            si = b - wp.dot(a, z)
            s[r] = si
            lam[r] = one / si
    bs = vec15d()
    bl = vec15d()
    for j in range(NQ):
        bs[j] = hi[j] - z[j]
        bs[NQ + j] = z[j] - lo[j]
    bs[2 * NQ] = z[NQ]
    for i in range(NB):
        bs[i] = wp.max(bs[i], wp.float64(1.0e-12))
        bl[i] = one / bs[i]
    mtot = nrow + wp.float64(NB)
    for it in range(n_ip):
        # pass A: residuals r = G z + s - h, normal matrix, affine rhs, mu (lane 0 starts from the cost's terms)
        M = mat88d()
        rhs = vec8d()
        if lane == 0:
            for j in range(NV):
                M[j, j] = hd[j]
                rhs[j] = -(hd[j] * z[j] + gq[j])
        mus = zero
        for r in range(a0, a1, nb):
            b = qb[r]
            if b < BIG:
                a = row_vec(r, cjac, scale[r])
                rp = wp.dot(a, z) + s[r] - b
                wr = lam[r] / s[r]
                M += wr * wp.outer(a, a)
                rhs -= (wr * rp) * a
                mus += s[r] * lam[r]
        p = block_normal(M, rhs, mus)
        k = int(0)
        for i in range(NV):
            for j in range(i + 1):
                M[i, j] = p[k]
                M[j, i] = p[k]
                k += 1
        for j in range(NV):
            rhs[j] = p[36 + j]
        mus = p[44]
        for j in range(NQ):
            rpu = z[j] + bs[j] - hi[j]
            rpl = -z[j] + bs[NQ + j] + lo[j]
            wu = bl[j] / bs[j]
            wl = bl[NQ + j] / bs[NQ + j]
            M[j, j] += wu + wl
            rhs[j] -= wu * rpu - wl * rpl
            mus += bs[j] * bl[j] + bs[NQ + j] * bl[NQ + j]
        rpt = -z[NQ] + bs[2 * NQ]
        wt = bl[2 * NQ] / bs[2 * NQ]
        M[NQ, NQ] += wt
        rhs[NQ] += wt * rpt
        mus += bs[2 * NQ] * bl[2 * NQ]
        mu = mus / mtot
        if mu < wp.float64(1.0e-15):
            break
        dza = chol_solve(M, rhs)
        # pass B: affine step length; the corrector's sums u = sum a ds_a dlam_a / s, v = sum a / s
        al = one
        u = vec8d()
        vv = vec8d()
        for r in range(a0, a1, nb):
            b = qb[r]
            if b < BIG:
                a = row_vec(r, cjac, scale[r])
                rp = wp.dot(a, z) + s[r] - b
                dsa, dla = affine_dir(rp, wp.dot(a, dza), s[r], lam[r])
                al = max_step(s[r], dsa, al)
                al = max_step(lam[r], dla, al)
                u += (dsa * dla / s[r]) * a
                vv += (one / s[r]) * a
        al = block_min(al)
        uv = vec16d()
        for j in range(NV):
            uv[j] = u[j]
            uv[NV + j] = vv[j]
        uv = block_sum16(uv)
        for j in range(NV):
            u[j] = uv[j]
            vv[j] = uv[NV + j]
        for i in range(NB):
            dsa, dla = affine_dir(bound_res(i, z, bs, lo, hi), bound_dot(i, dza), bs[i], bl[i])
            al = max_step(bs[i], dsa, al)
            al = max_step(bl[i], dla, al)
            c = dsa * dla / bs[i]
            c1 = one / bs[i]
            if i < NQ:
                u[i] += c
                vv[i] += c1
            elif i < 2 * NQ:
                u[i - NQ] -= c
                vv[i - NQ] -= c1
            else:
                u[NQ] -= c
                vv[NQ] -= c1
        # pass C: mu after the affine step, the centring sigma
        mua = zero
        for r in range(a0, a1, nb):
            b = qb[r]
            if b < BIG:
                a = row_vec(r, cjac, scale[r])
                dsa, dla = affine_dir(wp.dot(a, z) + s[r] - b, wp.dot(a, dza), s[r], lam[r])
                mua += (s[r] + al * dsa) * (lam[r] + al * dla)
        mua = block_sum(mua)
        for i in range(NB):
            dsa, dla = affine_dir(bound_res(i, z, bs, lo, hi), bound_dot(i, dza), bs[i], bl[i])
            mua += (bs[i] + al * dsa) * (bl[i] + al * dla)
        ratio = mua / mtot / mu
        sigma = ratio * ratio * ratio
        smu = sigma * mu
        # the combined direction: rhs = rhs_aff + u - sigma mu v
        rhs2 = rhs + u - smu * vv
        dz = chol_solve(M, rhs2)
        # pass D: step length of the combined direction (fraction to the boundary)
        am = one / TAU
        for r in range(a0, a1, nb):
            b = qb[r]
            if b < BIG:
                a = row_vec(r, cjac, scale[r])
                ds, dlm = combined_dir(wp.dot(a, z) + s[r] - b, wp.dot(a, dz), wp.dot(a, dza), s[r], lam[r], smu)
                am = max_step(s[r], ds, am)
                am = max_step(lam[r], dlm, am)
        am = block_min(am)
        for i in range(NB):
            ds, dlm = combined_dir(bound_res(i, z, bs, lo, hi), bound_dot(i, dz), bound_dot(i, dza), bs[i], bl[i], smu)
            am = max_step(bs[i], ds, am)
            am = max_step(bl[i], dlm, am)
        alpha = wp.min(one, TAU * am)
        # pass E: the update
        for r in range(a0, a1, nb):
            b = qb[r]
            if b < BIG:
                a = row_vec(r, cjac, scale[r])
                ds, dlm = combined_dir(wp.dot(a, z) + s[r] - b, wp.dot(a, dz), wp.dot(a, dza), s[r], lam[r], smu)
                s[r] = s[r] + alpha * ds
                lam[r] = lam[r] + alpha * dlm
        for i in range(NB):
            ds, dlm = combined_dir(bound_res(i, z, bs, lo, hi), bound_dot(i, dz), bound_dot(i, dza), bs[i], bl[i], smu)
            bs[i] = bs[i] + alpha * ds
            bl[i] = bl[i] + alpha * dlm
        z = z + alpha * dz
    # the step, inside the box and the trust region; t at least the linearised violation
    tq = zero
    for j in range(NQ):
        z[j] = wp.clamp(z[j], lo[j], hi[j])
    for r in range(a0, a1, nb):
        b = qb[r]
        if b < BIG:
            a = row_vec(r, cjac, scale[r])
            tq = wp.max(tq, wp.dot(a, z) + z[NQ] - b)
    tq = block_max(tq)
    z[NQ] = tq
    if lane == 0:
        dec = zero
        for j in range(NQ):
            dec += gq[j] * z[j] + wp.float64(0.5) * (hd[j] - wp.float64(1.0e-9) / rho) * z[j] * z[j]
            step[w, j] = z[j]
        step[w, NQ] = tq
        pred[w] = rho * (wp.max(viol, zero) - (dec + tq))


@wp.kernel
def accept_step(
    # Model:
    we: wp.float64,
    margin: wp.float64,
    rho: wp.float64,
    delta_max: wp.float64,
    # Data in:
    live: wp.array(dtype=wp.int32),
    row_off: wp.array(dtype=wp.int32),
    src: wp.array(dtype=wp.int32),
    q0: wp.array2d(dtype=wp.float64),
    g: wp.array2d(dtype=wp.float64),
    wpt: wp.array2d(dtype=wp.float64),
    e0: wp.array2d(dtype=wp.float64),
    ge: wp.array2d(dtype=wp.float64),
    scale: wp.array(dtype=wp.float64),
    con_val: wp.array(dtype=wp.float64),
    col_val: wp.array(dtype=wp.float64),
    step: wp.array2d(dtype=wp.float64),
    merit0: wp.array(dtype=wp.float64),
    pred: wp.array(dtype=wp.float64),
    # Data out:
    x: wp.array2d(dtype=wp.float64),
    delta: wp.array(dtype=wp.float64),
    take: wp.array(dtype=wp.int32),
    n_it: wp.array(dtype=wp.int32),
    done: wp.array(dtype=wp.int32),
):
    """Thread w: the merit at the trial point x + step (its rows' values from the slicers, scaled as at x);
    accept on sufficient decrease (take[w] = 1: x moves there, the gathered rows take the trial's values),
    then grow or shrink the trust radius delta. pred ~ 0 (converged) leaves x and delta; n_it counts the
    iterations that were not and done[w] says which world has converged (or is not live)."""
    w = wp.tid()
    take[w] = 0
    done[w] = 1
    zero = wp.float64(0.0)
    p = pred[w]
    m0 = merit0[w]
    if live[w] == 0 or not (p > wp.float64(1.0e-13) * (wp.float64(1.0) + wp.abs(m0))):
        return
    done[w] = 0
    n_it[w] = n_it[w] + 1
    xt = vec8d()
    dn = zero
    for j in range(NQ):
        xt[j] = wp.clamp(x[w, j] + step[w, j], wp.float64(-1.0), wp.float64(1.0))
        dn = wp.max(dn, wp.abs(step[w, j]))
    viol = zero
    for r in range(row_off[w], row_off[w + 1]):
        v = scale[r] * (row_value(src[r], con_val, col_val) + margin)
        if not (v <= viol):
            viol = v
    m1 = cost(w, xt, q0, g, wpt, e0, ge, we) + rho * wp.max(viol, zero)
    ared = m0 - m1
    dl = delta[w]
    if ared >= wp.float64(1.0e-4) * p:  # (false for a NaN trial)
        take[w] = 1
        for j in range(NQ):
            x[w, j] = xt[j]
        if ared >= wp.float64(0.75) * p and dn >= wp.float64(0.99) * dl:
            dl = wp.min(wp.float64(2.0) * dl, delta_max)
    if not (ared >= wp.float64(0.25) * p):
        dl = wp.max(wp.float64(0.25) * dn, wp.float64(1.0e-8))
    delta[w] = dl
