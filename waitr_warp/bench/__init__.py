"""Benchmarks of the planning pipeline: a registry of timed stages, and a tightness report.

A *stage* is a function ``fn(ctx: BenchContext) -> list[Record]`` registered with
:func:`register_stage`; it times one part of the pipeline (trajectory PZs, FK, later PZ-RNEA,
constraint build, slice + Jacobian, IPOPT, a whole planning iteration) on ``ctx.device`` for each
``n_t`` in ``ctx.cfg.n_intervals`` and, where one exists, a reference implementation in the same
process, so that ``ratio = reference median / stage median`` means something on a noisy machine.
Modules that define stages register them at import; list them in :data:`STAGE_MODULES` so that
``waitr bench`` imports them.

Timing protocol (:func:`measure`): the stage's Warp modules are (re)loaded and timed apart
(``compile_s``: a compile on a kernel-cache miss, else a load from the cache), then ``warmup``
untimed calls, then ``repeats`` timed calls, each followed by ``wp.synchronize_device``; the record
keeps the median and the 10th/90th percentiles [s].

The numpy reference (``waitr_warp.reference.reach``) is slow: it runs ``ref_repeats`` times, and its
FK on an evenly spaced subset of the intervals, scaled linearly to all of them (every interval does
the same work); the record's ``reference`` field says which.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import tempfile
import time
from dataclasses import asdict, dataclass, field
from importlib import import_module
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np
import warp as wp

# modules (besides this one) that register stages at import; later issues append theirs
STAGE_MODULES: list[str] = ["waitr_warp.bench.planning", "waitr_warp.bench.loop", "waitr_warp.bench.gpu_loop"]

LEVEL_TRAY_Q0 = (0.0, 0.5, 0.0, 1.5, 0.0, 1.0, 0.0)


# ------------------------------------------------------------------------------------------------
# records, configuration, context


@dataclass
class Record:
    """One timed stage at one size. Times in seconds.

    ``reference`` describes the reference run (None: no reference); ``ratio`` = reference_s /
    median_s. ``compile_s`` is the load time of the stage's kernel modules before the first call
    (``compiled``: True when that included a compile, False when loaded from the kernel cache).
    ``info``: stage-specific extras (e.g. arena flags).
    """

    stage: str
    device: str
    device_name: str
    n_intervals: int
    nmono: int
    median_s: float
    p10_s: float
    p90_s: float
    repeats: int
    compile_s: float
    compiled: bool
    reference: Optional[str]
    reference_s: Optional[float]
    ratio: Optional[float]
    info: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class BenchConfig:
    """Settings of one ``waitr bench`` run.

    n_intervals: time intervals per trajectory (each a record); nmono: PZ term budget(s);
    repeats/warmup: timed/untimed calls of each stage; ref_repeats: timed reference runs;
    ref_intervals: FK reference on this many evenly spaced intervals, scaled to n_t (0: all);
    nworld: batch sizes of the ``batch`` and ``planning_batch`` stages; solver_procs: worker
    processes of ``planning_batch`` (0: one per core but one, at most nworld); layouts: arena memory
    orders timed by ``rnea+constraints`` and ``batch`` (reachability.arena.LAYOUTS); blocks: their
    CUDA block sizes (0: spread over the SMs, reach.block_dim);
    q0 [rad], qd0 [rad/s], qdd0 [rad/s^2]: initial desired state (a level-tray pose, moving).
    """

    device: str = "cpu"
    n_intervals: tuple = (40, 128)
    nmono: tuple = (16,)
    repeats: int = 20
    warmup: int = 2
    ref_repeats: int = 3
    ref_intervals: int = 10
    reference: bool = True
    nworld: tuple = (1, 16)
    q0: tuple = LEVEL_TRAY_Q0
    qd0: tuple = (0.1,) * 7
    qdd0: tuple = (0.05,) * 7
    dense_err: str = ""
    solver_procs: int = 0
    layouts: tuple = ("thread",)
    blocks: tuple = (0,)


class BenchContext:
    """Shared, lazily built objects of a bench run (arm, reach model/data, reference timings)."""

    def __init__(self, cfg: BenchConfig, device: str):
        self.cfg = cfg
        self.device = device
        self.device_name = device_name(device)
        self._arm = None
        self._model = None
        self._data: dict = {}
        self._ref: dict = {}

    @property
    def arm(self):
        if self._arm is None:
            from waitr_warp.model.robot import ExtendedArm, load_robot

            self._arm = ExtendedArm(load_robot())
        return self._arm

    @property
    def model(self):
        if self._model is None:
            from waitr_warp.reachability.reach import make_model

            self._model = make_model(self.arm, device=self.device)
        return self._model

    def data(self, n_t: int, nmono: int, layout: str = "auto", block: int = 0):
        """ReachData for (n_t, nmono) (arena ``layout``, CUDA ``block``) with the configured initial state set."""
        key = (n_t, nmono, layout, block)
        if key not in self._data:
            from waitr_warp.reachability.reach import make_data, set_initial_state

            d = make_data(self.model, n_t, nmono, dense_err=self.cfg.dense_err, layout=layout, block=block)
            set_initial_state(self.model, d, self.cfg.q0, self.cfg.qd0, self.cfg.qdd0)
            self._data[key] = d
        return self._data[key]

    def record(self, stage: str, n_t: int, nmono: int, timing: "Timing", compile_s: float, compiled: bool,
               reference: Optional[str] = None, reference_s: Optional[float] = None, **info) -> Record:
        ratio = None if reference_s is None else reference_s / timing.median
        if timing.kernels:
            info = {**info, "kernels_ms": timing.kernels}
        return Record(stage, self.device, self.device_name, n_t, nmono, timing.median, timing.p10, timing.p90,
                      timing.repeats, compile_s, compiled, reference, reference_s, ratio, dict(info))


# ------------------------------------------------------------------------------------------------
# registry


@dataclass
class Stage:
    name: str
    fn: Callable[[BenchContext], list]
    description: str
    devices: Optional[tuple]  # device kinds ("cpu", "cuda") it runs on; None: all

    def runs_on(self, device: str) -> bool:
        return self.devices is None or device.split(":")[0] in self.devices


STAGES: dict[str, Stage] = {}


def register_stage(name: str, description: str = "", devices: Optional[Sequence[str]] = None):
    """Decorator: register ``fn(ctx) -> list[Record]`` as bench stage ``name``."""

    def deco(fn):
        if name in STAGES and STAGES[name].fn is not fn:
            raise ValueError(f"bench stage {name!r} is already registered")
        STAGES[name] = Stage(name, fn, description or (fn.__doc__ or "").strip().split("\n")[0],
                             None if devices is None else tuple(devices))
        return fn

    return deco


def load_stage_modules():
    for mod in STAGE_MODULES:
        import_module(mod)


# ------------------------------------------------------------------------------------------------
# timing helpers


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


def measure(ctx: BenchContext, fn: Callable[[], None], modules: Sequence = ()) -> tuple[Timing, float, bool]:
    """Load ``modules`` (timed apart), warm up, then time ``fn`` ``ctx.cfg.repeats`` times."""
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


# ------------------------------------------------------------------------------------------------
# numpy reference timings (trajectory_pz + fk_pz), shared by the reach stages


@dataclass
class RefTiming:
    traj: np.ndarray  # (ref_repeats,) seconds, all intervals
    fk: np.ndarray  # (ref_repeats,) seconds, scaled to all intervals
    n_fk: int  # intervals timed for FK

    def describe(self, what: str, n_t: int, repeats: int) -> str:
        sub = "all" if self.n_fk == n_t else f"{self.n_fk} of {n_t} (evenly spaced, scaled x{n_t / self.n_fk:.1f})"
        parts = {"trajectory": f"numpy reference.reach.trajectory_pz, all {n_t} intervals",
                 "fk": f"numpy reference.reach.fk_pz (no volumes), {sub} intervals",
                 "trajectory+fk": f"numpy reference.reach.trajectory_pz (all {n_t}) + fk_pz (no volumes, {sub}) intervals"}
        return f"{parts[what]}; median of {repeats}"


def reference_timing(ctx: BenchContext, n_t: int, nmono: int) -> RefTiming:
    """Time the numpy reference with the stage's settings (memoized per (n_t, nmono))."""
    key = (n_t, nmono)
    if key in ctx._ref:
        return ctx._ref[key]
    from waitr_warp.reference import reach as ref

    m, arm, cfg = ctx.model, ctx.arm, ctx.cfg
    kr = m.kr_np
    n_fk = n_t if cfg.ref_intervals <= 0 else min(n_t, cfg.ref_intervals)
    idx = np.unique(np.round(np.linspace(0, n_t - 1, n_fk)).astype(int))
    n_fk = len(idx)

    def traj():
        return ref.trajectory_pz(cfg.q0, cfg.qd0, cfg.qdd0, kr, m.t_f, n_t, m.eps_p, m.eps_v, m.k_r,
                                 m.taylor_order, nmono)

    tr = traj()
    tt, tf = [], []
    for _ in range(max(1, cfg.ref_repeats)):
        t0 = time.perf_counter()
        traj()
        tt.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for i in idx:
            ref.fk_pz(arm.joint_R, arm.joint_p, tr[i]["cos"], tr[i]["sin"], nmono)
        tf.append((time.perf_counter() - t0) * n_t / n_fk)
    out = RefTiming(np.array(tt), np.array(tf), n_fk)
    ctx._ref[key] = out
    return out


