"""The planner's options and their defaults, in one place (issue 22, item 2).

:class:`PlannerOptions` holds the planner-side knobs: the planner (``planning.planner.Planner``) takes
one resolved object, the engine (``api.Engine``) resolves its keyword arguments into one, a trial
(``TrialConfig.planner_options()``) and the command line produce one. Each field's default is the only
place that default lives: a signature elsewhere names it as ``PLANNER.<field>`` (tests/test_defaults.py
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

    def __post_init__(self):
        object.__setattr__(self, "error_layer", self.check(AC.ARENA_NMONO_RANGE))

    def check(self, nmono_range=AC.NMONO_RANGE) -> str:
        """Every field in its range (InputError naming it); returns the normalised error layer."""
        if self.hessian not in AC.HESSIAN_MODES:
            raise InputError(AC.API, "hessian", self.hessian, f"expected one of {', '.join(AC.HESSIAN_MODES)}")
        return AC.planner_options(self.nmono, self.error_layer, self.V_M, self.time_limit, self.contact, nmono_range)


#: the defaults, for signatures: ``nmono: int = PLANNER.nmono``
PLANNER = PlannerOptions()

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
