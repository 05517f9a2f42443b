"""The batched planning NLP solved on the Warp device (``PlannerOptions(solver="device")``; issue 23 item 1).

Every live world's NLP (``planning.nlp.NLP``: the separable quadratic cost, the screened rows h_i(k) <=
-margin, the box [-1, 1]^7) is solved at once by SQP with a trust region, each QP by a dense primal-dual
interior point per world (``kernels/nlp.py`` says the algorithm). One outer iteration is five launches
and no host copy: the QPs (one block of ``block_dim`` threads per world), the trial points into both slicers' point buffers, the
two slicer launches (rows and Jacobians at the trial points), the acceptance test, and the gather of the
accepted worlds' rows. The iteration counts are fixed (``options.DEVICE_SOLVER``), so the loop can be one
CUDA graph; the host reads the answer once. On the CPU (where reading a flag is free) the loop stops
once every world has converged: the iterations left would change nothing (same x, same trust radius).
Worlds still moving after ``sqp_iterations`` get up to ``sqp_extra`` more (CUDA: one flag read decides). With
``second_start`` the worlds whose answer is not the cost's own minimum are solved again from the cost's
minimiser in the box (the NLP is not convex: the first start may end in a worse local minimum), and each
keeps the better feasible answer.
The solver's answer is a candidate only: the planner's independent re-check judges every k it returns
(soundness never rests on it).

Model / Data split: :class:`DeviceSolverModel` holds the constants (nworld, row capacity, iteration
counts, penalties), :class:`DeviceSolver` the buffers, sized once per planner; a solve writes the
worlds' row segments (offsets into one world-major row list: world w's constraint rows, then its
collision rows) and cost data into them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import warp as wp

from waitr_warp.errors import CapacityError
from waitr_warp.kernels import nlp as knlp
from waitr_warp.options import DEVICE_SOLVER, PLANNER, DeviceSolverSettings

N_Q = 7


@dataclass(frozen=True)
class DeviceSolverModel:
    """The solver's constants: nworld, the row capacity (all rows of all worlds the planner can screen
    in), the settings (``options.DeviceSolverSettings``), the margin and end weight of the NLP, the device."""

    nworld: int
    capacity: int
    settings: DeviceSolverSettings
    margin: float
    end_weight: float
    device: str


@dataclass
class DeviceSolveResult:
    """One solve: x (nworld, 7) the final points (rows of non-live worlds are 0); cost (nworld,) f(x);
    violation (nworld,) the largest scaled row value h_i(x) + margin (<= 0: every row met with the margin);
    iterations (nworld,) SQP iterations that moved or tried to, over both starts (the rest had converged); pred (nworld,)
    the last predicted merit decrease; converged (nworld,) bool: the world's last iteration predicted no
    decrease (its point is final); timed_out: the deadline cut the loop; seconds: wall time."""

    x: np.ndarray
    cost: np.ndarray
    violation: np.ndarray
    iterations: np.ndarray
    pred: np.ndarray
    converged: np.ndarray
    timed_out: bool
    seconds: float

    def status(self, w: int) -> str:
        """A solver status string for world w (the PlanResult's ``ipopt_status``)."""
        v, n = float(self.violation[w]), int(self.iterations[w])
        if not np.isfinite(v):
            return "device SQP: non-finite row values"
        feas = "feasible" if v <= 1e-12 else f"infeasible point (scaled violation {v:.3g})"
        if self.timed_out and not self.converged[w]:
            return f"device SQP: stopped at the time limit after {n} iterations, {feas}"
        return f"device SQP: {feas} after {n} iterations" + (", converged" if self.converged[w] else "")


def cost_minimiser(host: np.ndarray, end_weight: float) -> np.ndarray:
    """The minimiser in [-1, 1]^7 of every world's separable cost (no rows): host (5, nworld, 7) the cost data
    (q_tp0, dq_dk, waypoint, q_end0, dq_end_dk); per joint -(g (q_tp0 - wp) + we ge (q_end0 - wp)) / (g^2 + we ge^2),
    clipped (0 where the joint's cost does not depend on k). Returns (nworld, 7)."""
    a, g, wpt, e0, ge = host
    den = g * g + end_weight * ge * ge
    num = g * (a - wpt) + end_weight * ge * (e0 - wpt)
    k = np.divide(-num, den, out=np.zeros_like(den), where=den > 0)
    return np.clip(k, -1.0, 1.0)


def separable_cost(host: np.ndarray, end_weight: float, k: np.ndarray) -> np.ndarray:
    """Every world's cost at k (nworld, 7): ||q_tp0 + g k - wp||^2 + we ||q_end0 + ge k - wp||^2 (host as above)."""
    a, g, wpt, e0, ge = host
    return ((a + g * k - wpt) ** 2).sum(axis=1) + end_weight * ((e0 + ge * k - wpt) ** 2).sum(axis=1)


class DeviceSolver:
    """The device buffers of the batched solve (sized once: ``nworld`` worlds, ``capacity`` rows).

    Args:
        nworld: worlds of the planner's batch. capacity: most rows one solve can carry (every world's
            constraint and collision rows). margin, end_weight: the NLP's (``PlannerOptions``).
        settings: iteration counts and penalties. device: Warp device.
    """

    def __init__(
        self,
        nworld: int,
        capacity: int,
        margin: float = PLANNER.margin,
        end_weight: float = PLANNER.end_weight,
        settings: DeviceSolverSettings = DEVICE_SOLVER,
        device: str = "cpu",
    ):
        self.m = DeviceSolverModel(int(nworld), int(capacity), settings, float(margin), float(end_weight), str(device))
        nw, cap = self.m.nworld, max(int(capacity), 1)

        def z(shape, dtype=wp.float64):
            return wp.zeros(shape, dtype=dtype, device=device)

        # per world
        self.q0, self.g, self.wpt, self.e0, self.ge = (z((nw, N_Q)) for _ in range(5))
        self.x, self.step = z((nw, N_Q)), z((nw, knlp.NV))
        self.delta, self.merit0, self.viol0, self.pred = z(nw), z(nw), z(nw), z(nw)
        self.live, self.take, self.n_it, self.done = (z(nw, wp.int32) for _ in range(4))
        self.row_off = z(nw + 1, wp.int32)
        # per gathered row (world-major)
        self.src, self.row_world = z(cap, wp.int32), z(cap, wp.int32)
        self.cval, self.cjac = z(cap), z((cap, N_Q))
        self.scale, self.qb, self.s, self.lam = z(cap), z(cap), z(cap), z(cap)

    def warmup(self):
        """Load (compile on a cache miss) the solver's kernels, outside any time budget."""
        wp.load_module(knlp, device=self.m.device, block_dim=self.m.settings.block_dim)

    def _segments(self, con_w, col_w, live) -> tuple:
        """(src, row_world, row_off) of the gathered rows: world w's constraint rows (slicer indices in
        order), then its collision rows (encoded -i - 1)."""
        nw = self.m.nworld
        a = np.cumsum([0] + [len(c) for c in con_w])
        b = np.cumsum([0] + [len(c) for c in col_w])
        src, rw, off = [], [], [0]
        for w in range(nw):
            if w in live:
                src.append(np.arange(a[w], a[w + 1], dtype=np.int32))
                src.append(-np.arange(b[w], b[w + 1], dtype=np.int32) - 1)
                n = (a[w + 1] - a[w]) + (b[w + 1] - b[w])
                rw.append(np.full(n, w, np.int32))
            else:
                n = 0
            off.append(off[-1] + n)
        src = np.concatenate(src) if src else np.zeros(0, np.int32)
        return src, (np.concatenate(rw) if rw else np.zeros(0, np.int32)), np.asarray(off, np.int32)

    def solve(self, con_sl, col_sl, con_w, col_w, live, cost_data, k_init=None, deadline: float | None = None):
        """Solve every live world's NLP: con_sl / col_sl the planner's slicers of the screened rows
        (``nx = nworld``; their rows world-major, world w's are con_w[w] / col_w[w]); cost_data[w] =
        (q_tp0, dq_dk, waypoint, q_end0, dq_end_dk) for each live w (``Planner.nlp_inputs``); k_init
        None or (nworld, n_q) in [-1, 1] (clipped; None: 0); deadline: ``time.perf_counter()`` value
        after which no further iteration starts (None: none). Returns a :class:`DeviceSolveResult`.

        Raises CapacityError when the rows exceed the capacity (never silent)."""
        t0 = time.perf_counter()
        m, st, dev = self.m, self.m.settings, self.m.device
        nw = m.nworld
        live = sorted(int(w) for w in live)
        src, rw, off = self._segments(con_w, col_w, set(live))
        n = int(off[-1])
        if n > m.capacity:
            raise CapacityError(f"device solver: {n} rows exceed its capacity of {m.capacity}")
        if con_sl.x.shape[0] != nw or col_sl.x.shape[0] != nw:
            raise ValueError(f"device solver: the slicers need one point per world (nx = {nw})")
        host = np.zeros((5, nw, N_Q))
        for w in live:
            for i, arr in enumerate(cost_data[w]):
                host[i, w] = arr
        for i, buf in enumerate((self.q0, self.g, self.wpt, self.e0, self.ge)):
            buf.assign(host[i])
        x0 = np.zeros((nw, N_Q)) if k_init is None else np.clip(np.asarray(k_init, float).reshape(nw, N_Q), -1, 1)
        x0 = np.where(np.isfinite(x0), x0, 0.0)
        x0[[w for w in range(nw) if w not in set(live)]] = 0.0
        lv = np.zeros(nw, np.int32)
        lv[live] = 1

        def run(x_start, lv_run):
            self.x.assign(x_start)
            self.delta.fill_(st.delta0)
            self.live.assign(lv_run)
            self.take.assign(lv_run)
            self.n_it.zero_()
            self.done.zero_()
            self.row_off.assign(off)
            if n:
                self.src.assign(np.concatenate([src, np.zeros(self.src.shape[0] - n, np.int32)]))
                self.row_world.assign(np.concatenate([rw, np.zeros(self.row_world.shape[0] - n, np.int32)]))
            we, margin, rho = wp.float64(m.end_weight), wp.float64(m.margin), wp.float64(st.rho)
            cost_in = [self.q0, self.g, self.wpt, self.e0, self.ge]
            cpu = wp.get_device(dev).is_cpu
            bd = st.block_dim  # (every launch of the module with one block size: one compiled module)
            bo = 1 if cpu else bd  # (the CPU: one thread per block for the row-free kernels)

            def slice_at(use_step: int):
                wp.launch(
                    knlp.write_points,
                    dim=(nw, N_Q),
                    block_dim=bo,
                    device=dev,
                    inputs=[self.x, self.step, use_step],
                    outputs=[con_sl.x, col_sl.x],
                )
                con_sl.relaunch()
                col_sl.relaunch()

            def gather():
                if n:
                    wp.launch(
                        knlp.gather_rows,
                        dim=n,
                        block_dim=bo,
                        device=dev,
                        inputs=[self.src, self.row_world, self.take, con_sl.val, con_sl.jac, col_sl.val, col_sl.jac],
                        outputs=[self.cval, self.cjac],
                    )

            def qp(ip_iterations: int):
                """One QP per live world at x (ip_iterations < 0: only the point's scales, violation and merit)."""
                wp.launch_tiled(
                    knlp.qp_step,
                    dim=[nw],
                    block_dim=bd,
                    device=dev,
                    inputs=[
                        we,
                        margin,
                        rho,
                        ip_iterations,
                        self.live,
                        self.done,
                        self.row_off,
                        *cost_in,
                        self.x,
                        self.delta,
                        self.cval,
                        self.cjac,
                    ],
                    outputs=[self.scale, self.qb, self.s, self.lam, self.step, self.merit0, self.viol0, self.pred],
                )

            slice_at(0)
            gather()
            timed_out = False
            for i in range(st.sqp_iterations + st.sqp_extra):
                if (
                    i == st.sqp_iterations and not cpu and self.done.numpy().all()
                ):  # (one sync: extra iterations only if moving)
                    break
                if deadline is not None and time.perf_counter() > deadline:
                    timed_out = True
                    break
                qp(st.ip_iterations)
                slice_at(1)
                wp.launch(
                    knlp.accept_step,
                    dim=nw,
                    block_dim=bo,
                    device=dev,
                    inputs=[
                        we,
                        margin,
                        rho,
                        wp.float64(st.delta_max),
                        self.live,
                        self.row_off,
                        self.src,
                        *cost_in,
                        self.scale,
                        con_sl.val,
                        col_sl.val,
                        self.step,
                        self.merit0,
                        self.pred,
                    ],
                    outputs=[self.x, self.delta, self.take, self.n_it, self.done],
                )
                gather()
                if cpu and self.done.numpy().all():  # (a free read on the CPU; CUDA runs the fixed count, no sync)
                    break
            # the final point's violation and cost (the converged worlds' are already there)
            qp(-1)  # (no interior point: it evaluates the final point's violation and cost)
            x = self.x.numpy().copy()
            viol = self.viol0.numpy().copy()
            cost = self.merit0.numpy() - st.rho * np.maximum(viol, 0.0)
            pred = self.pred.numpy().copy()
            it = self.n_it.numpy().copy()
            conv = self.done.numpy().astype(bool) & (lv_run == 1)
            for w in range(nw):
                if w not in live:
                    x[w], cost[w], viol[w] = 0.0, np.nan, np.nan
            return x, cost, viol, it, pred, conv, timed_out

        x, cost, viol, it, pred, conv, timed_out = run(x0, lv)
        if st.second_start and not timed_out:
            # a second start at the cost's minimiser in the box: the NLP is not convex (collision, contact), the
            # first start's local minimum may be a worse one; each world keeps the better feasible answer. Worlds
            # already at the minimiser's cost (no row binds: the global minimum) or started there are not solved again
            xu = cost_minimiser(host, m.end_weight)
            fu = separable_cost(host, m.end_weight, xu)
            again = (lv == 1) & ~((viol <= 1e-12) & (cost <= fu * (1 + 1e-6))) & (np.abs(xu - x0).max(axis=1) > 0)
            if again.any():
                x2, cost2, viol2, it2, pred2, conv2, _ = run(xu, again.astype(np.int32))
                ok1, ok2 = viol <= 1e-12, (viol2 <= 1e-12) & conv2
                pick = again & ((ok2 & (~ok1 | (cost2 < cost))) | (~ok1 & ~ok2 & (viol2 < viol)))
                x, cost, viol, pred, conv = (
                    np.where(pick.reshape(-1, *[1] * (u.ndim - 1)), v, u)
                    for u, v in ((x, x2), (cost, cost2), (viol, viol2), (pred, pred2), (conv, conv2))
                )
                it = it + it2
        return DeviceSolveResult(x, cost, viol, it, pred, conv, timed_out, time.perf_counter() - t0)