# ------------------------------------------------------------------------------------------------
# stages: trajectory PZs and PZ forward kinematics


def _reach_stage(ctx: BenchContext, name: str, what: str) -> list:
    from waitr_warp.reachability import reach
    from waitr_warp.kernels import fk as kfk
    from waitr_warp.kernels import trajectory as ktraj

    m = ctx.model
    mods = {"trajectory": (ktraj,), "fk": (kfk,), "trajectory+fk": (ktraj, kfk)}[what]
    out = []
    for nmono in ctx.cfg.nmono:
        for n_t in ctx.cfg.n_intervals:
            d = ctx.data(n_t, nmono)
            compile_s, compiled = load_modules(mods, ctx.device)
            reach.trajectory(m, d)  # FK reads the trajectory's cos/sin
            if what == "trajectory":
                def fn():
                    reach.trajectory(m, d)
            elif what == "fk":
                def fn():
                    reach.fk(m, d)
                    reach.volumes(m, d)
            else:
                def fn():
                    reach.trajectory(m, d)
                    reach.fk(m, d)
                    reach.volumes(m, d)
            timing = time_calls(fn, ctx.device, max(1, ctx.cfg.repeats), ctx.cfg.warmup)
            flags = d.flags()
            ref_desc = ref_s = None
            if ctx.cfg.reference:
                r = reference_timing(ctx, n_t, nmono)
                samples = {"trajectory": r.traj, "fk": r.fk, "trajectory+fk": r.traj + r.fk}[what]
                ref_s = float(np.median(samples))
                ref_desc = r.describe(what, n_t, len(samples))
            out.append(ctx.record(name, n_t, nmono, timing, compile_s, compiled, ref_desc, ref_s,
                                  truncations=flags["truncations"], max_terms=flags["max_terms"],
                                  exponent_overflow=flags["exponent_overflow"]))
    return out


@register_stage("trajectory", "trajectory PZs (q, qd, qd_a, qdd_a, cos/sin q) per interval: 1 kernel")
def stage_trajectory(ctx: BenchContext) -> list:
    return _reach_stage(ctx, "trajectory", "trajectory")


