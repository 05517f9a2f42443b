"""Many candidate k per world scored against that world's sets, computed once (device code only).

Thread (j, it) = candidate j, interval it of its world w = world[j] (arena row t = w * n_t + it):
the worst listed constraint row and the worst obstacle pair of that interval at k = x[j], each value
by the formula every certified value uses (``constraints.con_row_value``, ``collision.pair_value``:
the same operations as the re-check's slicers, so the same bits). ``reduce_candidates`` then takes
the worst interval per candidate. A NaN value is worst (it sticks), so it is never certified.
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
def score_intervals(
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
    con_max: wp.array2d(dtype=wp.float64),
    con_arg: wp.array2d(dtype=wp.int32),
    col_max: wp.array2d(dtype=wp.float64),
    col_arg: wp.array2d(dtype=wp.int32),
):
    """Per (candidate j, interval it): max over the listed constraints c (``con``, (n_c,) in [0, NCON))
    of sup h_c(x[j]) and its c; max over volumes v and the world's real obstacles o of the pair's h and
    its index v * n_o + o (-1e308 and -1 when there is none). Outputs (M, n_t) each."""
    j, it = wp.tid()
    xw = x[j]
    w = world[j]
    t = w * n_t + it
    best = NEG
    arg = int(-1)
    for i in range(con.shape[0]):
        v = con_row_value(A, t, CON + con[i], xw)
        if worse(v, best):
            best = v
            arg = con[i]
    con_max[j, it] = best
    con_arg[j, it] = arg
    best = NEG
    arg = int(-1)
    n_v = hn.shape[1]
    n_o = hn.shape[2]
    n_real = obs_count[w]
    if n_real > 0:
        for vol in range(n_v):
            c4 = pz_eval3(A, t, slot0 + vol, xw, xw.shape[0])
            for o in range(n_real):
                h, ib = pair_value(hn, hb, nrow, t, vol, o, c4)
                if worse(h, best):
                    best = h
                    arg = vol * n_o + o
    col_max[j, it] = best
    col_arg[j, it] = arg


@wp.kernel
def reduce_candidates(
    # Model:
    per: int,
    # Data in:
    con_max: wp.array2d(dtype=wp.float64),
    con_arg: wp.array2d(dtype=wp.int32),
    col_max: wp.array2d(dtype=wp.float64),
    col_arg: wp.array2d(dtype=wp.int32),
    # Data out:
    con_h: wp.array(dtype=wp.float64),
    con_row: wp.array(dtype=wp.int32),
    col_h: wp.array(dtype=wp.float64),
    col_pair: wp.array(dtype=wp.int32),
):
    """Worst over the intervals of candidate j: con_h[j] and its local row it * NCON + c, col_h[j] and
    its local pair (it * n_v + v) * n_o + o (per = n_v * n_o); (M,) each, -1e308 and -1 when none."""
    j = wp.tid()
    best = NEG
    arg = int(-1)
    for it in range(con_max.shape[1]):
        if con_arg[j, it] >= 0 and worse(con_max[j, it], best):
            best = con_max[j, it]
            arg = it * NCON + con_arg[j, it]
    con_h[j] = best
    con_row[j] = arg
    best = NEG
    arg = int(-1)
    for it in range(col_max.shape[1]):
        if col_arg[j, it] >= 0 and worse(col_max[j, it], best):
            best = col_max[j, it]
            arg = it * per + col_arg[j, it]
    col_h[j] = best
    col_pair[j] = arg
