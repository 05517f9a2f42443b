"""MuJoCo-Warp batch (waitr_warp.sim.batch.BatchSim) against MuJoCo C (SimWorld) on the same worlds.

One batch of four worlds, 0.4 s at 1 ms, the same initial states and the same open-loop torques
(nominal-model inverse dynamics along q0 + a (1 - cos 2 pi t), a = 0.03 rad: the arm moves ~5 cm at
the tray, the object stays put):

  0, 1  the default scenario (two identical copies)
  2     the default scenario plus one box placed in the path of the half_arm_2 link (it bumps at ~0.28 s)
  3     random world 0 of seed 1 (10 obstacles, its own start, true inertial parameters drawn in
        [Delta]: obstacles and body masses/inertias batched per world). (World 0 of seed 0 was used
        until the gripper became a collision body: its generated obstacles changed, and one of them
        now stands where the forearm passes, so the arm bumps it and the object slides.)

Observed on this machine (MuJoCo 4.0.1, mujoco-warp 4.0.0, warp 1.19, CPU; MuJoCo-Warp computes in
float32, MuJoCo C in float64) over the 0.4 s (the random row: measured on world 0 of seed 0):

  world    max|dq| [rad]  max|dqd| [rad/s]  slip [m]  tilt [rad]  gap [m]
  default  2.0e-6         1.4e-7            8e-7      5e-7        4e-7
  random   4.1e-6         2.6e-6            4.2e-6    2.9e-4      1.1e-5
  bump     1.5e-6 (contact at step 278 in both; it moves the arm by ~2e-2 rad vs the copies)

The random world's tray starts 16 deg from level and the box settles into the soft contact by
~1e-3 rad; MuJoCo-Warp settles ~20 % deeper, a difference of the size MuJoCo C itself shows when its
solver tolerance goes from 1e-8 to MuJoCo-Warp's floor 1e-6. Tilt is measured with atan2 of the
relative rotation (arccos of float32 entries resolves only ~3e-4 rad). The asserted tolerances are
~5-10x the observed values, far below the event thresholds (2 mm slip, 0.05 rad tilt, 1 mm gap).
World 2 equals world 0 bit for bit (CPU) until its first contact.
Cost (2 CPU cores): cold kernel compile 40-70 s once (the Warp kernel cache then loads in ~1-2 s),
the rest ~8 s.
"""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from conftest import DEVICES

T = 400  # steps of 1 ms
A = 0.03 * np.array([1, -1, 1, 1, -1, 1, 1.0])
OMEGA = 2 * np.pi

# tolerances (see the module docstring for the observed values)
TOL_Q = 2e-5  # rad
TOL_QD = 1e-4  # rad/s
TOL_SLIP = 2e-5  # m
TOL_GAP = 5e-5  # m
TOL_TILT = 3e-3  # rad
BUMP_LINK = "half_arm_2_link_capsule"


def _ref(q0, t):
    return q0 + A * (1 - np.cos(OMEGA * t)), A * OMEGA * np.sin(OMEGA * t), A * OMEGA ** 2 * np.cos(OMEGA * t)


def _torques(ct, q0):
    out = np.empty((T, 7))
    for k in range(T):
        q, qd, qdd = _ref(q0, k * 1e-3)
        out[k] = ct(q, qd, q, qd, qdd)  # feedforward only: identical inputs to both simulators
    return out


def _bump_obstacle(arm, world, tau):
    """A 4 cm box just ahead of the BUMP_LINK capsule's motion at t = 0.25 s (from a MuJoCo C run)."""
    from waitr_warp.sim.world import SimWorld

    s = SimWorld(arm, world.obstacles, q0=world.q_start)
    g = s.geom_names.index(BUMP_LINK)
    traj = [s.data.geom_xpos[g].copy()]
    for k in range(T):
        s.step(tau[k])
        mujoco.mj_kinematics(s.model, s.data)
        traj.append(s.data.geom_xpos[g].copy())
        if k == 249:
            axis, (r, hl) = s.data.geom_xmat[g].reshape(3, 3)[:, 2].copy(), s.model.geom_size[g][:2]
    traj = np.array(traj)
    u = traj[-1] - traj[0]
    u /= np.linalg.norm(u)
    c = traj[250] + u * (abs(u @ axis) * hl + r + 0.02 * np.abs(u).sum())
    return c, np.full(3, 0.04)


