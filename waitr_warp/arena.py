"""Host side of the PZ arena: allocation, read-back into reference PZs, and an op builder.

The arena holds every PZ of a reachability computation, per time interval (see
``waitr_warp.kernels.pz``). Capacities are fixed at allocation; the kernels report exponent
overflow, truncation and (never expected) scratch overflow in ``flags``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from .kernels.pz import Arena
from .kernels import pz_program as prog
from .reference.pz import PZ

FLAG_NAMES = ("exponent_overflow", "scratch_overflow", "truncations", "max_terms")


def make_arena(n_t: int, n_slots: int, nmono: int = 32, tol: float = 0.0, device=None) -> Arena:
    """Allocate an arena of ``n_t`` threads x ``n_slots`` scalar PZs with ``nmono`` terms each.

    Scratch holds the worst-case product of two full PZs plus an accumulator (nmono^2 + nmono).
    """
    if nmono < 1:
        raise ValueError("nmono must be >= 1")
    A = Arena()
    nscr = nmono * nmono + nmono
    A.key = wp.zeros((n_t, n_slots, nmono), dtype=wp.int32, device=device)
    A.coef = wp.zeros((n_t, n_slots, nmono), dtype=wp.float64, device=device)
    A.cnt = wp.ones((n_t, n_slots), dtype=wp.int32, device=device)
    A.rad = wp.zeros((n_t, n_slots), dtype=wp.float64, device=device)
    A.skey = wp.zeros((n_t, 2, nscr), dtype=wp.int32, device=device)
    A.scoef = wp.zeros((n_t, 2, nscr), dtype=wp.float64, device=device)
    A.mag = wp.zeros((n_t, nscr), dtype=wp.float64, device=device)
    A.flags = wp.zeros((n_t, 4), dtype=wp.int32, device=device)
    A.nmono = int(nmono)
    A.tol = float(tol)
    return A


@dataclass
class ArenaHost:
    """numpy copy of an arena (for tests and inspection)."""

    key: np.ndarray
    coef: np.ndarray
    cnt: np.ndarray
    rad: np.ndarray
    flags: np.ndarray

    def pz(self, t: int, s: int) -> PZ:
        n = int(self.cnt[t, s])
        terms = {}
        for k, c in zip(self.key[t, s, :n], self.coef[t, s, :n]):
            terms[int(k)] = terms.get(int(k), 0.0) + float(c)
        return PZ(terms, float(self.rad[t, s]))

    def pzs(self, t: int, slots) -> np.ndarray:
        return np.array([self.pz(t, int(s)) for s in np.ravel(slots)], dtype=object).reshape(np.shape(slots))

    def flag_dict(self) -> dict:
        return {n: int(self.flags[:, i].max() if n == "max_terms" else self.flags[:, i].sum())
                for i, n in enumerate(FLAG_NAMES)}


def read_arena(A: Arena) -> ArenaHost:
    return ArenaHost(A.key.numpy(), A.coef.numpy(), A.cnt.numpy(), A.rad.numpy(), A.flags.numpy())


class Program:
    """Builds an instruction stream for ``kernels.pz_program.run_program``."""

    def __init__(self):
        self.ops: list[list[int]] = []
        self.fp: list[list[float]] = []

    def _add(self, code, out=0, a=0, b=0, c=0, d=0, e=0, f0=0.0, f1=0.0, f2=0.0):
        self.ops.append([int(code), out, a, b, c, d, e])
        self.fp.append([f0, f1, f2])
        return self

    def const(self, out, c):
        return self._add(prog.OP_SET_CONST, out, f0=c)

    def factor(self, out, i, c=0.0, g=1.0, r=0.0):
        return self._add(prog.OP_SET_FACTOR, out, a=i, f0=c, f1=g, f2=r)

    def axpby(self, out, a, wa, b, wb):
        return self._add(prog.OP_AXPBY, out, a, b, f0=wa, f1=wb)

    def mul(self, out, a, b, w=1.0, acc=False):
        return self._add(prog.OP_MUL, out, a, b, int(acc), f0=w)

    def cos_sin(self, a, out_c, out_s, tmp_d, tmp_p, order=3):
        return self._add(prog.OP_COS_SIN, out_c, a, out_s, tmp_d, tmp_p, order)

    def copy(self, out, a):
        return self._add(prog.OP_COPY, out, a)

    def scale(self, out, a, w):
        return self._add(prog.OP_SCALE, out, a, f0=w)

    def matvec(self, out, R, v, transpose=False):
        return self._add(prog.OP_MATVEC, out, R, v, int(transpose))

    def cross(self, out, a, b, w=1.0, acc=False):
        return self._add(prog.OP_CROSS, out, a, b, int(acc), f0=w)

    def add_rad(self, out, r):
        return self._add(prog.OP_ADD_RAD, out, f0=r)

    def run(self, A: Arena, n_t: int, device=None):
        ops = wp.array(np.array(self.ops, dtype=np.int32).reshape(-1, 7), dtype=wp.int32, device=device)
        fp = wp.array(np.array(self.fp, dtype=np.float64).reshape(-1, 3), dtype=wp.float64, device=device)
        wp.launch(prog.run_program, dim=n_t, inputs=[A, ops, fp], device=device)
