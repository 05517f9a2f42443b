"""Tracking controller for the simulated arm: computed torque on the nominal Pinocchio model + PD.

The model is :func:`waitr_warp.model.pinocchio_model.build_model` (extended: the object rigidly attached at
the contact frame, as WAITR assumes while it does not slip), so with exact parameters the feedforward
cancels the arm + object dynamics and the error obeys e'' + kd e' + kp e = 0.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from waitr_warp.model.pinocchio_model import build_model, rnea_passivity
from waitr_warp.model.robot import ExtendedArm, InertialParams


class ComputedTorque:
    """tau = ID(q, qd, v) with v = qdd_d + kp (q_d - q) + kd (qd_d - qd)  (``form="rnea"``), or the
    passivity form tau = M qdd_a + C(q, qd) qd_a + G + kd (qd_a - qd) with qd_a = qd_d + k_r e,
    qdd_a = qdd_d + k_r e' (``form="passivity"``, WAITR's nominal controller without its robust term).

    Args:
        arm: the extended arm. params: inertial parameters the controller believes (nominal if None).
        kp [1/s^2], kd [1/s], k_r [1/s]: gains (acceleration-level for "rnea"; for "passivity" kd
            multiplies the mass-free velocity error, so it is in N m s / rad).
        include_object: model the object as welded at the contact frame (True) or leave it out.
    Shapes: q, qd, q_d, qd_d, qdd_d are (n_q,); returns (n_q,) torques [N m].
    """

    def __init__(
        self,
        arm: ExtendedArm,
        params: InertialParams | None = None,
        kp: float = 400.0,
        kd: float = 40.0,
        k_r: float = 10.0,
        form: str = "rnea",
        include_object: bool = True,
    ):
        if form not in ("rnea", "passivity"):
            raise ValueError(f"form = {form!r}: expected 'rnea' or 'passivity'")
        self.n = arm.n_q
        self.model = build_model(arm, params, extended=include_object)
        self.data = self.model.createData()
        self.kp, self.kd, self.k_r, self.form = kp, kd, k_r, form

    def _pad(self, x):
        out = np.zeros(self.model.nv)
        out[: self.n] = x
        return out

    def __call__(self, q, qd, q_d, qd_d, qdd_d) -> np.ndarray:
        e, ed = np.asarray(q_d) - q, np.asarray(qd_d) - qd
        if self.form == "rnea":
            v = np.asarray(qdd_d) + self.kp * e + self.kd * ed
            tau = pin.rnea(self.model, self.data, self._pad(q), self._pad(qd), self._pad(v))
            return np.array(tau[: self.n])
        qd_a = np.asarray(qd_d) + self.k_r * e
        qdd_a = np.asarray(qdd_d) + self.k_r * ed
        tau = rnea_passivity(self.model, self.data, q, qd, qd_a, qdd_a)[: self.n]
        return tau + self.kd * (qd_a - np.asarray(qd))

    def gravity(self, q) -> np.ndarray:
        """Gravity torques G(q) (n_q,) [N m] of the controller's model."""
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, self._pad(q))[: self.n])
