"""One ARMTD planning iteration (Alg. 2 + the NLP of eq. 35) for a batch of worlds.

Per iteration: one launch per stage for all worlds (JRS, FK, volumes, self-intersection rows,
obstacle rows; :func:`waitr_warp.armtd.model.reach`), sound screening of the pairs that hold for all
of K, then IPOPT per world on x (k^a = ca + dka x) with the cost ||q(t_f; k) - q_des||^2 (affine in
x) and the constraints: obstacle pairs h <= -MARGIN, self-intersection pairs h <= -MARGIN, joint
position/speed limits (exact, :class:`~waitr_warp.armtd.trajectory.LimitRows`). IPOPT sees a working
set of the screened rows (interval-wise maxima that can come near the bound, grown after each solve by
the rows the solution comes close to; ``ArmtdPlanner(select_pad=...)``). A returned x is accepted only
after an independent re-check of *every* row (screened pairs included) at x.

Assumption (the paper's): the arm tracks the planned trajectory exactly (kinematic tracking), so the
sets carry no tracking-error term; ``waitr_warp.armtd.run`` plays the plans back in MuJoCo that way.
"""

from __future__ import annotations

import time

import cyipopt
import numpy as np

from waitr_warp.options import PLANNER
from waitr_warp.planning.nlp import IPOPT_TIME_LIMIT, NLP, PlanResult
from waitr_warp.reachability import collision as col

from . import model as M
from .trajectory import LimitRows, final_affine


class _Concat:
    """Row sources concatenated into the slicer face (``n``, ``__call__(x) -> (values, jacobian)``)."""

    def __init__(self, parts):
        self.parts = [p for p in parts if p is not None and p.n]
        self.n = sum(p.n for p in self.parts)

    def __call__(self, x):
        out = [p(x) for p in self.parts]
        if not out:
            return np.zeros(0), np.zeros((0, len(x)))
        return np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out])

    def values(self, x):
        """Values only (n,) (the sliced kernels then skip the Jacobian)."""
        out = [_values(p, x) for p in self.parts]
        return np.concatenate(out) if out else np.zeros(0)


def _values(slicer, x) -> np.ndarray:
    """Row values of a slicer at x, without the Jacobian where the slicer can skip it."""
    f = getattr(slicer, "values", None)
    return f(x) if f is not None else slicer(x)[0]


def _world_rows(rows: np.ndarray, w: int, per_world: int) -> np.ndarray:
    return rows[(rows >= w * per_world) & (rows < (w + 1) * per_world)]


