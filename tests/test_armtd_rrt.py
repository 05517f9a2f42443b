"""ARMTD's RRT-Connect high-level planner (waitr_warp/armtd/rrt.py): paths clear by an independent
check (MuJoCo's exact cylinders at dense interpolation), goal reached, determinism, option errors."""

from __future__ import annotations

import numpy as np
import pytest

from waitr_warp.armtd import geometry as G
from waitr_warp.armtd import model as M
from waitr_warp.armtd import rrt as R
from waitr_warp.errors import InputError
from waitr_warp.model.joint_space import wrap_diff

START = np.array([0.8, 0, 0, 0, 0, 0, 0.0])
GOAL = np.array([-0.8, 0, 0, 0, 0, 0, 0.0])
OBS = [(np.array([0.7, 0.0, 0.95]), np.array([0.1, 0.1, 0.2]))]  # above the arm, on the pan sweep


@pytest.fixture(scope="module")
def model():
    return M.make_model(device="cpu")


@pytest.fixture(scope="module")
def planned(model):
    return R.RrtPlanner(model, OBS, R.RrtOptions(seed=1, shortcut=100)).plan(START, GOAL)


def _contacts(model, path, step=0.005):
    """MuJoCo contacts (exact cylinders) along the polyline ``path`` sampled every ``step`` [rad]."""
    from waitr_warp.armtd.run import Playback

    cont = ~np.isfinite(model.arm.lower)
    sim = Playback(model.arm, model.volumes, model.pairs, OBS, path[0])
    for a, b in zip(path[:-1], path[1:]):
        d = wrap_diff(b - a, cont)
        n = max(int(np.ceil(np.abs(d).max() / step)), 1)
        for t in np.arange(1, n + 1) / n:
            sim.set(a + t * d, np.zeros(7), np.zeros(7))
    return [e for e in sim.events if e["kind"] != "joint_limit"]


def test_path_clear_by_mujoco_and_reaches_goal(model, planned):
    assert planned["found"]
    P = planned["path"]
    cont = ~np.isfinite(model.arm.lower)
    assert np.allclose(P[0], START) and np.abs(wrap_diff(P[-1] - GOAL, cont)).max() < 1e-9
    assert not _contacts(model, P)
    # the independent check can fail: the straight line start -> goal hits the box
    assert _contacts(model, np.stack([START, GOAL]))
    assert planned["length_rad"] > np.linalg.norm(GOAL - START)  # went around


def test_deterministic_for_a_seed(model, planned):
    again = R.RrtPlanner(model, OBS, R.RrtOptions(seed=1, shortcut=100)).plan(START, GOAL)
    assert np.array_equal(again["path"], planned["path"]) and again["samples"] == planned["samples"]


def test_octagon_check_is_conservative_and_fast_sat_matches(model):
    """config_checks(octagon=True) clear => MuJoCo finds no contact (200 random configurations near
    the box); the closed-form SAT agrees with the generic one on the square prisms."""
    from waitr_warp.armtd.run import Playback

    rng = np.random.default_rng(3)
    arm = model.arm
    lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    Q = rng.uniform(lo, hi, (400, 7))
    cs, A, h = G.prisms(arm, model.volumes, Q)
    obs = [(cs[i, 1] + rng.normal(0, 0.15, 3), rng.uniform(0.05, 0.3, 3)) for i in range(4)]
    hit, sx = G.config_checks(arm, model.volumes, model.pairs, Q, obs, octagon=True)
    ref = np.zeros(len(Q), bool)
    for oc, os in obs:
        ref |= G.obb_overlap(cs, A, h[None], oc, np.eye(3), 0.5 * os).any(-1)
    hit1, _ = G.config_checks(arm, model.volumes, model.pairs, Q, obs)
    assert np.array_equal(hit1, ref) and not (hit & ~hit1).any() and (hit1 & ~hit).any()
    clear = np.flatnonzero(~hit & ~sx)[:200]
    assert len(clear) > 50
    sim = Playback(arm, model.volumes, model.pairs, obs, Q[clear[0]])
    for i in clear:
        sim.set(Q[i], np.zeros(7), np.zeros(7))
    assert not [e for e in sim.events if e["kind"] != "joint_limit"], sim.events


def test_follower_waypoints_progress_to_goal(planned):
    P = planned["path"]
    H = R.PathFollowerHLP(P, np.zeros(7, bool), 0.6)
    assert H.s[-1] > 0.6
    assert np.allclose(H.waypoint(P[0]), R._at(P, H.s, 0.6))  # 0.6 rad along the path
    assert np.allclose(H.waypoint(P[-1]), P[-1])
    assert np.allclose(H.waypoint(P[0]), P[-1])  # progress never goes back


