"""Many candidate k per world scored against that world's sets, computed once (device code only).

Thread (it, p, j) = part p of interval it of candidate j's world w = world[j] (arena row
t = w * n_t + it): the worst listed constraint row (p = 0) or the worst obstacle pair of volume p - 1
of that interval at k = x[j], each value
by the formula every certified value uses (``constraints.con_row_value``, ``collision.pair_value``:
the same operations as the re-check's slicers, so the same bits). ``reduce_candidates`` then takes
the worst part per candidate. A NaN value is worst (it sticks), so it is never certified.
"""

import warp as wp

from .collision import pair_value
from .constraints import con_row_value
from .layout import CON, NCON
from .pz import Arena, pz_eval3

wp.set_module_options({"enable_backward": False, "max_unroll": 1})

NEG = wp.constant(wp.float64(-1.0e308))


@wp.func
def worse(v: wp.float64, best: wp.float64) -> wp.bool:
    """v replaces the running worst best: larger, or NaN (a NaN best stays: NaN > x is false)."""
    return v > best or (v != v and best == best)


@wp.kernel
def score_parts(
    # Model:
    n_t: int,
    slot0: int,
    # Data in:
    A: Arena,
    x: wp.array2d(dtype=wp.float64),
    world: wp.array(dtype=wp.int32),
    con: wp.array(dtype=wp.int32),
    hn: wp.array4d(dtype=wp.vec3d),
    hb: wp.array4d(dtype=wp.float64),
    nrow: wp.array3d(dtype=wp.int32),
    obs_count: wp.array(dtype=wp.int32),
    # Data out:
    part_max: wp.array3d(dtype=wp.float64),
    part_arg: wp.array3d(dtype=wp.int32),
):
    """Thread (it, p, j): part p of interval it of candidate j. Part 0: max over the listed constraints
    c (``con``, (n_c,) in [0, NCON)) of sup h_c(x[j]), and its c; part 1 + v: max over the world's real
    obstacles o of the pair (v, o)'s h, and v * n_o + o (-1e308 and -1 when there is none). The
    candidate axis is the fastest, so neighbouring threads read the same set coefficients. Outputs
    (n_t, 1 + n_v, M) each."""
    it, p, j = wp.tid()
    xw = x[j]
    w = world[j]
    t = w * n_t + it
    best = NEG
    arg = int(-1)
    if p == 0:
        for i in range(con.shape[0]):
            v = con_row_value(A, t, CON + con[i], xw)
            if worse(v, best):
                best = v
                arg = con[i]
    else:
        vol = p - 1
        n_real = obs_count[w]
        if n_real > 0:
            c4 = pz_eval3(A, t, slot0 + vol, xw, xw.shape[0])
            for o in range(n_real):
                h, ib = pair_value(hn, hb, nrow, t, vol, o, c4)
                if worse(h, best):
                    best = h
                    arg = vol * hn.shape[2] + o
    part_max[it, p, j] = best
    part_arg[it, p, j] = arg


@wp.kernel
def reduce_candidates(
    # Model:
    per: int,
    # Data in:
    part_max: wp.array3d(dtype=wp.float64),
    part_arg: wp.array3d(dtype=wp.int32),
    # Data out:
    con_h: wp.array(dtype=wp.float64),
    con_row: wp.array(dtype=wp.int32),
    col_h: wp.array(dtype=wp.float64),
    col_pair: wp.array(dtype=wp.int32),
):
    """Worst over the intervals and parts of candidate j: con_h[j] and its local row it * NCON + c,
    col_h[j] and its local pair (it * n_v + v) * n_o + o (per = n_v * n_o); (M,) each, -1e308 and -1
    when there is none."""
    j = wp.tid()
    cb = NEG
    ca = int(-1)
    pb = NEG
    pa = int(-1)
    for it in range(part_max.shape[0]):
        if part_arg[it, 0, j] >= 0 and worse(part_max[it, 0, j], cb):
            cb = part_max[it, 0, j]
            ca = it * NCON + part_arg[it, 0, j]
        for p in range(1, part_max.shape[1]):
            if part_arg[it, p, j] >= 0 and worse(part_max[it, p, j], pb):
                pb = part_max[it, p, j]
                pa = it * per + part_arg[it, p, j]
    con_h[j] = cb
    con_row[j] = ca
    col_h[j] = pb
    col_pair[j] = pa
