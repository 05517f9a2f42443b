"""ARMTD scenes for the Fetch: a start, a goal and box obstacles (TOML), and the Random Obstacles set.

Schema (every length in metres, robot base frame = Fetch ``base_link``; angles in rad)::

    name = "random_017"
    robot = "fetch"              # marks an ARMTD scene (WAITR scenarios have no such key)
    start = [7 numbers]
    goal = [7 numbers]
    link_radius = 0.073          # optional: ARMTD's link cylinders [m] for this scene (default 0.146)
    [[obstacles]]
    center = [x, y, z]
    size = [Lx, Ly, Lz]          # full side lengths, each in (0, 10]

Random Obstacles (paper, Sec. V-B): scene i has 4 (1 + (i mod 100) // 10) boxes (4, 8, ..., 40 for
i = 0..99) of sides uniform in [1, 50] cm, centres uniform in the arm's reach (within 1.1 m of the
shoulder, in front of the torso), none overlapping the base/torso keep-out box; start and goal uniform
within the joint limits (the wrist roll shared), free of collision and self-intersection for ARMTD's
volumes (their prisms, which contain the cylinders) and clear by the RRT's :data:`CLEARANCE` (its
octagonal prisms, ``RrtOptions.margin``), so that every scene is valid for ``--hlp sl`` and ``--hlp rrt``.

Style ``"authors"`` follows the rules of the authors' public scene generator instead (facts read from
GitHub ramvasudevan/arm_planning; docs/armtd.md, armtd8/armtd9; no code taken): centres
uniform in a box around the arm, every box at least :data:`AUTHORS_GAP` from the arm (radius
:data:`AUTHORS_RADIUS` volumes) at start and goal and from every other random box, start and goal at
least :data:`AUTHORS_MIN_DIST` apart (2-norm over the planned joints), and the base, torso tower, head
and floor as four more obstacles (:data:`AUTHORS_FIXED`); start and goal also clear by the RRT's
:data:`CLEARANCE` of those four and of self-intersection. Their frame's origin lies 0.0653 m behind
``base_link`` along x (their shoulder pan joint sits at x = -0.03265 m, ours at +0.03265 m); every
number below is shifted into ``base_link`` so that the layout relative to the arm is theirs.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from waitr_warp.errors import InputError

from .geometry import CLEARANCE, config_checks

MAX_OBSTACLES = 1000
#: the reason given when the ARMTD planner is handed a Gen3 (WAITR) scenario or CSV world
GEN3_SCENE_HINT = (
    'not an ARMTD scene (no robot = "fetch"): a Gen3 (WAITR) scenario, for --planner waitr or armour '
    "(study: waitr+..., armour+..., not+...); ARMTD plans on Fetch scenes (scenarios/armtd/, "
    "waitr worlds generate --robot fetch)"
)
SIZE_RANGE = (0.01, 0.50)
SHOULDER = np.array([0.14965, 0.0, 0.78601])  # shoulder_lift joint at q = 0 [m]
REACH = 1.1
#: base and torso keep-out box (lo, hi) [m]: generated obstacles stay out of it
BASE_BOX = (np.array([-0.40, -0.32, -0.10]), np.array([0.22, 0.32, 0.90]))

#: scene styles of :func:`random_scene`
STYLES = ("paper", "authors")
_DX = 0.0653  # their frame -> base_link: + this along x [m]
#: the authors' box of obstacle centres (lo, hi) [m], base_link
AUTHORS_CENTRES = (np.array([-0.48 + _DX, -1.14, 0.25]), np.array([1.11 + _DX, 1.14, 1.52]))
AUTHORS_GAP = 0.05  # clearance of each random box from the arm (start, goal) and from the other boxes [m]
AUTHORS_RADIUS = 0.073  # link radius the clearance is measured from [m] (their buffer 0.146 / 2)
AUTHORS_MIN_DIST = 2.912  # smallest ||goal - start||_2 over the planned joints [rad]
#: floor, base, tower, head: (name, centre, size) [m], base_link
AUTHORS_FIXED = (
    ("floor", (-0.0331 + _DX, 0.0, 0.005), (2.7196, 2.7196, 0.005)),
    ("base", (-0.058 + _DX, 0.0, 0.1778), (0.5588, 0.5588, 0.3556)),
    ("tower", (-0.2359 + _DX, 0.0, 0.6868), (0.2032, 0.3302, 0.6624)),
    ("head", (-0.058 + _DX, 0.0, 1.0816), (0.3302, 0.2794, 0.127)),
)


#: the Fetch's own body as boxes (floor, base, torso tower, head; the authors' four fixed obstacles, in
#: base_link): ``run_trial(robot_body=True)`` and the authors' scenes make the whole robot collidable
BODY = tuple((np.array(c, float), np.array(sz, float)) for _, c, sz in AUTHORS_FIXED)


def with_body(obstacles) -> list:
    """``obstacles`` [(centre, size)] followed by those of :data:`BODY` not already among them (equal
    centre and size to 1e-9 m)."""
    out = [(np.asarray(c, float), np.asarray(sz, float)) for c, sz in ((o[0], o[1]) for o in obstacles)]
    for c, sz in BODY:
        if not any(np.allclose(c, oc, atol=1e-9) and np.allclose(sz, osz, atol=1e-9) for oc, osz in out):
            out.append((c.copy(), sz.copy()))
    return out


@dataclass
class Scene:
    """One ARMTD task. start, goal: (7,) [rad]; obstacles: list of (center (3,), size (3,)) [m];
    link_radius: the radius [m] of the arm's link cylinders the scene was made for (None: the
    default arm's, 0.146 m); trials build their arm with it (armtd.model.fetch_arm)."""

    name: str
    start: np.ndarray
    goal: np.ndarray
    obstacles: list = field(default_factory=list)
    source: str = "<api>"
    link_radius: float | None = None

    def arm(self):
        """The Fetch with this scene's link cylinders (armtd.model.fetch_arm), or None for the default arm."""
        from .model import fetch_arm

        return None if self.link_radius is None else fetch_arm(self.link_radius)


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
    from waitr_warp.model.robot import load_arm

    from .model import FETCH

    arm = load_arm(FETCH) if arm is None else arm
    if d.get("robot") != "fetch":
        raise InputError(
            src,
            "robot",
            d.get("robot"),
            GEN3_SCENE_HINT if "robot" not in d or isinstance(d.get("robot"), dict) else 'expected "fetch" (an ARMTD scene)',
        )
    known = {"name", "robot", "start", "goal", "link_radius", "obstacles", "description"}
    for k in d:
        if k not in known:
            raise InputError(src, k, d[k], f"unknown key of an ARMTD scene (allowed: {', '.join(sorted(known))})")
    from waitr_warp.scenes.scenario import check_angles

    q = {}
    for key in ("start", "goal"):
        q[key] = _vec(src, d, key, arm.n_q, "")
        check_angles(src, key, q[key])  # |q| <= 1e4 rad: the continuous joints have no limits to catch 1e20
        bad = np.flatnonzero((q[key] < arm.lower - 1e-9) | (q[key] > arm.upper + 1e-9))
        if bad.size:
            j = int(bad[0])
            raise InputError(
                src,
                f"{key}[{j}]",
                float(q[key][j]),
                f"outside the joint limits [{arm.lower[j]}, {arm.upper[j]}] of {arm.robot.joints[j].name}",
            )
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
        for k in o:
            if k not in ("center", "size"):
                raise InputError(src, f"{w}{k}", o[k], "unknown key (allowed: center, size)")
        c, s = _vec(src, o, "center", 3, w), _vec(src, o, "size", 3, w)
        if np.any(s <= 0) or np.any(s > 10.0):
            raise InputError(src, f"{w}size", list(s), "every side must be in (0, 10] m")
        if np.any(np.abs(c) > 100.0):
            raise InputError(src, f"{w}center", list(c), "|each coordinate| must be <= 100 m")
        boxes.append((c, s))
    r = d.get("link_radius")
    if r is not None and not (isinstance(r, (int, float)) and not isinstance(r, bool) and math.isfinite(r) and 0 < r < 1):
        raise InputError(src, "link_radius", r, "must be a number in (0, 1) m")
    name = d.get("name", Path(src).stem if src != "<api>" else "scene")
    return Scene(str(name), q["start"], q["goal"], boxes, src, None if r is None else float(r))


