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
relative rotation (arccos of float32 entries resolves only ~3e-4 rad).
World 2 equals world 0 bit for bit (CPU) until its first contact.

Tolerances are derived per world from float32 error, not fixed (an H100 once gave max|dqd| 1.07e-4
rad/s in the random world against a fixed 1e-4). With eps = 2^-23 (float32), n = 7 joints, dt, T
steps and, from the float64 MuJoCo C run, per step k: M_k the arm's joint-space inertia, kappa_k
its condition number, tau_k, bias_k (Coriolis + gravity), f_k the constraint torques on the arm and
c_k = |x_contact| / penetration (the contact force rests on a ~0.1 mm difference of ~1 m world
coordinates: float32 carries it with relative error eps c_k ~ 1e-3), three terms add up:

  E_store   float32 *storage* of the state: MuJoCo C rerun with qpos/qvel rounded to float32 after
            every step, max deviation from the float64 run (this run reproduces the CPU numbers above
            within a factor 2: default 1.9e-6 rad / 1.7e-7 rad/s, random 3.4e-6 / 1.6e-6);
  E_arith   float32 *arithmetic* inside a step, a worst-case bound (linear accumulation over steps,
            Higham's gamma_n = n eps per chained dot product / triangular solve):
              a_k     = ||M_k^-1|| (kappa_k (||tau_k|| + ||bias_k||) + c_k ||f_k||)   [rad/s^2]
              E_qd(T) = sum_k dt gamma_n a_k,   E_q(T) = sum_k dt E_qd(k);
  E_solver  the constraint solver's float32 floor: MuJoCo-Warp stops at a tolerance >= 1e-6 (its
            clamp: float32 cannot resolve the scaled cost improvement below ~10 eps), so the MuJoCo C
            run with tolerance 1e-6 instead of 1e-8 bounds what its termination may change.

