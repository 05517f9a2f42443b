"""Fill the Warp kernel cache with every CPU module the test suite loads, before pytest-xdist starts
its workers (tests/conftest.py runs the groups below as parallel processes from the controller).

On a fresh clone (CI) the cache is empty: without this, every worker would compile the same modules
(Warp's cache is keyed by module content, so one compile serves every process). Groups:

  waitr        the package's own kernel modules (waitr_warp.kernels.*), and MuJoCo-Warp's kernels
               for the slip rig (plate + object, no arm) of hold_tilted_warp
  mujoco_warp  MuJoCo-Warp's step kernels, specialised per model structure: BatchSims of the
               default scenario (arm + obstacles + free object) in equal worlds, and in
               test_batch_sim.py's batch of 4 worlds (one of them random world 0 of seed 1 with its
               own inertial parameters), stepped once with reports

A module this misses is still compiled on first use by the worker that needs it (correct, only
slower); ``python tests/_warm_kernels.py GROUP`` runs one group by hand.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def warm_waitr():
    """The package's kernel modules (the private _compile_warmup is bench_compile's alone), then the
    slip rig's MuJoCo-Warp kernels (in this group to even out the two processes' compile times)."""
    import numpy as np
    import warp as wp

    import waitr_warp.kernels as K
    from waitr_warp.sim.rig import hold_tilted_warp

    for info in pkgutil.iter_modules(K.__path__):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{K.__name__}.{info.name}")
        if any(isinstance(v, wp.Kernel) for v in vars(mod).values()):
            wp.load_module(mod, device="cpu")
    hold_tilted_warp(np.radians([5.0]), 0.02, every=10, settle=0.0, device="cpu")


def warm_mujoco_warp():
    import numpy as np

    from waitr_warp.model.uncertainty import sample_params
    from waitr_warp.scenes.scenario import load_scenario
    from waitr_warp.scenes.worlds import generate_world
    from waitr_warp.sim.batch import BatchSim, gravity_torque

    w = load_scenario(ROOT / "scenarios" / "default.toml")
    tau = gravity_torque(w.arm, w.q_start)
    # MuJoCo-Warp specialises kernels on how many worlds a batched model field holds (1 when equal):
    # equal worlds, and test_batch_sim.py's 4 worlds (one random with its own inertial parameters)
    rand = generate_world(0, 1, arm=w.arm)
    p_rand = sample_params(rand.intervals, np.random.default_rng(7))
    for sets, params in (([w.obstacles] * 2, None), ([w.obstacles] * 3 + [rand.obstacles], [None] * 3 + [p_rand])):
        b = BatchSim.from_worlds(w.arm, sets, w.q_start, params=params, device="cpu")  # the first step compiles
        b.step(np.tile(tau, (b.nworld, 1)))
        b.reports()


GROUPS = {"waitr": warm_waitr, "mujoco_warp": warm_mujoco_warp}


def main(argv):
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING  # no per-module load lines
    for g in argv:
        t = time.perf_counter()
        GROUPS[g]()
        print(f"warm {g}: {time.perf_counter() - t:.1f} s", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or list(GROUPS))
