"""The NoT quadratic program (paper eq. 7), solved by OSQP with fixed sparsity and per-step values.

Variables z (82,) in this order (``NotQP.slices``):

=======  ====  ==========================================================  =======
name     size  meaning                                                     unit
=======  ====  ==========================================================  =======
xd       6     task twist after the step (v, w), world axes                m/s, rad/s
xdd      6     task acceleration                                           m/s^2, rad/s^2
F        6     task force of the integrated dynamics (6)                   N, N m
lam      16    pyramid coefficients Lambda (k = 4 faces x n_c = 4 corners)  N
s_dyn    6     slack of the integrated dynamics equality                   N, N m
s_grasp  12    slack of the grasp relation G^+ F_o = F_hat Lambda          N
s_lam    16    slack of Lambda >= 0                                        N
s_qd     7     slack of the joint velocity limits                          rad/s
s_q      7     slack of the joint position limits                          rad
=======  ====  ==========================================================  =======

Constraint rows (67): dynamics (6, =), grasp (12, =), Lambda (16, >= 0), xdd box (6), xd = xd0 + xdd dt
(6, =), torque tau_l <= J^T F <= tau_u (7), velocity qd_l <= J^+ xd + s_qd <= qd_u (7), position
q_l - q0 <= J^+ xd dt + s_q <= q_u - q0 (7). The torque rows have no slack (W5 of Table I has none),
so F = 0 keeps the problem feasible. Without system constraints the last 21 rows get infinite bounds.
P (the weights) is constant; A's dense blocks (M_u, the object wrench map, J^T, J^+) and the vectors
are rewritten each step through ``OSQP.update`` (warm-started from the previous solution).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from .model import NotData, NotModel

INF = 1e20  # OSQP's infinity (values above 1e30 are treated as infinite; 1e20 is plenty)


@dataclass
class QPResult:
    """One solve.

    Attributes:
        xd, xdd, F: (6,) optimal twist, acceleration, task force; lam: (16,) Lambda*; slacks: dict of arrays.
        status: OSQP status string; iterations; solve_s: OSQP's own solve time [s]; wall_s: update +
        solve wall time measured around the Python call [s].
    """

    xd: np.ndarray
    xdd: np.ndarray
    F: np.ndarray
    lam: np.ndarray
    slacks: dict
    status: str
    iterations: int
    solve_s: float
    wall_s: float


class NotQP:
    """Problem (7) for one NotModel: built once, values updated per step.

    Args:
        model: constants (limits, weights, grasp and pyramid matrices).
        system_constraints: include the joint torque / velocity / position rows (the paper's wSC).
        settings: OSQP settings overriding the defaults below.
    """

    def __init__(self, model: NotModel, system_constraints: bool = True, **settings):
        self.model = model
        self.system_constraints = system_constraints
        n, nc, k = model.n, model.n_c, model.k_faces
        sizes = [("xd", 6), ("xdd", 6), ("F", 6), ("lam", k * nc), ("s_dyn", 6), ("s_grasp", 3 * nc),
                 ("s_lam", k * nc), ("s_qd", n), ("s_q", n)]
        self.slices, o = {}, 0
        for name, s in sizes:
            self.slices[name] = slice(o, o + s)
            o += s
        self.nz = o
        rows = [("dyn", 6), ("grasp", 3 * nc), ("lam", k * nc), ("xdd", 6), ("integ", 6), ("tau", n),
                ("qd", n), ("q", n)]
        self.rows, o = {}, 0
        for name, s in rows:
            self.rows[name] = slice(o, o + s)
            o += s
        self.nrow = o
        w = model.weights
        diag = np.zeros(self.nz)
        S = self.slices
        diag[S["xd"]] = w.xd
        diag[S["xdd"]] = w.xdd
        diag[S["F"]] = w.force
        diag[S["lam"]] = w.lam
        diag[S["s_dyn"]] = w.dyn_slack
        diag[S["s_grasp"]] = w.grasp_slack
        diag[S["s_lam"]] = w.lam_slack
        diag[S["s_qd"]] = w.qd_slack
        diag[S["s_q"]] = w.q_slack
        self.w_xdd = np.asarray(w.xdd, float)
        P = sp.diags(2.0 * diag, format="csc")
        # constant part of A and the pattern of the per-step blocks
        self._A = np.zeros((self.nrow, self.nz))
        mask = np.zeros((self.nrow, self.nz), bool)
        R = self.rows
        A = self._A

        def block(r, c, value=None):
            mask[r, c] = True
            if value is not None:
                A[r, c] = value

        block(R["dyn"], S["xdd"])                      # M_u
        block(R["dyn"], S["F"], -np.eye(6))
        block(R["dyn"], S["s_dyn"], np.eye(6))
        block(R["grasp"], S["xdd"])                    # -G^+ R_b M_o
        block(R["grasp"], S["lam"], model.F_hat)
        block(R["grasp"], S["s_grasp"], np.eye(3 * nc))
        block(R["lam"], S["lam"], np.eye(k * nc))
        block(R["lam"], S["s_lam"], np.eye(k * nc))
        block(R["xdd"], S["xdd"], np.eye(6))
        block(R["integ"], S["xd"], np.eye(6))
        block(R["integ"], S["xdd"], -model.dt * np.eye(6))
        block(R["tau"], S["F"])                        # J^T
        block(R["qd"], S["xd"])                        # J^+
        block(R["qd"], S["s_qd"], np.eye(n))
        block(R["q"], S["xd"])                         # J^+ dt
        block(R["q"], S["s_q"], np.eye(n))
        self._mask_T = mask.T.copy()  # CSC data order = column-major over the pattern
        pattern = sp.csc_matrix(mask.astype(float))
        pattern.sort_indices()
        self._indices, self._indptr = pattern.indices, pattern.indptr
        self.l = np.zeros(self.nrow)
        self.u = np.zeros(self.nrow)
        self.l[R["lam"]], self.u[R["lam"]] = 0.0, INF
        xl = np.asarray(model.xdd_limit, float)
        self.l[R["xdd"]], self.u[R["xdd"]] = -xl, xl
        self.q = np.zeros(self.nz)
        opts = dict(verbose=False, warm_starting=True, polishing=False, eps_abs=1e-4, eps_rel=1e-4,
                    max_iter=200, check_termination=10, adaptive_rho=True)
        opts.update(settings)
        self.solver = osqp.OSQP()
        self.solver.setup(P, self.q, self._csc(), self.l, self.u, **opts)
        self.wall_times: list = []

    def _csc(self) -> sp.csc_matrix:
        return sp.csc_matrix((self._A.T[self._mask_T], self._indices, self._indptr), shape=(self.nrow, self.nz))

    def _fill(self, d: NotData, xdd_c, xd0, q0):
        m, R, S, A = self.model, self.rows, self.slices, self._A
        A[R["dyn"], S["xdd"]] = d.Mu
        A[R["grasp"], S["xdd"]] = -m.G_pinv @ d.Rb @ d.Mo
        A[R["tau"], S["F"]] = d.J.T
        Jp = np.linalg.pinv(d.J)
        A[R["qd"], S["xd"]] = Jp
        A[R["q"], S["xd"]] = Jp * m.dt
        self.l[R["dyn"]] = self.u[R["dyn"]] = -d.bu
        self.l[R["grasp"]] = self.u[R["grasp"]] = m.G_pinv @ d.Rb @ d.bo
        self.l[R["integ"]] = self.u[R["integ"]] = xd0
        if self.system_constraints:
            self.l[R["tau"]], self.u[R["tau"]] = -m.tau_limit, m.tau_limit
            self.l[R["qd"]], self.u[R["qd"]] = -m.qd_limit, m.qd_limit
            self.l[R["q"]], self.u[R["q"]] = m.q_lower - q0, m.q_upper - q0
        else:
            for r in ("tau", "qd", "q"):
                self.l[R[r]], self.u[R[r]] = -INF, INF
        self.q[S["xdd"]] = -2.0 * self.w_xdd * xdd_c

    def solve(self, d: NotData, xdd_c, xd0, q0) -> QPResult:
        """Solve (7) at the state in ``d`` for commanded acceleration xdd_c (6,), current twist xd0 (6,)
        and joint positions q0 (n,) [rad]."""
        t0 = time.perf_counter()
        self._fill(d, np.asarray(xdd_c, float), np.asarray(xd0, float), np.asarray(q0, float))
        self.solver.update(q=self.q, l=self.l, u=self.u, Ax=self._A.T[self._mask_T])
        res = self.solver.solve(raise_error=False)
        wall = time.perf_counter() - t0
        self.wall_times.append(wall)
        x = res.x
        S = self.slices
        if x is None or not np.all(np.isfinite(x)):
            raise RuntimeError(f"OSQP returned no solution ({res.info.status})")
        return QPResult(xd=x[S["xd"]].copy(), xdd=x[S["xdd"]].copy(), F=x[S["F"]].copy(), lam=x[S["lam"]].copy(),
                        slacks={k: x[S[k]].copy() for k in ("s_dyn", "s_grasp", "s_lam", "s_qd", "s_q")},
                        status=str(res.info.status), iterations=int(res.info.iter),
                        solve_s=float(res.info.solve_time), wall_s=wall)

    def matrices(self, d: NotData, xdd_c, xd0, q0):
        """(A (nrow, nz) dense, l, u) of the problem at this state, for checks."""
        self._fill(d, np.asarray(xdd_c, float), np.asarray(xd0, float), np.asarray(q0, float))
        return self._A.copy(), self.l.copy(), self.u.copy()