TOL_x = SAFETY (E_store + E_arith + E_solver) for q and qd (SAFETY = 2); for slip, tilt and gap
(measured relative to the tray: the soft contact is restoring, errors do not accumulate and E_arith
is not bounded separately) TOL_x = SAFETY_OBJ (E_store + E_solver) + 2 eps |x_world| (SAFETY_OBJ = 4
covers the in-step arithmetic), but never below OBJ_FLOOR, the tolerances these checks had before
(5-10x the CPU observations): in the default world the solver term is 0 (MuJoCo C terminates alike
at 1e-6 and 1e-8) and the derived value alone (~3e-6) would be tighter than anything yet observed
on a GPU. Values on this machine (CPU): default q 6.8e-5 rad, qd 3.0e-4 rad/s; random q 2.0e-4
rad, qd 9.1e-4 rad/s (8.5x the H100's 1.07e-4), slip 2.1e-4 m, tilt 3.5e-3 rad, gap 1.3e-4 m. Each is asserted to stay
far below the event thresholds (2 mm slip, 0.05 rad tilt, 1 mm gap) and the tracking bounds, so a
derived tolerance can never make the comparison vacuous. Comparisons between MuJoCo-Warp worlds of
one batch (identical copies on CUDA, where contact sums may run in another order) use
SAFETY (E_arith + E_solver) of the default world: the same inputs, a different rounding order.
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

DT = 1e-3
EPS32 = float(np.finfo(np.float32).eps)
SOLVER_FLOOR_F32 = 1e-6  # MuJoCo-Warp's smallest solver tolerance (waitr_warp.sim.batch)
SAFETY = 2.0
SAFETY_OBJ = 4.0
PEN_FLOOR = 1e-5  # [m]: a tenth of the resting soft-contact penetration (~0.11 mm)
OBJ_FLOOR = {"slip": 2e-5, "tilt": 3e-3, "gap": 5e-5}  # [m, rad, m]
# ceilings no derived tolerance may reach (far below the events and the tracking bounds)
CEIL = {"q": 2e-3, "qd": 5e-3, "slip": 5e-4, "tilt": 1e-2, "gap": 2.5e-4}
BUMP_LINK = "half_arm_2_link_capsule"


def _ref(q0, t):
    return q0 + A * (1 - np.cos(OMEGA * t)), A * OMEGA * np.sin(OMEGA * t), A * OMEGA**2 * np.cos(OMEGA * t)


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


def _run_c(arm, obstacles, q0, tau, params=None, mode="float64"):
    """MuJoCo C run. mode "float64" (also records the per-step scales of the float32 bound),
    "store32" (qpos/qvel rounded to float32 after each step) or "solver32" (solver tolerance at
    MuJoCo-Warp's floor)."""
    from waitr_warp.sim.world import SimWorld

    s = SimWorld(arm, obstacles, q0=q0, params=params)
    m, d = s.model, s.data
    if mode == "solver32":
        m.opt.tolerance = max(m.opt.tolerance, SOLVER_FLOOR_F32)
        m.opt.noslip_tolerance = max(m.opt.noslip_tolerance, SOLVER_FLOOR_F32)  # the noslip pass terminates alike
    v = s._vadr
    Mf = np.zeros((m.nv, m.nv))
    rec = {k: [] for k in ("q", "qd", "slip", "tilt", "gap", "contact", "a", "x")}
    for k in range(T):
        s.step(tau[k])
        if mode == "store32":
            d.qpos[:] = d.qpos.astype(np.float32)
            d.qvel[:] = d.qvel.astype(np.float32)
        if mode == "float64":
            mujoco.mj_fullM(m, d, Mf)
            M = Mf[np.ix_(v, v)]
            pens = [-c.dist for c in d.contact[: d.ncon] if c.dist < 0]
            xmax = max([np.abs(c.pos).max() for c in d.contact[: d.ncon]], default=0.0)
            # a contact that has just touched (penetration -> 0, the object placed exactly on the tray at
            # t = 0) carries a force that is ~0 too; scale by at least PEN_FLOOR so that c_k stays finite
            c_k = xmax / max(np.mean(pens), PEN_FLOOR) if pens else 0.0
            rec["a"].append(
                np.abs(np.linalg.inv(M)).sum(1).max()
                * (
                    np.linalg.cond(M) * (np.abs(tau[k]).max() + np.abs(d.qfrc_bias[v]).max())
                    + c_k * np.abs(d.qfrc_constraint[v]).max()
                )
            )
            rec["x"].append(np.abs(d.xpos).max())
        r = s.report()
        for key in ("q", "qd", "slip", "tilt", "gap"):
            rec[key].append(getattr(r, key))
        rec["contact"].append(sorted({(a, b) for a, b, _ in r.arm_contacts} | {("object", b) for b, _ in r.object_contacts}))
    return {k: (v if k == "contact" else np.array(v)) for k, v in rec.items()}


def _arith_bound(c, n_q=7):
    """E_arith per step (module docstring): (E_q (T,) [rad], E_qd (T,) [rad/s])."""
    e_qd = np.cumsum(DT * n_q * EPS32 * c["a"])
    return np.cumsum(DT * e_qd), e_qd


def _tolerances(arm, obstacles, q0, tau, params, c):
    """TOL per measured quantity for one world (module docstring), from its float64 run ``c``."""
    dev = {}
    for mode in ("store32", "solver32"):
        r = _run_c(arm, obstacles, q0, tau, params, mode=mode)
        dev[mode] = {k: np.abs(r[k] - c[k]).max() for k in ("q", "qd", "slip", "tilt", "gap")}
    e_q, e_qd = _arith_bound(c)
    st, so = dev["store32"], dev["solver32"]
    tol = {"q": SAFETY * (st["q"] + e_q[-1] + so["q"]), "qd": SAFETY * (st["qd"] + e_qd[-1] + so["qd"])}
    meas = 2 * EPS32 * c["x"].max()
    for k in ("slip", "tilt", "gap"):
        tol[k] = max(OBJ_FLOOR[k], SAFETY_OBJ * (st[k] + so[k]) + (meas if k != "tilt" else 2 * EPS32))
    tol["batch_q"] = SAFETY * (e_q[-1] + so["q"])  # MuJoCo-Warp vs itself: rounding order only
    return tol


def _check_ceilings(tol, keys):
    for k in keys:
        assert tol[k] < CEIL[k], f"derived tolerance for {k} ({tol[k]:.3g}) reaches its ceiling {CEIL[k]:g}"


@pytest.fixture(scope="module", params=DEVICES)
def runs(request):
    import time

    from waitr_warp.model.uncertainty import sample_params
    from waitr_warp.scenes.scenario import load_scenario
    from waitr_warp.scenes.worlds import generate_world
    from waitr_warp.sim.batch import BatchSim
    from waitr_warp.sim.control import ComputedTorque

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
        rec["contact"].append(
            [sorted({(a, c) for a, c, _ in r.arm_contacts} | {("object", c) for c, _ in r.object_contacts}) for r in reps]
        )
    step_s = (time.perf_counter() - t) / T
    warp = {k: (v if k == "contact" else np.array(v)) for k, v in rec.items()}
    cases = {
        "default": (default.obstacles, default.q_start, tau_d, None),
        "bump": (bump, default.q_start, tau_d, None),
        "random": (rand.obstacles, rand.q_start, tau_r, p_rand),
    }
    c = {name: _run_c(arm, obs, q0, tq, params=pp) for name, (obs, q0, tq, pp) in cases.items()}
    tol = {name: _tolerances(arm, obs, q0, tq, pp, c[name]) for name, (obs, q0, tq, pp) in cases.items()}
    for name, t in tol.items():
        print(f"\n[{device}] derived tolerances {name}: " + ", ".join(f"{k} {v:.2e}" for k, v in t.items()))
    print(
        f"\n[{device}] BatchSim build {build_s:.1f} s (first step incl. kernel load/compile {b.compile_s:.1f} s), "
        f"{1e3 * step_s:.1f} ms per batched step + reports (nworld {b.nworld}); batched fields {b.batched}"
    )
    return {"b": b, "warp": warp, "c": c, "tol": tol, "device": device, "bump_geom": f"obstacle_{len(default.obstacles)}"}


SETTLE = 50  # steps: the object starts exactly on the tray and sinks into the soft contact (~0.11 mm)


def _diff(runs, w, name, key):
    """max |MuJoCo-Warp - MuJoCo C| of one quantity. The object's measurements (slip, tilt, gap) are
    compared after the first SETTLE steps: both simulators let the object sink into its resting soft
    contact from zero penetration, MuJoCo-Warp faster (gap -1.1e-4 vs -3.3e-5 m at step 18, default
    world, CPU), and agree within 2e-7 m once settled; the transient is checked apart (test below)."""
    a, b = np.asarray(runs["warp"][key])[:, w], runs["c"][name][key]
    if key in ("slip", "tilt", "gap"):
        a, b = a[SETTLE:], b[SETTLE:]
    return np.abs(a - b).max()


@pytest.mark.parametrize("w,name", [(0, "default"), (3, "random")])
def test_parity_with_mujoco_c(runs, w, name):
    dq, dqd = _diff(runs, w, name, "q"), _diff(runs, w, name, "qd")
    ds, dt, dg = (_diff(runs, w, name, k) for k in ("slip", "tilt", "gap"))
    print(
        f"\n[{runs['device']}] {name}: max|dq| {dq:.2e} rad, max|dqd| {dqd:.2e} rad/s, slip {ds:.2e} m, "
        f"tilt {dt:.2e} rad, gap {dg:.2e} m"
    )
    tol = runs["tol"][name]
    _check_ceilings(tol, CEIL)
    got = {"q": dq, "qd": dqd, "slip": ds, "tilt": dt, "gap": dg}
    bad = {k: f"{v:.3g} >= {tol[k]:.3g}" for k, v in got.items() if not v < tol[k]}
    assert not bad, bad
    # the arm really moved and the object stayed put (no slip/tip/lift-off event in either)
    assert np.abs(runs["c"][name]["q"][-1] - runs["c"][name]["q"][0]).max() > 0.03
    c_slip = runs["c"][name]["slip"].max()
    assert c_slip < 1e-4 and np.asarray(runs["warp"]["slip"])[:, w].max() < c_slip + tol["slip"]
    assert not any(runs["c"][name]["contact"]) and not any(cc[w] for cc in runs["warp"]["contact"])


def test_identical_copies(runs):
    q = runs["warp"]["q"]
    if runs["device"] == "cpu":  # Warp CPU kernels run serially: bitwise reproducible
        assert np.array_equal(q[:, 0], q[:, 1])
    else:  # the same inputs; contact sums may run in another order on CUDA
        assert np.abs(q[:, 0] - q[:, 1]).max() < runs["tol"]["default"]["batch_q"]


def test_different_obstacles_differ_only_at_contact(runs):
    q = runs["warp"]["q"]
    con = runs["warp"]["contact"]
    first_w = next(k for k in range(T) if con[k][2])
    first_c = next(k for k in range(T) if runs["c"]["bump"]["contact"][k])
    print(
        f"\n[{runs['device']}] bump world: first contact step MuJoCo-Warp {first_w}, MuJoCo C {first_c}; "
        f"after it max|q_warp - q_C| {np.abs(q[:, 2] - runs['c']['bump']['q']).max():.2e} rad"
    )
    assert 150 < first_c < T - 20 and abs(first_w - first_c) <= 2
    assert {p for k in range(T) for p in con[k][2]} == {(BUMP_LINK, runs["bump_geom"])}
    assert not any(con[k][0] or con[k][1] for k in range(T))  # the other copies never touch anything
    # identical to world 0 before the contact (bitwise on CPU), different after
    before = np.abs(q[:first_w, 2] - q[:first_w, 0]).max()
    assert before == 0.0 if runs["device"] == "cpu" else before < runs["tol"]["default"]["batch_q"]
    assert np.abs(q[-1, 2] - q[-1, 0]).max() > 1e-3
    # and it follows MuJoCo C's bump world: the bump is resolved alike
    _check_ceilings(runs["tol"]["bump"], ["q"])
    assert np.abs(q[:, 2] - runs["c"]["bump"]["q"]).max() < runs["tol"]["bump"]["q"]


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
    # 10 steps: the float32 bounds of the module docstring stay below 1e-9 rad here, 1e-6 is ~10 ulps of q
    assert np.abs(b.q[3] - runs["warp"]["q"][9, 3]).max() < 1e-6
    r = b.report(3)
    assert r.slip < 1e-5 and r.time == pytest.approx(0.010)


def test_structure_mismatch_raises(arm):
    from waitr_warp.model.mjcf import world_mjcf
    from waitr_warp.sim.batch import BatchSim

    xml = [world_mjcf(arm, []), world_mjcf(arm, [((0.5, 0, 0.2), (0.1, 0.1, 0.1))])]
    with pytest.raises(ValueError, match="ngeom"):
        BatchSim(arm, xml)
    with pytest.raises(ValueError, match="timestep"):
        BatchSim(arm, [world_mjcf(arm, [], timestep=0.001), world_mjcf(arm, [], timestep=0.002)])


def test_backend_rule_and_names():
    from waitr_warp.sim.batch import describe_backend, pick_backend

    assert pick_backend("cpu", 1) == pick_backend("cpu", 32) == "mujoco"
    assert pick_backend("cpu", 256) == "mujoco"  # with a report of every world per step too (re-measured)
    assert pick_backend("cpu", 4096, report=False) == "mujoco"  # stepping alone: MuJoCo C on CPU
    assert describe_backend("mujoco_warp", "cuda:0", 64).startswith("simulator: MuJoCo-Warp")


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


# Over 20 s on 2 cores (~20-30 s): a physical claim about 120 s of simulated time (soft friction
# creeps ~0.02-0.09 mm per 10 s without noslip, so a shorter hold could not tell creep from none);
# 120,000 steps of 4 worlds, replayed from a captured graph, are the cost.
@pytest.mark.parametrize("device", DEVICES)
def test_static_tilt_120s_no_slip_mujoco_warp(device):
    """Trays held at 5 / 10 / 15 / 20 deg for 120 s on MuJoCo-Warp (one batch of 4 worlds, noslip on
    as in waitr_warp.model.mjcf; mujoco-warp >= 4.0 has the noslip solver): no slip event, drift ~1e-4 mm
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
        print(
            f"\nMuJoCo-Warp {deg:g} deg 120 s: drift {r.slip.max() * 1e3:.5f} mm, slide {mon.max_slip * 1e3:.5f} mm, "
            f"tilt {r.tilt.max():.1e} rad"
        )
        assert r.t[-1] == pytest.approx(120.0)
        assert r.slip.max() < 2e-5 and not mon.failed and mon.max_slip < 1e-6


def test_settling_transient_ends_alike(runs):
    """The object's sinking into the soft contact (the steps _diff skips) reaches the same resting depth
    in both simulators by SETTLE steps, and never lifts off or sinks implausibly on the way."""
    for w, name in ((0, "default"), (3, "random")):
        gw, gc = np.asarray(runs["warp"]["gap"])[:, w], runs["c"][name]["gap"]
        assert abs(gw[SETTLE] - gc[SETTLE]) < runs["tol"][name]["gap"], (name, gw[SETTLE], gc[SETTLE])
        assert gw[:SETTLE].max() < 1e-5 and gc[:SETTLE].max() < 1e-5, name  # no lift-off while settling
        assert gw[:SETTLE].min() > -1e-3 and gc[:SETTLE].min() > -1e-3, name  # at most 1 mm deep


def _touch_worlds(arm, q0):
    """Three obstacle sets for one batch: a 4 cm box pressed ~5 mm into the BUMP_LINK capsule at q0
    (found with MuJoCo C) and two boxes far from the arm, in different orders: world 0 [touch, far1],
    world 1 [far1, far2], world 2 [far2, touch]."""
    from waitr_warp.sim.world import SimWorld

    s = SimWorld(arm, [], q0=q0)
    mujoco.mj_forward(s.model, s.data)
    g = s.geom_names.index(BUMP_LINK)
    c, axis = s.data.geom_xpos[g].copy(), s.data.geom_xmat[g].reshape(3, 3)[:, 2].copy()
    n = np.cross(axis, [0.0, 0.0, 1.0])
    n /= np.linalg.norm(n)
    touch = (c + n * (s.model.geom_size[g][0] + 0.02 - 0.005), np.full(3, 0.04))
    far1, far2 = ((-0.5, 0.6, 0.3), np.full(3, 0.04)), ((0.6, -0.6, 0.9), np.full(3, 0.04))
    return [[touch, far1], [far1, far2], [far2, touch]]


@pytest.mark.parametrize("device", DEVICES)
def test_obstacles_per_world_contacts(device):
    """Worlds whose obstacles sit in different places batch (mujoco-warp >= 4.2 copies MjModel's
    bounding-volume trees, whose world-body tree differs between these worlds) and each world collides
    with its own obstacles: after one step the arm-obstacle contacts of every world are MuJoCo C's
    (the touching box is obstacle_0 in world 0, none in world 1, obstacle_1 in world 2), the
    penetration agrees to float32 accuracy, and the static obstacle poses and the body / site
    rotation matrices BatchSim reads are each world's own."""
    from waitr_warp.scenes.scenario import load_scenario
    from waitr_warp.sim.batch import BatchSim, gravity_torque
    from waitr_warp.sim.world import SimWorld

    default = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "default.toml")
    arm, q0 = default.arm, default.q_start
    sets = _touch_worlds(arm, q0)
    tau = gravity_torque(arm, q0)
    ref = []
    for obs in sets:
        s = SimWorld(arm, obs, q0=q0)
        s.step(tau)
        ref.append(s.report())
    want = [{(a, b) for a, b, _ in r.arm_contacts} for r in ref]
    assert want == [{(BUMP_LINK, "obstacle_0")}, set(), {(BUMP_LINK, "obstacle_1")}]
    assert not any(r.object_contacts for r in ref)

    b = BatchSim.from_worlds(arm, sets, q0, device=device)
    m = b.model
    # static obstacle poses: each world's own boxes (mujoco_warp itself sets world 0's in all)
    xpos = b.dw.geom_xpos.numpy()
    for w, obs in enumerate(sets):
        for i, (c, _) in enumerate(obs):
            gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle_{i}")
            assert np.abs(xpos[w, gid] - np.asarray(c)).max() < 1e-6, (w, i)
    # rotations at the start state against MuJoCo C's (float32)
    s = SimWorld(arm, sets[0], q0=q0)
    mujoco.mj_kinematics(s.model, s.data)
    xm, sm = b.xmat.numpy().reshape(3, m.nbody, 9), b.site_xmat.numpy().reshape(3, m.nsite, 9)
    for w in range(3):
        assert np.abs(xm[w] - s.data.xmat).max() < 1e-5 and np.abs(sm[w] - s.data.site_xmat).max() < 1e-5
    b.step(tau)
    reps = b.reports()
    got = [{(a, c) for a, c, _ in r.arm_contacts} for r in reps]
    assert got == want
    assert not any(r.object_contacts for r in reps)
    for r, rc in zip(reps, ref):
        if rc.arm_contacts:
            assert abs(max(p for *_, p in r.arm_contacts) - max(p for *_, p in rc.arm_contacts)) < 1e-5
    # the step itself follows MuJoCo C's in each world (the touching ones are pushed by the contact)
    # (observed on CPU: 2.6e-7 rad in the touching worlds, 5e-8 in the other; the object's slip is not
    # compared: its soft contact settles faster in MuJoCo-Warp, see _diff)
    dq = [float(np.abs(r.q - rc.q).max()) for r, rc in zip(reps, ref)]
    print(f"\n[{device}] one step, max|q_warp - q_C| per world: {dq}")
    assert max(dq) < 1e-5


