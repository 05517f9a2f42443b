"""Certificate checks of one plan: the PZ constraints at a parameter k and at points of the plan.

- :func:`certify_k` slices every constraint row t * NCON + c of a computed :class:`ReachData` at k and
  reports whether all hold (sup <= 0) and the worst value of each kind.
- :func:`point_constraints` evaluates the same constraints at points of the desired trajectory
  q_d(t; k) with the nominal parameters and no tracking error (numpy passivity RNEA): a point of the
  reachable set, so every value must lie below the PZ slice of its interval (soundness check).

MuJoCo's side of the check (the arm following q_d(t; k) with the object free on the tray) is
:func:`waitr_warp.sim.rollout.simulate_plan`: the simulator sits above planning.
"""

from __future__ import annotations

import numpy as np

from waitr_warp.kernels import layout as L
from waitr_warp.kernels import rows as ROWS
from waitr_warp.model.dynamics import contact_constraints, passivity_rnea
from waitr_warp.model.robot import ExtendedArm, InertialParams
from waitr_warp.planning.plan import plan_reference
from waitr_warp.reachability import reach as R

#: Constraint kinds reported by :func:`certify_k`: the three contact constraints and "tau" (the
#: largest of the 14 torque-limit rows tau_hi_j / tau_lo_j) and "joint" (position and velocity limits).
KINDS = ("h_sep", "h_slip", "h_tip", "tau", "joint")


def all_rows(d: R.ReachData) -> np.ndarray:
    """(n_t * NCON,) int32: every flattened constraint row t * NCON + c."""
    return np.arange(d.n_t * L.NCON, dtype=np.int32)


def constraint_values(m: R.ReachModel, d: R.ReachData, k, slicer: R.ConstraintSlicer | None = None) -> np.ndarray:
    """(n_t, NCON) sup of every constraint PZ sliced at k (n_q,) in [-1, 1]^n_q (after ``reach_all``)."""
    slicer = slicer if slicer is not None else R.ConstraintSlicer(m, d, all_rows(d))
    if slicer.n != d.n_t * L.NCON:
        raise ValueError(f"the slicer must cover all {d.n_t * L.NCON} rows, it has {slicer.n}")
    return slicer(np.asarray(k, float))[0].reshape(d.n_t, L.NCON)


def worst_by_kind(values: np.ndarray) -> dict:
    """{kind: max over the intervals} of (n, NCON) constraint values (kinds in :data:`KINDS`)."""
    v = np.asarray(values).reshape(-1, L.NCON)
    out = {ROWS.NAMES[c]: float(v[:, c].max()) for c in ROWS.CONTACT_ROWS}
    out.update({g: float(v[:, ROWS.rows_of_group(g)].max()) for g in ("tau", "joint")})
    return out


def certify_k(m: R.ReachModel, d: R.ReachData, k, slicer: R.ConstraintSlicer | None = None):
    """Is the plan with parameter k certified by the reachable sets in ``d`` (after ``reach_all``)?

    Returns:
        ok: True when every constraint row (all intervals; separation, slip, tip, 14 torque limits)
            has sup <= 0 at k.
        worst: {kind: max sup over the intervals} for the kinds of :data:`KINDS`.
    """
    v = constraint_values(m, d, k, slicer)
    return bool(np.all(v <= 0.0)), worst_by_kind(v)


def point_constraints(arm: ExtendedArm, q0, qd0, qdd0, k_scale, k, t_f, times, params: InertialParams | None = None):
    """(len(times), NCON) constraint values on the desired trajectory q_d(t; k) (no tracking error).

    Contact rows from the point wrench (:func:`waitr_warp.model.dynamics.contact_constraints`), torque rows
    +-tau_j - u_lim_j without the robust-input bound (a point value the PZ rows must dominate).
    ``params`` defaults to the nominal parameters.
    """
    params = arm.nominal if params is None else params
    ulim = arm.torque_limit
    ref = plan_reference(q0, qd0, qdd0, k_scale, k, t_f)
    out = np.empty((len(times), L.NCON))
    for i, t in enumerate(times):
        q, qd, qdd = ref(float(t))
        tau, w = passivity_rnea(arm, params, q, qd, qd, qdd)
        out[i, :3] = contact_constraints(w, arm.obj.mu, arm.obj.contact_radius)
        out[i, 3:10] = tau - ulim
        out[i, 10:17] = -tau - ulim
        lo, hi = arm.lower, arm.upper
        with np.errstate(invalid="ignore"):
            out[i, 17:24] = np.where(np.isfinite(hi), q - hi, -1.0)  # continuous joints: -1, never binding
            out[i, 24:31] = np.where(np.isfinite(lo), lo - q, -1.0)
        out[i, 31:38], out[i, 38:45] = qd - arm.velocity_limit, -arm.velocity_limit - qd
    return out
