"""The batched closed loop (waitr_warp.sim.segment.BatchTracker, kernels/closed_loop.py) against the
per-step path it replaces: BatchSim stepped once per step, the numpy RobustController, the trial's
PlanTracker (plan_reference, tracking check) and TrialMonitor on BatchSim.reports().

Worlds of one batch (default scenario, each with its own true parameters drawn in [Delta] and its
own plan):
  0  plain
  1  low friction on the tray-object pair (mu 0.6 -> 0.02): the object slides
  2  a weakened controller (no robust input, Delta_0 with 30 % less mass): the tracking check fires
  3  an obstacle box placed on the forearm's path: arm-obstacle contacts

CPU (CI): MuJoCo-Warp on Warp CPU is deterministic, the controller kernels agree with numpy to
~1e-15 and the torques enter the simulator as float32 in both paths, so the two runs agree to
rounding (tolerances below). CUDA (the same tests, skipped without a device): contact forces are
summed with atomics in MuJoCo-Warp, so two float32 runs of one world may differ in the last bits
and the gap grows once the object slides; tolerances there are looser and stated per quantity.
Cost on 2 CPU cores: ~25 s (the kernel module compiles once, ~25 s cold, then loads from the cache).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import DEVICES, HAS_CUDA
from oracle.control import RobustController
from oracle.loop import ReferenceTracker

from waitr_warp.kernels.robust import S_E, S_ED, S_VNOM, S_VSUP
from waitr_warp.model.joint_space import wrap_diff
from waitr_warp.model.mjcf import world_mjcf
from waitr_warp.model.uncertainty import sample_params
from waitr_warp.planning.plan import plan_reference
from waitr_warp.scenes.scenario import load_scenario
from waitr_warp.sim.batch import BatchSim, pad_obstacles
from waitr_warp.sim.monitor import SLIP_THRESHOLD, TrialMonitor
from waitr_warp.sim.segment import BatchTracker
from waitr_warp.tracking.control import theta_of

DEFAULT = Path(__file__).resolve().parent.parent / "scenarios" / "default.toml"
NW = 4
SEG = (120, 130)  # two segments of 1 ms steps
KR = np.full(7, np.pi / 24)
T_F = 1.0
EPS_P, EPS_V = 0.02, 0.05  # [rad], [rad/s]: tight enough that world 2's weak controller breaches
MU_SLIDE = 0.02
# the obstacle of world 3: a 6 cm cube ahead of the forearm (found with MuJoCo C; see _bump_box)
BUMP_GEOM = "forearm_link_capsule"


def _ks():
    return np.array(
        [
            [0.6, -0.4, 0.5, 0.7, -0.5, 0.4, 0.3],
            [0.8, 0.5, -0.6, 0.4, 0.6, -0.5, 0.5],
            [0.9, -0.8, 0.7, 0.9, -0.7, 0.6, -0.6],
            [1.0, 0.9, 0.0, 0.9, 0.0, 0.0, 0.0],
        ]
    )


def _bump_box(arm, world, k):
    """A box just ahead of BUMP_GEOM's motion at 0.1 s of world 3's plan (nominal model, MuJoCo C)."""
    from waitr_warp.sim.world import SimWorld

    s = SimWorld(arm, world.obstacles, q0=world.q_start)
    g = s.geom_names.index(BUMP_GEOM)
    ref = plan_reference(world.q_start, np.zeros(7), np.zeros(7), KR, k, T_F)
    s.data.qpos[s._qadr] = ref(0.1)[0]
    mujoco.mj_kinematics(s.model, s.data)
    p1 = s.data.geom_xpos[g].copy()
    s.data.qpos[s._qadr] = ref(0.2)[0]
    mujoco.mj_kinematics(s.model, s.data)
    u = s.data.geom_xpos[g] - p1
    u /= np.linalg.norm(u)
    r = s.model.geom_size[g][0]
    return p1 + u * (r + 0.035), np.full(3, 0.06)


def build_worlds(arm, device):
    """(BatchSim, world, params, settings list, nominal list, robust flags, plans k) of the test batch."""
    w = load_scenario(DEFAULT)
    rng = np.random.default_rng(2024)
    params = [sample_params(w.intervals, rng) for _ in range(NW)]
    ks = _ks()
    obstacles = [list(w.obstacles)] * 3 + [list(w.obstacles) + [_bump_box(arm, w, ks[3])]]
    n = max(len(o) for o in obstacles)
    models = []
    for i in range(NW):
        m = mujoco.MjModel.from_xml_string(world_mjcf(arm, pad_obstacles(obstacles[i], n), w.q_start, 0.001, "free", params[i]))
        if i == 1:
            m.pair_friction[:, :2] = MU_SLIDE
        models.append(m)
    sim = BatchSim(arm, models, device=device, q0=w.q_start)
    sets = [w.controller] * NW
    wrong = dataclasses.replace(w.intervals.nominal, mass=w.intervals.nominal.mass * 0.7)
    nominal = [None, None, wrong, None]
    robust = [True, True, False, True]
    return sim, w, params, sets, nominal, robust, ks


def run_per_step(arm, device, nsteps_list):
    """The per-step path: BatchSim + numpy RobustController + PlanTracker + TrialMonitor, one generator
    per world driven in lockstep (as run_trial drives one)."""
    sim, w, params, sets, nominal, robust, ks = build_worlds(arm, device)
    cont = ~np.isfinite(arm.lower)
    z = np.zeros(7)
    reps = sim.reports()
    mons, trks, gens = [], [], []
    u = np.zeros((NW, 7))
    total = sum(nsteps_list)
    for i in range(NW):
        ctrl = RobustController(arm, w.intervals, sets[i], robust=robust[i], nominal=nominal[i])
        mon = TrialMonitor()
        trk = ReferenceTracker(lambda *a, c=ctrl: c.step(*a)[0], mon, cont, EPS_P, EPS_V, KR, T_F, 0.001, reps[i])
        gen = trk.execute((w.q_start, z, z), ks[i], total * 0.001, 0.0)
        u[i] = next(gen)
        mons.append(mon), trks.append(trk), gens.append(gen)
    live = [True] * NW
    for _ in range(total):
        sim.step(u)
        reps = sim.reports()
        for i in range(NW):
            if not live[i]:
                continue
            try:
                u[i] = gens[i].send(reps[i])
            except StopIteration:
                live[i] = False
    return {
        "sim": sim,
        "monitors": mons,
        "tracking": [t.tracking for t in trks],
        "q": sim.q,
        "qd": sim.qd,
        "time": sim.time.copy(),
    }


def run_segments(arm, device, nsteps_list):
    sim, w, params, sets, nominal, robust, ks = build_worlds(arm, device)
    trk = BatchTracker(sim, w.intervals, sets, EPS_P, EPS_V, true_params=params, robust=robust, nominal=nominal, kr=KR)
    z = np.zeros(7)
    trk.set_plans(None, w.q_start, z, z, ks, T_F)
    mons = [TrialMonitor() for _ in range(NW)]
    for m in mons:
        m.new_plan(0.0)
    tracking = [{"max_e": 0.0, "max_edot": 0.0, "event": None} for _ in range(NW)]
    results = []
    for n in nsteps_list:
        res = trk.segment(n)
        results.append(res)
        for i in range(NW):
            res.fold(i, mons[i], tracking[i], sim.geom_names, trk.limits(), (EPS_P, EPS_V))
    return {"sim": sim, "tracker": trk, "results": results, "monitors": mons, "tracking": tracking}


def _tol(device):
    if device == "cpu":
        return {"q": 1e-6, "qd": 1e-5, "slip": 1e-7, "tilt": 1e-6, "gap": 1e-7, "e": 1e-7, "t_event": 1e-9}
    # CUDA: atomics in MuJoCo-Warp's contact sums (see the module docstring); a sliding object
    # amplifies last-bit differences, so its slide and the event times get a few steps of slack
    return {"q": 2e-3, "qd": 2e-2, "slip": 5e-4, "tilt": 1e-2, "gap": 2.5e-4, "e": 2e-3, "t_event": 0.01}


@pytest.fixture(scope="module", params=DEVICES)
def both(arm, request):
    dev = request.param
    return dev, run_per_step(arm, dev, SEG), run_segments(arm, dev, SEG)


# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("device", DEVICES)
def test_gpu_loop_controller_matches_reference(arm, device):
    """controller_kernel at random states of four worlds (each its own Delta_0, true parameters, gains,
    plan and plan time): u, tau0, w_M, v, V_sup, V_nominal, V(true), the desired state and the
    tracking measurements equal the numpy RobustController's + plan_reference's (1e-9 relative)."""
    sim, w, params, sets, nominal, robust, ks = build_worlds(arm, device)
    rng = np.random.default_rng(7)
    sets = [
        dataclasses.replace(
            s, alpha=float(rng.uniform(1, 20)), V_M=float(rng.uniform(1e-3, 2e-2)), K_r=float(rng.uniform(2, 10))
        )
        for s in sets
    ]
    nominal = [None, sample_params(w.intervals, rng), nominal[2], sample_params(w.intervals, rng)]
    trk = BatchTracker(sim, w.intervals, sets, EPS_P, EPS_V, true_params=params, robust=robust, nominal=nominal, kr=KR)
    cont = ~np.isfinite(arm.lower)
    for trial in range(4):
        q0, qd0, qdd0 = rng.uniform(-2, 2, (NW, 7)), rng.normal(0, 0.3, (NW, 7)), rng.normal(0, 0.3, (NW, 7))
        t_f = rng.uniform(0.8, 2.0, NW)
        t_in = rng.uniform(-0.1, 2.2, NW)  # before, inside and after [0, t_f]
        trk.set_plans(None, q0, qd0, qdd0, ks, t_f, t_in=t_in)
        refs = [plan_reference(q0[i], qd0[i], qdd0[i], KR, ks[i], t_f[i]) for i in range(NW)]
        des = [refs[i](float(t_in[i])) for i in range(NW)]
        qpos, qvel = sim.dw.qpos.numpy(), sim.dw.qvel.numpy()
        for i in range(NW):
            qpos[i, sim._qadr] = des[i][0] + rng.normal(0, 0.01, 7) + 2 * np.pi * rng.integers(-1, 2, 7) * cont
            qvel[i, sim._vadr] = des[i][1] + rng.normal(0, 0.05, 7)
        sim.dw.qpos.assign(qpos)
        sim.dw.qvel.assign(qvel)
        out = trk.control()
        for i in range(NW):
            q, qd = qpos[i, sim._qadr].astype(float), qvel[i, sim._vadr].astype(float)
            np.testing.assert_array_equal(out["q"][i], q)
            for a, b in zip((out["q_d"][i], out["qd_d"][i], out["qdd_d"][i]), des[i]):
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
            ref = RobustController(arm, w.intervals, sets[i], robust=robust[i], nominal=nominal[i])
            u, info = ref.step(q, qd, *des[i])
            for key, val in (("u", u), ("tau0", info["tau0"]), ("w_M", info["w_M"]), ("v", info["v"]), ("r", info["r"])):
                scale = max(1e-300, np.abs(val).max())
                assert np.abs(out[key][i] - val).max() <= 1e-9 * scale, (key, i, trial)
            np.testing.assert_allclose(out["ctrl"][i, :7], u.astype(np.float32), rtol=1e-6)
            sc = out["sc"][i]
            assert abs(sc[S_VSUP] - info["V_sup"]) <= 1e-9 * abs(info["V_sup"])
            assert abs(sc[S_VNOM] - info["V_nominal"]) <= 1e-9 * abs(info["V_nominal"])
            assert abs(sc[S_E] - np.abs(wrap_diff(des[i][0] - q, cont)).max()) <= 1e-12
            assert abs(sc[S_ED] - np.abs(des[i][1] - qd).max()) <= 1e-12
            v_true = ref.lyapunov(info, theta_of(params[i]))
            assert abs(out["res"][i, trk.K.O_MAX_V] - v_true / sets[i].V_M) <= 1e-9 * max(1.0, v_true / sets[i].V_M)


def test_gpu_loop_segments_match_per_step(both):
    """Two segments of every world == the same worlds stepped one step at a time through BatchSim,
    the numpy controller, PlanTracker and TrialMonitor: final state, time, tracking maxima, slide,
    drift, tilt, gap, and the same events at the same times with the same counts."""
    dev, ref, seg = both
    tol = _tol(dev)
    np.testing.assert_allclose(seg["sim"].time, ref["time"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(seg["results"][-1].q, ref["q"], rtol=0, atol=tol["q"])
    np.testing.assert_allclose(seg["results"][-1].qd, ref["qd"], rtol=0, atol=tol["qd"])
    np.testing.assert_allclose(seg["sim"].q, ref["q"], rtol=0, atol=tol["q"])
    for i in range(NW):
        a, b = seg["monitors"][i], ref["monitors"][i]
        assert a.steps == b.steps == sum(SEG), (i, a.steps, b.steps)
        for f, t in (
            ("max_slip", "slip"),
            ("total_slip", "slip"),
            ("slip", "slip"),
            ("max_drift", "slip"),
            ("max_tilt", "tilt"),
            ("max_gap", "gap"),
            ("max_penetration", "gap"),
        ):
            assert abs(getattr(a, f) - getattr(b, f)) <= tol[t], (i, f, getattr(a, f), getattr(b, f))
        ta, tb = seg["tracking"][i], ref["tracking"][i]
        assert abs(ta["max_e"] - tb["max_e"]) <= tol["e"] and abs(ta["max_edot"] - tb["max_edot"]) <= 10 * tol["e"]
        assert (ta["event"] is None) == (tb["event"] is None), (i, ta["event"], tb["event"])
        if ta["event"] is not None:
            assert abs(ta["event"]["time"] - tb["event"]["time"]) <= tol["t_event"]
        assert sorted(a.events) == sorted(b.events), (i, sorted(a.events), sorted(b.events))
        for k, ev in b.events.items():
            e2 = a.events[k]
            assert abs(e2.time - ev.time) <= tol["t_event"], (i, k, e2.time, ev.time)
            if dev == "cpu":
                assert e2.count == ev.count and e2.detail == ev.detail, (i, k, e2, ev)
                assert abs(e2.value - ev.value) <= 1e-6 * max(1.0, abs(ev.value)), (i, k, e2.value, ev.value)
        if dev == "cpu":
            assert a.collisions == b.collisions, (i, a.collisions, b.collisions)


def test_gpu_loop_weak_controller_caught(both):
    """World 2 (no robust input, 30 % mass error in Delta_0) breaches the tracking bound in both paths,
    at the same step on CPU; the robust worlds 0 and 1 do not, and their V(true) stays <= V_M."""
    dev, ref, seg = both
    r0, r1 = seg["results"]
    breached = r0.breached | r1.breached
    assert breached[2] and ref["tracking"][2]["event"] is not None
    assert not breached[0] and not breached[1]
    assert max(r0.max_V_ratio[0], r1.max_V_ratio[0], r0.max_V_ratio[1], r1.max_V_ratio[1]) <= 1.0
    assert seg["tracking"][2]["event"]["time"] == pytest.approx(ref["tracking"][2]["event"]["time"], abs=_tol(dev)["t_event"])


def test_gpu_loop_monitor_slide_and_contacts(both):
    """The low-friction world slides (a slip event, as TrialMonitor sees it on BatchSim.reports());
    the others do not; the bump world records arm-obstacle contacts with the obstacle's name."""
    dev, ref, seg = both
    slip = [m.events.get("slip") for m in seg["monitors"]]
    assert slip[1] is not None and slip[0] is None
    assert ref["monitors"][1].events["slip"].time == pytest.approx(slip[1].time, abs=_tol(dev)["t_event"])
    assert seg["monitors"][1].max_slip > SLIP_THRESHOLD
    coll = seg["monitors"][3].events.get("collision")
    assert coll is not None and "obstacle_" in coll.detail and BUMP_GEOM.split("_capsule")[0] in coll.detail
    assert any(b.startswith("obstacle_") for _, b in seg["monitors"][3].collisions)
    assert "collision" not in seg["monitors"][0].events