def test_bad_options_one_line(tmp_path):
    from typer.testing import CliRunner

    from waitr_warp.cli import app

    for text, word in (("step=-1", "step"), ("bogus=1", "bogus"), ("seed=1.5", "seed"), ("step", "key=value")):
        with pytest.raises(InputError, match=word):
            R.RrtOptions.parse(text)
    r = CliRunner().invoke(
        app, ["run", "scenarios/armtd/hard_1_table.toml", "--planner", "armtd", "--hlp", "rrt", "--hlp-options", "margin=5"]
    )
    assert r.exit_code == 2 and "margin" in r.output and len(r.output.strip().splitlines()) == 1, r.output
    r = CliRunner().invoke(app, ["run", "scenarios/armtd/hard_1_table.toml", "--planner", "armtd", "--hlp", "rrx"])
    assert r.exit_code == 2 and "rrt" in r.output and len(r.output.strip().splitlines()) == 1, r.output


def test_study_accepts_armtd_rrt():
    from waitr_warp.trials.study import parse_methods

    assert parse_methods("armtd+rrt,armtd+sl") == [("armtd", "rrt"), ("armtd", "sl")]
    with pytest.raises(InputError):
        parse_methods("waitr+rrt")


@pytest.mark.parametrize("style", ["paper", "authors"])
def test_generated_scenes_are_valid_for_the_rrt(model, style):
    """Every generated scene's start and goal pass the RRT's check (margin CLEARANCE, octagonal prisms), so a
    scene of ``waitr worlds generate --robot fetch`` runs with --hlp rrt as with sl (world 0 of seed 0 included)."""
    from waitr_warp.armtd.scene import random_scene

    assert R.RrtOptions().margin == G.CLEARANCE
    for i in range(0, 40, 3):
        s = random_scene(i, 0, model if style == "paper" else None, style)
        m = model if style == "paper" else M.make_model(s.arm())
        check = R.ConfigChecker(m, s.obstacles, G.CLEARANCE)
        assert check.free(np.stack([s.start, s.goal])).all(), (style, i)


CUBE = 0.073  # the authors' cube half-side [m]


def _cube_path_min_linf(arm, vols, path, obstacles, step=0.005):
    """Smallest L-inf distance [m] from densely sampled link-segment points (201 per segment, FK by
    batch_link_frames) to the boxes, along the polyline ``path`` sampled every ``step`` [rad]."""
    from waitr_warp.scenes.geometry_batch import batch_link_frames

    cont = ~np.isfinite(arm.lower)
    Q = [path[0]]
    for a, b in zip(path[:-1], path[1:]):
        d = wrap_diff(b - a, cont)
        n = max(int(np.ceil(np.abs(d).max() / step)), 1)
        Q += [a + t * d for t in np.arange(1, n + 1) / n]
    Rf, pf = batch_link_frames(arm, np.array(Q))
    u = np.linspace(0.0, 1.0, 201)[:, None]
    best = np.inf
    for v in vols:
        a = pf[:, v.frame] + np.einsum("nij,j->ni", Rf[:, v.frame], v.a)
        b = pf[:, v.frame] + np.einsum("nij,j->ni", Rf[:, v.frame], v.b)
        P = a[:, None] + u[None] * (b - a)[:, None]  # (N, 201, 3)
        for c, sz in obstacles:
            best = min(best, float(np.max(np.maximum(np.abs(P - c) - 0.5 * sz, 0.0), -1).min()))
    return best


def test_cube_volume_path_clear_by_dense_sampling():
    """RrtPlanner(cube=...) checks the authors' volume (segments swept by the cube) exactly: its path keeps
    every densely sampled segment point farther than the cube from the boxes in the L-inf norm (the
    straight line does not, so the check can fail); its checker agrees with cube_checks at cube + margin."""
    from waitr_warp.armtd.run import CUBE_CORE

    m = M.make_model(M.fetch_arm(CUBE_CORE))
    obs = [(np.array([0.7, 0.0, 0.95]), np.array([0.1, 0.1, 0.2]))]
    r = R.RrtPlanner(m, obs, R.RrtOptions(seed=1, shortcut=100), cube=CUBE).plan(START, GOAL)
    assert r["found"]
    assert _cube_path_min_linf(m.arm, m.volumes, r["path"], obs) > CUBE
    assert _cube_path_min_linf(m.arm, m.volumes, np.stack([START, GOAL]), obs) < CUBE
    check = R.ConfigChecker(m, obs, 0.02, cube=CUBE)
    Q = np.random.default_rng(2).uniform(-1.5, 1.5, (200, 7))
    hit, sx = G.cube_checks(m.arm, m.volumes, m.pairs, Q, obs, CUBE + 0.02)
    free = check.free(Q)
    assert np.array_equal(free, ~(hit | sx)) and 0 < free.sum() < len(Q)
    # the cube's corners lie sqrt(3) cube off the segment: the edge sampling's lever arms include them
    assert np.all(R.lever_arms(m.arm, m.volumes, CUBE) - R.lever_arms(m.arm, m.volumes) >= np.sqrt(3) * CUBE - 1e-12)


