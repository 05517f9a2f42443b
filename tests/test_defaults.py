"""One place for a default (issue 22, item 2): :mod:`waitr_warp.options`.

(a) the options dataclass is frozen, checks its fields, and every field's default is the value the
    signatures had before the options existed (hard-coded here: the contract; changing one is a
    behaviour change);
(b) an :mod:`ast` scan of waitr_warp/: no function signature, dataclass field or ``typer.Option``
    types a literal default for an option that lives in options.py; the default must name it
    (``PLANNER.nmono``, ``REACH_NMONO``, ...) or be None (use the options / the world's). The
    deliberate exceptions are listed in :data:`EXCEPTIONS` with the reason;
(c) ``dense_err=`` is still accepted as the deprecated alias of ``error_layer=`` (by the public Engine).
"""

from __future__ import annotations

import ast
import dataclasses
import math
from pathlib import Path

import pytest

from waitr_warp import options as O
from waitr_warp.errors import InputError

ROOT = Path(__file__).resolve().parents[1]

#: the defaults the signatures typed before options.py (the planners, the engines, TrialConfig, the CLI);
#: error_layer "off" was dense_err=False in the planners (the same setting)
OLD_PLANNER_DEFAULTS = {
    "nmono": 8,
    "error_layer": "off",
    "hessian": "cost",
    "V_M": None,
    "time_limit": None,
    "margin": 1e-6,
    "end_weight": 1.0,
    "contact": True,
    "solver": "ipopt",
}


def test_planner_options_frozen_and_defaults_are_the_old_ones():
    assert dataclasses.is_dataclass(O.PlannerOptions)
    assert O.PlannerOptions.__dataclass_params__.frozen
    fields = {f.name: f.default for f in dataclasses.fields(O.PlannerOptions)}
    assert fields == OLD_PLANNER_DEFAULTS
    assert dataclasses.asdict(O.PLANNER) == OLD_PLANNER_DEFAULTS
    with pytest.raises(dataclasses.FrozenInstanceError):
        O.PLANNER.nmono = 16
    # the named constants of the lower layers and the scenes, as they were typed
    assert O.REACH_NMONO == 16  # reach.make_data(nmono=16)
    assert O.ARENA_NMONO == 32  # arena.make_arena(nmono=32)
    assert O.K_RANGE == math.pi / 72  # scenario.PlannerSettings().k_range, straight_line.DEFAULT_K_RANGE
    assert O.MAX_TILT_DEG == 17.0  # scenes.worlds, the roadmap HLP, waitr worlds --max-tilt


def test_signatures_take_their_defaults_from_options():
    import inspect

    from waitr_warp.api import Engine
    from waitr_warp.planning.planner import Planner
    from waitr_warp.reachability.arena import make_arena
    from waitr_warp.reachability.reach import make_data
    from waitr_warp.scenes.scenario import load_scenario
    from waitr_warp.trials.run import TrialConfig

    ps = inspect.signature(TrialConfig).parameters
    for name, old in OLD_PLANNER_DEFAULTS.items():
        if name in ps:
            assert ps[name].default == old, name
    assert dataclasses.asdict(TrialConfig().planner_options()) == OLD_PLANNER_DEFAULTS
    # the planner takes one resolved PlannerOptions (no loose option keywords); the Engine resolves its keywords
    assert inspect.signature(Planner).parameters["options"].default is O.PLANNER
    assert not set(OLD_PLANNER_DEFAULTS) & set(inspect.signature(Planner).parameters)
    assert Engine(load_scenario("scenarios/default.toml")).options == O.PLANNER
    assert inspect.signature(make_data).parameters["nmono"].default == 16
    assert inspect.signature(make_data).parameters["error_layer"].default == "off"
    assert inspect.signature(make_arena).parameters["nmono"].default == 32


@pytest.mark.parametrize(
    "kw,name",
    [
        (dict(nmono=1), "nmono"),
        (dict(nmono=5000), "nmono"),
        (dict(nmono=8.0), "nmono"),
        (dict(error_layer="keyed"), "error_layer"),
        (dict(hessian="exact"), "hessian"),
        (dict(V_M=0.0), "V_M"),
        (dict(time_limit=-1.0), "time_limit"),
        (dict(contact="yes"), "contact"),
    ],
)
def test_planner_options_check_their_ranges(kw, name):
    with pytest.raises(InputError, match=name):
        O.PlannerOptions(**kw)


def test_planner_options_accept_the_documented_values():
    o = O.PlannerOptions(nmono=10, error_layer="er", hessian="lbfgs", V_M=0.015, time_limit=5.0, contact=False)
    assert o.check() == "er"
    assert O.PlannerOptions(error_layer=True).error_layer == "er" and O.PlannerOptions(error_layer=False).error_layer == "off"


def test_nmono_ranges_public_and_arena():
    """The public faces' term budget (4 to 64, ``check()``) is narrower than what the planner runs (the
    arena's 2 to 4096: stress tests of the truncation)."""
    from waitr_warp import api_checks as AC

    o = O.PlannerOptions(nmono=3)  # the arena holds it
    assert o.check(AC.ARENA_NMONO_RANGE) == "off"
    with pytest.raises(InputError, match="nmono"):
        o.check()