@register_stage("fk", "PZ forward kinematics + link/tray occupancy zonotopes: 2 kernels")
def stage_fk(ctx: BenchContext) -> list:
    return _reach_stage(ctx, "fk", "fk")


@register_stage("trajectory+fk", "trajectory PZs, FK and volumes back to back: 3 kernels")
def stage_trajectory_fk(ctx: BenchContext) -> list:
    return _reach_stage(ctx, "trajectory+fk", "trajectory+fk")


@register_stage("trajectory+fk/graph", "trajectory+fk replayed as one CUDA graph", devices=("cuda",))
def stage_trajectory_fk_graph(ctx: BenchContext) -> list:
    from waitr_warp.reachability import reach
    from waitr_warp.kernels import fk as kfk
    from waitr_warp.kernels import trajectory as ktraj

    m = ctx.model
    out = []
    for nmono in ctx.cfg.nmono:
        for n_t in ctx.cfg.n_intervals:
            d = ctx.data(n_t, nmono)
            compile_s, compiled = load_modules((ktraj, kfk), ctx.device)
            with wp.ScopedCapture(device=ctx.device) as cap:
                reach.trajectory(m, d)
                reach.fk(m, d)
                reach.volumes(m, d)
            graph = cap.graph
            timing = time_calls(lambda: wp.capture_launch(graph), ctx.device, max(1, ctx.cfg.repeats),
                                ctx.cfg.warmup)
            ref_desc = ref_s = None
            if ctx.cfg.reference:
                r = reference_timing(ctx, n_t, nmono)
                ref_s = float(np.median(r.traj + r.fk))
                ref_desc = r.describe("trajectory+fk", n_t, len(r.traj))
            out.append(ctx.record("trajectory+fk/graph", n_t, nmono, timing, compile_s, compiled, ref_desc, ref_s))
    return out


# ------------------------------------------------------------------------------------------------
# running


def stages_help() -> str:
    """``--stages`` help: every registered stage with its description (and device, where limited)."""
    load_stage_modules()
    parts = [f"{s.name}: {s.description}{' (' + ', '.join(s.devices).upper() + ' only)' if s.devices else ''}"
             for s in STAGES.values()]
    return "Comma-separated stages: " + "; ".join(parts) + ". [default: all that run on the device]"


def run_bench(cfg: BenchConfig, stages: Optional[Sequence[str]] = None, progress: Optional[Callable] = None) -> list:
    """Run the named stages (default: all registered that run on the device); list of Records."""
    load_stage_modules()
    device = resolve_device(cfg.device)
    names = list(stages) if stages else [s.name for s in STAGES.values() if s.runs_on(device)]
    unknown = [n for n in names if n not in STAGES]
    if unknown:
        from waitr_warp.errors import InputError

        raise InputError("<command line>", "--stages", ",".join(unknown),
                         f"unknown stage; known: {', '.join(STAGES)}")
    ctx = BenchContext(cfg, device)
    records = []
    for n in names:
        st = STAGES[n]
        if not st.runs_on(device):
            if progress:
                progress(f"skipping {n}: runs on {', '.join(st.devices)} only")
            continue
        if progress:
            progress(f"stage {n} ...")
        records.extend(st.fn(ctx))
    return records


def write_json(records: Sequence[Record], path) -> None:
    path = Path(path)
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps([r.as_dict() for r in records], indent=2) + "\n")


def use_fresh_kernel_cache() -> str:
    """Point Warp at an empty temporary kernel cache (so compile_s includes real compiles)."""
    from warp._src import build as wbuild

    tmp = tempfile.mkdtemp(prefix="waitr_bench_kernels_")
    wp.config.kernel_cache_dir = tmp
    wbuild.init_kernel_cache(tmp)
    return tmp


# ------------------------------------------------------------------------------------------------
# tightness: PZ bounds over the whole parameter box against sampled true values


def _bern_basis(s: np.ndarray, deg: int) -> np.ndarray:
    """(N, deg + 1) Bernstein basis at s (N,)."""
    i = np.arange(deg + 1)
    binom = np.array([math.comb(deg, int(k)) for k in i], float)
    return binom * s[:, None] ** i * (1.0 - s[:, None]) ** (deg - i)


def desired_batch(q0, qd0, qdd0, kr, k: np.ndarray, t: np.ndarray, t_f: float):
    """Desired q_d, qd_d (N, n_q) at times t (N,) [s] for parameters k (N, n_q): vectorized."""
    from waitr_warp.reference.reach import bernstein_coefficients

    a, c = bernstein_coefficients(q0, qd0, qdd0, t_f)
    s = np.clip(t / t_f, 0.0, 1.0)
    b5, b4 = _bern_basis(s, 5), _bern_basis(s, 4)
    da, dc = 5.0 * np.diff(a, axis=1) / t_f, 5.0 * np.diff(c) / t_f
    q = b5 @ a.T + (b5 @ c)[:, None] * np.asarray(kr) * k
    qd = b4 @ da.T + (b4 @ dc)[:, None] * np.asarray(kr) * k
    return q, qd


def _extreme_uniform(rng, shape, p_edge: float = 0.5) -> np.ndarray:
    """Uniform in [-1, 1] with probability 1 - p_edge, else +-1 (the extremes matter for ranges)."""
    u = rng.uniform(-1.0, 1.0, shape)
    edge = rng.random(shape) < p_edge
    return np.where(edge, np.sign(u), u)


