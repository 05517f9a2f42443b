"""Batched closed loop (controller + tracking check + monitor as kernels next to MuJoCo-Warp, one CUDA
graph per segment) vs bare MuJoCo-Warp stepping: simulated seconds per wall second, all worlds.

    python benchmarks/bench_gpu_loop.py --device cuda:0 --nworld 300      # or 1,16,300
    python benchmarks/bench_gpu_loop.py --device cpu --nworld 1,4 --seconds 0.1

The same measurement as ``waitr bench --stages closed_loop_batch`` (waitr_warp/bench/gpu_loop.py).
"""

from waitr_warp.bench.gpu_loop import main

if __name__ == "__main__":
    raise SystemExit(main())
