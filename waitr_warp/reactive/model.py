"""NoT constants (Model) and the per-step dynamics terms (Data) of the arm, tray and object.

Frames and conventions (paper Sec. II-III): the task point is the object's centre of mass, its twist
xd = (v, w) (6,) and acceleration xdd (6,) are expressed in the world (= robot base) axes ("spatial"
in the paper; Pinocchio's LOCAL_WORLD_ALIGNED). The controller's model of the object is the nominal
one: at rest on the tray, its frame = the tray's contact frame lifted by the COM height.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from waitr_warp.model.pinocchio_model import build_model
from waitr_warp.model.robot import DATA, ExtendedArm, load_arm

IIWA = DATA / "kuka_iiwa7.toml"
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class Gains:
    """Task and posture gains of eq. (11) and (16) (paper Table I).

    Attributes:
        kp: (6,) position [1/s^2] and orientation [1/s^2] stiffness of eq. (11).
        kd: (6,) damping [1/s]; Table I: 2 sqrt(kp).
        kp_posture [1/s^2], kd_posture [1/s]: link-4 COM height task, eq. (16); kd = sqrt(kp).
    """

    kp: tuple = (35.0, 35.0, 35.0, 380.0, 380.0, 380.0)
    kd: tuple = tuple(2.0 * np.sqrt([35.0, 35.0, 35.0, 380.0, 380.0, 380.0]))
    kp_posture: float = 5.0
    kd_posture: float = float(np.sqrt(5.0))


@dataclass(frozen=True)
class Weights:
    """Diagonal weights of the QP cost (7): ||xd||_W1 + ||xdd - xdd_c||_W2 + ||F||_W3 + ||Lambda||_W4 + ||s||_W5.

    Table I values, except where Table I cannot be applied as printed (and the joint-limit slacks,
    see below): W4 is printed as 2e4 I_6 but
    Lambda has k n_c = 16 entries, and 2e4 on each Lambda [N] biases xdd_z downwards (it pays to shrink
    the normal force), so ``lam`` = 1; with the printed unit weight on the 3 n_c grasp slacks the QP
    would put the whole object wrench into that slack (Lambda -> 0 costs less than any tracking error)
    and the friction constraint would never act, so ``grasp_slack`` = 1e5 (chosen on test motion 2:
    1e4 let the untilted run slip 36 mm, 1e6 made OSQP need ~10x more iterations).

    Attributes:
        xd (W1), xdd (W2), force (W3): (6,) each.
        lam: W4 on each of the 16 pyramid coefficients [1/N^2].
        lam_slack, q_slack, qd_slack, dyn_slack, grasp_slack: the W5 blocks (Table I order: Lambda 4 n_c
            x 5e4, q n x 200, qd n x 100, F 6 x 100, grasp 3 n_c x 1 as printed). q_slack and qd_slack
            are 1e6, not Table I's 200 / 100: at those a 0.5 rad/s velocity overrun costs 25, less
            than a 1 m/s^2 tracking error (100), so the QP bought tracking with limit breaches; at
            1e6 the slack only keeps the QP feasible.
        null_acc: weight on the self-motion acceleration a_null [1/(rad/s^2)^2] (not in the paper;
            see waitr_warp.reactive.qp).
        tau_slack: W5 on the joint torque slack [1/(N m)^2] of the paper-literal QP
            (waitr_warp.reactive.qp.PaperQP; the project's QP has hard torque rows): 1e6 like the other
            limit slacks; :data:`TABLE_I_WEIGHTS` has Table I's.
    """

    xd: tuple = (1.0,) * 6
    xdd: tuple = (100.0, 100.0, 325.0, 250.0, 250.0, 250.0)
    force: tuple = (0.025,) * 6
    lam: float = 1.0
    lam_slack: float = 5e4
    q_slack: float = 1e6
    qd_slack: float = 1e6
    dyn_slack: float = 100.0
    grasp_slack: float = 1e5
    null_acc: float = 1e-2
    tau_slack: float = 1e6


#: Table I's weights where they differ from :class:`Weights`, read onto the paper-literal QP's slacks:
#: W4 = 2e4 on each of the 16 pyramid coefficients (printed as 2e4 I_6), W5's two n-blocks (200, 100) on
#: the torque and the joint-velocity slacks (the order of Sec. III's list: torque, then velocity)
TABLE_I_WEIGHTS = Weights(lam=2e4, tau_slack=200.0, qd_slack=100.0)


def grasp_matrix(points: np.ndarray) -> np.ndarray:
    """Grasp matrix G (6, 3 n_c) mapping contact forces (body frame) to the object wrench about its COM.

    Args:
        points: (n_c, 3) contact points relative to the COM, in the object frame [m].
    """
    n_c = points.shape[0]
    G = np.zeros((6, 3 * n_c))
    for i, p in enumerate(points):
        G[:3, 3 * i : 3 * i + 3] = np.eye(3)
        G[3:, 3 * i : 3 * i + 3] = pin.skew(p)
    return G


def pyramid(mu: float, n_c: int, k: int = 4) -> np.ndarray:
    """Friction pyramid generators F_hat (3 n_c, k n_c): unit edges (mu cos a, mu sin a, 1) / sqrt(1 + mu^2).

    The pyramid is inscribed in Coulomb's cone (exact along the object's x and y axes, mu / sqrt(2)
    along the diagonals for k = 4): any F_c = F_hat Lambda with Lambda >= 0 lies inside the cone.
    """
    a = 2 * np.pi * np.arange(k) / k
    edges = np.stack([mu * np.cos(a), mu * np.sin(a), np.ones(k)]) / np.sqrt(1 + mu * mu)
    F = np.zeros((3 * n_c, k * n_c))
    for i in range(n_c):
        F[3 * i : 3 * i + 3, k * i : k * i + k] = edges
    return F


@dataclass
class NotModel:
    """Constants of the NoT controller for one arm + tray + object.

    Attributes:
        arm: the extended arm (robot, tray, object specs).
        pin_model: Pinocchio model of arm + tray (object excluded: eq. 5 adds it in task space).
        frame_task: frame id of the object COM (task point); frame_posture: link-4 COM (posture task).
        posture_link: index of the link whose COM height the posture task holds (3 = link 4).
        n: joint count. mass_o [kg], inertia_o (3, 3) [kg m^2] about the COM in the object frame.
        points: (n_c, 3) contact points (bottom-face corners) relative to the COM [m].
        G: (6, 3 n_c) grasp matrix; G_pinv: (3 n_c, 6); F_hat: (3 n_c, k n_c) pyramid generators.
        q_lower, q_upper, qd_limit, tau_limit: (n,) joint limits [rad], [rad/s], [N m].
        gains, weights: Table I parameters. dt: control period [s] (the QP's delta t).
        xdd_limit: (6,) |xdd| bound of the QP [m/s^2, rad/s^2] (the paper gives no value).
        qd_horizon [s], q_horizon [s]: look-ahead of the QP's joint velocity and position rows
            (qd + h_v qdd within the velocity limits, q + h_q (qd + h_v qdd) within the position
            limits; see waitr_warp.reactive.qp). limit_margin: fraction the velocity limits and the
            position range are shrunk by in those rows (model/physics mismatch).
        nullspace_damping: joint damping -k M_w qd added to the posture torque before the null-space
            projection [1/s] (not in the paper: the 1-D self-motion is otherwise held only by the soft
            posture task, kp = 5, and drifts fast enough to break joint velocity limits; 0 disables).
        task_damping: d added to the diagonal of the inverse task inertia before it is inverted,
            Mu = (J Mw^-1 J^T + d I)^-1 [1/kg on the linear rows, 1/(kg m^2) on the angular; one value
            for both] (not in the paper; 0, the default, is the exact Mu). Near a kinematic singularity
            an eigenvalue s of J Mw^-1 J^T goes to 0 and the exact task inertia 1/s to infinity: the
            task force along that direction then swamps every other torque (and the QP's W3 ||F||^2
            with it) while the posture task, projected out of it, has no say; with d the inertia there
            is at most 1/d, the projector N^T = I - J^T Mu J Mw^-1 no longer removes that direction,
            and the posture task steers it (an exact projector wherever s >> d). Used by the study's
            joint-path tracking (waitr_warp.trials.reactive), where the path itself fixes the branch.
    """

    arm: ExtendedArm
    dt: float = 1e-3
    gains: Gains = field(default_factory=Gains)
    weights: Weights = field(default_factory=Weights)
    xdd_limit: tuple = (30.0, 30.0, 30.0, 100.0, 100.0, 100.0)
    posture_link: int = 3
    k_faces: int = 4
    nullspace_damping: float = 10.0
    task_damping: float = 0.0
    qd_horizon: float = 0.01
    q_horizon: float = 0.1
    limit_margin: float = 0.03

    def __post_init__(self):
        arm = self.arm
        m = build_model(arm, extended=False)
        last = m.njoints - 1
        T = arm.T_link_contact.copy()
        T[:3, 3] = T[:3, 3] + T[:3, :3] @ arm.obj.com
        self.frame_task = m.addFrame(pin.Frame("object_com", last, 0, pin.SE3(T[:3, :3], T[:3, 3]), pin.FrameType.OP_FRAME))
        j = self.posture_link + 1
        self.frame_posture = m.addFrame(
            pin.Frame("posture_com", j, 0, pin.SE3(np.eye(3), m.inertias[j].lever), pin.FrameType.OP_FRAME)
        )
        self.pin_model = m
        self.n = arm.n_q
        self.mass_o = float(arm.obj.mass)
        self.inertia_o = arm.obj.inertia_matrix
        hx, hy = arm.obj.size[0] / 2, arm.obj.size[1] / 2
        h = arm.obj.com_height
        self.points = np.array([[sx * hx, sy * hy, -h] for sx in (-1, 1) for sy in (-1, 1)])
        self.G = grasp_matrix(self.points)
        self.G_pinv = np.linalg.pinv(self.G)
        self.F_hat = pyramid(arm.obj.mu, len(self.points), self.k_faces)
        self.q_lower, self.q_upper = arm.lower, arm.upper
        self.qd_limit, self.tau_limit = arm.velocity_limit, arm.torque_limit
        self.gravity = float(arm.robot.gravity)
        bounded = np.isfinite(self.q_lower) & np.isfinite(self.q_upper)  # continuous joints: no row bound
        lo, hi = np.where(bounded, self.q_lower, 0.0), np.where(bounded, self.q_upper, 0.0)
        mid, half = 0.5 * (hi + lo), 0.5 * (hi - lo)
        self.q_lower_m = np.where(bounded, mid - (1.0 - self.limit_margin) * half, -1e30)
        self.q_upper_m = np.where(bounded, mid + (1.0 - self.limit_margin) * half, 1e30)

    @property
    def n_c(self) -> int:
        return int(self.points.shape[0])

    @property
    def mu(self) -> float:
        return float(self.arm.obj.mu)

    def make_data(self) -> "NotData":
        return NotData(self)


def iiwa_model(**kw) -> NotModel:
    """NoT model of the KUKA iiwa 7 with the paper's simulation tray and cube (data/kuka_iiwa7.toml)."""
    return NotModel(load_arm(IIWA), **kw)


class NotData:
    """Per-step dynamics terms (filled by :func:`dynamics_terms`); n = joints. Arrays are reused
    between steps (filled in place): copy what must outlive the next call.

    Attributes:
        pin_data: Pinocchio workspace.
        M: (n, n) arm + tray joint inertia [kg m^2]; h: (n,) c + g [N m].
        J: (6, n) task Jacobian (object COM, world axes); Jdqd: (6,) Jdot qd [m/s^2, rad/s^2].
        x_p: (3,) task point [m]; R: (3, 3) object frame; xd: (6,) task twist J qd.
        Mo: (6, 6) object spatial inertia at its COM; bo: (6,) C_o^s v + g_o^s (eq. 4).
        Mu: (6, 6) = Mbar + M_o (eq. 5), computed as (J Mw^-1 J^T)^-1 (the same matrix: Mbar =
            (J M^-1 J^T)^-1 and Mw = M + J^T M_o J; with NotModel.task_damping d > 0,
            (J Mw^-1 J^T + d I)^-1); bu: (6,) = bbar + bo (eq. 6), computed as
            Mu (J Mw^-1 hw - Jdqd) (the same vector).
        Rb: (6, 6) blockdiag(R^T, R^T): spatial wrench at the COM -> object body frame.
        Mw: (n, n) joint inertia with the object welded, M + J^T Mo J; hw: (n,) its c + g;
        Mw_inv: (n, n); MwiJT: (n, 6) Mw^-1 J^T (joint acceleration per unit task force).
        Jp: (1, n) posture Jacobian (link-4 COM height); Jpdqd: (1,); xp_z: posture height [m];
        xpd_z: its rate [m/s].
    """

    def __init__(self, model: NotModel):
        self.pin_data = model.pin_model.createData()
        n = model.n
        self._tril = np.tril_indices(n, -1)
        self.Mo = np.zeros((6, 6))
        self.Mo[:3, :3] = model.mass_o * np.eye(3)
        self.bo = np.zeros(6)
        self.bo[2] = model.mass_o * model.gravity
        self.Rb = np.zeros((6, 6))
        self._mg = model.mass_o * model.gravity


def dynamics_terms(model: NotModel, data: NotData, q, qd) -> NotData:
    """Fill ``data`` with the dynamics of eq. (2)-(6) at joint state (q (n,) [rad], qd (n,) [rad/s]).

    Pinocchio calls: computeAllTerms (M, h, J, placements) and one forwardKinematics with zero
    joint acceleration (Jdot qd as the frames' classical acceleration); the rest is small dense
    algebra with one n x n and one 6 x 6 inverse.
    """
    pm, d = model.pin_model, data
    pd = d.pin_data
    pin.computeAllTerms(pm, pd, q, qd)
    M = pd.M.copy()
    M[d._tril] = M.T[d._tril]  # Pinocchio fills the upper triangle
    h = pd.nle.copy()
    pin.forwardKinematics(pm, pd, q, qd, np.zeros(pm.nv))
    pin.updateFramePlacements(pm, pd)
    ft, fp = model.frame_task, model.frame_posture
    J = pin.getFrameJacobian(pm, pd, ft, LWA)
    Jdqd = pin.getFrameClassicalAcceleration(pm, pd, ft, LWA).vector
    Jp = pin.getFrameJacobian(pm, pd, fp, LWA)[2:3]
    Jpdqd = pin.getFrameClassicalAcceleration(pm, pd, fp, LWA).linear[2:3]
    oMf = pd.oMf[ft]
    R = oMf.rotation
    xd = J @ qd
    w = xd[3:]
    Iw = R @ model.inertia_o @ R.T
    Mo, bo, Rb = d.Mo, d.bo, d.Rb
    Mo[3:, 3:] = Iw
    Iww = Iw @ w
    bo[3] = w[1] * Iww[2] - w[2] * Iww[1]  # w x (I w)
    bo[4] = w[2] * Iww[0] - w[0] * Iww[2]
    bo[5] = w[0] * Iww[1] - w[1] * Iww[0]
    Rb[:3, :3] = Rb[3:, 3:] = R.T
    JT = J.T
    Mw = M + JT @ Mo @ J
    hw = h + JT @ (Mo @ Jdqd + bo)
    Mw_inv = np.linalg.inv(Mw)
    MwiJT = Mw_inv @ JT
    Lam_inv = J @ MwiJT
    if model.task_damping > 0.0:  # singularity-robust task inertia (see NotModel.task_damping)
        Lam_inv[np.diag_indices(6)] += model.task_damping
    Mu = np.linalg.inv(Lam_inv)
    d.M, d.h, d.J, d.Jdqd = M, h, J, Jdqd
    d.x_p, d.R, d.xd = oMf.translation.copy(), R.copy(), xd
    d.Mu, d.bu = Mu, Mu @ (MwiJT.T @ hw - Jdqd)
    d.Mw, d.hw, d.Mw_inv, d.MwiJT = Mw, hw, Mw_inv, MwiJT
    d.Jp, d.Jpdqd = Jp, Jpdqd
    d.xp_z = float(pd.oMf[fp].translation[2])
    d.xpd_z = float(Jp[0] @ qd)
    return d
