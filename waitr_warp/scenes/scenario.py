"""Scenarios: the robot, tray, object, uncertainty, obstacles, start/goal and settings of one world.

:func:`load_scenario` reads either a TOML scenario (schema in ``scenarios/README.md``) or a CSV world
in the WAITR/ARMOUR format (row 1 start q, row 2 goal q, row 3 NaN x 7, then one row per box
obstacle ``cx, cy, cz, Lx, Ly, Lz, NaN``: centre and full side lengths [m] in the base frame). Both go
through the same validation (:func:`validate_world`), which raises :class:`InputError` naming the
file, the field and the value. :func:`world_to_toml` and :func:`world_to_csv` write them back.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from waitr_warp import checks as C
from waitr_warp.checks import GOAL_TOLERANCE
from waitr_warp.errors import InputError
from waitr_warp.model.objects import ObjectSpec, TraySpec
from waitr_warp.model.robot import DEFAULT_ROBOT, ExtendedArm, load_robot
from waitr_warp.model.spatial import inertia_matrix, is_physical_inertia
from waitr_warp.model.uncertainty import InertialIntervals, intervals_from_percent
from waitr_warp.options import K_RANGE
from waitr_warp.scenes import geometry

# --------------------------------------------------------------------------------------------------
# Caps and physical ranges (documented in scenarios/README.md); checked before any expensive work

MAX_FILE_BYTES = 1_000_000  # a scenario or CSV world file; 1000 obstacles take about 80 kB
MAX_OBSTACLES = 1000
MAX_N_INTERVALS = 1000
MAX_ITERATIONS = 100_000
OBJECT_SIZE_RANGE = (0.005, 0.5)  # each side of the object [m]
OBJECT_MASS_RANGE = (0.001, 10.0)  # [kg]
TRAY_SIZE_RANGE = (1e-4, 1.0)  # each side of the tray plate [m]
TRAY_MASS_RANGE = (0.001, 10.0)  # [kg]
MU_RANGE = (0.0, 2.0)  # static friction coefficient, (0, 2]
OBSTACLE_SIZE_MAX = 10.0  # each side [m]
OBSTACLE_CENTER_MAX = 100.0  # |each coordinate| [m]
T_FINAL_MAX = 60.0  # [s]
#: shortest t_plan [s]: MIN_SIM_STEPS simulation steps; t_plan and t_final are whole numbers of steps
T_MIN = C.MIN_SIM_STEPS * C.SIM_TIMESTEP
Q_ABS_MAX = C.Q_ABS_MAX  # |start|, |goal| per joint [rad], before continuous joints are wrapped
#: the tray frame (tray.xyz), and the plate centre, COM and contact point in the gripper frame, lie within
#: this of the gripper frame [m]: about half the Gen3's 0.9 m reach from the shoulder, 3.3x the default 0.15 m
TRAY_REACH = 0.5
CONTROLLER_RANGES = {  # (exclusive lower, inclusive upper); sigma_m must also stay <= sigma_M
    "alpha": (0.0, 1e3),
    "V_M": (0.0, 1.0),
    "K_r": (0.0, 1e3),
    "sigma_m": (0.0, 1e3),
    "sigma_M": (0.0, 1e3),
}
V_M_MIN = C.V_M_RANGE[0]  # [J], inclusive (checks.V_M_RANGE says why)


def check_angles(src: str, label: str, q) -> None:
    """Every finite entry of ``q`` within +-Q_ABS_MAX rad (raise InputError naming ``label[j]``); run
    before :func:`wrap_continuous`, which makes a huge angle look small."""
    a = np.atleast_1d(np.asarray(q, float))
    big = np.flatnonzero(np.isfinite(a) & (np.abs(a) > Q_ABS_MAX))
    if big.size:
        j = int(big[0])
        raise InputError(
            src,
            f"{label}[{j}]",
            float(a[j]),
            f"|angle| must be <= {Q_ABS_MAX:g} rad (float64 keeps it to 1.8e-12 rad there; "
            "continuous joints are wrapped to (-pi, pi])",
        )


def wrap_continuous(arm, q) -> np.ndarray:
    """q with the continuous joints (no position limits) wrapped to (-pi, pi]."""
    q = np.asarray(q, float).copy()
    cont = ~(np.isfinite(arm.lower) & np.isfinite(arm.upper))
    if q.shape == cont.shape and np.all(np.isfinite(q)):
        q[cont] = math.pi - np.mod(math.pi - q[cont], 2 * math.pi)
    return q


# --------------------------------------------------------------------------------------------------
# Data


@dataclass(frozen=True, eq=False)
class Obstacle:
    """An axis-aligned box obstacle in the world (robot base) frame.

    Attributes:
        center: (3,) box centre [m]. size: (3,) full side lengths (Lx, Ly, Lz) [m], all > 0.
    """

    center: np.ndarray
    size: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "center", np.asarray(self.center, float).reshape(3))
        object.__setattr__(self, "size", np.asarray(self.size, float).reshape(3))

    @property
    def lo(self) -> np.ndarray:
        """(3,) lower corner [m]."""
        return self.center - 0.5 * self.size

    @property
    def hi(self) -> np.ndarray:
        """(3,) upper corner [m]."""
        return self.center + 0.5 * self.size


def _default_k_range():
    return tuple([K_RANGE] * 7)


@dataclass(frozen=True)
class PlannerSettings:
    """Receding-horizon planner settings (WAITR Sec. V-B).

    Attributes:
        t_plan: planning time per iteration t_p [s]. t_final: trajectory duration t_f [s] (> t_plan).
        n_intervals: time intervals over [0, t_f] for the reachable sets (50 ms each by default).
        k_range: (n_q,) half-widths of the trajectory parameter box K per joint [rad]: the plan ends
            at rest at q0 + k_range * k, k in [-1, 1]^n_q.
        max_iterations: planning iterations before a trial is given up (None: the protocol's cap
            for the trial's high-level planner, waitr_warp.trials.protocol.HLP_PROTOCOL).
        max_failures: consecutive failed planning iterations that end a trial with a safe stop
            (None: the protocol's value for the high-level planner).
        goal_tolerance: a trial reaches its goal when every joint is within this of q_goal
            (continuous joints wrapped) at rest [rad]; the protocol's pi/30 by default.
        hlp: high-level planner giving waypoints: "sl" (straight line, SL-HLP) or "graph" (GB-HLP);
            a file's ``hlp = "straight_line"`` reads as "sl".
    """

    t_plan: float = 1.0
    t_final: float = 2.0
    n_intervals: int = 40
    k_range: tuple = field(default_factory=_default_k_range)
    max_iterations: int | None = None
    max_failures: int | None = None
    goal_tolerance: float = GOAL_TOLERANCE
    hlp: str = "sl"

    @property
    def dt(self) -> float:
        """Length of one time interval [s]."""
        return self.t_final / self.n_intervals


HLP_KINDS = ("sl", "graph")
HLP_ALIASES = {"straight_line": "sl"}  # the scenario files' long spelling of "sl"


@dataclass(frozen=True)
class ControllerSettings:
    """Robust passivity-based controller constants (ARMOUR Sec. VII, WAITR Lemma 5).

    Attributes:
        alpha: robust-input gain [-]. V_M: bound on the Lyapunov function [J]. The default 1e-3 is
            tighter than the WAITR authors' 0.015: our PZ-RNEA keeps tracking errors in independent
            radii (about 2x wider wrench sets than sampled), and with V_M = 0.015 the contact
            constraints cannot be certified even at rest in tilted starts. 1e-3 gives
            eps_p = 3.1 mrad and eps_v = 31 mrad/s.
        K_r: gain of the modified reference (1/s). sigma_m: lower bound on the smallest eigenvalue of
            the mass matrix over Q and [Delta] [kg m^2]. sigma_M: upper bound on its largest
            eigenvalue [kg m^2] (enters the robust-input bound of the torque constraints).
    """

    alpha: float = 10.0
    V_M: float = 0.001
    K_r: float = 5.0
    sigma_m: float = 8.03
    sigma_M: float = 18.2726

    @property
    def eps(self) -> float:
        """sqrt(2 V_M / sigma_m)."""
        return math.sqrt(2.0 * self.V_M / self.sigma_m)

    @property
    def eps_p(self) -> float:
        """Tracking position error bound [rad] (eq. 10)."""
        return self.eps / self.K_r

    @property
    def eps_v(self) -> float:
        """Tracking velocity error bound [rad/s] (eq. 10)."""
        return 2.0 * self.eps

    def with_V_M(self, V_M: float | None) -> "ControllerSettings":
        """These settings with V_M [J] overridden (``PlannerOptions.V_M``, ``--v-m``); None keeps them."""
        return self if V_M is None else dataclasses.replace(self, V_M=float(V_M))


@dataclass(frozen=True)
class UncertaintySpec:
    """How the interval parameters [Delta] are built (percent of nominal, plus absolute COM widths).

    Attributes:
        link_mass_percent, link_inertia_percent: +- % on the links' masses and COM inertia entries,
            a number or one per link (the last link lumps bracelet, gripper and tray) [%].
        link_com_abs: +- absolute width on every link COM coordinate, number or per link [m].
        object_mass_percent, object_inertia_percent [%], object_com_abs [m]: the same for the object.
    """

    link_mass_percent: float | tuple = 3.0
    link_inertia_percent: float | tuple = 3.0
    link_com_abs: float | tuple = 0.0
    object_mass_percent: float = 3.0
    object_inertia_percent: float = 3.0
    object_com_abs: float = 0.0

    def intervals(self, arm: ExtendedArm, source: str = "<api>") -> InertialIntervals:
        """The InertialIntervals of ``arm`` (n_q links + object)."""
        n = arm.n_q

        def per_link(v):
            return np.broadcast_to(np.asarray(v, float), (n,))

        mass = np.r_[per_link(self.link_mass_percent), self.object_mass_percent]
        inert = np.r_[per_link(self.link_inertia_percent), self.object_inertia_percent]
        com = np.r_[per_link(self.link_com_abs), self.object_com_abs]
        return intervals_from_percent(arm.nominal, mass, inert, com_abs=com, source=source)


@dataclass
class World:
    """One planning problem.

    Attributes:
        name: label. source: file it came from ("<api>" otherwise).
        arm: robot + tray + object. intervals: [Delta] for the planner. uncertainty: how it was built.
        obstacles: list of Obstacle. q_start, q_goal: (n_q,) configurations [rad].
        planner, controller: settings. seed: random seed for anything stochastic in a run.
    """

    name: str
    source: str
    arm: ExtendedArm
    intervals: InertialIntervals
    obstacles: list
    q_start: np.ndarray
    q_goal: np.ndarray
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    seed: int = 0
    uncertainty: UncertaintySpec = field(default_factory=UncertaintySpec)


def make_world(
    q_start,
    q_goal,
    obstacles=(),
    arm: ExtendedArm | None = None,
    name: str = "world",
    seed: int = 0,
    planner: PlannerSettings | None = None,
    controller: ControllerSettings | None = None,
    uncertainty: UncertaintySpec | None = None,
    source: str = "<api>",
    validate: bool = True,
) -> World:
    """Build a World from Python values (defaults: packaged Gen3, default tray/object/settings).

    Obstacles may be Obstacle objects or (center, size) pairs. Validated like a file when
    ``validate`` (raises InputError)."""
    arm = arm or ExtendedArm(load_robot())
    unc = uncertainty or UncertaintySpec()
    obs = [o if isinstance(o, Obstacle) else Obstacle(*o) for o in obstacles]
    if validate:
        check_angles(source, "start", q_start)
        check_angles(source, "goal", q_goal)
    w = World(
        name=name,
        source=source,
        arm=arm,
        intervals=unc.intervals(arm, source),
        obstacles=obs,
        q_start=wrap_continuous(arm, q_start),
        q_goal=wrap_continuous(arm, q_goal),
        planner=planner or PlannerSettings(),
        controller=controller or ControllerSettings(),
        seed=int(seed),
        uncertainty=unc,
    )
    if validate:
        validate_world(w)
    return w


# --------------------------------------------------------------------------------------------------
# Field readers (each error names file, dotted field and value)


class _Reader:
    def __init__(self, src: str):
        self.src = src

    def err(self, fld, value, reason):
        return InputError(self.src, fld, value, reason)

    def table(self, d, key, allowed, where=""):
        fld = f"{where}{key}"
        t = d.get(key, {})
        if not isinstance(t, dict):
            raise self.err(fld, t, "expected a table")
        for k in t:
            if k not in allowed:
                raise self.err(f"{fld}.{k}", t[k], f"unknown key (allowed: {', '.join(sorted(allowed))})")
        return t

    def num(self, d, key, fld, default, positive=False, nonneg=False, integer=False):
        if key not in d:
            return default
        v = d[key]
        if integer:
            if isinstance(v, bool) or not isinstance(v, int):
                raise self.err(fld, v, "expected an integer")
        elif isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(fld, v, "expected a number")
        if not math.isfinite(v):
            raise self.err(fld, v, "must be finite")
        if positive and v <= 0:
            raise self.err(fld, v, "must be > 0")
        if nonneg and v < 0:
            raise self.err(fld, v, "must be >= 0")
        return v if integer else float(v)

    def vec(self, d, key, fld, n, default=None, positive=False, nonneg=False, scalar_ok=False):
        if key not in d:
            if default is None:
                raise self.err(fld, None, "missing")
            return default
        v = d[key]
        if scalar_ok and isinstance(v, (int, float)) and not isinstance(v, bool):
            v = [v] * n
            shown = d[key]
        else:
            shown = v
        if not isinstance(v, (list, tuple)) or len(v) != n:
            what = f"a number or a list of {n} numbers" if scalar_ok else f"a list of {n} numbers"
            raise self.err(fld, shown, f"expected {what}")
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise self.err(fld, shown, "expected numbers")
        a = np.asarray(v, float)
        if not np.all(np.isfinite(a)):
            raise self.err(fld, shown, "must be finite (no NaN/inf)")
        if positive and np.any(a <= 0):
            raise self.err(fld, shown, "every entry must be > 0")
        if nonneg and np.any(a < 0):
            raise self.err(fld, shown, "every entry must be >= 0")
        return a


def _ft(a) -> tuple:
    return tuple(float(x) for x in a)


def _fields(cls):
    return {f.name for f in dataclasses.fields(cls)}


def _tray(r: _Reader, d) -> TraySpec:
    t = r.table(d, "tray", _fields(TraySpec))
    base = TraySpec()
    kw = {}
    for k in _fields(TraySpec):
        if k not in t:
            continue
        default = getattr(base, k)
        if k == "size":
            kw[k] = _ft(r.vec(t, k, "tray.size", 3, positive=True))
        elif k == "mass":
            kw[k] = r.num(t, k, "tray.mass", None, positive=True)
        elif k == "inertia":
            six = r.vec(t, k, "tray.inertia", 6)
            if not is_physical_inertia(inertia_matrix(six), tol=1e-15):
                raise r.err("tray.inertia", t[k], "not a physical inertia (PSD, triangle inequalities)")
            kw[k] = _ft(six)
        elif isinstance(default, (tuple, list)):
            kw[k] = _ft(r.vec(t, k, f"tray.{k}", len(default)))
        else:
            kw[k] = r.num(t, k, f"tray.{k}", None)
    return TraySpec(**kw)


_OBJECT_SHAPES = ("box", "cylinder")


def _object(r: _Reader, d) -> ObjectSpec:
    t = r.table(d, "object", _fields(ObjectSpec))
    base = ObjectSpec()
    shape = t.get("shape", base.shape)
    if shape not in _OBJECT_SHAPES:
        raise r.err("object.shape", shape, f"expected one of {', '.join(_OBJECT_SHAPES)}")
    size = _ft(r.vec(t, "size", "object.size", 3, default=np.asarray(base.size), positive=True))
    if shape == "cylinder" and size[0] != size[1]:
        raise r.err("object.size", list(size), "a cylinder needs (diameter, diameter, height)")
    mass = r.num(t, "mass", "object.mass", base.mass, positive=True)
    geometry_default = shape == base.shape and size == tuple(base.size) and mass == base.mass
    if "inertia" in t:
        six = r.vec(t, "inertia", "object.inertia", 6)
        if not is_physical_inertia(inertia_matrix(six), tol=1e-15):
            raise r.err("object.inertia", t["inertia"], "not a physical inertia (PSD, triangle inequalities)")
        inertia = _ft(six)
    else:
        inertia = base.inertia if geometry_default else None
    com_h = r.num(t, "com_height", "object.com_height", base.com_height if geometry_default else 0.5 * size[2], positive=True)
    if com_h > size[2]:
        raise r.err("object.com_height", t.get("com_height", com_h), f"must not exceed the height {size[2]} m")
    r_default = base.contact_radius if geometry_default else 0.5 * min(size[0], size[1])
    radius = r.num(t, "contact_radius", "object.contact_radius", r_default, positive=True)
    if radius > 0.5 * math.hypot(size[0], size[1]) + 1e-12:
        raise r.err("object.contact_radius", radius, "larger than the object's footprint")
    mu = r.num(t, "mu", "object.mu", base.mu, positive=True)
    return ObjectSpec(shape=shape, size=size, mass=mass, inertia=inertia, com_height=com_h, contact_radius=radius, mu=mu)


_UNC_KEYS = {f.name for f in dataclasses.fields(UncertaintySpec)}


def _uncertainty(r: _Reader, d, n_q) -> UncertaintySpec:
    t = r.table(d, "uncertainty", _UNC_KEYS)
    base = UncertaintySpec()
    kw = {}
    for k in _UNC_KEYS:
        if k not in t:
            continue
        fld = f"uncertainty.{k}"
        if k.startswith("link_"):
            v = r.vec(t, k, fld, n_q, nonneg=True, scalar_ok=True)
            kw[k] = float(v[0]) if not isinstance(t[k], list) else tuple(float(x) for x in v)
            arr = v
        else:
            kw[k] = r.num(t, k, fld, None, nonneg=True)
            arr = np.array([kw[k]])
        if k.endswith("mass_percent") and np.any(arr >= 100):
            raise r.err(fld, t[k], "must be below 100 (masses stay positive)")
        if k.endswith("inertia_percent") and np.any(arr >= 100):
            raise r.err(fld, t[k], "must be below 100")
    return dataclasses.replace(base, **kw)


_PLANNER_KEYS = {f.name for f in dataclasses.fields(PlannerSettings)}
_CONTROLLER_KEYS = {f.name for f in dataclasses.fields(ControllerSettings)}


def _planner(r: _Reader, d, n_q) -> PlannerSettings:
    t = r.table(d, "planner", _PLANNER_KEYS)
    b = PlannerSettings()
    hlp = t.get("hlp", b.hlp)
    hlp = HLP_ALIASES.get(hlp, hlp) if isinstance(hlp, str) else hlp
    if hlp not in HLP_KINDS:
        raise r.err("planner.hlp", hlp, f"expected one of {', '.join(HLP_KINDS)}")
    k_range = (
        b.k_range
        if "k_range" not in t
        else tuple(float(x) for x in r.vec(t, "k_range", "planner.k_range", n_q, positive=True, scalar_ok=True))
    )
    if len(k_range) != n_q:
        k_range = tuple([k_range[0]] * n_q)
    p = PlannerSettings(
        t_plan=r.num(t, "t_plan", "planner.t_plan", b.t_plan, positive=True),
        t_final=r.num(t, "t_final", "planner.t_final", b.t_final, positive=True),
        n_intervals=r.num(t, "n_intervals", "planner.n_intervals", b.n_intervals, integer=True),
        k_range=k_range,
        max_iterations=r.num(t, "max_iterations", "planner.max_iterations", b.max_iterations, integer=True),
        max_failures=r.num(t, "max_failures", "planner.max_failures", b.max_failures, integer=True),
        goal_tolerance=r.num(t, "goal_tolerance", "planner.goal_tolerance", b.goal_tolerance, positive=True),
        hlp=hlp,
    )
    return p


def _controller(r: _Reader, d) -> ControllerSettings:
    t = r.table(d, "controller", _CONTROLLER_KEYS)
    b = ControllerSettings()
    return ControllerSettings(**{k: r.num(t, k, f"controller.{k}", getattr(b, k), positive=True) for k in _CONTROLLER_KEYS})


def _obstacles(r: _Reader, d) -> list[Obstacle]:
    obs = d.get("obstacles", [])
    if not isinstance(obs, list):
        raise r.err("obstacles", f"<{type(obs).__name__}>", "expected an array of tables [[obstacles]]")
    if len(obs) > MAX_OBSTACLES:
        raise r.err("obstacles", f"<{len(obs)} obstacles>", f"at most {MAX_OBSTACLES} obstacles per world")
    out = []
    for i, o in enumerate(obs):
        w = f"obstacles[{i}]"
        if not isinstance(o, dict):
            raise r.err(w, o, "expected a table {center, size}")
        for k in o:
            if k not in ("center", "size"):
                raise r.err(f"{w}.{k}", o[k], "unknown key (allowed: center, size)")
        out.append(Obstacle(r.vec(o, "center", f"{w}.center", 3), r.vec(o, "size", f"{w}.size", 3, positive=True)))
    return out


#: the reason given when a Gen3 command is handed an ARMTD scene (robot = "fetch")
FETCH_SCENE_HINT = (
    "a Fetch (ARMTD) scene, for the ARMTD planner only: use waitr run SCENE --planner armtd "
    "(--hlp sl or rrt), waitr study --methods armtd+sl,armtd+rrt, or waitr show SCENE; "
    "waitr/armour/not plan on Gen3 scenarios"
)

_TOP_KEYS = {
    "name",
    "seed",
    "description",
    "robot",
    "tray",
    "object",
    "uncertainty",
    "start",
    "goal",
    "obstacles",
    "planner",
    "controller",
}


def world_from_dict(d: dict, source: str = "<api>", base_dir: Path | None = None, default_name: str = "world") -> World:
    """Build and validate a World from a parsed TOML table (schema: ``scenarios/README.md``)."""
    r = _Reader(source)
    if d.get("robot") == "fetch":
        raise r.err("robot", "fetch", FETCH_SCENE_HINT)
    for k in d:
        if k not in _TOP_KEYS:
            raise r.err(k, d[k], f"unknown key (allowed: {', '.join(sorted(_TOP_KEYS))})")
    name = d.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise r.err("name", name, "expected a non-empty string")
    seed = r.num(d, "seed", "seed", 0, nonneg=True, integer=True)
    rt = r.table(d, "robot", {"file"})
    if "file" in rt:
        if not isinstance(rt["file"], str):
            raise r.err("robot.file", rt["file"], "expected a path string")
        rp = Path(rt["file"])
        if not rp.is_absolute() and base_dir is not None:
            rp = base_dir / rp
        if not rp.exists():
            raise r.err("robot.file", rt["file"], f"file not found ({rp})")
        if not rp.is_file():
            raise r.err("robot.file", rt["file"], f"not a file ({rp} is a folder or a device)")
        robot = load_robot(rp)
    else:
        robot = load_robot()
    arm = ExtendedArm(robot, _tray(r, d), _object(r, d))
    n = arm.n_q
    unc = _uncertainty(r, d, n)
    q_start, q_goal = r.vec(d, "start", "start", n), r.vec(d, "goal", "goal", n)
    check_angles(source, "start", q_start)
    check_angles(source, "goal", q_goal)
    q_start, q_goal = wrap_continuous(arm, q_start), wrap_continuous(arm, q_goal)
    world = World(
        name=name,
        source=source,
        arm=arm,
        intervals=unc.intervals(arm, source),
        obstacles=_obstacles(r, d),
        q_start=q_start,
        q_goal=q_goal,
        planner=_planner(r, d, n),
        controller=_controller(r, d),
        seed=seed,
        uncertainty=unc,
    )
    validate_world(world)
    return world


# --------------------------------------------------------------------------------------------------
# Validation of the assembled world


def validate_world(w: World) -> None:
    """Check the settings and the start/goal of a world; raise InputError on the first problem.

    Checks: planner times (0 < t_plan < t_final), n_intervals >= 1, max_iterations >= 1,
    start/goal within the joint limits (continuous joints unlimited), no obstacle touching the
    fixed base, start/goal collision-free, and the object able to rest on the still tray at
    start and goal (WAITR eq. 3-5 on the static contact wrench, nominal parameters).
    """
    src = w.source
    p = w.planner
    for fld, t in (("planner.t_plan", p.t_plan), ("planner.t_final", p.t_final)):
        _check_duration(src, fld, t)
    if p.t_plan >= p.t_final:
        raise InputError(src, "planner.t_plan", p.t_plan, f"must be below planner.t_final = {p.t_final}")
    if p.n_intervals < 1:
        raise InputError(src, "planner.n_intervals", p.n_intervals, "must be >= 1")
    if p.max_iterations is not None and p.max_iterations < 1:
        raise InputError(src, "planner.max_iterations", p.max_iterations, "must be >= 1")
    if p.max_failures is not None and p.max_failures < 1:
        raise InputError(src, "planner.max_failures", p.max_failures, "must be >= 1")
    if p.n_intervals > MAX_N_INTERVALS:
        raise InputError(src, "planner.n_intervals", p.n_intervals, f"must be <= {MAX_N_INTERVALS}")
    if p.max_iterations is not None and p.max_iterations > MAX_ITERATIONS:
        raise InputError(src, "planner.max_iterations", p.max_iterations, f"must be <= {MAX_ITERATIONS}")
    if p.t_final > T_FINAL_MAX:
        raise InputError(src, "planner.t_final", p.t_final, f"must be <= {T_FINAL_MAX:g} s")
    if max(p.k_range) > math.pi:
        raise InputError(src, "planner.k_range", list(p.k_range), "every entry must be <= pi rad")
    if p.goal_tolerance > math.pi:
        raise InputError(src, "planner.goal_tolerance", p.goal_tolerance, "must be <= pi rad")
    if not p.goal_tolerance >= C.GOAL_TOLERANCE_MIN:
        raise InputError(
            src,
            "planner.goal_tolerance",
            p.goal_tolerance,
            f"must be >= {C.GOAL_TOLERANCE_MIN:g} rad (one 1 ms step at the rest speed 1e-2 rad/s)",
        )
    _check_physical(w)
    arm = w.arm
    n = arm.n_q
    lower, upper = arm.lower, arm.upper
    for label, q in (("start", w.q_start), ("goal", w.q_goal)):
        q = np.asarray(q, float)
        if q.shape != (n,):
            raise InputError(src, label, q.tolist(), f"expected {n} joint angles")
        if not np.all(np.isfinite(q)):
            raise InputError(src, label, q.tolist(), "must be finite (no NaN/inf)")
        for j in range(n):
            if not lower[j] <= q[j] <= upper[j]:
                raise InputError(
                    src,
                    f"{label}[{j}]",
                    float(q[j]),
                    f"outside the limits of {arm.robot.joints[j].name} [{lower[j]}, {upper[j]}] rad",
                )
    for i, o in enumerate(w.obstacles):
        if not (np.all(np.isfinite(o.center)) and np.all(np.isfinite(o.size))):
            raise InputError(src, f"obstacles[{i}]", _obs_value(o), "must be finite (no NaN/inf)")
        if np.any(o.size <= 0):
            raise InputError(src, f"obstacles[{i}].size", o.size.tolist(), "every side must be > 0")
    if w.obstacles:
        db = geometry.base_obstacle_distances(arm, w.obstacles)
        i = int(np.argmin(db))
        if db[i] <= 0:
            raise InputError(src, f"obstacles[{i}]", _obs_value(w.obstacles[i]), "intersects the robot base")
    names = geometry.body_names(arm)
    for label, q in (("start", w.q_start), ("goal", w.q_goal)):
        if w.obstacles:
            d = geometry.arm_obstacle_distances(arm, q, w.obstacles)
            b, i = np.unravel_index(int(np.argmin(d)), d.shape)
            if d[b, i] <= 0:
                raise InputError(src, label, np.asarray(q).tolist(), f"in collision: {names[b]} touches obstacles[{i}]")
        ok, why = geometry.rests(arm, q)
        if not ok:
            tilt = math.degrees(geometry.contact_normal_tilt(arm, q))
            detail = {
                "separation": "separation (the tray does not press on it: f_z <= 0)",
                "slip": "slip (friction cannot hold it: f_x^2 + f_y^2 >= (mu f_z)^2)",
                "tip": "tip (n_x^2 + n_y^2 >= (r f_z)^2)",
            }[why]
            raise InputError(
                src,
                label,
                np.asarray(q).tolist(),
                f"object cannot rest on the tray: {detail}; tray tilt {tilt:.1f} deg from level",
            )


def _check_duration(src, fld, t) -> None:
    """A simulated duration [s]: at least T_MIN and a whole number of simulation steps."""
    if not (math.isfinite(t) and t >= T_MIN - 1e-12):
        raise InputError(src, fld, t, f"must be >= {T_MIN:g} s ({C.MIN_SIM_STEPS} simulation steps of {C.SIM_TIMESTEP:g} s)")
    steps = t / C.SIM_TIMESTEP
    if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise InputError(src, fld, t, f"must be a whole number of {C.SIM_TIMESTEP:g} s simulation steps")


def _check_tray_placement(src, tray) -> None:
    """The tray frame, and the plate centre, COM and contact point, within TRAY_REACH of the gripper frame."""
    from waitr_warp.model.spatial import rpy_to_matrix

    xyz = np.asarray(tray.xyz, float)
    R = rpy_to_matrix(np.asarray(tray.rpy, float))
    for fld, v in (
        ("tray.xyz", np.zeros(3)),
        ("tray.center", tray.center),
        ("tray.com", tray.com),
        ("tray.contact_xyz", tray.contact_xyz),
    ):
        v = np.asarray(v, float)
        d = float(np.linalg.norm(xyz + R @ v))
        if not d <= TRAY_REACH:
            shown = list(tray.xyz) if fld == "tray.xyz" else list(v)
            what = "the tray frame" if fld == "tray.xyz" else f"{fld.split('.')[1]} (in the gripper frame)"
            raise InputError(src, fld, shown, f"{what} is {d:.3g} m from the gripper frame; must be within {TRAY_REACH:g} m")


def _in_range(src, fld, value, rng, unit, shown=None):
    lo, hi = rng
    a = np.atleast_1d(np.asarray(value, float))
    if np.any(a < lo) or np.any(a > hi):
        raise InputError(
            src,
            fld,
            value if shown is None else shown,
            f"outside the physically sensible range [{lo:g}, {hi:g}] {unit}".rstrip(),
        )


def _check_physical(w: World) -> None:
    """Object, tray and controller constants within the documented ranges; obstacle count and sizes."""
    src, arm = w.source, w.arm
    obj, tray, c = arm.obj, arm.tray, w.controller
    _in_range(src, "object.size", list(obj.size), OBJECT_SIZE_RANGE, "m (each side)")
    _in_range(src, "object.mass", obj.mass, OBJECT_MASS_RANGE, "kg")
    if not MU_RANGE[0] < obj.mu <= MU_RANGE[1]:
        raise InputError(src, "object.mu", obj.mu, f"must be in ({MU_RANGE[0]:g}, {MU_RANGE[1]:g}]")
    _in_range(src, "tray.size", list(tray.size), TRAY_SIZE_RANGE, "m (each side)")
    _in_range(src, "tray.mass", tray.mass, TRAY_MASS_RANGE, "kg")
    _check_tray_placement(src, tray)
    for k, (lo, hi) in CONTROLLER_RANGES.items():
        v = getattr(c, k)
        if not (math.isfinite(v) and lo < v <= hi):
            raise InputError(src, f"controller.{k}", v, f"must be in ({lo:g}, {hi:g}]")
    if c.V_M < V_M_MIN:
        raise InputError(
            src,
            "controller.V_M",
            c.V_M,
            f"must be >= {V_M_MIN:g} J (tracking bounds below what a 1 ms simulation step resolves)",
        )
    if c.sigma_m > c.sigma_M:
        raise InputError(
            src,
            "controller.sigma_m",
            c.sigma_m,
            f"must be <= controller.sigma_M = {c.sigma_M:g} kg m^2 (bounds on M's eigenvalues)",
        )
    if len(w.obstacles) > MAX_OBSTACLES:
        raise InputError(src, "obstacles", f"<{len(w.obstacles)} obstacles>", f"at most {MAX_OBSTACLES} obstacles per world")
    for i, o in enumerate(w.obstacles):
        if np.all(np.isfinite(o.size)) and np.any(o.size > OBSTACLE_SIZE_MAX):
            raise InputError(src, f"obstacles[{i}].size", o.size.tolist(), f"every side must be <= {OBSTACLE_SIZE_MAX:g} m")
        if np.all(np.isfinite(o.center)) and np.any(np.abs(o.center) > OBSTACLE_CENTER_MAX):
            raise InputError(
                src, f"obstacles[{i}].center", o.center.tolist(), f"every coordinate must be within +-{OBSTACLE_CENTER_MAX:g} m"
            )


def _obs_value(o: Obstacle):
    return {"center": o.center.tolist(), "size": o.size.tolist()}


# --------------------------------------------------------------------------------------------------
# CSV worlds


def _parse_csv(text: str, src: str, n_q: int) -> dict:
    lines = text.splitlines()
    n_rows = sum(1 for ln in lines if ln.strip())
    if n_rows > MAX_OBSTACLES + 3:
        raise InputError(
            src,
            "rows",
            n_rows,
            f"too many rows: at most {MAX_OBSTACLES} obstacles ({MAX_OBSTACLES + 3} rows with start, goal and the NaN row)",
        )
    rows = []
    for line_no, line in enumerate(lines, 1):
        if not line.strip():
            continue
        cells = [c.strip() for c in line.split(",")]
        if cells and cells[-1] == "":
            cells = cells[:-1]
        vals = []
        for c_no, c in enumerate(cells, 1):
            try:
                vals.append(float(c))
            except ValueError:
                raise InputError(src, f"row {len(rows) + 1}, column {c_no}", c, "not a number") from None
        rows.append((line_no, vals))
    if len(rows) < 3:
        raise InputError(src, "rows", len(rows), "need start, goal and a NaN separator row (3 rows at least)")
    d: dict = {}
    for k, label in ((0, "start"), (1, "goal")):
        vals = rows[k][1]
        if len(vals) != n_q:
            raise InputError(src, label, vals, f"row {k + 1}: expected {n_q} joint angles")
        bad = [v for v in vals if not math.isfinite(v)]
        if bad:
            raise InputError(src, label, vals, f"row {k + 1}: must be finite (no NaN/inf)")
        check_angles(src, label, vals)
        d[label] = vals
    if not (len(rows[2][1]) in (n_q, 7) and all(math.isnan(v) for v in rows[2][1])):
        raise InputError(src, "row 3", rows[2][1], "expected the separator row of NaN")
    obs = []
    for i, (_, vals) in enumerate(rows[3:]):
        w = f"obstacles[{i}]"
        if len(vals) == 7:
            if not math.isnan(vals[6]):
                raise InputError(src, f"{w} (row {i + 4})", vals, "the 7th column must be NaN")
            vals = vals[:6]
        if len(vals) != 6:
            raise InputError(src, f"{w} (row {i + 4})", vals, "expected cx, cy, cz, Lx, Ly, Lz, NaN")
        if not all(math.isfinite(v) for v in vals):
            raise InputError(src, f"{w} (row {i + 4})", vals, "must be finite (no NaN/inf)")
        obs.append({"center": vals[:3], "size": vals[3:]})
    d["obstacles"] = obs
    return d


def world_to_csv(w: World) -> str:
    """The world in the CSV world format (start, goal, NaN row, obstacles); exact float round trip.

    Only q_start, q_goal and the obstacles are stored: a CSV world gets the default robot, tray,
    object, uncertainty and settings when read back."""
    n = w.arm.n_q
    lines = [",".join(repr(float(v)) for v in w.q_start), ",".join(repr(float(v)) for v in w.q_goal), ",".join(["NaN"] * n)]
    for o in w.obstacles:
        lines.append(",".join(repr(float(v)) for v in (*o.center, *o.size)) + ",NaN")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------------
# TOML


def _t(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_t(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)) + "]"
    raise TypeError(f"cannot write {v!r} to TOML")


def world_to_toml(w: World) -> str:
    """The world as a TOML scenario (every setting written out; floats round trip exactly)."""
    out = [
        "# WAITR scenario (schema: scenarios/README.md)",
        f"name = {_t(w.name)}",
        f"seed = {_t(w.seed)}",
        f"start = {_t(np.asarray(w.q_start, float))}",
        f"goal = {_t(np.asarray(w.q_goal, float))}",
        "",
    ]
    src = w.arm.robot.source
    if src not in ("<api>", str(DEFAULT_ROBOT)) and Path(src).resolve() != DEFAULT_ROBOT.resolve():
        out += ["[robot]", f"file = {_t(str(Path(src).resolve()))}", ""]
    out.append("[tray]")
    for f in dataclasses.fields(TraySpec):
        out.append(f"{f.name} = {_t(getattr(w.arm.tray, f.name))}")
    out += ["", "[object]"]
    for f in dataclasses.fields(ObjectSpec):
        v = getattr(w.arm.obj, f.name)
        if v is not None:
            out.append(f"{f.name} = {_t(v)}")
    out += ["", "[uncertainty]"]
    for f in dataclasses.fields(UncertaintySpec):
        out.append(f"{f.name} = {_t(getattr(w.uncertainty, f.name))}")
    out += ["", "[planner]"]
    for f in dataclasses.fields(PlannerSettings):
        v = getattr(w.planner, f.name)
        if v is None:  # unset: the protocol's value for the trial's high-level planner
            out.append(f"# {f.name}: the protocol's value per high-level planner (waitr_warp.trials.protocol)")
        else:
            out.append(f"{f.name} = {_t(v)}")
    out += ["", "[controller]"]
    for f in dataclasses.fields(ControllerSettings):
        out.append(f"{f.name} = {_t(getattr(w.controller, f.name))}")
    for o in w.obstacles:
        out += ["", "[[obstacles]]", f"center = {_t(o.center)}", f"size = {_t(o.size)}"]
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------------------------------
# Entry point


def read_text_file(path: Path, src: str, field: str = "scenario", max_bytes: int = MAX_FILE_BYTES) -> str:
    """The text of a UTF-8 file (a byte-order mark is dropped), refusing folders, binary files, empty
    files and files over ``max_bytes`` before reading them whole."""
    path = Path(path)
    if not path.exists():
        raise InputError(src, field, src, "file not found")
    if path.is_dir():
        raise InputError(src, field, src, "is a folder; expected a .toml or .csv file")
    if not path.is_file():
        raise InputError(src, field, src, "not a regular file")
    size = path.stat().st_size
    if size > max_bytes:
        raise InputError(
            src, field, src, f"file too large ({size} bytes; at most {max_bytes}, about {MAX_OBSTACLES} obstacles)"
        )
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputError(src, field, src, f"cannot read: {e.strerror or e}") from None
    if b"\0" in data:
        raise InputError(src, field, src, "a binary file, not a text scenario (TOML or CSV)")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputError(src, field, src, f"not UTF-8 text (byte {e.start})") from None
    if not text.strip():
        raise InputError(src, field, src, "empty file")
    return text


def load_scenario(path: str | Path) -> World:
    """Read a TOML scenario or a CSV world and validate it.

    The format is chosen by the suffix (.toml / .csv); any other suffix is sniffed (a first line
    of numbers means CSV). Raises InputError(file, field, value, reason) on bad input.
    """
    path = Path(path)
    src = str(path)
    text = read_text_file(path, src, "scenario")
    suffix = path.suffix.lower()
    if suffix not in (".toml", ".csv"):
        first = next((ln.strip() for ln in text.splitlines() if ln.strip()), "")
        suffix = ".csv" if first[:1] in "+-.0123456789" and first[:1] else ".toml"
    if suffix == ".csv":
        arm = ExtendedArm(load_robot())
        d = _parse_csv(text, src, arm.n_q)
        r = _Reader(src)
        unc = UncertaintySpec()
        world = World(
            name=path.stem,
            source=src,
            arm=arm,
            intervals=unc.intervals(arm, src),
            obstacles=_obstacles(r, d),
            q_start=wrap_continuous(arm, d["start"]),
            q_goal=wrap_continuous(arm, d["goal"]),
            uncertainty=unc,
        )
        validate_world(world)
        return world
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(src, "<toml>", None, f"not valid TOML: {' '.join(str(e).split())}") from None
    return world_from_dict(d, src, base_dir=path.parent, default_name=path.stem)
