"""The fast closed loop against its reference implementations: BatchController (one world and several)
vs the numpy oracle RobustController (torques, w_M, V per step), the plan mode vs plan_reference and the trial's
tracking check, SimWorld.report vs report_reference, weakened fast controllers caught by the
tracking check, a whole trial fast vs reference, and the closed_loop benchmark stage."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from conftest import DEVICES
from oracle.control import RobustController, sigma_m_lower_bound
from oracle.loop import make_reference_tracker

from waitr_warp.kernels.robust import S_E, S_ED, S_FINITE
from waitr_warp.model.joint_space import wrap_diff
from waitr_warp.model.uncertainty import sample_params
from waitr_warp.planning.plan import plan_reference
from waitr_warp.scenes.scenario import ControllerSettings, UncertaintySpec, load_scenario
from waitr_warp.sim.configs import HOME_LEVEL
from waitr_warp.sim.rollout import run_robust_tracking
from waitr_warp.sim.world import SimWorld
from waitr_warp.tracking.control import BatchController
from waitr_warp.trials.run import TrialConfig, run_trial

DEFAULT = Path(__file__).resolve().parent.parent / "scenarios" / "default.toml"
RTOL = 1e-9


def close(a, b, what, rtol=RTOL):
    """|a - b| <= rtol * max(|b|) (per quantity: a relative error on the quantity's scale)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(float(np.abs(b).max(initial=0.0)), 1e-300)
    err = float(np.abs(a - b).max(initial=0.0))
    assert err <= rtol * scale, f"{what}: |diff| {err:.3g} vs scale {scale:.3g}"


@pytest.fixture(scope="module")
def settings(arm):
    return dataclasses.replace(ControllerSettings(), sigma_m=sigma_m_lower_bound(arm))


@pytest.fixture(scope="module", params=["point_com", "com_box"])
def iv(arm, request):
    extra = {} if request.param == "point_com" else {"link_com_abs": 0.004, "object_com_abs": 0.003}
    return UncertaintySpec(
        link_mass_percent=3.0, link_inertia_percent=3.0, object_mass_percent=5.0, object_inertia_percent=5.0, **extra
    ).intervals(arm)


def _state(rng, n=7):
    q = rng.uniform(-np.pi, np.pi, n)
    qd = rng.normal(0, 1.0, n)
    return q, qd, q + rng.normal(0, 0.02, n), qd + rng.normal(0, 0.1, n), rng.normal(0, 2.0, n)


@pytest.mark.parametrize("robust", [True, False])
def test_fast_controller_matches_reference(arm, iv, settings, rng, robust):
    """Random states and random nominal models inside the box: u, tau0, w_M, v, lam, h, V_sup,
    V_nominal, the energy regressor and V at other parameters agree to 1e-9 (relative)."""
    for trial in range(4):
        nominal = None if trial == 0 else sample_params(iv, rng)
        s = dataclasses.replace(settings, alpha=float(rng.uniform(1, 20)), V_M=float(rng.uniform(1e-4, 2e-2)))
        ref = RobustController(arm, iv, s, robust=robust, nominal=nominal)
        fast = BatchController(arm, iv, s, robust=robust, nominal=nominal)
        truth = sample_params(iv, rng)
        for _ in range(25):
            x = _state(rng)
            if rng.uniform() < 0.2:  # tiny errors: the robust term's lam = 0 branch and ||r|| ~ 0
                x = (x[0], x[1], x[0] + 1e-9 * rng.normal(size=7), x[1], x[4])
            u0, i0 = ref.step(*x)
            u1, i1 = fast.step(*x)
            close(u1, u0, "u")
            close(fast(*x), u0, "u (__call__)")
            for k in ("e", "e_dot", "r", "qd_a", "qdd_a", "tau0", "w_M", "v", "E"):
                close(i1[k], i0[k], k)
            for k in ("V_sup", "V_nominal", "h", "v_norm"):
                close(i1[k], i0[k], k)
            close(i1["lam"], i0["lam"], "lam", rtol=1e-9 * max(1.0, float(np.linalg.norm(i0["w_M"]))))
            close(fast.lyapunov(i1, truth), ref.lyapunov(i0, truth), "V(true)")


@pytest.mark.parametrize("device", DEVICES)
def test_world_axis_matches_reference_per_world(arm, iv, settings, rng, device):
    """nworld = 3 worlds with their own gains, V_M, Delta_0 and robust flag in one StepData (CPU and CUDA):
    each world's u, w_M, V_sup and plan-mode desired state are the oracle's for that world (1e-9), whatever
    the others do."""
    sets = [dataclasses.replace(settings, alpha=a, V_M=v) for a, v in ((2.0, 1e-3), (10.0, 5e-3), (17.0, 2e-2))]
    noms = [None, sample_params(iv, rng), sample_params(iv, rng)]
    robust = [True, False, True]
    fast = BatchController(arm, iv, sets, robust=robust, nominal=noms, device=device)
    assert fast.nworld == 3 and fast.u.shape == (3, 7)
    refs = [RobustController(arm, iv, s, robust=r, nominal=n) for s, r, n in zip(sets, robust, noms)]
    for _ in range(10):
        xs = [_state(rng) for _ in range(3)]
        u, info = fast.step(*(np.stack([x[i] for x in xs]) for i in range(5)))
        for w, (ref, x) in enumerate(zip(refs, xs)):
            u0, i0 = ref.step(*x)
            close(u[w], u0, f"u of world {w}")
            close(info["w_M"][w], i0["w_M"], f"w_M of world {w}")
            close(info["V_sup"][w], i0["V_sup"], f"V_sup of world {w}")
    kr = np.full(7, np.pi / 24)
    q0s = rng.uniform(-2, 2, (3, 7))
    ks = rng.uniform(-1, 1, (3, 7))
    fast.set_plans(range(3), q0s, np.zeros((3, 7)), np.zeros((3, 7)), [kr] * 3, ks, [1.0, 1.5, 2.0])
    t = np.array([0.3, 1.2, 2.5])
    q = q0s + rng.normal(0, 0.01, (3, 7))
    u = fast.track(t, q, np.zeros((3, 7))).copy()
    for w, t_f in enumerate((1.0, 1.5, 2.0)):
        q_d, qd_d, qdd_d = plan_reference(q0s[w], np.zeros(7), np.zeros(7), kr, ks[w], t_f)(float(t[w]))
        close(fast.q_d[w], q_d, f"q_d of world {w}", rtol=1e-12)
        close(u[w], refs[w].step(q[w], np.zeros(7), q_d, qd_d, qdd_d)[0], f"u (plan mode) of world {w}")


def test_plan_mode_matches_plan_reference(arm, iv, settings, rng):
    """set_plan + track: the desired state is plan_reference's (before, inside and after [0, t_f]),
    the tracking measurements are the trial loop's (continuous joints wrapped), u the reference's."""
    ref_ctrl = RobustController(arm, iv, settings)
    fast = BatchController(arm, iv, settings)
    cont = ~np.isfinite(arm.lower)
    assert cont.any()
    kr = np.full(7, np.pi / 24)
    for _ in range(3):
        q0, qd0, qdd0 = rng.uniform(-3, 3, 7), rng.normal(0, 0.3, 7), rng.normal(0, 0.3, 7)
        k, t_f = rng.uniform(-1, 1, 7), float(rng.uniform(1.0, 3.0))
        ref = plan_reference(q0, qd0, qdd0, kr, k, t_f)
        fast.set_plan(q0, qd0, qdd0, kr, k, t_f)
        for t in np.r_[-1e-3, 0.0, rng.uniform(0, t_f, 12), t_f, t_f + 0.1]:
            q_d, qd_d, qdd_d = ref(float(t))
            q = q_d + rng.normal(0, 0.01, 7) + 2 * np.pi * rng.integers(-1, 2, 7) * cont  # wrapped joints
            qd = qd_d + rng.normal(0, 0.05, 7)
            u = fast.track(float(t), q, qd)
            close(fast.q_d[0], q_d, "q_d", rtol=1e-12)
            close(fast.qd_d[0], qd_d, "qd_d", rtol=1e-12)
            close(fast.qdd_d[0], qdd_d, "qdd_d", rtol=1e-12)
            e = np.abs(wrap_diff(q_d - q, cont)).max()
            assert abs(fast.sc[0, S_E] - e) <= 1e-12 and abs(fast.sc[0, S_ED] - np.abs(qd_d - qd).max()) <= 1e-12
            assert fast.sc[0, S_FINITE] == 1.0
            close(u, ref_ctrl.step(q, qd, q_d, qd_d, qdd_d)[0], "u")
    q_nan = np.full(7, np.nan)
    fast.track(0.5, q_nan, np.zeros(7))
    assert fast.sc[0, S_FINITE] == 0.0


def _compare_reports(a, b):
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "tilt":  # arccos near 1: an ulp of the cosine moves it by up to ~1.5e-8 rad
            assert abs(x - y) <= 1e-7
        elif isinstance(y, np.ndarray):
            assert isinstance(x, np.ndarray) and x.shape == y.shape
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-15, err_msg=f.name)
        elif isinstance(y, float):
            assert isinstance(x, float) and abs(x - y) <= 1e-12 * max(1.0, abs(y)), (f.name, x, y)
        elif f.name in ("arm_contacts", "object_contacts"):
            assert len(x) == len(y), f.name
            for cx, cy in zip(x, y):
                assert cx[:-1] == cy[:-1] and abs(cx[-1] - cy[-1]) <= 1e-15, f.name
        else:
            assert x == y, (f.name, x, y)


