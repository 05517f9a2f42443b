"""Replaying a recorded Warp CPU launch without Warp's per-call argument packing.

The per-step kernels of the CPU closed loop (the robust controller in ``tracking/control.py``, the
measurement in ``sim/measure.py``) are launched some thousand times per simulated second; this helper is
shared by both, below both.
"""

from __future__ import annotations


def direct_launcher(cmd):
    """A zero-argument callable that replays the recorded CPU launch ``cmd`` (wp.Launch) by calling
    the compiled kernel directly with its argument structure built once (``Launch.launch`` rebuilds
    it on every call: ~1.5 us of a ~4 us step). Falls back to ``cmd.launch`` where this Warp's
    internals differ or a CPU graph capture is active."""
    import ctypes

    cmd.launch()  # fills the kernel's invoke cache
    try:
        from warp._src import context as _ctx

        params = cmd.params
        ArgsStruct, fields = cmd.kernel._invoke_cache[(tuple(type(p) for p in params[1:]), False)]
        args = ArgsStruct()
        for i, f in enumerate(fields):
            setattr(args, f[0], params[1 + i])
        fwd, bounds, argp = cmd.hooks.forward, ctypes.byref(params[0]), ctypes.byref(args)
        capture = _ctx._get_apic_capture_for_device
        dev = cmd.device
        if cmd.adjoint or cmd.block_dim > 1 or capture(dev) is not None:
            return cmd.launch
    except Exception:  # noqa: BLE001 - any mismatch: the public path
        return cmd.launch

    def launch():
        fwd(bounds, argp)

    launch._keep = (params, args)  # the structures the pointers refer to
    return launch