class ArmtdPlanner:
    """ARMTD for ``nworld`` worlds sharing one arm and settings (obstacles differ per world).

    Args:
        obstacles: one world's boxes, or a list of lists with ``nworld`` > 1 (Obstacle objects or
            (center, size) pairs [m], robot base frame).
        arm, settings: the arm (default Fetch) and ArmtdSettings. device: Warp device.
        margin: IPOPT is asked for h <= -margin on obstacle and self pairs (the re-check needs h <= 0).
        hessian: "cost" (IPOPT's exact mode with the cost's Hessian only, constraint curvature left
            out: a Gauss-Newton-like step, fast for these near-linear constraints) or "lbfgs".
        select_pad [m]: working-set selection of the screened rows (None: IPOPT sees every screened
            row). A row enters IPOPT's working set when its linearisation at x0 can reach above
            -margin - select_pad somewhere on [-1, 1]^n; after each solve every screened row is
            evaluated at the solution and the dropped rows above -margin - select_pad are added and
            IPOPT re-solved from there (at most ``select_rounds`` rounds). Only a speed heuristic: the
            re-check still evaluates every row (screened pairs included) before a plan is accepted.
        lazy: values-only kernel launches where IPOPT asks for constraint values alone and in the
            re-check (False: every evaluation computes the Jacobian too, the earlier behaviour).
        ipopt_tol: IPOPT's ``tol`` (optimality; the constraint tolerance is fixed at 1e-8).
        acceptable: IPOPT's "acceptable" stop (:data:`ACCEPTABLE`): 4 consecutive iterates feasible to
            1e-8 with the objective's relative change below 1e-4 end the solve; the dual infeasibility
            is not required (the sliced rows are max-type, non-smooth, and IPOPT otherwise often spends
            its 60 iterations polishing a feasible point). The re-check decides acceptance as before.
        fixed_normals: IPOPT sees each obstacle row at one fixed candidate normal, the one that is
            best at the round's start point (``SlicedObstacleSlicer.fix``): a smooth function of k and
            never below the max-form row, so every point feasible for IPOPT is feasible for the max
            form; a round whose solution presses on a row that another normal would certify better
            (:meth:`_renormal`) is re-solved with the normals chosen there. False: the max form and its
            subgradient (the paper's). The re-check always uses the max form (every normal).
        fallback: when IPOPT's point fails the re-check (iteration cap, a stall on the non-smooth
            rows), the best row-feasible point IPOPT visited (lowest cost, ``_LazyNLP.best_x``) is
            re-checked and, if it passes, planned (``PlanResult.fallback`` True).
        restarts: when IPOPT ends unsolved, one more solve starts from the lowest-cost point among
            this many random points of [-1, 1]^n (a fixed sequence) and the visited ones whose
            working-set and limit rows all hold (0: no restart).
        stall_iters: stop IPOPT (status User_Requested_Stop, so the restart and the fallback follow)
            when it has visited a row-feasible point and the best such point's cost has not dropped by
            a relative 1e-4 over this many IPOPT iterations (a zig-zag on the non-smooth rows near a
            box otherwise runs to the 60-iteration cap); 0: off. A speed heuristic only: the re-check
            decides on whatever point is planned.
        stall_first: after a stall stop, re-check the best row-feasible point IPOPT visited first and
            skip the restart when it passes (IPOPT had not improved on it for ``stall_iters``
            iterations); False: the restart runs after every unsolved solve (armtd5).
        ipopt_options: extra IPOPT options {name: value}, set after the defaults (:data:`OPTIONS`).
        shortcut: before each IPOPT solve, evaluate the rows at the cost's minimiser over the box (the
            cost is separable: the clipped per-joint minimiser); when all hold (<= -margin) that point
            is the NLP's optimum and IPOPT is not run (the working-set rounds and the re-check follow
            as after a solve).
        half_spaces: :func:`waitr_warp.armtd.model.reach`'s argument (None: boxed rows of the pairs
            the axis-aligned test separates only with ``settings.sliced`` False).
        (``select_pad=None, lazy=False, ipopt_tol=1e-6, half_spaces=True, acceptable=False`` is the
        planner before
        these speed-ups,
        ``bench_armtd.py --compare`` runs both.)
    """

    def __init__(
        self,
        obstacles,
        arm=None,
        settings: M.ArmtdSettings | None = None,
        device: str = "cpu",
        nworld: int = 1,
        margin: float = col.MARGIN,
        max_obstacles: int | None = None,
        hessian: str = PLANNER.hessian,
        select_pad: float | None = 0.03,
        select_rounds: int = 4,
        lazy: bool = True,
        ipopt_tol: float = 1e-4,
        half_spaces: bool | None = None,
        acceptable: bool = True,
        fixed_normals: bool = True,
        fallback: bool = True,
        restarts: int = 32,
        stall_iters: int = 10,
        stall_first: bool = True,
        ipopt_options: dict | None = None,
        shortcut: bool = True,
    ):
        self.m = M.make_model(arm, settings, device=device)
        self.nworld = nworld
        self.d = M.make_data(self.m, obstacles, nworld=nworld, max_obstacles=max_obstacles)
        s = self.m.settings
        self.t_plan, self.t_final = s.t_plan, s.t_final
        self.time_limit = s.t_plan if s.time_limit is None else s.time_limit
        self.margin = margin
        self.hessian = hessian
        if select_pad is not None and not (np.isfinite(select_pad) and select_pad >= 0):
            raise ValueError(f"select_pad = {select_pad}: must be None or a finite number >= 0 [m]")
        self.select_pad = select_pad
        self.select_rounds = max(int(select_rounds), 1)
        self.lazy, self.ipopt_tol, self.half_spaces = bool(lazy), float(ipopt_tol), half_spaces
        self.acceptable = bool(acceptable)
        self.fixed_normals, self.fallback = bool(fixed_normals), bool(fallback)
        self.restarts = max(int(restarts), 0)
        if isinstance(stall_iters, bool) or not isinstance(stall_iters, (int, np.integer)) or stall_iters < 0:
            raise ValueError(f"stall_iters = {stall_iters!r}: must be an integer >= 0 (0: off)")
        self.stall_iters = int(stall_iters)
        self.stall_first = bool(stall_first)
        self.ipopt_options = tuple((ipopt_options or {}).items())
        self.shortcut = bool(shortcut)
        self.all_col = col.all_rows(self.d.cd)
        self.all_self = col.all_rows(self.d.sd) if len(self.m.pairs) else np.zeros(0, np.int32)
        # re-check slicers over every row of each world (fixed for the planner's life)
        self._rc = [
            self._slicers(
                _world_rows(self.all_col, w, self.d.cd.pairs_per_world),
                _world_rows(self.all_self, w, self.d.sd.pairs_per_world),
            )
            for w in range(nworld)
        ]

    def warmup(self, q0):
        """Load (compile on a cache miss) every kernel once, outside any time budget."""
        q0 = np.asarray(q0, float)
        M.reach(self.m, self.d, q0, np.zeros_like(q0), half_spaces=self.half_spaces)
        self._slicers(self.all_col[:1], self.all_self[:1])[0](np.zeros(self.m.n_q))

    def _slicers(self, col_rows, self_rows):
        m, d = self.m, self.d
        if m.settings.sliced:
            cs = M.SlicedObstacleSlicer(m, d, col_rows)
        else:
            cs = col.CollisionSlicer(m.reach, d.rd, d.cd, col_rows)
        if not len(m.pairs):
            ss = None
        elif m.settings.sliced:
            ss = M.SlicedSelfSlicer(m, d, self_rows)
        else:
            ss = col.CollisionSlicer(m.reach, d.rd, d.sd, self_rows, slot0=m.diff_slot)
        return _Concat([cs, ss]), cs, ss

    def limit_rows(self, w: int) -> LimitRows:
        m, d, s = self.m, self.d, self.m.settings
        return LimitRows(d.q0[w], d.qd0[w], d.ca[w], d.dka[w], m.q_lo, m.q_hi, m.qd_lim, s.t_plan, s.t_final)

    def ka(self, w: int, x) -> np.ndarray:
        """k^a [rad/s^2] of world w's current iteration at x."""
        return self.d.ca[w] + self.d.dka[w] * np.asarray(x, float)

    def recheck(self, w: int, x) -> tuple[bool, str]:
        """Independent check of every row of world w at x (no screening, no solver state)."""
        if not np.all(np.isfinite(x)) or np.abs(x).max() > 1.0:
            return False, f"x outside [-1, 1]: {np.asarray(x).tolist()}"
        lim = self.limit_rows(w)
        v, _ = lim(x)
        if v.max() > 0.0:
            i = int(np.argmax(v))
            return False, f"{lim.names[i]} = {v[i]:.3g}"
        cd = self.d.cd
        rows = _world_rows(self.all_col, w, cd.pairs_per_world)
        _, cs, ss = self._rc[w]
        # signs(): the kernel stops at the first certifying normal (same h <= 0 decisions as values())
        val = (lambda sl, y: sl.signs(y) if hasattr(sl, "signs") else _values(sl, y)) if self.lazy else (lambda sl, y: sl(y)[0])
        if cs.n:
            h = val(cs, x)
            if not h.max() <= 0.0:
                i = int(np.argmax(h))
                t, vol, o = cd.unflatten(np.array([rows[i]]))
                return False, (
                    f"collision of {self.m.volumes[int(vol[0])].name} with obstacle {int(o[0])} in "
                    f"interval {int(t[0])} (h = {h[i]:.3g})"
                )
        if ss is not None and ss.n:
            h = val(ss, x)
            if not h.max() <= 0.0:
                return False, f"self-intersection (h = {h.max():.3g})"
        return True, ""

    def plan(self, q0, qd0, waypoints, k_init=None) -> list:
        """One iteration of every world from (q0, qd0) ((nworld, n_q) or (n_q,)) towards ``waypoints``.

        Returns one PlanResult per world; ``res.k`` is x in [-1, 1]^n_q (k^a = :meth:`ka`).
        ``res.times`` [s]: sets (JRS, FK, volumes, self rows), screen (obstacle half-spaces and
        screening flags, the active-row lists, working-set selection), ipopt (all solves, callbacks
        included), callbacks, recheck, reach (sets + screen, shared by all worlds), total.
        """
        t_start = time.perf_counter()
        nw, n = self.nworld, self.m.n_q
        WP = np.broadcast_to(np.asarray(waypoints, float), (nw, n))
        tr = {}
        M.reach(self.m, self.d, q0, qd0, times=tr, half_spaces=self.half_spaces)
        flags = self.d.rd.arena.flags.numpy()
        if np.any(flags[:, 1]):
            return [
                PlanResult(
                    k=None,
                    status="capacity",
                    reason="PZ scratch overflow: arena capacity exceeded",
                    times={"total": time.perf_counter() - t_start},
                )
                for _ in range(nw)
            ]
        t1 = time.perf_counter()
        col_rows = col.active_rows(self.d.cd)
        self_rows = col.active_rows(self.d.sd) if len(self.m.pairs) else np.zeros(0, np.int32)
        s = self.m.settings
        out = []
        t_rows = time.perf_counter() - t1
        t_sets = time.perf_counter() - t_start
        # _solve's settings after (nlp, res, n, n_con, x0, remaining), the same for every solve
        solver_settings = (
            self.margin,
            self.hessian,
            self.lazy,
            self.ipopt_tol,
            self.acceptable,
            self.stall_iters,
            self.ipopt_options,
            self.shortcut,
        )
        for w in range(nw):
            tw = time.perf_counter()
            cr = _world_rows(col_rows, w, self.d.cd.pairs_per_world)
            sr = _world_rows(self_rows, w, self.d.sd.pairs_per_world)
            lim = self.limit_rows(w)
            f0, f1 = final_affine(self.d.q0[w], self.d.qd0[w], self.d.ca[w], self.d.dka[w], s.t_plan, s.t_final)
            ki = None if k_init is None else np.asarray(k_init, float).reshape(nw, n)[w]
            x0 = np.zeros(n) if ki is None else np.clip(ki, -1.0, 1.0)
            res = PlanResult(
                k=None,
                status="infeasible",
                n_active=lim.n + len(cr) + len(sr),
                n_rows=lim.n
                + len(_world_rows(self.all_col, w, self.d.cd.pairs_per_world))
                + len(_world_rows(self.all_self, w, self.d.sd.pairs_per_world)),
            )
            full, _, _ = self._slicers(cr, sr)
            keep_c, keep_s = self._select(cr, sr, full, x0)
            t_sel = time.perf_counter() - tw
            t3 = time.perf_counter()
            x, t_cb, n_eval, rounds, n_work = None, 0.0, 0, 0, 0
            spare = []  # (cost, x): the best row-feasible point IPOPT visited in each round
            restarted = False
            cache = {}

            def checked(xc, w=w, cache=cache):
                """The re-check of x (cached: a point is checked once per plan)."""
                key = np.asarray(xc, float).tobytes()
                if key not in cache:
                    cache[key] = self.recheck(w, xc)
                return cache[key]

            while True:
                rounds += 1
                geo, gcs, _ = self._slicers(cr[keep_c], sr[keep_s])
                if self.fixed_normals and gcs.n and hasattr(gcs, "fix"):
                    # each obstacle row at the candidate normal that is best at x0: smooth in k, and
                    # >= the max-form row, so IPOPT's feasible points stay certified (re-check below)
                    gcs.values(x0)
                    gcs.fix(gcs.candidates())
                # every row, the exact limit rows included, is asked for <= -margin (IPOPT's tolerances
                # would otherwise let a limit row end a hair above 0 and fail the re-check)
                nlp = NLP(f0, f1, WP[w], lim, geo, end_weight=0.0)
                n_con = lim.n + geo.n
                n_work = n_con
                remaining = self.time_limit - (time.perf_counter() - t_start)
                if remaining <= 0.01:
                    res.status, res.reason = (
                        "timeout",
                        (
                            "time limit: the reachable sets took the whole budget"
                            if rounds == 1
                            else f"time limit: before IPOPT round {rounds}"
                        ),
                    )
                    x = None
                    spare = []
                    break
                x = _solve(nlp, res, n, n_con, x0, remaining, *solver_settings)
                t_cb += nlp.t_callbacks
                n_eval += nlp.n_eval
                if self.fallback and getattr(nlp, "best_x", None) is not None:
                    spare.append((nlp.best_cost, nlp.best_x))
                if (
                    self.restarts
                    and not restarted
                    and x is not None
                    and getattr(nlp, "ipopt_code", 0) not in IPOPT_SOLVED
                    and not (
                        self.stall_first
                        and nlp.ipopt_code == IPOPT_USER_STOP
                        and spare
                        and checked(min(spare, key=lambda p: p[0])[1])[0]
                    )
                ):
                    # IPOPT stalled: one more solve from the lowest-cost start among random points of
                    # K (and the best point it visited) whose working-set rows all hold
                    restarted = True
                    xs = self._restart_point(nlp, n, spare)
                    remaining = self.time_limit - (time.perf_counter() - t_start)
                    if xs is not None and remaining > 0.01:
                        nlp = NLP(f0, f1, WP[w], lim, geo, end_weight=0.0)
                        x = _solve(nlp, res, n, n_con, xs, remaining, *solver_settings)
                        t_cb += nlp.t_callbacks
                        n_eval += nlp.n_eval
                        if self.fallback and getattr(nlp, "best_x", None) is not None:
                            spare.append((nlp.best_cost, nlp.best_x))
                # a sub-problem IPOPT did not solve (infeasible, iteration cap) is not re-solved with
                # more rows: the re-check decides on its point
                if (
                    x is None
                    or self.select_pad is None
                    or rounds >= self.select_rounds
                    or getattr(nlp, "ipopt_code", 0) not in IPOPT_SOLVED
                ):
                    break
                # rows left out of the working set that the solution comes close to: add and re-solve
                x = np.clip(x, -1.0, 1.0)
                add_c, add_s = self._near(cr, sr, full, keep_c, keep_s, x)
                renormal = self.fixed_normals and gcs.n > 0 and hasattr(gcs, "fix") and self._renormal(gcs, x)
                if not (add_c.any() or add_s.any() or renormal):
                    break
                keep_c, keep_s, x0 = keep_c | add_c, keep_s | add_s, x
            t4 = time.perf_counter()
            res.n_active = n_work
            tried = []
            if x is not None:
                x = np.clip(x, -1.0, 1.0)
                tried.append(x)
            # IPOPT's point first, then the best row-feasible point it visited (lowest cost first)
            tried += [xs for _, xs in sorted(spare, key=lambda p: p[0])[:2] if not any(np.array_equal(xs, y) for y in tried)]
            if self.stall_first and getattr(nlp, "ipopt_code", 0) == IPOPT_USER_STOP and len(tried) > 1:
                # a stall stop: IPOPT's current iterate did not improve on the best visited point
                tried = tried[1:] + tried[:1]
            why = ""
            for xc in tried:
                ok, why_j = checked(xc)
                why = why or why_j
                total = time.perf_counter() - t_start
                if ok and total <= self.time_limit:
                    res.k, res.status = xc, "certified"
                    res.fallback = x is None or not np.array_equal(xc, x)
                    break
                elif ok:
                    res.status, res.reason = "timeout", f"time limit: certified after {total:.3f} s"
                    break
            else:
                if tried:
                    res.reason = why
            res.iterations = n_eval
            res.times = {
                "reach": t_sets,
                "sets": tr.get("sets", 0.0),
                "screen": tr.get("screen", 0.0) + t_rows + t_sel,
                "ipopt": t4 - t3,
                "callbacks": t_cb,
                "recheck": time.perf_counter() - t4,
                "rounds": rounds,
                "total": t_sets + (time.perf_counter() - tw) if nw > 1 else time.perf_counter() - t_start,
            }
            out.append(res)
        return out

    def _restart_point(self, nlp, n: int, spare):
        """The lowest-cost point among ``restarts`` random points of [-1, 1]^n (a fixed sequence)
        and the visited points in ``spare`` whose rows in ``nlp`` (limits and working set) are all
        <= 0; None when there is none."""
        X = np.random.default_rng(0).uniform(-1.0, 1.0, (self.restarts, n))
        best, xb = np.inf, None
        for c, xs in spare:
            if c < best:
                best, xb = c, xs
        for xs in X:
            c = nlp.objective(xs)
            if c >= best:
                continue
            v = nlp.con(xs)[0] if nlp.con is not None and nlp.con.n else np.zeros(0)
            if v.size and v.max() > 0.0:
                continue
            if nlp.col is not None and nlp.col.n and _values(nlp.col, xs).max() > 0.0:
                continue
            best, xb = c, xs
        return xb

    def _renormal(self, gcs, x) -> bool:
        """True when an obstacle row of the working set is near its bound at x (within 2 mm of
        -margin) and another candidate normal is better there by > 0.5 mm: re-solving with the normals
        chosen at x can then go further."""
        v_fix = gcs.values(x)
        gcs.fix(None)
        v = gcs.values(x)
        near = v_fix > -self.margin - 2e-3
        return bool(np.any(near & (v < v_fix - 5e-4)))

    def _select(self, cr, sr, full, x0):
        """Working-set masks (obstacle rows, self rows) at the start point x0: the rows that are a
        local maximum over the intervals of their (volume, obstacle) or self pair (neighbouring
        intervals' rows differ little, so the maximum stands for them) and whose linearisation at x0
        can exceed -margin - select_pad on the box [-1, 1]^n (all rows when select_pad is None)."""
        kc, ks = np.ones(len(cr), bool), np.ones(len(sr), bool)
        if self.select_pad is None or not full.n:
            return kc, ks
        v, J = full(x0)
        reach_max = v - J @ x0 + np.abs(J).sum(axis=1)
        keep = (reach_max > -self.margin - self.select_pad) & self._local_max(cr, sr, v)
        return keep[: len(cr)], keep[len(cr) :]

    def _near(self, cr, sr, full, kc, ks, x):
        """Masks of the rows outside the working set to add after a solve at x: every row above
        -margin (IPOPT's bound) and the interval-wise local maxima above -margin - select_pad."""
        v = full.values(x)
        add = (v > -self.margin) | ((v > -self.margin - self.select_pad) & self._local_max(cr, sr, v))
        return add[: len(cr)] & ~kc, add[len(cr) :] & ~ks

    def _local_max(self, cr, sr, v):
        """(len(cr) + len(sr),) bool: the row's value is >= those of the same pair's rows in the two
        neighbouring intervals (rows not in cr/sr count as -inf)."""
        cd, sd = self.d.cd, self.d.sd
        return np.concatenate(
            [_interval_local_max(cr, v[: len(cr)], cd.n_v * cd.n_o), _interval_local_max(sr, v[len(cr) :], sd.n_v * sd.n_o)]
        )