def test_rrt_searches_without_margin_when_the_start_is_closer_than_it():
    """A start clear of contact but nearer a box than the RRT's margin: run_trial searches again with
    margin 0 (hlp_info.margin_used) instead of falling back to the straight line."""
    from waitr_warp.armtd.run import CUBE_CORE, run_trial
    from waitr_warp.armtd.scene import Scene

    m = M.make_model(M.fetch_arm(CUBE_CORE))
    mids, halves = G.segments(m.arm, m.volumes, START[None])
    top = float(np.max(np.abs(halves[0, :, 2]) + mids[0, :, 2]))  # highest segment point at the start [m]
    v = int(np.argmax(np.abs(halves[0, :, 2]) + mids[0, :, 2]))
    box = (np.array([mids[0, v, 0], mids[0, v, 1], top + CUBE + 0.01 + 0.05]), np.array([0.1, 0.1, 0.1]))
    hit, _ = G.cube_checks(m.arm, m.volumes, m.pairs, START[None], [box], CUBE)
    hit2, _ = G.cube_checks(m.arm, m.volumes, m.pairs, START[None], [box], CUBE + 0.02)
    assert not hit[0] and hit2[0]  # clear, but not by the 2 cm margin
    scene = Scene("near_start", START.copy(), GOAL.copy(), [box])
    r = run_trial(scene, hlp="rrt", volume="cube", max_iterations=1, hlp_options="seed=1,shortcut=50")
    assert r["outcome"] != "refused" and r["hlp_info"]["found"] and r["hlp_info"]["margin_used"] == 0.0


def test_sixteen_gon_check_is_conservative_and_tighter(model):
    """config_checks(turns=4) (four turned prisms, a 16-gonal prism around each cylinder): clear =>
    MuJoCo finds no contact; it flags a subset of the octagon's hits, strictly smaller near the boxes."""
    from waitr_warp.armtd.run import Playback

    rng = np.random.default_rng(4)
    arm = model.arm
    lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    Q = rng.uniform(lo, hi, (400, 7))
    cs, _, _ = G.prisms(arm, model.volumes, Q)
    obs = [(cs[i, 1] + rng.normal(0, 0.15, 3), rng.uniform(0.05, 0.3, 3)) for i in range(4)]
    h2, s2 = G.config_checks(arm, model.volumes, model.pairs, Q, obs, octagon=True)
    h4, s4 = G.config_checks(arm, model.volumes, model.pairs, Q, obs, turns=4)
    assert not (h4 & ~h2).any() and not (s4 & ~s2).any() and (h2 & ~h4).any()
    clear = np.flatnonzero(~h4 & ~s4 & (h2 | s2))  # clear only for the finer polygon: the cases that matter
    assert len(clear) > 0
    for i in clear:
        sim = Playback(arm, model.volumes, model.pairs, obs, Q[i])
        assert not [e for e in sim.events if e["kind"] != "joint_limit"], (i, sim.events)
    with pytest.raises(ValueError, match="turns"):
        G.config_checks(arm, model.volumes, model.pairs, Q[:1], obs, turns=-1)


def test_bench_armtd_authors_setups_are_valid():
    """Every set-up of benchmarks/bench_armtd_authors.py names a protocol of run.PROTOCOLS, an HLP of
    ARMTD's and RRT options that parse (the device part armtd_final runs them once, unattended)."""
    import importlib.util
    from pathlib import Path

    from waitr_warp.armtd.run import PROTOCOLS

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_armtd_authors.py"
    spec = importlib.util.spec_from_file_location("bench_armtd_authors", path)
    B = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(B)
    assert {"paper", "authors", "paper_rrt", "authors_rrt"} <= set(B.SETUP_SPECS)
    for name, (proto, hlp, opts) in B.SETUP_SPECS.items():
        assert proto in PROTOCOLS and hlp in ("sl", "rrt"), name
        if opts is not None:
            o = R.RrtOptions.parse(opts)
            assert o.max_time > 0, name  # every RRT set-up bounds its search
