"""PZ-RNEA, contact and torque constraints: point exactness against Pinocchio, containment of the
true torques / contact wrench / constraint values by sampling, gradients, devices."""

import numpy as np
import pinocchio as pin
import pytest
from conftest import DEVICES, assert_arenas_agree
from oracle.arena import arena_pz, upload_pzs
from oracle.pz import PZ
from oracle.reach import bernstein_coefficients

from waitr_warp.kernels import layout as L
from waitr_warp.model.dynamics import contact_constraints, passivity_rnea, passivity_rnea_batch
from waitr_warp.model.pinocchio_model import build_model, rnea_extended
from waitr_warp.model.uncertainty import intervals_from_percent, sample_params, vertex_params
from waitr_warp.reachability import reach as R
from waitr_warp.reachability.arena import Program, eval_batch, read_arena


def _point_state_rnea(m, q, qd, qd_a, qdd_a, device):
    """Run the PZ-RNEA on constant (generator-free) PZs of the given point state."""
    d = R.make_data(m, n_t=1, nmono=8)
    items = {}
    for j in range(7):
        items[(0, L.Q + j)] = PZ.const(q[j])
        items[(0, L.QD + j)] = PZ.const(qd[j])
        items[(0, L.QDA + j)] = PZ.const(qd_a[j])
        items[(0, L.QDDA + j)] = PZ.const(qdd_a[j])
    upload_pzs(d.arena, items)
    p = Program()
    for j in range(7):
        p.cos_sin(L.Q + j, L.COS + j, L.SIN + j, L.TD, L.TP, order=3)
    p.run(d.arena, 1, device=device)
    R.rnea(m, d)
    R.constraints(m, d)
    return read_arena(d.arena), d


@pytest.mark.parametrize("device", DEVICES)
def test_point_pz_reproduces_pinocchio_rnea(arm, device, rng):
    """No generators, point parameters: torques and contact wrench equal Pinocchio to 1e-9."""
    m = R.model_with(arm, device=device, intervals=intervals_from_percent(arm.nominal, 0.0))
    model = build_model(arm)
    data = model.createData()
    for _ in range(4):
        q, qd, qdd = rng.uniform(-2, 2, 7), rng.uniform(-1, 1, 7), rng.uniform(-2, 2, 7)
        H, _ = _point_state_rnea(m, q, qd, qd, qdd, device)
        tau_ref, w_ref = rnea_extended(model, data, q, qd, qdd)
        tau = np.array([arena_pz(H, 0, L.TAU + j).center for j in range(7)])
        np.testing.assert_allclose(tau, tau_ref, atol=1e-9)
        # point intervals: no mismatch at all
        assert max(abs(arena_pz(H, 0, L.TAU + 7 + j).center) + arena_pz(H, 0, L.TAU + 7 + j).rad for j in range(7)) < 1e-10
        w = np.array([p.center for p in arena_pz(H, 0, L.WOF)] + [p.center for p in arena_pz(H, 0, L.WON)])
        np.testing.assert_allclose(w, w_ref, atol=1e-9)
        assert max(arena_pz(H, 0, L.WOF)[c].rad for c in range(3)) < 1e-10  # only rounding guards
        # passivity form with qd_a != qd against the numpy point recursion
        qa, qdda = rng.uniform(-1, 1, 7), rng.uniform(-2, 2, 7)
        H, _ = _point_state_rnea(m, q, qd, qa, qdda, device)
        tau_p, w_p = passivity_rnea(arm, arm.nominal, q, qd, qa, qdda)
        np.testing.assert_allclose([arena_pz(H, 0, L.TAU + j).center for j in range(7)], tau_p, atol=1e-9)
        np.testing.assert_allclose([p.center for p in arena_pz(H, 0, L.WON)], w_p[3:], atol=1e-9)


