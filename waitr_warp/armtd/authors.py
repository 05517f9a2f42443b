"""The ARMTD authors' 100 saved Random Obstacles scenes, converted to our scenes.

Source: GitHub ``ramvasudevan/arm_planning``, ``simulator_files/testing/saved_worlds/20200127/``,
``scene_NNN_MMM.csv`` (NNN = 4, 8, ..., 40 random boxes, MMM = 1..10), BSD-3-Clause; the files are
kept verbatim in ``scenarios/armtd_authors/raw/`` with the licence beside them (``SOURCE.md`` there
names the commits). Each file: row 1 the start (6 joints) [rad], row 2 the goal, a NaN row, then one
box per row (centre x, y, z, side lengths x, y, z) [m] in the authors' world frame.

Frame transform (facts of the authors' Fetch model, ``simulator_files/agents/robot_arm_3D_fetch.m``,
read for numbers only): their shoulder pan joint sits at :data:`THEIR_PAN` = (-0.03265, 0, 0.72601) m
with every joint axis as in the URDF (z, y, x, y, x, y) and no rotation between the frames; ours (Fetch
``base_link``, torso at its lowest) at (0.03265, 0, 0.72601) m. So a point maps by a pure translation,
``p_base_link = p_theirs + SHIFT`` with :data:`SHIFT` = (0.0653, 0, 0) m, and the joint angles are the
same numbers; our 7th joint (the wrist roll, which the authors do not plan) is 0 at start and goal.

The authors' world adds the Fetch's floor, base, torso tower and head as four more boxes
(``scene.AUTHORS_FIXED``, already in ``base_link``): every converted scene carries them after the 4-40
random boxes, so the whole robot is collidable in planning and crash detection.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from waitr_warp.errors import InputError

from .scene import AUTHORS_FIXED, Scene, scene_to_toml

#: the authors' shoulder pan joint in their world frame [m]
THEIR_PAN = np.array([-0.03265, 0.0, 0.72601])
#: their frame -> base_link: p_base_link = p_theirs + SHIFT [m]
SHIFT = np.array([0.0653, 0.0, 0.0])
#: where the raw files and the converted scenes live (the package's repository checkout)
ROOT = Path(__file__).resolve().parents[2] / "scenarios" / "armtd_authors"
RAW = ROOT / "raw"
#: box counts and scene numbers of the 100 files
COUNTS = tuple(range(4, 41, 4))
NUMBERS = tuple(range(1, 11))
SOURCE = "github.com/ramvasudevan/arm_planning simulator_files/testing/saved_worlds/20200127 (BSD-3-Clause)"


def names() -> list[str]:
    """The 100 scene names, scene_004_001 ... scene_040_010 (count-major, the paper's order)."""
    return [f"scene_{n:03d}_{m:03d}" for n in COUNTS for m in NUMBERS]


def read_raw(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start (6,), goal (6,), boxes (n, 6)) of one authors' CSV, in their frame; errors name the
    file, the row and the value."""
    p = Path(path)
    if not p.is_file():
        raise InputError(p, "scene", str(p), "file not found")
    rows = [r for r in p.read_text().replace("\r", "").split("\n") if r.strip()]
    if len(rows) < 3:
        raise InputError(p, "rows", len(rows), "expected start, goal, a NaN row and boxes")
    vals = []
    for i, r in enumerate(rows):
        try:
            v = [float(x) for x in r.split(",")]
        except ValueError:
            raise InputError(p, f"row {i + 1}", r, "not comma-separated numbers") from None
        if len(v) != 6:
            raise InputError(p, f"row {i + 1}", r, "expected 6 numbers")
        vals.append(v)
    a = np.array(vals)
    if not np.all(np.isnan(a[2])):
        raise InputError(p, "row 3", rows[2], "expected the NaN separator row")
    if not (np.all(np.isfinite(a[:2])) and np.all(np.isfinite(a[3:]))):
        raise InputError(p, "rows", None, "start, goal and boxes must be finite")
    if np.any(a[3:, 3:] <= 0):
        raise InputError(p, "box sizes", a[3:, 3:].min(), "every side must be > 0")
    return a[0], a[1], a[3:]


def convert(path, name: str | None = None) -> Scene:
    """One authors' CSV as a Scene in ``base_link`` (module docstring): the start and goal with the wrist
    roll 0, the random boxes shifted by :data:`SHIFT`, then the floor, base, tower and head boxes."""
    start, goal, boxes = read_raw(path)
    q = [np.r_[v, 0.0] for v in (start, goal)]
    obs = [(np.round(b[:3] + SHIFT, 9), b[3:].copy()) for b in boxes]  # round: 0.37209, not 0.37209000000000003
    obs += [(np.array(c, float), np.array(s, float)) for _, c, s in AUTHORS_FIXED]
    return Scene(name or Path(path).stem, q[0], q[1], obs, str(path))


def n_random(scene: Scene) -> int:
    """The number of random boxes of a converted scene (its obstacles less the four fixed ones)."""
    return len(scene.obstacles) - len(AUTHORS_FIXED)


def write_all(raw=RAW, out=ROOT) -> list[Path]:
    """Convert the 100 raw files into ``out/scene_NNN_MMM.toml``; returns the paths."""
    paths = []
    for nm in names():
        s = convert(Path(raw) / f"{nm}.csv", nm)
        comment = (
            f"The ARMTD authors' saved scene {nm} ({n_random(s)} random boxes + floor, base, tower, head).\n"
            f"Source: {SOURCE}; raw file and licence: raw/{nm}.csv, raw/LICENSE.\n"
            f"Converted by waitr_warp.armtd.authors: their frame + ({SHIFT[0]}, 0, 0) m = base_link; wrist roll 0."
        )
        p = Path(out) / f"{nm}.toml"
        p.write_text(scene_to_toml(s, comment))
        paths.append(p)
    return paths


def load_all(root=ROOT) -> list[Scene]:
    """The 100 converted scenes (``scenarios/armtd_authors/*.toml``) in :func:`names` order."""
    from .scene import load_scene

    return [load_scene(Path(root) / f"{nm}.toml") for nm in names()]


def start_goal_distance(scene: Scene) -> float:
    """||goal - start||_2 over the 6 planned joints, wrapped on the continuous ones [rad]."""
    d = np.asarray(scene.goal - scene.start, float)[:6]
    for j in (2, 4):  # upperarm and forearm roll
        d[j] = (d[j] + math.pi) % (2 * math.pi) - math.pi
    return float(np.linalg.norm(d))
