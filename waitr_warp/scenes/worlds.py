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
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from waitr_warp.scenes import geometry
from waitr_warp.errors import InputError, WaitrError
from waitr_warp.model.robot import ExtendedArm, load_robot
from waitr_warp.scenes.scenario import Obstacle, World, make_world, world_to_csv, world_to_toml

DEFAULT_REGION = (-0.9, 0.9, -0.9, 0.9, 0.0, 1.2)
DEFAULT_MAX_TILT = math.radians(17.0)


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


def config_ok(arm: ExtendedArm, q, opts: GeneratorOptions, base_box: Obstacle | None = None) -> bool:
    """The start/goal acceptance test of the generator (tilt, rest, floor, base), without obstacles."""
    if geometry.contact_normal_tilt(arm, q) > opts.max_tilt:
        return False
    if not geometry.rests(arm, q)[0]:
        return False
    if geometry.min_height(arm, q) < opts.floor_z:
        return False
    bb = base_box or _base_box(arm)
    d = geometry.arm_obstacle_distances(arm, q, [bb])[3:, 0]      # forearm onward, tray, object, gripper
    return bool(np.all(d > 0.0))


def _sample_config(arm, rng, opts, bb, lo, hi, budget):
    for _ in range(budget[0]):
        budget[0] -= 1
        q = rng.uniform(lo, hi)
        if config_ok(arm, q, opts, bb):
            return q
    raise WaitrError(f"no admissible configuration found within {opts.max_tries} draws; relax max_tilt")


def _between_point(arm, rng, q_start, q_goal, sigma):
    s = rng.uniform(0.15, 0.85)
    q = q_start + s * (q_goal - q_start)
    which = rng.integers(0, 3)
    if which == 0:                                   # a point on a wrist/bracelet capsule axis
        a, b, _ = geometry.capsule_points(arm, q)
        j = rng.integers(3, arm.n_q)
        p = a[j] + rng.uniform() * (b[j] - a[j])
    elif which == 1:                                 # a point on the tray plate
        R, c, half = geometry.tray_box(arm, q)
        p = c + R @ (half * rng.uniform(-1, 1, 3))
    else:                                            # the object's centre
        R, c, _ = geometry.object_box(arm, q)
        p = c
    return p + rng.normal(0.0, sigma, 3)


def _sample_obstacle(arm, rng, opts, q_start, q_goal, between, shoulder, budget):
    r = np.asarray(opts.region, float)
    rlo, rhi = r[0::2], r[1::2]
    for _ in range(budget[0]):
        budget[0] -= 1
        size = rng.uniform(opts.size_range[0], opts.size_range[1], 3)
        c = _between_point(arm, rng, q_start, q_goal, opts.between_sigma) if between else rng.uniform(rlo, rhi)
        if np.any(c < rlo) or np.any(c > rhi) or np.linalg.norm(c - shoulder) > opts.reach:
            continue
        if c[2] - 0.5 * size[2] < opts.floor_z:
            continue
        o = Obstacle(c, size)
        if geometry.base_obstacle_distances(arm, [o])[0] <= 0.0:
            continue
        if geometry.in_collision(arm, q_start, [o], opts.clearance):
            continue
        if geometry.in_collision(arm, q_goal, [o], opts.clearance):
            continue
        return o
    raise WaitrError(f"could not place an obstacle within {opts.max_tries} draws; enlarge region or reach")


def generate_world(index: int, seed: int, arm: ExtendedArm | None = None,
                   opts: GeneratorOptions | None = None) -> World:
    """World ``index`` of ``seed`` (see the module docstring); validated like a loaded file."""
    arm = arm or ExtendedArm(load_robot())
    opts = opts or GeneratorOptions()
    rng = np.random.default_rng([int(seed), int(index)])
    lo, hi = _sampling_box(arm)
    bb = _base_box(arm)
    budget = [int(opts.max_tries)]
    q_start = _sample_config(arm, rng, opts, bb, lo, hi, budget)
    while True:
        q_goal = _sample_config(arm, rng, opts, bb, lo, hi, budget)
        if np.linalg.norm(q_goal - q_start) > opts.min_separation:
            break
    shoulder = geometry.link_poses(arm, np.zeros(arm.n_q))[1][1]
    n_between = int(round(opts.between * opts.n_obstacles))
    obstacles = [_sample_obstacle(arm, rng, opts, q_start, q_goal, k < n_between, shoulder, budget)
                 for k in range(int(opts.n_obstacles))]
    return make_world(q_start, q_goal, obstacles, arm=arm, name=f"world_{index:03d}", seed=index)


