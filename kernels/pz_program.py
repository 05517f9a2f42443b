"""Kernels that run PZ operations on arena slots: a small instruction stream (tests, host tools),
slicing with gradients, and sup/inf bounds. One thread per time interval, or per (interval, slot)."""

import warp as wp

wp.set_module_options({"enable_backward": False, "max_unroll": 1})

from .pz import (Arena, pz_add_rad, pz_axpby, pz_copy, pz_cos_sin, pz_cross, pz_eval, pz_inf, pz_matvec,
                 pz_mul, pz_scale, pz_set_const, pz_set_factor, pz_sup, monomial_dx)

OP_SET_CONST = wp.constant(0)
OP_SET_FACTOR = wp.constant(1)
OP_AXPBY = wp.constant(2)
OP_MUL = wp.constant(3)
OP_COS_SIN = wp.constant(4)
OP_COPY = wp.constant(5)
OP_SCALE = wp.constant(6)
OP_MATVEC = wp.constant(7)
OP_CROSS = wp.constant(8)
OP_ADD_RAD = wp.constant(9)


@wp.kernel(enable_backward=False)
def run_program(A: Arena, ops: wp.array2d(dtype=wp.int32), fp: wp.array2d(dtype=wp.float64)):
    """Execute ``ops`` (n_ops, 7: code, out, a, b, c, d, e) with float parameters ``fp`` (n_ops, 3)."""
    t = wp.tid()
    for p in range(ops.shape[0]):
        code = ops[p, 0]
        out = ops[p, 1]
        a = ops[p, 2]
        b = ops[p, 3]
        if code == OP_SET_CONST:
            pz_set_const(A, t, out, fp[p, 0])
        elif code == OP_SET_FACTOR:
            pz_set_factor(A, t, out, fp[p, 0], a, fp[p, 1], fp[p, 2])
        elif code == OP_AXPBY:
            pz_axpby(A, t, out, a, fp[p, 0], b, fp[p, 1])
        elif code == OP_MUL:
            pz_mul(A, t, out, a, b, fp[p, 0], ops[p, 4])
        elif code == OP_COS_SIN:
            pz_cos_sin(A, t, a, out, b, ops[p, 4], ops[p, 5], ops[p, 6])
        elif code == OP_COPY:
            pz_copy(A, t, out, a)
        elif code == OP_SCALE:
            pz_scale(A, t, out, a, fp[p, 0])
        elif code == OP_MATVEC:
            pz_matvec(A, t, out, a, b, ops[p, 4])
        elif code == OP_CROSS:
            pz_cross(A, t, out, a, b, fp[p, 0], ops[p, 4])
        elif code == OP_ADD_RAD:
            pz_add_rad(A, t, out, fp[p, 0])


@wp.kernel(enable_backward=False)
def slice_slots(A: Arena, slots: wp.array(dtype=wp.int32), x: wp.array(dtype=wp.float64),
                val: wp.array2d(dtype=wp.float64), rad: wp.array2d(dtype=wp.float64),
                grad: wp.array3d(dtype=wp.float64)):
    """Slice PZs at factors x: val/rad (n_t, n_s) and d val / d x (n_t, n_s, nf). Thread (t, i)."""
    t, i = wp.tid()
    s = slots[i]
    nf = x.shape[0]
    val[t, i] = pz_eval(A, t, s, x, nf)
    rad[t, i] = A.rad[t, s]
    for d in range(nf):
        g = wp.float64(0.0)
        for m in range(1, A.cnt[t, s]):
            g += A.coef[t, s, m] * monomial_dx(A.key[t, s, m], x, nf, d)
        grad[t, i, d] = g


@wp.kernel(enable_backward=False)
def bound_slots(A: Arena, slots: wp.array(dtype=wp.int32), lo: wp.array2d(dtype=wp.float64),
                hi: wp.array2d(dtype=wp.float64)):
    """inf/sup over the whole factor box of the PZs in ``slots``, (n_t, n_s). Thread (t, i)."""
    t, i = wp.tid()
    s = slots[i]
    lo[t, i] = pz_inf(A, t, s)
    hi[t, i] = pz_sup(A, t, s)