def _interval_local_max(rows, v, period: int) -> np.ndarray:
    """Rows flattened as r * period + pair (r = world * n_t + interval): True where v is >= the
    values of the same pair in intervals r - 1 and r + 1 (absent rows: -inf)."""
    if not len(rows):
        return np.zeros(0, bool)
    key, r = rows % period, rows // period
    order = np.lexsort((r, key))
    ks, rs, vs = key[order], r[order], v[order]
    same_prev = np.r_[False, (ks[1:] == ks[:-1]) & (rs[1:] == rs[:-1] + 1)]
    same_next = np.r_[same_prev[1:], False]
    prev = np.where(same_prev, np.r_[-np.inf, vs[:-1]], -np.inf)
    nxt = np.where(same_next, np.r_[vs[1:], -np.inf], -np.inf)
    out = np.empty(len(rows), bool)
    out[order] = (vs >= prev) & (vs >= nxt)
    return out


class _LazyNLP(NLP):
    """NLP whose constraint values are computed without the Jacobian where IPOPT asks for values
    only (its line-search trial points); the Jacobian call at a point computes both (one launch).

    Every point IPOPT evaluates whose rows are all <= -``track_margin`` inside [-1, 1]^n is a
    candidate: the one of lowest cost is kept in ``best_x`` (``best_cost``), a fallback for a solve
    that ends elsewhere (iteration cap, a non-smooth stall); the planner's re-check decides on it."""

    _xv = None
    best_x = None
    best_cost = np.inf
    track_margin = None

    def _track(self, x, v):
        if self.track_margin is None or (v.size and not v.max() <= -self.track_margin):
            return
        if np.abs(x).max() > 1.0:
            return
        c = self.objective(x)
        if c < self.best_cost:
            self.best_cost, self.best_x = c, np.array(x, copy=True)

    def _eval(self, x):
        fresh = self._x is None or not np.array_equal(x, self._x)
        super()._eval(x)
        if fresh:
            self._track(x, self._v)

    def constraints(self, x):
        if self._x is not None and np.array_equal(x, self._x):
            return self._v
        if self._xv is not None and np.array_equal(x, self._xv):
            return self._vv
        t0 = time.perf_counter()
        parts = [p(x)[0] if not hasattr(p, "values") else p.values(x) for p in (self.con, self.col) if p is not None and p.n]
        self._vv = np.concatenate(parts) if parts else np.zeros(0)
        self._xv = np.array(x, copy=True)
        self._track(x, self._vv)
        self.t_callbacks += time.perf_counter() - t0
        self.n_values += 1
        return self._vv

    n_values = 0
    stall_iters = 0
    _ref = (np.inf, 0)  # (best cost when it last dropped by a relative 1e-4, IPOPT iteration then)

    def intermediate(self, alg_mod, iter_count, *args):
        """IPOPT's per-iteration callback: False (stop) once the best row-feasible cost has not
        dropped by a relative 1e-4 for ``stall_iters`` iterations (0: never stop)."""
        if not self.stall_iters or self.best_x is None:
            return True
        ref, it0 = self._ref
        if self.best_cost < ref - 1e-4 * abs(ref) or not np.isfinite(ref):
            self._ref = (self.best_cost, iter_count)
            return True
        return iter_count - it0 < self.stall_iters


