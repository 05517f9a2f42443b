"""Gather the screened rows' polynomial data into packed arrays, for host-side slicing (device code only).

The batched planner solves its worlds' NLPs in parallel worker processes on the host's cores
(``waitr_warp.planning.solve_pool``); the workers slice the rows themselves (numpy,
``waitr_warp.planning.host_rows``), so each planning iteration copies the screened rows' data to the
host once instead of once per IPOPT callback. One thread per listed row copies exactly what
``slice_constraints`` / ``slice_collision`` read for that row: the row's terms (keys, coefficients),
its radius and its dense error block (constraint rows), or the volume centre's terms and the pair's
half-space rows (collision rows).
"""

import warp as wp

from .collision import unflatten_pair
from .layout import CON, NCON
from .pz import NE, NEC, Arena

wp.set_module_options({"enable_backward": False, "max_unroll": 1})


@wp.kernel
def gather_constraint_rows(
    # Data in:
    A: Arena,
    rows: wp.array(dtype=wp.int32),
    # Data out:
    key: wp.array2d(dtype=wp.int32),
    coef: wp.array2d(dtype=wp.float64),
    cnt: wp.array(dtype=wp.int32),
    rad: wp.array(dtype=wp.float64),
    ecoef: wp.array2d(dtype=wp.float64),
):
    """Row i = rows[i] = (w * n_t + t) * NCON + c (scalar PZ of slot CON + c, component 0):
    key/coef (n_rows, cap) its terms (zero past cnt[i]), rad (n_rows,), and with the dense error
    layer ecoef (n_rows, NE * NEC) its error block (factors not in use zeroed; (1, ..) untouched
    when the arena has no dense layer)."""
    i = wp.tid()
    row = rows[i]
    t = row // NCON
    s = CON + row % NCON
    n = A.cnt[t, s]
    cnt[i] = n
    rad[i] = A.rad[t, s][0]
    for m in range(key.shape[1]):
        if m < n:
            key[i, m] = A.key[t, s, m]
            coef[i, m] = A.coef[t, s, m][0]
        else:
            key[i, m] = 0
            coef[i, m] = wp.float64(0.0)
    if A.edense != 0:
        mk = A.enz[t, s]
        for e in range(NE):
            on = (mk >> e) & 1
            for j in range(NEC):
                v = wp.float64(0.0)
                if on != 0:
                    v = A.ecoef[t, s, e * NEC + j][0]
                ecoef[i, e * NEC + j] = v


@wp.kernel
def gather_collision_rows(
    # Data in:
    slot0: int,
    A: Arena,
    rows: wp.array(dtype=wp.int32),
    hn: wp.array4d(dtype=wp.vec3d),
    hb: wp.array4d(dtype=wp.float64),
    nrow: wp.array3d(dtype=wp.int32),
    # Data out:
    key: wp.array2d(dtype=wp.int32),
    coef: wp.array2d(dtype=wp.vec3d),
    cnt: wp.array(dtype=wp.int32),
    n_out: wp.array2d(dtype=wp.vec3d),
    b_out: wp.array2d(dtype=wp.float64),
    nr: wp.array(dtype=wp.int32),
):
    """Pair i = rows[i] = (t * n_v + v) * max_o + o (t the arena row w * n_t + interval): the volume
    centre's terms key/coef (n_rows, cap) (zero past cnt[i]) and the pair's half-space rows
    n_out/b_out (n_rows, row cap), nr[i] of them in use (see kernels/collision.py)."""
    i = wp.tid()
    tvo = unflatten_pair(rows[i], hn.shape[1], hn.shape[2])
    t = tvo[0]
    v = tvo[1]
    o = tvo[2]
    s = slot0 + v
    n = A.cnt[t, s]
    cnt[i] = n
    for m in range(key.shape[1]):
        if m < n:
            key[i, m] = A.key[t, s, m]
            c9 = A.coef[t, s, m]
            coef[i, m] = wp.vec3d(c9[0], c9[1], c9[2])
        else:
            key[i, m] = 0
            coef[i, m] = wp.vec3d()
    q_n = nrow[t, v, o]
    nr[i] = q_n
    for q in range(n_out.shape[1]):
        if q < q_n:
            n_out[i, q] = hn[t, v, o, q]
            b_out[i, q] = hb[t, v, o, q]
        else:
            n_out[i, q] = wp.vec3d()
            b_out[i, q] = wp.float64(0.0)
