"""The planner's and the controller's options and their defaults, in one place (issue 22, item 2).

:class:`PlannerOptions` holds the planner-side knobs: the planner (``planning.planner.Planner``) takes
one resolved object, the engine (``api.Engine``) resolves its keyword arguments into one, a trial
(``TrialConfig.planner_options()``) and the command line produce one. :class:`ControllerOptions` holds the
tracking controller's (``BatchController``, ``BatchTracker``, a trial's ``PlanTracker``), resolved once per
trial (``ControllerOptions.for_trial``). Each field's default is the only place that default lives: a
signature elsewhere names it as ``PLANNER.<field>`` / ``CONTROLLER.<field>`` (tests/test_defaults.py
fails on a literal).
Numbers that differ on purpose (the lower layers' term budgets) are named constants below, each
with the reason it differs.

The ranges are :mod:`waitr_warp.api_checks`': ``PlannerOptions(...)`` checks every field and raises
InputError (a ValueError) naming it; nmono there is checked against what the arena holds
(``ARENA_NMONO_RANGE``, the planner's own range: stress tests of the truncation), and the public faces
(Engine, TrialConfig, the command line) call :meth:`PlannerOptions.check` with the narrower
``NMONO_RANGE``. The error layer is stored normalised ("off", "er", "box"; True means "er").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from waitr_warp import api_checks as AC
from waitr_warp.errors import InputError


@dataclass(frozen=True)
class PlannerOptions:
    """The planner's options (defaults: the protocol's WAITR planner on the CPU)."""

    #: PZ term budget (centre included), an int in ``api_checks.NMONO_RANGE`` (4 to 64): 8 suits k
    #: ranges of a few degrees; larger k ranges keep more k-monomials sliceable with 16-32
    nmono: int = 8
    #: tracking errors in the PZ-RNEA, one of ``api_checks.ERROR_LAYERS``: "off" (independent radii),
    #: "er" (dense (e, r) factors) or "box" (dense (e, e_dot) factors); see ``reach.make_data``
    error_layer: str = "off"
    #: IPOPT's Hessian, one of ``api_checks.HESSIAN_MODES``: "cost" or "lbfgs"
    hessian: str = "cost"
    #: override of the controller's Lyapunov bound V_M [J] in ``api_checks.V_M_RANGE``; None keeps the
    #: world's ``[controller] V_M``
    V_M: float | None = None
    #: wall-time budget of one planning iteration [s] in (0, 3600]; None: the world's t_plan
    time_limit: float | None = None
    #: constraint back-off [-]: IPOPT is asked for h <= -margin, the re-check needs h <= 0
    margin: float = 1e-6
    #: weight of the end-state term of the planner's cost [-]
    end_weight: float = 1.0
    #: True: WAITR (contact constraints), False: ARMOUR (none)
    contact: bool = True
    #: the NLP solver, one of ``api_checks.SOLVERS``: "ipopt" (per world on the host, the reference) or
    #: "device" (batched SQP + interior-point QPs on the Warp device, ``planning.device_solver``)
    solver: str = "ipopt"

    def __post_init__(self):
        object.__setattr__(self, "error_layer", self.check(AC.ARENA_NMONO_RANGE))

    def check(self, nmono_range=AC.NMONO_RANGE) -> str:
        """Every field in its range (InputError naming it); returns the normalised error layer."""
        if self.solver not in AC.SOLVERS:
            raise InputError(AC.API, "solver", self.solver, f"expected one of {', '.join(AC.SOLVERS)}")
        if self.hessian not in AC.HESSIAN_MODES:
            raise InputError(AC.API, "hessian", self.hessian, f"expected one of {', '.join(AC.HESSIAN_MODES)}")
        return AC.planner_options(self.nmono, self.error_layer, self.V_M, self.time_limit, self.contact, nmono_range)


#: the defaults, for signatures: ``nmono: int = PLANNER.nmono``
PLANNER = PlannerOptions()


@dataclass(frozen=True)
class DeviceSolverSettings:
    """The device NLP solver's fixed iteration counts and penalties (``planning.device_solver``; docs/device_solver.md)."""

    #: SQP (trust-region) iterations per solve: each slices every world's rows once at its trial point
    sqp_iterations: int = 30
    #: further SQP iterations, run only while a world still moves (CUDA: one check after sqp_iterations)
    sqp_extra: int = 20
    #: a second solve from the cost's minimiser in the box; each world keeps the better feasible answer
    second_start: bool = True
    #: interior-point iterations per QP at most (Mehrotra; it stops early at mu < 1e-15)
    ip_iterations: int = 25
    #: l-inf penalty weight of the scaled violation (rows scaled to unit gradient norm in k)
    rho: float = 10.0
    #: initial and largest trust radius |d|_inf in k
    delta0: float = 0.5
    delta_max: float = 2.0
    #: threads per world of the QP kernel (``wp.launch_tiled``: the world's rows strided over the block, tile
    #: reductions); every kernel of the solver's module launches with it (one compiled module). The CPU runs 1.
    #: 1 until the GPU confirms 64 (docs/device_solver.md, "Rows over a block of threads")
    block_dim: int = 1


