"""Dense affine error layer (``make_data(..., error_layer="er" | "box")``, issue 10 part 2): every PZ
carries 14 tracking-error generators G_i(k) affine in k. Containment with the errors sampled at the
corners of their box in the controller's convention (e = q_d - q, e_dot = qd_d - qd; "box": e, e_dot;
"er": e and r = e_dot + K_r e, the set the controller guarantees) against the independent point dynamics, on torques,
mismatch, w_M, q, the wrench and every constraint row; the device slice
equals the host's ``eval_batch``; its subgradient matches finite differences; the layer is tighter
than the radii and bad settings (and the removed keyed layer's nmono_e) raise."""

import dataclasses
import math

import numpy as np
import pytest
from conftest import assert_slices_match_host_and_fd, sample_error_points

from waitr_warp.bench import LEVEL_TRAY_Q0, desired_q_qd_qdd, tracked_state
from waitr_warp.kernels import layout as L
from waitr_warp.model.dynamics import contact_constraints, passivity_rnea_batch
from waitr_warp.model.uncertainty import intervals_from_percent, sample_params, vertex_params
from waitr_warp.reachability import reach as R
from waitr_warp.reachability.arena import eval_batch, make_arena, read_arena

KA = np.array([math.pi / 32, math.pi / 32, math.pi / 72, math.pi / 72, math.pi / 72, math.pi / 32, math.pi / 72])
START = (np.array(LEVEL_TRAY_Q0), np.full(7, 0.1), np.full(7, 0.05))


def _setup(arm, n_t=10, nmono=8, dense="er", start=START):
    iv = intervals_from_percent(arm.nominal, 5.0, com_abs=0.002)
    m = R.model_with(arm, device="cpu", intervals=iv, V_M=0.015, k_range=KA)
    d = R.make_data(m, n_t=n_t, nmono=nmono, error_layer=dense)
    R.reach_all(m, d, *start)
    return iv, m, d


def _truth(arm, iv, m, rng, n, n_t, start, mode):
    """Samples (interval, k, e, e_dot, parameters) and the point torques, wrench and contact rows."""
    i, t, k, x = sample_error_points(m, rng, n, n_t)
    e = x[:, :7] * m.eps_p
    ed = x[:, 7:] * m.eps_v if mode == "box" else x[:, 7:] * m.k_r * m.eps_p - m.k_r * e
    q_d, qd_d, qdd_d = desired_q_qd_qdd(*start, m.kr_np, k, t, m.t_f)
    args = tracked_state(m, q_d, qd_d, qdd_d, e, ed)
    pool = [sample_params(iv, rng) for _ in range(50)] + [vertex_params(iv, rng) for _ in range(50)]
    pick = rng.integers(0, len(pool), size=n)
    mass, com, inert = (np.stack([getattr(p, a) for p in pool])[pick] for a in ("mass", "com", "inertia"))
    nom = arm.nominal
    tau_i, wr = passivity_rnea_batch(arm, mass, com, inert, *args)
    tau_n, _ = passivity_rnea_batch(arm, nom.mass, nom.com, nom.inertia, *args)
    hc = contact_constraints(wr, arm.obj.mu, arm.obj.contact_radius)
    return i, k, args, tau_i, tau_n, wr, hc