def _run_c(arm, obstacles, q0, tau, params=None):
    from waitr_warp.sim.world import SimWorld

    s = SimWorld(arm, obstacles, q0=q0, params=params)
    rec = {k: [] for k in ("q", "qd", "slip", "tilt", "gap", "contact")}
    for k in range(T):
        s.step(tau[k])
        r = s.report()
        for key in ("q", "qd", "slip", "tilt", "gap"):
            rec[key].append(getattr(r, key))
        rec["contact"].append(sorted({(a, b) for a, b, _ in r.arm_contacts}
                                     | {("object", b) for b, _ in r.object_contacts}))
    return {k: (v if k == "contact" else np.array(v)) for k, v in rec.items()}


@pytest.fixture(scope="module", params=DEVICES)
def runs(request):
    import time

    from waitr_warp.scenario import load_scenario
    from waitr_warp.sim.batch import BatchSim
    from waitr_warp.sim.control import ComputedTorque
    from waitr_warp.uncertainty import sample_params
    from waitr_warp.worlds import generate_world

    device = request.param
    default = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "default.toml")
    rand = generate_world(0, 1, arm=default.arm)
    arm = default.arm
    p_rand = sample_params(rand.intervals, np.random.default_rng(7))
    ct = ComputedTorque(arm)
    tau_d, tau_r = _torques(ct, default.q_start), _torques(ct, rand.q_start)
    bump = list(default.obstacles) + [_bump_obstacle(arm, default, tau_d)]
    obstacle_sets = [default.obstacles, default.obstacles, bump, rand.obstacles]
    q0s = np.stack([default.q_start] * 3 + [rand.q_start])
    tau = np.stack([tau_d, tau_d, tau_d, tau_r], 1)  # (T, nworld, 7)
    t = time.perf_counter()
    b = BatchSim.from_worlds(arm, obstacle_sets, q0s, params=[None, None, None, p_rand], device=device)
    build_s = time.perf_counter() - t
    rec = {k: [] for k in ("q", "qd", "slip", "tilt", "gap", "contact")}
    t = time.perf_counter()
    for k in range(T):
        b.step(tau[k])
        reps = b.reports()
        for key in ("q", "qd", "slip", "tilt", "gap"):
            rec[key].append([getattr(r, key) for r in reps])
        rec["contact"].append([sorted({(a, c) for a, c, _ in r.arm_contacts}
                                      | {("object", c) for c, _ in r.object_contacts}) for r in reps])
    step_s = (time.perf_counter() - t) / T
    warp = {k: (v if k == "contact" else np.array(v)) for k, v in rec.items()}
    c = {"default": _run_c(arm, default.obstacles, default.q_start, tau_d),
         "bump": _run_c(arm, bump, default.q_start, tau_d),
         "random": _run_c(arm, rand.obstacles, rand.q_start, tau_r, params=p_rand)}
    print(f"\n[{device}] BatchSim build {build_s:.1f} s (first step incl. kernel load/compile {b.compile_s:.1f} s), "
          f"{1e3 * step_s:.1f} ms per batched step + reports (nworld {b.nworld}); batched fields {b.batched}")
    return {"b": b, "warp": warp, "c": c, "device": device, "bump_geom": f"obstacle_{len(default.obstacles)}"}


def _diff(runs, w, name, key):
    return np.abs(np.asarray(runs["warp"][key])[:, w] - runs["c"][name][key]).max()


