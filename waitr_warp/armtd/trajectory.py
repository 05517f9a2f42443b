"""ARMTD's trajectory family on the host (eq. 11): point evaluation and joint-limit constraints with
analytic extrema (numpy; the PZ form is ``kernels/armtd.py``).

A plan is k^a = ca + dka * x (x in [-1, 1]^n_q): constant acceleration over [0, t_p), then constant
deceleration to rest at t_f. Arrays are per joint, shape (n_q,); times in s.
"""

from __future__ import annotations

import numpy as np


def state(q0, qd0, ka, t, t_p: float, t_f: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, qd, qdd) at time t in [0, t_f] (t may be an array of shape (n,): results (n, n_q)); at rest
    for t >= t_f."""
    q0, qd0, ka = (np.asarray(a, float) for a in (q0, qd0, ka))
    t = np.asarray(t, float)
    tt = np.clip(t, 0.0, t_f)[..., None]
    t_b = t_f - t_p
    q_p = q0 + qd0 * t_p + 0.5 * ka * t_p**2
    v_p = qd0 + ka * t_p
    tau = np.clip(tt - t_p, 0.0, t_b)
    first = tt <= t_p
    q = np.where(first, q0 + qd0 * tt + 0.5 * ka * tt**2, q_p + v_p * (tau - 0.5 * tau**2 / t_b))
    qd = np.where(first, qd0 + ka * tt, v_p * (1.0 - tau / t_b))
    qdd = np.where(first, ka + 0 * tt, np.where(tt < t_f, -v_p / t_b + 0 * tt, 0 * tt))
    if t.ndim == 0:
        return q[0] if q.ndim > 1 else q, qd[0] if qd.ndim > 1 else qd, qdd[0] if qdd.ndim > 1 else qdd
    return q, qd, qdd


def final_affine(q0, qd0, ca, dka, t_p: float, t_f: float) -> tuple[np.ndarray, np.ndarray]:
    """q(t_f; x) = f0 + f1 * x (affine in x): returns (f0, f1)."""
    t_b = t_f - t_p
    c = 0.5 * t_p**2 + 0.5 * t_p * t_b
    f0 = np.asarray(q0, float) + np.asarray(qd0, float) * (t_p + 0.5 * t_b) + np.asarray(ca, float) * c
    return f0, np.asarray(dka, float) * c


class LimitRows:
    """Joint position and speed limits over the whole plan, exactly (the trajectory is known in closed
    form, so its extrema are: ARMTD Sec. IV-B's analytic extrema).

    Speed: |qd| peaks at t_p (it is affine on [0, t_p] and decays to 0 after), so |v_p(x)| <= qd_lim
    with v_p = qd0 + k^a t_p (|qd0| <= qd_lim is the current state). Position: on [0, t_p] q is
    quadratic in t (extrema at 0, t_p or the stationary point t* = -qd0 / k^a when inside); on
    [t_p, t_f] it is monotone (the velocity keeps its sign while braking), so its extreme is q(t_f).
    Rows per joint with finite limits: max_[0,t_p] q - q_hi, q(t_f) - q_hi, q_lo - min_[0,t_p] q,
    q_lo - q(t_f); per joint: v_p - qd_lim, -qd_lim - v_p. Each row <= 0 holds iff the limit holds.
    ``__call__(x)`` returns (values (n,), jacobian (n, n_q)), the face ``waitr_warp.planning.nlp.NLP`` expects.
    """

    def __init__(self, q0, qd0, ca, dka, q_lo, q_hi, qd_lim, t_p: float, t_f: float):
        self.q0, self.qd0, self.ca, self.dka = (np.asarray(a, float) for a in (q0, qd0, ca, dka))
        self.q_lo, self.q_hi, self.qd_lim = (np.asarray(a, float) for a in (q_lo, q_hi, qd_lim))
        self.t_p, self.t_f = float(t_p), float(t_f)
        self.lim = np.flatnonzero(np.isfinite(self.q_lo) & np.isfinite(self.q_hi))
        nq = self.q0.shape[0]
        self.names = (
            [f"q_hi_plan_{j + 1}" for j in self.lim]
            + [f"q_hi_final_{j + 1}" for j in self.lim]
            + [f"q_lo_plan_{j + 1}" for j in self.lim]
            + [f"q_lo_final_{j + 1}" for j in self.lim]
            + [f"qd_hi_{j + 1}" for j in range(nq)]
            + [f"qd_lo_{j + 1}" for j in range(nq)]
        )
        self.n = len(self.names)
        # the affine rows' parts (final position, speed at t_p) and the Jacobian's constant rows
        self._f0, self._f1 = final_affine(self.q0, self.qd0, self.ca, self.dka, self.t_p, self.t_f)
        self._gvp = self.dka * self.t_p
        L, nl = self.lim, len(self.lim)
        self._jac0 = np.zeros((self.n, nq))
        for r, (g, sign) in ((1, (self._f1, 1.0)), (3, (self._f1, -1.0))):
            self._jac0[r * nl + np.arange(nl), L] = sign * g[L]
        self._jac0[4 * nl + np.arange(nq), np.arange(nq)] = self._gvp
        self._jac0[4 * nl + nq + np.arange(nq), np.arange(nq)] = -self._gvp
        self._rhi, self._rlo = np.arange(nl), 2 * nl + np.arange(nl)

    def _plan_extrema(self, x):
        """(max, d max/dx, min, d min/dx) of q over [0, t_p], per joint."""
        q0, v0, tp, dk = self.q0, self.qd0, self.t_p, self.dka
        a = self.ca + dk * x
        cands = [(q0, np.zeros_like(q0)), (q0 + v0 * tp + 0.5 * a * tp**2, 0.5 * dk * tp**2)]
        with np.errstate(divide="ignore", invalid="ignore"):
            ts = np.where(a != 0.0, -v0 / a, -1.0)
            inside = (ts > 0.0) & (ts < tp)
            qs = np.where(inside, q0 - v0**2 / (2.0 * np.where(a != 0, a, 1.0)), q0)
            gs = np.where(inside, dk * v0**2 / (2.0 * np.where(a != 0, a, 1.0) ** 2), 0.0)
        cands.append((qs, gs))
        vals = np.stack([c[0] for c in cands])
        grads = np.stack([c[1] for c in cands])
        imax, imin = vals.argmax(0), vals.argmin(0)
        cols = np.arange(q0.shape[0])
        return vals[imax, cols], grads[imax, cols], vals[imin, cols], grads[imin, cols]

    def __call__(self, x):
        x = np.asarray(x, float)
        hi, ghi, lo, glo = self._plan_extrema(x)
        qf = self._f0 + self._f1 * x
        vp = self.qd0 + (self.ca + self.dka * x) * self.t_p
        L = self.lim
        vals = np.concatenate(
            [
                hi[L] - self.q_hi[L],
                qf[L] - self.q_hi[L],
                self.q_lo[L] - lo[L],
                self.q_lo[L] - qf[L],
                vp - self.qd_lim,
                -self.qd_lim - vp,
            ]
        )
        jac = self._jac0.copy()
        jac[self._rhi, L] = ghi[L]
        jac[self._rlo, L] = -glo[L]
        return vals, jac
