"""ARMTD as its authors measured it: their 100 saved scenes (converter against their FK facts), the cube
link volume (containment of sampled swept points, exact contact checks against dense sampling), the
whole robot collidable, the refusal of a start in contact, and ``waitr study --protocol``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_armtd import _eval, _in_zonotope  # noqa: E402 (tests/ is on sys.path)

from waitr_warp.armtd import authors as A
from waitr_warp.armtd import geometry as G
from waitr_warp.armtd import model as M
from waitr_warp.armtd import trajectory as T
from waitr_warp.armtd.run import CUBE_CORE, PROTOCOLS, REFUSED, Playback, run_spec, run_trial
from waitr_warp.armtd.scene import AUTHORS_FIXED, BODY, Scene, with_body
from waitr_warp.kernels import layout as L
from waitr_warp.reachability.arena import read_arena
from waitr_warp.scenes.geometry_batch import batch_link_frames

H = 0.073  # the authors' buffer_dist / 2 [m]

# The authors' Fetch model (robot_arm_3D_fetch.m, numbers only): joint 1 at THEIR_PAN in their world;
# joint j+1 - joint j = R_j (pred_{j+1} - succ_j), R_j = R_{j-1} Rot(axis_j, q_j), axes z y x y x y
THEIR_STEPS = [(0.1206, 0.0, 0.0825), (0.3556, 0.0, 0.0), (0.0, 0.0, 0.0), (0.3302, 0.0, 0.0), (0.0, 0.0, 0.0)]
THEIR_AXES = [(0, 0, 1), (0, 1, 0), (1, 0, 0), (0, 1, 0), (1, 0, 0), (0, 1, 0)]
# our joint positions compared with theirs: URDF frames 1 (lift), 3 (elbow), 5 (wrist flex) vs their
# joints 2, 4, 6; the triangle inequality bounds the gap by the sum of the offset differences so far
# (rotations keep lengths): |(0.1206, 0.0825) - (0.117, 0.06)|, + |0.3556 - 0.352|, + |0.3302 - 0.3215|
PAIRS = [(0, 0), (1, 1), (3, 3), (5, 5)]
BOUND = [1e-9, math.hypot(0.0036, 0.0225), math.hypot(0.0036, 0.0225) + 0.0036, math.hypot(0.0036, 0.0225) + 0.0123]


def _rot(axis, a):
    k = np.asarray(axis, float)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


def their_joints(q6):
    """Positions of their 6 joints in their world frame at q6 (6,) [m]."""
    R, p, out = np.eye(3), A.THEIR_PAN.copy(), [A.THEIR_PAN.copy()]
    for j in range(5):
        R = R @ _rot(THEIR_AXES[j], q6[j])
        p = p + R @ np.asarray(THEIR_STEPS[j])
        out.append(p.copy())
    return np.array(out)


@pytest.fixture(scope="module")
def scenes():
    return A.load_all()


def test_raw_files_and_licence_are_kept_verbatim():
    """100 raw files of the expected sizes (the source's character counts) and box counts; the BSD-3
    notice beside them; each converted scene names its source."""
    sizes = dict(line.split() for line in (A.ROOT / "raw_sizes.txt").read_text().splitlines())
    assert len(sizes) == 100 and len(A.names()) == 100
    for nm in A.names():
        p = A.RAW / f"{nm}.csv"
        assert p.stat().st_size == int(sizes[nm[6:]]), nm
        start, goal, boxes = A.read_raw(p)
        assert start.shape == goal.shape == (6,) and boxes.shape == (int(nm[6:9]), 6)
        assert "raw/LICENSE" in (A.ROOT / f"{nm}.toml").read_text().splitlines()[1]
    lic = (A.RAW / "LICENSE").read_text()
    assert lic.startswith("BSD 3-Clause License") and "Copyright (c) 2019, pdholmes" in lic


def test_converter_against_the_authors_fk(scenes):
    """At every scene's start and goal, their FK (their model's numbers, their frame) moved by the
    converter's shift lands on our FK of the same angles within the two models' offset differences
    (their shoulder pan joint exactly on ours); without the shift it does not."""
    worst = np.zeros(len(PAIRS))
    unshifted_worst = 0.0
    arm = M.fetch_arm()
    for s in scenes:
        for q in (s.start, s.goal):
            assert q[6] == 0.0
            _, pf = batch_link_frames(arm, q[None])
            theirs = their_joints(q[:6])
            for i, (ours_f, their_j) in enumerate(PAIRS):
                gap = np.linalg.norm(theirs[their_j] + A.SHIFT - pf[0, ours_f])
                worst[i] = max(worst[i], gap)
                assert gap <= BOUND[i] + 1e-9, (s.name, i, gap)
            unshifted_worst = max(unshifted_worst, np.linalg.norm(theirs[0] - pf[0, 0]))
    assert worst[0] < 1e-9 and worst[-1] > 0.005  # the bound is used, not vacuous
    assert unshifted_worst > 0.06  # the shift is needed


def test_converted_scenes_keep_the_layout_and_add_the_body(scenes):
    """Every random box keeps its place relative to the shoulder (their centre - their pan joint = ours
    - our pan joint) and its size; the four body boxes follow; start and goal are as read."""
    pan = M.fetch_arm()
    _, pf = batch_link_frames(pan, np.zeros((1, 7)))
    for s, nm in zip(scenes, A.names()):
        start, goal, boxes = A.read_raw(A.RAW / f"{nm}.csv")
        assert np.array_equal(s.start[:6], start) and np.array_equal(s.goal[:6], goal)
        assert A.n_random(s) == len(boxes)
        for (c, sz), b in zip(s.obstacles, boxes):
            assert np.allclose(c - pf[0, 0], b[:3] - A.THEIR_PAN, atol=1e-9) and np.array_equal(sz, b[3:])
        for (c, sz), (_, fc, fs) in zip(s.obstacles[len(boxes) :], AUTHORS_FIXED):
            assert np.array_equal(c, fc) and np.array_equal(sz, fs)
        assert len(with_body(s.obstacles)) == len(s.obstacles)  # the body is there once


def test_read_raw_errors_name_the_row(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("0,0,0,0,0,0\n0,0,0,0,0\nNaN,NaN,NaN,NaN,NaN,NaN\n")
    with pytest.raises(Exception, match="row 2"):
        A.read_raw(p)
    p.write_text("0,0,0,0,0,0\n0,0,0,0,0,0\n1,1,1,1,1,1\n")
    with pytest.raises(Exception, match="NaN separator"):
        A.read_raw(p)


def _cube_points(a, b, n, rng):
    """n points of segment a-b swept by the cube of half-side H: segment points plus cube points, a
    third of them on cube corners."""
    u = rng.random((n, 1))
    c = rng.uniform(-H, H, (n, 3))
    corner = rng.random(n) < 0.35
    c[corner] = H * rng.choice([-1.0, 1.0], (int(corner.sum()), 3))
    return (1 - u) * a + u * b + c


@pytest.mark.parametrize("speed", [0.0, 2.0])
def test_cube_volume_contains_sampled_swept_points(speed):
    """Sampled x, t in every 4th interval, points of each segment swept by the 0.073 m cube (FK of the
    fact sheet via batch_link_frames): inside the planner's zonotope (centre, generators, box) and the
    sliced set (support test in random directions); without the cube added, corners fall outside."""
    rng = np.random.default_rng(3 + int(speed))
    m = M.make_model(M.fetch_arm(CUBE_CORE), M.ArmtdSettings(cube=H), device="cpu")
    d = M.make_data(m, [])
    s = m.settings
    lo = np.where(np.isfinite(m.arm.lower), m.arm.lower, -math.pi)
    hi = np.where(np.isfinite(m.arm.upper), m.arm.upper, math.pi)
    q0 = rng.uniform(lo, hi)
    qd0 = rng.uniform(-1, 1, 7) * speed
    M.reach(m, d, q0, qd0)
    Hh = read_arena(d.rd.arena)
    gen, box, res = d.rd.vol_gen.numpy(), d.rd.vol_box.numpy(), d.res.numpy()
    assert np.all(res >= H) and np.all(box >= H)
    dirs = rng.normal(size=(48, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    checks = misses = sl_misses = bare_misses = 0
    for it in range(0, d.n_t, 4):
        for _ in range(3):
            x = rng.uniform(-1, 1, 7)
            t = (it + rng.random()) * s.dt
            q, _, _ = T.state(q0, qd0, d.ca[0] + d.dka[0] * x, t, s.t_plan, s.t_final)
            Rf, pf = batch_link_frames(m.arm, q[None])
            for v_i, v in enumerate(m.volumes):
                a = pf[0, v.frame] + Rf[0, v.frame] @ v.a
                b = pf[0, v.frame] + Rf[0, v.frame] @ v.b
                c, _ = _eval(Hh, it, int(L.VOLC) + v_i, x)
                gens = [gen[it, v_i][:, k] for k in range(3)] + [box[it, v_i][k] * np.eye(3)[k] for k in range(3)]
                bare = [gen[it, v_i][:, k] for k in range(3)] + [(box[it, v_i][k] - H) * np.eye(3)[k] for k in range(3)]
                g0, g1, g2 = (_eval(Hh, it, m.gen_slot + 3 * v_i + k, x)[0] for k in range(3))
                for pw in _cube_points(a, b, 12, rng):
                    checks += 1
                    misses += not _in_zonotope(pw, c, gens)
                    bare_misses += not _in_zonotope(pw, c, bare)
                    dv = pw - c
                    nn = np.vstack([dirs, dv / max(np.linalg.norm(dv), 1e-300)])
                    sup = np.abs(nn @ g0) + np.hypot(nn @ g1, nn @ g2) + np.abs(nn) @ res[it, v_i]
                    sl_misses += bool(np.any(nn @ dv > sup + 1e-12))
    assert checks > 1000
    assert misses == 0 and sl_misses == 0, (misses, sl_misses, checks)
    assert bare_misses > checks // 20  # the cube is what contains them


def _linf_box(p, c, half):
    """L-inf distance [m] of points p (..., 3) from the box (c, half)."""
    return np.max(np.maximum(np.abs(p - c) - half, 0.0), -1)


def test_cube_checks_are_exact_against_dense_sampling():
    """Random configurations and boxes: cube_checks' contact (segment + cube against a box, swept pairs)
    agrees with the L-inf distances of densely sampled segment points (<= H: contact; the sampling's
    step bounds the disagreement); both answers occur."""
    rng = np.random.default_rng(11)
    arm = M.fetch_arm(H)
    vols, pairs = M.load_volumes(arm)
    Q = rng.uniform(-2.0, 2.0, (60, 7))
    Q[:25, 3] = rng.uniform(2.0, 2.25, 25)  # elbow folded: the wrist comes near the upper arm
    Q[:25, 5] = rng.uniform(1.0, 2.16, 25)
    boxes = [(rng.uniform([-0.6, -0.9, 0.2], [1.0, 0.9, 1.5]), rng.uniform(0.05, 0.3, 3)) for _ in range(4)]
    hit, sx = G.cube_checks(arm, vols, pairs, Q, boxes, H)
    m, g = G.segments(arm, vols, Q)
    u = np.linspace(-1, 1, 801)[:, None]
    step = 2 * np.linalg.norm(g, axis=-1).max() / 800
    n_hit = n_sx = 0
    for i in range(len(Q)):
        dmin = min(_linf_box(m[i, v] + u * g[i, v], c, 0.5 * sz).min() for v in range(len(vols)) for c, sz in boxes)
        assert (dmin <= H) == hit[i] or abs(dmin - H) <= step, (i, dmin, hit[i])
        for a, b in pairs:
            pa = m[i, a] + np.linspace(-1, 1, 301)[:, None] * g[i, a]
            pb = m[i, b] + np.linspace(-1, 1, 301)[:, None] * g[i, b]
            dself = np.abs(pa[:, None] - pb[None]).max(-1).min()
            st = 2 * (np.linalg.norm(g[i, a]) + np.linalg.norm(g[i, b])) / 300
            assert (dself <= 2 * H) == sx[i] or abs(dself - 2 * H) <= st, (i, dself, sx[i])
        n_hit += hit[i]
        n_sx += sx[i]
    assert 0 < n_hit < len(Q) and n_sx > 0


def test_certified_cube_plans_clear_exactly(scenes):
    """On an authors' scene with 40 boxes and the body, plans certified with the cube volume keep every
    1 ms state of the whole plan to rest clear of contact by the exact cube check."""
    s = scenes[-1]
    from waitr_warp.armtd.planner import ArmtdPlanner

    planner = ArmtdPlanner(s.obstacles, arm=M.fetch_arm(CUBE_CORE), settings=M.ArmtdSettings(cube=H, time_limit=60.0))
    st = planner.m.settings
    arm = M.fetch_arm(H)
    vols, pairs = M.load_volumes(arm)
    rng = np.random.default_rng(5)
    n_cert = 0
    for qd0 in (np.zeros(7), 0.3 * np.sign(s.goal - s.start)):
        res = planner.plan(s.start, qd0, s.goal)[0]
        for i in range(6):
            x = (np.zeros(7) if res.k is None else res.k) if i == 0 else rng.uniform(-1, 1, 7)
            if not planner.recheck(0, x)[0]:
                continue
            n_cert += 1
            sim = Playback(arm, vols, pairs, s.obstacles, s.start, cube=H)
            sim.follow(s.start, qd0, planner.ka(0, x), 0.0, st.t_final, st.t_plan, st.t_final)
            assert not [e for e in sim.events if e["kind"] != "joint_limit"], sim.events
    assert n_cert >= 2


# shoulder lift down 1.5 rad, elbow straight: the forearm reaches into the base box (z < 0.36 m)
INTO_BASE = np.array([0.0, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0])


def test_whole_robot_collidable_refuses_a_start_in_the_base():
    """A start whose links reach into the Fetch's base: refused with the body collidable (both volumes),
    no planner run, no crash; without the body it runs; a goal there is flagged, not refused."""
    scene = Scene("into_base", INTO_BASE.copy(), np.zeros(7), [])
    _, pf = batch_link_frames(M.fetch_arm(), INTO_BASE[None])
    base = BODY[1]
    assert np.all(np.abs(pf[0, 5] - base[0]) < 0.5 * base[1])  # the wrist flex joint is inside the base box
    for kw in ({}, {"volume": "cube"}):
        r = run_trial(scene, robot_body=True, max_iterations=2, **kw)
        assert r["outcome"] == REFUSED and not r["crashed"] and r["iterations"] == 0, r["stop_reason"]
        assert "collision" in {e["kind"] for e in r["start_contacts"]}
        assert "refused" in r["stop_reason"]
    r = run_trial(scene, robot_body=False, max_iterations=2)
    assert r["outcome"] != REFUSED and r["iterations"] == 2
    flipped = Scene("goal_in_base", np.zeros(7), INTO_BASE.copy(), [])
    r = run_trial(flipped, robot_body=True, max_iterations=1)
    assert r["outcome"] != REFUSED and r["goal_in_contact"]
    # the RRT cannot search toward a goal in contact: the trial falls back to the straight line, not an error
    r = run_trial(flipped, hlp="rrt", robot_body=True, max_iterations=1)
    assert r["outcome"] != REFUSED and r["iterations"] == 1 and not r["hlp_info"]["found"]
    assert "goal" in r["hlp_info"]["not_searched"] and "not clear" in r["hlp_info"]["not_searched"]


def test_body_is_collidable_in_playback():
    """The body boxes are crash obstacles: the arm swinging down into the floor and base is a crash,
    found mid-plan; without the body it is not."""
    arm = M.fetch_arm()
    vols, pairs = M.load_volumes(arm)
    q0, qd0, ka = np.zeros(7), np.zeros(7), np.zeros(7)
    q0[1], qd0[1], ka[1] = 0.6, 0.6, math.pi / 3
    for body in (True, False):
        sim = Playback(arm, vols, pairs, with_body([]) if body else [], q0)
        assert not sim.events
        sim.follow(q0, qd0, ka, 0.0, 1.0, 0.5, 1.0)
        if body:
            assert sim.events and sim.events[0]["kind"] == "collision" and sim.events[0]["time"] > 0.1
        else:
            assert not [e for e in sim.events if e["kind"] != "joint_limit"]


def test_protocols_and_study_option(tmp_path, scenes):
    """run_spec applies the protocol (authors: cube 0.073, body, 2-norm 0.2 rad lookahead, pass rule;
    cap 1000 unless the spec gives one); the study CLI writes it into ARMTD specs only, refuses it
    without ARMTD methods and a bad name; the start-in-contact scene of the paper's links is refused."""
    from typer.testing import CliRunner

    from waitr_warp.cli import app

    assert PROTOCOLS["authors"]["max_iterations"] == 1000 and PROTOCOLS["project"] == {}
    path = A.ROOT / "scene_004_001.toml"
    r = run_spec({"path": str(path), "world": "w", "cfg": {"hlp": "sl", "max_iterations": 1, "armtd_protocol": "authors"}})
    assert (r["volume"], r["link_radius"], r["goal_rule"], r["robot_body"]) == ("cube", H, "pass", True)
    assert r["hlp_info"] == {"sl_step": 0.2, "sl_norm": "2"} and r["armtd_protocol"] == "authors"
    r = run_spec({"path": str(path), "world": "w", "cfg": {"hlp": "sl", "max_iterations": 1}})
    assert (r["volume"], r["link_radius"], r["goal_rule"]) == ("cylinder", 0.146, "rest")
    with pytest.raises(ValueError, match="armtd_protocol"):
        run_spec({"path": str(path), "world": "w", "cfg": {"hlp": "sl", "armtd_protocol": "nope"}})
    w = tmp_path / "w"
    w.mkdir()
    for nm in ("scene_004_001", "scene_008_005"):  # 008_005's start touches itself with 0.146 m links
        (w / f"{nm}.toml").write_text((A.ROOT / f"{nm}.toml").read_text())
    run = CliRunner().invoke
    res = run(
        app, ["study", "--worlds", str(w), "--methods", "armtd+sl", "--max-iterations", "1", "--out", str(tmp_path / "s")]
    )
    assert res.exit_code == 0, res.output
    import json

    summ = json.loads((tmp_path / "s" / "summary.json").read_text())["armtd+sl"]
    assert summ["refusals"] == 1 and summ["violations"] == 0
    res = run(
        app,
        ["study", "--worlds", str(w), "--methods", "armtd+sl", "--max-iterations", "1", "--protocol", "authors"]
        + ["--out", str(tmp_path / "a")],
    )
    assert res.exit_code == 0, res.output
    rec = json.loads((tmp_path / "a" / "trials" / "scene_004_001__armtd+sl.json").read_text())
    assert rec["armtd_protocol"] == "authors" and rec["volume"] == "cube"
    res = run(app, ["study", "--random", "1", "--methods", "waitr+sl", "--protocol", "authors", "--out", str(tmp_path / "x")])
    assert res.exit_code != 0 and "--protocol" in res.output
    res = run(app, ["study", "--worlds", str(w), "--methods", "armtd+sl", "--protocol", "paper", "--out", str(tmp_path / "y")])
    assert res.exit_code != 0 and "project or authors" in res.output
    import inspect

    from waitr_warp.cli import MAX_FAIL_HELP, MAX_IT_HELP

    sig = inspect.signature(run_trial).parameters  # the help states the caps ARMTD trials really get
    cap, fails = sig["max_iterations"].default, sig["max_failures"].default
    assert f"armtd {cap} (1000 with --protocol authors)" in MAX_IT_HELP and f"armtd {fails}]" in MAX_FAIL_HELP
    assert "2000 for sl" in MAX_IT_HELP and "6 for sl" in MAX_FAIL_HELP


