"""Scenario files: loading, round trips, and one clear error line (exit code 2) for each bad input."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from waitr_warp.cli import app
from waitr_warp.errors import InputError
from waitr_warp.model.robot import DEFAULT_ROBOT
from waitr_warp.scenes import geometry
from waitr_warp.scenes.scenario import (
    Obstacle,
    PlannerSettings,
    UncertaintySpec,
    load_scenario,
    make_world,
    world_to_csv,
    world_to_toml,
)

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "scenarios" / "default.toml"
BASE = DEFAULT.read_text()


@pytest.fixture(scope="module")
def world():
    return load_scenario(DEFAULT)


def test_default_scenario_loads(world):
    assert world.name == "default" and len(world.obstacles) == 4
    assert world.arm.obj.mu == 0.6 and world.planner.n_intervals == 40
    assert world.planner.k_range == tuple([math.pi / 72] * 7)
    assert world.planner.hlp == "sl"  # the file says hlp = "straight_line", the long spelling of "sl"
    for q in (world.q_start, world.q_goal):
        assert geometry.contact_normal_tilt(world.arm, q) < math.radians(1.0)
        assert not geometry.in_collision(world.arm, q, world.obstacles)
    # +-3 % on every body (links lumped with gripper and tray, then the object)
    iv = world.intervals
    np.testing.assert_allclose(iv.mass_hi / iv.nominal.mass, 1.03)
    np.testing.assert_allclose(iv.mass_lo / iv.nominal.mass, 0.97)
    assert world.controller.eps_p == pytest.approx(0.00316, abs=1e-5)  # V_M = 1e-3, sigma_m = 8.03, K_r = 5


def _same_world(a, b):
    np.testing.assert_array_equal(a.q_start, b.q_start)
    np.testing.assert_array_equal(a.q_goal, b.q_goal)
    assert len(a.obstacles) == len(b.obstacles)
    for o1, o2 in zip(a.obstacles, b.obstacles):
        np.testing.assert_array_equal(o1.center, o2.center)
        np.testing.assert_array_equal(o1.size, o2.size)


def test_toml_round_trip(world, tmp_path):
    text = world_to_toml(world)
    p = tmp_path / "again.toml"
    p.write_text(text)
    w2 = load_scenario(p)
    _same_world(world, w2)
    assert (w2.arm.tray, w2.arm.obj, w2.planner, w2.controller, w2.uncertainty, w2.seed, w2.name) == (
        world.arm.tray,
        world.arm.obj,
        world.planner,
        world.controller,
        world.uncertainty,
        world.seed,
        world.name,
    )
    np.testing.assert_array_equal(w2.intervals.inertia_hi, world.intervals.inertia_hi)
    assert world_to_toml(w2) == text


def test_toml_round_trip_with_custom_object_robot_file_and_per_link_uncertainty(tmp_path):
    robot = tmp_path / "robots" / "gen3_copy.toml"
    robot.parent.mkdir()
    robot.write_text(DEFAULT_ROBOT.read_text())
    text = BASE.replace(
        '[object]\nshape = "box"\nsize = [0.058, 0.058, 0.058]\nmass = 0.172\n'
        "inertia = [7.385e-5, 7.385e-5, 7.385e-5, 0.0, 0.0, 0.0]\ncom_height = 0.029\n"
        "contact_radius = 0.029\nmu = 0.6\n",
        '[robot]\nfile = "robots/gen3_copy.toml"\n\n'
        '[object]\nshape = "cylinder"\nsize = [0.07, 0.07, 0.1]\nmass = 0.3\nmu = 0.4\n',
    )
    text = text.replace("link_mass_percent = 3.0", "link_mass_percent = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]")
    assert "cylinder" in text and "[1.0, 2.0" in text
    p = tmp_path / "custom.toml"
    p.write_text(text)
    w = load_scenario(p)
    o = w.arm.obj
    assert o.shape == "cylinder" and o.inertia is None  # derived from shape, size, mass
    assert o.com_height == pytest.approx(0.05) and o.contact_radius == pytest.approx(0.035)
    np.testing.assert_allclose(w.intervals.mass_hi[:7] / w.intervals.nominal.mass[:7], 1 + np.arange(1, 8) / 100)
    assert Path(w.arm.robot.source).resolve() == robot.resolve()
    p2 = tmp_path / "custom2.toml"
    p2.write_text(world_to_toml(w))
    w2 = load_scenario(p2)
    _same_world(w, w2)
    assert w2.arm.obj == o and w2.uncertainty == w.uncertainty
    assert Path(w2.arm.robot.source).resolve() == robot.resolve()


def test_csv_round_trip_and_defaults(world, tmp_path):
    text = world_to_csv(world)
    lines = text.strip().splitlines()
    assert len(lines) == 3 + len(world.obstacles) and lines[2] == ",".join(["NaN"] * 7)
    assert all(ln.endswith(",NaN") and len(ln.split(",")) == 7 for ln in lines[3:])
    p = tmp_path / "w.csv"
    p.write_text(text)
    w2 = load_scenario(p)
    _same_world(world, w2)
    assert world_to_csv(w2) == text
    assert w2.name == "w" and w2.planner == PlannerSettings() and w2.uncertainty == UncertaintySpec()
    # CSV -> TOML -> CSV keeps the world
    p3 = tmp_path / "w.toml"
    p3.write_text(world_to_toml(w2))
    assert world_to_csv(load_scenario(p3)) == text


def test_csv_tolerates_blank_lines_crlf_and_six_column_obstacles(world, tmp_path):
    rows = world_to_csv(world).strip().splitlines()
    rows[3] = rows[3][: -len(",NaN")]
    p = tmp_path / "loose.csv"
    p.write_text("\r\n".join(rows[:3] + [""] + rows[3:]) + "\r\n")
    _same_world(world, load_scenario(p))


def test_make_world_validates(world):
    w = make_world(world.q_start, world.q_goal, [(o.center, o.size) for o in world.obstacles])
    _same_world(world, w)
    with pytest.raises(InputError) as e:
        make_world(world.q_start, np.zeros(7))
    assert e.value.field == "goal" and "slip" in e.value.reason


# ---------------------------------------------------------------------------------------------- bad input


def _tray_center_at_start():
    w = load_scenario(DEFAULT)
    return geometry.tray_box(w.arm, w.q_start)[1]


def _start(q):
    return "start = [" + ", ".join(repr(float(v)) for v in q) + "]"


START = [-0.384, 1.583, -0.851, -1.069, -0.474, -1.483, -0.959]
OLD_START = "start = [-0.384, 1.583, -0.851, -1.069, -0.474, -1.483, -0.959]"
OLD_GOAL = "goal = [-1.545, 1.57, -0.704, -0.799, -0.573, -1.744, -0.982]"


def _tipping_goal():
    q = np.array(START)
    q[5] += 0.2  # tilt the tray by about 11 deg: no slip (mu 0.6), but a tall narrow object tips
    return q


TOML_CASES = {
    "unknown top key": (lambda s: s.replace("seed = 0\n", "seed = 0\nobstacle = 3\n"), "obstacle", "unknown key"),
    "typo in a table": (lambda s: s.replace("mu = 0.6", "muu = 0.6"), "object.muu", "unknown key"),
    "typo in planner": (lambda s: s.replace("t_plan = 1.0", "tplan = 1.0"), "planner.tplan", "unknown key"),
    "typo in obstacle": (
        lambda s: s.replace("center = [0.5, 0.0, 0.72]", "centre = [0.5, 0.0, 0.72]"),
        "obstacles[0].centre",
        "unknown key",
    ),
    "not a number": (lambda s: s.replace("mass = 0.172", 'mass = "heavy"'), "object.mass", "number"),
    "nan in start": (
        lambda s: s.replace(OLD_START, "start = [nan, 1.583, -0.851, -1.069, -0.474, -1.483, -0.959]"),
        "start",
        "finite",
    ),
    "inf in a size": (
        lambda s: s.replace("size = [0.05, 0.05, 0.05]", "size = [0.05, inf, 0.05]"),
        "obstacles[0].size",
        "finite",
    ),
    "wrong length": (lambda s: s.replace(OLD_START, "start = [-0.384, 1.583, -0.851, -1.069, -0.474, -1.483]"), "start", "7"),
    "negative size": (
        lambda s: s.replace("size = [0.05, 0.05, 0.05]", "size = [-0.05, 0.05, 0.05]"),
        "obstacles[0].size",
        "> 0",
    ),
    "zero mass": (lambda s: s.replace("mass = 0.172", "mass = 0.0"), "object.mass", "> 0"),
    "negative mu": (lambda s: s.replace("mu = 0.6", "mu = -0.6"), "object.mu", "> 0"),
    "unknown shape": (lambda s: s.replace('shape = "box"', 'shape = "sphere"'), "object.shape", "box"),
    "joint limit": (
        lambda s: s.replace(OLD_START, "start = [-0.384, 2.5, -0.851, -1.069, -0.474, -1.483, -0.959]"),
        "start[1]",
        "limits",
    ),
    "t_plan >= t_final": (lambda s: s.replace("t_plan = 1.0", "t_plan = 2.0"), "planner.t_plan", "t_final"),
    "n_intervals 0": (lambda s: s.replace("n_intervals = 40", "n_intervals = 0"), "planner.n_intervals", ">= 1"),
    "n_intervals float": (lambda s: s.replace("n_intervals = 40", "n_intervals = 4.5"), "planner.n_intervals", "integer"),
    "k_range length": (lambda s: s.replace("k_range = 0.04363323129985824", "k_range = [0.1, 0.2]"), "planner.k_range", "7"),
    "controller zero": (lambda s: s.replace("K_r = 5.0", "K_r = 0.0"), "controller.K_r", "> 0"),
    "uncertainty >= 100%": (
        lambda s: s.replace("object_mass_percent = 3.0", "object_mass_percent = 150.0"),
        "uncertainty.object_mass_percent",
        "100",
    ),
    "start in collision": (
        lambda s: (
            s
            + "\n[[obstacles]]\ncenter = [%r, %r, %r]\nsize = [0.02, 0.02, 0.02]\n" % tuple(map(float, _tray_center_at_start()))
        ),
        "start",
        "collision",
    ),
    "obstacle in the base": (
        lambda s: s + "\n[[obstacles]]\ncenter = [0.0, 0.0, 0.08]\nsize = [0.02, 0.02, 0.02]\n",
        "obstacles[4]",
        "base",
    ),
    "goal: object slides off": (lambda s: s.replace(OLD_GOAL, "goal = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]"), "goal", "slip"),
    "start: tray upside down": (
        lambda s: s.replace(OLD_START, _start(np.array(START) + [0, 0, 0, 0, 0, 0, math.pi])),
        "start",
        "f_z",
    ),
    "goal: tall object tips": (
        lambda s: (
            s.replace(OLD_GOAL, "goal = " + _start(_tipping_goal())[8:])
            .replace("size = [0.058, 0.058, 0.058]", "size = [0.02, 0.02, 0.2]")
            .replace("com_height = 0.029", "com_height = 0.1")
            .replace("contact_radius = 0.029", "contact_radius = 0.01")
            .replace("inertia = [7.385e-5, 7.385e-5, 7.385e-5, 0.0, 0.0, 0.0]\n", "")
        ),
        "goal",
        "tip",
    ),
    "TOML syntax": (lambda s: s.replace("seed = 0", "seed = = 0"), "<toml>", "TOML"),
    "missing robot file": (
        lambda s: s.replace("[object]", '[robot]\nfile = "nowhere.toml"\n\n[object]'),
        "robot.file",
        "not found",
    ),
}

CSV_BASE = (
    "-0.384,1.583,-0.851,-1.069,-0.474,-1.483,-0.959\n-1.545,1.57,-0.704,-0.799,-0.573,-1.744,-0.982\n"
    "NaN,NaN,NaN,NaN,NaN,NaN,NaN\n0.5,0.0,0.72,0.05,0.05,0.05,NaN\n"
)

CSV_CASES = {
    "csv short start": (lambda s: s.replace("-0.384,1.583,", "1.583,", 1), "start", "7"),
    "csv not a number": (lambda s: s.replace("-1.545,1.57,-0.704", "-1.545,1.57,abc"), "row 2, column 3", "number"),
    "csv no separator": (lambda s: s.replace("NaN,NaN,NaN,NaN,NaN,NaN,NaN\n", ""), "row 3", "NaN"),
    "csv nan in goal": (lambda s: s.replace("-1.545,1.57", "NaN,1.57"), "goal", "finite"),
    "csv short obstacle": (
        lambda s: s.replace("0.5,0.0,0.72,0.05,0.05,0.05,NaN", "0.5,0.0,0.72,0.05,0.05"),
        "obstacles[0] (row 4)",
        "Lx",
    ),
    "csv negative size": (lambda s: s.replace("0.05,0.05,0.05,NaN", "0.05,-0.05,0.05,NaN"), "obstacles[0].size", "> 0"),
    "csv joint limit": (lambda s: s.replace("-0.384,1.583", "-0.384,2.9"), "start[1]", "limits"),
    "csv goal collision": (
        lambda s: s + "%r,%r,%r,0.03,0.03,0.03,NaN\n" % tuple(map(float, _goal_tray_center())),
        "goal",
        "collision",
    ),
}


def _goal_tray_center():
    w = load_scenario(DEFAULT)
    return geometry.tray_box(w.arm, w.q_goal)[1]


def _write_case(tmp_path, name, cases, base, suffix):
    edit, fld, why = cases[name]
    text = edit(base)
    assert text != base, f"case {name!r} did not change the file"
    p = tmp_path / ("case" + suffix)
    p.write_text(text)
    return p, fld, why


@pytest.mark.parametrize("name", list(TOML_CASES) + list(CSV_CASES))
def test_bad_input_is_one_error_line_and_exit_code_2(name, tmp_path):
    if name in TOML_CASES:
        p, fld, why = _write_case(tmp_path, name, TOML_CASES, BASE, ".toml")
    else:
        p, fld, why = _write_case(tmp_path, name, CSV_CASES, CSV_BASE, ".csv")
    with pytest.raises(InputError) as e:
        load_scenario(p)
    assert e.value.file == str(p) and e.value.field == fld
    assert why in e.value.reason
    result = CliRunner().invoke(app, ["show", str(p), "--out", str(tmp_path / "x.png")])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {p}: {fld} = ")
    assert "Traceback" not in result.output
    assert not (tmp_path / "x.png").exists()


def test_missing_file_and_subprocess_exit_code(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(BASE.replace("mu = 0.6", "muu = 0.6"))
    r = subprocess.run(
        [sys.executable, "-m", "waitr_warp.cli", "show", str(bad)], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert r.returncode == 2
    assert (
        r.stderr.strip() == f"error: {bad}: object.muu = 0.6: unknown key "
        f"(allowed: com_height, contact_radius, inertia, mass, mu, shape, size)"
    )
    assert "Traceback" not in r.stderr + r.stdout
    result = CliRunner().invoke(app, ["show", str(tmp_path / "nowhere.csv")])
    assert result.exit_code == 2 and "file not found" in result.output


def test_obstacle_type():
    o = Obstacle([0, 0, 1], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(o.lo, [-0.05, -0.1, 0.85])
    np.testing.assert_allclose(o.hi, [0.05, 0.1, 1.15])


def test_readme_example_loads(tmp_path):
    text = (ROOT / "scenarios" / "README.md").read_text()
    block = text.split("```toml\n", 1)[1].split("```", 1)[0]
    p = tmp_path / "example.toml"
    p.write_text(block)
    w = load_scenario(p)
    assert w.name == "example" and w.arm.obj.shape == "cylinder" and w.arm.obj.mu == 0.36
    assert w.planner.k_range[0] == 0.0982 and w.uncertainty.object_mass_percent == 5.0


def test_every_shipped_scenario_loads():
    """The example worlds, the main job's embedded worlds (scenarios/main/) and ARMTD's Fetch scenes
    (scenarios/armtd/, read by waitr_warp.armtd.scene) are all valid."""
    from pathlib import Path

    from waitr_warp.armtd.scene import is_armtd_scene, load_scene
    from waitr_warp.scenes.scenario import load_scenario

    root = Path(__file__).resolve().parents[1] / "scenarios"
    # scenarios/armtd_authors/raw/: the ARMTD authors' files verbatim (their own format, converted by
    # waitr_warp.armtd.authors into the TOML scenes one folder up; tests/test_armtd_authors.py reads them)
    files = sorted(p for p in root.rglob("*") if p.suffix in (".toml", ".csv") and "raw" not in p.relative_to(root).parts)
    assert len([p for p in files if p.parent.name == "main"]) == 3
    assert len([p for p in files if p.parent.name == "armtd"]) >= 6
    assert len([p for p in files if p.parent.name == "armtd_authors"]) == 100
    for p in files:
        if is_armtd_scene(p):
            sc = load_scene(p)
            assert sc.start.shape == (7,) and sc.goal.shape == (7,) and len(sc.obstacles) > 0, p
            continue
        w = load_scenario(p)
        assert w.q_start.shape == (7,), p
