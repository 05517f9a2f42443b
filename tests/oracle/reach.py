"""Reference (numpy, reference PZ) trajectory PZs, PZ forward kinematics and link volumes.

The same algorithms as the Warp kernels (``waitr_warp.kernels.trajectory`` / ``fk``), written
plainly on :class:`oracle.pz.PZ`: used to test the kernels op by op and as the
baseline of the benchmarks.
"""

from __future__ import annotations

import numpy as np

from . import pz as R
from .pz import PZ


def bern_range(b, s0: float, s1: float):
    """Enclosure of a Bernstein polynomial (coefficients b, degree len(b)-1) on [s0, s1] ⊂ [0, 1]."""
    c = np.array(b, float)
    deg = len(c) - 1
    for r in range(1, deg + 1):
        for i in range(0, deg - r + 1):
            c[i] = (1 - s0) * c[i] + s0 * c[i + 1]
    if s0 < 1.0:
        tau = (s1 - s0) / (1 - s0)
        for r in range(1, deg + 1):
            for i in range(deg, r - 1, -1):
                c[i] = (1 - tau) * c[i - 1] + tau * c[i]
    pad = 1e-14 * (np.abs(c).max() + 1.0)
    return c.min() - pad, c.max() + pad


def bernstein_coefficients(q0, qd0, qdd0, t_f):
    """(n_q, 6) Bernstein coefficients of A_j(s) (the k-free part) and (6,) of C(s)."""
    q0, qd0, qdd0 = (np.asarray(x, float) for x in (q0, qd0, qdd0))
    a = np.stack([q0, q0 + t_f * qd0 / 5, q0 + 2 * t_f * qd0 / 5 + t_f**2 * qdd0 / 20, q0, q0, q0], axis=1)
    return a, np.array([0.0, 0, 0, 1, 1, 1])


def _diff(b, scale):
    deg = len(b) - 1
    return scale * deg * np.diff(b)


def desired_state(q0, qd0, qdd0, k_scale, k, t, t_f):
    """Point desired trajectory q_d, qd_d, qdd_d at time t [s] for parameter k (each (n_q,))."""
    from math import comb

    a, c = bernstein_coefficients(q0, qd0, qdd0, t_f)
    beta = a + np.outer(np.asarray(k_scale) * np.asarray(k), c)
    s = t / t_f

    def bern(coefs, s):
        n = coefs.shape[-1] - 1
        basis = np.array([comb(n, i) * s**i * (1 - s) ** (n - i) for i in range(n + 1)])
        return coefs @ basis

    d1 = 5 * np.diff(beta, axis=1) / t_f
    d2 = 4 * np.diff(d1, axis=1) / t_f
    return bern(beta, s), bern(d1, s), bern(d2, s)


def trajectory_pz(q0, qd0, qdd0, k_scale, t_f, n_t, eps_p, eps_v, K_r, order=3, nmono=None):
    """Per interval: dict of lists q, qd, qd_a, qdd_a, cos, sin (n_q scalar PZs each)."""
    a, c = bernstein_coefficients(q0, qd0, qdd0, t_f)
    n_q = a.shape[0]
    out = []
    for i in range(n_t):
        s0, s1 = i / n_t, (i + 1) / n_t
        d = {k: [] for k in ("q", "qd", "qd_a", "qdd_a", "cos", "sin")}
        for j in range(n_q):
            da, dc = _diff(a[j], 1 / t_f), _diff(c, 1 / t_f)
            dda, ddc = _diff(da, 1 / t_f), _diff(dc, 1 / t_f)

            def affine(pa, pc, extra):
                la, ha = bern_range(pa, s0, s1)
                lc, hc = bern_range(pc, s0, s1)
                return PZ.factor(
                    j, k_scale[j] * 0.5 * (lc + hc), 0.5 * (la + ha), 0.5 * (ha - la) + k_scale[j] * 0.5 * (hc - lc) + extra
                )

            d["q"].append(affine(a[j], c, eps_p))
            d["qd"].append(affine(da, dc, eps_v))
            d["qd_a"].append(affine(da, dc, K_r * eps_p))
            d["qdd_a"].append(affine(dda, ddc, K_r * eps_v))
            cz, sz = R.cos_sin(d["q"][j], order)
            d["cos"].append(cz)
            d["sin"].append(sz)
        out.append(d)
    return out


def _const_mat(M):
    return np.array([[PZ.const(float(x)) for x in row] for row in M], dtype=object)


def rz(c: PZ, s: PZ):
    z, o = PZ.const(0.0), PZ.const(1.0)
    return np.array([[c, -s, z], [s, c, z], [z, z, o]], dtype=object)


def fk_pz(joint_R, joint_p, cos, sin, nmono=None):
    """World rotations (8, 3, 3) and origins (8, 3) of the link frames and the contact frame."""
    n_q = len(cos)
    Rs, Ps = [], []
    for f in range(n_q):
        if f == 0:
            Aprev = _const_mat(joint_R[0])
            p = R.const_vec(joint_p[0])
        else:
            Aprev = R.matmul(Rs[-1], joint_R[f], nmono)
            p = Ps[-1] + R.matvec(Rs[-1], joint_p[f], nmono)
        Rs.append(R.matmul(Aprev, rz(cos[f], sin[f]), nmono))
        Ps.append(p)
    Rs.append(R.matmul(Rs[-1], joint_R[n_q], nmono))
    Ps.append(Ps[n_q - 1] + R.matvec(Rs[n_q - 1], joint_p[n_q], nmono))
    return np.array(Rs, dtype=object), np.array(Ps, dtype=object)