def load_scene(path, arm=None) -> Scene:
    """Read and validate an ARMTD scene TOML file."""
    p = Path(path)
    if not p.is_file():
        raise InputError(p, "scene", str(p), "file not found" if not p.exists() else "not a file")
    if p.suffix.lower() == ".csv":
        raise InputError(
            p,
            "scene",
            str(p),
            "a CSV world is a Gen3 (WAITR) world, for --planner waitr or armour; "
            'ARMTD plans on Fetch scenes (TOML with robot = "fetch")',
        )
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
    out = [f"# {line}" for line in comment.splitlines()] + [
        "# ARMTD scene (schema: waitr_warp/armtd/scene.py)",
        f'name = "{s.name}"',
        'robot = "fetch"',
        f"start = {f(s.start)}",
        f"goal = {f(s.goal)}",
    ]
    if s.link_radius is not None:
        out.append(f"link_radius = {float(s.link_radius)!r}")
    for c, sz in s.obstacles:
        out += ["", "[[obstacles]]", f"center = {f(c)}", f"size = {f(sz)}"]
    return "\n".join(out) + "\n"


def _boxes_overlap(c, s, lo, hi) -> bool:
    return bool(np.all(c + 0.5 * s >= lo) and np.all(c - 0.5 * s <= hi))