@pytest.mark.parametrize("w,name", [(0, "default"), (3, "random")])
def test_parity_with_mujoco_c(runs, w, name):
    dq, dqd = _diff(runs, w, name, "q"), _diff(runs, w, name, "qd")
    ds, dt, dg = (_diff(runs, w, name, k) for k in ("slip", "tilt", "gap"))
    print(f"\n[{runs['device']}] {name}: max|dq| {dq:.2e} rad, max|dqd| {dqd:.2e} rad/s, slip {ds:.2e} m, "
          f"tilt {dt:.2e} rad, gap {dg:.2e} m")
    assert dq < TOL_Q and dqd < TOL_QD
    assert ds < TOL_SLIP and dg < TOL_GAP and dt < TOL_TILT
    # the arm really moved and the object stayed put (no slip/tip/lift-off event in either)
    assert np.abs(runs["c"][name]["q"][-1] - runs["c"][name]["q"][0]).max() > 0.03
    assert runs["c"][name]["slip"].max() < 1e-4 and np.asarray(runs["warp"]["slip"])[:, w].max() < 1e-4
    assert not any(runs["c"][name]["contact"]) and not any(cc[w] for cc in runs["warp"]["contact"])


def test_identical_copies(runs):
    q = runs["warp"]["q"]
    if runs["device"] == "cpu":  # Warp CPU kernels run serially: bitwise reproducible
        assert np.array_equal(q[:, 0], q[:, 1])
    else:
        assert np.abs(q[:, 0] - q[:, 1]).max() < 1e-6


def test_different_obstacles_differ_only_at_contact(runs):
    q = runs["warp"]["q"]
    con = runs["warp"]["contact"]
    first_w = next(k for k in range(T) if con[k][2])
    first_c = next(k for k in range(T) if runs["c"]["bump"]["contact"][k])
    print(f"\n[{runs['device']}] bump world: first contact step MuJoCo-Warp {first_w}, MuJoCo C {first_c}; "
          f"after it max|q_warp - q_C| {np.abs(q[:, 2] - runs['c']['bump']['q']).max():.2e} rad")
    assert 150 < first_c < T - 20 and abs(first_w - first_c) <= 2
    assert {p for k in range(T) for p in con[k][2]} == {(BUMP_LINK, runs["bump_geom"])}
    assert not any(con[k][0] or con[k][1] for k in range(T))  # the other copies never touch anything
    # identical to world 0 before the contact (bitwise on CPU), different after
    before = np.abs(q[:first_w, 2] - q[:first_w, 0]).max()
    assert before == 0.0 if runs["device"] == "cpu" else before < 1e-6
    assert np.abs(q[-1, 2] - q[-1, 0]).max() > 1e-3
    # and it follows MuJoCo C's bump world: the bump is resolved alike
    assert np.abs(q[:, 2] - runs["c"]["bump"]["q"]).max() < 1e-4


def test_reset_one_world_reproduces(runs):
    """Resetting world 3 alone and replaying its torques retraces its run; the others go on."""
    from waitr_warp.sim.control import ComputedTorque

    b = runs["b"]
    q_before = b.q
    q0 = b.start_q(3)
    b.reset(q0, worlds=[3])
    assert np.allclose(b.time[3], 0.0) and b.time[0] > 0.39
    ct = ComputedTorque(b.arm)
    tau = _torques(ct, q0)[:10]
    for k in range(10):
        tt = np.zeros((b.nworld, 7))
        tt[:] = ct.gravity(q_before[0])  # arbitrary torques for the other worlds
        tt[3] = tau[k]
        b.step(tt)
    assert np.abs(b.q[3] - runs["warp"]["q"][9, 3]).max() < 1e-6
    r = b.report(3)
    assert r.slip < 1e-5 and r.time == pytest.approx(0.010)


