"""Compile shape of the PZ kernels: the heavy PZ routines stay out of line.

NVRTC inlines every device function into its call sites by default; with ~40 PZ products per RNEA
step that made one kernel the size of hundreds of product/merge/sort copies and its first CUDA
compile take minutes (issue 11). The two entry points below (each with one inlined copy of the sort/merge/
store machinery) are out-of-line functions called with runtime op codes (``benchmarks/bench_compile.py`` measures the
effect); these tests keep it that way.
"""

import warp as wp

from waitr_warp.kernels import pz

OUT_OF_LINE = ["pz_axpby", "pz_prod"]


def test_heavy_pz_routines_are_noinline():
    for name in OUT_OF_LINE:
        assert getattr(pz, name).inline_hint == "noinline", name


def test_generated_cuda_source_keeps_them_out_of_line():
    """The CUDA source Warp generates for the RNEA module declares each routine once, WP_NOINLINE
    (codegen only: no compiler or GPU needed)."""
    from waitr_warp.kernels import rnea

    m = wp.get_module(rnea.__name__)
    opts = dict(m.options)
    opts["output_arch"] = 90
    src = m._run_codegen(opts, False)[0]
    for name in OUT_OF_LINE:
        assert src.count(f"WP_NOINLINE CUDA_CALLABLE void {name}_0(") == 1, name