class _CostHessianNLP(_LazyNLP):
    """_LazyNLP with the Hessian of the (quadratic, separable) cost: 2 obj_factor f1^2 on the diagonal."""

    def hessianstructure(self):
        n = self.g.shape[0]
        return np.arange(n), np.arange(n)

    def hessian(self, x, lagrange, obj_factor):
        return 2.0 * obj_factor * self.g**2 + 1e-9


#: tol is ArmtdPlanner(ipopt_tol=1e-4) (was 1e-6): the cost is in rad^2 and a plan's acceptance is the
#: re-check, not IPOPT's optimality (the constraint tolerance stays 1e-8, every row asked for <= -margin)
class _EagerCostHessianNLP(NLP):
    """NLP (values and Jacobian at every evaluation) with the cost's Hessian (the earlier behaviour)."""

    hessianstructure = _CostHessianNLP.hessianstructure
    hessian = _CostHessianNLP.hessian


#: IPOPT's acceptable-level stop for ArmtdPlanner(acceptable=True): feasibility kept at 1e-8, the
#: objective's relative change < 1e-4 over 4 iterates, complementarity < 1e-2, no dual-infeasibility test
ACCEPTABLE = (
    ("acceptable_iter", 4),
    ("acceptable_tol", 1e10),
    ("acceptable_dual_inf_tol", 1e10),
    ("acceptable_constr_viol_tol", 1e-8),
    ("acceptable_compl_inf_tol", 1e-2),
    ("acceptable_obj_change_tol", 1e-4),
)
#: IPOPT statuses of a solved problem (Solve_Succeeded, Solved_To_Acceptable_Level)
IPOPT_SOLVED = (0, 1)
#: IPOPT's User_Requested_Stop (the stall stop of ``_LazyNLP.intermediate``)
IPOPT_USER_STOP = 5
OPTIONS = (("print_level", 0), ("sb", "yes"), ("constr_viol_tol", 1e-8), ("max_iter", 60), ("mu_strategy", "adaptive"))