def test_fast_report_matches_reference(arm, rng):
    """Stepping with random torques (limit breaches included), then into an obstacle: every
    StepReport field of report() equals report_reference()'s."""
    from waitr_warp.sim.batch import gravity_torque

    q0 = np.array(HOME_LEVEL)
    obstacles = [(np.array([0.45, 0.0, 0.45]), np.array([0.1, 0.6, 0.9]))]
    sim = SimWorld(arm, obstacles, q0=q0)
    g = gravity_torque(arm, q0)
    breaches = contacts = 0
    for i in range(600):
        u = g + rng.normal(0, 3.0, 7)
        if i % 50 == 7:
            u = u + 1.3 * arm.torque_limit * rng.choice([-1, 1], 7)  # torque breach
        if i >= 300:  # swing joint 1 into the obstacle
            u = g + np.r_[25.0, np.zeros(6)]
        sim.step(u)
        a, b = sim.report(), sim.report_reference()
        _compare_reports(a, b)
        breaches += bool(b.breaches)
        contacts += bool(b.arm_contacts or b.object_contacts)
    assert breaches > 0 and contacts > 0, (breaches, contacts)
    sim.reset(q0)
    _compare_reports(sim.report(), sim.report_reference())


def test_fast_report_fault_after_nan_torque(arm):
    """A NaN torque: the fault is reported by report() exactly as the reference names it."""
    q0 = np.array(HOME_LEVEL)
    sims = [SimWorld(arm, q0=q0) for _ in range(2)]
    for s in sims:
        for _ in range(3):
            s.step(np.zeros(7))
        s.step(np.full(7, np.nan))
        s.step(np.zeros(7))
    a, b = sims[0].report(), sims[1].report_reference()
    assert a.fault and a.fault == b.fault


