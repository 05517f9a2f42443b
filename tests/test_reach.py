"""Trajectory PZs, PZ forward kinematics and link volumes: point exactness, agreement with the numpy
reference, and set containment by sampling against Pinocchio (layers 2-4 of the test plan)."""

import numpy as np
import pinocchio as pin
import pytest
from conftest import DEVICES, assert_arenas_agree
from oracle import reach as RR
from oracle.arena import arena_pz
from test_pz_algebra import assert_same

from waitr_warp.kernels import layout as L
from waitr_warp.model.pinocchio_model import build_model
from waitr_warp.reachability import reach as R
from waitr_warp.reachability.arena import eval_batch, read_arena


@pytest.mark.parametrize("device", DEVICES)
def test_point_pz_reproduces_pinocchio_fk(arm, device, rng):
    """No generators (k range 0, no tracking error, at rest): FK equals Pinocchio to 1e-9."""
    m = R.model_with(arm, k_range=0.0, V_M=0.0, device=device)
    d = R.make_data(m, n_t=3, nmono=8)
    model = build_model(arm)
    data = model.createData()
    for _ in range(5):
        q0 = rng.uniform(-2.0, 2.0, size=7)
        R.reach(m, d, q0)
        H = read_arena(d.arena)
        pin.forwardKinematics(model, data, np.concatenate([q0, [0.0]]))
        pin.updateFramePlacements(model, data)
        cid = model.getFrameId("contact")
        for f in range(L.NFRAME):
            M = data.oMi[f + 1] if f < 7 else data.oMf[cid]
            Rk = arena_pz(H, 1, L.R0 + f)
            pk = arena_pz(H, 1, L.P0 + f)
            np.testing.assert_allclose(np.vectorize(lambda p: p.center)(Rk), M.rotation, atol=1e-9)
            np.testing.assert_allclose(np.vectorize(lambda p: p.center)(pk), M.translation, atol=1e-9)
            assert max(p.rad for p in np.ravel(Rk)) < 1e-12 and max(p.rad for p in pk) < 1e-12
            assert all(p.n_terms() == 1 for p in np.ravel(Rk))


@pytest.mark.parametrize("device", DEVICES)
def test_kernels_match_numpy_reference(arm, device, rng):
    """Taylor order 1 keeps FK multilinear (<= 128 terms): with a budget of 256 nothing is cut and
    kernel and reference must agree term by term."""
    m = R.model_with(arm, taylor_order=1, device=device)
    d = R.make_data(m, n_t=3, nmono=256)
    q0, qd0, qdd0 = rng.uniform(-1, 1, 7), rng.uniform(-0.3, 0.3, 7), rng.uniform(-0.5, 0.5, 7)
    R.reach(m, d, q0, qd0, qdd0)
    H = read_arena(d.arena)
    assert H.flag_dict()["truncations"] == 0
    traj = RR.trajectory_pz(q0, qd0, qdd0, m.kr_np, m.t_f, 3, m.eps_p, m.eps_v, m.k_r, order=1)
    for t in range(3):
        for name, base in (("q", L.Q), ("qd", L.QD), ("qd_a", L.QDA), ("qdd_a", L.QDDA), ("cos", L.COS), ("sin", L.SIN)):
            for j in range(7):
                assert_same(arena_pz(H, t, base + j), traj[t][name][j], tol=1e-11)
        Rs, Ps = RR.fk_pz(arm.joint_R, arm.joint_p, traj[t]["cos"], traj[t]["sin"])
        for f in range(L.NFRAME):
            assert_same(arena_pz(H, t, L.R0 + f), Rs[f], tol=1e-10)
            assert_same(arena_pz(H, t, L.P0 + f), Ps[f], tol=1e-10)


