"""Closed-loop MuJoCo runs of the paper's tests (Sec. VI), their curves (Fig. 4-7), JSON and plots.

The world is :class:`waitr_warp.sim.world.SimWorld` on the iiwa description: free object on the tray,
elliptic cone, impratio 10, 1 ms step, the controller called every step (1 kHz). Slip is
``StepReport.slip``: planar displacement of the object's bottom-face centre in the tray's contact frame.
"""

from __future__ import annotations

import gc
import json
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from waitr_warp.sim.world import SimWorld

from .model import NotModel, iiwa_model
from .motions import MOTIONS, start_configuration
from .osc import IdController, NotController, make_reference
from .qp import QP_FORMS

CONTROLLERS = ("not", "id", "osc")


@dataclass
class RunResult:
    """Curves of one run, sampled every control step (k samples).

    Attributes:
        settings: motion, controller, tilt, constraints.
        t: (k,) [s]. slip: (k,) [m]. p: (k, 3) object COM (simulated) [m]; p_des: (k, 3) desired [m].
        tilt_x, tilt_x_des: (k,) tray rotation about world X [rad] (measured, desired).
        fy_opt, fy_des: (k,) object body-frame force along y from the applied (QP) and the commanded
            accelerations [N] (NaN for ID). qd: (k, n) joint velocities [rad/s]; tau: (k, n) [N m].
        qp_solve_s, qp_wall_s: (k,) OSQP solve time and update+solve wall time [s] (empty without QP).
        control_wall_s: (k,) the whole controller call [s]; control_cpu_s: (k,) its CPU time on this
            thread [s] (wall time less the time the core spent on other processes).
        q: (k, n) joint positions [rad].
    """

    settings: dict
    t: np.ndarray
    slip: np.ndarray
    p: np.ndarray
    p_des: np.ndarray
    tilt_x: np.ndarray
    tilt_x_des: np.ndarray
    fy_opt: np.ndarray
    fy_des: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    qp_solve_s: np.ndarray
    qp_wall_s: np.ndarray
    control_wall_s: np.ndarray
    qd_limit: np.ndarray
    tau_limit: np.ndarray
    control_cpu_s: np.ndarray | None = None
    q: np.ndarray | None = None

    def summary(self) -> dict:
        """Max slip [m], max / final tracking error of the object COM [m], tilt extremes [rad],
        joint velocity and torque ratios to their limits, QP and controller timings [s]."""
        err = np.linalg.norm(self.p - self.p_des, axis=1)
        out = {
            **self.settings,
            "max_slip_m": float(self.slip.max()),
            "final_slip_m": float(self.slip[-1]),
            "max_tracking_error_m": float(err.max()),
            "final_tracking_error_m": float(err[-1]),
            "max_py_error_m": float(np.abs(self.p[:, 1] - self.p_des[:, 1]).max()),
            "tilt_x_min_rad": float(self.tilt_x.min()),
            "tilt_x_max_rad": float(self.tilt_x.max()),
            "max_qd_over_limit": float(np.max(np.abs(self.qd) / self.qd_limit)),
            "max_tau_over_limit": float(np.max(np.abs(self.tau) / self.tau_limit)),
            "control_median_s": float(np.median(self.control_wall_s)),
            "control_p95_s": float(np.percentile(self.control_wall_s, 95)),
            "control_p99_s": float(np.percentile(self.control_wall_s, 99)),
            "control_max_s": float(np.max(self.control_wall_s)),
        }
        if self.control_cpu_s is not None:
            c = self.control_cpu_s
            out.update(
                control_cpu_median_s=float(np.median(c)),
                control_cpu_p95_s=float(np.percentile(c, 95)),
                control_cpu_p99_s=float(np.percentile(c, 99)),
                control_cpu_max_s=float(c.max()),
            )
        if self.qp_solve_s.size:
            out.update(
                qp_solve_median_s=float(np.median(self.qp_solve_s)),
                qp_solve_p95_s=float(np.percentile(self.qp_solve_s, 95)),
                qp_wall_median_s=float(np.median(self.qp_wall_s)),
                qp_wall_p95_s=float(np.percentile(self.qp_wall_s, 95)),
            )
        return out

    def to_json(self) -> dict:
        curves = {
            k: getattr(self, k).tolist()
            for k in ("t", "slip", "p", "p_des", "tilt_x", "tilt_x_des", "fy_opt", "fy_des", "qd", "tau")
        }
        curves = {
            k: [None if isinstance(v, float) and not np.isfinite(v) else v for v in c] if c and isinstance(c[0], float) else c
            for k, c in curves.items()
        }
        return {
            "summary": self.summary(),
            "curves": curves,
            "units": {
                "t": "s",
                "slip": "m",
                "p": "m",
                "p_des": "m",
                "tilt_x": "rad",
                "tilt_x_des": "rad",
                "fy_opt": "N",
                "fy_des": "N",
                "qd": "rad/s",
                "tau": "N m",
            },
        }