def test_gpu_loop_nonfinite_torque_ends_segment(arm):
    """A NaN in a world's plan: that world's segment ends with controller_nonfinite (ctrl zeroed, no
    state after it counted), the others run on unchanged."""
    sim, w, params, sets, nominal, robust, ks = build_worlds(arm, "cpu")
    trk = BatchTracker(sim, w.intervals, sets, EPS_P, EPS_V, true_params=params, kr=KR)
    z = np.zeros(7)
    k = ks.copy()
    k[1, 0] = np.nan
    trk.set_plans(None, w.q_start, z, z, k, T_F)
    res = trk.segment(5)
    assert res.ctrl_fault_step[1] == 0 and res.fault(1)[0] == "controller_nonfinite"
    assert np.all(res.ctrl_fault_step[[0, 2, 3]] == -1) and np.all(np.isfinite(res.q))
    assert res.failed(1) and not res.failed(0)


def test_gpu_loop_bench_stage():
    """`waitr bench --stages closed_loop_batch` runs (CPU, one world): a loop and a bare rate, finite states."""
    from waitr_warp import bench

    (r,) = bench.run_bench(bench.BenchConfig(device="cpu", repeats=1, nworld=(1,)), ["closed_loop_batch"])
    assert r.stage == "closed_loop_batch" and r.info["ok"] and r.info["nworld"] == 1 and r.median_s > 0
    rates = r.info["sim_s_per_wall_s"]
    assert rates["loop"] > 0 and rates["bare"] > 0 and r.reference_s > 0