def _sample_q(arm, rng) -> np.ndarray:
    lo = np.where(np.isfinite(arm.lower), arm.lower, -math.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, math.pi)
    return rng.uniform(lo, hi)


def random_scene(index: int, seed: int = 0, m=None, style: str = "paper") -> Scene:
    """Random Obstacles scene ``index`` of ``seed`` (depends only on both and ``style``: "paper", the
    module docstring's rules, or "authors", the authors' generator's rules)."""
    from .model import make_model

    if style not in STYLES:
        raise ValueError(f"style = {style!r}: expected one of {', '.join(STYLES)}")
    if style == "authors":
        return _authors_scene(index, seed)
    m = make_model() if m is None else m
    arm, vols, pairs = m.arm, m.volumes, m.pairs
    rng = np.random.default_rng([seed, index, 13])
    n_obs = 4 * (1 + (index % 100) // 10)
    for _ in range(10000):
        start = _sample_q(arm, rng)
        goal = _sample_q(arm, rng)
        goal[-1] = start[-1]  # ARMTD plans 6 DOFs: the wrist roll only turns the gripper
        if (
            _rrt_clear(arm, vols, pairs, np.stack([start, goal]), [])
            and not config_checks(arm, vols, pairs, np.stack([start, goal]), [])[1].any()
        ):
            break
    else:
        raise RuntimeError("no start/goal free of self-intersection found")

    def propose():
        size = rng.uniform(*SIZE_RANGE, size=3)
        d = rng.normal(size=3)
        return SHOULDER + d / np.linalg.norm(d) * REACH * rng.uniform(0, 1) ** (1 / 3), size

    def accept(c, size, _):
        return not (
            c[0] < -0.2
            or _boxes_overlap(c, size, *BASE_BOX)
            or config_checks(arm, vols, pairs, np.stack([start, goal]), [(c, size)])[0].any()
            or not _rrt_clear(arm, vols, pairs, np.stack([start, goal]), [(c, size)], self_too=False)
        )

    return Scene(f"random_{seed}_{index:03d}", start, goal, _place(index, n_obs, propose, accept))


def _rrt_clear(arm, vols, pairs, Q, obstacles, self_too: bool = True) -> bool:
    """Every configuration of Q clear of ``obstacles`` (and of self-intersection) by :data:`CLEARANCE`,
    as the RRT checks start and goal (octagonal prisms, ``armtd.rrt.ConfigChecker``)."""
    hit, sx = config_checks(arm, vols, pairs, Q, obstacles, CLEARANCE, octagon=True)
    return not (hit.any() or (self_too and sx.any()))


def _place(index: int, n_obs: int, propose, accept) -> list:
    """Rejection sampling of ``n_obs`` boxes: ``propose()`` -> (centre, size), kept when
    ``accept(centre, size, boxes so far)``."""
    boxes = []
    for _ in range(200000):
        if len(boxes) == n_obs:
            return boxes
        c, size = propose()
        if accept(c, size, boxes):
            boxes.append((c, size))
    if len(boxes) == n_obs:
        return boxes
    raise RuntimeError(f"scene {index}: could not place {n_obs} obstacles")


def _authors_scene(index: int, seed: int) -> Scene:
    """Scene ``index`` of ``seed`` under the authors' generator's rules (module docstring): obstacles
    are the random boxes followed by the four of :data:`AUTHORS_FIXED`."""
    from waitr_warp.model.joint_space import wrap_diff

    from .model import fetch_arm, load_volumes

    arm = fetch_arm(AUTHORS_RADIUS)
    vols, pairs = load_volumes(arm)
    fixed = [(np.array(c, float), np.array(sz, float)) for _, c, sz in AUTHORS_FIXED]
    cont = ~np.isfinite(arm.lower)
    rng = np.random.default_rng([seed, index, 29])
    n_obs = 4 * (1 + (index % 100) // 10)
    for _ in range(100000):
        start = _sample_q(arm, rng)
        goal = _sample_q(arm, rng)
        goal[-1] = start[-1]  # 6 planned joints: the wrist roll only turns the gripper
        if np.linalg.norm(wrap_diff(goal - start, cont)[:-1]) < AUTHORS_MIN_DIST:
            continue
        hit, sx = config_checks(arm, vols, pairs, np.stack([start, goal]), fixed)
        if not (hit.any() or sx.any()) and _rrt_clear(arm, vols, pairs, np.stack([start, goal]), fixed):
            break
    else:
        raise RuntimeError(f"scene {index}: no start/goal pair free of the base, tower, head and floor found")

    def propose():
        return rng.uniform(*AUTHORS_CENTRES), rng.uniform(*SIZE_RANGE, size=3)

    def accept(c, size, boxes):
        return not (
            any(_boxes_overlap(c, size + 2 * AUTHORS_GAP, oc - 0.5 * osz, oc + 0.5 * osz) for oc, osz in boxes)
            or config_checks(arm, vols, pairs, np.stack([start, goal]), [(c, size)], margin=AUTHORS_GAP)[0].any()
        )

    return Scene(
        f"authors_{seed}_{index:03d}", start, goal, _place(index, n_obs, propose, accept) + fixed, link_radius=AUTHORS_RADIUS
    )


def generate_cli(n: int, seed: int, out, style: str = "paper") -> list[Path]:
    """Write ``n`` Random Obstacles scenes of ``style`` as TOML files under ``out`` (world_000.toml, ...)."""
    from .model import make_model

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    m = make_model() if style == "paper" else None
    paths = []
    flag = "" if style == "paper" else f" --style {style}"
    for i in range(n):
        s = random_scene(i, seed, m, style)
        p = out / f"world_{i:03d}.toml"
        p.write_text(
            scene_to_toml(
                s,
                f"Random Obstacles scene {i} of seed {seed} "
                f"(waitr worlds generate --robot fetch --n {n} --seed {seed}{flag}): {len(s.obstacles)} boxes",
            )
        )
        paths.append(p)
    return paths
