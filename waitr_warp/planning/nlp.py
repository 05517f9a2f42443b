"""The NLP of one planning iteration and its IPOPT solve, shared by every planner and the solve pool.

:class:`NLP` is the cyipopt problem (an affine cost in k, the sliced constraint rows); :func:`solve_nlp` runs
IPOPT on it (or the closed-form minimiser when no row can bind); :class:`PlanResult` is what an iteration
returns. ``planning/planner.py`` (Planner), ``planning/solve_pool.py`` (worker processes)
and ``armtd/planner.py`` build on them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cyipopt
import numpy as np

from waitr_warp.api_checks import HESSIAN_MODES
from waitr_warp.options import PLANNER

#: IPOPT ApplicationReturnStatus values of a solve cut off by a time limit (CPU time, wall time)
IPOPT_TIME_LIMIT = (-4, -5)


@dataclass
class PlanResult:
    """Outcome of one planning iteration.

    Attributes:
        k: (n_q,) certified trajectory parameter, or None when no plan is certified.
        status: "certified", or why not: "infeasible" (IPOPT found nothing that passes the re-check),
            "timeout" (over the time budget: the reachable sets took it all, IPOPT was stopped at its
            wall-time limit, or the re-check ended after it; the reason names the time limit),
            "solver_error" (IPOPT raised), "capacity" (a fixed PZ or collision capacity was exceeded:
            the sets are not trusted, nothing is certified; see :meth:`Planner.arena_faults`).
        reason: human-readable detail (the worst violated constraint on rejection).
        times: seconds per stage: reach (sets + constraint build), collision (build), ipopt (solve,
            callbacks included), callbacks, recheck, total.
        n_active: constraint rows the optimizer saw (after screening); n_rows: all rows.
        ipopt_status: IPOPT's own status message; cost: final cost.
    """

    k: np.ndarray | None
    status: str
    reason: str = ""
    times: dict = field(default_factory=dict)
    n_active: int = 0
    n_rows: int = 0
    ipopt_status: str = ""
    cost: float = float("nan")
    iterations: int = 0

    @property
    def ok(self) -> bool:
        return self.k is not None


class NLP:
    """The planning iteration's cyipopt problem (Planner, the solve pool, ARMTD): cost ||q_d(t_p; k)
    - wp||^2 + end_weight ||q_end(k) - wp||^2, sup h(k) <= 0.

    WAITR's cost is the first term. Alone it lets a plan pass the waypoint at t_p at speed and come
    to rest beyond it, and near the goal successive plans then overshoot back and forth; the second
    term (q_end = q0 + k_scale k, where the plan rests) damps that. Both are affine in k.
    """

    def __init__(
        self,
        q_tp0: np.ndarray,
        dq_dk: np.ndarray,
        waypoint: np.ndarray,
        con_slicer,
        col_slicer,
        q_end0: np.ndarray | None = None,
        dq_end_dk: np.ndarray | None = None,
        end_weight: float = 0.0,
    ):
        self.q0, self.g, self.wp = q_tp0, dq_dk, waypoint
        self.e0 = q_tp0 if q_end0 is None else q_end0
        self.ge = np.zeros_like(dq_dk) if dq_end_dk is None else dq_end_dk
        self.we = float(end_weight)
        self.con, self.col = con_slicer, col_slicer
        self._x = None
        self.t_callbacks = 0.0
        self.n_eval = 0

    def _eval(self, x):
        if self._x is not None and np.array_equal(x, self._x):
            return
        t0 = time.perf_counter()
        parts_v, parts_j = [], []
        if self.con is not None and self.con.n:
            v, j = self.con(x)
            parts_v.append(v)
            parts_j.append(j)
        if self.col is not None and self.col.n:
            v, j = self.col(x)
            parts_v.append(v)
            parts_j.append(j)
        self._v = np.concatenate(parts_v) if parts_v else np.zeros(0)
        self._j = np.concatenate(parts_j) if parts_j else np.zeros((0, x.shape[0]))
        self._x = np.array(x, copy=True)
        self.t_callbacks += time.perf_counter() - t0
        self.n_eval += 1

    def objective(self, x):
        r = self.q0 + self.g * x - self.wp
        re = self.e0 + self.ge * x - self.wp
        return float(r @ r + self.we * (re @ re))

    def gradient(self, x):
        return 2.0 * self.g * (self.q0 + self.g * x - self.wp) + 2.0 * self.we * self.ge * (self.e0 + self.ge * x - self.wp)

    def hessianstructure(self):
        """Lower-triangle sparsity of IPOPT's Hessian of the Lagrangian: the diagonal (n,), (n,)."""
        n = self.g.shape[0]
        return np.arange(n), np.arange(n)

    def hessian(self, x, lagrange, obj_factor):
        """The cost's Hessian (constant, diagonal: 2 (g^2 + end_weight ge^2)) times obj_factor; the
        constraints' curvature is left out (a Gauss-Newton-like step for these near-linear rows; only
        the step direction depends on it, never what is accepted: the re-check judges). Used with
        ``hessian="cost"``; the 1e-9 keeps it positive definite when a joint has no cost."""
        return obj_factor * 2.0 * (self.g**2 + self.we * self.ge**2) + 1e-9

    def constraints(self, x):
        self._eval(x)
        return self._v

    def jacobian(self, x):
        self._eval(x)
        return self._j.ravel()