def _pz_bounds(H, slot: int):
    """(inf, sup, centre terms) of an arena slot over the whole box: (n_t, w) each."""
    n_t = H.cnt.shape[0]
    w = int(H.wid[0, slot])
    key = H.key[:, slot, :].astype(np.int64)
    coef = H.coef[:, slot, :, :w]
    valid = np.arange(key.shape[1])[None, :] < H.cnt[:, slot][:, None]
    nonc = valid & (key != 0)
    even = (key & 0x1111111) == 0
    g = np.where(nonc[:, :, None], coef, 0.0)
    ev = even[:, :, None]
    hi = np.where(ev, np.maximum(g, 0.0), np.abs(g)).sum(axis=1)
    lo = np.where(ev, np.minimum(g, 0.0), -np.abs(g)).sum(axis=1)
    c0 = np.where((valid & (key == 0))[:, :, None], coef, 0.0).sum(axis=1)
    r = H.rad[:, slot, :w]
    assert hi.shape == (n_t, w)
    return c0 + lo - r, c0 + hi + r


def _pz_slice(H, slot: int, k: np.ndarray):
    """Polynomial part at k (n_k, 7) and radius of a slot: (n_t, n_k, w), (n_t, w)."""
    from waitr_warp.reachability.arena import key_exponents

    w = int(H.wid[0, slot])
    key = H.key[:, slot, :].astype(np.int64)  # (n_t, M)
    coef = H.coef[:, slot, :, :w]  # (n_t, M, w)
    valid = np.arange(key.shape[1])[None, :] < H.cnt[:, slot][:, None]
    alpha = key_exponents(key, k.shape[1])  # (n_t, M, 7)
    mono = np.prod(k[None, :, None, :] ** alpha[:, None, :, :], axis=3)  # (n_t, n_k, M)
    mono = np.where(valid[:, None, :], mono, 0.0)
    return np.einsum("tkm,tmw->tkw", mono, coef), H.rad[:, slot, :w]


@dataclass
class TightnessRow:
    """Tightness of one quantity (a joint's q or qd, or a frame's world origin).

    box_ratio: (PZ width over the whole box) / (sampled range), mean / min over intervals (and
    x, y, z); slice_ratio: (PZ slice width 2 r at fixed k) / (sampled spread over t and tracking
    error at that k), mean / min over k samples and intervals. Ratios >= 1 are consistent with
    soundness; ``outside`` counts samples outside the PZ bounds or slices (must be 0).
    pz_width / sampled_width: mean widths [rad, rad/s or m].
    """

    quantity: str
    pz_width: float
    sampled_width: float
    box_ratio_mean: float
    box_ratio_min: float
    slice_ratio_mean: float
    slice_ratio_min: float
    outside: int


def _ratio_stats(pz_w: np.ndarray, samp_w: np.ndarray, floor: float):
    ok = samp_w > floor
    if not np.any(ok):
        return math.nan, math.nan
    r = pz_w[ok] / samp_w[ok]
    return float(r.mean()), float(r.min())


