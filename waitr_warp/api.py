"""Python API for use inside other planners: :class:`Engine` (one world) and :class:`EngineBatch`
(many worlds at once). The README's section "Python API" has runnable examples (executed by
tests/test_docs.py). Every argument is checked (:mod:`waitr_warp.api_checks`): a bad one raises
InputError, a ValueError naming it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import warp as wp

from waitr_warp import api_checks as AC
from waitr_warp import checks
from waitr_warp.errors import InputError
from waitr_warp.kernels import layout as L
from waitr_warp.kernels import pz_program as prog
from waitr_warp.kernels.pz import vec9d
from waitr_warp.model.pinocchio_model import build_model
from waitr_warp.model.robot import InertialParams
from waitr_warp.options import PLANNER
from waitr_warp.planning.planner import BatchPlanner, PlanResult, WaitrPlanner
from waitr_warp.reachability import reach as R
from waitr_warp.scenes.scenario import World, load_scenario


def _device(device) -> str:
    """The Warp device alias of ``device`` ("cpu", "cuda", "cuda:N"); InputError naming it otherwise."""
    if not isinstance(device, str):
        raise InputError(AC.API, "device", device, "expected cpu, cuda or cuda:N")
    try:
        return checks.resolve_device(device, "device")
    except InputError as e:
        raise InputError(AC.API, "device", device, e.reason) from None


@dataclass
class Bounds:
    """Per-interval bounds: lo, hi of shape (n_t, n) and the interval times (n_t, 2) [s]."""

    lo: np.ndarray
    hi: np.ndarray
    times: np.ndarray


class Engine:
    """The reachability engine and planner of one world.

    Args:
        world: a World (see :func:`waitr_warp.scenes.scenario.load_scenario`).
        device: Warp device ("cpu", "cuda", "cuda:N"). contact: False gives the ARMOUR baseline.
        nmono: PZ term budget, 4 to 64. V_M: override of the controller's Lyapunov bound [J], in (0, 1].
        error_layer: the tracking errors in the PZ-RNEA: "off" (independent radii), "er" (dense
            factors (e, r): assumes |e_j| <= eps_p and |r_j| = |e_dot_j + K_r e_j| <= eps) or "box"
            (dense factors (e, e_dot): |e_j| <= eps_p, |e_dot_j| <= eps_v); see ``reach.make_data``.
        hessian: IPOPT's Hessian, "cost" or "lbfgs". time_limit: budget of one plan [s] (default t_plan).

    Every argument is checked (:mod:`waitr_warp.api_checks`): a bad one raises InputError (a
    ValueError) naming it, before any set is computed.
    """

    def __init__(
        self,
        world: World,
        device: str = "cpu",
        contact: bool = PLANNER.contact,
        nmono: int = PLANNER.nmono,
        V_M: float | None = PLANNER.V_M,
        error_layer: str = PLANNER.error_layer,
        hessian: str = PLANNER.hessian,
        time_limit: float | None = PLANNER.time_limit,
    ):
        self.world = world
        self.error_layer = AC.planner_options(nmono, error_layer, V_M, time_limit, contact)
        self.planner = WaitrPlanner(
            world,
            device=_device(device),
            contact=contact,
            nmono=nmono,
            V_M=V_M,
            error_layer=self.error_layer,
            hessian=hessian,
            time_limit=time_limit,
        )
        self.m, self.d = self.planner.m, self.planner.d
        slots = (
            [L.Q + j for j in range(7)]
            + [L.QD + j for j in range(7)]
            + [L.TAU + j for j in range(7)]
            + [L.TAU + 7 + j for j in range(7)]
            + [L.WOF, L.WON]
            + [L.CON + c for c in range(L.NCON)]
        )
        self._slots = wp.array(np.array(slots, np.int32), dtype=wp.int32, device=self.m.device)
        n_t, ns = self.d.n_t, len(slots)
        dev = self.m.device
        self._x = wp.zeros(self.m.n_q, dtype=wp.float64, device=dev)
        self._val = wp.zeros((n_t, ns), dtype=vec9d, device=dev)
        self._rad = wp.zeros((n_t, ns), dtype=vec9d, device=dev)
        self._grad = wp.zeros((n_t, ns, self.m.n_q), dtype=vec9d, device=dev)
        self._ready = False

    @classmethod
    def from_scenario(cls, path: str | Path, **kw) -> "Engine":
        return cls(load_scenario(path), **kw)

    def reachable_sets(self, q0, qd0=None, qdd0=None):
        """Compute every set of one iteration from the initial desired state (n_q,) each [rad, rad/s,
        rad/s^2] (qd0, qdd0 None: zeros)."""
        n = self.m.n_q
        q0 = AC.real_array("q0", q0, (n,))
        qd0 = None if qd0 is None else AC.real_array("qd0", qd0, (n,))
        qdd0 = None if qdd0 is None else AC.real_array("qdd0", qdd0, (n,))
        self._ready = False
        R.reach_all(self.m, self.d, q0, qd0, qdd0)
        self._ready = True

    def bounds(self, k) -> dict:
        """Bounds at trajectory parameter k in [-1, 1]^n_q, per time interval: every term of the
        sets is in them (the independent radius, the dense error layer's part at k, the rounding of
        the evaluation), so every state the layer's assumptions allow lies inside.

        Returns {"q", "qd", "tau" (nominal input torque), "tau_mismatch", "wrench" (f_o, n_o in the
        contact frame), "constraints" (NCON columns, see reach.CONSTRAINT_NAMES)}: Bounds each.
        """
        if not self._ready:
            raise RuntimeError("call reachable_sets(q0, qd0, qdd0) first")
        k = AC.k_rows("k", k, (self.m.n_q,))
        self._x.assign(k)
        wp.launch(
            prog.slice_slots,
            dim=(self.d.n_t, self._slots.shape[0]),
            device=self.m.device,
            inputs=[self.d.arena, self._slots, self._x, self._val, self._rad, self._grad],
        )
        val, rad = self._val.numpy(), self._rad.numpy()
        times = R.interval_times(self.m, self.d)

        def scalar(a, b):
            v, r = val[:, a:b, 0], rad[:, a:b, 0]
            return Bounds(v - r, v + r, times)

        w = np.concatenate([val[:, 28, :3], val[:, 29, :3]], axis=1)
        wr = np.concatenate([rad[:, 28, :3], rad[:, 29, :3]], axis=1)
        return {
            "q": scalar(0, 7),
            "qd": scalar(7, 14),
            "tau": scalar(14, 21),
            "tau_mismatch": scalar(21, 28),
            "wrench": Bounds(w - wr, w + wr, times),
            "constraints": scalar(30, 30 + L.NCON),
        }

    def pinocchio_model(self, params: InertialParams | None = None, extended: bool = True):
        """Pinocchio model of the (extended) arm with the given inertial parameters (nominal if None)."""
        return build_model(self.world.arm, params, extended=extended)

    def plan(self, q0, qd0, qdd0, waypoint, k_init=None) -> PlanResult:
        """One certified planning iteration (or a reason why none was found): q0, qd0, qdd0 the
        initial desired state, waypoint the target of the cost, (n_q,) each; k_init None or (n_q,)
        in [-1, 1]. The sets of ``reachable_sets`` are recomputed from this state."""
        self._ready = False
        return self.planner.plan(q0, qd0, qdd0, waypoint, k_init)


class EngineBatch:
    """The reachability engine and planner of a batch of worlds (one launch per stage for all).

    Args:
        worlds: World objects sharing the arm (kinematics, tray, object), the controller settings
            and t_plan / t_final / n_intervals; each has its own obstacles, [Delta] and k_range.
        device, contact, nmono, V_M: as for :class:`Engine`. time_limit: budget of one batched
            iteration [s] (default t_plan). max_obstacles: obstacle slots per world (default the most).
        solver_procs: > 0 solves the worlds' NLPs in that many worker processes (the engine owns the
            pool; ``close()`` or ``with`` stops it), 0 in threads one after another.
    """

    def __init__(
        self,
        worlds,
        device: str = "cpu",
        contact: bool = PLANNER.contact,
        nmono: int = PLANNER.nmono,
        V_M: float | None = PLANNER.V_M,
        time_limit: float | None = PLANNER.time_limit,
        max_obstacles: int | None = None,
        solver_procs: int = 0,
        error_layer: str = PLANNER.error_layer,
        hessian: str = PLANNER.hessian,
    ):
        self.pool = None
        self.error_layer = AC.planner_options(nmono, error_layer, V_M, time_limit, contact)
        AC.int_option("solver_procs", solver_procs, 0, 256)
        if max_obstacles is not None:
            AC.int_option("max_obstacles", max_obstacles, 0, 100_000)
        device = _device(device)
        if solver_procs:
            from waitr_warp.planning.solve_pool import SolvePool

            self.pool = SolvePool(solver_procs)
        try:
            self.planner = BatchPlanner(
                worlds,
                device=device,
                contact=contact,
                nmono=nmono,
                V_M=V_M,
                time_limit=time_limit,
                max_obstacles=max_obstacles,
                pool=self.pool,
                error_layer=self.error_layer,
                hessian=hessian,
            )
        except BaseException:
            self.close()
            raise
        self.worlds = self.planner.worlds
        self.m, self.d = self.planner.m, self.planner.d

    @property
    def nworld(self) -> int:
        return self.planner.nworld

    def reachable_sets(self, q0, qd0=None, qdd0=None):
        """Every set of one iteration of every world: (nworld, n_q) each (or (n_q,) for all)."""
        nw, n = self.nworld, self.m.n_q
        R.reach_all(
            self.m,
            self.d,
            AC.state_rows("q0", q0, nw, n),
            AC.state_rows("qd0", qd0, nw, n, True),
            AC.state_rows("qdd0", qdd0, nw, n, True),
        )

    def constraint_sup(self) -> np.ndarray:
        """(nworld, n_t, NCON) sup over the whole box K of every constraint row (<= 0: holds for every k)."""
        return self.d.con_sup.numpy().reshape(self.nworld, self.d.n_t, L.NCON)

    def constraints(self, K) -> np.ndarray:
        """(nworld, n_t, NCON) sup of every constraint row of world w at K[w] (K: (nworld, n_q) in [-1, 1])."""
        K = AC.k_rows("K", K, (self.nworld, self.m.n_q))
        v, _ = (
            self.planner.recheck_con(K)
            if self.planner.contact
            else R.ConstraintSlicer(self.m, self.d, np.arange(self.d.n_rows * L.NCON, dtype=np.int32), nx=self.nworld)(K)
        )
        return v.reshape(self.nworld, self.d.n_t, L.NCON)

    def plan(self, q0, qd0, qdd0, waypoints, k_init=None) -> list:
        """One certified planning iteration of every world: a PlanResult per world."""
        return self.planner.plan(q0, qd0, qdd0, waypoints, k_init)

    def close(self):
        """Stop the solve pool's worker processes (if any)."""
        if self.pool is not None:
            self.pool.close()
            self.pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