def test_passivity_form_is_skew_symmetric(arm, rng):
    """The recursion's C(q, qd) (from tau(q, qd, e_i, 0) without gravity) makes M_dot - 2C skew,
    the property the robust controller's Lyapunov argument needs; with qd_a = qd it is Newton-Euler."""
    model = build_model(arm)
    data = model.createData()

    def M(q):
        Mq = pin.crba(model, data, np.concatenate([q, [0.0]]))[:7, :7]
        return np.triu(Mq) + np.triu(Mq, 1).T

    for _ in range(3):
        q, qd = rng.uniform(-2, 2, 7), rng.uniform(-1, 1, 7)
        C = np.stack([passivity_rnea(arm, arm.nominal, q, qd, e, np.zeros(7), gravity=0.0)[0] for e in np.eye(7)], axis=1)
        h = 1e-6
        S = (M(q + h * qd) - M(q - h * qd)) / (2 * h) - 2 * C
        assert np.abs(S + S.T).max() < 1e-6
        tau_ne = rnea_extended(model, data, q, qd, np.zeros(7))[0]
        g = rnea_extended(model, data, q, np.zeros(7), np.zeros(7))[0]
        np.testing.assert_allclose(C @ qd, tau_ne - g, atol=1e-9)


CONFIGS = [
    (np.array([0.0, 0.4, 0.0, 1.9, 0.0, 0.85, 0.0]), np.full(7, 0.08), np.full(7, 0.05)),
    (
        np.array([1.0, -0.6, 1.5, -1.7, 0.6, 1.2, -2.0]),
        np.array([0.4, -0.3, 0.5, 0.3, -0.6, 0.5, 0.8]),
        np.array([-0.8, 0.6, 0.4, -0.5, 0.9, -0.6, 0.7]),
    ),
]


def _desired_batch(q0, qd0, qdd0, kr, k, t, t_f):
    """Vectorised point desired trajectory (the Bernstein family), each (N, 7)."""
    from math import comb

    a, c = bernstein_coefficients(q0, qd0, qdd0, t_f)
    beta = a[None] + (kr * k)[:, :, None] * c[None, None, :]  # (N, 7, 6)
    s = (t / t_f)[:, None]

    def bern(b):
        n = b.shape[-1] - 1
        basis = np.stack([comb(n, i) * s**i * (1 - s) ** (n - i) for i in range(n + 1)], axis=-1)  # (N,1,n+1)
        return (b * basis).sum(-1)

    d1 = 5 * np.diff(beta, axis=-1) / t_f
    d2 = 4 * np.diff(d1, axis=-1) / t_f
    return bern(beta), bern(d1), bern(d2)


