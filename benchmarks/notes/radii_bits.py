# Check for benchmarks/notes/error_factors.md: the radii path (dense_err off) is bit-identical to the base
# commit. Run it once in this tree and once on a 'git archive' of the base (waitr_warp/ with kernels/ moved
# to waitr_warp/kernels, PYTHONPATH pointing there), then compare the two .npz files with np.array_equal.
import sys, numpy as np, warp as wp
wp.config.log_level = 30
from waitr_warp.reachability import reach as R
from waitr_warp.bench import BenchConfig
from waitr_warp.model.robot import ExtendedArm, load_robot
cfg = BenchConfig()
m = R.make_model(ExtendedArm(load_robot()), device="cpu")
out = {}
for nm in (8, 16):
    d = R.make_data(m, 40, nm)
    R.reach_all(m, d, cfg.q0, cfg.qd0, cfg.qdd0)
    rows = np.arange(40 * R.L.NCON, dtype=np.int32)
    v, J = R.ConstraintSlicer(m, d, rows)(np.linspace(-0.5, 0.5, 7))
    out[f"sup{nm}"] = d.con_sup.numpy(); out[f"wm{nm}"] = d.wm.numpy(); out[f"v{nm}"] = v; out[f"J{nm}"] = J
    out[f"box{nm}"] = d.vol_box.numpy()
np.savez(sys.argv[1], **out)