def tightness(device: str = "cpu", n_t: int = 40, nmono: int = 16, n_box: int = 1024, n_k: int = 8,
              n_slice: int = 64, seed: int = 0, q0=LEVEL_TRAY_Q0, qd0=(0.1,) * 7, qdd0=(0.05,) * 7,
              ctx: Optional[BenchContext] = None) -> list:
    """Compare the PZs of one reach computation with sampled true values (Pinocchio FK).

    Per interval: ``n_box`` samples of (k in [-1, 1]^7, t in the interval, position/velocity
    tracking errors within eps_p / eps_v) for the box ratio, and ``n_k`` fixed k with ``n_slice``
    samples of (t, errors) each for the slice ratio. Frames: link frames 1..7 and the contact frame.
    """
    import pinocchio as pin

    from waitr_warp.reachability import reach
    from waitr_warp.reachability.arena import read_arena
    from waitr_warp.kernels import layout as L
    from waitr_warp.model.pinocchio_model import build_model

    device = resolve_device(device)
    cfg = BenchConfig(device=device, q0=tuple(q0), qd0=tuple(qd0), qdd0=tuple(qdd0))
    ctx = ctx if ctx is not None and ctx.device == device else BenchContext(cfg, device)
    m, arm = ctx.model, ctx.arm
    d = reach.make_data(m, n_t, nmono)
    reach.reach(m, d, q0, qd0, qdd0)
    wp.synchronize_device(device)
    H = read_arena(d.arena)
    n_q = m.n_q
    kr = m.kr_np
    edges = reach.interval_times(m, d)

    model = build_model(arm, extended=False)
    data = model.createData()
    jids = [model.getJointId(j.name) for j in arm.robot.joints]
    fid_contact = model.getFrameId("contact")

    def frame_origins(q: np.ndarray) -> np.ndarray:  # (N, n_q) -> (N, 8, 3)
        out = np.empty((q.shape[0], n_q + 1, 3))
        for i, qi in enumerate(q):
            pin.forwardKinematics(model, data, qi)
            for f, jid in enumerate(jids):
                out[i, f] = data.oMi[jid].translation
            out[i, n_q] = pin.updateFramePlacement(model, data, fid_contact).translation
        return out

    rng = np.random.default_rng(seed)
    q0a, qd0a, qdd0a = (np.asarray(x, float) for x in (q0, qd0, qdd0))

    def sample(t_idx: np.ndarray, k: np.ndarray):
        t0, t1 = edges[t_idx, 0], edges[t_idx, 1]
        u = np.clip(rng.uniform(-0.1, 1.1, len(t_idx)), 0.0, 1.0)  # endpoints with some mass
        t = t0 + u * (t1 - t0)
        qdes, qddes = desired_batch(q0a, qd0a, qdd0a, kr, k, t, m.t_f)
        q = qdes + m.eps_p * _extreme_uniform(rng, qdes.shape)
        qd = qddes + m.eps_v * _extreme_uniform(rng, qdes.shape)
        return q, qd

    # box samples: (n_t, n_box)
    tb = np.repeat(np.arange(n_t), n_box)
    kb = _extreme_uniform(rng, (len(tb), n_q))
    qb, qdb = sample(tb, kb)
    pb = frame_origins(qb)
    qb, qdb, pb = qb.reshape(n_t, n_box, n_q), qdb.reshape(n_t, n_box, n_q), pb.reshape(n_t, n_box, n_q + 1, 3)

    # slice samples: (n_t, n_k, n_slice) at n_k fixed k (the first two are corners)
    ks = _extreme_uniform(rng, (n_k, n_q))
    ks[0], ks[1 % n_k] = 1.0, -1.0
    ts = np.repeat(np.arange(n_t), n_k * n_slice)
    kk = np.tile(np.repeat(ks, n_slice, axis=0), (n_t, 1))
    qs, qds = sample(ts, kk)
    ps = frame_origins(qs)
    qs, qds = qs.reshape(n_t, n_k, n_slice, n_q), qds.reshape(n_t, n_k, n_slice, n_q)
    ps = ps.reshape(n_t, n_k, n_slice, n_q + 1, 3)

    def row(name: str, slot: int, vb: np.ndarray, vs: np.ndarray, floor: float) -> TightnessRow:
        # vb: (n_t, n_box, w) samples over the box; vs: (n_t, n_k, n_slice, w) at fixed k
        lo, hi = _pz_bounds(H, slot)
        pz_w = hi - lo
        samp_w = vb.max(axis=1) - vb.min(axis=1)
        tol = 1e-12 * (1.0 + np.abs(vb).max())
        out_box = int(np.sum((vb < lo[:, None, :] - tol) | (vb > hi[:, None, :] + tol)))
        val, rad = _pz_slice(H, slot, ks)  # (n_t, n_k, w), (n_t, w)
        sl_lo = val - rad[:, None, :]
        sl_hi = val + rad[:, None, :]
        out_sl = int(np.sum((vs < sl_lo[:, :, None, :] - tol) | (vs > sl_hi[:, :, None, :] + tol)))
        spread = vs.max(axis=2) - vs.min(axis=2)  # (n_t, n_k, w)
        bm, bmin = _ratio_stats(pz_w, samp_w, floor)
        sm, smin = _ratio_stats(np.broadcast_to(2 * rad[:, None, :], spread.shape), spread, floor)
        ok = samp_w > floor
        return TightnessRow(name, float(pz_w[ok].mean()) if ok.any() else float(pz_w.mean()),
                            float(samp_w[ok].mean()) if ok.any() else float(samp_w.mean()),
                            bm, bmin, sm, smin, out_box + out_sl)

    rows = []
    for j in range(n_q):
        rows.append(row(f"q{j + 1} [rad]", int(L.Q) + j, qb[:, :, j:j + 1], qs[:, :, :, j:j + 1], 1e-12))
    for j in range(n_q):
        rows.append(row(f"qd{j + 1} [rad/s]", int(L.QD) + j, qdb[:, :, j:j + 1], qds[:, :, :, j:j + 1], 1e-12))
    frames = [arm.robot.joints[j].child for j in range(n_q)] + ["contact"]
    for f in range(n_q + 1):
        # components whose sampled range is below 1 um (e.g. the first frame's) are left out of ratios
        rows.append(row(f"p {frames[f]} [m]", int(L.P0) + f, pb[:, :, f, :], ps[:, :, :, f, :], 1e-6))
    return rows


# ------------------------------------------------------------------------------------------------
# printing and the command-line front end (shared by ``waitr bench`` and benchmarks/bench_reach.py)


def _ms(x) -> str:
    return "-" if x is None else f"{1e3 * x:.3f}"


def print_records(records: Sequence[Record], console=None) -> None:
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    if not records:
        console.print("no records")
        return
    tab = Table(title=f"waitr bench: {records[0].device_name}", show_lines=False)
    for col, just in (("stage", "left"), ("device", "left"), ("n_int", "right"), ("nmono", "right"),
                      ("median ms", "right"), ("p10-p90 ms", "right"), ("load s", "right"),
                      ("ref ms", "right"), ("ratio", "right")):
        tab.add_column(col, justify=just, no_wrap=True)
    for r in records:
        tab.add_row(r.stage, r.device, str(r.n_intervals), str(r.nmono), _ms(r.median_s),
                    f"{_ms(r.p10_s)}-{_ms(r.p90_s)}", f"{r.compile_s:.3f}{'*' if r.compiled else ''}",
                    _ms(r.reference_s), "-" if r.ratio is None else (f"{r.ratio:.2f}x" if r.ratio < 10 else f"{r.ratio:.0f}x"))
    console.print(tab)
    console.print(f"{records[0].repeats} repeats; load s: kernel-module load before the first call "
                  "(* = compiled, else from the kernel cache); ref ms: the stage's reference, timed in this "
                  "process; ratio = ref ms / median ms (> 1: the stage is that many times faster)")
    refs = {}
    for r in records:
        if r.reference:
            refs.setdefault(r.reference, []).append(r.stage)
    for ref, stages in refs.items():
        console.print(f"  ref of {', '.join(dict.fromkeys(stages))}: {ref}", style="dim")
    for r in records:
        if "rtf" in r.info:  # the closed_loop stage: real-time factors
            rtf = ", ".join(f"{k} {v:.2f}x" for k, v in r.info["rtf"].items())
            console.print(f"{r.stage}: real-time factor (simulated s / wall s, one core) {rtf}; "
                          f"us/step " + ", ".join(f"{k} {v:.1f}" for k, v in r.info["us_per_step"].items()))
    for r in records:
        if "solver_procs" in r.info:  # planning_batch: the pool's run against the threads' run
            i = r.info
            console.print(f"{r.stage}: {i['solver_procs']} solver processes; certified {i['certified_pool']} "
                          f"(threads {i['certified_threads']}) of {i['nworld']}, same status {i['same_status']}, "
                          f"max |k diff| {i['max_k_diff']:.1e}; last call [ms] "
                          + ", ".join(f"{k} {1e3 * v:.1f}" for k, v in i["last_call_s"].items()))
    for r in records:
        if "kernels_ms" in r.info:  # --kernel-times: time per call of each kernel (CUDA events; CPU wall)
            k = r.info["kernels_ms"]
            tail = f" nworld {r.info['nworld']}" if "nworld" in r.info else ""
            what = "GPU" if str(r.device).startswith("cuda") else "CPU launches"
            console.print(f"{r.stage} n_int {r.n_intervals}{tail}: {what} {sum(k.values()):.3f} ms of "
                          f"{1e3 * r.median_s:.3f} ms wall per call; "
                          + ", ".join(f"{n} {v:.3f}" for n, v in list(k.items())[:8]), style="dim")


