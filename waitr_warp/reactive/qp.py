"""The NoT quadratic program (paper eq. 7), solved by OSQP with fixed sparsity and per-step values.

Two forms (``QP_FORMS``): :class:`NotQP`, the project's (below), and :class:`PaperQP`, eq. (7) as printed
(J^+ joint rows, torque slack, no self-motion variable; docs/not_study.md compares them).

Variables z (83,) for the 7-joint arm, in this order (``NotQP.slices``):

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
a_null   n-6   self-motion acceleration along the null-space basis of J   rad/s^2
=======  ====  ==========================================================  =======

Constraint rows (67): dynamics (6, =), grasp (12, =), Lambda (16, >= 0), xdd box (6), xd = xd0 + xdd dt
(6, =), and the system constraints on the joint motion that the torque tau = J^T F + tau_N really
produces (tau_N: the null-space posture torque, fixed before the solve):

- torque: tau_l - tau_N <= J^T F + M_w N a_null <= tau_u - tau_N (7, no slack: W5 of Table I has none;
  bounds (1 - TAU_MARGIN) of the limit);
- velocity: qd_l <= qd + h_v qdd(F, a_null) + s_qd <= qd_u (7), with
  qdd = M_w^-1 (J^T F + tau_N - h_w) + N a_null the joint acceleration of the welded arm + tray +
  object model, N (n, n-6) an orthonormal basis of the null space of J;
- position: q_l <= q + h_q (qd + h_v qdd) + s_q <= q_u (7).

a_null is not in the paper: its torque M_w N a_null moves the self-motion only (J N = 0, so the
task acceleration is unchanged) and lets the QP steer the redundant joint away from a limit the
fixed posture torque would drive it into; its small weight (``Weights.null_acc``) keeps it zero
otherwise.

Why not the paper's rows ``qd_l <= J^+ xd <= qd_u``, ``q_l <= q0 + J^+ xd dt <= q_u``: on a 7-joint arm
J^+ xd is only the minimum-norm joint velocity of the task twist; the self-motion (the null space of J,
driven by the posture task) is invisible to it, and on the iiwa it took joint 3 to 1.35x its velocity
limit with those rows active. A position row over one 1 ms step also acts far too late to stop a joint
moving at speed. The rows above bound the joint velocity the whole torque produces, h_v ahead
(``NotModel.qd_horizon``: the velocity approaches its limit with time constant h_v, never past it in the
model), and the position h_q ahead (``NotModel.q_horizon``: a braking distance), inside the limits
shrunk by ``NotModel.limit_margin`` for the model/physics mismatch. A joint already between the shrunk and
the true limit (a start or goal there) has its current value as the bound: no further out, no forced
return. The torque rows sit ``TAU_MARGIN`` inside the limit (OSQP's tolerance). Their slacks are weighted 1e6
(``Weights.qd_slack``/``q_slack``): they exist only to keep the problem feasible.
Without system constraints the last 21 rows get infinite bounds.
OSQP is set up at the first solve (its scaling from that step's A); P (the weights) is constant; A's
dense blocks (M_u, the object wrench map, J^T, h_v M_w^-1 J^T and its
h_q multiple) and the vectors are rewritten each step through ``OSQP.update`` (sparsity fixed at
set-up, warm-started from the previous solution).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from .model import NotData, NotModel

# the torque rows bound |tau| by (1 - TAU_MARGIN) of the limit: OSQP's eps_abs/eps_rel 1e-4 (and its
# 50-iteration cap) leave an active row up to ~2e-3 N m past its bound, which the monitor counts as a
# torque_limit violation (issue 14: 29.4018 N m on the Gen3 wrist at t = 0)
TAU_MARGIN = 2e-3
INF = 1e30  # OSQP_INFTY: a bound at or beyond it is no bound (1e20 would be a finite row, poorly scaled)


@dataclass
class QPResult:
    """One solve.

    Attributes:
        xd, xdd, F: (6,) optimal twist, acceleration, task force; lam: (16,) Lambda*; slacks: dict of arrays.
        tau_null: (n,) the torque M_w N a_null* of the self-motion acceleration [N m], added to J^T F.
        status: OSQP status string; iterations; solve_s: OSQP's own solve time [s]; wall_s: update +
        solve wall time measured around the Python call [s].
    """

    xd: np.ndarray
    xdd: np.ndarray
    F: np.ndarray
    lam: np.ndarray
    tau_null: np.ndarray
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

    SLACKS = ("s_dyn", "s_grasp", "s_lam", "s_qd", "s_q", "a_null")
    #: (name, size) of the variables and of the constraint rows, in order (n joints, n_c corners, k faces)
    VARIABLES = staticmethod(
        lambda n, nc, k: [
            ("xd", 6),
            ("xdd", 6),
            ("F", 6),
            ("lam", k * nc),
            ("s_dyn", 6),
            ("s_grasp", 3 * nc),
            ("s_lam", k * nc),
            ("s_qd", n),
            ("s_q", n),
            ("a_null", n - 6),
        ]
    )
    ROWS = staticmethod(
        lambda n, nc, k: [
            ("dyn", 6),
            ("grasp", 3 * nc),
            ("lam", k * nc),
            ("xdd", 6),
            ("integ", 6),
            ("tau", n),
            ("qd", n),
            ("q", n),
        ]
    )
    #: the Weights field of each variable block's diagonal cost (xdd's is about xdd - xdd_c)
    COSTS = {
        "xd": "xd",
        "xdd": "xdd",
        "F": "force",
        "lam": "lam",
        "s_dyn": "dyn_slack",
        "s_grasp": "grasp_slack",
        "s_lam": "lam_slack",
        "s_qd": "qd_slack",
        "s_q": "q_slack",
        "a_null": "null_acc",
    }

    def __init__(self, model: NotModel, system_constraints: bool = True, **settings):
        self.model = model
        self.system_constraints = system_constraints
        n, nc, k = model.n, model.n_c, model.k_faces
        self.slices, o = {}, 0
        for name, s in self.VARIABLES(n, nc, k):
            self.slices[name] = slice(o, o + s)
            o += s
        self.nz = o
        self.rows, o = {}, 0
        for name, s in self.ROWS(n, nc, k):
            self.rows[name] = slice(o, o + s)
            o += s
        self.nrow = o
        w = model.weights
        diag = np.zeros(self.nz)
        S = self.slices
        for name, field_name in self.COSTS.items():
            diag[S[name]] = getattr(w, field_name)
        self.n_null = n - 6
        self._minor_idx = np.array([[j for j in range(n) if j != i] for i in range(n)])
        self._minor_sign = (-1.0) ** np.arange(n)
        self._null_prev = None
        self.w_xdd = np.asarray(w.xdd, float)
        P = sp.diags(2.0 * diag, format="csc")
        # constant part of A and the pattern of the per-step blocks
        self._A = np.zeros((self.nrow, self.nz))
        mask = np.zeros((self.nrow, self.nz), bool)
        A = self._A

        def block(r, c, value=None):
            """A per-step dense block (value None) or a constant one (only its nonzeros enter the pattern)."""
            if value is None:
                mask[r, c] = True
            else:
                A[r, c] = value
                mask[r, c] = value != 0

        self._blocks(block)
        pattern = sp.csc_matrix(mask.astype(float))
        pattern.sort_indices()
        self._indices, self._indptr = pattern.indices, pattern.indptr
        # flat (row-major) positions in A of the CSC values, in CSC order: Ax = A.ravel()[_ax_idx]
        cols = np.repeat(np.arange(self.nz), np.diff(self._indptr))
        self._ax_idx = self._indices * self.nz + cols
        R = self.rows
        self.l = np.zeros(self.nrow)
        self.u = np.zeros(self.nrow)
        self.l[R["lam"]], self.u[R["lam"]] = 0.0, INF
        xl = np.asarray(model.xdd_limit, float)
        self.l[R["xdd"]], self.u[R["xdd"]] = -xl, xl
        if not system_constraints:
            for r in ("tau", "qd", "q"):
                self.l[R[r]], self.u[R[r]] = -INF, INF
        self.q = np.zeros(self.nz)
        # max_iter 50 and a fixed rho-adaptation interval bound the per-step time: OSQP's default
        # interval is set from measured setup time, so on a loaded core it refactors at random
        # steps; at the cap the warm-started iterate is used (tests 1 and 2: the same slip within
        # 0.5 mm and the same limits as with 200 iterations; median 20 iterations)
        opts = dict(
            verbose=False,
            warm_starting=True,
            polishing=False,
            eps_abs=1e-4,
            eps_rel=1e-4,
            max_iter=50,
            check_termination=10,
            adaptive_rho=True,
            adaptive_rho_interval=25,
        )
        opts.update(settings)
        self._P, self._opts = P, opts
        self.solver = None  # set up at the first solve, on that step's values
        self._ext = None
        self.wall_times: list = []

    def _blocks(self, block):
        """Declare A's blocks: ``block(rows, cols)`` a per-step one, ``block(rows, cols, value)`` a constant."""
        model, R, S = self.model, self.rows, self.slices
        n, nc, k = model.n, model.n_c, model.k_faces
        block(R["dyn"], S["xdd"])  # M_u
        block(R["dyn"], S["F"], -np.eye(6))
        block(R["dyn"], S["s_dyn"], np.eye(6))
        block(R["grasp"], S["xdd"])  # -G^+ R_b M_o
        block(R["grasp"], S["lam"], model.F_hat)
        block(R["grasp"], S["s_grasp"], np.eye(3 * nc))
        block(R["lam"], S["lam"], np.eye(k * nc))
        block(R["lam"], S["s_lam"], np.eye(k * nc))
        block(R["xdd"], S["xdd"], np.eye(6))
        block(R["integ"], S["xd"], np.eye(6))
        block(R["integ"], S["xdd"], -model.dt * np.eye(6))
        block(R["tau"], S["F"])  # J^T
        block(R["qd"], S["F"])  # h_v M_w^-1 J^T
        block(R["qd"], S["s_qd"], np.eye(n))
        block(R["q"], S["F"])  # h_q h_v M_w^-1 J^T
        block(R["q"], S["s_q"], np.eye(n))
        block(R["tau"], S["a_null"])  # M_w N
        block(R["qd"], S["a_null"])  # h_v N
        block(R["q"], S["a_null"])  # h_q h_v N

    def _csc(self) -> sp.csc_matrix:
        return sp.csc_matrix((self._Ax(), self._indices, self._indptr), shape=(self.nrow, self.nz))

    def _Ax(self) -> np.ndarray:
        """A's values in the fixed CSC order (the pattern set at construction)."""
        return self._A.ravel().take(self._ax_idx)

    def _fill_equalities(self, d: NotData, xd0):
        """The rows both QP forms share: dynamics, grasp relation, torque map and the integration row."""
        m, R, S, A = self.model, self.rows, self.slices, self._A
        A[R["dyn"], S["xdd"]] = d.Mu
        GRM = m.G_pinv @ d.Rb
        A[R["grasp"], S["xdd"]] = -GRM @ d.Mo
        A[R["tau"], S["F"]] = d.J.T
        self.l[R["dyn"]] = self.u[R["dyn"]] = -d.bu
        self.l[R["grasp"]] = self.u[R["grasp"]] = GRM @ d.bo
        self.l[R["integ"]] = self.u[R["integ"]] = xd0

    def _fill(self, d: NotData, xdd_c, xd0, q0, qd0, tau_null):
        self._fill_equalities(d, xd0)
        m, R, S, A = self.model, self.rows, self.slices, self._A
        if self.system_constraints:
            hv, hq = m.qd_horizon, m.q_horizon
            B = d.MwiJT * hv  # (n, 6): h_v qdd per unit F
            qd_free = qd0 + hv * (d.Mw_inv @ (tau_null - d.hw))  # h_v ahead with F = 0
            A[R["qd"], S["F"]] = B
            A[R["q"], S["F"]] = B * hq
            N = self.null_basis(d.J)
            A[R["tau"], S["a_null"]] = d.Mw @ N
            A[R["qd"], S["a_null"]] = N * hv
            A[R["q"], S["a_null"]] = N * (hv * hq)
            tl = m.tau_limit * (1.0 - TAU_MARGIN)
            self.l[R["tau"]], self.u[R["tau"]] = -tl - tau_null, tl - tau_null
            # inside the margin band (a start, waypoint or overshoot between the shrunk and the true
            # limit) the row's bound is the current value: no further out, but no demand to be back
            # inside the shrunk limit within h_v (h_q h_v): that demand (e.g. 0.04 rad in 1 ms^2-scale
            # horizons, ~40 rad/s^2) drove the hard torque rows to their bounds (issue 14)
            vl = m.qd_limit * (1.0 - m.limit_margin)
            vu, vlo = np.maximum(vl, qd0), np.minimum(-vl, qd0)
            self.l[R["qd"]], self.u[R["qd"]] = vlo - qd_free, vu - qd_free
            q_free = q0 + hq * qd_free
            qu, ql = np.maximum(m.q_upper_m, q0), np.minimum(m.q_lower_m, q0)
            self.l[R["q"]], self.u[R["q"]] = ql - q_free, qu - q_free
        self.q[S["xdd"]] = -2.0 * self.w_xdd * xdd_c

    def solve(self, d: NotData, xdd_c, xd0, q0, qd0=None, tau_null=None) -> QPResult:
        """Solve (7) at the state in ``d`` for commanded acceleration xdd_c (6,), current twist xd0 (6,),
        joint positions q0 (n,) [rad], velocities qd0 (n,) [rad/s] (default: zero) and the null-space
        torque tau_null (n,) [N m] added to J^T F (default: zero)."""
        t0 = time.perf_counter()
        self._fill(d, *self._args(xdd_c, xd0, q0, qd0, tau_null))
        # the extension object directly (osqp 1.x, pinned): OSQP.update/solve add ~25 us of Python
        # bookkeeping (bound clipping, derivative caches, a namespace of every info field) per step
        ext = self._ext
        if ext is None:
            # set-up on the first step's matrix: OSQP's Ruiz scaling is computed once, here, from
            # the values of A (a set-up on the zero per-step blocks scales them wrongly for good)
            self.solver = osqp.OSQP()
            self.solver.setup(self._P, self.q, self._csc(), self.l, self.u, **self._opts)
            ext = self._ext = self.solver._solver
        else:
            ext.update_data_vec(q=self.q, l=self.l, u=self.u)
            ext.update_data_mat(P_x=None, P_i=None, A_x=self._Ax(), A_i=None)
        ext.solve()
        info = ext.info
        x = ext.solution.x
        if x is None or not np.isfinite(x @ x):
            raise RuntimeError(f"OSQP returned no solution ({info.status})")
        x = np.array(x)  # the results below are views of this copy
        S = self.slices
        tau_sys = self._system_torque(x)
        wall = time.perf_counter() - t0
        self.wall_times.append(wall)
        return QPResult(
            xd=x[S["xd"]],
            xdd=x[S["xdd"]],
            F=x[S["F"]],
            lam=x[S["lam"]],
            tau_null=tau_sys,
            slacks={k: x[S[k]] for k in self.SLACKS},
            status=info.status,
            iterations=info.iter,
            solve_s=info.solve_time,
            wall_s=wall,
        )

    def _system_torque(self, x) -> np.ndarray:
        """(n,) the torque the solution adds to J^T F + tau_N: M_w N a_null [N m]."""
        if not self.system_constraints:
            return np.zeros(self.model.n)
        S = self.slices
        return self._A[self.rows["tau"], S["a_null"]] @ x[S["a_null"]]

    def null_basis(self, J) -> np.ndarray:
        """(n, n-6) orthonormal basis of the null space of J (6, n), its sign kept continuous from
        the previous step (so that the warm start of a_null stays meaningful). For n = 7 the
        generalised cross product of J's rows (signed 6 x 6 minors; half the time of an SVD)."""
        if self.n_null == 1:
            v = self._minor_sign * np.linalg.det(J[:, self._minor_idx].transpose(1, 0, 2))
            N = (v / np.sqrt(v @ v))[:, None]
        else:
            N = np.linalg.svd(J)[2][6:].T
        prev = self._null_prev
        if prev is not None:
            N = N * np.where(np.sum(N * prev, axis=0) < 0.0, -1.0, 1.0)
        self._null_prev = N
        return N

    def _args(self, xdd_c, xd0, q0, qd0, tau_null):
        n = self.model.n
        z = np.zeros(n)
        return (
            np.asarray(xdd_c, float),
            np.asarray(xd0, float),
            np.asarray(q0, float),
            z if qd0 is None else np.asarray(qd0, float),
            z if tau_null is None else np.asarray(tau_null, float),
        )

    def matrices(self, d: NotData, xdd_c, xd0, q0, qd0=None, tau_null=None):
        """(A (nrow, nz) dense, l, u) of the problem at this state, for checks."""
        self._fill(d, *self._args(xdd_c, xd0, q0, qd0, tau_null))
        return self._A.copy(), self.l.copy(), self.u.copy()


