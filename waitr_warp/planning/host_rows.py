"""Screened constraint and collision rows, gathered from the device once and sliced on the host.

A batched planning iteration (:class:`waitr_warp.planning.planner.Planner` with a solve pool)
gathers every live world's screened rows into packed arrays in one launch per kind
(``kernels/gather.py``) and one copy per array, splits them per world (:class:`PackedRows`, plain
numpy, picklable) and hands each world to a worker process, whose IPOPT callbacks slice the rows
with :class:`HostRows`: the same quantities as the device slicers (``slice_constraints``,
``slice_collision``), evaluated in numpy.

Row values (as on the device; x = k in [-1, 1]^n_q):
  constraint row: sum_m c_m x^alpha_m + rad + sum_i |E_i0 + E_i,1: . x|  (the last term only with
                  the dense error layer), Jacobian sum_m c_m d x^alpha_m + sum_i sign(.) E_i,1:;
  collision pair: h = -max_q (n_q . c(x) - b_q) with c(x) = sum_m c_m x^alpha_m (3-vectors),
                  subgradient -n_q* . dc/dx at the first maximising q (1e300 when no rows).
The terms of a world are expanded over its distinct monomials (U of them): values and Jacobians
are two small matrix products per call. Floating-point sums run in another order than on the
device, so values agree to rounding (~1e-15 relative), not bitwise; the device re-check of every
returned k stays the judge (``Planner.recheck``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from waitr_warp.kernels import collision as kcol
from waitr_warp.kernels import gather as kg
from waitr_warp.kernels import layout as L
from waitr_warp.kernels import pz as kpz
from waitr_warp.reachability.arena import key_exponents

#: value of a pair without half-space rows (the device's): never certified
H_NONE = float(kcol.H_NONE)


@dataclass
class PackedRows:
    """One world's (or a batch's) rows as packed arrays.

    Constraint rows (Rc of them): con_key (Rc, M) int32 exponent keys, con_coef (Rc, M) coefficients
    (zero past each row's count), con_rad (Rc,) radii, con_err (Rc, NE, NEC) dense error blocks or None.
    Collision pairs (Rp): col_key (Rp, M) int32 and col_coef (Rp, M, 3) of the volume centre c(k),
    col_n (Rp, Q, 3) unit normals, col_b (Rp, Q) offsets [m], col_nr (Rp,) rows in use.
    """

    con_key: np.ndarray
    con_coef: np.ndarray
    con_rad: np.ndarray
    con_err: np.ndarray | None
    col_key: np.ndarray
    col_coef: np.ndarray
    col_n: np.ndarray
    col_b: np.ndarray
    col_nr: np.ndarray

    def take(self, con: slice, col: slice) -> "PackedRows":
        """The rows con (constraint) and col (collision) of this pack, as a pack of their own (copies)."""
        e = None if self.con_err is None else self.con_err[con].copy()
        return PackedRows(
            self.con_key[con].copy(),
            self.con_coef[con].copy(),
            self.con_rad[con].copy(),
            e,
            self.col_key[col].copy(),
            self.col_coef[col].copy(),
            self.col_n[col].copy(),
            self.col_b[col].copy(),
            self.col_nr[col].copy(),
        )

    @property
    def nbytes(self) -> int:
        arrs = [self.con_key, self.con_coef, self.con_rad, self.col_key, self.col_coef, self.col_n, self.col_b, self.col_nr] + (
            [] if self.con_err is None else [self.con_err]
        )
        return int(sum(a.nbytes for a in arrs))


def gather_rows(m, d, cd, con_rows: np.ndarray, col_rows: np.ndarray, slot0: int | None = None) -> PackedRows:
    """Gather the listed constraint rows (flattened (w * n_t + t) * NCON + c) and collision pairs
    (flattened pair indices of ``cd``) of the arena in ``d`` into one :class:`PackedRows` (host).

    One launch per kind, one device-to-host copy per array."""
    dev = m.device
    A = d.arena
    cap = int(A.key.shape[2])
    dense = int(A.edense) != 0
    nb = int(kpz.NE) * int(kpz.NEC)
    con_rows = np.asarray(con_rows, np.int32)
    col_rows = np.asarray(col_rows, np.int32)
    rc, rp = len(con_rows), len(col_rows)
    qcap = int(cd.A.shape[3])

    ck = wp.zeros((max(rc, 1), cap), dtype=wp.int32, device=dev)
    cc = wp.zeros((max(rc, 1), cap), dtype=wp.float64, device=dev)
    cn = wp.zeros(max(rc, 1), dtype=wp.int32, device=dev)
    cr = wp.zeros(max(rc, 1), dtype=wp.float64, device=dev)
    ce = wp.zeros((max(rc, 1) if dense else 1, nb), dtype=wp.float64, device=dev)
    if rc:
        wp.launch(
            kg.gather_constraint_rows,
            dim=rc,
            device=dev,
            inputs=[A, wp.array(con_rows, dtype=wp.int32, device=dev)],
            outputs=[ck, cc, cn, cr, ce],
        )
    pk = wp.zeros((max(rp, 1), cap), dtype=wp.int32, device=dev)
    pc = wp.zeros((max(rp, 1), cap), dtype=wp.vec3d, device=dev)
    pn = wp.zeros(max(rp, 1), dtype=wp.int32, device=dev)
    hn = wp.zeros((max(rp, 1), qcap), dtype=wp.vec3d, device=dev)
    hb = wp.zeros((max(rp, 1), qcap), dtype=wp.float64, device=dev)
    nr = wp.zeros(max(rp, 1), dtype=wp.int32, device=dev)
    if rp:
        s0 = int(L.VOLC) if slot0 is None else int(slot0)
        wp.launch(
            kg.gather_collision_rows,
            dim=rp,
            device=dev,
            inputs=[s0, A, wp.array(col_rows, dtype=wp.int32, device=dev), cd.A, cd.b, cd.n_rows],
            outputs=[pk, pc, pn, hn, hb, nr],
        )
    err = ce.numpy()[:rc].reshape(rc, int(kpz.NE), int(kpz.NEC)) if dense else None
    return PackedRows(
        ck.numpy()[:rc],
        cc.numpy()[:rc],
        cr.numpy()[:rc],
        err,
        pk.numpy()[:rp],
        pc.numpy()[:rp],
        hn.numpy()[:rp],
        hb.numpy()[:rp],
        nr.numpy()[:rp],
    )


_FP_REL, _FP_ABS = float(kpz.FP_REL), float(kpz.FP_ABS)


class HostRows:
    """A world's rows sliced on the host: ``n`` rows, ``__call__(x) -> (values (n,), jacobian (n, n_q))``,
    constraint rows first, then collision pairs (the order of the pack). See the module docstring."""

    def __init__(self, p: PackedRows, n_q: int):
        self.n_q = int(n_q)
        self.n_con, self.n_col = int(p.con_key.shape[0]), int(p.col_key.shape[0])
        self.n = self.n_con + self.n_col
        keys = np.concatenate([np.ravel(p.con_key), np.ravel(p.col_key)])
        uk = np.unique(keys) if keys.size else np.zeros(1, np.int32)
        self.alpha = key_exponents(uk, self.n_q)  # (U, n_q)
        self._emax = int(self.alpha.max()) if self.alpha.size else 0
        ucol = np.arange(self.n_q)
        self._pw_idx = ucol[None, :] * (self._emax + 1) + self.alpha  # into the (n_q, emax + 1) power table
        self._dm_idx = ucol[None, :] * (self._emax + 1) + np.maximum(self.alpha - 1, 0)

        def dense_C(k, c, w):
            C = np.zeros((w, k.shape[0], len(uk)))
            if k.size:
                pos = np.searchsorted(uk, k.reshape(-1))
                rr = np.repeat(np.arange(k.shape[0]), k.shape[1])
                for j in range(w):
                    np.add.at(C[j], (rr, pos), c.reshape(k.shape[0], k.shape[1], w)[:, :, j].reshape(-1))
            return C

        self.C_con = dense_C(p.con_key, p.con_coef, 1)[0]  # (Rc, U)
        self.C_con_abs = np.abs(self.C_con)  # for the rounding pad's magnitude (kernels/pz.py fp_pad)
        self.rad = np.asarray(p.con_rad, float)
        self.err0 = self.err1 = None
        if p.con_err is not None and self.n_con:
            E = np.asarray(p.con_err, float)
            if E.shape[2] - 1 < self.n_q:
                raise ValueError(f"dense error blocks have {E.shape[2] - 1} k coefficients, the problem {self.n_q}")
            self.err0, self.err1 = E[:, :, 0], E[:, :, 1 : 1 + self.n_q]  # (Rc, NE), (Rc, NE, n_q)
            self.err0_mag, self.err1_abs = np.abs(self.err0).sum(axis=1), np.abs(self.err1)
        self.C_col = dense_C(p.col_key, p.col_coef, 3)  # (3, Rp, U)
        self.C_col_abs = np.abs(self.C_col).sum(axis=0)  # (Rp, U): |c(k)|'s magnitude over the 3 components
        self.hn = np.asarray(p.col_n, float)
        self.hb = np.asarray(p.col_b, float)
        q = np.arange(self.hb.shape[1]) if self.hb.ndim == 2 else np.zeros(0, int)
        self.row_on = q[None, :] < np.asarray(p.col_nr)[:, None]  # (Rp, Q)
        # largest |b| of each pair's rows (the rounding pad's part from n . c - b)
        self.b_mag = np.where(self.row_on, np.abs(self.hb), 0.0).max(axis=1) if self.hb.size else np.zeros(self.n_col)
        self.no_rows = np.asarray(p.col_nr) == 0

    def monomials(self, x: np.ndarray):
        """(mono (U,), dmono (U, n_q)): x^alpha_u and its gradient for every distinct key."""
        x = np.asarray(x, float)
        pw = np.ones((self.n_q, self._emax + 1))
        for e in range(1, self._emax + 1):
            pw[:, e] = pw[:, e - 1] * x
        f = pw.ravel()[self._pw_idx]  # (U, n_q): x_i^alpha_i
        mono = np.prod(f, axis=1)
        # prod over i != d, by exclusive prefix and suffix products (no division by x_d)
        pre = np.ones_like(f)
        suf = np.ones_like(f)
        pre[:, 1:] = np.cumprod(f[:, :-1], axis=1)
        suf[:, :-1] = np.cumprod(f[:, :0:-1], axis=1)[:, ::-1]
        dmono = self.alpha * pw.ravel()[self._dm_idx] * pre * suf
        return mono, dmono

    def __call__(self, x):
        x = np.asarray(x, float)
        mono, dmono = self.monomials(x)
        v = np.empty(self.n)
        J = np.empty((self.n, self.n_q))
        nc = self.n_con
        amono = np.abs(mono)
        if nc:
            v[:nc] = self.C_con @ mono + self.rad
            J[:nc] = self.C_con @ dmono
            mag = self.C_con_abs @ amono + self.rad
            if self.err1 is not None:
                G = self.err0 + self.err1 @ x  # (Rc, NE)
                v[:nc] += np.abs(G).sum(axis=1)
                J[:nc] += np.einsum("re,red->rd", np.sign(G), self.err1)
                mag += self.err0_mag + (self.err1_abs @ np.abs(x)).sum(axis=1)
            v[:nc] += _FP_REL * mag + _FP_ABS  # the device slicers' rounding pad (kernels/pz.py fp_pad)
        if self.n_col:
            c = self.C_col @ mono  # (3, Rp)
            dc = self.C_col @ dmono  # (3, Rp, n_q)
            e = np.einsum("rqc,cr->rq", self.hn, c) - self.hb
            e = np.where(self.row_on, e, -np.inf)
            ib = np.argmax(e, axis=1)
            rr = np.arange(self.n_col)
            best = e[rr, ib]
            nb = self.hn[rr, ib]  # (Rp, 3)
            vc = -best + _FP_REL * (self.C_col_abs @ amono + self.b_mag) + _FP_ABS
            Jc = -np.einsum("rc,crd->rd", nb, dc)
            vc[self.no_rows] = H_NONE
            Jc[self.no_rows] = 0.0
            v[nc:] = vc
            J[nc:] = Jc
        return v, J
