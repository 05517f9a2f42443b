"""NoT benchmark: QP solve times and the slip / tracking table of the paper's tests (MuJoCo, 1 kHz).

Run:  .venv/bin/python benchmarks/bench_not.py   (single thread: OMP/OpenBLAS pinned to 1)

Prints, per run: max slip, max tracking error of the object COM, tray tilt range, max |qd| / limit,
QP solve time (OSQP's own timer) median / p95 / max, update+solve wall time, whole controller call
and whether it fits the 1 ms control period. The paper's numbers are printed beside ours.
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
    print(f"device: CPU ({platform.processor() or platform.machine()}), one thread; OSQP; 1 ms MuJoCo step")
    hdr = (f"{'run':22s} {'slip max':>9s} {'paper':>18s} {'track max':>9s} {'tilt_x [deg]':>14s} {'qd/lim':>6s} "
           f"{'QP med':>7s} {'QP p95':>7s} {'QP max':>7s} {'wall p95':>8s} {'ctrl p95':>8s} {'>1ms':>5s}")
    print(hdr)
    print("-" * len(hdr))
    solve_all = []
    for label, mo, ctrl, tilt, cons, paper in CASES:
        t0 = time.perf_counter()
        r = run(mo, ctrl, tilt=tilt, constraints=cons, model=model)
        s = r.summary()
        if r.qp_solve_s.size:
            solve_all.append(r.qp_solve_s)
            q = r.qp_solve_s * 1e3
            qs = f"{np.median(q):7.3f} {np.percentile(q, 95):7.3f} {q.max():7.3f} {np.percentile(r.qp_wall_s, 95) * 1e3:8.3f}"
        else:
            qs = f"{'-':>7s} {'-':>7s} {'-':>7s} {'-':>8s}"
        over = int(np.sum(r.control_wall_s > 1e-3))
        print(f"{label:22s} {s['max_slip_m'] * 1e3:6.1f} mm {paper:>18s} {s['max_tracking_error_m'] * 1e3:6.1f} mm "
              f"{np.degrees(s['tilt_x_min_rad']):6.1f},{np.degrees(s['tilt_x_max_rad']):6.1f} {s['max_qd_over_limit']:6.2f} "
              f"{qs} {s['control_p95_s'] * 1e3:8.3f} {over:5d}   ({time.perf_counter() - t0:.1f} s)")
    a = np.concatenate(solve_all) * 1e3
    print(f"\nall QP solves ({a.size}): median {np.median(a):.3f} ms, p95 {np.percentile(a, 95):.3f} ms, "
          f"p99 {np.percentile(a, 99):.3f} ms, max {a.max():.3f} ms (target <= 0.3 ms)")
    print("times in ms; 'wall' = OSQP update + solve from Python; 'ctrl' = whole controller call "
          "(Pinocchio terms, QP, OSC); '>1ms' = control calls over the 1 kHz budget")


if __name__ == "__main__":
    main()
