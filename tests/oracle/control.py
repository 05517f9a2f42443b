"""The numpy oracle of the robust passivity controller (WAITR Lemma 5 / ARMOUR Sec. VII), for tests only.

The production controller is :class:`waitr_warp.tracking.control.BatchController` (Warp kernels,
:func:`waitr_warp.kernels.robust.robust_law`); this module computes the same law independently in numpy
(the passivity-RNEA forward pass, body Jacobians, torque and energy regressors, the interval box range of
linear functionals over [Delta]) so that tests compare the two. Its derivation is in the docstring of
:mod:`waitr_warp.tracking.control`. Also the mass-matrix eigenvalue bounds (sampled with Pinocchio) the
tests use for sigma_m, sigma_M.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from waitr_warp.model.robot import ExtendedArm, InertialParams
from waitr_warp.model.spatial import inertia_six
from waitr_warp.model.uncertainty import InertialIntervals
from waitr_warp.scenes.scenario import ControllerSettings

N_THETA = 16  # [m, h (3), I_c six (6), P six (6)]
_SEL = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])  # trace selector on six-vectors
_Z = np.array([0.0, 0.0, 1.0])


def theta_of(params: InertialParams) -> np.ndarray:
    """(n_b, 16) linear parameter coordinates [m, m c, six(I_c), m six(c c^T)] of point parameters."""
    m, c = np.asarray(params.mass, float), np.asarray(params.com, float)
    six = np.stack([inertia_six(i) for i in params.inertia])
    cc = np.stack([c[:, 0] ** 2, c[:, 1] ** 2, c[:, 2] ** 2, c[:, 0] * c[:, 1], c[:, 0] * c[:, 2], c[:, 1] * c[:, 2]], 1)
    return np.concatenate([m[:, None], m[:, None] * c, six, m[:, None] * cc], 1)


def _cx(a, b):
    """Cross product of (..., 3) arrays (np.cross is slow on tiny arrays)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        -1,
    )