def test_structure_mismatch_raises(arm):
    from waitr_warp.mjcf import world_mjcf
    from waitr_warp.sim.batch import BatchSim

    xml = [world_mjcf(arm, []), world_mjcf(arm, [((0.5, 0, 0.2), (0.1, 0.1, 0.1))])]
    with pytest.raises(ValueError, match="ngeom"):
        BatchSim(arm, xml)
    with pytest.raises(ValueError, match="timestep"):
        BatchSim(arm, [world_mjcf(arm, [], timestep=0.001), world_mjcf(arm, [], timestep=0.002)])


def test_backend_rule_and_names():
    from waitr_warp.sim.batch import describe_backend, pick_backend, simulator_name

    assert pick_backend("cpu", 1) == pick_backend("cpu", 32) == "mujoco"
    assert pick_backend("cpu", 256) == "mujoco_warp"  # with a report of every world per step
    assert pick_backend("cpu", 4096, report=False) == "mujoco"  # stepping alone: MuJoCo C on CPU
    assert simulator_name("mujoco") == "MuJoCo C" and simulator_name("mujoco_warp") == "MuJoCo-Warp"
    assert describe_backend("mujoco_warp", "cuda:0", 64).startswith("simulator: MuJoCo-Warp")
    with pytest.raises(ValueError):
        simulator_name("bullet")


def test_measured_backend_choice(runs, arm):
    """time_backends measures both (kernels already loaded by the batch above): MuJoCo C wins on CPU."""
    from waitr_warp.sim.batch import pick_backend, time_backends

    if runs["device"] != "cpu":
        pytest.skip("the CPU measurement")
    r = time_backends(2, "cpu", steps=10, arm=arm)
    print(f"\n[cpu] nworld 2: MuJoCo C {r['mujoco']:.0f} world-steps/s, MuJoCo-Warp {r['mujoco_warp']:.0f}")
    assert r["mujoco"] > r["mujoco_warp"]
    assert pick_backend("cpu", 2, measure=True, steps=5, arm=arm) == "mujoco"


def test_make_batch_loop_backend(arm):
    from waitr_warp.sim.batch import LoopSim, make_batch

    sim = make_batch(arm, [[], [((0.5, 0.0, 0.2), (0.1, 0.1, 0.1))]], np.zeros(7), device="cpu")
    assert isinstance(sim, LoopSim) and sim.backend == "mujoco"
    sim.step(np.zeros((2, 7)))
    reps = sim.reports()
    assert len(reps) == 2 and reps[0].time == pytest.approx(0.001)


@pytest.mark.parametrize("device", DEVICES)
def test_static_tilt_120s_no_slip_mujoco_warp(device):
    """Trays held at 5 / 10 / 15 / 20 deg for 120 s on MuJoCo-Warp (one batch of 4 worlds, noslip on
    as in waitr_warp.mjcf; mujoco-warp >= 4.0 has the noslip solver): no slip event, drift ~1e-4 mm
    (without noslip the soft friction creeps 0.022 / 0.045 / 0.066 / 0.088 mm per 10 s, as MuJoCo C).
    The steps are replayed from a captured Warp graph (CPU graphs: Warp >= 1.20), ~25-35 s on 2 cores."""
    from waitr_warp.sim.monitor import TrialMonitor
    from waitr_warp.sim.rig import hold_tilted_warp

    degs = (5.0, 10.0, 15.0, 20.0)
    res = hold_tilted_warp(np.radians(degs), 120.0, every=10, device=device)
    for deg, r in zip(degs, res):
        mon = TrialMonitor()
        for rep in r.reports():
            mon.update(rep)
        print(f"\nMuJoCo-Warp {deg:g} deg 120 s: drift {r.slip.max() * 1e3:.5f} mm, slide {mon.max_slip * 1e3:.5f} mm, "
              f"tilt {r.tilt.max():.1e} rad")
        assert r.t[-1] == pytest.approx(120.0)
        assert r.slip.max() < 2e-5 and not mon.failed and mon.max_slip < 1e-6
