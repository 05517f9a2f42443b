"""Kernels that run PZ operations on arena slots: a small instruction stream (tests, host tools),
slicing with gradients, and sup/inf bounds. One thread per time interval, or per (interval, slot)."""

import warp as wp

from .pz import (
    Arena,
    fp_pad,
    monomial_dx,
    pz_add_rad,
    pz_axpby,
    pz_copy,
    pz_cos_sin,
    pz_dense_mag,
    pz_dense_sup,
    pz_eval,
    pz_eval_mag,
    pz_inf,
    pz_lin_const,
    pz_prod,
    pz_scale,
    pz_set_const,
    pz_set_factor,
    pz_sup,
    vec9d,
)

wp.set_module_options({"enable_backward": False, "max_unroll": 1})

OP_SET_CONST = wp.constant(0)
OP_SET_FACTOR = wp.constant(1)
OP_AXPBY = wp.constant(2)
OP_PROD = wp.constant(3)
OP_COS_SIN = wp.constant(4)
OP_COPY = wp.constant(5)
OP_SCALE = wp.constant(6)
OP_LIN_CONST = wp.constant(7)
OP_ADD_RAD = wp.constant(8)


@wp.kernel
def run_program(
    # Data in: the arena is also written (the program's output slots)
    A: Arena,
    ops: wp.array2d(dtype=wp.int32),
    fp: wp.array2d(dtype=wp.float64),
):
    """Execute ``ops`` (n_ops, 7: code, out, a, b, c, d, e) with float parameters ``fp`` (n_ops, 9)."""
    t = wp.tid()
    for p in range(ops.shape[0]):
        code = ops[p, 0]
        out = ops[p, 1]
        a = ops[p, 2]
        b = ops[p, 3]
        v = vec9d()
        for i in range(9):
            v[i] = fp[p, i]
        if code == OP_SET_CONST:
            pz_set_const(A, t, out, v, a)
        elif code == OP_SET_FACTOR:
            pz_set_factor(A, t, out, fp[p, 0], a, fp[p, 1], fp[p, 2])
        elif code == OP_AXPBY:
            pz_axpby(A, t, out, a, fp[p, 0], b, fp[p, 1])
        elif code == OP_PROD:
            pz_prod(A, t, out, a, b, ops[p, 4], fp[p, 0], ops[p, 5])
        elif code == OP_COS_SIN:
            pz_cos_sin(A, t, a, out, b, ops[p, 4], ops[p, 5], ops[p, 6])
        elif code == OP_COPY:
            pz_copy(A, t, out, a)
        elif code == OP_SCALE:
            pz_scale(A, t, out, a, fp[p, 0])
        elif code == OP_LIN_CONST:
            pz_lin_const(A, t, out, a, ops[p, 4], v, ops[p, 5])
        elif code == OP_ADD_RAD:
            pz_add_rad(A, t, out, a, fp[p, 0])


@wp.kernel
def slice_slots(
    # Data in:
    n_t: int,
    A: Arena,
    slots: wp.array(dtype=wp.int32),
    x: wp.array2d(dtype=wp.float64),
    # Data out:
    val: wp.array2d(dtype=vec9d),
    rad: wp.array2d(dtype=vec9d),
    grad: wp.array3d(dtype=vec9d),
):
    """Slice PZs at factors x: val/rad (nworld * n_t, n_s) and d val / d x (nworld * n_t, n_s, nf) of
    the polynomial part; arena row t = w * n_t + interval is sliced at x[w % nx] (x: (nx, nf)).
    Thread (t, i). ``rad`` is everything the slot leaves unresolved at x, per component: the
    independent radius, the dense error part's sup over the error factors (sum_i |G_i(x)|) and the
    bound of the evaluation's rounding (``fp_pad``), so [val - rad, val + rad] contains the set at x."""
    t, i = wp.tid()
    s = slots[i]
    xw = x[(t // n_t) % x.shape[0]]
    nf = xw.shape[0]
    v = pz_eval(A, t, s, xw, nf)
    mag = pz_eval_mag(A, t, s, xw, nf) + A.rad[t, s]
    r = A.rad[t, s]
    for c in range(A.wid[t, s]):
        dn = pz_dense_sup(A, t, s, xw, c)
        r[c] = r[c] + dn + fp_pad(mag[c] + pz_dense_mag(A, t, s, xw, c))
    val[t, i] = v
    rad[t, i] = r
    for d in range(nf):
        g = vec9d()
        for m in range(1, A.cnt[t, s]):
            g = g + A.coef[t, s, m] * monomial_dx(A.key[t, s, m], xw, nf, d)
        grad[t, i, d] = g


@wp.kernel
def bound_slots(
    # Data in:
    A: Arena,
    slots: wp.array(dtype=wp.int32),
    # Data out:
    lo: wp.array2d(dtype=vec9d),
    hi: wp.array2d(dtype=vec9d),
):
    """inf/sup over the whole factor box of the PZs in ``slots``, (n_t, n_s). Thread (t, i)."""
    t, i = wp.tid()
    s = slots[i]
    l = vec9d()
    h = vec9d()
    for c in range(A.wid[t, s]):
        l[c] = pz_inf(A, t, s, c)
        h[c] = pz_sup(A, t, s, c)
    lo[t, i] = l
    hi[t, i] = h
