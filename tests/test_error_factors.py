"""Tracking errors as PZ factors (``make_data(..., nmono_e > 0)``, issue 10 part 2): containment
with e, e_dot sampled at the corners of their box in the controller's convention (e = q_d - q,
e_dot = qd_d - qd, qd_a = qd_d + K_r e, qdd_a = qdd_d + K_r e_dot), the device slice agrees with the
host's error-aware ``eval_batch``, and its subgradient with finite differences."""

import math

import numpy as np

from conftest import assert_slices_match_host_and_fd, sample_error_points

from waitr_warp.reachability import reach as R
from waitr_warp.reachability.arena import eval_batch, read_arena
from waitr_warp.bench import LEVEL_TRAY_Q0, desired_batch3, tracked_state
from waitr_warp.model.dynamics import contact_constraints, passivity_rnea_batch
from waitr_warp.kernels import layout as L
from waitr_warp.model.uncertainty import intervals_from_percent, sample_params, vertex_params

KA = np.array([math.pi / 32, math.pi / 32, math.pi / 72, math.pi / 72, math.pi / 72, math.pi / 32, math.pi / 72])
START = (np.array(LEVEL_TRAY_Q0), np.full(7, 0.1), np.full(7, 0.05))


def _setup(arm, n_t=10, nmono=8, nmono_e=28):
    iv = intervals_from_percent(arm.nominal, 5.0, com_abs=0.002)
    m = R.model_with(arm, device="cpu", intervals=iv, V_M=0.015, k_range=KA)
    d = R.make_data(m, n_t=n_t, nmono=nmono, nmono_e=nmono_e)
    R.reach_all(m, d, *START)
    return iv, m, d


def test_factor_sets_contain_true_values_at_error_corners(arm, rng):
    iv, m, d = _setup(arm)
    n_t, n = d.n_t, 20_000
    H = read_arena(d.arena)
    assert H.flag_dict()["scratch_overflow"] == 0
    assert ((H.key[:, L.WOF, :] >> 28) & 15).max() > 0  # the wrench does carry error terms
    wm = d.wm.numpy()
    i, t, k, x = sample_error_points(m, rng, n, n_t)
    e, ed = x[:, :7] * m.eps_p, x[:, 7:] * m.eps_v
    q_d, qd_d, qdd_d = desired_batch3(*START, m.kr_np, k, t, m.t_f)
    args = tracked_state(m, q_d, qd_d, qdd_d, e, ed)
    pool = [sample_params(iv, rng) for _ in range(50)] + [vertex_params(iv, rng) for _ in range(50)]
    pick = rng.integers(0, len(pool), size=n)
    mass, com, inert = (np.stack([getattr(p, a) for p in pool])[pick] for a in ("mass", "com", "inertia"))
    nom = arm.nominal
    tau_i, wr = passivity_rnea_batch(arm, mass, com, inert, *args)
    tau_n, _ = passivity_rnea_batch(arm, nom.mass, nom.com, nom.inertia, *args)
    hc = contact_constraints(wr, arm.obj.mu, arm.obj.contact_radius)
    misses = {}
    for j in range(7):
        for name, base, truth in (("tau_nom", L.TAU, tau_n), ("tau_mismatch", L.TAU + 7, tau_i - tau_n)):
            val, rad = eval_batch(H, i, base + j, k)
            misses[f"{name}{j}"] = int((np.abs(truth[:, j] - val[:, 0]) > rad[:, 0] + 1e-9).sum())
        misses[f"wM{j}"] = int((np.abs(tau_i[:, j] - tau_n[:, j]) > wm[i, j] + 1e-9).sum())
        val, rad = eval_batch(H, i, L.Q + j, k)
        misses[f"q{j}"] = int((np.abs(args[0][:, j] - val[:, 0]) > rad[:, 0] + 1e-12).sum())
    for slot, sl in ((L.WOF, slice(0, 3)), (L.WON, slice(3, 6))):
        val, rad = eval_batch(H, i, slot, k)
        misses[f"wrench{slot}"] = int((np.abs(wr[:, sl] - val) > rad + 1e-9).sum())
    for c in range(3):
        val, rad = eval_batch(H, i, L.CON + c, k)
        misses[f"h{c}"] = int((np.abs(hc[:, c] - val[:, 0]) > rad[:, 0] + 1e-9).sum())
    assert sum(misses.values()) == 0, {a: b for a, b in misses.items() if b}


def test_factor_slices_match_host_and_finite_differences(arm, rng):
    _, m, d = _setup(arm, n_t=6)
    assert_slices_match_host_and_fd(m, d, rng)