def _solve(
    nlp,
    res: PlanResult,
    n: int,
    n_con: int,
    k_init,
    remaining: float,
    margin: float,
    hessian: str,
    lazy: bool = True,
    tol: float = 1e-4,
    acceptable: bool = True,
    stall_iters: int = 0,
    extra=(),
    shortcut: bool = False,
):
    """IPOPT on ``nlp`` from k_init (or 0), bounds x in [-1, 1]; fills res and returns x (None on error
    or when IPOPT's wall-time limit cut it off). With no rows the separable minimiser, clipped."""
    x0 = np.zeros(n) if k_init is None else np.clip(np.asarray(k_init, float), -1, 1)
    if not n_con:
        den = nlp.g**2
        x = np.clip(np.divide(nlp.g * (nlp.wp - nlp.q0), den, out=np.zeros(n), where=den > 0), -1, 1)
        res.ipopt_status, res.cost = "no active constraints", nlp.objective(x)
        return x
    nlp.__class__ = {
        (True, True): _CostHessianNLP,
        (True, False): _EagerCostHessianNLP,
        (False, True): _LazyNLP,
        (False, False): NLP,
    }[(hessian == "cost", lazy)]
    if lazy:
        nlp.stall_iters = int(stall_iters)
        nlp.track_margin = 0.0  # the re-check's bound (IPOPT's is -margin): a start on it still counts
    if shortcut:
        # the cost is a separable convex quadratic, so its minimiser over [-1, 1]^n is the clipped
        # per-joint one; when every row IPOPT would see holds there it is the NLP's optimum
        den = nlp.g**2
        xs = np.clip(np.divide(nlp.g * (nlp.wp - nlp.q0), den, out=np.zeros(n), where=den > 0), -1, 1)
        if nlp.constraints(xs).max() <= -margin:
            nlp.ipopt_code = 0
            res.ipopt_status, res.cost = "separable minimiser feasible (IPOPT not run)", nlp.objective(xs)
            return xs
    prob = cyipopt.Problem(
        n=n, m=n_con, problem_obj=nlp, lb=-np.ones(n), ub=np.ones(n), cl=np.full(n_con, -1e20), cu=np.full(n_con, -margin)
    )
    opts = (
        OPTIONS
        + (ACCEPTABLE if acceptable else ())
        + (
            ("tol", float(tol)),
            ("hessian_approximation", "exact" if hessian == "cost" else "limited-memory"),
            ("max_wall_time", float(max(remaining - 0.02, 0.01))),
        )
        + tuple(extra)
    )
    for key, val in opts:
        prob.add_option(key, val)
    try:
        x, info = prob.solve(x0)
    except Exception as e:  # noqa: BLE001 - solver failures brake, they never crash the trial
        res.status, res.reason = "solver_error", str(e)
        return None
    nlp.ipopt_code = int(info["status"])
    msg = info["status_msg"]
    res.ipopt_status = msg.decode() if isinstance(msg, bytes) else str(msg)
    res.cost = float(info["obj_val"])
    if int(info["status"]) in IPOPT_TIME_LIMIT:
        res.status, res.reason = "timeout", f"time limit: IPOPT stopped at its limit ({res.ipopt_status})"
        return None
    return x