#: the controller's knobs as they were typed before ControllerOptions: V_M=None (trials/run.py, sim/segment.py
#: make_tracker), |r| unchecked (eps_r=np.inf, BatchTracker), 1e-12 (the kernel's ||r|| floor, control_fast's
#: P_RMIN), robust=True (RobustController, FastRobustController, BatchTracker), graph "unroll" (BatchTracker)
OLD_CONTROLLER_DEFAULTS = {"V_M": None, "check_r": False, "r_min": 1e-12, "robust": True, "graph": "unroll"}


def test_controller_options_frozen_and_defaults_are_the_old_ones():
    assert O.ControllerOptions.__dataclass_params__.frozen
    assert {f.name: f.default for f in dataclasses.fields(O.ControllerOptions)} == OLD_CONTROLLER_DEFAULTS
    assert dataclasses.asdict(O.CONTROLLER) == OLD_CONTROLLER_DEFAULTS
    with pytest.raises(dataclasses.FrozenInstanceError):
        O.CONTROLLER.robust = False


@pytest.mark.parametrize(
    "kw,name",
    [
        (dict(V_M=-1.0), "V_M"),
        (dict(check_r=1), "check_r"),
        (dict(r_min=-1e-9), "r_min"),
        (dict(r_min=0.1), "r_min"),
        (dict(robust="no"), "robust"),
        (dict(graph="loop"), "graph"),
    ],
)
def test_controller_options_check_their_ranges(kw, name):
    with pytest.raises(InputError, match=name):
        O.ControllerOptions(**kw)


def test_controller_options_resolved_once_per_trial():
    """A trial's options (ControllerOptions.for_trial): its V_M override and |r| checked under "er" only;
    the trial's bounds and its controller follow them."""
    import math

    from waitr_warp.scenes.scenario import load_scenario

    world = load_scenario(ROOT / "scenarios" / "default.toml")

    from waitr_warp.kernels.robust import P_RMIN, P_VM
    from waitr_warp.trials.run import TrialConfig, make_controller, tracking_bounds, tracking_eps_r

    cfg = TrialConfig(V_M=0.004, error_layer="er")
    opts = O.ControllerOptions.for_trial(cfg)
    assert opts == O.ControllerOptions(V_M=0.004, check_r=True)
    cs = world.controller.with_V_M(0.004)
    assert tracking_eps_r(world, cfg) == (cs.eps, cs.K_r) and tracking_bounds(world, cfg)[:2] == (cs.eps_p, cs.eps_v)
    assert math.isinf(tracking_eps_r(world, TrialConfig())[0])
    ctrl, _ = make_controller(world, world.arm.nominal, opts)
    assert ctrl.prm[0, P_VM] == 0.004 and ctrl.prm[0, P_RMIN] == O.CONTROLLER.r_min
    with pytest.raises(TypeError, match="ControllerOptions"):
        make_controller(world, world.arm.nominal, 0.004)


def test_controller_signatures_name_the_options():
    """The controller's constructors and builders take ControllerOptions (default: O.CONTROLLER) and no
    loose default of their own for its knobs (None: the options')."""
    import inspect

    from waitr_warp.sim.segment import BatchTracker, make_tracker
    from waitr_warp.tracking.control import BatchController
    from waitr_warp.trials.run import make_controller

    for fn in (BatchController, BatchTracker, make_tracker, make_controller):
        ps = inspect.signature(fn).parameters
        assert ps["options"].default is O.CONTROLLER, fn.__name__
        for name in ("robust", "graph", "eps_r", "V_M"):
            if name in ps:
                assert ps[name].default is None, (fn.__name__, name)


# --- (b) the ast scan --------------------------------------------------------------------------------

#: parameter / field names whose default lives in options.py, and the names a default may take
OPTION_NAMES = {
    "nmono",
    "error_layer",
    "dense_err",
    "hessian",
    "V_M",
    "time_limit",
    "end_weight",
    "k_range",
    "max_tilt_deg",
    # ControllerOptions
    "check_r",
    "r_min",
    "robust",
    "graph",
    "eps_r",
}
#: not scanned, although PlannerOptions has them: other quantities of the same name ("margin": the HLPs' and
#: the geometry's clearances [m], the mass-bound margin of tracking.control; "max_tilt": the monitor's
#: measured tilt [rad]); the planners' margin is checked by test_signatures_take_their_defaults_from_options

