"""Random worlds (WAITR Sec. V-C protocol): determinism, validity, obstacle counts and sizes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from waitr_warp.cli import app
from waitr_warp.scenes import geometry
from waitr_warp.scenes.scenario import load_scenario, world_to_csv
from waitr_warp.scenes.worlds import DEFAULT_REGION, GeneratorOptions, generate_cli, generate_worlds

ROOT = Path(__file__).resolve().parents[1]


def _files(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def test_same_seed_same_files_different_seed_different(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    generate_cli(n=3, seed=7, out=a)
    generate_cli(n=3, seed=7, out=b)
    generate_cli(n=3, seed=8, out=c)
    fa, fb, fc = _files(a), _files(b), _files(c)
    assert list(fa) == ["world_000.csv", "world_001.csv", "world_002.csv"]
    assert fa == fb
    assert all(fa[k] != fc[k] for k in fa)


def test_world_i_depends_only_on_seed_and_index():
    w2 = generate_worlds(2, seed=3)
    w4 = generate_worlds(4, seed=3)
    assert [world_to_csv(w) for w in w2] == [world_to_csv(w) for w in w4[:2]]


@pytest.fixture(scope="module")
def worlds():
    return generate_worlds(8, seed=11)


def test_generated_worlds_follow_the_protocol(worlds):
    opts = GeneratorOptions()
    arm = worlds[0].arm
    shoulder = geometry.link_poses(arm, np.zeros(7))[1][1]
    lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    r = np.asarray(DEFAULT_REGION)
    for w in worlds:
        assert len(w.obstacles) == 10
        sizes = np.array([o.size for o in w.obstacles])
        centers = np.array([o.center for o in w.obstacles])
        assert np.all(sizes >= 0.01) and np.all(sizes <= 0.05)
        assert np.all(centers >= r[0::2]) and np.all(centers <= r[1::2])
        assert np.all(np.linalg.norm(centers - shoulder, axis=1) <= opts.reach)
        assert np.all(centers[:, 2] - 0.5 * sizes[:, 2] >= 0.0)
        assert np.linalg.norm(w.q_goal - w.q_start) > opts.min_separation
        for q in (w.q_start, w.q_goal):
            assert np.all(q >= lo) and np.all(q <= hi)
            assert geometry.contact_normal_tilt(w.arm, q) <= math.radians(17.0)
            assert geometry.rests(w.arm, q)[0]
            assert geometry.arm_obstacle_distances(w.arm, q, w.obstacles).min() > opts.clearance
            assert geometry.min_height(w.arm, q) >= 0.0
        assert np.all(geometry.base_obstacle_distances(w.arm, w.obstacles) > 0)


def test_some_obstacles_lie_near_the_start_goal_line(worlds):
    """About 3 of 10 obstacles are drawn near the straight joint-space path; they should, on
    average, come much closer to the arm along that path than the uniformly placed ones."""
    near, uniform = [], []
    s = np.linspace(0, 1, 21)
    for w in worlds:
        d = np.array(
            [geometry.arm_obstacle_distances(w.arm, w.q_start + t * (w.q_goal - w.q_start), w.obstacles).min(0) for t in s]
        ).min(0)
        near += list(d[:3])
        uniform += list(d[3:])
    assert np.median(near) < 0.5 * np.median(uniform)
    assert np.mean(np.array(near) <= 0.0) > 0.3  # many actually block the naive path


def test_every_generated_file_passes_validation(tmp_path):
    paths = generate_cli(n=4, seed=5, out=tmp_path / "csv")
    paths += generate_cli(n=2, seed=5, out=tmp_path / "toml", fmt="toml", n_obstacles=4, size_range=(0.02, 0.03))
    for p in paths:
        w = load_scenario(p)
        assert len(w.obstacles) == (10 if p.suffix == ".csv" else 4)
    # the TOML and CSV of the same (seed, index) hold the same start and goal
    np.testing.assert_array_equal(
        load_scenario(tmp_path / "csv" / "world_001.csv").q_start, load_scenario(tmp_path / "toml" / "world_001.toml").q_start
    )


def test_options_change_the_worlds():
    w = generate_worlds(2, seed=0, n_obstacles=3, size_range=(0.04, 0.04), max_tilt=math.radians(5), between=0.0)
    for x in w:
        assert len(x.obstacles) == 3
        np.testing.assert_allclose([o.size for o in x.obstacles], 0.04)
        assert geometry.contact_normal_tilt(x.arm, x.q_start) <= math.radians(5)


def test_packaged_random_worlds_load():
    files = sorted((ROOT / "scenarios" / "random").glob("world_*.csv"))
    assert len(files) >= 2
    for p in files:
        assert len(load_scenario(p).obstacles) == 10


@pytest.mark.parametrize(
    "args,flag",
    [
        (["--region", "1,2,3"], "--region"),
        (["--region", "0,-1,0,1,0,1"], "--region"),
        (["--size-min", "0.05", "--size-max", "0.01"], "--size-min/--size-max"),
        (["--max-tilt", "120"], "--max-tilt"),
        (["--format", "xml"], "--format"),
        (["--between", "2"], "--between"),
    ],
)
def test_cli_rejects_bad_options(args, flag, tmp_path):
    r = CliRunner().invoke(app, ["worlds", "generate", "--n", "1", "--out", str(tmp_path / "o"), *args])
    assert r.exit_code == 2
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: <command line>: {flag} = ")


def test_cli_generate_writes_and_summarises(tmp_path):
    r = CliRunner().invoke(app, ["worlds", "generate", "--n", "2", "--seed", "4", "--out", str(tmp_path / "w")])
    assert r.exit_code == 0, r.output
    assert "2 worlds, seed 4" in r.output and "tray tilt" in r.output
    assert sorted(p.name for p in (tmp_path / "w").iterdir()) == ["world_000.csv", "world_001.csv"]
