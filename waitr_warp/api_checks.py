"""Checks of the values an importer passes to the engine (:mod:`waitr_warp.api`, the planners).

Each check raises :class:`~waitr_warp.errors.InputError` (a ValueError) naming ``<api>``, the
argument and the value, before any set is computed: a plan is never computed from a NaN, a wrongly
shaped array or a value outside its documented range. The ranges are the command line's
(:mod:`waitr_warp.checks`), so a value the CLI refuses is refused here too.
"""

from __future__ import annotations

import math

import numpy as np

from waitr_warp import checks
from waitr_warp.errors import InputError

API = "<api>"

#: largest |angle| [rad] (and |rate| [rad/s, rad/s^2]) of a state or waypoint: beyond it float64
#: cannot resolve the angle (the ulp of 1e4 is 1.8e-12 rad; cos/sin of 1e20 rad are meaningless)
Q_ABS_MAX = checks.Q_ABS_MAX
#: PZ term budget (centre included) of the engine, the command line and a trial: 4 to 64 (fewer
#: truncates nearly every term into the radii, more costs memory and time for nothing measured)
NMONO_RANGE = (4, 64)
#: what the arena itself can hold (reachability.arena.make_arena; a factor PZ has 2 terms): the
#: planners' lower layer accepts it, for stress tests of the truncation (tests/test_faults.py)
ARENA_NMONO_RANGE = (2, 4096)
#: tracking-error layers of the PZ-RNEA: "off" (independent radii), "er", "box" (dense, reach.make_data)
ERROR_LAYERS = ("off", "er", "box")
#: V_M [J]: [lo, hi] as controller.V_M in a scenario and --v-m on the command line (checks.V_M_RANGE)
V_M_RANGE = checks.V_M_RANGE