def _c3(a, b):
    """Cross product of two (3,) vectors."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _skew(v):
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return S


def _L(x):
    """(..., 3) -> (..., 3, 6): I x = L(x) six(I)."""
    L = np.zeros(x.shape[:-1] + (3, 6))
    L[..., 0, 0], L[..., 0, 3], L[..., 0, 4] = x[..., 0], x[..., 1], x[..., 2]
    L[..., 1, 1], L[..., 1, 3], L[..., 1, 5] = x[..., 1], x[..., 0], x[..., 2]
    L[..., 2, 2], L[..., 2, 4], L[..., 2, 5] = x[..., 2], x[..., 0], x[..., 1]
    return L


def _quad(w):
    """(..., 3) -> (..., 6): w^T I w = quad(w) . six(I)."""
    return np.stack(
        [
            w[..., 0] ** 2,
            w[..., 1] ** 2,
            w[..., 2] ** 2,
            2 * w[..., 0] * w[..., 1],
            2 * w[..., 0] * w[..., 2],
            2 * w[..., 1] * w[..., 2],
        ],
        -1,
    )


# --------------------------------------------------------------------------------------------------
# Kinematics, regressors


@dataclass
class Kinematics:
    """Per-body quantities of one state (body frames; n_b = n_q + 1 bodies, the last is the object).

    Attributes:
        a, w, wa, wd: (n_b, 3) origin acceleration (gravity as an upward base acceleration), angular
            velocity (from qd), its qd_a counterpart, and the passivity angular acceleration.
        Jv, Jw: (n_b, n_q, 3) linear (at the body origin) and angular body Jacobians, body frame.
    """

    a: np.ndarray
    w: np.ndarray
    wa: np.ndarray
    wd: np.ndarray
    Jv: np.ndarray
    Jw: np.ndarray


def kinematics(arm: ExtendedArm, q, qd, qd_a, qdd_a, gravity: float | None = None) -> Kinematics:
    """Forward pass of the passivity RNEA (WAITR Alg. 1) and the body Jacobians at one state."""
    n = arm.n_q
    g = arm.robot.gravity if gravity is None else gravity
    q, qd, qd_a, qdd_a = (np.asarray(x, float) for x in (q, qd, qd_a, qdd_a))
    a, w, wa, wd = np.array([0.0, 0.0, g]), np.zeros(3), np.zeros(3), np.zeros(3)
    Rw, pw = np.eye(3), np.zeros(3)
    A, W, WA, WD, RW, PW = [], [], [], [], [], []
    for f in range(n + 1):
        if f < n:
            c, s = math.cos(q[f]), math.sin(q[f])
            R = arm.joint_R[f] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        else:
            R = arm.joint_R[f]
        p = arm.joint_p[f]
        a = R.T @ (a + _c3(wd, p) + _c3(w, _c3(wa, p)))
        wa_prev = R.T @ wa
        if f < n:
            w = R.T @ w + qd[f] * _Z
            wa = wa_prev + qd_a[f] * _Z
            wd = R.T @ wd + qd[f] * np.array([wa_prev[1], -wa_prev[0], 0.0]) + qdd_a[f] * _Z
        else:
            w, wa, wd = R.T @ w, wa_prev, R.T @ wd
        pw = pw + Rw @ p
        Rw = Rw @ R
        A.append(a), W.append(w), WA.append(wa), WD.append(wd), RW.append(Rw), PW.append(pw)
    RW, PW = np.stack(RW), np.stack(PW)
    zj, pj = RW[:n, :, 2], PW[:n]  # joint axes and origins (world)
    lin = _cx(np.broadcast_to(zj[None], (n + 1, n, 3)), PW[:, None, :] - pj[None, :, :])  # (n_b, n_q, 3)
    mask = (np.arange(n)[None, :] <= np.arange(n + 1)[:, None])[..., None]
    Jv = np.einsum("bki,bjk->bji", RW, lin) * mask
    Jw = np.einsum("bki,jk->bji", RW, zj) * mask
    return Kinematics(np.stack(A), np.stack(W), np.stack(WA), np.stack(WD), Jv, Jw)


def torque_regressor(kin: Kinematics) -> np.ndarray:
    """(n_q, n_b, 16) Y with tau_j - armature_j qdd_a,j = sum_b Y[j, b] . theta_b (passivity RNEA)."""
    a, w, wa, wd = kin.a, kin.w, kin.wa, kin.wd
    nb = a.shape[0]
    Fc = np.zeros((nb, 3, N_THETA))
    Nc = np.zeros((nb, 3, N_THETA))
    Fc[:, :, 0] = a
    Fc[:, :, 1:4] = _skew(wd) + _skew(w) @ _skew(wa)
    Nc[:, :, 1:4] = -_skew(a)
    LI = _L(wd) + _skew(wa) @ _L(w)
    Nc[:, :, 4:10] = LI
    Nc[:, :, 10:16] = wd[:, :, None] * _SEL[None, None, :] - LI
    return np.einsum("bjk,bkp->jbp", kin.Jv, Fc) + np.einsum("bjk,bkp->jbp", kin.Jw, Nc)


def energy_regressor(kin: Kinematics, r) -> np.ndarray:
    """(n_b, 16) E with r^T M_rigid(q; Delta) r = sum_b E[b] . theta_b (armature excluded)."""
    r = np.asarray(r, float)
    v = np.einsum("bji,j->bi", kin.Jv, r)  # (n_b, 3) body-origin velocity, body frame
    om = np.einsum("bji,j->bi", kin.Jw, r)
    qd = _quad(om)
    E = np.zeros((v.shape[0], N_THETA))
    E[:, 0] = np.einsum("bi,bi->b", v, v)
    E[:, 1:4] = 2.0 * _cx(v, om)
    E[:, 4:10] = qd
    E[:, 10:16] = np.einsum("bi,bi->b", om, om)[:, None] * _SEL - qd
    return E


def mass_matrix(arm: ExtendedArm, params: InertialParams, q) -> np.ndarray:
    """(n_q, n_q) M(q; params) of the extended arm (object rigid) incl. armature, from the regressor."""
    n = arm.n_q
    kin = kinematics(arm, q, np.zeros(n), np.zeros(n), np.zeros(n))
    th = theta_of(params)
    M = np.diag(arm.armature)
    for b in range(n + 1):  # sum_b m Jv^T Jv + h-terms + Jw^T I_o Jw
        m, h, Ic, P = th[b, 0], th[b, 1:4], th[b, 4:10], th[b, 10:16]
        Jv, Jw = kin.Jv[b].T, kin.Jw[b].T  # (3, n)
        Io = _six_mat(Ic) + P[:3].sum() * np.eye(3) - _six_mat(P)
        X = _skew(h) @ Jw  # h x (w) ... 2 h.(v x w) = 2 v . (w x h) = -2 v . (h x w)
        M = M + m * Jv.T @ Jv - (Jv.T @ X + X.T @ Jv) + Jw.T @ Io @ Jw
    return 0.5 * (M + M.T)


def _six_mat(s):
    return np.array([[s[0], s[3], s[4]], [s[3], s[1], s[5]], [s[4], s[5], s[2]]])


# --------------------------------------------------------------------------------------------------
# Interval enclosure of linear functionals over [Delta]


class BoxBound:
    """Range of y . theta = sum_b y_b . theta_b over the parameter box [Delta] (see module docstring).

    Exact when the COM intervals are points; a sound enclosure otherwise.
    """

    def __init__(self, iv: InertialIntervals):
        self.m_lo, self.m_hi = np.asarray(iv.mass_lo, float), np.asarray(iv.mass_hi, float)
        if np.any(self.m_lo <= 0):
            raise ValueError("mass intervals must be positive")
        clo, chi = np.asarray(iv.com_lo, float), np.asarray(iv.com_hi, float)
        self.c_lo, self.c_hi = clo, chi
        # intervals of c_i^2 and c_i c_k (exact for each single entry)
        sq_lo = np.where((clo <= 0) & (chi >= 0), 0.0, np.minimum(clo**2, chi**2))
        sq_hi = np.maximum(clo**2, chi**2)
        pl, ph = [sq_lo[:, 0], sq_lo[:, 1], sq_lo[:, 2]], [sq_hi[:, 0], sq_hi[:, 1], sq_hi[:, 2]]
        for i, k in ((0, 1), (0, 2), (1, 2)):
            cand = np.stack([clo[:, i] * clo[:, k], clo[:, i] * chi[:, k], chi[:, i] * clo[:, k], chi[:, i] * chi[:, k]])
            pl.append(cand.min(0))
            ph.append(cand.max(0))
        self.p_lo, self.p_hi = np.stack(pl, 1), np.stack(ph, 1)  # (n_b, 6)
        self.i_lo, self.i_hi = np.asarray(iv.inertia_lo, float), np.asarray(iv.inertia_hi, float)

    def range(self, y) -> tuple[np.ndarray, np.ndarray]:
        """y: (..., n_b, 16) -> (lo, hi) of sum_b y_b . theta_b over the box, each of shape (...)."""
        y = np.asarray(y, float)
        ym, yh, yi, yp = y[..., 0], y[..., 1:4], y[..., 4:10], y[..., 10:16]

        def lin(coef, lo, hi):  # range of coef . x, x in [lo, hi] (entrywise), summed over the last axis
            a, b = coef * lo, coef * hi
            return np.minimum(a, b).sum(-1), np.maximum(a, b).sum(-1)

        hl, hh = lin(yh, self.c_lo, self.c_hi)
        pl, ph = lin(yp, self.p_lo, self.p_hi)
        g_lo, g_hi = ym + hl + pl, ym + hh + ph
        mg_lo = np.where(g_lo < 0, g_lo * self.m_hi, g_lo * self.m_lo)  # m > 0
        mg_hi = np.where(g_hi > 0, g_hi * self.m_hi, g_hi * self.m_lo)
        il, ih = lin(yi, self.i_lo, self.i_hi)
        return (mg_lo + il).sum(-1), (mg_hi + ih).sum(-1)


class RobustController:
    """u = tau(q, qd, qd_a, qdd_a; Delta_0) + v (WAITR Lemma 5 / ARMOUR Sec. VII).

    Args:
        arm: the extended arm (object rigid on the tray). intervals: [Delta] (its ``nominal`` is
            Delta_0 unless ``nominal`` is given). settings: alpha, V_M, K_r (sigma's only enter the
            input bound and the error bounds).
        robust: False drops v (the nominal passivity controller; for tests that must fail).
        nominal: override Delta_0 (e.g. a deliberately wrong model); [Delta] is still ``intervals``.
    Shapes: q, qd, q_d, qd_d, qdd_d (n_q,); :meth:`step` returns u (n_q,) [N m] and an info dict.
    """

    def __init__(
        self,
        arm: ExtendedArm,
        intervals: InertialIntervals,
        settings: ControllerSettings,
        robust: bool = True,
        nominal: InertialParams | None = None,
    ):
        self.arm, self.intervals, self.settings, self.robust = arm, intervals, settings, robust
        self.n = arm.n_q
        self.armature = arm.armature
        self.theta0 = theta_of(intervals.nominal if nominal is None else nominal)
        self.box = BoxBound(intervals)

    def step(self, q, qd, q_d, qd_d, qdd_d):
        """One control step. info keys: e, e_dot, r, qd_a, qdd_a (n_q,); tau0 (n_q,) nominal torque;
        w_M (n_q,) per-joint mismatch bound; V_nominal, V_sup [J] (1/2 r^T M r at Delta_0 and its sup
        over [Delta]); h; lam; v (n_q,); v_norm; kin (Kinematics) and E (energy regressor at r), for V
        at other parameters (:meth:`lyapunov`)."""
        s = self.settings
        q, qd = np.asarray(q, float), np.asarray(qd, float)
        e, e_dot = np.asarray(q_d, float) - q, np.asarray(qd_d, float) - qd
        qd_a = np.asarray(qd_d, float) + s.K_r * e
        qdd_a = np.asarray(qdd_d, float) + s.K_r * e_dot
        r = qd_a - qd
        kin = kinematics(self.arm, q, qd, qd_a, qdd_a)
        Y = torque_regressor(kin)
        tau_arm = self.armature * qdd_a
        tau0 = np.einsum("jbp,bp->j", Y, self.theta0) + tau_arm
        lo, hi = self.box.range(Y)
        lo, hi = lo + tau_arm, hi + tau_arm
        w_M = np.maximum(hi - tau0, tau0 - lo)
        E = energy_regressor(kin, r)
        rar = float(self.armature @ (r * r))
        V_nom = 0.5 * (float(np.sum(E * self.theta0)) + rar)
        V_sup = 0.5 * (float(self.box.range(E)[1]) + rar)
        h = s.V_M - V_sup
        nr = float(np.linalg.norm(r))
        wn = float(np.linalg.norm(w_M))
        if self.robust and nr > 1e-12:
            lam = max(0.0, wn - s.alpha * h / nr)
            v = lam * r / nr
        else:
            lam, v = 0.0, np.zeros(self.n)
        info = dict(
            e=e,
            e_dot=e_dot,
            r=r,
            qd_a=qd_a,
            qdd_a=qdd_a,
            tau0=tau0,
            w_M=w_M,
            V_nominal=V_nom,
            V_sup=V_sup,
            h=h,
            lam=lam,
            v=v,
            v_norm=float(np.linalg.norm(v)),
            kin=kin,
            E=E,
        )
        return tau0 + v, info

    def __call__(self, q, qd, q_d, qd_d, qdd_d) -> np.ndarray:
        """u only (the ``run_tracking`` controller signature)."""
        return self.step(q, qd, q_d, qd_d, qdd_d)[0]

    def lyapunov(self, info, params) -> float:
        """V = 1/2 r^T M(q; params) r at the state of ``info`` (e.g. the true parameters);
        ``params``: InertialParams or its (n_b, 16) :func:`theta_of`."""
        r = info["r"]
        E = info["E"] if "E" in info else energy_regressor(info["kin"], r)
        th = params if isinstance(params, np.ndarray) else theta_of(params)
        return 0.5 * (float(np.sum(E * th)) + float(self.armature @ (r * r)))


# --------------------------------------------------------------------------------------------------
# Mass-matrix eigenvalue bounds


def sigma_m_lower_bound(arm: ExtendedArm) -> float:
    """A sound sigma_m: min_j armature_j [kg m^2].

    M(q; Delta) = diag(armature) + M_rigid(q; Delta) with M_rigid = sum_b J_b^T M_b J_b positive
    semi-definite for every physical Delta (m > 0, I_c PSD), so lambda_min(M) >= min(armature) for all q.
    """
    return float(np.min(arm.armature))


def mass_matrix_bounds(
    arm: ExtendedArm, intervals: InertialIntervals, n_samples: int = 500, seed: int = 0
) -> tuple[float, float]:
    """Sampled (min lambda_min, max lambda_max) of M(q; Delta) [kg m^2] (object rigid, armature in).

    q uniform within the joint limits (continuous joints in [-pi, pi]), Delta from
    ``uncertainty.sample_params`` (half the samples) or ``vertex_params`` (the other half); M from
    Pinocchio's CRBA on ``build_model(arm, Delta)`` (independent of this module's regressor). A sample
    estimate, not a proof: sigma_m = min(armature) is a sound lower bound, since the rigid part of M
    is positive semi-definite for physical inertias.
    """
    import pinocchio as pin

    from waitr_warp.model.pinocchio_model import build_model
    from waitr_warp.model.uncertainty import sample_params, vertex_params

    rng = np.random.default_rng(seed)
    n = arm.n_q
    lo = np.where(np.isfinite(arm.lower), arm.lower, -np.pi)
    hi = np.where(np.isfinite(arm.upper), arm.upper, np.pi)
    lmin, lmax = np.inf, -np.inf
    n_models = max(1, n_samples // 25)
    for i in range(n_models):
        p = (sample_params if i % 2 == 0 else vertex_params)(intervals, rng)
        model = build_model(arm, p, extended=True)
        data = model.createData()
        for _ in range(max(1, n_samples // n_models)):
            qq = np.zeros(model.nq)
            qq[:n] = rng.uniform(lo, hi)
            M = pin.crba(model, data, qq)
            M = np.triu(M) + np.triu(M, 1).T
            ev = np.linalg.eigvalsh(M[:n, :n])
            lmin, lmax = min(lmin, ev[0]), max(lmax, ev[-1])
    return float(lmin), float(lmax)


def settings_with_mass_bounds(
    settings: ControllerSettings,
    arm: ExtendedArm,
    intervals: InertialIntervals,
    n_samples: int = 500,
    seed: int = 0,
    margin: float = 0.02,
) -> ControllerSettings:
    """``settings`` with sigma_m, sigma_M replaced by :func:`mass_matrix_bounds`' sampled extremes,
    each widened by the relative ``margin`` (sigma_m (1 - margin), sigma_M (1 + margin))."""
    lmin, lmax = mass_matrix_bounds(arm, intervals, n_samples, seed)
    return dataclasses.replace(settings, sigma_m=lmin * (1 - margin), sigma_M=lmax * (1 + margin))
