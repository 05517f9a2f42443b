"""Device code only: Warp functions and kernels (imported as ``waitr_warp.kernels``).

Every ``@wp.kernel`` groups its parameters under the comments ``# Model:`` (constants of the robot, world
and settings), ``# Data in:`` (what it reads) and ``# Data out:`` (what it writes), in that order, as
mujoco_warp does; tests/test_kernel_signatures.py checks it."""