@pytest.mark.parametrize("mode,tilt", [("er", 0.0), ("er", 0.2), ("box", 0.0)])
def test_dense_sets_contain_true_values_at_error_corners(arm, rng, mode, tilt):
    start = (START[0] + np.eye(7)[5] * tilt, START[1], START[2])
    iv, m, d = _setup(arm, start=start, dense=mode)
    n_t, n = d.n_t, 20_000
    H = read_arena(d.arena)
    assert H.flag_dict()["scratch_overflow"] == 0
    assert (H.enz[:, L.WOF] == (1 << 14) - 1).all()  # the wrench carries every error factor ...
    E = H.err_blocks(np.arange(n_t), L.WOF)
    assert np.abs(E[:, :, 0]).min(axis=(0, 2)).max() > 0 and np.abs(E[:, :, 1:]).max() > 0  # ... with k-dependence
    i, k, args, tau_i, tau_n, wr, hc = _truth(arm, iv, m, rng, n, n_t, start, mode)
    wm = d.wm.numpy()
    misses = {}
    for j in range(7):
        for name, base, truth in (("tau_nom", L.TAU, tau_n), ("tau_mismatch", L.TAU + 7, tau_i - tau_n)):
            val, rad = eval_batch(H, i, base + j, k)
            misses[f"{name}{j}"] = int((np.abs(truth[:, j] - val[:, 0]) > rad[:, 0] + 1e-9).sum())
        misses[f"wM{j}"] = int((np.abs(tau_i[:, j] - tau_n[:, j]) > wm[i, j] + 1e-9).sum())
        for name, slot, truth in (("q", L.Q, args[0]), ("qd", L.QD, args[1])):
            val, rad = eval_batch(H, i, slot + j, k)
            misses[f"{name}{j}"] = int((np.abs(truth[:, j] - val[:, 0]) > rad[:, 0] + 1e-12).sum())
    for slot, sl in ((L.WOF, slice(0, 3)), (L.WON, slice(3, 6))):
        val, rad = eval_batch(H, i, slot, k)
        misses[f"wrench{slot}"] = int((np.abs(wr[:, sl] - val) > rad + 1e-9).sum())
    for c in range(3):
        val, rad = eval_batch(H, i, L.CON + c, k)
        misses[f"h{c}"] = int((np.abs(hc[:, c] - val[:, 0]) > rad[:, 0] + 1e-9).sum())
    # torque rows: tau_nom + v_bound - u_lim >= the true nominal torque's row value
    u_lim = m.u_lim.numpy()
    for j in range(7):
        norm = np.linalg.norm(wm[i], axis=1)
        vb = np.maximum(m.alpha_eps_dsigma + 0.5 * (norm + wm[i, j]), norm + 0.5 * m.alpha_eps_dsigma)
        for c, sg in ((L.CON + 3 + j, 1.0), (L.CON + 10 + j, -1.0)):
            val, rad = eval_batch(H, i, c, k)
            misses[f"tau_row{c - L.CON}"] = int((sg * tau_n[:, j] + vb - u_lim[j] > val[:, 0] + rad[:, 0] + 1e-9).sum())
    # position / velocity rows (the limits that are finite)
    q_hi, q_lo, qd_lim = m.q_hi.numpy(), m.q_lo.numpy(), m.qd_lim.numpy()
    for j in range(7):
        for c, truth in (
            (17 + j, args[0][:, j] - q_hi[j]),
            (24 + j, q_lo[j] - args[0][:, j]),
            (31 + j, args[1][:, j] - qd_lim[j]),
            (38 + j, -qd_lim[j] - args[1][:, j]),
        ):
            if not np.isfinite(truth).all():
                continue
            val, rad = eval_batch(H, i, L.CON + c, k)
            misses[f"row{c}"] = int((truth > val[:, 0] + rad[:, 0] + 1e-9).sum())
    assert len(misses) >= 70  # every family of rows was checked
    assert sum(misses.values()) == 0, {a: b for a, b in misses.items() if b}


@pytest.mark.parametrize("dense", ["er", "box", ""])
def test_dense_slices_match_host_and_finite_differences(arm, rng, dense):
    """Device slices = host eval_batch, Jacobian = finite differences: both error layers and the radii
    path ("", the default; this also ran on the removed keyed layer)."""
    _, m, d = _setup(arm, n_t=6, dense=dense)
    assert_slices_match_host_and_fd(m, d, rng)


def test_dense_layer_is_tighter_than_radii_at_k0():
    """scenarios/default.toml's start at rest, V_M 0.015, the authors' k range: sup h_slip at k = 0
    (docs/error_factors.md: +1.58 radii, -0.02 box, -0.12 (e, r) at nmono 8)."""
    from waitr_warp.options import PlannerOptions
    from waitr_warp.planning.planner import Planner
    from waitr_warp.scenes.scenario import load_scenario

    w = load_scenario("scenarios/default.toml")
    w.planner = dataclasses.replace(w.planner, k_range=tuple(KA))
    z = np.zeros(7)
    sup = {}
    for mode in (False, "box", "er"):
        pl = Planner([w], PlannerOptions(V_M=0.015, nmono=8, error_layer=mode))
        R.reach_all(pl.m, pl.d, np.array(w.q_start, float), z, z)
        rows = np.arange(pl.d.n_t * L.NCON, dtype=np.int32)
        v, _ = R.ConstraintSlicer(pl.m, pl.d, rows)(z)
        sup[mode] = v[rows % L.NCON == 1].max()
    assert sup["box"] < sup[False] - 1.0, sup  # the layer itself
    assert sup["er"] < sup["box"] - 0.05, sup  # and the (e, r) factors
    assert sup["er"] < 0.0, sup


