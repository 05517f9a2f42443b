"""A trivial module that benchmarks/bench_compile.py compiles first, so the compiler's precompiled
header is not charged to the module being timed."""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def warmup(
    # Data out:
    x: wp.array(dtype=wp.float64),
):
    i = wp.tid()
    x[i] = x[i] + wp.float64(1.0)