def print_tightness(rows: Sequence[TightnessRow], title: str = "tightness", console=None) -> None:
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    tab = Table(title=title)
    for col, just in (("quantity", "left"), ("PZ width", "right"), ("sampled", "right"),
                      ("box ratio", "right"), ("min", "right"), ("slice ratio", "right"),
                      ("min", "right"), ("outside", "right")):
        tab.add_column(col, justify=just, no_wrap=True)

    def f(x):
        return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.2f}"

    for r in rows:
        tab.add_row(r.quantity, f"{r.pz_width:.3g}", f"{r.sampled_width:.3g}", f(r.box_ratio_mean),
                    f(r.box_ratio_min), f(r.slice_ratio_mean), f(r.slice_ratio_min), str(r.outside))
    console.print(tab)
    console.print("box ratio: PZ width over all of K / sampled range; slice ratio: 2 r at fixed k / sampled "
                  "spread over t and tracking error; >= 1 is consistent with soundness; outside must be 0",
                  style="dim")


#: documented ranges of bench's lists and counts (README "Command line"): the planner's term budget (as
#: ``waitr run --nmono``), the scenarios' planner.n_intervals cap (the arena grows linearly in it: 2,000,000
#: intervals would allocate 27 GB), and the solver pool's processes (as ``waitr study --solver-procs``)
NMONO_RANGE = (4, 64)
INTERVALS_RANGE = (1, 1000)
SOLVER_PROCS_RANGE = (0, 256)


def _int_list(s, what: str, rng: tuple | None = None) -> tuple:
    """Comma-separated positive integers, each within ``rng`` (inclusive) when given."""
    from waitr_warp.errors import InputError

    try:
        vals = tuple(int(x) for x in str(s).split(",") if x.strip())
    except ValueError:
        raise InputError("<command line>", what, s, "expected comma-separated integers") from None
    if not vals or any(v < 1 for v in vals):
        raise InputError("<command line>", what, s, "expected positive integers")
    if rng is not None and any(not rng[0] <= v <= rng[1] for v in vals):
        raise InputError("<command line>", what, s, f"each must be in [{rng[0]}, {rng[1]}]")
    return vals


def check_stages(names: Optional[Sequence[str]], device: str) -> None:
    """Named stages exist, and at least one of them runs on ``device`` (else nothing would be timed)."""
    from waitr_warp.errors import InputError

    if not names:
        return
    load_stage_modules()
    unknown = [n for n in names if n not in STAGES]
    if unknown:
        raise InputError("<command line>", "--stages", ",".join(unknown), f"unknown stage; known: {', '.join(STAGES)}")
    if not any(STAGES[n].runs_on(device) for n in names):
        where = "; ".join(f"{n} runs on {', '.join(STAGES[n].devices)} only" for n in names)
        raise InputError("<command line>", "--stages", ",".join(names),
                         f"no stage to run on --device {device}: {where}")


def _blocks(s: str) -> tuple:
    from waitr_warp.errors import InputError

    try:
        out = tuple(int(x) for x in str(s).split(",") if x.strip())
    except ValueError:
        out = ()
    if not out or any(b < 0 or b > 1024 or b % 32 for b in out):
        raise InputError("<command line>", "--block-dim", s, "expected 0 (spread over the SMs) or multiples of 32 up to 1024")
    return out


def _layouts(s: str, device=None) -> tuple:
    """--arena-layout's names, "auto" resolved for ``device`` (interleaved on CUDA, thread on the CPU)."""
    from waitr_warp.errors import InputError
    from waitr_warp.reachability.arena import LAYOUTS, resolve_layout

    out = tuple(x.strip() for x in str(s).split(",") if x.strip())
    bad = [x for x in out if x not in LAYOUTS + ("auto",)]
    if bad or not out:
        raise InputError("<command line>", "--arena-layout", s,
                         f"expected auto or a comma-separated subset of {', '.join(LAYOUTS)}")
    return tuple(dict.fromkeys(resolve_layout(x, device) for x in out))


def _dense_mode(dense_err) -> str:
    from waitr_warp.reachability.reach import dense_mode

    return dense_mode(dense_err)


