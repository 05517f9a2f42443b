"""Host side of the PZ arena: allocation, read-back (ArenaHost, eval_batch), and an op builder.

The arena holds every PZ of a reachability computation, per time interval (see
``waitr_warp.kernels.pz``). Capacities are fixed at allocation; the kernels report exponent
overflow, truncation and (never expected) scratch overflow in ``flags``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from waitr_warp.errors import reject_removed
from waitr_warp.kernels import pz as kpz
from waitr_warp.kernels import pz_program as prog
from waitr_warp.kernels.pz import Arena, vec9d
from waitr_warp.options import ARENA_NMONO

FLAG_NAMES = ("exponent_overflow", "scratch_overflow", "truncations", "max_terms")
#: the product ops of kernels/pz.py by name ("ss" -> OP_SS, ...)
OPS = {op: int(getattr(kpz, "OP_" + op.upper())) for op in ("ss", "sv", "sm", "mv", "mtv", "mm", "cross", "dot", "vs", "mtm")}


#: arena memory layouts (``make_arena(layout=...)``): "thread", each thread's row contiguous (the
#: first axis slowest, C order); "interleaved", the thread axis fastest, so that the threads of a GPU
#: warp, all at the same slot and term, touch neighbouring addresses (coalesced). The kernels index
#: A.key[t, s, m] either way (Warp arrays carry their strides): every result is bitwise the same.
#: "auto" (the default) picks "interleaved" on a CUDA device and "thread" on the CPU: measured on an
#: H200, interleaved is 1.7-1.8x faster (batch of 100 worlds 25.3 vs 44.0 ms), on one CPU core
#: thread-major is faster (docs/batch_planning.md).
LAYOUTS = ("thread", "interleaved")


def resolve_layout(layout: str, device=None) -> str:
    """``layout`` ("auto" or one of :data:`LAYOUTS`) for ``device``; a clear error for anything else."""
    if layout == "auto":
        return "interleaved" if wp.get_device(device).is_cuda else "thread"
    if layout not in LAYOUTS:
        raise ValueError(f"unknown arena layout {layout!r} (auto or one of {', '.join(LAYOUTS)})")
    return layout


def _alloc(shape: tuple, dtype, device, interleaved: bool, ones: bool = False):
    """wp.zeros/ones of ``shape``; with ``interleaved`` a view of a buffer whose first axis is the
    fastest (shape[1:] + shape[:1], transposed back)."""
    make = wp.ones if ones else wp.zeros
    if not interleaved:
        return make(shape, dtype=dtype, device=device)
    buf = make(tuple(shape[1:]) + (shape[0],), dtype=dtype, device=device)
    nd = len(shape)
    return buf.transpose((nd - 1,) + tuple(range(nd - 1)))


def make_arena(
    n_t: int,
    n_slots: int,
    nmono: int = ARENA_NMONO,
    tol: float = 0.0,
    device=None,
    dense_err: bool = False,
    layout: str = "auto",
    **removed,
) -> Arena:
    """Allocate an arena of ``n_t`` threads x ``n_slots`` PZs with at most ``nmono`` terms each.

    Scratch holds the worst-case product of two full PZs plus an accumulator (nmono^2 + nmono).
    ``nmono`` >= 2: the kernels write a factor (centre + one term) into a slot without reduction,
    and a 1-term slot would be overrun (memory corruption, not a sound truncation).
    ``dense_err`` (bool) adds the dense affine error layer (a fixed block of NE x NEC coefficients per
    slot, kernels/pz.py, NE; n_t * n_slots * 112 * 72 bytes).
    ``layout``: "auto" (interleaved on CUDA, thread on the CPU) or one of :data:`LAYOUTS` (memory
    order only; results are identical).
    """
    reject_removed("make_arena", removed)
    il = resolve_layout(layout, device) == "interleaved"
    if nmono < 2 or nmono > 4096:
        raise ValueError(f"nmono must be in [2, 4096] (a factor PZ has 2 terms), got {nmono}")
    A = Arena()
    nscr = nmono * nmono + nmono
    A.key = _alloc((n_t, n_slots, nmono), wp.int32, device, il)
    A.coef = _alloc((n_t, n_slots, nmono), vec9d, device, il)
    A.cnt = _alloc((n_t, n_slots), wp.int32, device, il, ones=True)
    A.rad = _alloc((n_t, n_slots), vec9d, device, il)
    A.wid = _alloc((n_t, n_slots), wp.int32, device, il, ones=True)
    A.skey = _alloc((n_t, 2, nscr), wp.int32, device, il)
    A.scoef = _alloc((n_t, 2, nscr), vec9d, device, il)
    A.mag = _alloc((n_t, nscr), wp.float64, device, il)
    A.flags = _alloc((n_t, 4), wp.int32, device, il)
    A.nmono = int(nmono)
    A.tol = float(tol)
    A.edense = int(bool(dense_err))
    ne = (n_t, n_slots, kpz.NEB) if dense_err else (1, 1, 1)
    A.ecoef = _alloc(ne, vec9d, device, il)
    A.enz = _alloc(ne[:2], wp.int32, device, il)
    A.escr = _alloc((ne[0], ne[2]), vec9d, device, il)
    return A


@dataclass
class ArenaHost:
    """numpy copy of an arena (for tests and inspection)."""

    key: np.ndarray
    coef: np.ndarray
    cnt: np.ndarray
    rad: np.ndarray
    wid: np.ndarray
    flags: np.ndarray
    ecoef: np.ndarray | None = None  # (n_t, n_slots, NEB, 9) dense error blocks, or None
    enz: np.ndarray | None = None  # (n_t, n_slots) mask of the error factors in use (bit i: factor i)

    def err_blocks(self, t_idx, s: int) -> np.ndarray:
        """(N, NE, NEC, w) dense error blocks of slot s at intervals t_idx, factors not in the mask
        zeroed: [..., i, 0, :] the constant and [..., i, 1 + j, :] the k_j coefficient of G_i."""
        t_idx = np.atleast_1d(t_idx)
        w = int(self.wid[t_idx[0], s])
        ne, nec = int(kpz.NE), int(kpz.NEC)
        E = self.ecoef[t_idx, s, :, :w].reshape(len(t_idx), ne, nec, w)
        on = (self.enz[t_idx, s][:, None] >> np.arange(ne)[None, :]) & 1  # (N, NE)
        return np.where(on[:, :, None, None] != 0, E, 0.0)

    def flag_dict(self) -> dict:
        return {
            n: int(self.flags[:, i].max() if n == "max_terms" else self.flags[:, i].sum()) for i, n in enumerate(FLAG_NAMES)
        }


def read_arena(A: Arena) -> ArenaHost:
    dense = [A.ecoef.numpy(), A.enz.numpy()] if A.edense != 0 else [None, None]
    return ArenaHost(*(getattr(A, f).numpy() for f in ("key", "coef", "cnt", "rad", "wid", "flags")), *dense)


class Program:
    """Builds an instruction stream for ``kernels.pz_program.run_program`` (op-by-op testing)."""

    def __init__(self):
        self.ops: list[list[int]] = []
        self.fp: list[list[float]] = []

    def _add(self, code, out=0, a=0, b=0, c=0, d=0, e=0, fp=()):
        f = [0.0] * 9
        f[: len(fp)] = [float(x) for x in fp]
        self.ops.append([int(code), out, a, b, c, d, e])
        self.fp.append(f)
        return self

    def const(self, out, value):
        """Constant scalar, (3,) vector or (3, 3) matrix."""
        v = np.ravel(np.asarray(value, float))
        return self._add(prog.OP_SET_CONST, out, a=v.size, fp=v)

    def factor(self, out, i, c=0.0, g=1.0, r=0.0):
        return self._add(prog.OP_SET_FACTOR, out, a=i, fp=(c, g, r))

    def axpby(self, out, a, wa, b, wb):
        return self._add(prog.OP_AXPBY, out, a, b, fp=(wa, wb))

    def prod(self, out, a, b, op="ss", w=1.0, acc=False):
        return self._add(prog.OP_PROD, out, a, b, OPS[op], int(acc), fp=(w,))

    def cos_sin(self, a, out_c, out_s, tmp_d, tmp_p, order=3):
        return self._add(prog.OP_COS_SIN, out_c, a, out_s, tmp_d, tmp_p, order)

    def copy(self, out, a):
        return self._add(prog.OP_COPY, out, a)

    def scale(self, out, a, w):
        return self._add(prog.OP_SCALE, out, a, fp=(w,))

    def lin_const(self, out, a, op, C, const_left=True):
        v = np.ravel(np.asarray(C, float))
        return self._add(prog.OP_LIN_CONST, out, a, 0, OPS[op], int(const_left), fp=v)

    def run(self, A: Arena, n_t: int, device=None):
        ops = wp.array(np.array(self.ops, dtype=np.int32).reshape(-1, 7), dtype=wp.int32, device=device)
        fp = wp.array(np.array(self.fp, dtype=np.float64).reshape(-1, 9), dtype=wp.float64, device=device)
        wp.launch(prog.run_program, dim=n_t, inputs=[A, ops, fp], device=device)


def key_exponents(keys: np.ndarray, nf: int) -> np.ndarray:
    """Packed exponent keys (any shape) -> their exponents, shape keys.shape + (nf,) (kernels/pz.py:
    BITS bits per factor)."""
    sh = int(kpz.BITS) * np.arange(nf)
    return (np.asarray(keys).astype(np.int64)[..., None] >> sh) & int(kpz.EMAX)


def eval_batch(H: ArenaHost, t_idx: np.ndarray, s: int, X: np.ndarray):
    """Vectorised slice of slot ``s`` for many (interval, factor) samples.

    Args:
        H: arena read-back; t_idx: (N,) interval of each sample; X: (N, nf) factor values.
    Returns:
        (val (N, w), rad (N, w)): polynomial part at X and the radius, per component; a dense error
        block (G_i affine in the first NEC - 1 factors) adds sum_i |G_i(X)| to the radius.
    """
    w = int(H.wid[t_idx[0], s])
    keys = H.key[t_idx, s, :].astype(np.int64)  # (N, M)
    coef = H.coef[t_idx, s, :, :w]  # (N, M, w)
    cnt = H.cnt[t_idx, s]
    nf = X.shape[1]
    alpha = key_exponents(keys, nf)  # (N, M, nf)
    mono = np.prod(X[:, None, :] ** alpha, axis=2)  # (N, M)
    mono = np.where(np.arange(keys.shape[1])[None, :] < cnt[:, None], mono, 0.0)
    val = np.einsum("nm,nmw->nw", mono, coef)
    rad = H.rad[t_idx, s, :w].copy()
    if H.ecoef is not None:
        E = H.err_blocks(t_idx, s)
        nec = E.shape[2]
        G = E[:, :, 0, :] + np.einsum("nj,nijw->niw", X[:, : nec - 1], E[:, :, 1:, :])
        rad += np.abs(G).sum(axis=1)
    return val, rad
