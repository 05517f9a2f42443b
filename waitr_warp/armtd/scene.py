"""ARMTD scenes for the Fetch: a start, a goal and box obstacles (TOML), and the Random Obstacles set.

Schema (every length in metres, robot base frame = Fetch ``base_link``; angles in rad)::

    name = "random_017"
    robot = "fetch"              # marks an ARMTD scene (WAITR scenarios have no such key)
    start = [7 numbers]
    goal = [7 numbers]
    [[obstacles]]
    center = [x, y, z]
    size = [Lx, Ly, Lz]          # full side lengths, each in (0, 10]

Random Obstacles (paper, Sec. V-B): scene i has 4 (1 + (i mod 100) // 10) boxes (4, 8, ..., 40 for
i = 0..99) of sides uniform in [1, 50] cm, centres uniform in the arm's reach (within 1.1 m of the
shoulder, in front of the torso), none overlapping the base/torso keep-out box; start and goal uniform
within the joint limits (the wrist roll shared), free of collision and self-intersection for ARMTD's
volumes (their prisms, which contain the cylinders).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from waitr_warp.errors import InputError
from .geometry import config_checks

MAX_OBSTACLES = 1000
SIZE_RANGE = (0.01, 0.50)
SHOULDER = np.array([0.14965, 0.0, 0.78601])  # shoulder_lift joint at q = 0 [m]
REACH = 1.1
#: base and torso keep-out box (lo, hi) [m]: generated obstacles stay out of it
BASE_BOX = (np.array([-0.40, -0.32, -0.10]), np.array([0.22, 0.32, 0.90]))


@dataclass
class Scene:
    """One ARMTD task. start, goal: (7,) [rad]; obstacles: list of (center (3,), size (3,)) [m]."""

    name: str
    start: np.ndarray
    goal: np.ndarray
    obstacles: list = field(default_factory=list)
    source: str = "<api>"


def is_armtd_scene(path) -> bool:
    """True for a TOML file whose top level says ``robot = "fetch"`` (cheap; no validation)."""
    p = Path(path)
    if p.suffix.lower() != ".toml" or not p.is_file():
        return False
    try:
        return tomllib.loads(p.read_bytes().decode("utf-8-sig")).get("robot") == "fetch"
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def _vec(src, d, key, n, where):
    v = d.get(key)
    if not isinstance(v, list) or len(v) != n or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise InputError(src, f"{where}{key}", v, f"expected a list of {n} numbers")
    a = np.asarray(v, float)
    if not np.all(np.isfinite(a)):
        raise InputError(src, f"{where}{key}", v, "must be finite")
    return a


def scene_from_dict(d: dict, src: str = "<api>", arm=None) -> Scene:
    """Validate a parsed scene table (errors name the file, field and value)."""
    from .model import FETCH
    from waitr_warp.model.robot import load_arm

    arm = load_arm(FETCH) if arm is None else arm
    if d.get("robot") != "fetch":
        raise InputError(src, "robot", d.get("robot"), 'expected "fetch" (an ARMTD scene)')
    q = {}
    for key in ("start", "goal"):
        q[key] = _vec(src, d, key, arm.n_q, "")
        bad = np.flatnonzero((q[key] < arm.lower - 1e-9) | (q[key] > arm.upper + 1e-9))
        if bad.size:
            j = int(bad[0])
            raise InputError(src, f"{key}[{j}]", float(q[key][j]),
                             f"outside the joint limits [{arm.lower[j]}, {arm.upper[j]}] of {arm.robot.joints[j].name}")
    obs = d.get("obstacles", [])
    if not isinstance(obs, list):
        raise InputError(src, "obstacles", obs, "expected an array of tables [[obstacles]]")
    if len(obs) > MAX_OBSTACLES:
        raise InputError(src, "obstacles", len(obs), f"at most {MAX_OBSTACLES} obstacles")
    boxes = []
    for i, o in enumerate(obs):
        w = f"obstacles[{i}]."
        if not isinstance(o, dict):
            raise InputError(src, f"obstacles[{i}]", o, "expected a table {center, size}")
        c, s = _vec(src, o, "center", 3, w), _vec(src, o, "size", 3, w)
        if np.any(s <= 0) or np.any(s > 10.0):
            raise InputError(src, f"{w}size", list(s), "every side must be in (0, 10] m")
        if np.any(np.abs(c) > 100.0):
            raise InputError(src, f"{w}center", list(c), "|each coordinate| must be <= 100 m")
        boxes.append((c, s))
    name = d.get("name", Path(src).stem if src != "<api>" else "scene")
    return Scene(str(name), q["start"], q["goal"], boxes, src)


def load_scene(path, arm=None) -> Scene:
    """Read and validate an ARMTD scene TOML file."""
    p = Path(path)
    if not p.is_file():
        raise InputError(p, "scene", str(p), "file not found" if not p.exists() else "not a file")
    if p.stat().st_size > 1_000_000:
        raise InputError(p, "scene", str(p), "file too large for a scene (> 1 MB)")
    try:
        d = tomllib.loads(p.read_bytes().decode("utf-8-sig"))
    except UnicodeDecodeError as e:
        raise InputError(p, "scene", str(p), f"not UTF-8 text (byte {e.start})") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(p, "<toml>", None, f"not valid TOML: {' '.join(str(e).split())}") from None
    return scene_from_dict(d, str(p), arm)


def scene_to_toml(s: Scene, comment: str = "") -> str:
    f = lambda a: "[" + ", ".join(repr(float(x)) for x in a) + "]"  # noqa: E731
    out = [f"# {line}" for line in comment.splitlines()] + ["# ARMTD scene (schema: waitr_warp/armtd/scene.py)",
                                                            f'name = "{s.name}"', 'robot = "fetch"',
                                                            f"start = {f(s.start)}", f"goal = {f(s.goal)}"]
    for c, sz in s.obstacles:
        out += ["", "[[obstacles]]", f"center = {f(c)}", f"size = {f(sz)}"]
    return "\n".join(out) + "\n"


def _boxes_overlap(c, s, lo, hi) -> bool:
    return bool(np.all(c + 0.5 * s >= lo) and np.all(c - 0.5 * s <= hi))


def _sample_q(arm, rng) -> np.ndarray:
    lo = np.where(np.isfinite(arm.lower), arm.lower, -math.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, math.pi)
    return rng.uniform(lo, hi)


def random_scene(index: int, seed: int = 0, m=None) -> Scene:
    """Random Obstacles scene ``index`` of ``seed`` (depends only on both)."""
    from .model import make_model

    m = make_model() if m is None else m
    arm, vols, pairs = m.arm, m.volumes, m.pairs
    rng = np.random.default_rng([seed, index, 13])
    n_obs = 4 * (1 + (index % 100) // 10)
    for _ in range(10000):
        start = _sample_q(arm, rng)
        goal = _sample_q(arm, rng)
        goal[-1] = start[-1]  # ARMTD plans 6 DOFs: the wrist roll only turns the gripper
        _, sx = config_checks(arm, vols, pairs, np.stack([start, goal]), [])
        if not sx.any():
            break
    else:
        raise RuntimeError("no start/goal free of self-intersection found")
    obstacles = []
    tries = 0
    while len(obstacles) < n_obs:
        tries += 1
        if tries > 200000:
            raise RuntimeError(f"scene {index}: could not place {n_obs} obstacles")
        size = rng.uniform(*SIZE_RANGE, size=3)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        c = SHOULDER + d * REACH * rng.uniform(0, 1) ** (1 / 3)
        if c[0] < -0.2 or _boxes_overlap(c, size, *BASE_BOX):
            continue
        hit, _ = config_checks(arm, vols, pairs, np.stack([start, goal]), [(c, size)])
        if hit.any():
            continue
        obstacles.append((c, size))
    return Scene(f"random_{seed}_{index:03d}", start, goal, obstacles)


def generate_cli(n: int, seed: int, out) -> list[Path]:
    """Write ``n`` Random Obstacles scenes as TOML files under ``out`` (world_000.toml, ...)."""
    from .model import make_model

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    m = make_model()
    paths = []
    for i in range(n):
        s = random_scene(i, seed, m)
        p = out / f"world_{i:03d}.toml"
        p.write_text(scene_to_toml(s, f"Random Obstacles scene {i} of seed {seed} "
                                      f"(waitr worlds generate --robot fetch --n {n} --seed {seed}): {len(s.obstacles)} boxes"))
        paths.append(p)
    return paths
