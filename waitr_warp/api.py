"""Python API for use inside other planners: :class:`Engine`, the reachability engine and planner of
one world or a batch of worlds (nworld >= 1; every method has a world axis). The README's section
"Python API" has runnable examples (executed by tests/test_docs.py). Every argument is checked
(:mod:`waitr_warp.api_checks`): a bad one raises InputError, a ValueError naming it.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import warp as wp

from waitr_warp import api_checks as AC
from waitr_warp import checks
from waitr_warp.errors import REMOVED_OPTIONS, CapacityError, InputError, reject_removed
from waitr_warp.kernels import layout as L
from waitr_warp.kernels import pz_program as prog
from waitr_warp.kernels.pz import vec9d
from waitr_warp.model.pinocchio_model import build_model
from waitr_warp.model.robot import InertialParams
from waitr_warp.options import PLANNER, PlannerOptions, error_layer_alias
from waitr_warp.planning.planner import Planner, PlanResult
from waitr_warp.reachability import collision as col
from waitr_warp.reachability import reach as R
from waitr_warp.reachability.candidates import CandidateScorer, CandidateScores
from waitr_warp.scenes.scenario import World, load_scenario

__all__ = ["Bounds", "Engine", "EngineBatch", "PlanResult", "PlannerOptions"]


def _device(device) -> str:
    """The Warp device alias of ``device`` ("cpu", "cuda", "cuda:N"); InputError naming it otherwise."""
    if not isinstance(device, str):
        raise InputError(AC.API, "device", device, "expected cpu, cuda or cuda:N")
    try:
        return checks.resolve_device(device, "device")
    except InputError as e:
        raise InputError(AC.API, "device", device, e.reason) from None


def resolve_options(options: PlannerOptions | None, dense_err=None, **kw) -> PlannerOptions:
    """``options`` (default :data:`~waitr_warp.options.PLANNER`) with the keyword overrides ``kw`` (PlannerOptions
    fields), checked in the public ranges (InputError naming a bad value, TypeError an unknown name).
    ``dense_err``: the deprecated alias of ``error_layer`` (a DeprecationWarning; both given and different:
    TypeError)."""
    base = PLANNER if options is None else options
    if not isinstance(base, PlannerOptions):
        raise InputError(AC.API, "options", options, "expected a waitr_warp.options.PlannerOptions")
    reject_removed("Engine", {k: v for k, v in kw.items() if k in REMOVED_OPTIONS})
    names = {f.name for f in dataclasses.fields(PlannerOptions)}
    for k in kw:
        if k not in names:
            raise TypeError(f"Engine() got an unexpected keyword argument {k!r} (options: {', '.join(sorted(names))})")
    if dense_err is not None:
        kw["error_layer"] = error_layer_alias(kw.get("error_layer", base.error_layer), dense_err, "Engine")
    opts = dataclasses.replace(base, **kw) if kw else base
    opts.check()  # the public nmono range (the planner's own is the arena's, wider)
    return opts


@dataclass
class Bounds:
    """Per-interval bounds of every world: lo, hi of shape (nworld, n_t, n) and the interval times (n_t, 2) [s]
    (the same for every world)."""

    lo: np.ndarray
    hi: np.ndarray
    times: np.ndarray


#: Engine.bounds' arena slots: q, qd, nominal input torque, its mismatch (7 each), f_o / n_o, the NCON constraints
_SLOTS = (
    [L.Q + j for j in range(7)]
    + [L.QD + j for j in range(7)]
    + [L.TAU + j for j in range(7)]
    + [L.TAU + 7 + j for j in range(7)]
    + [L.WOF, L.WON]
    + [L.CON + c for c in range(L.NCON)]
)


class Engine:
    """The reachability engine and planner of one world or a batch of worlds (one launch per stage for all).

    Args:
        worlds: a World (nworld = 1; see :func:`waitr_warp.scenes.scenario.load_scenario`) or a sequence
            of Worlds sharing the arm (kinematics, tray, object), the controller settings and t_plan /
            t_final / n_intervals; each has its own obstacles, [Delta] and k_range.
        device: Warp device ("cpu", "cuda", "cuda:N").
        options: a :class:`~waitr_warp.options.PlannerOptions` (default the protocol's); the keyword
            options override its fields: contact (False: the ARMOUR baseline), nmono (PZ term budget, 4 to
            64), V_M (override of the controller's Lyapunov bound [J], in (0, 1]), error_layer ("off":
            independent radii, "er": dense factors (e, r), assumes |e_j| <= eps_p and |r_j| = |e_dot_j + K_r
            e_j| <= eps, "box": dense factors (e, e_dot), |e_j| <= eps_p, |e_dot_j| <= eps_v; see
            ``reach.make_data``), hessian ("cost" or "lbfgs"), time_limit (budget of one batched iteration
            [s], default t_plan), margin, end_weight, solver ("ipopt", or "device": the batched device NLP
            solver, ``planning.device_solver``; solver_procs is then unused). ``dense_err``: the deprecated
            alias of error_layer.
        max_obstacles: obstacle slots per world (default the most).
        solver_procs: > 0 solves the worlds' NLPs in that many worker processes (the engine owns the
            pool; ``close()`` or ``with`` stops it), 0 on the device slicers (threads in lockstep).

    Every argument is checked (:mod:`waitr_warp.api_checks`): a bad one raises InputError (a
    ValueError) naming it, before any set is computed. ``engine.options`` is the resolved options.
    """

    def __init__(
        self,
        worlds,
        device: str = "cpu",
        *,
        options: PlannerOptions | None = None,
        max_obstacles: int | None = None,
        solver_procs: int = 0,
        dense_err: bool | str | None = None,
        **option_kw,
    ):
        self.pool = None
        self.options = resolve_options(options, dense_err, **option_kw)
        self.error_layer = self.options.error_layer
        worlds = [worlds] if isinstance(worlds, World) else worlds
        if not isinstance(worlds, (list, tuple)) or not worlds or not all(isinstance(w, World) for w in worlds):
            raise InputError(AC.API, "worlds", worlds, "expected a World or a non-empty list of World")
        AC.int_option("solver_procs", solver_procs, 0, 256)
        if max_obstacles is not None:
            AC.int_option("max_obstacles", max_obstacles, 0, 100_000)
        device = _device(device)
        if solver_procs:
            from waitr_warp.planning.solve_pool import SolvePool

            self.pool = SolvePool(solver_procs)
        try:
            self.planner = Planner(list(worlds), self.options, device=device, max_obstacles=max_obstacles, pool=self.pool)
        except BaseException:
            self.close()
            raise
        self.worlds = self.planner.worlds
        self.world = self.worlds[0]
        self.m, self.d = self.planner.m, self.planner.d
        nr, ns = self.d.n_rows, len(_SLOTS)
        dev = self.m.device
        self._slots = wp.array(np.array(_SLOTS, np.int32), dtype=wp.int32, device=dev)
        self._x = wp.zeros((self.nworld, self.m.n_q), dtype=wp.float64, device=dev)
        self._val = wp.zeros((nr, ns), dtype=vec9d, device=dev)
        self._rad = wp.zeros((nr, ns), dtype=vec9d, device=dev)
        self._grad = wp.zeros((nr, ns, self.m.n_q), dtype=vec9d, device=dev)
        self._all_rows = None
        self._ready = False
        self._scorer = None
        self._state = None  # (Q0, QD0, QDD0) of the sets now in the arena
        self._collision_built = False

    @classmethod
    def from_scenario(cls, path: str | Path, **kw) -> "Engine":
        """The engine of the one world of a scenario file (keywords: as the constructor's)."""
        return cls(load_scenario(path), **kw)

    @property
    def nworld(self) -> int:
        return self.planner.nworld

    def reachable_sets(self, q0, qd0=None, qdd0=None):
        """Compute every set of one iteration of every world from its initial desired state: (nworld,
        n_q) each, or (n_q,) for every world [rad, rad/s, rad/s^2] (qd0, qdd0 None: zeros). Raises
        CapacityError when the arena's capacity was exceeded (the sets are then not relied on)."""
        nw, n = self.nworld, self.m.n_q
        Q0 = AC.state_rows("q0", q0, nw, n)
        QD0, QDD0 = AC.state_rows("qd0", qd0, nw, n, True), AC.state_rows("qdd0", qdd0, nw, n, True)
        self._ready = self._collision_built = False
        R.reach_all(self.m, self.d, Q0, QD0, QDD0)
        why = self.planner.arena_faults()
        if why:
            raise CapacityError(why)
        self._state = (Q0, QD0, QDD0)
        self._ready = True

    def _k_rows(self, K) -> np.ndarray:
        """K as (nworld, n_q) in [-1, 1]: (n_q,) is every world's; InputError naming "K" otherwise."""
        nw, n = self.nworld, self.m.n_q
        try:
            nd = np.ndim(K)
        except Exception:  # noqa: BLE001 - ragged: k_rows says why
            nd = -1
        shape = (n,) if nd == 1 else (nw, n)
        K = np.ascontiguousarray(np.broadcast_to(AC.k_rows("K", K, shape), (nw, n)))
        if not self._ready:
            raise RuntimeError("call reachable_sets(q0, qd0, qdd0) first")
        return K

    def bounds(self, K) -> dict:
        """Bounds at trajectory parameters K in [-1, 1] ((nworld, n_q): world w at K[w]; (n_q,): every
        world at it), per world and time interval: every term of the sets is in them (the independent
        radius, the dense error layer's part at k, the rounding of the evaluation), so every state the
        layer's assumptions allow lies inside. One launch for every world.

        Returns {"q", "qd", "tau" (nominal input torque), "tau_mismatch", "wrench" (f_o, n_o in the
        contact frame), "constraints" (NCON columns, see reach.CONSTRAINT_NAMES)}: Bounds each, lo / hi
        (nworld, n_t, n).
        """
        K = self._k_rows(K)
        self._x.assign(K)
        wp.launch(
            prog.slice_slots,
            dim=(self.d.n_rows, self._slots.shape[0]),
            device=self.m.device,
            inputs=[self.d.n_t, self.d.arena, self._slots, self._x],
            outputs=[self._val, self._rad, self._grad],
        )
        shape = (self.nworld, self.d.n_t, len(_SLOTS), 9)
        val, rad = self._val.numpy().reshape(shape), self._rad.numpy().reshape(shape)
        times = R.interval_times(self.m, self.d)

        def scalar(a, b):
            v, r = val[:, :, a:b, 0], rad[:, :, a:b, 0]
            return Bounds(v - r, v + r, times)

        w = np.concatenate([val[:, :, 28, :3], val[:, :, 29, :3]], axis=-1)
        wr = np.concatenate([rad[:, :, 28, :3], rad[:, :, 29, :3]], axis=-1)
        return {
            "q": scalar(0, 7),
            "qd": scalar(7, 14),
            "tau": scalar(14, 21),
            "tau_mismatch": scalar(21, 28),
            "wrench": Bounds(w - wr, w + wr, times),
            "constraints": scalar(30, 30 + L.NCON),
        }

    def constraint_sup(self) -> np.ndarray:
        """(nworld, n_t, NCON) sup over the whole box K of every constraint row (<= 0: holds for every k)."""
        if not self._ready:
            raise RuntimeError("call reachable_sets(q0, qd0, qdd0) first")
        return self.d.con_sup.numpy().reshape(self.nworld, self.d.n_t, L.NCON)

    def constraints(self, K) -> np.ndarray:
        """(nworld, n_t, NCON) sup of every constraint row of world w at K[w] (K: (nworld, n_q) in [-1, 1],
        or (n_q,) for every world); the contact rows too when the options plan without them (ARMOUR)."""
        K = self._k_rows(K)
        if self.planner.contact:
            v, _ = self.planner.recheck_con(K)
        else:
            if self._all_rows is None:
                rows = np.arange(self.d.n_rows * L.NCON, dtype=np.int32)
                self._all_rows = R.ConstraintSlicer(self.m, self.d, rows, nx=self.nworld, jacobian=False)
            v, _ = self._all_rows(K)
        return v.reshape(self.nworld, self.d.n_t, L.NCON)

    def candidates(self, K, worlds=None, waypoints=None) -> CandidateScores:
        """Score M candidate trajectory parameters against the sets of the last ``reachable_sets``,
        computed once per world: for sampling-based or learned planners.

        K: (M, n_q) in [-1, 1]; worlds: (M,) the world of each candidate (None: world 0 for all);
        waypoints: None, or (nworld, n_q) (or (n_q,) for every world) targets of the planner's cost,
        which is then returned per candidate in ``scores.cost``. Returns
        :class:`~waitr_warp.reachability.candidates.CandidateScores`: per candidate the worst constraint
        row and obstacle pair (value and index) and ``certified``, the planner's re-check's verdict at
        that k bit for bit (every row of the world, screened ones included, by the same formulas), so
        a certified candidate is as safe to execute as a planned k. Two launches and one copy for all M;
        ``engine.why(scores, j)`` says why candidate j is not certified.
        """
        nw, n = self.nworld, self.m.n_q
        try:
            M = len(K) if np.ndim(K) == 2 else -1
        except Exception:  # noqa: BLE001 - ragged: k_rows says why
            M = -1
        K = AC.k_rows("K", K, (M, n))
        if worlds is None:
            worlds = np.zeros(M, np.int32)
        else:
            worlds = AC.real_array("worlds", worlds, (M,))
            if np.any(worlds != np.round(worlds)) or np.any((worlds < 0) | (worlds >= nw)):
                raise InputError(AC.API, "worlds", worlds.tolist(), f"expected integers in [0, {nw})")
            worlds = worlds.astype(np.int32)
        WP = None if waypoints is None else AC.state_rows("waypoints", waypoints, nw, n)
        if not self._ready:
            raise RuntimeError("call reachable_sets(q0, qd0, qdd0) first")
        if not self._collision_built:
            col.build(self.m, self.d, self.planner.cd)  # CapacityError past the row capacity
            self._collision_built = True
        if self._scorer is None:
            self._scorer = CandidateScorer(self.m, self.d, self.planner.cd, contact=self.planner.contact)
        scores = self._scorer(K, worlds)
        if WP is not None:
            Q0, QD0, QDD0 = self._state
            cost = np.empty(M)
            for w in np.unique(worlds):
                sel = worlds == w
                q_tp0, dq_dk, wpt, qe0, ge = self.planner.nlp_inputs(int(w), Q0, QD0, QDD0, WP)
                r = q_tp0 + dq_dk * K[sel] - wpt
                re = qe0 + ge * K[sel] - wpt
                cost[sel] = np.sum(r * r, axis=1) + self.planner.end_weight * np.sum(re * re, axis=1)
            scores.cost = cost
        return scores

    def why(self, scores: CandidateScores, j: int) -> str:
        """Why candidate j of ``scores`` is not certified: its worst row in words ("" when it is)."""
        return self._scorer.why(scores, j)

    def pinocchio_model(self, params: InertialParams | None = None, extended: bool = True):
        """Pinocchio model of the (extended) arm with the given inertial parameters (nominal if None)."""
        return build_model(self.world.arm, params, extended=extended)

    def plan(self, q0, qd0, qdd0, waypoints, k_init=None) -> list:
        """One certified planning iteration of every world (or a reason why none was found): q0, qd0,
        qdd0 the initial desired states, waypoints the targets of the cost, (nworld, n_q) each or (n_q,)
        for every world (qd0, qdd0 None: zeros); k_init None or (nworld, n_q) in [-1, 1]. Returns a
        PlanResult per world (one world: ``eng.plan(...)[0]``); each k is re-checked on all its world's
        rows. The sets are recomputed from these states (``bounds`` then reads them)."""
        self._ready = self._collision_built = False
        out = self.planner.plan(q0, qd0, qdd0, waypoints, k_init)
        self._state = self.planner.state
        self._ready = not self.planner.arena_faults()
        return out

    def close(self):
        """Stop the solve pool's worker processes (if any)."""
        if self.pool is not None:
            self.pool.close()
            self.pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class EngineBatch(Engine):
    """Deprecated: :class:`Engine` takes a batch of worlds itself (a DeprecationWarning)."""

    def __init__(self, worlds, *args, **kw):
        warnings.warn(
            "EngineBatch is deprecated: Engine(worlds, ...) plans a batch of worlds", DeprecationWarning, stacklevel=2
        )
        super().__init__(worlds, *args, **kw)
