"""Obstacle-avoidance constraints of the link volumes (ARMTD Sec. IV-B, eq. 27-31; device code only).

Per interval t, volume v (a link capsule, the tray, the object or the gripper) and box obstacle o:

* Buffered obstacle. The volume lies inside c(k) + G [-1, 1]^3 + box + ball for every k
  (``volumes_pz``); the ball of radius r is over-approximated by the cube [-r, r]^3 (sound). The
  buffer Z_buf = G [-1, 1]^3 + box + cube is a zero-centred zonotope, so the volume at k meets the
  obstacle O only if c(k) lies in O_buf = O (+) Z_buf (ARMTD Lem. 15: Z_buf is symmetric). O_buf is a
  zonotope with centre c_o and <= 6 generators: the 3 axis generators (h_o + box + r) e_i (all
  axis-aligned parts merge) and the non-zero columns of G.
* Half-space representation. For every pair of generators (g_i, g_j) with n = g_i x g_j != 0 the
  unit normal n / |n| gives the two rows (+n, n.c_o + sum_l |n.g_l|) and (-n, -n.c_o + sum_l |n.g_l|)
  (ARMTD Rem. 16; in 3-D the facet normals of a zonotope are exactly these cross products). Every
  row is the support half-space of O_buf in its direction, so any subset of rows (degenerate,
  near-parallel pairs are skipped) still describes a superset of O_buf: c(k) in O_buf implies
  A c(k) - b <= 0 row-wise. A small rounding pad is added to b.
* Constraint. h(k) = -max_i (A_i c(k) - b_i) (eq. 31), subgradient -A_{i*} dc/dk at the maximising
  row i* (the first one on ties). Sign convention: h < 0 means c(k) is strictly outside the
  half-space polytope, hence outside O_buf, hence the volume at k cannot touch the obstacle during
  the interval (collision-free, certified); h >= 0 means "not certified" (possible collision). With
  unit normals, -h is a lower bound on the distance from c(k) to O_buf [m]. ARMTD demands h < 0; the
  optimizer is asked for h <= -MARGIN with MARGIN = 1e-6 m (``waitr_warp.reachability.collision.MARGIN``), which
  turns the strict inequality into a closed one and covers the float64 rounding of slicing c(k)
  (~1e-15 m) and of A c - b.
* Screening (sound, for the whole box K): a pair is dropped when no k can bring c(k) into O_buf:
  (1) the axis-aligned bounds of c(k) over K (pz_inf / pz_sup per component) grown by the buffer
  extents (|G| row sums + box + r) miss the obstacle box by more than SCREEN_TOL, or (2) some row has
  inf_K (A_i c(k)) - b_i > SCREEN_TOL (the row's polynomial A_i c(k) bounded like pz_inf). Test (2)
  with the axis rows is test (1); both are kept, (1) being the cheap one the brief asks for.
"""

import warp as wp

from .pz import Arena, fp_pad, mono_lo, monomial_dx, pz_eval3, pz_inf, pz_sup

wp.set_module_options({"enable_backward": False, "max_unroll": 1})

NGEN = 6
mat63d = wp.types.matrix(shape=(6, 3), dtype=wp.float64)

# cross products below this fraction of |g_i| |g_j| count as parallel (pair skipped: still sound)
PARALLEL_TOL = wp.constant(wp.float64(1e-9))
# relative pad on b covering the rounding of n.c_o + sum |n.g| (about 8 ulp)
B_PAD = wp.constant(wp.float64(4.0e-15))
# a pair is screened out only when separated by more than this [m] (covers rounding of the bounds)
SCREEN_TOL = wp.constant(wp.float64(1e-9))
# value reported when a pair has no rows (cannot happen for boxes of positive size): not certified
H_NONE = wp.constant(wp.float64(1e300))


