"""NoT benchmark: QP solve times and the slip / tracking table of the paper's tests (MuJoCo, 1 kHz).

Run:  .venv/bin/python benchmarks/bench_not.py   (single thread: OMP/OpenBLAS pinned to 1)

Prints, per run: max slip, max tracking error of the object COM, tray tilt range, max |qd| / limit,
max |tau| / limit, QP solve time (OSQP's own timer) median / p95 / max, and the per-step controller
time (Pinocchio terms + QP + OSC: the whole call the 1 kHz loop waits for) as CPU time of the
control thread (median / p95 / p99 / max, and steps over 1 ms) and as wall time (p99 / max, which
also counts the time the core ran other processes: on a shared machine that, not the controller,
sets the wall tail). The paper's numbers are printed beside ours.
"""

from __future__ import annotations

import os

for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(v, "1")

import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from waitr_warp.reactive.experiment import run  # noqa: E402
from waitr_warp.reactive.model import iiwa_model  # noqa: E402

CASES = [  # (label, motion, controller, tilt, constraints, paper's max slip)
    ("NoT wSC (motion 1)", "1", "not", True, True, "~6 mm (Fig. 4)"),
    ("NoT woSC (motion 1)", "1", "not", True, False, "~6 mm (Fig. 5)"),
    ("NoT wAT (motion 2)", "2", "not", True, True, "< 5 mm (Fig. 6/7)"),
    ("NoT woAT (motion 2)", "2", "not", False, True, "~26 mm (Fig. 6)"),
    ("ID (motion 2)", "2", "id", False, True, "~45 mm (Fig. 7)"),
    ("OSC (motion 2)", "2", "osc", False, True, "~45 mm (Fig. 7)"),
]


def main():
    model = iiwa_model()
    print(
        f"device: CPU ({platform.processor() or platform.machine()}), one thread; OSQP; 1 ms MuJoCo step; "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    hdr = (
        f"{'run':22s} {'slip max':>9s} {'paper':>18s} {'track max':>9s} {'tilt_x [deg]':>14s} {'qd/lim':>6s} "
        f"{'tau/lim':>7s} {'QP med':>7s} {'QP p95':>7s} {'QP max':>7s} | {'cpu med':>7s} {'p95':>6s} {'p99':>6s} "
        f"{'max':>6s} {'>1ms':>4s} | {'wall p99':>8s} {'max':>6s}"
    )
    print(hdr)
    print("-" * len(hdr))
    solve_all, cpu_all, wall_all = [], [], []
    for label, mo, ctrl, tilt, cons, paper in CASES:
        t0 = time.perf_counter()
        r = run(mo, ctrl, tilt=tilt, constraints=cons, model=model)
        s = r.summary()
        if r.qp_solve_s.size:
            solve_all.append(r.qp_solve_s)
            q = r.qp_solve_s * 1e3
            qs = f"{np.median(q):7.3f} {np.percentile(q, 95):7.3f} {q.max():7.3f}"
        else:
            qs = f"{'-':>7s} {'-':>7s} {'-':>7s}"
        c, w = r.control_cpu_s * 1e3, r.control_wall_s * 1e3
        if ctrl == "not":
            cpu_all.append(c)
            wall_all.append(w)
        print(
            f"{label:22s} {s['max_slip_m'] * 1e3:6.1f} mm {paper:>18s} {s['max_tracking_error_m'] * 1e3:6.1f} mm "
            f"{np.degrees(s['tilt_x_min_rad']):6.1f},{np.degrees(s['tilt_x_max_rad']):6.1f} {s['max_qd_over_limit']:6.2f} "
            f"{s['max_tau_over_limit']:7.2f} {qs} | {np.median(c):7.3f} {np.percentile(c, 95):6.3f} "
            f"{np.percentile(c, 99):6.3f} {c.max():6.3f} {int(np.sum(c > 1.0)):4d} | {np.percentile(w, 99):8.3f} "
            f"{w.max():6.3f}   ({time.perf_counter() - t0:.1f} s)"
        )
    a = np.concatenate(solve_all) * 1e3
    print(
        f"\nall QP solves ({a.size}): median {np.median(a):.3f} ms, p95 {np.percentile(a, 95):.3f} ms, "
        f"p99 {np.percentile(a, 99):.3f} ms, max {a.max():.3f} ms (target <= 0.3 ms; OSQP's timer, wall)"
    )
    c, w = np.concatenate(cpu_all), np.concatenate(wall_all)
    print(
        f"NoT controller step ({c.size} steps), CPU: median {np.median(c):.3f} ms, p95 {np.percentile(c, 95):.3f}, "
        f"p99 {np.percentile(c, 99):.3f}, p99.9 {np.percentile(c, 99.9):.3f}, max {c.max():.3f} ms; "
        f"{int(np.sum(c > 1.0))} steps over the 1 ms period (target: none)"
    )
    print(
        f"NoT controller step, wall: median {np.median(w):.3f} ms, p95 {np.percentile(w, 95):.3f}, "
        f"p99 {np.percentile(w, 99):.3f}, max {w.max():.3f} ms; {int(np.sum(w > 1.0))} over 1 ms"
    )
    print(
        "times in ms; CPU = time.thread_time of the control thread; wall = time.perf_counter around the call; "
        "'>1ms' = control steps over the 1 kHz budget"
    )


if __name__ == "__main__":
    main()