def test_bvh_fields_compared_only_where_read(arm, monkeypatch):
    """bvh_nodeid / bvh_aabb (MuJoCo-Warp Model fields since mujoco-warp 4.2, one model-wide copy):
    the worlds' body trees differ, which is allowed (mujoco_warp reads only mesh and flex trees),
    but only while mujoco_warp has no body_bvhadr; the field specs are injected where the installed
    mujoco-warp lacks them (4.0), so the rule is tested under every version."""
    import types

    from waitr_warp.model.mjcf import world_mjcf
    from waitr_warp.scenes.scenario import load_scenario
    from waitr_warp.sim import batch

    default = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "default.toml")
    models = [
        mujoco.MjModel.from_xml_string(world_mjcf(arm, batch.pad_obstacles(o, 2))) for o in _touch_worlds(arm, default.q_start)
    ]
    m0 = models[0]
    assert m0.nmesh == 0 and m0.nflex == 0  # this arm: boxes, capsules, ...: only body trees
    # the world body's tree spans the obstacles: it differs between the worlds
    assert not np.array_equal(models[0].bvh_aabb, models[1].bvh_aabb)
    assert not np.array_equal(models[0].bvh_nodeid, models[2].bvh_nodeid)
    real = batch._field_specs()
    specs = dict(real)
    for f, shape in (("bvh_nodeid", ("nbvh",)), ("bvh_aabb", ("nbvhstatic", 2)), ("bvh_child", ("nbvh",))):
        specs.setdefault(f, types.SimpleNamespace(shape=shape))
    monkeypatch.setattr(batch, "_field_specs", lambda: specs)
    ok, bad = batch.batched_fields(models)
    assert not bad and not set(ok) & set(batch._BVH_FIELDS)
    assert "geom_pos" in ok  # the obstacles themselves: batched per world
    # with a body_bvhadr in the Model (mujoco_warp would read the body trees) they are not batchable
    specs["body_bvhadr"] = types.SimpleNamespace(shape=("nbody",))
    ok, bad = batch.batched_fields(models)
    assert {"bvh_nodeid", "bvh_aabb"} <= set(bad)
    del specs["body_bvhadr"]
    # nodes outside the body trees (a mesh or flex tree's) are compared: unmark the world body's tree
    for mm in models:
        mm.body_bvhnum[0] = 0
    assert not batch._unread_bvh_nodes(m0, specs)[m0.body_bvhadr[0] : m0.body_bvhadr[1]].any()
    ok, bad = batch.batched_fields(models)
    assert {"bvh_nodeid", "bvh_aabb"} <= set(bad)
