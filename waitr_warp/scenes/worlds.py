"""Random worlds in the spirit of WAITR Sec. V-C: 10 small box obstacles, random feasible start and goal.

The paper only says that each trial had "a random feasible start and goal" and "10 box shaped
obstacles randomly placed in the workspace" with side lengths in [0.010, 0.050] m. The choices
filled in here (all options of :func:`generate_worlds`):

Start and goal (each drawn by rejection):
  * every joint uniform within its limits, continuous joints uniform in [-pi, pi];
  * the contact normal within ``max_tilt`` of world up (default 17 deg: the "tray level" poses of
    the authors' hardware setup); the object must also pass the static rest checks (WAITR eq. 3-5 at
    rest: no separation, slip or tip), which any tilt below atan(mu) and atan(r / h) passes;
  * the forearm, wrist, tray and object above the floor (z >= ``floor_z``) and clear of the base
    capsule's bounding box (no self collision with the base);
  * start and goal at least ``min_separation`` apart (Euclidean norm of the joint difference).
Obstacles (each drawn by rejection, after start and goal):
  * side lengths uniform in ``size_range``;
  * centre in the box ``region`` and within ``reach`` of the shoulder (joint 2), so that obstacles
    can matter; the whole box above the floor;
  * a fraction ``between`` of them (default 0.3, i.e. 3 of 10) placed near the straight joint-space
    line from start to goal: a point on the wrist, tray or object at q(s) = q_start +
    s (q_goal - q_start), s ~ U(0.15, 0.85), plus a Gaussian offset of ``between_sigma`` per axis;
    these block the naive straight-line path in many worlds, the rest are uniform;
  * none touching the base, nor within ``clearance`` of the arm, tray or object at start or goal.
World i of seed s uses ``numpy.random.default_rng([s, i])``: the same (seed, i) always gives the
same world, whatever n is.

Infeasible settings fail fast, with a hint naming the option to change (:class:`InputError`): settings
that no world can meet are refused before any draw (:func:`check_feasible`: the region out of reach or
below the floor for the smallest box, a separation larger than the joint ranges allow); otherwise each
start or goal gets at most :data:`MAX_CONFIG_DRAWS` draws and each obstacle :data:`MAX_OBSTACLE_DRAWS`,
and a world whose obstacles would need more than :data:`OBSTACLE_DRAW_BUDGET` draws at the acceptance
rate seen so far is given up early. (Over 150 worlds of seed 0 at the defaults, the most draws were
337 for a configuration and 10 for an obstacle.)
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from waitr_warp.errors import InputError
from waitr_warp.model.robot import ExtendedArm, load_robot
from waitr_warp.options import MAX_TILT_DEG
from waitr_warp.scenes import geometry
from waitr_warp.scenes.scenario import Obstacle, World, make_world, world_to_csv, world_to_toml

DEFAULT_REGION = (-0.9, 0.9, -0.9, 0.9, 0.0, 1.2)
DEFAULT_MAX_TILT = math.radians(MAX_TILT_DEG)
MAX_CONFIG_DRAWS = 20_000  # draws for one start or goal configuration (about 1.3 s)
MAX_GOAL_TRIES = 1000  # goal configurations drawn for one start before min_separation is given up
MAX_OBSTACLE_DRAWS = 1000  # consecutive rejected draws for one obstacle (about 1.5 s)
OBSTACLE_DRAW_BUDGET = 20_000  # projected draws for every obstacle of one world (about 30 s)

#: what to change, by the reason most draws were rejected for: (option field, hint)
_HINTS = {
    "arm": (
        "n_obstacles",
        "boxes this large do not fit >= clearance from the arm at start and goal: use smaller "
        "--size-min/--size-max, fewer --obstacles or a smaller --between",
    ),
    "region": ("region", "few centres fall inside --region and within the reach of the shoulder: enlarge --region"),
    "floor": ("region", "boxes this large reach below the floor: raise --region's zmin or use smaller sizes"),
    "base": ("region", "boxes this large touch the robot base: move --region away from the base or use smaller sizes"),
    "tilt": ("max_tilt", "few configurations keep the tray this level: raise --max-tilt"),
    "rest": ("max_tilt", "the object cannot rest at these tilts: lower --max-tilt"),
    "config_floor": ("max_tilt", "the arm reaches below the floor in most configurations"),
    "config_base": ("max_tilt", "the arm touches its base in most configurations"),
}


@dataclass(frozen=True)
class GeneratorOptions:
    """Options of :func:`generate_worlds` (see the module docstring). Lengths in m, angles in rad."""

    n_obstacles: int = 10
    size_range: tuple = (0.01, 0.05)
    region: tuple = DEFAULT_REGION
    max_tilt: float = DEFAULT_MAX_TILT
    min_separation: float = 0.5
    reach: float = 0.9
    between: float = 0.3
    between_sigma: float = 0.05
    clearance: float = 0.01
    floor_z: float = 0.0
    max_tries: int = 200_000


def _check_options(o: GeneratorOptions, src: str) -> None:
    def bad(fld, v, why):
        raise InputError(src, fld, v, why)

    if isinstance(o.n_obstacles, bool) or int(o.n_obstacles) != o.n_obstacles or o.n_obstacles < 0:
        bad("n_obstacles", o.n_obstacles, "must be an integer >= 0")
    lo, hi = (float(x) for x in o.size_range)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        bad("size_range", list(o.size_range), "need 0 < min <= max, finite")
    r = o.region
    if len(r) != 6 or not all(math.isfinite(float(v)) for v in r) or not (r[0] < r[1] and r[2] < r[3] and r[4] < r[5]):
        bad("region", list(r), "expected xmin < xmax, ymin < ymax, zmin < zmax (6 finite numbers)")
    if not 0 < o.max_tilt <= math.pi / 2:
        bad("max_tilt", o.max_tilt, "must be in (0, pi/2] rad")
    for name in ("min_separation", "clearance", "between_sigma"):
        v = getattr(o, name)
        if not (math.isfinite(v) and v >= 0):
            bad(name, v, "must be finite and >= 0")
    if not (math.isfinite(o.reach) and o.reach > 0):
        bad("reach", o.reach, "must be > 0")
    if not 0 <= o.between <= 1:
        bad("between", o.between, "must be a fraction in [0, 1]")


def _sampling_box(arm: ExtendedArm):
    lo = np.where(np.isfinite(arm.lower), arm.lower, -math.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, math.pi)
    return lo, hi


def _base_box(arm: ExtendedArm) -> Obstacle:
    """Axis-aligned bounding box of the base capsule (world frame)."""
    c = arm.robot.base_capsule
    lo = np.minimum(c.a, c.b) - c.radius
    hi = np.maximum(c.a, c.b) + c.radius
    return Obstacle(0.5 * (lo + hi), hi - lo)


def _config_reject(arm, q, opts, base_box=None) -> str | None:
    """Why configuration q fails the start/goal test (a key of _HINTS), or None."""
    if geometry.contact_normal_tilt(arm, q) > opts.max_tilt:
        return "tilt"
    if not geometry.rests(arm, q)[0]:
        return "rest"
    if geometry.min_height(arm, q) < opts.floor_z:
        return "config_floor"
    bb = base_box or _base_box(arm)
    d = geometry.arm_obstacle_distances(arm, q, [bb])[3:, 0]  # forearm onward, tray, object, gripper
    return None if bool(np.all(d > 0.0)) else "config_base"


def _give_up(what: str, draws: int, reasons: dict, value, src: str = "<api>"):
    """InputError naming the option to change: the one behind most rejections (_HINTS)."""
    total = max(1, sum(reasons.values()))
    top = max(reasons, key=reasons.get) if reasons else "arm"
    sized = {k: v for k, v in reasons.items() if k in ("arm", "floor", "base")}
    if top == "region" and sum(sized.values()) > 0.1 * total:  # many centres miss the region even at the
        top = max(sized, key=sized.get)  # defaults (near-path draws): not the culprit
    fld, hint = _HINTS[top]
    shares = ", ".join(
        f"{100 * n / total:.0f}% {k.replace('config_', '')}" for k, n in sorted(reasons.items(), key=lambda kv: -kv[1])
    )
    return InputError(
        src, fld, value(fld) if callable(value) else value, f"{what} after {draws} draws (rejected: {shares}): {hint}"
    )


def _option_value(opts):
    return lambda fld: (
        list(opts.region)
        if fld == "region"
        else (round(math.degrees(opts.max_tilt), 6) if fld == "max_tilt" else getattr(opts, fld))
    )


def _sample_config(arm, rng, opts, bb, lo, hi, budget):
    reasons: dict = {}
    n = 0
    while budget[0] > 0 and n < MAX_CONFIG_DRAWS:
        budget[0] -= 1
        n += 1
        q = rng.uniform(lo, hi)
        why = _config_reject(arm, q, opts, bb)
        if why is None:
            return q
        reasons[why] = reasons.get(why, 0) + 1
    raise _give_up("no admissible start/goal configuration", n, reasons, _option_value(opts))


def _between_point(arm, rng, q_start, q_goal, sigma):
    s = rng.uniform(0.15, 0.85)
    q = q_start + s * (q_goal - q_start)
    which = rng.integers(0, 3)
    if which == 0:  # a point on a wrist/bracelet capsule axis
        a, b, _ = geometry.capsule_points(arm, q)
        j = rng.integers(3, arm.n_q)
        p = a[j] + rng.uniform() * (b[j] - a[j])
    elif which == 1:  # a point on the tray plate
        R, c, half = geometry.tray_box(arm, q)
        p = c + R @ (half * rng.uniform(-1, 1, 3))
    else:  # the object's centre
        R, c, _ = geometry.object_box(arm, q)
        p = c
    return p + rng.normal(0.0, sigma, 3)


def _sample_obstacle(arm, rng, opts, q_start, q_goal, between, shoulder, budget, reasons=None):
    """One obstacle by rejection (at most MAX_OBSTACLE_DRAWS draws); ``reasons`` counts the rejections."""
    r = np.asarray(opts.region, float)
    rlo, rhi = r[0::2], r[1::2]
    reasons = {} if reasons is None else reasons
    n = 0

    def no(why):
        reasons[why] = reasons.get(why, 0) + 1

    while budget[0] > 0 and n < MAX_OBSTACLE_DRAWS:
        budget[0] -= 1
        n += 1
        size = rng.uniform(opts.size_range[0], opts.size_range[1], 3)
        c = _between_point(arm, rng, q_start, q_goal, opts.between_sigma) if between else rng.uniform(rlo, rhi)
        if np.any(c < rlo) or np.any(c > rhi) or np.linalg.norm(c - shoulder) > opts.reach:
            no("region")
            continue
        if c[2] - 0.5 * size[2] < opts.floor_z:
            no("floor")
            continue
        o = Obstacle(c, size)
        if geometry.base_obstacle_distances(arm, [o])[0] <= 0.0:
            no("base")
            continue
        if any(geometry.in_collision(arm, q, [o], opts.clearance) for q in (q_start, q_goal)):
            no("arm")
            continue
        return o
    raise _give_up(
        "could not place an obstacle" + (" near the start-goal path" if between else ""), n, reasons, _option_value(opts)
    )


def check_feasible(arm: ExtendedArm, opts: GeneratorOptions, src: str = "<api>") -> None:
    """Refuse, before any draw, settings no world can meet (InputError naming the option)."""
    r = np.asarray(opts.region, float)
    rlo, rhi = r[0::2], r[1::2]
    shoulder = geometry.link_poses(arm, np.zeros(arm.n_q))[1][1]
    near = np.clip(shoulder, rlo, rhi)
    gap = float(np.linalg.norm(near - shoulder))
    if opts.n_obstacles and gap > opts.reach:
        why = f"no centre in it is within reach {opts.reach:g} m of the shoulder at {np.round(shoulder, 3).tolist()}"
        raise InputError(src, "region", list(opts.region), f"{why} (nearest point {gap:.3f} m away): move or enlarge --region")
    s_min = float(opts.size_range[0])
    if opts.n_obstacles and rhi[2] - 0.5 * s_min < opts.floor_z:
        why = f"zmax {rhi[2]:g} m is below half the smallest side ({s_min:g} m) above the floor: every box would reach below it"
        raise InputError(src, "region", list(opts.region), f"{why}; raise zmax or use smaller sizes")
    lo, hi = _sampling_box(arm)
    widest = float(np.linalg.norm(hi - lo))
    if opts.min_separation >= widest:
        why = f"no start and goal are this far apart (the joint ranges allow < {widest:.3f} rad)"
        raise InputError(src, "min_separation", opts.min_separation, why)


def generate_world(index: int, seed: int, arm: ExtendedArm | None = None, opts: GeneratorOptions | None = None) -> World:
    """World ``index`` of ``seed`` (see the module docstring); validated like a loaded file."""
    arm = arm or ExtendedArm(load_robot())
    opts = opts or GeneratorOptions()
    rng = np.random.default_rng([int(seed), int(index)])
    lo, hi = _sampling_box(arm)
    bb = _base_box(arm)
    budget = [int(opts.max_tries)]
    q_start = _sample_config(arm, rng, opts, bb, lo, hi, budget)
    for _ in range(MAX_GOAL_TRIES):
        q_goal = _sample_config(arm, rng, opts, bb, lo, hi, budget)
        if np.linalg.norm(q_goal - q_start) > opts.min_separation:
            break
    else:
        why = f"no goal this far from the start in {MAX_GOAL_TRIES} admissible goals: lower --min-separation"
        raise InputError("<api>", "min_separation", opts.min_separation, why)
    shoulder = geometry.link_poses(arm, np.zeros(arm.n_q))[1][1]
    n = int(opts.n_obstacles)
    n_between = int(round(opts.between * n))
    obstacles, reasons, used = [], {}, {True: 0, False: 0}
    for k in range(n):
        between = k < n_between
        b0 = budget[0]
        obstacles.append(_sample_obstacle(arm, rng, opts, q_start, q_goal, between, shoulder, budget, reasons))
        used[between] += b0 - budget[0]
        placed = (k + 1) if between else (k + 1 - n_between)
        left = (n_between - k - 1) if between else (n - k - 1)
        projected = used[True] + used[False] + used[between] / placed * left + (n - n_between if between else 0)
        if placed >= 5 and projected > OBSTACLE_DRAW_BUDGET:
            what = f"{n} obstacles would take about {projected:.0f} draws (at most {OBSTACLE_DRAW_BUDGET}; {placed} placed)"
            raise _give_up(what, used[True] + used[False], reasons, _option_value(opts))
    return make_world(q_start, q_goal, obstacles, arm=arm, name=f"world_{index:03d}", seed=index)


def generate_worlds(
    n: int,
    seed: int,
    n_obstacles: int = 10,
    size_range=(0.01, 0.05),
    region=DEFAULT_REGION,
    max_tilt: float = DEFAULT_MAX_TILT,
    arm: ExtendedArm | None = None,
    progress=None,
    **options,
) -> list[World]:
    """``n`` random worlds (WAITR Sec. V-C protocol, choices in the module docstring).

    Args:
        n: number of worlds. seed: integer seed (world i uses ``default_rng([seed, i])``).
        n_obstacles: boxes per world. size_range: (min, max) side length [m].
        region: (xmin, xmax, ymin, ymax, zmin, zmax) box for obstacle centres [m], base frame.
        max_tilt: largest angle between the contact normal and world up at start and goal [rad].
        arm: the extended arm (default: packaged Gen3, default tray and object).
        progress: optional callable(i) called after each world.
        options: other :class:`GeneratorOptions` fields (min_separation, reach, between, ...).
    Returns:
        list of validated World objects named world_000, world_001, ...
    """
    opts = GeneratorOptions(
        n_obstacles=n_obstacles, size_range=tuple(size_range), region=tuple(region), max_tilt=max_tilt, **options
    )
    _check_options(opts, "<api>")
    if isinstance(n, bool) or int(n) != n or n < 0:
        raise InputError("<api>", "n", n, "must be an integer >= 0")
    arm = arm or ExtendedArm(load_robot())
    check_feasible(arm, opts)
    out = []
    for i in range(int(n)):
        out.append(generate_world(i, seed, arm, opts))
        if progress is not None:
            progress(i)
    return out


def _parse_region(region) -> tuple:
    if isinstance(region, str):
        try:
            vals = tuple(float(v) for v in region.split(","))
        except ValueError:
            raise InputError("<command line>", "--region", region, "expected 6 comma-separated numbers") from None
    else:
        vals = tuple(float(v) for v in region)
    if len(vals) != 6:
        raise InputError("<command line>", "--region", region, "expected 6 numbers xmin,xmax,ymin,ymax,zmin,zmax")
    return vals


def _world_or_say_which(i, seed, arm, opts) -> World:
    """generate_world, its InputError saying which world (of which seed) could not be made."""
    try:
        return generate_world(i, seed, arm, opts)
    except InputError as e:
        raise InputError(e.file, e.field, e.value, f"world {i} of seed {seed}: {e.reason}") from None


_FLAGS = {
    "n_obstacles": "--obstacles",
    "size_range": "--size-min/--size-max",
    "region": "--region",
    "max_tilt": "--max-tilt",
    "min_separation": "--min-separation",
    "between": "--between",
}


@contextmanager
def _as_flags():
    """InputErrors of the generator's options re-raised naming the command-line flags (one line)."""
    try:
        yield
    except InputError as e:
        raise InputError("<command line>", _FLAGS.get(e.field, e.field), e.value, e.reason) from None