@pytest.mark.cuda
@pytest.mark.skipif(not HAS_CUDA, reason="no CUDA device on this machine")
def test_gpu_loop_graph_modes_agree(arm):
    """CUDA: the segment as unrolled steps in one graph and as a device-side loop (wp.capture_while,
    MuJoCo-Warp's own conditional solver loop nested inside) give the same worlds' results; the
    unrolled graph is captured once per nsteps and replayed."""
    out = {}
    for mode in ("unroll", "while"):
        sim, w, params, sets, nominal, robust, ks = build_worlds(arm, "cuda:0")
        trk = BatchTracker(
            sim, w.intervals, sets, EPS_P, EPS_V, true_params=params, robust=robust, nominal=nominal, kr=KR, graph=mode
        )
        z = np.zeros(7)
        trk.set_plans(None, w.q_start, z, z, ks, T_F)
        try:
            out[mode] = [trk.segment(60), trk.segment(60)]
        except RuntimeError as e:
            # mujoco_warp 4.0's Euler step allocates (implicit damping): no conditional graph can hold
            # it, and the tracker must say so (not fail obscurely); the unrolled graph must still work.
            assert mode == "while" and "graph='while'" in str(e) and "unroll" in str(e), e
            np.testing.assert_array_equal(np.isfinite(out["unroll"][0].q), True)
            pytest.skip(f"device-side loop unavailable: {e}")
        assert len(trk.graphs) == 1
    tol = _tol("cuda:0")
    for a, b in zip(out["unroll"], out["while"]):
        np.testing.assert_allclose(a.q, b.q, atol=tol["q"])
        np.testing.assert_allclose(a.time, b.time, atol=1e-12)
        np.testing.assert_allclose(a.max_e, b.max_e, atol=tol["e"])
        assert np.array_equal(a.events["collision"]["step"] >= 0, b.events["collision"]["step"] >= 0)