def test_weak_fast_controllers_are_caught(arm, settings):
    """The tracking check catches the fast controller without v at a wrong nominal model, as it
    does the reference one (tests/test_control.py)."""
    iv = UncertaintySpec(
        link_mass_percent=3.0, link_inertia_percent=3.0, object_mass_percent=5.0, object_inertia_percent=5.0
    ).intervals(arm)
    wrong = dataclasses.replace(iv.nominal, mass=iv.nominal.mass * 0.7)
    kr = np.full(7, np.pi / 24)
    q0 = np.array(HOME_LEVEL)
    ref = plan_reference(q0, np.zeros(7), np.zeros(7), kr, np.full(7, 0.8), 1.5)
    weak = BatchController(arm, iv, settings, robust=False, nominal=wrong)
    res = run_robust_tracking(arm, iv, settings, ref, 1.5, true_params=iv.nominal, controller=weak, stop_on_breach=True)
    assert res.tracking_bound, "a 30 % mass error without v must breach the tracking bounds"
    weak_ref = RobustController(arm, iv, settings, robust=False, nominal=wrong)
    res_ref = run_robust_tracking(arm, iv, settings, ref, 1.5, true_params=iv.nominal, controller=weak_ref, stop_on_breach=True)
    assert res.tracking_bound[0].kind == res_ref.tracking_bound[0].kind
    assert abs(res.tracking_bound[0].time - res_ref.tracking_bound[0].time) < 1e-9
    good = BatchController(arm, iv, settings)
    ok = run_robust_tracking(arm, iv, settings, ref, 1.5, true_params=iv.nominal, controller=good)
    assert ok.ok, ok.events[:3]


def test_trial_fast_equals_reference(monkeypatch):
    """A whole trial (planning included): the fast loop gives the outcome, iterations, violations and
    maxima (slip, drift, tilt, tracking errors within 1e-9) of the oracle's loop (the numpy
    RobustController, plan_reference and the numpy tracking check: oracle/loop.py; SimWorld.report_reference)."""
    import waitr_warp.trials.run as run

    w = load_scenario(DEFAULT)
    cfg = TrialConfig(max_iterations=3)
    a = run_trial(w, cfg)

    monkeypatch.setattr(run, "make_tracker", make_reference_tracker)
    monkeypatch.setattr(SimWorld, "report", SimWorld.report_reference)
    b = run_trial(load_scenario(DEFAULT), cfg)
    for k in ("outcome", "iterations", "braking_iterations", "stop_reason", "error", "controller"):
        assert a[k] == b[k], (k, a[k], b[k])
    assert [(v["kind"], v["time"]) for v in a["violations"]] == [(v["kind"], v["time"]) for v in b["violations"]]
    for k in (
        "max_slip_m",
        "total_slip_m",
        "max_drift_m",
        "max_tilt_rad",
        "max_gap_m",
        "max_tracking_error_rad",
        "max_tracking_velocity_error_rad_s",
        "goal_distance_rad",
        "final_speed_rad_s",
        "sim_time_s",
    ):
        assert abs(a[k] - b[k]) <= 1e-9, (k, a[k], b[k])
    assert a["sim_time_s"] > 3.0


def test_closed_loop_stage():
    from waitr_warp import bench

    recs = bench.run_bench(bench.BenchConfig(device="cpu", repeats=1), ["closed_loop"])
    (r,) = recs
    assert r.stage == "closed_loop" and r.median_s > 0 and r.reference_s is None
    rtf = r.info["rtf"]
    assert rtf["bare"] > rtf["fast"] > 0


def test_reference_loop_options_are_removed():
    """run_trial(reference=...) and the bench's --no-reference name what replaced them."""
    from waitr_warp.bench.loop import main
    from waitr_warp.errors import InputError

    with pytest.raises(InputError, match="tests/oracle"):
        run_trial(load_scenario(DEFAULT), TrialConfig(max_iterations=1), reference=True)
    with pytest.raises(SystemExit):
        main(["--no-reference"])
