"""Tightness of the reachable sets: PZ bounds and slices against sampled true values.

:func:`tightness`: the trajectory and FK PZs over the whole parameter box and at fixed k against
Pinocchio FK of sampled (k, t, tracking error); :func:`wrench_tightness`: the contact-wrench PZ slices
against the point passivity RNEA at sampled tracking errors and true parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
import warp as wp

from waitr_warp.bench.registry import LEVEL_TRAY_Q0, BenchConfig, BenchContext
from waitr_warp.bench.timing import resolve_device
from waitr_warp.options import K_RANGE, PLANNER, REACH_NMONO, error_layer_alias


def _bern_basis(s: np.ndarray, deg: int) -> np.ndarray:
    """(N, deg + 1) Bernstein basis at s (N,)."""
    i = np.arange(deg + 1)
    binom = np.array([math.comb(deg, int(k)) for k in i], float)
    return binom * s[:, None] ** i * (1.0 - s[:, None]) ** (deg - i)


def desired_q_qd(q0, qd0, qdd0, k_scale, k: np.ndarray, t: np.ndarray, t_f: float):
    """Desired q_d, qd_d (N, n_q) at times t (N,) [s] for parameters k (N, n_q): vectorized."""
    from waitr_warp.planning.plan import bernstein_coefficients

    a, c = bernstein_coefficients(q0, qd0, qdd0, t_f)
    s = np.clip(t / t_f, 0.0, 1.0)
    b5, b4 = _bern_basis(s, 5), _bern_basis(s, 4)
    da, dc = 5.0 * np.diff(a, axis=1) / t_f, 5.0 * np.diff(c) / t_f
    q = b5 @ a.T + (b5 @ c)[:, None] * np.asarray(k_scale) * k
    qd = b4 @ da.T + (b4 @ dc)[:, None] * np.asarray(k_scale) * k
    return q, qd


def desired_q_qd_qdd(q0, qd0, qdd0, k_scale, k: np.ndarray, t: np.ndarray, t_f: float):
    """Desired q_d, qd_d, qdd_d (N, n_q) at times t (N,) [s] for parameters k (N, n_q)."""
    from waitr_warp.planning.plan import bernstein_coefficients

    a, c = bernstein_coefficients(q0, qd0, qdd0, t_f)
    s = np.clip(t / t_f, 0.0, 1.0)
    b5, b4, b3 = _bern_basis(s, 5), _bern_basis(s, 4), _bern_basis(s, 3)
    da, dc = 5.0 * np.diff(a, axis=1) / t_f, 5.0 * np.diff(c) / t_f
    dda, ddc = 4.0 * np.diff(da, axis=1) / t_f, 4.0 * np.diff(dc) / t_f
    kk = np.asarray(k_scale) * k
    return (b5 @ a.T + (b5 @ c)[:, None] * kk, b4 @ da.T + (b4 @ dc)[:, None] * kk, b3 @ dda.T + (b3 @ ddc)[:, None] * kk)


def _extreme_uniform(rng, shape, p_edge: float = 0.5) -> np.ndarray:
    """Uniform in [-1, 1] with probability 1 - p_edge, else +-1 (the extremes matter for ranges)."""
    u = rng.uniform(-1.0, 1.0, shape)
    edge = rng.random(shape) < p_edge
    return np.where(edge, np.sign(u), u)


def _pz_bounds(H, slot: int):
    """(inf, sup, centre terms) of an arena slot over the whole box: (n_t, w) each."""
    n_t = H.cnt.shape[0]
    w = int(H.wid[0, slot])
    key = H.key[:, slot, :].astype(np.int64)
    coef = H.coef[:, slot, :, :w]
    valid = np.arange(key.shape[1])[None, :] < H.cnt[:, slot][:, None]
    nonc = valid & (key != 0)
    even = (key & 0x1111111) == 0
    g = np.where(nonc[:, :, None], coef, 0.0)
    ev = even[:, :, None]
    hi = np.where(ev, np.maximum(g, 0.0), np.abs(g)).sum(axis=1)
    lo = np.where(ev, np.minimum(g, 0.0), -np.abs(g)).sum(axis=1)
    c0 = np.where((valid & (key == 0))[:, :, None], coef, 0.0).sum(axis=1)
    r = H.rad[:, slot, :w]
    assert hi.shape == (n_t, w)
    return c0 + lo - r, c0 + hi + r


def _pz_slice(H, slot: int, k: np.ndarray):
    """Polynomial part at k (n_k, 7) and radius of a slot: (n_t, n_k, w), (n_t, w)."""
    from waitr_warp.reachability.arena import key_exponents

    w = int(H.wid[0, slot])
    key = H.key[:, slot, :].astype(np.int64)  # (n_t, M)
    coef = H.coef[:, slot, :, :w]  # (n_t, M, w)
    valid = np.arange(key.shape[1])[None, :] < H.cnt[:, slot][:, None]
    alpha = key_exponents(key, k.shape[1])  # (n_t, M, 7)
    mono = np.prod(k[None, :, None, :] ** alpha[:, None, :, :], axis=3)  # (n_t, n_k, M)
    mono = np.where(valid[:, None, :], mono, 0.0)
    return np.einsum("tkm,tmw->tkw", mono, coef), H.rad[:, slot, :w]


@dataclass
class TightnessRow:
    """Tightness of one quantity (a joint's q or qd, or a frame's world origin).

    box_ratio: (PZ width over the whole box) / (sampled range), mean / min over intervals (and
    x, y, z); slice_ratio: (PZ slice width 2 r at fixed k) / (sampled spread over t and tracking
    error at that k), mean / min over k samples and intervals. Ratios >= 1 are consistent with
    soundness; ``outside`` counts samples outside the PZ bounds or slices (must be 0).
    pz_width / sampled_width: mean widths [rad, rad/s or m].
    """

    quantity: str
    pz_width: float
    sampled_width: float
    box_ratio_mean: float
    box_ratio_min: float
    slice_ratio_mean: float
    slice_ratio_min: float
    outside: int


def _ratio_stats(pz_w: np.ndarray, samp_w: np.ndarray, floor: float):
    ok = samp_w > floor
    if not np.any(ok):
        return math.nan, math.nan
    r = pz_w[ok] / samp_w[ok]
    return float(r.mean()), float(r.min())


def tightness(
    device: str = "cpu",
    n_t: int = 40,
    nmono: int = REACH_NMONO,
    n_box: int = 1024,
    n_k: int = 8,
    n_slice: int = 64,
    seed: int = 0,
    q0=LEVEL_TRAY_Q0,
    qd0=(0.1,) * 7,
    qdd0=(0.05,) * 7,
    ctx: Optional[BenchContext] = None,
) -> list:
    """Compare the PZs of one reach computation with sampled true values (Pinocchio FK).

    Per interval: ``n_box`` samples of (k in [-1, 1]^7, t in the interval, position/velocity
    tracking errors within eps_p / eps_v) for the box ratio, and ``n_k`` fixed k with ``n_slice``
    samples of (t, errors) each for the slice ratio. Frames: link frames 1..7 and the contact frame.
    """
    import pinocchio as pin

    from waitr_warp.kernels import layout as L
    from waitr_warp.model.pinocchio_model import build_model
    from waitr_warp.reachability import reach
    from waitr_warp.reachability.arena import read_arena

    device = resolve_device(device)
    cfg = BenchConfig(device=device, q0=tuple(q0), qd0=tuple(qd0), qdd0=tuple(qdd0))
    ctx = ctx if ctx is not None and ctx.device == device else BenchContext(cfg, device)
    m, arm = ctx.model, ctx.arm
    d = reach.make_data(m, n_t, nmono)
    reach.reach(m, d, q0, qd0, qdd0)
    wp.synchronize_device(device)
    H = read_arena(d.arena)
    n_q = m.n_q
    k_scale = m.kr_np
    edges = reach.interval_times(m, d)

    model = build_model(arm, extended=False)
    data = model.createData()
    jids = [model.getJointId(j.name) for j in arm.robot.joints]
    fid_contact = model.getFrameId("contact")

    def frame_origins(q: np.ndarray) -> np.ndarray:  # (N, n_q) -> (N, 8, 3)
        out = np.empty((q.shape[0], n_q + 1, 3))
        for i, qi in enumerate(q):
            pin.forwardKinematics(model, data, qi)
            for f, jid in enumerate(jids):
                out[i, f] = data.oMi[jid].translation
            out[i, n_q] = pin.updateFramePlacement(model, data, fid_contact).translation
        return out

    rng = np.random.default_rng(seed)
    q0a, qd0a, qdd0a = (np.asarray(x, float) for x in (q0, qd0, qdd0))

    def sample(t_idx: np.ndarray, k: np.ndarray):
        t0, t1 = edges[t_idx, 0], edges[t_idx, 1]
        u = np.clip(rng.uniform(-0.1, 1.1, len(t_idx)), 0.0, 1.0)  # endpoints with some mass
        t = t0 + u * (t1 - t0)
        qdes, qddes = desired_q_qd(q0a, qd0a, qdd0a, k_scale, k, t, m.t_f)
        q = qdes + m.eps_p * _extreme_uniform(rng, qdes.shape)
        qd = qddes + m.eps_v * _extreme_uniform(rng, qdes.shape)
        return q, qd

    # box samples: (n_t, n_box)
    tb = np.repeat(np.arange(n_t), n_box)
    kb = _extreme_uniform(rng, (len(tb), n_q))
    qb, qdb = sample(tb, kb)
    pb = frame_origins(qb)
    qb, qdb, pb = qb.reshape(n_t, n_box, n_q), qdb.reshape(n_t, n_box, n_q), pb.reshape(n_t, n_box, n_q + 1, 3)

    # slice samples: (n_t, n_k, n_slice) at n_k fixed k (the first two are corners)
    ks = _extreme_uniform(rng, (n_k, n_q))
    ks[0], ks[1 % n_k] = 1.0, -1.0
    ts = np.repeat(np.arange(n_t), n_k * n_slice)
    kk = np.tile(np.repeat(ks, n_slice, axis=0), (n_t, 1))
    qs, qds = sample(ts, kk)
    ps = frame_origins(qs)
    qs, qds = qs.reshape(n_t, n_k, n_slice, n_q), qds.reshape(n_t, n_k, n_slice, n_q)
    ps = ps.reshape(n_t, n_k, n_slice, n_q + 1, 3)

    def row(name: str, slot: int, vb: np.ndarray, vs: np.ndarray, floor: float) -> TightnessRow:
        # vb: (n_t, n_box, w) samples over the box; vs: (n_t, n_k, n_slice, w) at fixed k
        lo, hi = _pz_bounds(H, slot)
        pz_w = hi - lo
        samp_w = vb.max(axis=1) - vb.min(axis=1)
        tol = 1e-12 * (1.0 + np.abs(vb).max())
        out_box = int(np.sum((vb < lo[:, None, :] - tol) | (vb > hi[:, None, :] + tol)))
        val, rad = _pz_slice(H, slot, ks)  # (n_t, n_k, w), (n_t, w)
        sl_lo = val - rad[:, None, :]
        sl_hi = val + rad[:, None, :]
        out_sl = int(np.sum((vs < sl_lo[:, :, None, :] - tol) | (vs > sl_hi[:, :, None, :] + tol)))
        spread = vs.max(axis=2) - vs.min(axis=2)  # (n_t, n_k, w)
        bm, bmin = _ratio_stats(pz_w, samp_w, floor)
        sm, smin = _ratio_stats(np.broadcast_to(2 * rad[:, None, :], spread.shape), spread, floor)
        ok = samp_w > floor
        return TightnessRow(
            name,
            float(pz_w[ok].mean()) if ok.any() else float(pz_w.mean()),
            float(samp_w[ok].mean()) if ok.any() else float(samp_w.mean()),
            bm,
            bmin,
            sm,
            smin,
            out_box + out_sl,
        )

    rows = []
    for j in range(n_q):
        rows.append(row(f"q{j + 1} [rad]", int(L.Q) + j, qb[:, :, j : j + 1], qs[:, :, :, j : j + 1], 1e-12))
    for j in range(n_q):
        rows.append(row(f"qd{j + 1} [rad/s]", int(L.QD) + j, qdb[:, :, j : j + 1], qds[:, :, :, j : j + 1], 1e-12))
    frames = [arm.robot.joints[j].child for j in range(n_q)] + ["contact"]
    for f in range(n_q + 1):
        # components whose sampled range is below 1 um (e.g. the first frame's) are left out of ratios
        rows.append(row(f"p {frames[f]} [m]", int(L.P0) + f, pb[:, :, f, :], ps[:, :, :, f, :], 1e-6))
    return rows


# ------------------------------------------------------------------------------------------------
# contact-wrench tightness: PZ slice width at fixed k over the sampled spread (tracking errors sampled)


def tracked_state(m, q_d, qd_d, qdd_d, e, e_dot):
    """Actual (q, qd) and the passivity references (qd_a, qdd_a) for tracking errors e, e_dot
    (the controller's convention, waitr_warp.tracking.control: e = q_d - q, qd_a = qd_d + K_r e)."""
    return q_d - e, qd_d - e_dot, qd_d + m.k_r * e, qdd_d + m.k_r * e_dot


WRENCH_NAMES = ("f_x", "f_y", "f_z", "n_x", "n_y", "n_z")


def wrench_tightness(
    V_M: float = 0.001,
    k_range=K_RANGE,
    n_t: int = 40,
    nmono: int = PLANNER.nmono,
    n_k: int = 8,
    n_slice: int = 64,
    seed: int = 0,
    q0=LEVEL_TRAY_Q0,
    qd0=(0.1,) * 7,
    qdd0=(0.05,) * 7,
    device: str = "cpu",
    arm=None,
    error_layer: bool | str = PLANNER.error_layer,
    sample: str | None = None,
    dense_err: bool | str | None = None,
) -> dict:
    """Contact-wrench PZ slices against the point passivity RNEA, per component.

    For ``n_k`` fixed k (two corners) and every interval, ``n_slice`` samples of (t in the interval,
    tracking errors e, e_dot within eps_p / eps_v, half of them at corners, true parameters inside
    [Delta]): ratio = (slice width 2 r at (interval, k)) / (sampled spread there), mean over
    (interval, k). ``sample`` "box": e, e_dot in their box; "er": e and r = e_dot + K_r e in theirs
    (the controller's guarantee, a subset); default "er" with error_layer "er" (``dense_err``: its deprecated
    alias), else "box". Returns {"ratio": {name: mean}, "ratio_min": {...}, "outside": samples outside}.
    """
    from waitr_warp.model.dynamics import passivity_rnea_batch
    from waitr_warp.model.robot import ExtendedArm, load_robot
    from waitr_warp.model.uncertainty import sample_params, vertex_params
    from waitr_warp.reachability import reach
    from waitr_warp.reachability.arena import eval_batch, read_arena

    error_layer = error_layer_alias(error_layer, dense_err, "wrench_tightness")
    arm = arm or ExtendedArm(load_robot())
    m = reach.model_with(arm, k_range=k_range, V_M=V_M, device=resolve_device(device))
    d = reach.make_data(m, n_t, nmono, error_layer=error_layer)
    reach.reach_all(m, d, q0, qd0, qdd0)
    H = read_arena(d.arena)
    rng = np.random.default_rng(seed)
    n_q = m.n_q
    ks = _extreme_uniform(rng, (n_k, n_q))
    ks[0], ks[1 % n_k] = 1.0, -1.0
    ti = np.repeat(np.arange(n_t), n_k * n_slice)
    ki = np.tile(np.repeat(np.arange(n_k), n_slice), n_t)
    k = ks[ki]
    edges = reach.interval_times(m, d)
    u = np.clip(rng.uniform(-0.1, 1.1, len(ti)), 0.0, 1.0)
    t = edges[ti, 0] + u * (edges[ti, 1] - edges[ti, 0])
    q_d, qd_d, qdd_d = desired_q_qd_qdd(q0, qd0, qdd0, m.kr_np, k, t, m.t_f)
    sample = sample or ("er" if reach.dense_mode(error_layer) == "er" else "box")
    e = m.eps_p * _extreme_uniform(rng, q_d.shape)
    if sample == "er":
        ed = m.k_r * m.eps_p * _extreme_uniform(rng, q_d.shape) - m.k_r * e  # r - K_r e, |r| <= K_r eps_p
    elif sample == "box":
        ed = m.eps_v * _extreme_uniform(rng, q_d.shape)
    else:
        raise ValueError(f"sample must be box or er, got {sample!r}")
    iv = m.intervals
    pool = [sample_params(iv, rng) for _ in range(50)] + [vertex_params(iv, rng) for _ in range(50)]
    pick = rng.integers(0, len(pool), size=len(ti))
    mass = np.stack([p.mass for p in pool])[pick]
    com = np.stack([p.com for p in pool])[pick]
    inert = np.stack([p.inertia for p in pool])[pick]
    _, wr = passivity_rnea_batch(arm, mass, com, inert, *tracked_state(m, q_d, qd_d, qdd_d, e, ed))
    vf, rf = eval_batch(H, ti, reach.L.WOF, k)
    vn, rn = eval_batch(H, ti, reach.L.WON, k)
    val, rad = np.concatenate([vf, vn], 1), np.concatenate([rf, rn], 1)
    outside = int((np.abs(wr - val) > rad + 1e-9).sum())
    g = ti * n_k + ki
    ng = n_t * n_k
    hi = np.full((ng, 6), -np.inf)
    lo = np.full((ng, 6), np.inf)
    np.maximum.at(hi, g, wr)
    np.minimum.at(lo, g, wr)
    width = np.zeros((ng, 6))
    width[g] = 2.0 * rad
    r = width / np.maximum(hi - lo, 1e-12)
    return {
        "ratio": {n: float(r[:, c].mean()) for c, n in enumerate(WRENCH_NAMES)},
        "ratio_min": {n: float(r[:, c].min()) for c, n in enumerate(WRENCH_NAMES)},
        "width": {n: float(width[:, c].mean()) for c, n in enumerate(WRENCH_NAMES)},
        "spread": {n: float((hi - lo)[:, c].mean()) for c, n in enumerate(WRENCH_NAMES)},
        "outside": outside,
        "eps_p": m.eps_p,
        "eps_v": m.eps_v,
        "flags": d.flags(),
    }