def real_array(name: str, value, shape: tuple, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """``value`` as a float64 array of exactly ``shape``, real, finite and within [lo, hi] (|x| <=
    :data:`Q_ABS_MAX` when no range is given); InputError naming ``name`` otherwise."""
    try:
        a = np.asarray(value)
    except Exception as e:  # noqa: BLE001 - ragged lists and the like
        raise InputError(API, name, value, f"not an array of numbers ({e})") from None
    if a.dtype == object or not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise InputError(API, name, value, f"expected real numbers, got dtype {a.dtype}")
    if a.shape != tuple(shape):
        raise InputError(API, name, value, f"expected shape {tuple(shape)}, got {a.shape}")
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise InputError(API, name, value, "must be finite (no NaN or inf)")
    if lo is None and hi is None:
        lo, hi = -Q_ABS_MAX, Q_ABS_MAX
    if lo is not None and np.any(a < lo):
        raise InputError(API, name, value, f"every entry must be >= {lo:g}")
    if hi is not None and np.any(a > hi):
        raise InputError(API, name, value, f"every entry must be <= {hi:g}")
    return a


def state_rows(name: str, value, nworld: int, n: int, default_zero: bool = False) -> np.ndarray:
    """A per-world state (n,) for every world or (nworld, n), finite, |x| <= Q_ABS_MAX -> (nworld, n)."""
    if value is None and default_zero:
        return np.zeros((nworld, n))
    try:
        nd = np.ndim(value)
    except Exception:  # noqa: BLE001 - ragged: real_array says why
        nd = -1
    shape = (n,) if nd == 1 else (nworld, n)
    return np.ascontiguousarray(np.broadcast_to(real_array(name, value, shape), (nworld, n)))


def k_rows(name: str, value, shape: tuple) -> np.ndarray:
    """A trajectory parameter array of ``shape``, finite, in [-1, 1]."""
    return real_array(name, value, shape, -1.0, 1.0)


def int_option(name: str, value, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(API, name, value, f"expected an integer in [{lo}, {hi}]")
    if not lo <= int(value) <= hi:
        raise InputError(API, name, value, f"must be in [{lo}, {hi}]")
    return int(value)


def float_option(name: str, value, lo: float, hi: float, lo_open: bool = True, unit: str = "") -> float:
    """A finite real in (lo, hi] (or [lo, hi] with ``lo_open=False``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(API, name, value, "expected a number")
    v = float(value)
    u = f" {unit}" if unit else ""
    if not math.isfinite(v) or (v <= lo if lo_open else v < lo) or v > hi:
        raise InputError(API, name, value, f"must be a finite number in {'(' if lo_open else '['}{lo:g}, {hi:g}]{u}")
    return v


def planner_options(nmono, error_layer, V_M, time_limit, contact, nmono_range=NMONO_RANGE) -> str:
    """Check the planner options an importer passes; returns the error layer ("off", "er", "box")."""
    int_option("nmono", nmono, *nmono_range)
    if error_layer is True:
        error_layer = "er"
    elif error_layer is False or error_layer is None or error_layer == "":
        error_layer = "off"
    if error_layer not in ERROR_LAYERS:
        raise InputError(API, "error_layer", error_layer, f"expected one of {', '.join(ERROR_LAYERS)}")
    if V_M is not None:
        float_option("V_M", V_M, *V_M_RANGE, lo_open=False, unit="J")
    if time_limit is not None:
        float_option("time_limit", time_limit, 0.0, 3600.0, unit="s")
    if not isinstance(contact, (bool, np.bool_)):
        raise InputError(API, "contact", contact, "expected True (WAITR) or False (ARMOUR)")
    return error_layer


#: the planners' IPOPT Hessian settings (waitr_warp.planning.nlp.HESSIANS maps them to IPOPT's names)
HESSIAN_MODES = ("cost", "lbfgs")
#: the planners' NLP solvers: IPOPT per world on the host (the reference) or the batched device solver
SOLVERS = ("ipopt", "device")
#: TrialConfig's choices (waitr_warp.trials.run): planners of the Gen3 trials, their HLPs, true parameters
TRIAL_PLANNERS = ("waitr", "armour", "not")
TRIAL_HLPS = ("sl", "graph")
TRUE_PARAMS = ("sample", "nominal")
#: MuJoCo step of a trial [s]: (0, 10 ms]; the protocol's is 1 ms
TIMESTEP_MAX = 0.01
#: caps of a trial's iterations and consecutive failures (the command line's)
MAX_ITERATIONS = checks.MAX_ITERATIONS


def trial_config(cfg) -> None:
    """Check every field of a :class:`~waitr_warp.trials.run.TrialConfig` (InputError naming
    ``TrialConfig.<field>``)."""

    def field(name):
        return f"TrialConfig.{name}"

    def choice(name, options):
        v = getattr(cfg, name)
        if v not in options:
            raise InputError(API, field(name), v, f"expected one of {', '.join(options)}")

    choice("planner", TRIAL_PLANNERS)
    choice("hlp", TRIAL_HLPS)
    choice("true_params", TRUE_PARAMS)
    choice("error_layer", ERROR_LAYERS)
    choice("hessian", HESSIAN_MODES)
    choice("solver", SOLVERS)
    if not isinstance(cfg.device, str):
        raise InputError(API, field("device"), cfg.device, "expected cpu, cuda or cuda:N")
    for name in ("max_failures", "max_iterations"):
        if getattr(cfg, name) is not None:
            int_option(field(name), getattr(cfg, name), 1, MAX_ITERATIONS)
    if cfg.seed is not None:
        int_option(field("seed"), cfg.seed, 0, 2**63 - 1)
    if cfg.goal_tolerance is not None:
        float_option(field("goal_tolerance"), cfg.goal_tolerance, checks.GOAL_TOLERANCE_MIN, math.pi, lo_open=False, unit="rad")
    if cfg.V_M is not None:
        float_option(field("V_M"), cfg.V_M, *V_M_RANGE, lo_open=False, unit="J")
    if cfg.time_limit is not None:
        float_option(field("time_limit"), cfg.time_limit, 0.0, 3600.0, unit="s")
    float_option(field("timestep"), cfg.timestep, 0.0, TIMESTEP_MAX, unit="s")
    int_option(field("nmono"), cfg.nmono, *NMONO_RANGE)