def _sample(m, n_t, q0, qd0, qdd0, rng, n):
    """Random (interval, t, k, tracking errors) and the true q, qd, qd_a, qdd_a at those samples."""
    i = rng.integers(0, n_t, size=n)
    u = rng.uniform(0, 1, size=n)
    u[: n // 10] = rng.choice([0.0, 1.0], size=n // 10)  # interval end points
    t = (i + u) * m.t_f / n_t
    k = rng.uniform(-1, 1, size=(n, 7))
    k[: n // 4] = np.sign(k[: n // 4])
    ep = rng.uniform(-1, 1, size=(n, 7)) * m.eps_p
    ev = rng.uniform(-1, 1, size=(n, 7)) * m.eps_v
    ep[n // 2 : n // 2 + n // 8] = np.sign(ep[n // 2 : n // 2 + n // 8]) * m.eps_p
    ev[n // 2 : n // 2 + n // 8] = np.sign(ev[n // 2 : n // 2 + n // 8]) * m.eps_v
    q_d, qd_d, qdd_d = _desired_states(q0, qd0, qdd0, m.kr_np, k, t, m.t_f)
    for s in range(0, n, n // 500):  # the vectorised truth is the reference's, sample by sample
        for got, want in zip((q_d[s], qd_d[s], qdd_d[s]), RR.desired_state(q0, qd0, qdd0, m.kr_np, k[s], t[s], m.t_f)):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    true = {"q": q_d + ep, "qd": qd_d + ev, "qd_a": qd_d + m.k_r * ep, "qdd_a": qdd_d + m.k_r * ev}
    return i, k, true


def _desired_states(q0, qd0, qdd0, kr, k, t, t_f):
    """RR.desired_state at n samples at once (k (n, 7), t (n,)): (q_d, qd_d, qdd_d), each (n, 7); the
    same Bernstein form (RR.bernstein_coefficients), vectorised (the per-sample loop cost ~10 s per
    100,000 samples); _sample checks it against RR.desired_state on 500 of them."""
    from math import comb

    a, c = RR.bernstein_coefficients(q0, qd0, qdd0, t_f)
    beta = a[None] + (np.asarray(kr) * k)[:, :, None] * c[None, None, :]  # (n, 7, 6)
    s = np.asarray(t, float) / t_f

    def bern(coefs):
        deg = coefs.shape[-1] - 1
        basis = np.stack([comb(deg, i) * s**i * (1 - s) ** (deg - i) for i in range(deg + 1)], axis=1)  # (n, deg + 1)
        return np.einsum("njd,nd->nj", coefs, basis)

    d1 = 5 * np.diff(beta, axis=2) / t_f
    d2 = 4 * np.diff(d1, axis=2) / t_f
    return bern(beta), bern(d1), bern(d2)


def _inside(H, i, slot, k, truth, slack=1e-12):
    val, rad = eval_batch(H, i, slot, k)
    miss = np.abs(truth.reshape(val.shape) - val) > rad + slack
    return int(miss.sum())


CONFIGS = [
    # (q0, qd0, qdd0): a level-tray pose moving, and a fast wrist-heavy state
    (np.array([0.0, 0.5, 0.0, 1.5, 0.0, 1.0, 0.0]), np.full(7, 0.1), np.full(7, 0.05)),
    (
        np.array([1.2, -0.8, 2.0, -1.9, 0.7, 1.4, -2.5]),
        np.array([0.5, -0.4, 0.6, 0.3, -0.9, 0.8, 1.0]),
        np.array([-1.0, 0.8, 0.5, -0.6, 1.2, -0.7, 0.9]),
    ),
]


# Over 20 s per configuration (~20-30 s on 2 cores): a soundness claim by sampling, 100,000 samples
# each (the stated bound), checked against Pinocchio FK per sample and against the host evaluation of
# every sliced slot (eval_batch, ~60 calls over 100,000 samples: most of the time); the two
# configurations run on separate xdist workers.
@pytest.mark.parametrize("config", range(len(CONFIGS)))
def test_reachable_sets_contain_sampled_truth(arm, config, rng, capsys):
    """>= 100,000 samples per configuration: q, qd, qd_a, qdd_a, cos q, sin q, every frame's rotation
    and origin (Pinocchio FK) and every volume's points lie inside the sliced PZ bounds."""
    q0, qd0, qdd0 = CONFIGS[config]
    n_t, n = 40, 100_000
    m = R.model_with(arm, device="cpu", V_M=0.015)  # the authors' (wider) tracking bounds: a harder test
    d = R.make_data(m, n_t=n_t, nmono=16)
    R.reach(m, d, q0, qd0, qdd0)
    H = read_arena(d.arena)
    assert H.flag_dict()["exponent_overflow"] == 0 and H.flag_dict()["scratch_overflow"] == 0
    i, k, true = _sample(m, n_t, q0, qd0, qdd0, rng, n)
    misses = {}
    for name, base in (("q", L.Q), ("qd", L.QD), ("qd_a", L.QDA), ("qdd_a", L.QDDA)):
        misses[name] = sum(_inside(H, i, base + j, k, true[name][:, j]) for j in range(7))
    misses["cos"] = sum(_inside(H, i, L.COS + j, k, np.cos(true["q"][:, j])) for j in range(7))
    misses["sin"] = sum(_inside(H, i, L.SIN + j, k, np.sin(true["q"][:, j])) for j in range(7))
    model = build_model(arm)
    data = model.createData()
    cid = model.getFrameId("contact")
    Rt = np.empty((n, 8, 3, 3))
    pt = np.empty((n, 8, 3))
    qq = np.zeros(8)
    for s in range(n):
        qq[:7] = true["q"][s]
        pin.forwardKinematics(model, data, qq)
        for f in range(7):
            Rt[s, f] = data.oMi[f + 1].rotation
            pt[s, f] = data.oMi[f + 1].translation
        Mc = data.oMi[7] * model.frames[cid].placement
        Rt[s, 7], pt[s, 7] = Mc.rotation, Mc.translation
    width = []
    for f in range(8):
        misses[f"R{f}"] = _inside(H, i, L.R0 + f, k, Rt[:, f].reshape(n, 9))
        misses[f"p{f}"] = _inside(H, i, L.P0 + f, k, pt[:, f])
        width.append(
            np.mean(
                [[arena_pz(H, t, L.P0 + f)[c].sup() - arena_pz(H, t, L.P0 + f)[c].inf() for c in range(3)] for t in range(n_t)]
            )
        )
    # volumes: capsule segment points and tray points inside c(k) + G lam + box (ball handled exactly)
    gen, box = d.vol_gen.numpy(), d.vol_box.numpy()
    lam = rng.uniform(-1, 1, size=(n, 3))
    lam[: n // 4] = np.sign(lam[: n // 4])
    for v in range(L.NVOL):
        f = int(m.vol_frame.numpy()[v])
        mid, g = m.vol_mid.numpy()[v], m.vol_gen.numpy()[v]
        x = pt[:, f] + np.einsum("nij,nj->ni", Rt[:, f], mid + lam @ g.T)
        c, _ = eval_batch(H, i, L.VOLC + v, k)
        resid = x - c - np.einsum("nij,nj->ni", gen[i, v], lam)
        misses[f"vol{v}"] = int((np.abs(resid) > box[i, v] + 1e-12).sum())
    total = sum(misses.values())
    with capsys.disabled():
        print(f"\n[config {config}] {n} samples, misses {total}; mean position width per frame [m]:", np.round(width, 4))
    assert total == 0, {k_: v for k_, v in misses.items() if v}


@pytest.mark.parametrize("device", DEVICES)
def test_128_intervals_and_devices_agree(arm, device):
    """128 intervals run, and the device gives the same sets as the CPU (where CUDA exists)."""
    q0, qd0, qdd0 = CONFIGS[1]
    out = []
    for dev in ("cpu", device):
        m = R.model_with(arm, device=dev)
        d = R.make_data(m, n_t=128, nmono=16)
        R.reach(m, d, q0, qd0, qdd0)
        out.append((read_arena(d.arena), d.vol_box.numpy()))
    (H0, b0), (H1, b1) = out
    assert H0.flag_dict()["scratch_overflow"] == 0
    same = assert_arenas_agree(H0, H1)  # keys, coefficients, radii; ulp-level truncation flips tolerated
    print(f"\n[{device}] slots with identical terms: {100 * same:.2f} %")
    np.testing.assert_allclose(b1, b0, rtol=1e-9, atol=1e-12)
    # later intervals end at rest: the last interval's velocity PZ is small around 0
    v = arena_pz(H0, 127, L.QD + 6)
    assert abs(v.center) < 0.2