class PaperQP(NotQP):
    """Problem (7) as the paper prints it (issue 24 item 5): the paper-literal form beside :class:`NotQP`.

    Variables z (70,) for the 7-joint arm: xd, xdd, F (6 each), lam (16) and the paper's 36 slacks s
    (Sec. III: the integrated dynamics (6), Lambda >= 0 (4 n_c = 16), the joint torque (n) and the joint
    velocity (n) rows); no self-motion variable, no grasp or position slack. Rows (67):

    - dynamics M_u xdd - F + s_dyn = -b_u (6); grasp -G^+ R_b M_o xdd + F_hat Lambda = G^+ R_b b_o (12,
      hard: the text lists no slack for it; Table I's unit weight on one would let Lambda -> 0 and
      switch friction off); Lambda + s_lam >= 0 (16); xdd box (6); xd - dt xdd = xd0 (6);
    - torque tau_l <= J^T F + s_tau <= tau_u (7): the task torque only (the null-space posture torque
      is added after the solve, unbounded, as eq. 12 composes them);
    - velocity qd_l <= J^+ xd + s_qd <= qd_u (7) and position q_l <= q0 + J^+ xd dt <= q_u (7, hard),
      J^+ the Moore-Penrose pseudo-inverse of the task Jacobian (6, n), the limits themselves (no
      margin).

    Weights: ``Weights.tau_slack`` on s_tau, ``qd_slack`` on s_qd, ``dyn_slack``, ``lam_slack``; the
    rest as :class:`NotQP`. Without system constraints the last 21 rows get infinite bounds.
    """

    SLACKS = ("s_dyn", "s_lam", "s_tau", "s_qd")
    VARIABLES = staticmethod(
        lambda n, nc, k: [
            ("xd", 6),
            ("xdd", 6),
            ("F", 6),
            ("lam", k * nc),
            ("s_dyn", 6),
            ("s_lam", k * nc),
            ("s_tau", n),
            ("s_qd", n),
        ]
    )
    COSTS = {
        "xd": "xd",
        "xdd": "xdd",
        "F": "force",
        "lam": "lam",
        "s_dyn": "dyn_slack",
        "s_lam": "lam_slack",
        "s_tau": "tau_slack",
        "s_qd": "qd_slack",
    }

    def _blocks(self, block):
        model, R, S = self.model, self.rows, self.slices
        n, nc, k = model.n, model.n_c, model.k_faces
        block(R["dyn"], S["xdd"])  # M_u
        block(R["dyn"], S["F"], -np.eye(6))
        block(R["dyn"], S["s_dyn"], np.eye(6))
        block(R["grasp"], S["xdd"])  # -G^+ R_b M_o
        block(R["grasp"], S["lam"], model.F_hat)
        block(R["lam"], S["lam"], np.eye(k * nc))
        block(R["lam"], S["s_lam"], np.eye(k * nc))
        block(R["xdd"], S["xdd"], np.eye(6))
        block(R["integ"], S["xd"], np.eye(6))
        block(R["integ"], S["xdd"], -model.dt * np.eye(6))
        block(R["tau"], S["F"])  # J^T
        block(R["tau"], S["s_tau"], np.eye(n))
        block(R["qd"], S["xd"])  # J^+
        block(R["qd"], S["s_qd"], np.eye(n))
        block(R["q"], S["xd"])  # dt J^+

    def _fill(self, d: NotData, xdd_c, xd0, q0, qd0, tau_null):
        self._fill_equalities(d, xd0)
        m, R, S, A = self.model, self.rows, self.slices, self._A
        if self.system_constraints:
            Jp = np.linalg.pinv(d.J)
            A[R["qd"], S["xd"]] = Jp
            A[R["q"], S["xd"]] = Jp * m.dt
            self.l[R["tau"]], self.u[R["tau"]] = -m.tau_limit, m.tau_limit
            self.l[R["qd"]], self.u[R["qd"]] = -m.qd_limit, m.qd_limit
            bounded = np.isfinite(m.q_lower) & np.isfinite(m.q_upper)
            self.l[R["q"]] = np.where(bounded, m.q_lower - q0, -INF)
            self.u[R["q"]] = np.where(bounded, m.q_upper - q0, INF)
        self.q[S["xdd"]] = -2.0 * self.w_xdd * xdd_c

    def _system_torque(self, x) -> np.ndarray:
        return np.zeros(self.model.n)


class PaperGraspSlackQP(PaperQP):
    """:class:`PaperQP` with Table I's extra W5 block: a slack s_grasp (3 n_c) on the grasp relation,
    weighted ``Weights.grasp_slack`` (Table I prints 1). Variables 82, rows 67."""

    SLACKS = PaperQP.SLACKS + ("s_grasp",)
    VARIABLES = staticmethod(lambda n, nc, k: PaperQP.VARIABLES(n, nc, k) + [("s_grasp", 3 * nc)])
    COSTS = {**PaperQP.COSTS, "s_grasp": "grasp_slack"}

    def _blocks(self, block):
        super()._blocks(block)
        block(self.rows["grasp"], self.slices["s_grasp"], np.eye(3 * self.model.n_c))


#: the QP forms the NoT controller can solve: the project's (:class:`NotQP`), the paper's (:class:`PaperQP`)
#: and the paper's with Table I's grasp slack (:class:`PaperGraspSlackQP`)
QP_FORMS = {"project": NotQP, "paper": PaperQP, "paper_grasp_slack": PaperGraspSlackQP}
