"""The bench's stage registry, records, settings and shared context, and the loop that runs the stages
(stages: see :mod:`waitr_warp.bench`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from importlib import import_module
from typing import Callable, Optional, Sequence

from waitr_warp.bench.timing import Timing, device_name, resolve_device
from waitr_warp.options import PLANNER, REACH_NMONO

# modules that register stages at import (besides waitr_warp.bench.reach, which the package imports); later
# issues append theirs
STAGE_MODULES: list[str] = [
    "waitr_warp.bench.planning",
    "waitr_warp.bench.candidates",
    "waitr_warp.bench.loop",
    "waitr_warp.bench.gpu_loop",
]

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
    processes of ``planning_batch`` (0: one per core but one, at most nworld); solver: its NLP
    solver ("ipopt" or "device": the device solver, IPOPT on the same batch beside it); candidates: M of the
    ``candidates`` stage; layouts: arena memory
    orders timed by ``rnea+constraints`` and ``batch`` (reachability.arena.LAYOUTS); blocks: their
    CUDA block sizes (0: spread over the SMs, reach.block_dim);
    q0 [rad], qd0 [rad/s], qdd0 [rad/s^2]: initial desired state (a level-tray pose, moving).
    """

    device: str = "cpu"
    n_intervals: tuple = (40, 128)
    nmono: tuple = (REACH_NMONO,)  # make_data's own default: the stages time the reach layer
    repeats: int = 20
    warmup: int = 2
    ref_repeats: int = 3
    ref_intervals: int = 10
    reference: bool = True
    nworld: tuple = (1, 16)
    q0: tuple = LEVEL_TRAY_Q0
    qd0: tuple = (0.1,) * 7
    qdd0: tuple = (0.05,) * 7
    error_layer: str = PLANNER.error_layer
    solver_procs: int = 0
    solver: str = PLANNER.solver
    candidates: tuple = (256,)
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

            d = make_data(self.model, n_t, nmono, error_layer=self.cfg.error_layer, layout=layout, block=block)
            set_initial_state(self.model, d, self.cfg.q0, self.cfg.qd0, self.cfg.qdd0)
            self._data[key] = d
        return self._data[key]

    def record(
        self,
        stage: str,
        n_t: int,
        nmono: int,
        timing: "Timing",
        compile_s: float,
        compiled: bool,
        reference: Optional[str] = None,
        reference_s: Optional[float] = None,
        **info,
    ) -> Record:
        ratio = None if reference_s is None else reference_s / timing.median
        if timing.kernels:
            info = {**info, "kernels_ms": timing.kernels}
        return Record(
            stage,
            self.device,
            self.device_name,
            n_t,
            nmono,
            timing.median,
            timing.p10,
            timing.p90,
            timing.repeats,
            compile_s,
            compiled,
            reference,
            reference_s,
            ratio,
            dict(info),
        )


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
        STAGES[name] = Stage(
            name, fn, description or (fn.__doc__ or "").strip().split("\n")[0], None if devices is None else tuple(devices)
        )
        return fn

    return deco


def load_stage_modules():
    for mod in STAGE_MODULES:
        import_module(mod)


def stages_help() -> str:
    """``--stages`` help: every registered stage with its description (and device, where limited)."""
    load_stage_modules()
    parts = [
        f"{s.name}: {s.description}{' (' + ', '.join(s.devices).upper() + ' only)' if s.devices else ''}"
        for s in STAGES.values()
    ]
    return "Comma-separated stages: " + "; ".join(parts) + ". [default: all that run on the device]"


def run_bench(cfg: BenchConfig, stages: Optional[Sequence[str]] = None, progress: Optional[Callable] = None) -> list:
    """Run the named stages (default: all registered that run on the device); list of Records."""
    load_stage_modules()
    device = resolve_device(cfg.device)
    names = list(stages) if stages else [s.name for s in STAGES.values() if s.runs_on(device)]
    unknown = [n for n in names if n not in STAGES]
    if unknown:
        from waitr_warp.errors import InputError

        raise InputError("<command line>", "--stages", ",".join(unknown), f"unknown stage; known: {', '.join(STAGES)}")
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
