"""One WAITR planning iteration (Alg. 2) over a batch of worlds: reachable sets, screening, IPOPT,
independent re-check. One world is nworld = 1.

Everything set-valued is computed once per iteration over the whole box K, for every world in one
launch per stage; IPOPT then only slices: each callback evaluates its world's constraints and their
Jacobian at k in two launches (contact/torque/joint rows and collision rows), cached per k so
``constraints`` and ``jacobian`` at the same k cost one evaluation. A returned k is accepted only if
it passes an independent re-check of *every* row of its world (screened ones included) at k,
whatever IPOPT's status says.

``PlannerOptions(contact=False)`` gives the ARMOUR baseline: the same planner without the
separation, slip and tip constraints.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from waitr_warp import api_checks as AC
from waitr_warp.errors import CapacityError, reject_removed
from waitr_warp.kernels import layout as L
from waitr_warp.kernels import rows as ROWS
from waitr_warp.options import PLANNER, PlannerOptions
from waitr_warp.planning.nlp import NLP, PlanResult, solve_nlp
from waitr_warp.planning.plan import desired_state
from waitr_warp.reachability import collision as col
from waitr_warp.reachability import reach as R

CONTACT_ROWS = ROWS.CONTACT_ROWS


def planned_rows(rows: np.ndarray, contact: bool) -> np.ndarray:
    """The flattened constraint rows (``(w * n_t + t) * NCON + c``) a planner plans with: all of
    ``rows`` for WAITR (``contact``), without the contact rows (separation, slip, tip) for ARMOUR."""
    return rows if contact else rows[~np.isin(rows % L.NCON, CONTACT_ROWS)]


def _arena_faults(d) -> str:
    flags = d.arena.flags.numpy()
    n = int(np.count_nonzero(flags[:, 1]))
    if n:
        return (
            f"PZ scratch overflow in {n} of {flags.shape[0]} intervals ({int(flags[:, 1].sum())} products; "
            f"nmono {d.nmono}): arena capacity exceeded"
        )
    return ""


def _verdict(m, cd, v, con_rows, vc, col_rows, n_t) -> tuple[bool, str]:
    """(ok, worst violation) of re-check values v (constraint rows ``con_rows``) and vc (pairs ``col_rows``)."""
    bad = ""
    ok = True
    if v.size and not v.max() <= 0.0:  # NaN rows fail too
        i = int(np.argmax(v))
        row = int(con_rows[i])
        ok = False
        bad = f"{R.CONSTRAINT_NAMES[row % L.NCON]} = {v[i]:.3g} in interval {(row // L.NCON) % n_t}"
    if vc.size and not vc.max() <= 0.0:
        i = int(np.argmax(vc))
        t, vol, o = cd.unflatten(np.array([col_rows[i]]))
        ok = False
        bad = (bad + "; " if bad else "") + (
            f"collision of {m.vol_names[int(vol[0])]} with obstacle {int(o[0])} in interval {int(t[0])} (h = {vc[i]:.3g})"
        )
    return ok, bad


def _accept(res: PlanResult, x, ok: bool, why: str, total: float, time_limit: float):
    if ok and total <= time_limit:
        res.k, res.status = np.clip(x, -1, 1), "certified"
    elif ok:
        res.status, res.reason = "timeout", f"time limit: certified after {total:.3f} s > {time_limit:.3f} s"
    else:
        res.reason = why


# ------------------------------------------------------------------------------------------------
# the batch: what its worlds share, the lockstep solves, the planner


def arm_signature(arm) -> tuple:
    """Bytes of what the shared ReachModel takes from an arm (kinematics, volumes, limits, object, gravity)."""
    return tuple(
        np.round(np.ravel(np.asarray(a, float)), 15).tobytes()
        for a in (
            arm.joint_R,
            arm.joint_p,
            arm.torque_limit,
            arm.velocity_limit,
            arm.armature,
            arm.lower,
            arm.upper,
            arm.T_link_tray,
            *arm.object_box_in_link(),
            *arm.gripper_box_in_link(),
            arm.tray.center,
            arm.tray.size,
            [arm.obj.mu, arm.obj.contact_radius, arm.robot.gravity],
        )
    )


class _Lockstep:
    """Per-world IPOPT runs in lockstep: each callback posts its world's k and waits; when every live
    world has posted, one launch per slicer evaluates all their rows and one copy brings the values
    and Jacobians to the host (cyipopt holds the GIL inside IPOPT, so threads give no parallel
    solves, but the slicing of all worlds shares launches and copies)."""

    def __init__(self, nworld: int, n_q: int, slicers: list, segments: list):
        self.cv = threading.Condition()
        self.live = set(range(nworld))
        self.pending: dict = {}
        self.results: dict = {}
        self.X = np.zeros((nworld, n_q))
        self.slicers, self.segments = slicers, segments  # segments[i][w] = (start, stop) in slicer i
        self.rounds = 0

    def _launch(self):
        if not self.pending or len(self.pending) < len(self.live):
            return
        for w, x in self.pending.items():
            self.X[w] = x
        outs = [sl(self.X) if sl.n else (np.zeros(0), np.zeros((0, self.X.shape[1]))) for sl in self.slicers]
        for w in self.pending:
            v = [o[0][seg[w][0] : seg[w][1]] for o, seg in zip(outs, self.segments)]
            j = [o[1][seg[w][0] : seg[w][1]] for o, seg in zip(outs, self.segments)]
            self.results[w] = (np.concatenate(v), np.concatenate(j))
        self.pending.clear()
        self.rounds += 1
        self.cv.notify_all()

    def request(self, w: int, x: np.ndarray):
        with self.cv:
            self.pending[w] = np.array(x, float)
            self._launch()
            while w not in self.results:
                self.cv.wait()
            return self.results.pop(w)

    def finish(self, w: int):
        with self.cv:
            self.live.discard(w)
            self._launch()


class _WorldRows:
    """The slicer face NLP expects (``n`` and ``__call__(x)``) for one world of a :class:`_Lockstep`."""

    def __init__(self, ls: _Lockstep, w: int, n: int):
        self.ls, self.w, self.n = ls, w, n

    def __call__(self, x):
        return self.ls.request(self.w, x)


class Planner:
    """WAITR (or ARMOUR with ``options.contact`` False) planning iterations of a batch of worlds.

    Every world's reachable sets, constraint rows, collision rows and screening come from one launch
    per stage (``nworld`` leading axis, see :mod:`waitr_warp.reachability.reach`). The NLPs run per
    world with IPOPT: one live world slices its rows itself; several run in threads in lockstep (each
    callback round slices every live world's rows at its own k in one launch for the contact /
    torque / joint rows and one for the collision rows, one copy back each), or, with ``pool``, in
    worker processes. Every returned k is re-checked independently against all of its world's rows
    (screened ones included) in one batched launch.

    Args:
        worlds: a sequence of :class:`waitr_warp.scenes.scenario.World` (nworld >= 1; one world:
            ``[world]``). They may differ in start state, waypoint, obstacles (padded to the largest
            count), inertial intervals [Delta] and trajectory box k_range; they must share the arm
            (kinematics, tray, object), the controller settings and t_plan / t_final / n_intervals
            (the model's constants).
        options: the resolved :class:`~waitr_warp.options.PlannerOptions` (nmono, error layer, IPOPT
            Hessian, V_M override, time limit, margin, end weight, contact); ``time_limit`` (None: the
            worlds' t_plan) bounds the whole batch's iteration: a plan certified after it is a timeout.
        device: Warp device of the reachable sets.
        max_obstacles: obstacle slots per world (None: the most any world has).
        pool: a :class:`~waitr_warp.planning.solve_pool.SolvePool`: with more than one live world the
            NLPs run in its worker processes, in parallel, on the screened rows gathered to the host in
            one launch and one copy per array (``host_rows.gather_rows``) and sliced there; the device
            re-check judges every returned k as before. Values then agree with the device slicers to
            rounding, not bitwise, so a solve may take other IPOPT steps (tests/test_solve_pool.py).

    Without a pool each world's result is the one it gets planned alone (values, Jacobians,
    screening and the accepted k; tests/test_batch_reach.py), as long as no time limit cuts a solve.
    """

    def __init__(
        self,
        worlds,
        options: PlannerOptions = PLANNER,
        device: str = "cpu",
        max_obstacles: int | None = None,
        pool=None,
        **removed,
    ):
        reject_removed("Planner", removed)
        if not isinstance(options, PlannerOptions):
            raise TypeError(f"Planner: options must be a PlannerOptions, got {type(options).__name__}")  # (checked when made)
        if not isinstance(worlds, (list, tuple)):
            raise TypeError(f"Planner: worlds must be a list of World (one world: [world]), got {type(worlds).__name__}")
        worlds = list(worlds)
        if not worlds:
            raise ValueError("Planner needs at least one world")
        w0 = worlds[0]
        ps, cs = w0.planner, w0.controller
        sig = arm_signature(w0.arm)
        for i, w in enumerate(worlds[1:], 1):
            if w.controller != cs:
                raise ValueError(f"world {i}: controller settings differ from world 0's (one model per batch)")
            if (w.planner.t_plan, w.planner.t_final, w.planner.n_intervals) != (ps.t_plan, ps.t_final, ps.n_intervals):
                raise ValueError(f"world {i}: t_plan / t_final / n_intervals differ from world 0's")
            if w.arm is not w0.arm and arm_signature(w.arm) != sig:
                raise ValueError(f"world {i}: the arm, tray or object differs from world 0's")
        self.options, self.pool = options, pool
        self.contact, self.margin, self.end_weight, self.hessian = (
            options.contact,
            options.margin,
            options.end_weight,
            options.hessian,
        )
        self.worlds = worlds
        self.nworld = nw = len(worlds)
        self.m = R.make_model(
            w0.arm,
            ps,
            cs.with_V_M(options.V_M),
            intervals=[w.intervals for w in worlds],
            k_range=np.array([np.broadcast_to(np.asarray(w.planner.k_range, float), (w0.arm.n_q,)) for w in worlds]),
            device=device,
        )
        self.d = R.make_data(self.m, n_t=ps.n_intervals, nmono=options.nmono, nworld=nw, error_layer=options.error_layer)
        obstacles = w0.obstacles if nw == 1 else [w.obstacles for w in worlds]  # (one world: its list)
        self.cd = col.make_collision_data(self.m, self.d, obstacles, max_obstacles=max_obstacles)
        self.t_plan, self.t_final = ps.t_plan, ps.t_final
        self.time_limit = ps.t_plan if options.time_limit is None else options.time_limit
        self._con_per = ps.n_intervals * L.NCON
        self.all_con_rows = planned_rows(np.arange(nw * self._con_per, dtype=np.int32), self.contact)
        self.all_col_rows = col.all_rows(self.cd)
        # the re-check's slicers: values only (its verdict never reads a Jacobian)
        self.recheck_con = R.ConstraintSlicer(self.m, self.d, self.all_con_rows, nx=nw, jacobian=False)
        self.recheck_col = col.CollisionSlicer(self.m, self.d, self.cd, self.all_col_rows, nx=nw, jacobian=False)
        self._rc_con = R.split_rows(self.all_con_rows, nw, self._con_per)
        self._rc_col = R.split_rows(self.all_col_rows, nw, self.cd.pairs_per_world)
        self.last_rounds = 0
        self.device_solver = None
        if options.solver == "device":
            from waitr_warp.planning.device_solver import DeviceSolver

            cap = len(self.all_con_rows) + len(self.all_col_rows)
            self.device_solver = DeviceSolver(nw, cap, options.margin, options.end_weight, device=device)

    def plan_position(self, w: int, q0, qd0, qdd0):
        """World w's q_d(t_p; k) = q_tp0 + dq_dk * k (affine in k): (q_tp0, dq_dk), (n_q,) each."""
        k_scale = self.m.kr_of(w)
        q_tp0 = desired_state(q0, qd0, qdd0, k_scale, np.zeros_like(k_scale), self.t_plan, self.t_final)[0]
        q_tp1 = desired_state(q0, qd0, qdd0, k_scale, np.ones_like(k_scale), self.t_plan, self.t_final)[0]
        return q_tp0, q_tp1 - q_tp0

    def recheck(self, K) -> list:
        """Independent check of every row of every world at its k (K: (nworld, n_q), or (n_q,) for
        all; no screening, no solver state): [(ok, worst violation)] per world. A non-finite k fails."""
        K = np.array(np.broadcast_to(np.asarray(K, float), (self.nworld, self.m.n_q)))
        finite = np.all(np.isfinite(K), axis=1)
        K[~finite] = 0.0
        v, _ = self.recheck_con(K)
        vc = self.recheck_col(K)[0] if self.recheck_col.n else np.zeros(0)
        out, a, b = [], 0, 0
        for w in range(self.nworld):
            rc, rl = self._rc_con[w], self._rc_col[w]
            if finite[w]:
                out.append(_verdict(self.m, self.cd, v[a : a + len(rc)], rc, vc[b : b + len(rl)], rl, self.d.n_t))
            else:
                out.append((False, f"non-finite k {np.asarray(K, float)[w].tolist()}"))
            a += len(rc)
            b += len(rl)
        return out

    def warmup(self, q0=None):
        """Load (compile on a cache miss) every kernel once, outside any time budget (q0: (n_q,) or
        (nworld, n_q); None: the worlds' starts)."""
        q0 = np.array([w.q_start for w in self.worlds]) if q0 is None else q0
        R.reach_all(self.m, self.d, q0)
        col.build(self.m, self.d, self.cd, check=False)  # capacities are checked by plan()
        self.recheck(np.zeros((self.nworld, self.m.n_q)))
        R.ConstraintSlicer(self.m, self.d, self.all_con_rows[:1])(np.zeros(self.m.n_q))
        if self.device_solver is not None:
            self.device_solver.warmup()

    def arena_faults(self) -> str:
        """Why the arena's sets of the last ``reach_all`` cannot be trusted ("" when they can).

        Exponent overflows and truncations move terms to the radius (sound, counted in the flags);
        a scratch overflow means a product did not fit its buffer, which the capacities rule out:
        its result is not relied on (every world's sets share the arena: none of them).
        """
        return _arena_faults(self.d)

    def plan(self, q0, qd0, qdd0, waypoints, k_init=None, worlds=None) -> list:
        """One iteration of every world from its initial desired state towards its waypoint: q0, qd0,
        qdd0, waypoints (nworld, n_q) (or (n_q,) for all; qd0, qdd0 None: zeros), k_init None or
        (nworld, n_q) in [-1, 1]. Returns one PlanResult per world.

        Never raises for a capacity overflow: every planned world's result is status "capacity" with
        the reason, no k. Raises InputError (a ValueError) for an argument that is not finite numbers
        of those shapes (|x| <= api_checks.Q_ABS_MAX) or a k_init outside [-1, 1].

        ``worlds``: indices of the worlds to plan (None: all). The others' rows are not screened
        into the NLP rounds, no NLP runs for them and their result is None: a study whose trials end
        keeps its batch (the sets are still computed for every world, from the inputs given) until
        rebuilding a smaller one pays (waitr_warp.trials.lockstep)."""
        t_start = time.perf_counter()
        nw, n = self.nworld, self.m.n_q
        live = list(range(nw)) if worlds is None else sorted({int(w) for w in worlds})
        if any(not 0 <= w < nw for w in live):
            raise ValueError(f"worlds {live} out of range for a batch of {nw}")
        Q0 = AC.state_rows("q0", q0, nw, n)
        QD0, QDD0 = AC.state_rows("qd0", qd0, nw, n, True), AC.state_rows("qdd0", qdd0, nw, n, True)
        WP = AC.state_rows("waypoints", waypoints, nw, n)
        k_init = None if k_init is None else AC.k_rows("k_init", k_init, (nw, n))
        self.state = (Q0, QD0, QDD0)  # the initial desired states of the sets now in the arena
        try:
            R.reach_all(self.m, self.d, Q0, QD0, QDD0)
            why = _arena_faults(self.d)
            if why:
                raise CapacityError(why)
            t1 = time.perf_counter()
            col.build(self.m, self.d, self.cd)
        except CapacityError as e:
            return self._capacity(live, f"{type(e).__name__}: {e}", t_start)
        t2 = time.perf_counter()
        con_rows = planned_rows(R.screen(self.d), self.contact)
        col_rows = col.active_rows(self.cd)
        if len(live) < nw:
            con_rows = con_rows[np.isin(con_rows // self._con_per, live)]
            col_rows = col_rows[np.isin(col_rows // self.cd.pairs_per_world, live)]
        con_w = R.split_rows(con_rows, nw, self._con_per)
        col_w = R.split_rows(col_rows, nw, self.cd.pairs_per_world)
        results = [
            PlanResult(k=None, status="infeasible", n_active=len(con_w[w]) + len(col_w[w]), n_rows=self._n_rows(w))
            for w in range(nw)
        ]
        if self.options.solver == "device":
            solve = self._solve_device
        elif self.pool is not None and len(live) > 1:
            solve = self._solve_in_pool
        else:
            solve = self._solve_on_device
        xs, n_eval, t_cb, t3 = solve(con_rows, col_rows, con_w, col_w, live, Q0, QD0, QDD0, WP, k_init, t_start, results)
        t4 = time.perf_counter()
        got = [w for w in range(nw) if xs[w] is not None]
        if got:
            K = np.zeros((nw, n))
            for w in got:
                K[w] = np.clip(xs[w], -1, 1)
            verdicts = self.recheck(K)
            total = time.perf_counter() - t_start
            for w in got:
                _accept(results[w], xs[w], *verdicts[w], total, self.time_limit)
        t5 = time.perf_counter()
        for w, r in enumerate(results):
            r.iterations = n_eval[w]
            r.times = {
                "reach": t1 - t_start,
                "collision": t2 - t1,
                "ipopt": t4 - t3,
                "solver": t4 - t3,
                "callbacks": t_cb[w],
                "recheck": t5 - t4,
                "total": t5 - t_start,
            }
        live_set = set(live)
        return results if len(live) == nw else [r if w in live_set else None for w, r in enumerate(results)]

    def _n_rows(self, w: int) -> int:
        return len(self._rc_con[w]) + len(self._rc_col[w])

    def _capacity(self, live, reason: str, t_start: float) -> list:
        """Every planned world's result when the sets cannot be trusted: status "capacity", no k."""
        total = time.perf_counter() - t_start
        return [
            PlanResult(k=None, status="capacity", reason=reason, times={"total": total}, n_rows=self._n_rows(w))
            if w in live
            else None
            for w in range(self.nworld)
        ]

    def _budget(self, t_start: float, live, results) -> float:
        """Seconds left for the solves; at most 10 ms: the live worlds time out (the reachable sets took it)."""
        remaining = self.time_limit - (time.perf_counter() - t_start)
        if remaining <= 0.01:
            why = f"time limit: the reachable sets took {self.time_limit - remaining:.3f} s of {self.time_limit:.3f} s"
            for w in live:
                results[w].status, results[w].reason = "timeout", why
        return remaining

    def nlp_inputs(self, w, Q0, QD0, QDD0, WP):
        """World w's cost data from the (nworld, n_q) initial states and waypoints: (q_tp0, dq_dk, waypoint,
        q_end0, dq_end_dk), the cost ||q_tp0 + dq_dk k - waypoint||^2 + end_weight ||q_end0 + dq_end_dk k - waypoint||^2."""
        q_tp0, dq_dk = self.plan_position(w, Q0[w], QD0[w], QDD0[w])
        return q_tp0, dq_dk, WP[w], Q0[w], self.m.kr_of(w)

    def _solve_in_pool(self, con_rows, col_rows, con_w, col_w, live, Q0, QD0, QDD0, WP, k_init, t_start, results):
        """The live worlds' NLPs in the pool's worker processes; (xs, n_eval, t_callbacks, t_solve_start)."""
        from waitr_warp.planning.host_rows import gather_rows
        from waitr_warp.planning.solve_pool import SolveTask

        nw = self.nworld
        xs, n_eval, t_cb = [None] * nw, [0] * nw, [0.0] * nw
        packed = gather_rows(self.m, self.d, self.cd, con_rows, col_rows)
        a = np.cumsum([0] + [len(c) for c in con_w])
        b = np.cumsum([0] + [len(c) for c in col_w])
        remaining = self._budget(t_start, live, results)
        t3 = time.perf_counter()
        if remaining <= 0.01:
            return xs, n_eval, t_cb, t3
        deadline = time.time() + remaining
        tasks = []
        for w in live:
            q_tp0, dq_dk, wpt, qe0, ge = self.nlp_inputs(w, Q0, QD0, QDD0, WP)
            ki = None if k_init is None else k_init[w]
            rows = packed.take(slice(a[w], a[w + 1]), slice(b[w], b[w + 1]))
            tasks.append(SolveTask(q_tp0, dq_dk, wpt, qe0, ge, self.end_weight, rows, ki, deadline, self.margin, self.hessian))
        for w, o in zip(live, self.pool.solve(tasks)):
            r = results[w]
            r.status, r.ipopt_status = o.status, o.ipopt_status
            r.reason = o.reason
            if o.cost is not None:
                r.cost = o.cost
            xs[w], n_eval[w], t_cb[w] = o.x, o.n_eval, o.t_callbacks
        self.last_rounds = max(n_eval)
        return xs, n_eval, t_cb, t3

    def _solve_on_device(self, con_rows, col_rows, con_w, col_w, live, Q0, QD0, QDD0, WP, k_init, t_start, results):
        """The live worlds' NLPs on the device slicers: one live world calls them itself, several run
        in threads in lockstep; (xs, n_eval, t_callbacks, t_solve_start)."""
        nw, n = self.nworld, self.m.n_q
        con_sl = R.ConstraintSlicer(self.m, self.d, con_rows, nx=nw)
        col_sl = col.CollisionSlicer(self.m, self.d, self.cd, col_rows, nx=nw)
        ls = None
        if len(live) != 1:
            segs = []
            for parts in (con_w, col_w):
                ends = np.cumsum([0] + [len(p) for p in parts])
                segs.append([(int(ends[w]), int(ends[w + 1])) for w in range(nw)])
            ls = _Lockstep(nw, n, [con_sl, col_sl], segs)
            ls.live = set(live)
        nlps, xs = {}, [None] * nw
        for w in live:
            q_tp0, dq_dk, wpt, qe0, ge = self.nlp_inputs(w, Q0, QD0, QDD0, WP)
            rows = (con_sl, col_sl) if ls is None else (_WorldRows(ls, w, results[w].n_active), None)
            nlps[w] = NLP(q_tp0, dq_dk, wpt, *rows, q_end0=qe0, dq_end_dk=ge, end_weight=self.end_weight)
        remaining = self._budget(t_start, live, results)
        t3 = time.perf_counter()
        if remaining > 0.01:

            def run(w):
                try:
                    ki = None if k_init is None else k_init[w]
                    xs[w] = solve_nlp(nlps[w], results[w], n, results[w].n_active, ki, remaining, self.margin, self.hessian)
                finally:
                    if ls is not None:
                        ls.finish(w)

            if ls is None:
                run(live[0])
            else:
                threads = [threading.Thread(target=run, args=(w,), daemon=True) for w in live]
                for th in threads:
                    th.start()
                for th in threads:
                    th.join()
        self.last_rounds = nlps[live[0]].n_eval if ls is None else ls.rounds
        n_eval = [nlps[w].n_eval if w in nlps else 0 for w in range(nw)]
        return xs, n_eval, [nlps[w].t_callbacks if w in nlps else 0.0 for w in range(nw)], t3

    def _solve_device(self, con_rows, col_rows, con_w, col_w, live, Q0, QD0, QDD0, WP, k_init, t_start, results):
        """The live worlds' NLPs by the batched device solver (``planning.device_solver``: no pool, no
        threads, one read of the answer); (xs, n_eval, t_callbacks, t_solve_start). A world whose final
        point misses a row is still returned: the re-check names the worst row."""
        nw = self.nworld
        con_sl = R.ConstraintSlicer(self.m, self.d, con_rows, nx=nw)
        col_sl = col.CollisionSlicer(self.m, self.d, self.cd, col_rows, nx=nw)
        xs, n_eval, t_cb = [None] * nw, [0] * nw, [0.0] * nw
        cost = {w: self.nlp_inputs(w, Q0, QD0, QDD0, WP) for w in live}
        remaining = self._budget(t_start, live, results)
        t3 = time.perf_counter()
        if remaining <= 0.01:
            return xs, n_eval, t_cb, t3
        try:
            out = self.device_solver.solve(con_sl, col_sl, con_w, col_w, live, cost, k_init, deadline=t3 + remaining - 0.02)
        except CapacityError as e:  # (sized to every row of every world: a smaller solver was swapped in)
            for w in live:
                results[w].status, results[w].reason = "capacity", f"{type(e).__name__}: {e}"
            return xs, n_eval, t_cb, t3
        for w in live:
            r = results[w]
            r.ipopt_status = out.status(w)
            r.cost = float(out.cost[w])
            n_eval[w] = int(out.iterations[w])
            if out.timed_out and not out.converged[w]:  # (a world that had converged keeps its answer)
                r.status = "timeout"
                r.reason = (
                    f"time limit: the device solver stopped at its {max(remaining - 0.02, 0.0):.3f} s limit ({r.ipopt_status})"
                )
            else:
                xs[w] = out.x[w]
        self.last_rounds = max(n_eval) if n_eval else 0
        return xs, n_eval, t_cb, t3