@wp.func
def unflatten_pair(r: int, n_v: int, n_o: int) -> wp.vec3i:
    """Flattened pair index (t * n_v + v) * n_o + o -> (t, v, o) (t the arena row w * n_t + interval)."""
    tv = r // n_o
    return wp.vec3i(tv // n_v, tv % n_v, r % n_o)


@wp.func
def row_inf(A: Arena, t: int, s: int, n: wp.vec3d) -> wp.float64:
    """Lower bound over the box K of n . P(k) for the vector PZ in slot s (radius included)."""
    c0 = A.coef[t, s, 0]
    r = A.rad[t, s]
    v = n[0] * c0[0] + n[1] * c0[1] + n[2] * c0[2]
    v -= wp.abs(n[0]) * r[0] + wp.abs(n[1]) * r[1] + wp.abs(n[2]) * r[2]
    for m in range(1, A.cnt[t, s]):
        cf = A.coef[t, s, m]
        v += mono_lo(A.key[t, s, m], n[0] * cf[0] + n[1] * cf[1] + n[2] * cf[2])
    return v


@wp.kernel
def build_collision(
    # Model:
    ball: wp.array(dtype=wp.float64),
    # Data in:
    n_t: int,
    slot0: int,
    A: Arena,
    gen: wp.array2d(dtype=wp.mat33d),
    box: wp.array2d(dtype=wp.vec3d),
    obs_c: wp.array2d(dtype=wp.vec3d),
    obs_h: wp.array2d(dtype=wp.vec3d),
    obs_n: wp.array(dtype=wp.int32),
    far_rows: int,
    # Data out:
    hn: wp.array4d(dtype=wp.vec3d),
    hb: wp.array4d(dtype=wp.float64),
    nrow: wp.array3d(dtype=wp.int32),
    need: wp.array3d(dtype=wp.int32),
    active: wp.array3d(dtype=wp.int32),
    aabb_active: wp.array3d(dtype=wp.int32),
):
    """Half-space representation of O_buf and the screening flags (thread = (w, t, v, o)).

    ball: (n_v,) ball radii [m]; slot0: first volume-centre slot (VOLC); gen, box: (nworld * n_t, n_v)
    from ``volumes_pz``; obs_c, obs_h: (nworld, max_o) obstacle centres and half side lengths [m],
    the first obs_n[w] of world w in use (the rest padding, never read). far_rows 0: pairs that
    screening test (1) separates get no rows (nrow = need = 0; certified for all of K by that test),
    for callers that read only the flags; 1: every pair's rows.
    Outputs, first axis the arena row w * n_t + t: hn (.., n_v, max_o, cap) unit normals and hb
    (..., cap) offsets of the rows; nrow (row, v, o) rows stored (<= cap); need rows required
    (> cap: overflow, the host raises); active 1 when the pair may collide for some k in K (both
    screening tests fail), aabb_active the same for test (1). Padding pairs: all 0.
    """
    w, it, v, o = wp.tid()
    t = w * n_t + it
    if o >= obs_n[w]:
        nrow[t, v, o] = 0
        need[t, v, o] = 0
        active[t, v, o] = 0
        aabb_active[t, v, o] = 0
        return
    s = slot0 + v
    cap = hn.shape[3]
    G = gen[t, v]
    bx = box[t, v]
    rb = ball[v]
    rc = A.rad[t, s]  # zero by construction of volumes_pz; added to the buffer to stay sound anyway
    co = obs_c[w, o]
    ho = obs_h[w, o]
    zero = wp.float64(0.0)
    # generators of O_buf (rows of gm)
    gm = mat63d()
    ng = int(0)
    ext = wp.vec3d()
    for i in range(3):
        ext[i] = bx[i] + rb + rc[i] + wp.abs(G[i, 0]) + wp.abs(G[i, 1]) + wp.abs(G[i, 2])
        g = wp.vec3d()
        g[i] = ho[i] + bx[i] + rb + rc[i]
        if g[i] > zero:
            gm[ng] = g
            ng += 1
    for j in range(3):
        col = wp.vec3d(G[0, j], G[1, j], G[2, j])
        if wp.length(col) > zero:
            gm[ng] = col
            ng += 1
    # screening test (1): axis-aligned bounds of the whole reachable volume against the box
    overlap = int(1)
    for i in range(3):
        lo = pz_inf(A, t, s, i) - ext[i]
        hi = pz_sup(A, t, s, i) + ext[i]
        if lo - (co[i] + ho[i]) > SCREEN_TOL or (co[i] - ho[i]) - hi > SCREEN_TOL:
            overlap = 0
    if overlap == 0 and far_rows == 0:
        nrow[t, v, o] = 0
        need[t, v, o] = 0
        aabb_active[t, v, o] = 0
        active[t, v, o] = 0
        return
    # half-space rows, with screening test (2) on each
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
            nc = wp.dot(n, co)
            pad = B_PAD * (wp.abs(n[0] * co[0]) + wp.abs(n[1] * co[1]) + wp.abs(n[2] * co[2]) + spread)
            req += 2
            for sg in range(2):
                nn = n
                off = nc + spread + pad
                if sg == 1:
                    nn = -n
                    off = -nc + spread + pad
                if row_inf(A, t, s, nn) - off > SCREEN_TOL:
                    sep = 1
                if cnt < cap:
                    hn[t, v, o, cnt] = nn
                    hb[t, v, o, cnt] = off
                    cnt += 1
    nrow[t, v, o] = cnt
    need[t, v, o] = req
    aabb_active[t, v, o] = overlap
    if overlap == 1 and sep == 0:
        active[t, v, o] = 1
    else:
        active[t, v, o] = 0


@wp.func
def pair_value(
    hn: wp.array4d(dtype=wp.vec3d),
    hb: wp.array4d(dtype=wp.float64),
    nrow: wp.array3d(dtype=wp.int32),
    t: int,
    v: int,
    o: int,
    c4: wp.vec4d,
):
    """(h, i*) of pair (t, v, o) at the volume centre c4 = (c(k), its slicing magnitude) (``pz_eval3``):
    h = -max_i (A_i c - b_i) + the rounding of slicing c(k) and of n . c - b (unit normals: |n_i| <= 1),
    i* the maximising row (-1: no rows, h = H_NONE, not certified). The one formula of every
    certified collision value (the slicers, the re-check, the candidate scorer)."""
    c = wp.vec3d(c4[0], c4[1], c4[2])
    best = -H_NONE
    ib = int(-1)
    bmax = wp.float64(0.0)
    for q in range(nrow[t, v, o]):
        e = wp.dot(hn[t, v, o, q], c) - hb[t, v, o, q]
        bmax = wp.max(bmax, wp.abs(hb[t, v, o, q]))
        if e > best:
            best = e
            ib = q
    return -best + fp_pad(c4[3] + bmax), ib


@wp.kernel
def slice_collision(
    # Data in:
    n_t: int,
    slot0: int,
    A: Arena,
    x: wp.array2d(dtype=wp.float64),
    rows: wp.array(dtype=wp.int32),
    hn: wp.array4d(dtype=wp.vec3d),
    hb: wp.array4d(dtype=wp.float64),
    nrow: wp.array3d(dtype=wp.int32),
    want_jac: int,
    # Data out:
    val: wp.array(dtype=wp.float64),
    jac: wp.array2d(dtype=wp.float64),
):
    """h(k) = -max_i (A_i c(k) - b_i) and its subgradient at each pair's world's k (thread = row;
    want_jac = 0: values only, jac is not written).

    rows: (n_rows,) flattened pair indices (t * n_v + v) * max_o + o with t the arena row
    w * n_t + interval; x: (nx, n_q), world w's pairs sliced at x[w % nx]. Outputs val (n_rows,) and
    jac (n_rows, n_k) = -A_{i*} dc/dk. h < 0: certified collision-free (see the module docstring).
    """
    i = wp.tid()
    tvo = unflatten_pair(rows[i], hn.shape[1], hn.shape[2])
    t = tvo[0]
    v = tvo[1]
    o = tvo[2]
    s = slot0 + v
    xw = x[(t // n_t) % x.shape[0]]
    nf = xw.shape[0]
    h, ib = pair_value(hn, hb, nrow, t, v, o, pz_eval3(A, t, s, xw, nf))
    val[i] = h
    if want_jac == 0:
        return
    if ib < 0:
        for d in range(nf):
            jac[i, d] = wp.float64(0.0)
        return
    n = hn[t, v, o, ib]
    for d in range(nf):
        g = wp.float64(0.0)
        for m in range(1, A.cnt[t, s]):
            cf = A.coef[t, s, m]
            g += (n[0] * cf[0] + n[1] * cf[1] + n[2] * cf[2]) * monomial_dx(A.key[t, s, m], xw, nf, d)
        jac[i, d] = -g