def _tilt_x(R) -> float:
    n = R[:, 2]
    return float(np.arctan2(-n[1], n[2]))


def run(
    motion: str = "2",
    controller: str = "not",
    tilt: bool = True,
    constraints: bool = True,
    model: NotModel | None = None,
    qp: str = "project",
    **qp_settings,
) -> RunResult:
    """Simulate one test motion with one controller (1 kHz control, 1 ms MuJoCo step).

    Args:
        motion: "1" (0.6 m in 1 s) or "2" (0.6 m in 0.85 s). controller: "not", "id" or "osc".
        tilt: NoT with the adaptive tilting function (ignored by ID and OSC, which track the level path).
        constraints: NoT's system constraints (joint position, velocity, torque rows of the QP).
        qp: NoT's QP form (``qp.QP_FORMS``): "project", "paper" (the paper-literal ``qp.PaperQP``) or
            "paper_grasp_slack" (``qp.PaperGraspSlackQP``); the paper's forms with the model's null-space and
            task damping set to 0 (eq. 14-16 have none).
    """
    if motion not in MOTIONS:
        raise ValueError(f"motion {motion!r}: expected one of {sorted(MOTIONS)}")
    if controller not in CONTROLLERS:
        raise ValueError(f"controller {controller!r}: expected one of {CONTROLLERS}")
    if qp not in QP_FORMS:
        raise ValueError(f"qp {qp!r}: expected one of {sorted(QP_FORMS)}")
    model = model or iiwa_model()
    if qp != "project" and controller == "not":
        model = replace(model, nullspace_damping=0.0, task_damping=0.0)
    mo = MOTIONS[motion]
    q0 = start_configuration(model, mo)
    use_tilt = tilt and controller == "not"
    ref = make_reference(model, mo, use_tilt)
    horizon = mo.duration + mo.settle
    if controller == "id":
        ctrl = IdController(model, ref, q0, horizon)
    else:
        ctrl = NotController(
            model, ref, use_qp=(controller == "not"), system_constraints=constraints, qp_form=qp, **qp_settings
        )
    world = SimWorld(model.arm, q0=q0, timestep=model.dt)
    if hasattr(ctrl, "reset"):
        ctrl.reset(q0)  # set-up before the loop: every timed call is a control step
    n_steps = int(round(horizon / model.dt))
    k, n = n_steps, model.n
    rec = {name: np.full(k, np.nan) for name in ("t", "slip", "tilt_x", "tilt_x_des", "fy_opt", "fy_des", "ctrl", "cpu")}
    P, Pd, QD, TAU, Q = np.zeros((k, 3)), np.zeros((k, 3)), np.zeros((k, n)), np.zeros((k, n)), np.zeros((k, n))
    qp_solve, qp_wall = [], []
    ob = world._obody
    gc.collect()
    gc.freeze()  # as a real-time loop would: no collection of the set-up's objects inside a step
    try:
        _loop(n_steps, world, ctrl, ref, rec, P, Pd, QD, TAU, Q, qp_solve, qp_wall, ob)
    finally:
        gc.unfreeze()
    settings = {
        "motion": motion,
        "controller": controller,
        "tilt": bool(use_tilt),
        "constraints": bool(constraints) if controller == "not" else None,
        "qp": qp if controller == "not" else None,
    }
    return RunResult(
        settings,
        rec["t"],
        rec["slip"],
        P,
        Pd,
        rec["tilt_x"],
        rec["tilt_x_des"],
        rec["fy_opt"],
        rec["fy_des"],
        QD,
        TAU,
        np.array(qp_solve),
        np.array(qp_wall),
        rec["ctrl"],
        model.qd_limit,
        model.tau_limit,
        rec["cpu"],
        Q,
    )


