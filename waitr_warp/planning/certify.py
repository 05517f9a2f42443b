"""Certificate checks of one plan: the PZ constraints at a parameter k versus MuJoCo with a free object.

- :func:`certify_k` slices every constraint row t * NCON + c of a computed :class:`ReachData` at k and
  reports whether all hold (sup <= 0) and the worst value of each kind.
- :func:`point_constraints` evaluates the same constraints at points of the desired trajectory
  q_d(t; k) with the nominal parameters and no tracking error (numpy passivity RNEA): a point of the
  reachable set, so every value must lie below the PZ slice of its interval (soundness check).
- :func:`simulate_plan` makes the simulated arm follow q_d(t; k) (computed torque on the nominal
  model, rest-to-rest plan) with the object as a free body on the tray, then holds the final
  configuration, and returns the :class:`~waitr_warp.sim.monitor.TrialMonitor` summary.
"""

from __future__ import annotations

import numpy as np

from waitr_warp.reachability import reach as R
from waitr_warp.model.dynamics import contact_constraints, passivity_rnea
from waitr_warp.kernels import layout as L
from waitr_warp.kernels import rows as ROWS
from waitr_warp.reference.reach import desired_state
from waitr_warp.model.robot import ExtendedArm, InertialParams
from waitr_warp.sim.control import ComputedTorque
from waitr_warp.sim.monitor import TrialMonitor
from waitr_warp.sim.rollout import run_tracking
from waitr_warp.sim.world import SimWorld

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


def _end_state(q0, qd0, qdd0, k_scale, k, t_f):
    return desired_state(q0, qd0, qdd0, k_scale, k, t_f, t_f)[0]


def plan_reference(q0, qd0, qdd0, k_scale, k, t_f):
    """t [s] -> (q_d, qd_d, qdd_d) of the Bernstein plan; holds the final position (at rest) for t > t_f."""
    q0, qd0, qdd0, k_scale, k = (np.asarray(x, float) for x in (q0, qd0, qdd0, k_scale, k))
    q_end = _end_state(q0, qd0, qdd0, k_scale, k, t_f)
    z = np.zeros_like(q0)

    def ref(t: float):
        if t >= t_f:
            return q_end, z, z
        return desired_state(q0, qd0, qdd0, k_scale, k, max(t, 0.0), t_f)

    return ref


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


def simulate_plan(arm: ExtendedArm, q0, qd0, qdd0, k_scale, k, t_f, hold: float = 0.3, timestep: float = 0.001,
                  controller=None, obstacles=()) -> dict:
    """Follow the desired trajectory q_d(t; k) in MuJoCo with the object free on the tray, then hold.

    The arm starts on the plan (q0, qd0) with the object at rest relative to the tray; torques come
    from ``controller`` (default :class:`~waitr_warp.sim.control.ComputedTorque` on the nominal
    model with the object welded: it cancels the dynamics while the object does not slide).

    Returns:
        The TrialMonitor summary (max_slip_m, max_tilt_rad, max_gap_m, events, first_event, failed,
        ...) plus ``max_tracking_error_rad`` (max |q - q_d| over the run), ``max_velocity_error_rad_s``
        (max |qd - qd_d|), ``max_abs_tau`` (n_q,) [N m] and ``duration_s``.
    """
    ref = plan_reference(q0, qd0, qdd0, k_scale, k, t_f)
    world = SimWorld(arm, obstacles, np.asarray(q0, float), timestep=timestep)
    world.reset(np.asarray(q0, float), np.asarray(qd0, float))
    ctrl = controller if controller is not None else ComputedTorque(arm)
    err = [0.0, 0.0]
    tau_max = np.zeros(arm.n_q)

    def track(w, rep):
        q_d, qd_d, _ = ref(rep.time)
        err[0] = max(err[0], float(np.abs(rep.q - q_d).max()))
        err[1] = max(err[1], float(np.abs(rep.qd - qd_d).max()))
        np.maximum(tau_max, np.abs(rep.tau), out=tau_max)

    mon = run_tracking(world, ctrl, ref, t_f + hold, TrialMonitor(), on_step=track)
    s = mon.summary()
    s["max_tracking_error_rad"] = err[0]
    s["max_velocity_error_rad_s"] = err[1]
    s["max_abs_tau"] = tau_max.tolist()
    s["duration_s"] = world.time
    return s