def generate_worlds(n: int, seed: int, n_obstacles: int = 10, size_range=(0.01, 0.05),
                    region=DEFAULT_REGION, max_tilt: float = DEFAULT_MAX_TILT, arm: ExtendedArm | None = None,
                    progress=None, **options) -> list[World]:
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
    opts = GeneratorOptions(n_obstacles=n_obstacles, size_range=tuple(size_range), region=tuple(region),
                            max_tilt=max_tilt, **options)
    _check_options(opts, "<api>")
    if isinstance(n, bool) or int(n) != n or n < 0:
        raise InputError("<api>", "n", n, "must be an integer >= 0")
    arm = arm or ExtendedArm(load_robot())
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


def generate_cli(n: int, seed: int, out, n_obstacles: int = 10, size_range=(0.01, 0.05),
                 region=DEFAULT_REGION, fmt: str = "csv", max_tilt_deg: float = 17.0,
                 min_separation: float = 0.5, between: float = 0.3) -> list[Path]:
    """Write DIR/world_000.csv (or .toml) ... and print a summary table; returns the paths."""
    from rich.console import Console
    from rich.progress import Progress
    from rich.markup import escape
    from rich.table import Table

    if fmt not in ("csv", "toml"):
        raise InputError("<command line>", "--format", fmt, "expected csv or toml")
    if n < 1:
        raise InputError("<command line>", "--n", n, "must be >= 1")
    region = _parse_region(region)
    if not 0 < max_tilt_deg <= 90:
        raise InputError("<command line>", "--max-tilt", max_tilt_deg, "must be in (0, 90] deg")
    opts = GeneratorOptions(n_obstacles=n_obstacles, size_range=tuple(size_range), region=region,
                            max_tilt=math.radians(max_tilt_deg), min_separation=min_separation, between=between)
    try:
        _check_options(opts, "<command line>")
    except InputError as e:
        flag = {"n_obstacles": "--obstacles", "size_range": "--size-min/--size-max", "region": "--region",
                "max_tilt": "--max-tilt", "min_separation": "--min-separation",
                "between": "--between"}.get(e.field, e.field)
        raise InputError(e.file, flag, e.value, e.reason) from None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    console = Console()
    arm = ExtendedArm(load_robot())
    t0 = time.perf_counter()
    worlds, paths = [], []
    with Progress(console=console, transient=True) as bar:
        task = bar.add_task("generating worlds", total=n)
        for i in range(n):
            w = generate_world(i, seed, arm, opts)
            p = out / f"{w.name}.{fmt}"
            p.write_text(world_to_csv(w) if fmt == "csv" else world_to_toml(w))
            worlds.append(w)
            paths.append(p)
            bar.advance(task)
    dt = time.perf_counter() - t0
    tilts = np.degrees([[geometry.contact_normal_tilt(arm, w.q_start), geometry.contact_normal_tilt(arm, w.q_goal)]
                        for w in worlds])
    seps = np.array([np.linalg.norm(w.q_goal - w.q_start) for w in worlds])
    clear = np.array([min(geometry.arm_obstacle_distances(arm, w.q_start, w.obstacles).min(initial=np.inf),
                          geometry.arm_obstacle_distances(arm, w.q_goal, w.obstacles).min(initial=np.inf))
                      for w in worlds])
    t = Table(title=f"{n} worlds, seed {seed} -> {out}")
    t.add_column("quantity")
    t.add_column("min", justify="right")
    t.add_column("median", justify="right")
    t.add_column("max", justify="right")
    for label, v in (("tray tilt at start/goal [deg]", tilts.ravel()), ("||q_goal - q_start|| [rad]", seps),
                     ("clearance at start/goal [m]", clear)):
        t.add_row(escape(label), f"{np.min(v):.3f}", f"{np.median(v):.3f}", f"{np.max(v):.3f}")
    console.print(t)
    console.print(f"{n_obstacles} obstacles per world (sides {size_range[0]}-{size_range[1]} m, "
                  f"{int(round(between * n_obstacles))} near the start-goal line); {fmt.upper()} files; "
                  f"{dt:.2f} s ({1e3 * dt / n:.0f} ms per world)")
    return paths
