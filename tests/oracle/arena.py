"""Arena slots as reference PZs and back: the bridge between the Warp arena and the numpy oracle (tests, tools).

:func:`arena_pz` reads slot s of interval t of an :class:`~waitr_warp.reachability.arena.ArenaHost` as
:class:`oracle.pz.PZ` s; :func:`upload_pzs` writes reference PZs into arena slots. They live
here, beside the oracle, so that production code (``reachability/arena.py``) never imports it.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from waitr_warp.reachability.arena import Arena, ArenaHost

from .pz import PZ


def arena_pz(H: ArenaHost, t: int, s: int):
    """Slot s of interval t as reference PZs: a PZ (scalar), (3,) or (3, 3) object array.
    A dense error block is not representable there: it raises ValueError."""
    if H.enz is not None and H.enz[t, s]:
        raise ValueError(f"slot {s} of interval {t} has a dense error block: use eval_batch")
    n = int(H.cnt[t, s])
    w = int(H.wid[t, s])
    comps = []
    for c in range(w):
        terms = {}
        for k, cf in zip(H.key[t, s, :n], H.coef[t, s, :n, c]):
            terms[int(k)] = terms.get(int(k), 0.0) + float(cf)
        comps.append(PZ(terms, float(H.rad[t, s, c])))
    if w == 1:
        return comps[0]
    arr = np.array(comps, dtype=object)
    return arr.reshape(3, 3) if w == 9 else arr


def upload_pzs(A: Arena, items: dict):
    """Write reference PZs into arena slots (tests and tools; slow, copies the arena arrays).

    Args:
        items: {(t, slot): PZ | (3,) | (3, 3) object array of PZs}. Components share the union of
            their keys; a slot must fit the arena's capacity.
    """
    key, coef, cnt, rad, wid = (A.key.numpy(), A.coef.numpy(), A.cnt.numpy(), A.rad.numpy(), A.wid.numpy())
    cap = key.shape[2]
    for (t, s), v in items.items():
        comps = [v] if isinstance(v, PZ) else list(np.ravel(v))
        keys = sorted(set().union(*[set(c.terms) for c in comps]) | {0})
        if len(keys) > cap:
            raise ValueError(f"slot {s}: {len(keys)} terms exceed the capacity {cap}")
        key[t, s, :] = 0
        coef[t, s] = 0.0
        rad[t, s] = 0.0
        for m, k in enumerate(keys):
            key[t, s, m] = k
            for c, p in enumerate(comps):
                coef[t, s, m, c] = p.terms.get(k, 0.0)
        for c, p in enumerate(comps):
            rad[t, s, c] = p.rad
        cnt[t, s] = len(keys)
        wid[t, s] = len(comps)
    dev = A.key.device
    for dst, src in ((A.key, key), (A.coef, coef), (A.cnt, cnt), (A.rad, rad), (A.wid, wid)):
        wp.copy(dst, wp.array(src, dtype=dst.dtype, device=dev))
