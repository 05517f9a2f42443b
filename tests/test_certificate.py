"""Certificate check of the PZ constraints against MuJoCo with a free object (PZ-RNEA test item).

Scenario: the Kinova Gen3 starts at rest at HOME_LEVEL (tray level to 4e-6 rad) carrying the default
5.8 cm box (0.172 kg) with a low friction coefficient mu = 0.15 (friction limit mu m g = 0.25 N).
A plan is the Bernstein rest-to-rest trajectory q_d(t; k) to q0 + k_range * k at t_f; the simulated
arm follows it by computed torque on the nominal model (the object is a free body on the tray) and
then holds still for 0.3 s, while a TrialMonitor watches the object (slip / tip / lift-off).

Two planning models on the same arm, object and controller bound (CPU, n_t = 40, 16 terms per PZ):

- gentle: t_f = 1.0 s, k_range = pi/72 rad (2.5 deg, make_model's default). Gentle k are certified
  (every one of the 40 x 17 rows <= 0: separation, slip, tip and the 14 torque limits with the
  robust-input bound) and the simulated object stays put. The box sup of h_slip is > 0 on intervals
  23-39 (17 active rows), so the screening step has work to do.
- aggressive: t_f = 0.5 s, k_range = 0.1 rad. k = (1, 1, 0, -1, 0, 0, 0) (joints 1, 2, 4 at full
  range; 2 and 4 in opposite senses tilt the tray) is rejected (h_slip > 0) and the desired
  trajectory itself demands more than friction can give (point h_slip > 0 from t ~ 0.05 s, nominal
  parameters, no tracking error): the simulated object slides by centimetres with torques inside
  the limits, so the constraint is not vacuous. (This model rejects every k: its slices are
  dominated by the box-wide remainder, which is conservatism, not a soundness issue.)

Controller bound: V_M = 1e-4 (eps_p = 0.98 mrad, eps_v = 9.8 mrad/s) instead of the default 0.015
(eps_p = 12 mrad, eps_v = 0.12 rad/s). With the default, even k = 0 of the gentle model is rejected:
the model-mismatch bound w_M reaches 28 N m, so tau_hi_6 = +14.5 N m, and h_slip = +0.40. The
simulated computed-torque tracking with the exact nominal model stays below 1e-4 rad and 1e-3 rad/s,
so the smaller bound still covers the simulated tracking error (asserted below) and the certificate's
assumption holds in the simulation.

Also checked: every point of the desired trajectory (nominal and sampled interval parameters) lies
under the sliced constraint PZ of its interval, and the screening claim (rows with box sup <= 0
are <= 0 at 200 random k).
"""

import numpy as np
import pytest

from waitr_warp.kernels import layout as L
from waitr_warp.model.objects import ObjectSpec
from waitr_warp.model.robot import ExtendedArm, load_robot
from waitr_warp.model.uncertainty import sample_params, vertex_params
from waitr_warp.planning import certify as C
from waitr_warp.reachability import reach as R
from waitr_warp.sim.configs import HOME_LEVEL, tray_tilt
from waitr_warp.sim.monitor import GAP_THRESHOLD, SLIP_THRESHOLD, TILT_THRESHOLD
from waitr_warp.sim.rollout import simulate_plan

MU = 0.15
V_M = 1e-4
N_T, NMONO = 40, 16
HOLD = 0.3  # [s] at rest after the plan
MODELS = {"gentle": dict(t_final=1.0, k_range=np.pi / 72), "aggressive": dict(t_final=0.5, k_range=0.1)}
K_GENTLE = {"joint1": np.array([0.5, 0, 0, 0, 0, 0, 0.0]), "joints1+4": np.array([0.6, 0, 0, -0.6, 0, 0, 0.0])}
K_AGGRESSIVE = np.array([1.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0])
Z = np.zeros(7)


@pytest.fixture(scope="module")
def low_mu_arm():
    return ExtendedArm(load_robot(), obj=ObjectSpec(mu=MU))


@pytest.fixture(scope="module")
def models(low_mu_arm):
    """{name: (m, d, slicer over all rows)} with every set computed from rest at HOME_LEVEL."""
    out = {}
    for name, kw in MODELS.items():
        m = R.model_with(low_mu_arm, V_M=V_M, device="cpu", **kw)
        d = R.make_data(m, n_t=N_T, nmono=NMONO)
        R.reach_all(m, d, HOME_LEVEL)
        out[name] = (m, d, R.ConstraintSlicer(m, d, C.all_rows(d)))
    return out


def test_scenario_is_meaningful(low_mu_arm, models):
    """Level start; no arena overflow; the gentle model has both screened-out and active rows."""
    assert tray_tilt(low_mu_arm, HOME_LEVEL) < 1e-5
    for name, (m, d, _) in models.items():
        f = d.flags()
        assert f["exponent_overflow"] == 0 and f["scratch_overflow"] == 0, (name, f)
    d = models["gentle"][1]
    n_active = len(R.screen(d))
    assert 0 < n_active < d.n_t * L.NCON