DEVICE_SOLVER = DeviceSolverSettings()

#: ``reach.make_data``'s term budget when a caller names none: the lower layer's own default, wider than
#: the planner's (its direct users, the tests and the benchmark stages, slice the authors' larger k
#: ranges, which keep more k-monomials with 16 terms)
REACH_NMONO = 16
#: ``arena.make_arena``'s term budget when a caller names none: the arena alone (stress tests of the
#: truncation, tests/test_faults.py); every planner path passes its own
ARENA_NMONO = 32


def error_layer_alias(error_layer, dense_err, where: str):
    """The error layer a caller asked for, under its name ``error_layer`` or its deprecated alias
    ``dense_err`` (the earlier name of the same setting; a DeprecationWarning). Both given and
    different: TypeError."""
    if dense_err is None:
        return error_layer
    import warnings

    warnings.warn(f"{where}: dense_err= is deprecated, use error_layer=", DeprecationWarning, stacklevel=3)
    if error_layer != PLANNER.error_layer and error_layer != dense_err:
        raise TypeError(f"{where}: error_layer={error_layer!r} and its alias dense_err={dense_err!r} disagree")
    return dense_err


#: half-width of the trajectory parameter box K of every joint [rad] (WAITR Sec. V-B.2: pi/72 in simulation):
#: ``PlannerSettings().k_range`` is 7 of it, the straight-line HLP's step and the bench's tightness use it
K_RANGE = math.pi / 72
#: largest tilt of the tray's contact normal from world up at a random world's start and goal [deg], in (0, 90]
#: (the "tray level" poses; ``waitr worlds --max-tilt``, scenes.worlds, the roadmap HLP's poses)
MAX_TILT_DEG = 17.0


@dataclass(frozen=True)
class ControllerOptions:
    """The tracking controller's options (issue 22, item 2): the knobs of
    :class:`waitr_warp.tracking.control.BatchController`, :class:`waitr_warp.sim.segment.BatchTracker` and a
    trial's :class:`waitr_warp.trials.run.PlanTracker`; a trial resolves them once
    (:meth:`for_trial`). The gains and V_M themselves are the world's ``[controller]`` (ControllerSettings)."""

    #: override of the controller's Lyapunov bound V_M [J] (the trial's ``PlannerOptions.V_M``: the planner
    #: and the controller hold the same bound); None keeps the world's ``[controller] V_M``
    V_M: float | None = None
    #: also check |r_j| = |e_dot_j + K_r e_j| <= eps (the dense (e, r) error layer's assumption, ARMOUR eq. 10)
    #: besides |e| <= eps_p, |e_dot| <= eps_v
    check_r: bool = False
    #: ||r|| [rad/s] at or below which the robust input v is 0 (its direction r / ||r|| is undefined there)
    r_min: float = 1e-12
    #: False drops v (the nominal passivity controller: a weakened controller, for tests that must fail)
    robust: bool = True
    #: the CUDA graph of a BatchTracker segment, one of :data:`GRAPH_MODES`: "unroll" (nsteps steps in one
    #: graph) or "while" (one step under ``wp.capture_while``); ignored on CPU
    graph: str = "unroll"

    def __post_init__(self):
        if self.V_M is not None:
            AC.float_option("V_M", self.V_M, *AC.V_M_RANGE, lo_open=False, unit="J")
        if not isinstance(self.check_r, bool):
            raise InputError(AC.API, "ControllerOptions.check_r", self.check_r, "expected a bool")
        if not isinstance(self.robust, bool):
            raise InputError(AC.API, "ControllerOptions.robust", self.robust, "expected a bool")
        if not (isinstance(self.r_min, (int, float)) and 0.0 <= self.r_min < 1e-3):
            raise InputError(AC.API, "ControllerOptions.r_min", self.r_min, "expected a number in [0, 1e-3) rad/s")
        if self.graph not in GRAPH_MODES:
            raise InputError(AC.API, "ControllerOptions.graph", self.graph, f"expected one of {', '.join(GRAPH_MODES)}")

    @classmethod
    def for_trial(cls, cfg) -> "ControllerOptions":
        """A trial's options from its TrialConfig: its V_M override, and |r| checked under the "er" layer."""
        return cls(V_M=cfg.V_M, check_r=(cfg.error_layer == "er"))

    def settings(self, controller):
        """The world's ControllerSettings ``controller`` with this V_M override applied."""
        return controller.with_V_M(self.V_M)

    def eps_r(self, controller) -> float:
        """The bound on |r_j| [rad/s] these options check with the (overridden) settings: eps, or inf."""
        return float(self.settings(controller).eps) if self.check_r else math.inf


#: the CUDA graph modes of a BatchTracker segment
GRAPH_MODES = ("unroll", "while")
#: the defaults, for signatures: ``robust: bool = CONTROLLER.robust``
CONTROLLER = ControllerOptions()