def generate_cli(
    n: int,
    seed: int,
    out,
    n_obstacles: int = 10,
    size_range=(0.01, 0.05),
    region=DEFAULT_REGION,
    fmt: str = "csv",
    max_tilt_deg: float = MAX_TILT_DEG,
    min_separation: float = 0.5,
    between: float = 0.3,
) -> list[Path]:
    """Write DIR/world_000.csv (or .toml) ... and print a summary table; returns the paths."""
    from rich.console import Console
    from rich.markup import escape
    from rich.progress import Progress
    from rich.table import Table

    if fmt not in ("csv", "toml"):
        raise InputError("<command line>", "--format", fmt, "expected csv or toml")
    if n < 1:
        raise InputError("<command line>", "--n", n, "must be >= 1")
    region = _parse_region(region)
    if not 0 < max_tilt_deg <= 90:
        raise InputError("<command line>", "--max-tilt", max_tilt_deg, "must be in (0, 90] deg")
    opts = GeneratorOptions(
        n_obstacles=n_obstacles,
        size_range=tuple(size_range),
        region=region,
        max_tilt=math.radians(max_tilt_deg),
        min_separation=min_separation,
        between=between,
    )
    arm = ExtendedArm(load_robot())
    with _as_flags():
        _check_options(opts, "<command line>")
        check_feasible(arm, opts, "<command line>")
    console = Console()
    t0 = time.perf_counter()
    worlds, paths = [], []
    with Progress(console=console, transient=True) as bar, _as_flags():  # every world before any file is written
        task = bar.add_task("generating worlds", total=n)
        for i in range(n):
            worlds.append(_world_or_say_which(i, seed, arm, opts))
            bar.advance(task)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for w in worlds:
        p = out / f"{w.name}.{fmt}"
        p.write_text(world_to_csv(w) if fmt == "csv" else world_to_toml(w))
        paths.append(p)
    dt = time.perf_counter() - t0
    ends = [(w, q) for w in worlds for q in (w.q_start, w.q_goal)]
    tilts = np.degrees([geometry.contact_normal_tilt(arm, q) for _, q in ends])
    seps = np.array([np.linalg.norm(w.q_goal - w.q_start) for w in worlds])
    clear = np.array([geometry.arm_obstacle_distances(arm, q, w.obstacles).min(initial=np.inf) for w, q in ends])
    clear = clear.reshape(-1, 2).min(axis=1)
    t = Table(title=f"{n} worlds, seed {seed} -> {out}")
    t.add_column("quantity")
    for col in ("min", "median", "max"):
        t.add_column(col, justify="right")
    for label, v in (
        ("tray tilt at start/goal [deg]", tilts),
        ("||q_goal - q_start|| [rad]", seps),
        ("clearance at start/goal [m]", clear),
    ):
        t.add_row(escape(label), f"{np.min(v):.3f}", f"{np.median(v):.3f}", f"{np.max(v):.3f}")
    console.print(t)
    console.print(
        f"{n_obstacles} obstacles per world (sides {size_range[0]}-{size_range[1]} m, "
        f"{int(round(between * n_obstacles))} near the start-goal line); {fmt.upper()} files; "
        f"{dt:.2f} s ({1e3 * dt / n:.0f} ms per world)"
    )
    return paths