@pytest.mark.parametrize("which", list(K_GENTLE))
def test_gentle_plan_certified_and_does_not_slip(low_mu_arm, models, which, capsys):
    m, d, sl = models["gentle"]
    k = K_GENTLE[which]
    ok, worst = C.certify_k(m, d, k, sl)
    assert ok, worst
    assert all(v < 0.0 for v in worst.values()), worst
    s = simulate_plan(low_mu_arm, HOME_LEVEL, Z, Z, m.kr_np, k, m.t_f, hold=HOLD)
    with capsys.disabled():
        print(
            f"\n[gentle {which}] PZ worst { ({a: round(b, 4) for a, b in worst.items()}) }; sim slip "
            f"{1e3 * s['max_slip_m']:.4f} mm, tilt {s['max_tilt_rad']:.2e} rad, tracking "
            f"{s['max_tracking_error_rad']:.1e} rad / {s['max_velocity_error_rad_s']:.1e} rad/s, events {list(s['events'])}"
        )
    assert s["max_slip_m"] < SLIP_THRESHOLD
    assert s["max_tilt_rad"] < TILT_THRESHOLD and s["max_gap_m"] < GAP_THRESHOLD
    assert not s["failed"], s["events"]  # no slip, tip, lift-off, torque/velocity/position limit
    assert s["max_tracking_error_rad"] <= m.eps_p and s["max_velocity_error_rad_s"] <= m.eps_v
    assert s["steps"] == round((m.t_f + HOLD) / 0.001)


def test_aggressive_plan_rejected_and_slips(low_mu_arm, models, capsys):
    m, d, sl = models["aggressive"]
    k = K_AGGRESSIVE
    ok, worst = C.certify_k(m, d, k, sl)
    assert not ok and worst["h_slip"] > 0.0, worst
    # the nominal desired trajectory itself breaks the friction cone (not only the set's conservatism)
    times = np.linspace(0.0, m.t_f, 501)
    pt = C.point_constraints(low_mu_arm, HOME_LEVEL, Z, Z, m.kr_np, k, m.t_f, times)
    viol = np.flatnonzero(pt[:, 1] > 0.0)
    assert viol.size > 0
    assert pt[:, 3:].max() < 0.0  # torques of the plan within the limits: slip is the only failure
    s = simulate_plan(low_mu_arm, HOME_LEVEL, Z, Z, m.kr_np, k, m.t_f, hold=HOLD)
    with capsys.disabled():
        print(
            f"\n[aggressive] PZ worst { ({a: round(b, 4) for a, b in worst.items()}) }; point h_slip max "
            f"{pt[:, 1].max():.4f} (> 0 from t = {times[viol[0]]:.3f} s); sim slip {1e3 * s['max_slip_m']:.1f} mm, "
            f"events { ({a: round(e['time'], 3) for a, e in s['events'].items()}) }"
        )
    assert "slip" in s["events"] and s["first_event"] == "slip", s["events"]
    assert s["max_slip_m"] > 5 * SLIP_THRESHOLD
    assert "torque_limit" not in s["events"]
    # causality: the object starts sliding after the planned wrench leaves the friction cone
    assert times[viol[0]] <= s["events"]["slip"]["time"] <= m.t_f + HOLD


@pytest.mark.parametrize("name", list(MODELS))
def test_point_trajectory_lies_under_sliced_constraints(low_mu_arm, models, name, rng):
    """Soundness at points: for nominal and sampled interval parameters, no tracking error, the point
    constraint values at 5 times per interval never exceed the sliced PZ sup of that interval."""
    m, d, sl = models[name]
    edges = R.interval_times(m, d)
    s = np.linspace(0.0, 1.0, 5)
    times = (edges[:, :1] + (edges[:, 1:] - edges[:, :1]) * s[None]).ravel()
    ks = (
        [*K_GENTLE.values(), K_AGGRESSIVE]
        + [rng.uniform(-1, 1, 7) for _ in range(3)]
        + [np.sign(rng.uniform(-1, 1, 7)) for _ in range(3)]
    )
    worst = -np.inf
    for i, k in enumerate(ks):
        params = (None, sample_params(m.intervals, rng), vertex_params(m.intervals, rng))[i % 3]
        v = C.constraint_values(m, d, k, sl)
        pt = C.point_constraints(low_mu_arm, HOME_LEVEL, Z, Z, m.kr_np, k, m.t_f, times, params)
        excess = pt.reshape(d.n_t, len(s), L.NCON) - v[:, None, :]
        worst = max(worst, float(excess.max()))
        bad = np.argwhere(excess > 1e-9)
        assert bad.size == 0, (
            f"{name}: point outside PZ at k={np.round(k, 3).tolist()}, "
            f"(interval, sample, row) {bad[:5].tolist()}, excess {excess.max():.3e}"
        )
    assert worst <= 0.0


@pytest.mark.parametrize("name", list(MODELS))
def test_screening_holds_at_random_k(models, name, rng):
    """Rows with box sup <= 0 (screened out) are <= 0 at 200 random k; no slice exceeds the box sup."""
    m, d, sl = models[name]
    sup = d.con_sup.numpy().ravel()
    np.testing.assert_array_equal(R.screen(d), np.flatnonzero(sup > 0.0))
    dropped = sup <= 0.0
    assert dropped.any()
    ks = rng.uniform(-1, 1, (200, 7))
    ks[:50] = np.sign(ks[:50])  # vertices of the box
    ks[50:60] *= rng.integers(0, 2, (10, 7))  # some joints at 0
    vals = np.stack([sl(k)[0] for k in ks])
    assert np.all(vals[:, dropped] <= 0.0), float(vals[:, dropped].max())
    assert np.all(vals <= sup[None] + 1e-9 * (1.0 + np.abs(sup[None]))), float((vals - sup[None]).max())