@pytest.mark.parametrize("config", range(len(CONFIGS)))
def test_sets_contain_true_torques_wrench_and_constraints(arm, config, rng, capsys):
    """>= 100,000 samples: random k, t in each interval, tracking errors within bounds, true
    parameters inside [Delta] (uniform and corners); the point passivity RNEA's nominal torques,
    torque mismatch tau(Delta) - tau(Delta_0), contact wrench and h_sep/h_slip/h_tip lie inside the
    sliced PZs, and the mismatch stays below ARMOUR's w_M."""
    q0, qd0, qdd0 = CONFIGS[config]
    iv = intervals_from_percent(arm.nominal, 5.0, com_abs=0.002)
    m = R.model_with(arm, device="cpu", intervals=iv, V_M=0.015)  # the authors' wider tracking bounds
    n_t, n = 40, 100_000
    d = R.make_data(m, n_t=n_t, nmono=12)
    R.reach_all(m, d, q0, qd0, qdd0)
    H = read_arena(d.arena)
    wm = d.wm.numpy()
    i = rng.integers(0, n_t, size=n)
    u = rng.uniform(0, 1, size=n)
    u[: n // 10] = rng.choice([0.0, 1.0], size=n // 10)
    t = (i + u) * m.t_f / n_t
    k = rng.uniform(-1, 1, size=(n, 7))
    k[: n // 4] = np.sign(k[: n // 4])
    ep, ev = rng.uniform(-1, 1, (n, 7)), rng.uniform(-1, 1, (n, 7))
    corner = rng.uniform(size=n) < 0.3
    ep[corner], ev[corner] = np.sign(ep[corner]), np.sign(ev[corner])
    ep, ev = ep * m.eps_p, ev * m.eps_v
    q_d, qd_d, qdd_d = _desired_batch(q0, qd0, qdd0, m.kr_np, k, t, m.t_f)
    args = (q_d + ep, qd_d + ev, qd_d + m.k_r * ep, qdd_d + m.k_r * ev)
    pool = [sample_params(iv, rng) for _ in range(200)] + [vertex_params(iv, rng) for _ in range(200)]
    pick = rng.integers(0, len(pool), size=n)
    mass = np.stack([p.mass for p in pool])[pick]
    com = np.stack([p.com for p in pool])[pick]
    inert = np.stack([p.inertia for p in pool])[pick]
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
    for slot, sl in ((L.WOF, slice(0, 3)), (L.WON, slice(3, 6))):
        val, rad = eval_batch(H, i, slot, k)
        misses[f"wrench{slot}"] = int((np.abs(wr[:, sl] - val) > rad + 1e-9).sum())
    for c in range(3):
        val, rad = eval_batch(H, i, L.CON + c, k)
        misses[f"h{c}"] = int((np.abs(hc[:, c] - val[:, 0]) > rad[:, 0] + 1e-9).sum())
    # tightness: PZ width at the sampled k over the sampled spread, per wrench component
    val, rad = eval_batch(H, i, L.WOF, k)
    spread = np.ptp(wr[:, :3] - val, axis=0)
    with capsys.disabled():
        print(
            f"\n[config {config}] {n} samples, misses {sum(misses.values())}; force width/spread:",
            np.round(2 * rad.mean(0) / spread, 2),
            "w_M max [N m]",
            np.round(wm.max(0), 2),
        )
    assert sum(misses.values()) == 0, {a: b for a, b in misses.items() if b}


@pytest.mark.parametrize("device", DEVICES)
def test_slice_gradients_match_finite_differences(arm, device, rng):
    m = R.model_with(arm, device=device)
    d = R.make_data(m, n_t=8, nmono=12)
    R.reach_all(m, d, *CONFIGS[1])
    rows = np.arange(8 * L.NCON, dtype=np.int32)
    sl = R.ConstraintSlicer(m, d, rows)
    for _ in range(5):
        k = rng.uniform(-0.9, 0.9, 7)
        v0, J = sl(k)
        h = 1e-6
        Jfd = np.stack([(sl(k + h * e)[0] - sl(k - h * e)[0]) / (2 * h) for e in np.eye(7)], axis=1)
        np.testing.assert_allclose(J, Jfd, rtol=1e-5, atol=1e-6 * (1 + np.abs(v0).max()))
        # slice values are the PZ sup at k: never below the polynomial part
        H = read_arena(d.arena)
        t, c = rows[3] // L.NCON, rows[3] % L.NCON
        assert abs(v0[3] - (arena_pz(H, t, L.CON + c).eval_poly(k) + arena_pz(H, t, L.CON + c).rad)) < 1e-9


@pytest.mark.parametrize("device", DEVICES)
def test_rnea_devices_agree(arm, device):
    out = []
    for dev in ("cpu", device):
        m = R.model_with(arm, device=dev)
        d = R.make_data(m, n_t=40, nmono=12)
        R.reach_all(m, d, *CONFIGS[0])
        out.append((read_arena(d.arena), d.con_sup.numpy()))
    (H0, s0), (H1, s1) = out
    assert_arenas_agree(H0, H1, slots=slice(L.TAU, None))  # ulp-level truncation flips tolerated
    np.testing.assert_allclose(s1, s0, rtol=1e-9, atol=1e-12)
    assert H0.flag_dict()["scratch_overflow"] == 0 and H0.flag_dict()["exponent_overflow"] == 0


def test_screening_drops_only_constraints_that_hold_everywhere(arm, rng):
    m = R.model_with(arm, device="cpu")
    d = R.make_data(m, n_t=40, nmono=12)
    R.reach_all(m, d, *CONFIGS[0])
    active = R.screen(d)
    allrows = np.arange(40 * L.NCON, dtype=np.int32)
    dropped = np.setdiff1d(allrows, active)
    assert 0 < len(dropped) < len(allrows)
    sl = R.ConstraintSlicer(m, d, dropped)
    for _ in range(50):
        k = rng.uniform(-1, 1, 7)
        corner = rng.uniform(size=7) < 0.5
        k[corner] = np.where(k[corner] >= 0, 1.0, -1.0)
        v, _ = sl(k)
        assert np.all(v <= 1e-12)
