"""One WAITR planning iteration (Alg. 2): reachable sets, screening, IPOPT, independent re-check.

Everything set-valued is computed once per iteration over the whole box K; IPOPT then only slices:
each callback evaluates all constraints and their Jacobian at k in two launches (contact/torque/
joint rows and collision rows), cached per k so ``constraints`` and ``jacobian`` at the same k cost
one evaluation. The returned k is accepted only if it passes an independent re-check of *every*
row (screened ones included) at k, whatever IPOPT's status says.

``contact=False`` gives the ARMOUR baseline: the same planner without the separation, slip and
tip constraints.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cyipopt
import numpy as np

from . import collision as col
from . import reach as R
from .errors import CapacityError
from .kernels import layout as L
from .reference.reach import desired_state

CONTACT_ROWS = (0, 1, 2)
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
            the sets are not trusted, nothing is certified; see :meth:`WaitrPlanner.arena_faults`).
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


class _NLP:
    """cyipopt problem: cost ||q_d(t_p; k) - wp||^2 + end_weight ||q_end(k) - wp||^2, sup h(k) <= 0.

    WAITR's cost is the first term. Alone it lets a plan pass the waypoint at t_p at speed and come
    to rest beyond it, and near the goal successive plans then overshoot back and forth; the second
    term (q_end = q0 + kr k, where the plan rests) damps that. Both are affine in k.
    """

    def __init__(self, q_tp0: np.ndarray, dq_dk: np.ndarray, waypoint: np.ndarray, con_slicer, col_slicer,
                 q_end0: np.ndarray | None = None, dq_end_dk: np.ndarray | None = None, end_weight: float = 0.0):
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

    def constraints(self, x):
        self._eval(x)
        return self._v

    def jacobian(self, x):
        self._eval(x)
        return self._j.ravel()


class WaitrPlanner:
    """WAITR (or ARMOUR with ``contact=False``) planner for one world.

    Args:
        world: a :class:`waitr_warp.scenario.World` (robot, object, [Delta], obstacles, settings).
        device: Warp device for the reachable sets. nmono: PZ term budget.
        time_limit: wall-time budget per iteration [s] (default the world's t_plan).
        margin: constraint back-off; IPOPT is asked for h <= -margin, the re-check needs h <= 0.
    """

    def __init__(self, world, device: str = "cpu", contact: bool = True, nmono: int = 8,
                 time_limit: float | None = None, margin: float = 1e-6, V_M: float | None = None,
                 end_weight: float = 1.0):
        self.end_weight = end_weight
        self.world = world
        ps, cs = world.planner, world.controller
        self.contact = contact
        self.m = R.make_model(world.arm, k_range=np.asarray(ps.k_range), t_f=ps.t_final,
                              V_M=cs.V_M if V_M is None else V_M, sigma_m=cs.sigma_m, K_r=cs.K_r,
                              intervals=world.intervals, alpha=cs.alpha, sigma_M=cs.sigma_M, device=device)
        self.d = R.make_data(self.m, n_t=ps.n_intervals, nmono=nmono)
        self.cd = col.make_collision_data(self.m, self.d, world.obstacles)
        self.t_plan, self.t_final = ps.t_plan, ps.t_final
        self.time_limit = ps.t_plan if time_limit is None else time_limit
        self.margin = margin
        n_t = ps.n_intervals
        rows = np.arange(n_t * L.NCON, dtype=np.int32)
        if not contact:
            rows = rows[~np.isin(rows % L.NCON, CONTACT_ROWS)]
        self.all_con_rows = rows
        self.all_col_rows = col.all_rows(self.cd)
        self.recheck_con = R.ConstraintSlicer(self.m, self.d, self.all_con_rows)
        self.recheck_col = col.CollisionSlicer(self.m, self.d, self.cd, self.all_col_rows)

    def warmup(self, q0):
        """Load (compile on a cache miss) every kernel once, outside any time budget."""
        R.reach_all(self.m, self.d, q0)
        col.build(self.m, self.d, self.cd, check=False)  # capacities are checked by plan()
        self.recheck(np.zeros(self.m.n_q))
        R.ConstraintSlicer(self.m, self.d, self.all_con_rows[:1])(np.zeros(self.m.n_q))

    def plan_position(self, q0, qd0, qdd0):
        """q_d(t_p; k) = q_tp0 + dq_dk * k (affine in k): returns (q_tp0, dq_dk) (n_q,) each."""
        kr = self.m.kr_np
        q_tp0 = desired_state(q0, qd0, qdd0, kr, np.zeros_like(kr), self.t_plan, self.t_final)[0]
        q_tp1 = desired_state(q0, qd0, qdd0, kr, np.ones_like(kr), self.t_plan, self.t_final)[0]
        return q_tp0, q_tp1 - q_tp0

    def recheck(self, k) -> tuple[bool, str]:
        """Independent check of every constraint row at k (no screening, no solver state)."""
        if not np.all(np.isfinite(k)):
            return False, f"non-finite k {np.asarray(k).tolist()}"
        v, _ = self.recheck_con(k)
        bad = ""
        ok = True
        if v.size and not v.max() <= 0.0:  # NaN rows fail too
            i = int(np.argmax(v))
            row = int(self.all_con_rows[i])
            ok = False
            bad = f"{R.CONSTRAINT_NAMES[row % L.NCON]} = {v[i]:.3g} in interval {row // L.NCON}"
        if self.recheck_col.n:
            vc, _ = self.recheck_col(k)
            if vc.size and not vc.max() <= 0.0:
                i = int(np.argmax(vc))
                t, vol, o = self.cd.unflatten(np.array([self.all_col_rows[i]]))
                ok = False
                bad = (bad + "; " if bad else "") + (
                    f"collision of {self.m.vol_names[int(vol[0])]} with obstacle {int(o[0])} in interval "
                    f"{int(t[0])} (h = {vc[i]:.3g})")
        return ok, bad

    def arena_faults(self) -> str:
        """Why the arena's sets of the last ``reach_all`` cannot be trusted ("" when they can).

        Exponent overflows and truncations move terms to the radius (sound, counted in the flags);
        a scratch overflow means a product did not fit its buffer, which the capacities rule out:
        its result is not relied on.
        """
        flags = self.d.arena.flags.numpy()
        n = int(np.count_nonzero(flags[:, 1]))
        if n:
            return (f"PZ scratch overflow in {n} of {flags.shape[0]} intervals ({int(flags[:, 1].sum())} products; "
                    f"nmono {self.d.nmono}): arena capacity exceeded")
        return ""

    def plan(self, q0, qd0, qdd0, waypoint, k_init=None) -> PlanResult:
        """One iteration from the initial desired state (q0, qd0, qdd0) towards ``waypoint``.

        Never raises for a capacity overflow: it returns status "capacity" with the reason, no k.
        """
        t_start = time.perf_counter()
        try:
            return self._plan(q0, qd0, qdd0, waypoint, k_init, t_start)
        except CapacityError as e:
            return PlanResult(k=None, status="capacity", reason=f"{type(e).__name__}: {e}",
                              times={"total": time.perf_counter() - t_start},
                              n_rows=len(self.all_con_rows) + len(self.all_col_rows))

    def _plan(self, q0, qd0, qdd0, waypoint, k_init, t_start) -> PlanResult:
        times = {}
        R.reach_all(self.m, self.d, q0, qd0, qdd0)
        why = self.arena_faults()
        if why:
            raise CapacityError(why)
        t1 = time.perf_counter()
        times["reach"] = t1 - t_start
        col.build(self.m, self.d, self.cd)
        t2 = time.perf_counter()
        times["collision"] = t2 - t1
        con_rows = R.screen(self.d)
        if not self.contact:
            con_rows = con_rows[~np.isin(con_rows % L.NCON, CONTACT_ROWS)]
        col_rows = col.active_rows(self.cd)
        con_sl = R.ConstraintSlicer(self.m, self.d, con_rows)
        col_sl = col.CollisionSlicer(self.m, self.d, self.cd, col_rows)
        q_tp0, dq_dk = self.plan_position(q0, qd0, qdd0)
        nlp = _NLP(q_tp0, dq_dk, np.asarray(waypoint, float), con_sl, col_sl, q_end0=np.asarray(q0, float),
                   dq_end_dk=self.m.kr_np, end_weight=self.end_weight)
        n_con = len(con_rows) + len(col_rows)
        n = self.m.n_q
        res = PlanResult(k=None, status="infeasible", n_active=n_con,
                         n_rows=len(self.all_con_rows) + len(self.all_col_rows))
        x0 = np.zeros(n) if k_init is None else np.clip(np.asarray(k_init, float), -1, 1)
        remaining = self.time_limit - (time.perf_counter() - t_start)
        if remaining <= 0.01:
            res.status, res.reason = "timeout", (f"time limit: the reachable sets took "
                                                 f"{self.time_limit - remaining:.3f} s of {self.time_limit:.3f} s")
            times["total"] = time.perf_counter() - t_start
            res.times = times
            return res
        t3 = time.perf_counter()
        if n_con:
            prob = cyipopt.Problem(n=n, m=n_con, problem_obj=nlp, lb=-np.ones(n), ub=np.ones(n),
                                   cl=np.full(n_con, -1e20), cu=np.full(n_con, -self.margin))
            for key, val in (("print_level", 0), ("sb", "yes"), ("hessian_approximation", "limited-memory"),
                             ("tol", 1e-5), ("constr_viol_tol", 1e-7), ("max_iter", 100),
                             ("max_wall_time", float(max(remaining - 0.02, 0.01))), ("mu_strategy", "adaptive")):
                prob.add_option(key, val)
            try:
                x, info = prob.solve(x0)
                res.ipopt_status = info["status_msg"].decode() if isinstance(info["status_msg"], bytes) else str(info["status_msg"])
                res.cost = float(info["obj_val"])
                if int(info["status"]) in IPOPT_TIME_LIMIT:
                    # cut off by the budget: its iterate is not a finished solve, and is not used
                    res.ipopt_status = "Maximum wall time exceeded" if info["status"] == -5 else "Maximum CPU time exceeded"
                    x, res.status = None, "timeout"
                    res.reason = (f"time limit: IPOPT stopped at its {max(remaining - 0.02, 0.01):.3f} s limit "
                                  f"({res.ipopt_status}, IPOPT status {int(info['status'])})")
            except Exception as e:  # noqa: BLE001 - solver failures must brake, not crash
                x, res.status, res.reason = None, "solver_error", str(e)
        else:
            # nothing can bind: the unconstrained minimiser (separable per joint), clipped to the box
            wpt = np.asarray(waypoint, float)
            num = dq_dk * (wpt - q_tp0) + self.end_weight * self.m.kr_np * (wpt - np.asarray(q0, float))
            den = dq_dk ** 2 + self.end_weight * self.m.kr_np ** 2
            x = np.clip(np.divide(num, den, out=np.zeros(n), where=den > 0), -1, 1)
            res.ipopt_status = "no active constraints"
            res.cost = nlp.objective(x)
        t4 = time.perf_counter()
        times["ipopt"] = t4 - t3
        times["callbacks"] = nlp.t_callbacks
        res.iterations = nlp.n_eval
        if x is not None:
            ok, why = self.recheck(np.clip(x, -1, 1))
            times["recheck"] = time.perf_counter() - t4
            total = time.perf_counter() - t_start
            if ok and total <= self.time_limit:
                res.k, res.status = np.clip(x, -1, 1), "certified"
            elif ok:
                res.status, res.reason = "timeout", f"time limit: certified after {total:.3f} s > {self.time_limit:.3f} s"
            else:
                res.reason = why
        times["total"] = time.perf_counter() - t_start
        res.times = times
        return res