def test_dense_bad_settings_raise(arm):
    from waitr_warp.api import Engine
    from waitr_warp.errors import InputError
    from waitr_warp.planning.planner import Planner
    from waitr_warp.scenes.scenario import load_scenario

    m = R.model_with(arm, device="cpu", V_M=0.015)
    w = load_scenario("scenarios/default.toml")
    for make in (
        lambda: make_arena(2, 4, nmono=4, nmono_e=8),
        lambda: R.make_data(m, n_t=2, nmono=4, nmono_e=8),
        lambda: Planner([w], nmono_e=56),
        lambda: Engine(w, nmono_e=56),
    ):
        with pytest.raises(InputError, match="nmono_e.*removed.*error_layer='er'"):
            make()
    with pytest.raises(TypeError, match="unexpected keyword argument 'nmono_f'"):
        R.make_data(m, n_t=2, nmono=4, nmono_f=8)
    with pytest.raises(ValueError, match="off, er or box"):
        R.make_data(m, n_t=2, nmono=4, error_layer="yes")
    # (e, r) factors need eps_v = 2 K_r eps_p (ARMOUR eq. 10); other bounds must use "box"
    m.eps_v = 1.5 * m.eps_v
    d = R.make_data(m, n_t=2, nmono=4, error_layer="er")
    with pytest.raises(ValueError, match="eps_v = 2 K_r eps_p"):
        R.reach(m, d, np.array(LEVEL_TRAY_Q0))
    R.reach(m, R.make_data(m, n_t=2, nmono=4, error_layer="box"), np.array(LEVEL_TRAY_Q0))


@pytest.mark.parametrize("mode", ["er", "box"])
def test_dense_generators_are_the_point_derivatives_at_rest(arm, mode):
    """At rest (qd0 = qdd0 = 0) and k = 0 the desired trajectory is the point q0 on every interval, so
    G_i(0) of the nominal torques and the nominal object force must be their exact derivatives in the
    error factor x_i at e = 0 (central differences of the point dynamics): a sharp check of every
    first-order coefficient that sampled containment, with its slack, cannot give."""
    q0 = np.array(LEVEL_TRAY_Q0) + np.eye(7)[5] * 0.2
    iv, m, d = _setup(arm, n_t=4, dense=mode, start=(q0, np.zeros(7), np.zeros(7)))
    H = read_arena(d.arena)
    nom = arm.nominal
    eps_r = m.k_r * m.eps_p

    def point(x):
        e = x[:, :7] * m.eps_p
        ed = x[:, 7:] * m.eps_v if mode == "box" else x[:, 7:] * eps_r - m.k_r * e
        z = np.zeros_like(e)
        args = tracked_state(m, np.repeat(q0[None], len(x), 0), z, z, e, ed)
        tau, wr = passivity_rnea_batch(arm, nom.mass, nom.com, nom.inertia, *args)
        return np.concatenate([tau, wr[:, :3]], axis=1)  # (n, 10)

    h = 1e-4
    X = np.concatenate([h * np.eye(14), -h * np.eye(14)])
    P = point(X)
    D = (P[:14] - P[14:]) / (2 * h)  # (14 factors, 10 quantities)
    for t in range(d.n_t):
        G = np.concatenate([H.err_blocks(t, L.TAU + j) for j in range(7)] + [H.err_blocks(t, L.FB + 7)], axis=3)
        G0 = G[0, :, 0, :]  # (14, 10)
        scale = np.abs(D).max(axis=0) + 1e-12
        np.testing.assert_allclose(G0 / scale, D / scale, rtol=0, atol=2e-6)


def test_dense_batched_worlds_match_single_world(arm):
    """Two worlds in one arena (rows w * n_t + t): world 1, started elsewhere, slices as it does alone."""
    iv = intervals_from_percent(arm.nominal, 5.0, com_abs=0.002)
    m = R.model_with(arm, device="cpu", intervals=iv, V_M=0.015, k_range=KA)
    q0s = np.stack([START[0], START[0] + np.eye(7)[5] * 0.2])
    d2 = R.make_data(m, n_t=4, nmono=8, nworld=2, error_layer="er")
    R.reach_all(m, d2, q0s, np.tile(START[1], (2, 1)), np.tile(START[2], (2, 1)))
    d1 = R.make_data(m, n_t=4, nmono=8, error_layer="er")
    R.reach_all(m, d1, q0s[1], START[1], START[2])
    per = d1.n_t * L.NCON
    k = np.linspace(-0.8, 0.8, 7)
    v2, J2 = R.ConstraintSlicer(m, d2, np.arange(per, 2 * per, dtype=np.int32))(k)
    v1, J1 = R.ConstraintSlicer(m, d1, np.arange(per, dtype=np.int32))(k)
    np.testing.assert_array_equal(v2, v1)
    np.testing.assert_array_equal(J2, J1)
    assert np.abs(d2.con_sup.numpy()[: d1.n_t] - d2.con_sup.numpy()[d1.n_t :]).max() > 0  # the worlds differ
