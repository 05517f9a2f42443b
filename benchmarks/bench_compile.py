"""Cold compile time of every planning kernel module, on CPU and (through Warp's NVRTC path) for a CUDA arch.

Each (module, target, optimization level) is compiled in a fresh subprocess against an empty kernel cache:

- ``cpu``: ``wp.load_module(module, device="cpu")`` (Warp's clang/LLVM build, what the first CPU launch pays).
- ``sm<arch>``: ``wp.compile_aot_module(module, arch=<arch>, use_ptx=False)``. That is Warp's own CUDA build
  (``Module._compile`` -> ``warp._src.build.build_cuda`` -> ``wp_cuda_compile_program``, the NVRTC bundled
  with Warp) with the module's options, producing the CUBIN, so it includes NVRTC's front end, its NVVM
  optimiser and ptxas. It needs no GPU or driver (only NVRTC). On a device machine whose driver takes
  CUBIN this is the whole first-load compile; when Warp picks PTX (driver older than the toolkit) the
  ptxas half moves into the driver's JIT at ``cuModuleLoad`` instead, similar in cost.

A warm-up compile of a trivial module runs first in each subprocess so NVRTC's / clang's precompiled header
is not charged to the module. A module that runs past ``--timeout`` is reported as ``>T``.

    python benchmarks/bench_compile.py                       # cpu + sm90, opt level 3, all modules
    python benchmarks/bench_compile.py --targets sm90 --opt 3,1 --modules rnea --timeout 900
    python benchmarks/bench_compile.py --json out/compile.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

MODULES = ["trajectory", "fk", "rnea", "constraints", "collision", "gather", "pz_program"]

_CHILD = r"""
import json, os, sys, time
import warp as wp
wp.config.kernel_cache_dir = sys.argv[1]
wp.config.quiet = True
target, opt, modname = sys.argv[2], int(sys.argv[3]), sys.argv[4]
if opt >= 0:
    wp.config.optimization_level = opt
wp.init()

import importlib
mod = importlib.import_module("waitr_warp.kernels." + modname)
warm = importlib.import_module("waitr_warp.kernels._compile_warmup")

def build(m):
    if target == "cpu":
        wp.load_module(m, device="cpu")
    else:
        wp.compile_aot_module(m, arch=int(target[2:]), use_ptx=False, module_dir=os.path.join(sys.argv[1], "aot", m.__name__))

build(warm)
t0 = time.perf_counter()
build(mod)
dt = time.perf_counter() - t0
m = wp.get_module(mod.__name__)
print(json.dumps({"compile_s": dt, "kernels": len(m.kernels)}))
"""


def _measure(module: str, target: str, opt: int, timeout: float) -> dict:
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with tempfile.TemporaryDirectory(prefix="wp_cold_") as cache:
        env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
        t0 = time.perf_counter()
        try:
            p = subprocess.run(
                [sys.executable, "-c", _CHILD, cache, target, str(opt), module],
                env=env,
                capture_output=True,
                text=True,
                timeout=timeout,
                cwd=root,
            )
        except subprocess.TimeoutExpired:
            return {"module": module, "target": target, "opt": opt, "compile_s": None, "timeout_s": timeout}
        wall = time.perf_counter() - t0
        if p.returncode != 0:
            return {"module": module, "target": target, "opt": opt, "compile_s": None, "error": (p.stderr or p.stdout)[-2000:]}
        rec = json.loads(p.stdout.strip().splitlines()[-1])
        rec.update(module=module, target=target, opt=opt, wall_s=wall)
        return rec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--modules", default=",".join(MODULES))
    ap.add_argument("--targets", default="cpu,sm90", help="cpu and/or smNN (CUDA arch through NVRTC)")
    ap.add_argument(
        "--opt", default="-1", help="wp.config.optimization_level values; -1 = Warp's default (2 on CPU, 3 on CUDA)"
    )
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per (module, target, opt)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    recs = []
    print(f"{'module':<12} {'target':<6} {'opt':>3} {'kernels':>7} {'cold compile s':>15}", flush=True)
    for target in a.targets.split(","):
        for opt in (int(o) for o in a.opt.split(",")):
            for module in a.modules.split(","):
                r = _measure(module, target, opt, a.timeout)
                recs.append(r)
                if r.get("compile_s") is not None:
                    s = f"{r['compile_s']:.1f}"
                elif "timeout_s" in r:
                    s = f">{r['timeout_s']:.0f}"
                else:
                    s = "error"
                print(f"{module:<12} {target:<6} {opt:>3} {r.get('kernels', ''):>7} {s:>15}", flush=True)
                if "error" in r:
                    print(r["error"], file=sys.stderr)
    if a.json:
        os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
        with open(a.json, "w") as f:
            json.dump(recs, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