def run_cli(device: str = "cpu", json_out=None, repeats: int = 20, stages: Optional[str] = None,
            nmono: str = "8", intervals: str = "40,128", ref_repeats: int = 3, ref_intervals: int = 10,
            reference: bool = True, tightness_report: bool = False, tightness_json=None, cold: bool = False,
            console=None, opt_level: Optional[int] = None, nworld: str = "1,16",
            dense_err: str = "", kernel_times: bool = False, solver_procs: int = 0,
            arena_layout: str = "auto", block_dim: str = "0") -> list:
    """Run the benchmark, print the tables, write JSON; returns the records."""
    import sys

    from rich.console import Console

    from waitr_warp.errors import InputError

    console = console or (Console() if sys.stdout.isatty() else Console(width=150))
    if repeats < 1:
        raise InputError("<command line>", "--repeats", repeats, "expected >= 1")
    n_intervals = _int_list(intervals, "--intervals", INTERVALS_RANGE)
    nmonos = _int_list(nmono, "--nmono", NMONO_RANGE)
    nworlds = _int_list(nworld, "--nworld")
    if not SOLVER_PROCS_RANGE[0] <= int(solver_procs) <= SOLVER_PROCS_RANGE[1]:
        raise InputError("<command line>", "--solver-procs", solver_procs,
                         f"must be in [{SOLVER_PROCS_RANGE[0]}, {SOLVER_PROCS_RANGE[1]}] (0: one per core but one)")
    names = [s.strip() for s in stages.split(",") if s.strip()] if stages else None
    check_stages(names, device)
    wp.config.log_level = max(wp.config.log_level, 30)  # warnings only: no banner, no module-load lines
    if opt_level is not None:  # Warp's compiler optimisation level (0-3; default -O3 on CUDA, -O2 on CPU)
        wp.config.optimization_level = int(opt_level)
    wp.init()
    KERNEL_TIMES["on"] = bool(kernel_times)
    if cold:
        console.print(f"fresh kernel cache: {use_fresh_kernel_cache()}", style="dim")
    cfg = BenchConfig(device=device, n_intervals=n_intervals,
                      nmono=nmonos, repeats=repeats, ref_repeats=ref_repeats,
                      ref_intervals=ref_intervals, reference=reference, nworld=nworlds,
                      dense_err=_dense_mode(dense_err), solver_procs=int(solver_procs),
                      layouts=_layouts(arena_layout, device), blocks=_blocks(block_dim))
    records = run_bench(cfg, names, progress=lambda msg: console.print(msg, style="dim"))
    print_records(records, console)
    if json_out:
        write_json(records, json_out)
        console.print(f"wrote {json_out}")
    if tightness_report:
        allrows = {}
        for nm in cfg.nmono:
            n_t = cfg.n_intervals[0]
            rows = tightness(device=cfg.device, n_t=n_t, nmono=nm, q0=cfg.q0, qd0=cfg.qd0, qdd0=cfg.qdd0)
            allrows[f"n_t={n_t},nmono={nm}"] = [asdict(r) for r in rows]
            print_tightness(rows, title=f"tightness: n_t {n_t}, nmono {nm}, {cfg.device} (1024 samples over K "
                            "and 8 k x 64 samples per interval)", console=console)
        if tightness_json:
            Path(tightness_json).write_text(json.dumps(allrows, indent=2) + "\n")
            console.print(f"wrote {tightness_json}")
    return records


def main(argv=None) -> int:
    """argparse front end (``python benchmarks/bench_reach.py``); the same options as ``waitr bench``."""
    from waitr_warp.errors import WaitrError

    p = argparse.ArgumentParser(description="Benchmark the reachability stages (see benchmarks/README.md).")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    p.add_argument("--json", dest="json_out", default=None, help="write the records to this JSON file")
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--stages", default=None, help=f"comma-separated subset of: {', '.join(STAGES)}")
    p.add_argument("--nmono", default="8", help="PZ term budget(s) timed by every stage, e.g. 8 or 8,16")
    p.add_argument("--intervals", default="40,128", help="numbers of time intervals, e.g. 40,128")
    p.add_argument("--ref-repeats", type=int, default=3)
    p.add_argument("--ref-intervals", type=int, default=10, help="FK reference on this many intervals (0: all)")
    p.add_argument("--no-reference", dest="reference", action="store_false")
    p.add_argument("--tightness", dest="tightness_report", action="store_true", default=False,
                   help="also print the tightness table")
    p.add_argument("--no-tightness", dest="tightness_report", action="store_false")
    p.add_argument("--tightness-json", default=None)
    p.add_argument("--cold", action="store_true", help="use an empty kernel cache (compile_s includes compiles)")
    p.add_argument("--opt-level", type=int, default=None, choices=range(4),
                   help="Warp's compiler optimisation level (default: Warp's, -O3 CUDA / -O2 CPU)")
    p.add_argument("--nworld", default="1,16", help="batch size(s) of the batch stage, e.g. 1,16,100")
    p.add_argument("--solver-procs", type=int, default=0,
                   help="planning_batch: IPOPT worker processes (0: one per core but one, at most nworld)")
    p.add_argument("--arena-layout", default="auto",
                   help="arena memory order(s) for rnea+constraints and batch: auto (interleaved on CUDA, thread on the "
                        "CPU), thread, interleaved or both")
    p.add_argument("--block-dim", default="0",
                   help="CUDA block size(s) of the per-interval kernels for rnea+constraints and batch (0: spread over the SMs)")
    p.add_argument("--kernel-times", action="store_true",
                   help="CUDA: GPU time of each kernel per call (Warp activity timing), after each stage")
    a = p.parse_args(argv)
    try:
        run_cli(**vars(a))
    except WaitrError as e:
        print(f"error: {e}")
        return 2
    return 0


# ------------------------------------------------------------------------------------------------
# contact-wrench tightness: PZ slice width at fixed k over the sampled spread (tracking errors sampled)


def desired_batch3(q0, qd0, qdd0, kr, k: np.ndarray, t: np.ndarray, t_f: float):
    """Desired q_d, qd_d, qdd_d (N, n_q) at times t (N,) [s] for parameters k (N, n_q)."""
    from waitr_warp.reference.reach import bernstein_coefficients

    a, c = bernstein_coefficients(q0, qd0, qdd0, t_f)
    s = np.clip(t / t_f, 0.0, 1.0)
    b5, b4, b3 = _bern_basis(s, 5), _bern_basis(s, 4), _bern_basis(s, 3)
    da, dc = 5.0 * np.diff(a, axis=1) / t_f, 5.0 * np.diff(c) / t_f
    dda, ddc = 4.0 * np.diff(da, axis=1) / t_f, 4.0 * np.diff(dc) / t_f
    kk = np.asarray(kr) * k
    return (b5 @ a.T + (b5 @ c)[:, None] * kk, b4 @ da.T + (b4 @ dc)[:, None] * kk,
            b3 @ dda.T + (b3 @ ddc)[:, None] * kk)