#: (file, function or class, parameter): a literal default kept on purpose, with the reason
EXCEPTIONS = {
    ("waitr_warp/armtd/model.py", "ArmtdSettings", "nmono"): "ARMTD's own JRS term budget (the Fetch, not the PZ planner)",
    ("waitr_warp/bench/tightness.py", "wrench_tightness", "V_M"): (
        "the tightness study's own V_M (the ControllerSettings default 1e-3), not an override"
    ),
    ("waitr_warp/scenes/scenario.py", "ControllerSettings", "V_M"): (
        "the world's [controller] V_M, the one place that default lives; PlannerOptions.V_M is an override"
    ),
    ("waitr_warp/planning/nlp.py", "__init__", "end_weight"): (
        "the NLP alone has no end term (ARMTD passes 0.0); the planners always pass their end_weight"
    ),
    ("waitr_warp/reachability/arena.py", "make_arena", "dense_err"): (
        "the arena's bool (a dense error block or none), below the layer's name; make_data passes it"
    ),
    ("waitr_warp/reachability/reach.py", "ReachData", "dense_err"): (
        "the kernels' data field ('' off, 'er', 'box'), set by make_data from error_layer"
    ),
}


def _is_literal(node) -> bool:
    """A default typed in place: a number, a string, a bool, or a tuple / unary minus / arithmetic of them."""
    if isinstance(node, ast.Constant):
        return node.value is not None  # None: "use the options / the world's"
    if isinstance(node, ast.UnaryOp):
        return _is_literal(node.operand)
    if isinstance(node, ast.Tuple):
        return any(_is_literal(e) for e in node.elts)
    if isinstance(node, ast.BinOp):  # math.pi / 72, (x,) * 7
        return _has_constant(node)
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "str":
        return all(_is_literal(a) for a in node.args)
    return False


def _has_constant(node) -> bool:
    return any(
        isinstance(n, ast.Constant) and n.value is not None and not isinstance(n.value, bool) for n in ast.walk(node)
    ) and not any(isinstance(n, ast.Name) and n.id.isupper() for n in ast.walk(node))


def _option_default(call):
    """The default of a ``typer.Option(default, ...)`` call, else None."""
    if isinstance(call, ast.Call) and isinstance(call.func, ast.Attribute) and call.func.attr == "Option" and call.args:
        return call.args[0]
    return None


def _defaults(tree):
    """(owner, name, default node) of every function parameter and dataclass-like class field."""
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            a = node.args
            pos = a.posonlyargs + a.args
            for arg, d in zip(pos[len(pos) - len(a.defaults) :], a.defaults):
                yield node.name, arg.arg, d
            for arg, d in zip(a.kwonlyargs, a.kw_defaults):
                if d is not None:
                    yield node.name, arg.arg, d
        elif isinstance(node, ast.ClassDef):
            for st in node.body:
                if isinstance(st, ast.AnnAssign) and isinstance(st.target, ast.Name) and st.value is not None:
                    yield node.name, st.target.id, st.value


def _offenders():
    out = []
    for path in sorted((ROOT / "waitr_warp").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel == "waitr_warp/options.py":
            continue
        for owner, name, d in _defaults(ast.parse(path.read_text())):
            if name not in OPTION_NAMES or (rel, owner, name) in EXCEPTIONS:
                continue
            d = _option_default(d) or d
            if _is_literal(d):
                out.append(f"{rel}: {owner}({name}={ast.unparse(d)})")
    return out


def test_no_literal_option_defaults_outside_options():
    bad = _offenders()
    assert not bad, "literal defaults of options (name them from waitr_warp.options):\n" + "\n".join(bad)


def test_the_scan_sees_a_literal():
    tree = ast.parse("def f(nmono: int = 8, error_layer='off', V_M=None, k_range=math.pi / 72, hessian=PLANNER.hessian): pass")
    found = {name for _, name, d in _defaults(tree) if _is_literal(d)}
    assert found == {"nmono", "error_layer", "k_range"}


def test_exceptions_still_exist():
    """Every listed exception still names a literal default (a stale entry would hide nothing)."""
    for rel, owner, name in EXCEPTIONS:
        hits = [d for o, n, d in _defaults(ast.parse((ROOT / rel).read_text())) if (o, n) == (owner, name)]
        assert hits and _is_literal(_option_default(hits[0]) or hits[0]), (rel, owner, name)


# --- (c) the alias -------------------------------------------------------------------------------------


def test_dense_err_is_a_deprecated_alias_of_error_layer():
    assert O.error_layer_alias("er", None, "f") == "er"
    with pytest.warns(DeprecationWarning, match="dense_err"):
        assert O.error_layer_alias(O.PLANNER.error_layer, "box", "f") == "box"
    with pytest.warns(DeprecationWarning), pytest.raises(TypeError, match="disagree"):
        O.error_layer_alias("er", "box", "f")


def test_engine_takes_dense_err_as_the_alias():
    from waitr_warp.api import Engine
    from waitr_warp.scenes.scenario import load_scenario

    w = load_scenario("scenarios/default.toml")
    with pytest.warns(DeprecationWarning, match="dense_err"):
        eng = Engine(w, dense_err="box")
    assert eng.options.error_layer == "box" and eng.d.dense_err == "box"
    with pytest.warns(DeprecationWarning), pytest.raises(TypeError, match="disagree"):
        Engine(w, error_layer="er", dense_err="box")
    with pytest.warns(DeprecationWarning), pytest.raises(TypeError, match="disagree"):
        Engine(w, options=O.PlannerOptions(error_layer="er"), dense_err="box")
