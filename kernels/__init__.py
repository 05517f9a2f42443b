"""Device code only: Warp functions and kernels (imported as ``waitr_warp.kernels``)."""
