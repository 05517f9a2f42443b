"""Timing helpers of the bench: wall-time samples, Warp module loads (compile or cache), per-kernel times.

Protocol (:func:`measure`): the stage's Warp modules are (re)loaded and timed apart (``compile_s``: a
compile on a kernel-cache miss, else a load from the cache), then ``warmup`` untimed calls, then
``repeats`` timed calls, each followed by ``wp.synchronize_device``; the record keeps the median and
the 10th/90th percentiles [s].
"""

from __future__ import annotations

import gc
import os
import tempfile
import time
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np
import warp as wp


@dataclass
class Timing:
    """Wall-time samples [s]; ``kernels``: GPU time per call [ms] of each kernel/copy name (CUDA, when
    ``--kernel-times`` is on; empty otherwise)."""

    samples: np.ndarray
    kernels: dict = field(default_factory=dict)

    @property
    def median(self) -> float:
        return float(np.median(self.samples))

    @property
    def p10(self) -> float:
        return float(np.percentile(self.samples, 10))

    @property
    def p90(self) -> float:
        return float(np.percentile(self.samples, 90))

    @property
    def repeats(self) -> int:
        return int(len(self.samples))


def _cache_files() -> int:
    d = wp.config.kernel_cache_dir
    if not d or not os.path.isdir(d):
        return 0
    return sum(len(f) for _, _, f in os.walk(d))


def load_modules(modules: Sequence, device: str) -> tuple[float, bool]:
    """Unload and load the Warp modules (Python modules holding kernels) on ``device``.

    Returns (seconds, compiled): compiled is True when the kernel cache gained files (a cache miss).
    """
    before = _cache_files()
    t0 = time.perf_counter()
    for mod in modules:
        wp.get_module(mod.__name__).unload()
        wp.load_module(mod, device=device)
    wp.synchronize_device(device)
    dt = time.perf_counter() - t0
    return dt, _cache_files() > before


# Per-kernel GPU times (Warp's activity timing, CUDA events per launch) after each timed stage; set by
# ``run_cli(kernel_times=True)``. Off by default: recording adds launch overhead, so the wall times of
# the timed loop are taken before it, never under it.
KERNEL_TIMES = {"on": False, "calls": 3}


def kernel_times(fn: Callable[[], None], device: str, calls: int = 3) -> dict:
    """GPU time per call [ms] of every kernel, memcpy and memset ``fn`` issues on a CUDA ``device``,
    summed by name over ``calls`` calls and divided by ``calls``; {name: ms}, largest first."""
    wp.synchronize_device(device)
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMCPY | wp.TIMING_MEMSET | wp.TIMING_GRAPH)
    try:
        for _ in range(calls):
            fn()
    finally:
        results = wp.timing_end()
    acc: dict = {}
    for r in results:
        acc[r.name] = acc.get(r.name, 0.0) + r.elapsed / calls
    return dict(sorted(acc.items(), key=lambda kv: -kv[1]))


def cpu_kernel_times(fn: Callable[[], None], device: str = "cpu", calls: int = 3) -> dict:
    """Wall time per call [ms] of every Warp kernel launch ``fn`` makes on the CPU (``wp.launch`` and
    recorded ``wp.Launch`` commands, which run synchronously there), summed by kernel over ``calls``
    calls and divided by ``calls``; {name: ms}, largest first. Launches that bypass both (the
    closed loop's direct invocations) are not seen."""
    acc: dict = {}
    launch, cmd_launch = wp.launch, wp.Launch.launch

    def timed(name, f, *args, **kw):
        t0 = time.perf_counter()
        try:
            return f(*args, **kw)
        finally:
            acc[name] = acc.get(name, 0.0) + 1e3 * (time.perf_counter() - t0) / calls

    def launch_timed(kernel, *args, **kw):
        if kw.get("record_cmd"):
            return launch(kernel, *args, **kw)
        return timed(getattr(kernel, "key", str(kernel)), launch, kernel, *args, **kw)

    def cmd_timed(self, *args, **kw):
        return timed(getattr(self.kernel, "key", "launch"), cmd_launch, self, *args, **kw)

    wp.launch, wp.Launch.launch = launch_timed, cmd_timed
    try:
        for _ in range(calls):
            fn()
    finally:
        wp.launch, wp.Launch.launch = launch, cmd_launch
    return dict(sorted(acc.items(), key=lambda kv: -kv[1]))


def time_calls(fn: Callable[[], None], device: Optional[str], repeats: int, warmup: int = 0) -> Timing:
    """Wall time of ``fn()`` (followed by a device synchronization when ``device``), ``repeats`` times;
    then, on CUDA with ``KERNEL_TIMES["on"]``, the per-kernel GPU times of a few more calls."""
    for _ in range(warmup):
        fn()
    if device is not None:
        wp.synchronize_device(device)
    samples = np.empty(repeats)
    gc_on = gc.isenabled()
    gc.disable()
    try:
        for i in range(repeats):
            t0 = time.perf_counter()
            fn()
            if device is not None:
                wp.synchronize_device(device)
            samples[i] = time.perf_counter() - t0
    finally:
        if gc_on:
            gc.enable()
    kern = {}
    if KERNEL_TIMES["on"] and device is not None:
        timer = kernel_times if str(device).startswith("cuda") else cpu_kernel_times
        kern = timer(fn, device, KERNEL_TIMES["calls"])
    return Timing(samples, kern)


def measure(ctx, fn: Callable[[], None], modules: Sequence = ()) -> tuple[Timing, float, bool]:
    """Load ``modules`` (timed apart), warm up, then time ``fn`` ``ctx.cfg.repeats`` times (``ctx``: a
    :class:`~waitr_warp.bench.registry.BenchContext`)."""
    compile_s, compiled = load_modules(modules, ctx.device)
    return time_calls(fn, ctx.device, max(1, ctx.cfg.repeats), ctx.cfg.warmup), compile_s, compiled


def device_name(device: str) -> str:
    dev = wp.get_device(device)
    if dev.is_cuda:
        return str(dev.name)
    name = "CPU"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    name = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{name} ({os.cpu_count()} cores; Warp CPU kernels use one)"


def resolve_device(device: str) -> str:
    """'cpu', 'cuda' or 'cuda:N' -> Warp device alias; clear error when CUDA is missing (the check
    every command shares: :func:`waitr_warp.checks.resolve_device`)."""
    from waitr_warp.checks import resolve_device as check

    return check(device)


def use_fresh_kernel_cache() -> str:
    """Point Warp at an empty temporary kernel cache (so compile_s includes real compiles)."""
    from warp._src import build as wbuild

    tmp = tempfile.mkdtemp(prefix="waitr_bench_kernels_")
    wp.config.kernel_cache_dir = tmp
    wbuild.init_kernel_cache(tmp)
    return tmp