def _loop(n_steps, world, ctrl, ref, rec, P, Pd, QD, TAU, Q, qp_solve, qp_wall, ob):
    """The 1 kHz loop of :func:`run`: control, step, measure; fills the records in place."""
    for i in range(n_steps):
        t = world.time
        q, qd = world.q, world.qd
        c0, k0 = time.perf_counter(), time.thread_time()
        tau = ctrl(t, q, qd)
        rec["ctrl"][i] = time.perf_counter() - c0
        rec["cpu"][i] = time.thread_time() - k0
        info = ctrl.info
        if "qp" in info:
            qp_solve.append(info["qp"].solve_s)
            qp_wall.append(info["qp"].wall_s)
        if "fo_opt" in info:
            rec["fy_opt"][i], rec["fy_des"][i] = info["fo_opt"][1], info["fo_des"][1]
        world.step(tau)
        r = world.report()
        p_d, R_d, _, _ = ref(world.time)
        rec["t"][i], rec["slip"][i] = world.time, r.slip
        rec["tilt_x"][i] = _tilt_x(world.contact_frame()[1])
        rec["tilt_x_des"][i] = _tilt_x(R_d)
        P[i], Pd[i], QD[i], TAU[i], Q[i] = world.data.xipos[ob], p_d, r.qd, tau, r.q


def write_json(result: RunResult, path: Path):
    Path(path).write_text(json.dumps(result.to_json(), indent=1))


def plot(result: RunResult, path: Path):
    """PNG with the curves of Fig. 4-7: p_y (desired / simulated), tilt about X, f_y, ||slip||, joint velocities."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = result
    fig, ax = plt.subplots(2, 3, figsize=(14, 7))
    s = r.settings
    fig.suptitle(
        f"test motion {s['motion']}, {s['controller'].upper()}"
        + (
            f", tilt {'on' if s['tilt'] else 'off'}, system constraints {'on' if s['constraints'] else 'off'}"
            if s["controller"] == "not"
            else ""
        )
    )
    ax[0, 0].plot(r.t, r.p_des[:, 1], "k--", label="p_y desired")
    ax[0, 0].plot(r.t, r.p[:, 1], label="p_y object")
    ax[0, 0].set(xlabel="t [s]", ylabel="p_y [m]")
    ax[0, 1].plot(r.t, np.degrees(r.tilt_x_des), "k--", label="o_x desired")
    ax[0, 1].plot(r.t, np.degrees(r.tilt_x), label="o_x tray")
    ax[0, 1].set(xlabel="t [s]", ylabel="o_x [deg]")
    ax[0, 2].plot(r.t, r.slip * 1e3)
    ax[0, 2].set(xlabel="t [s]", ylabel="||slip|| [mm]")
    ax[1, 0].plot(r.t, r.fy_des, "k--", label="f_y from xdd_c")
    ax[1, 0].plot(r.t, r.fy_opt, label="f_y applied (QP)")
    ax[1, 0].set(xlabel="t [s]", ylabel="f_y (object frame) [N]")
    ax[1, 1].plot(r.t, np.linalg.norm(r.p - r.p_des, axis=1) * 1e3)
    ax[1, 1].set(xlabel="t [s]", ylabel="|p - p_d| [mm]")
    for j in range(r.qd.shape[1]):
        ax[1, 2].plot(r.t, r.qd[:, j] / r.qd_limit[j], label=f"q{j + 1}")
    ax[1, 2].axhline(1, color="r", lw=0.5)
    ax[1, 2].axhline(-1, color="r", lw=0.5)
    ax[1, 2].set(xlabel="t [s]", ylabel="qd / limit")
    for a in ax.ravel():
        a.grid(alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
