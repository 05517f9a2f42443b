"""The robust passivity-based controller (WAITR Lemma 5 / ARMOUR Sec. VII), its numpy oracle (tests/oracle/control.py):
regressor exactness, sound and tight per-step bounds (w_M, sup V), mass-matrix eigenvalue bounds,
the Lemma-5 guarantees in MuJoCo with true parameters inside [Delta], and controllers that must fail."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from oracle.control import (
    RobustController,
    energy_regressor,
    kinematics,
    mass_matrix,
    mass_matrix_bounds,
    sigma_m_lower_bound,
    torque_regressor,
)
from oracle.reach import desired_state

from waitr_warp.model.dynamics import passivity_rnea
from waitr_warp.model.pinocchio_model import build_model
from waitr_warp.model.robot import InertialParams
from waitr_warp.model.uncertainty import sample_params, vertex_params
from waitr_warp.scenes.scenario import ControllerSettings, UncertaintySpec
from waitr_warp.sim.configs import HOME_LEVEL
from waitr_warp.sim.monitor import SLIP_THRESHOLD
from waitr_warp.sim.rollout import run_robust_tracking
from waitr_warp.tracking.control import armour_input_bound, derived_input_bound, theta_of

# The ARMOUR constants ControllerSettings ships with (reported for Kinova's Gen3 in ARMOUR)
ARMOUR_SIGMA_M, ARMOUR_SIGMA_m = 18.2726, 8.29982


@pytest.fixture(scope="module")
def iv(arm):
    """+-3 % link masses / inertias, +-5 % object."""
    return UncertaintySpec(
        link_mass_percent=3.0, link_inertia_percent=3.0, object_mass_percent=5.0, object_inertia_percent=5.0
    ).intervals(arm)


@pytest.fixture(scope="module")
def settings(arm):
    """Project defaults with the sound sigma_m = min(armature) (the shipped 8.29982 is above this
    model's lambda_min; see test_mass_matrix_eigenvalue_bounds)."""
    return dataclasses.replace(ControllerSettings(), sigma_m=sigma_m_lower_bound(arm))


def _pin_M(arm, p, q):
    model = build_model(arm, p, extended=True)
    M = pin.crba(model, model.createData(), np.r_[q, 0.0])
    return (np.triu(M) + np.triu(M, 1).T)[: arm.n_q, : arm.n_q]


def _random_state(rng, n=7):
    q = rng.uniform(-np.pi, np.pi, n)
    qd = rng.normal(0, 1.0, n)
    return q, qd, q + rng.normal(0, 0.02, n), qd + rng.normal(0, 0.1, n), rng.normal(0, 2.0, n)


# --- exactness of the linear parameterisation ---------------------------------------------------


def test_regressor_matches_rnea_and_pinocchio(arm, iv, rng):
    for _ in range(10):
        p = sample_params(iv, rng)
        q, qd, qd_a, qdd_a = (rng.normal(size=7) for _ in range(4))
        kin = kinematics(arm, q, qd, qd_a, qdd_a)
        tau = np.einsum("jbp,bp->j", torque_regressor(kin), theta_of(p)) + arm.armature * qdd_a
        ref, _ = passivity_rnea(arm, p, q, qd, qd_a, qdd_a)
        assert np.abs(tau - ref).max() < 1e-9 * (1 + np.abs(ref).max())
        M = _pin_M(arm, p, q)
        assert np.abs(mass_matrix(arm, p, q) - M).max() < 1e-10
        r = rng.normal(size=7)
        rMr = np.sum(energy_regressor(kin, r) * theta_of(p)) + arm.armature @ (r * r)
        assert abs(rMr - r @ M @ r) < 1e-9 * (r @ M @ r)


# --- w_M and sup V: sound, and attained at a box vertex (COM intervals points) -----------------


def _argmax_vertex(iv, y, sign):
    """Box vertex maximising sign * y . theta (y: (n_b, 16)), COM at its (point) interval."""
    c = iv.nominal.com
    cc = np.stack([c[:, 0] ** 2, c[:, 1] ** 2, c[:, 2] ** 2, c[:, 0] * c[:, 1], c[:, 0] * c[:, 2], c[:, 1] * c[:, 2]], 1)
    g = y[:, 0] + np.einsum("bi,bi->b", y[:, 1:4], c) + np.einsum("bi,bi->b", y[:, 10:16], cc)
    m = np.where(sign * g > 0, iv.mass_hi, iv.mass_lo)
    six = np.where(sign * y[:, 4:10] > 0, iv.inertia_hi, iv.inertia_lo)
    inert = np.stack([[[s[0], s[3], s[4]], [s[3], s[1], s[5]], [s[4], s[5], s[2]]] for s in six])
    return InertialParams(m, c.copy(), inert)


def test_mismatch_and_energy_bounds_are_sound_and_tight(arm, iv, settings, rng):
    ctrl = RobustController(arm, iv, settings)
    nom = iv.nominal
    worst = 0.0
    for _ in range(25):
        q, qd, q_d, qd_d, qdd_d = _random_state(rng)
        u, info = ctrl.step(q, qd, q_d, qd_d, qdd_d)
        args = (q, qd, info["qd_a"], info["qdd_a"])
        tau0, _ = passivity_rnea(arm, nom, *args)
        assert np.allclose(info["tau0"], tau0, rtol=1e-10, atol=1e-9)
        assert np.allclose(u, tau0 + info["v"])
        r = info["r"]
        for k in range(16):
            p = (sample_params if k % 2 else vertex_params)(iv, rng)
            w = passivity_rnea(arm, p, *args)[0] - tau0
            assert np.all(np.abs(w) <= info["w_M"] + 1e-9), (w, info["w_M"])
            worst = max(worst, float((np.abs(w) / info["w_M"]).max()))
            assert 0.5 * r @ _pin_M(arm, p, q) @ r <= info["V_sup"] * (1 + 1e-12) + 1e-15
        # tightness: the maximising vertex reaches the bound exactly (independent RNEA evaluates it)
        Y = torque_regressor(info["kin"])
        for j in (1, 3, 6):
            wj = []
            for sign in (1.0, -1.0):
                pv = _argmax_vertex(iv, Y[j], sign)
                assert iv.contains(pv)
                wj.append(abs(passivity_rnea(arm, pv, *args)[0][j] - tau0[j]))
            assert abs(max(wj) - info["w_M"][j]) < 1e-9 * (1 + info["w_M"][j])
        pv = _argmax_vertex(iv, energy_regressor(info["kin"], r), 1.0)
        assert abs(0.5 * r @ _pin_M(arm, pv, q) @ r - info["V_sup"]) < 1e-10 * info["V_sup"]
    print(f"\nsampled |w| / w_M up to {worst:.3f} (vertices attain 1)")


def test_mismatch_bound_sound_with_com_intervals(arm, rng):
    """With uncertain COMs the interval enclosure stays sound (no longer exact)."""
    ivc = UncertaintySpec(
        link_com_abs=0.005, object_com_abs=0.003, object_mass_percent=5.0, object_inertia_percent=5.0
    ).intervals(arm)
    s = dataclasses.replace(ControllerSettings(), sigma_m=sigma_m_lower_bound(arm))
    ctrl = RobustController(arm, ivc, s)
    for _ in range(15):
        q, qd, q_d, qd_d, qdd_d = _random_state(rng)
        _, info = ctrl.step(q, qd, q_d, qd_d, qdd_d)
        args = (q, qd, info["qd_a"], info["qdd_a"])
        tau0 = passivity_rnea(arm, ivc.nominal, *args)[0]
        for k in range(12):
            p = (sample_params if k % 2 else vertex_params)(ivc, rng)
            assert np.all(np.abs(passivity_rnea(arm, p, *args)[0] - tau0) <= info["w_M"] + 1e-9)
            assert 0.5 * info["r"] @ _pin_M(arm, p, q) @ info["r"] <= info["V_sup"] * (1 + 1e-12)


# --- mass-matrix eigenvalue bounds ------------------------------------------------------------


def test_mass_matrix_eigenvalue_bounds(arm, iv, settings, rng):
    lmin, lmax = mass_matrix_bounds(arm, iv, n_samples=400, seed=1)
    print(
        f"\nsampled lambda(M) in [{lmin:.4f}, {lmax:.4f}] kg m^2; min armature {sigma_m_lower_bound(arm):.4f}; "
        f"ARMOUR's sigma_m = {ARMOUR_SIGMA_m}, sigma_M = {ARMOUR_SIGMA_M}"
    )
    assert sigma_m_lower_bound(arm) <= lmin
    assert lmax <= ARMOUR_SIGMA_M
    # fresh (q, Delta) through this module's own M: inside the bounds the controller tests use
    lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    for k in range(150):
        p = (sample_params if k % 2 else vertex_params)(iv, rng)
        ev = np.linalg.eigvalsh(mass_matrix(arm, p, rng.uniform(lo, hi)))
        assert settings.sigma_m <= ev[0] and ev[-1] <= settings.sigma_M


def test_shipped_sigma_m_is_a_lower_bound(arm, iv):
    lmin, _ = mass_matrix_bounds(arm, iv, n_samples=400, seed=1)
    assert ControllerSettings().sigma_m <= sigma_m_lower_bound(arm) + 1e-12  # proven bound
    assert ControllerSettings().sigma_m <= lmin


# --- MuJoCo with true parameters ------------------------------------------------------------


def test_mujoco_world_uses_true_parameters(arm, iv, rng):
    """world_mjcf(..., params=) / SimWorld(params=) simulate the given Delta: MuJoCo's M (object welded)
    equals Pinocchio's for those parameters, and differs from the nominal one."""
    import mujoco

    from waitr_warp.model.mjcf import world_model
    from waitr_warp.sim.world import SimWorld

    p = vertex_params(iv, rng)
    m = world_model(arm, object_mode="welded", params=p)
    d = mujoco.MjData(m)
    q = rng.uniform(-2, 2, 7)
    d.qpos[:7] = q
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    assert np.abs(M - _pin_M(arm, p, q)).max() < 1e-9
    assert np.abs(M - _pin_M(arm, iv.nominal, q)).max() > 1e-4
    w = SimWorld(arm, q0=HOME_LEVEL, params=p)
    assert w.params is p and np.allclose(w.model.body_mass[-1], p.mass[-1])


# --- the input bound ---------------------------------------------------------------------------


def test_armour_input_bound_needs_alpha_eps_sigma_term(arm, iv, settings):
    """ARMOUR's |v_j| <= alpha eps (sigma_M - sigma_m) + (||w_M|| + w_M,j) / 2 does not follow from the law
    alone: with a tiny alpha and r along a joint j with w_M,j < ||w_M||, |v_j| = lambda ~ ||w_M||. The
    derived bound ||w_M|| + alpha eps (sigma_M - sigma_m) / 2 still holds."""
    s = dataclasses.replace(settings, alpha=1e-6)
    ctrl = RobustController(arm, iv, s)
    q = HOME_LEVEL
    _, info = ctrl.step(q, np.zeros(7), q, np.zeros(7), np.zeros(7))
    j = int(np.argmin(info["w_M"]))
    qd_d = np.zeros(7)
    qd_d[j] = 1e-3  # e = 0, r = e_dot along joint j, V ~ 5e-6 << V_M
    _, info = ctrl.step(q, np.zeros(7), q, qd_d, np.zeros(7))
    assert info["V_sup"] < s.V_M
    vj = abs(info["v"][j])
    assert vj > armour_input_bound(s, info["w_M"])[j]
    assert vj <= derived_input_bound(s, info["w_M"]) + 1e-12


# --- Lemma 5 in MuJoCo -------------------------------------------------------------------------

PLANS = {  # Bernstein plans (WAITR's family) from a level tray, starting with joint-1 speed
    "A": (np.array([0.2, 0, 0, 0, 0, 0, 0.0]), np.array([0.6, 0.2, 0.0, -0.2, 0.0, 0.2, 0.3])),
    "B": (np.array([-0.1, 0.1, 0, 0, 0, -0.1, 0.0]), np.array([-0.5, -0.15, 0.2, 0.25, 0.2, -0.1, -0.4])),
}
T_F = 2.5


def _plan(name):
    qd0, k = PLANS[name]

    def ref(t):
        return desired_state(HOME_LEVEL, qd0, np.zeros(7), np.ones(7), k, min(t, T_F), T_F)

    return ref


def _check(res, s):
    assert not res.tracking_bound, res.tracking_bound[:3]
    assert np.abs(res.e).max() <= s.eps_p and np.abs(res.e_dot).max() <= s.eps_v and res.V.max() <= s.V_M
    assert np.all(np.abs(res.v) <= np.stack([armour_input_bound(s, w) for w in res.w_M]))
    assert np.all(res.lam <= [derived_input_bound(s, w) for w in res.w_M])
    assert np.all(res.V <= res.V_sup * (1 + 1e-12) + 1e-15)  # the controller's sup covers the truth
    assert res.monitor.max_slip < SLIP_THRESHOLD and not res.monitor.failed  # object stays rigid


@pytest.mark.parametrize("seed,plan", [(0, "A"), (1, "A"), (2, "B"), (3, "B")])
def test_tracking_bounds_with_true_parameters_in_box(arm, iv, settings, seed, plan):
    rng = np.random.default_rng(seed)
    p = (sample_params if seed % 2 == 0 else vertex_params)(iv, rng)
    assert iv.contains(p)
    res = run_robust_tracking(arm, iv, settings, _plan(plan), T_F, true_params=p)
    r = res.ratios()
    print(
        f"\nseed {seed} plan {plan}: max |e|/eps_p {r['e']:.3f}, |e_dot|/eps_v {r['e_dot']:.3f}, V/V_M {r['V']:.3f}, "
        f"|v_j|/ARMOUR bound {r['v_armour']:.3f}, lambda/derived {r['v_derived']:.3f}, "
        f"robust input on {np.mean(res.lam > 0):.0%} of steps, slip {res.monitor.max_slip * 1e3:.3f} mm"
    )
    _check(res, settings)


def test_tracking_bounds_at_waitr_V_M(arm, iv, settings):
    """WAITR's planner constant V_M = 0.015 (looser bounds, same guarantee)."""
    s = dataclasses.replace(settings, V_M=0.015)
    p = vertex_params(iv, np.random.default_rng(7))
    res = run_robust_tracking(arm, iv, s, _plan("A"), T_F, true_params=p)
    print(f"\nV_M = 0.015: {res.ratios()}")
    _check(res, s)


def _hold(t):
    return HOME_LEVEL, np.zeros(7), np.zeros(7)


def test_robust_input_is_what_keeps_V_below_V_M(arm, iv, settings):
    """Holding still at the worst box vertex (all masses and inertias high): the constant gravity
    mismatch drives r without v; with v, V rises to V_M and stays below it."""
    worst = InertialParams(iv.mass_hi, iv.nominal.com, iv.nominal.inertia * 1.03)
    assert iv.contains(worst)
    res = run_robust_tracking(arm, iv, settings, _hold, 1.5, true_params=worst)
    print(f"\nhold, worst vertex, robust: {res.ratios()}")
    _check(res, settings)
    assert res.V.max() > 0.9 * settings.V_M and np.any(res.lam > 0)  # the robust term was needed
    weak = RobustController(arm, iv, settings, robust=False)
    res = run_robust_tracking(arm, iv, settings, _hold, 1.5, true_params=worst, controller=weak, stop_on_breach=True)
    print(f"hold, worst vertex, v = 0: first breach {res.tracking_bound[0] if res.tracking_bound else None}")
    assert res.tracking_bound and res.tracking_bound[0].kind == "lyapunov"


def test_wrong_nominal_model_breaches(arm, iv, settings):
    """A 30 % mass error in the controller's model without the robust input breaks the bounds fast."""
    wrong = dataclasses.replace(iv.nominal, mass=iv.nominal.mass * 0.7)
    weak = RobustController(arm, iv, settings, robust=False, nominal=wrong)
    res = run_robust_tracking(arm, iv, settings, _plan("A"), T_F, true_params=iv.nominal, controller=weak, stop_on_breach=True)
    assert res.tracking_bound, "a 30 % mass error must breach the tracking bounds"
    print(f"\n30 % mass error, v = 0: first breach {res.tracking_bound[0]}")


def test_truth_outside_box_breaches(arm, iv, settings):
    """The guarantee needs Delta in [Delta]: true masses 30 % above nominal defeat the robust input."""
    heavy = dataclasses.replace(iv.nominal, mass=iv.nominal.mass * 1.3)
    assert not iv.contains(heavy)
    res = run_robust_tracking(arm, iv, settings, _plan("A"), T_F, true_params=heavy, stop_on_breach=True)
    assert res.tracking_bound
    print(f"\ntruth outside [Delta], robust on: first breach {res.tracking_bound[0]}")