IPOPT_OPTIONS = (
    ("print_level", 0),
    ("sb", "yes"),
    ("tol", 1e-5),
    ("constr_viol_tol", 1e-7),
    ("max_iter", 100),
    ("mu_strategy", "adaptive"),
)
#: IPOPT's hessian_approximation per planner ``hessian`` setting: "cost" (exact mode fed the cost's
#: Hessian, :meth:`NLP.hessian`; 1.5-2x less IPOPT time than L-BFGS, whose low-rank KKT solves dominate
#: at these sizes: docs/trial_speed.md) or "lbfgs" (limited-memory, the earlier default)
HESSIANS = {"cost": "exact", "lbfgs": "limited-memory"}
assert tuple(HESSIANS) == HESSIAN_MODES  # one list of the settings (api_checks checks TrialConfig by it)


def check_hessian(hessian: str) -> str:
    """``hessian`` if it is a :data:`HESSIANS` key, else a ValueError naming the choices."""
    if hessian not in HESSIANS:
        raise ValueError(f"unknown IPOPT Hessian mode {hessian!r} (one of {', '.join(HESSIANS)})")
    return hessian


def solve_nlp(
    nlp: NLP, res: PlanResult, n: int, n_con: int, k_init, remaining: float, margin: float, hessian: str = PLANNER.hessian
):
    """IPOPT on ``nlp`` from k_init (or 0), or the closed-form minimiser when nothing can bind; fills
    res.ipopt_status / cost / status / reason and returns x (None on a solver error). ``hessian``:
    a :data:`HESSIANS` key."""
    x0 = np.zeros(n) if k_init is None else np.clip(np.asarray(k_init, float), -1, 1)
    if n_con:
        prob = cyipopt.Problem(
            n=n, m=n_con, problem_obj=nlp, lb=-np.ones(n), ub=np.ones(n), cl=np.full(n_con, -1e20), cu=np.full(n_con, -margin)
        )
        for key, val in IPOPT_OPTIONS + (
            ("hessian_approximation", HESSIANS[hessian]),
            ("max_wall_time", float(max(remaining - 0.02, 0.01))),
        ):
            prob.add_option(key, val)
        try:
            x, info = prob.solve(x0)
            res.ipopt_status = info["status_msg"].decode() if isinstance(info["status_msg"], bytes) else str(info["status_msg"])
            res.cost = float(info["obj_val"])
            if int(info["status"]) in IPOPT_TIME_LIMIT:
                # cut off by the budget: its iterate is not a finished solve, and is not used
                res.ipopt_status = "Maximum wall time exceeded" if info["status"] == -5 else "Maximum CPU time exceeded"
                x, res.status = None, "timeout"
                res.reason = (
                    f"time limit: IPOPT stopped at its {max(remaining - 0.02, 0.01):.3f} s limit "
                    f"({res.ipopt_status}, IPOPT status {int(info['status'])})"
                )
        except Exception as e:  # noqa: BLE001 - solver failures must brake, not crash
            x, res.status, res.reason = None, "solver_error", str(e)
        return x
    # nothing can bind: the unconstrained minimiser (separable per joint), clipped to the box
    wpt, q0, g, ge, we = nlp.wp, nlp.e0, nlp.g, nlp.ge, nlp.we
    num = g * (wpt - nlp.q0) + we * ge * (wpt - q0)
    den = g**2 + we * ge**2
    x = np.clip(np.divide(num, den, out=np.zeros(n), where=den > 0), -1, 1)
    res.ipopt_status = "no active constraints"
    res.cost = nlp.objective(x)
    return x