def tracked_state(m, q_d, qd_d, qdd_d, e, e_dot):
    """Actual (q, qd) and the passivity references (qd_a, qdd_a) for tracking errors e, e_dot
    (the controller's convention, waitr_warp.tracking.control: e = q_d - q, qd_a = qd_d + K_r e)."""
    return q_d - e, qd_d - e_dot, qd_d + m.k_r * e, qdd_d + m.k_r * e_dot


WRENCH_NAMES = ("f_x", "f_y", "f_z", "n_x", "n_y", "n_z")


def wrench_tightness(V_M: float = 0.001, k_range=math.pi / 72, n_t: int = 40, nmono: int = 8, n_k: int = 8,
                     n_slice: int = 64, seed: int = 0, q0=LEVEL_TRAY_Q0, qd0=(0.1,) * 7, qdd0=(0.05,) * 7,
                     device: str = "cpu", arm=None, dense_err: bool | str = False,
                     sample: str | None = None) -> dict:
    """Contact-wrench PZ slices against the point passivity RNEA, per component.

    For ``n_k`` fixed k (two corners) and every interval, ``n_slice`` samples of (t in the interval,
    tracking errors e, e_dot within eps_p / eps_v, half of them at corners, true parameters inside
    [Delta]): ratio = (slice width 2 r at (interval, k)) / (sampled spread there), mean over
    (interval, k). ``sample`` "box": e, e_dot in their box; "er": e and r = e_dot + K_r e in theirs
    (the controller's guarantee, a subset); default "er" with dense_err "er", else "box". Returns {"ratio": {name: mean}, "ratio_min": {...}, "outside": samples outside}.
    """
    from waitr_warp.reachability import reach
    from waitr_warp.reachability.arena import eval_batch, read_arena
    from waitr_warp.model.dynamics import passivity_rnea_batch
    from waitr_warp.model.robot import ExtendedArm, load_robot
    from waitr_warp.model.uncertainty import sample_params, vertex_params

    arm = arm or ExtendedArm(load_robot())
    m = reach.model_with(arm, k_range=k_range, V_M=V_M, device=resolve_device(device))
    d = reach.make_data(m, n_t, nmono, dense_err=dense_err)
    reach.reach_all(m, d, q0, qd0, qdd0)
    H = read_arena(d.arena)
    rng = np.random.default_rng(seed)
    n_q = m.n_q
    ks = _extreme_uniform(rng, (n_k, n_q))
    ks[0], ks[1 % n_k] = 1.0, -1.0
    ti = np.repeat(np.arange(n_t), n_k * n_slice)
    ki = np.tile(np.repeat(np.arange(n_k), n_slice), n_t)
    k = ks[ki]
    edges = reach.interval_times(m, d)
    u = np.clip(rng.uniform(-0.1, 1.1, len(ti)), 0.0, 1.0)
    t = edges[ti, 0] + u * (edges[ti, 1] - edges[ti, 0])
    q_d, qd_d, qdd_d = desired_batch3(q0, qd0, qdd0, m.kr_np, k, t, m.t_f)
    sample = sample or ("er" if reach.dense_mode(dense_err) == "er" else "box")
    e = m.eps_p * _extreme_uniform(rng, q_d.shape)
    if sample == "er":
        ed = m.k_r * m.eps_p * _extreme_uniform(rng, q_d.shape) - m.k_r * e  # r - K_r e, |r| <= K_r eps_p
    elif sample == "box":
        ed = m.eps_v * _extreme_uniform(rng, q_d.shape)
    else:
        raise ValueError(f"sample must be box or er, got {sample!r}")
    iv = m.intervals
    pool = [sample_params(iv, rng) for _ in range(50)] + [vertex_params(iv, rng) for _ in range(50)]
    pick = rng.integers(0, len(pool), size=len(ti))
    mass = np.stack([p.mass for p in pool])[pick]
    com = np.stack([p.com for p in pool])[pick]
    inert = np.stack([p.inertia for p in pool])[pick]
    _, wr = passivity_rnea_batch(arm, mass, com, inert, *tracked_state(m, q_d, qd_d, qdd_d, e, ed))
    vf, rf = eval_batch(H, ti, reach.L.WOF, k)
    vn, rn = eval_batch(H, ti, reach.L.WON, k)
    val, rad = np.concatenate([vf, vn], 1), np.concatenate([rf, rn], 1)
    outside = int((np.abs(wr - val) > rad + 1e-9).sum())
    g = ti * n_k + ki
    ng = n_t * n_k
    hi = np.full((ng, 6), -np.inf)
    lo = np.full((ng, 6), np.inf)
    np.maximum.at(hi, g, wr)
    np.minimum.at(lo, g, wr)
    width = np.zeros((ng, 6))
    width[g] = 2.0 * rad
    r = width / np.maximum(hi - lo, 1e-12)
    return {"ratio": {n: float(r[:, c].mean()) for c, n in enumerate(WRENCH_NAMES)},
            "ratio_min": {n: float(r[:, c].min()) for c, n in enumerate(WRENCH_NAMES)},
            "width": {n: float(width[:, c].mean()) for c, n in enumerate(WRENCH_NAMES)},
            "spread": {n: float((hi - lo)[:, c].mean()) for c, n in enumerate(WRENCH_NAMES)},
            "outside": outside, "eps_p": m.eps_p, "eps_v": m.eps_v, "flags": d.flags()}