def test_bench_armtd_authors_script_runs_and_resumes(tmp_path):
    """benchmarks/bench_armtd_authors.py end to end on one scene (authors' set-up): results.jsonl,
    summary.json and table.md agree; a rerun skips the finished trial; --tally reprints; bad set-ups and
    scenes are one-line errors."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    script = str(root / "benchmarks" / "bench_armtd_authors.py")
    out = tmp_path / "aa"

    def run(*args):
        return subprocess.run([sys.executable, script, *args], capture_output=True, text=True, timeout=600, cwd=root)

    p = run("--scenes", "0", "--setups", "authors", "--procs", "1", "--out", str(out))
    assert p.returncode == 0, p.stderr[-2000:]
    (row,) = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    assert row["world"] == "scene_004_001" and row["volume"] == "cube" and row["goal_rule"] == "pass"
    s = json.loads((out / "summary.json").read_text())["setups"]["authors"]
    assert s["trials"] == 1 and s["goals"] == (row["outcome"] == "goal") and s["iterations"] == len(row["planning_times_s"])
    assert s["crashes"] == 0 and "| authors | 1 |" in (out / "table.md").read_text()
    p = run("--scenes", "0", "--setups", "authors", "--procs", "1", "--out", str(out))
    assert p.returncode == 0 and "0 trials to run (1 already" in p.stdout
    p = run("--tally", str(out))
    assert p.returncode == 0 and "| authors | 1 |" in p.stdout
    assert "unknown set-up" in run("--setups", "nope", "--out", str(out)).stderr
    assert "unknown scene" in run("--scenes", "scene_999_001", "--out", str(out)).stderr
