"""Checks of command-line values, run before any expensive work starts.

Each check raises :class:`~waitr_warp.errors.InputError` naming the option and the value, which the
command line prints as one line ``error: <command line>: --opt = value: reason`` (exit code 2).
"""

from __future__ import annotations

import math
import os
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path

from waitr_warp.errors import InputError

CLI = "<command line>"

# documented caps (README "Command line")
MAX_WORKERS = 256
MAX_RANDOM_WORLDS = 100_000
MAX_ITERATIONS = 100_000
SIM_TIMESTEP = 0.001  # [s]: the MuJoCo step of every simulation (waitr_warp.sim)
MIN_SIM_STEPS = 10  # a simulated duration (t_plan, t_final, demo --seconds) is at least this many steps
#: V_M [J], inclusive: the same range as controller.V_M in a scenario. At 1e-9 J the tracking bounds are
#: eps_p = sqrt(2 V_M / sigma_m) / K_r = 3.2e-6 rad and eps_v = 3.2e-5 rad/s (sigma_m 8.03, K_r 5): one 1 ms
#: step of a joint at the rest speed (1e-2 rad/s) moves it 1e-5 rad, more than eps_p; below that the bound
#: is breached by the simulation's own resolution, and eps**2 nears float64's underflow for far smaller V_M.
V_M_RANGE = (1e-9, 1.0)
#: the protocol's goal test (waitr_warp.trials.protocol): every joint within GOAL_TOLERANCE [rad] of the goal
#: (max norm, wrapped) at rest, a joint speed at most REST_SPEED [rad/s]; here, below the scenario parser,
#: whose [planner] goal_tolerance defaults to it
GOAL_TOLERANCE = math.pi / 30
REST_SPEED = 1e-2
#: smallest goal tolerance [rad]: one simulation step at the rest speed (REST_SPEED 1e-2 rad/s x 1 ms) moves a
#: joint 1e-5 rad, so a tighter goal test cannot tell "at the goal" from "still moving"
GOAL_TOLERANCE_MIN = 1e-5
#: largest |joint angle| accepted in a start or goal [rad]: the ulp of 1e4 is 1.8e-12 rad, so wrapping a
#: continuous joint to (-pi, pi] still keeps the angle to ~1e-12 rad; beyond, wrapping is meaningless
Q_ABS_MAX = 1e4


def int_range(flag: str, value, lo: int | None = None, hi: int | None = None):
    """``value`` (an int or None) within [lo, hi]; None passes."""
    if value is None:
        return None
    if lo is not None and value < lo:
        raise InputError(CLI, flag, value, f"must be >= {lo}")
    if hi is not None and value > hi:
        raise InputError(CLI, flag, value, f"must be <= {hi}")
    return value


def float_range(flag: str, value, lo: float | None = None, hi: float | None = None, lo_open: bool = False, unit: str = ""):
    """``value`` (a float or None) finite and within [lo, hi] ((lo, hi] with ``lo_open``); None passes."""
    if value is None:
        return None
    if not math.isfinite(value):
        raise InputError(CLI, flag, value, "must be a finite number")
    u = f" {unit}" if unit else ""
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise InputError(CLI, flag, value, f"must be {'>' if lo_open else '>='} {lo:g}{u}")
    if hi is not None and value > hi:
        raise InputError(CLI, flag, value, f"must be <= {hi:g}{u}")
    return value


def resolve_device(device: str, flag: str = "--device") -> str:
    """'cpu', 'cuda' or 'cuda:N' -> the Warp device alias; a clear error when CUDA is missing.

    CUDA is only probed when it was asked for, so a CPU run prints no CUDA warning."""
    base, _, idx = device.partition(":")
    if base not in ("cpu", "cuda") or (base == "cpu" and idx) or (idx and not idx.isdigit()):
        raise InputError(CLI, flag, device, "expected cpu, cuda or cuda:N")
    if base == "cpu":
        quiet_warp_init()
        return "cpu"
    import warp as wp

    with _native_output_silenced():  # Warp's own "could not load the CUDA driver" line: ours says it
        available = wp.is_cuda_available()
    if not available:
        raise InputError(CLI, flag, device, "no CUDA device on this machine (use --device cpu)")
    announce_compiles()
    n = wp.get_cuda_device_count()
    if idx and int(idx) >= n:
        raise InputError(CLI, flag, device, f"this machine has {n} CUDA device(s): cuda:0 ... cuda:{n - 1}")
    return f"cuda:{idx or 0}"


def quiet_warp_init():
    """Initialise Warp for CPU work without its CUDA-driver warning (CUDA was not asked for)."""
    import warp as wp

    wp.config.quiet = True
    with _native_output_silenced():
        wp.init()
    announce_compiles()


COMPILE_NOTE = "compiling Warp kernels (first run on this machine, ~40 s; cached afterwards in {cache})"


def announce_compiles(stream=None):
    """Print :data:`COMPILE_NOTE` to stderr once per process, when Warp is about to compile a kernel
    module (a kernel-cache miss: Warp's ``build_cpu``/``build_cuda`` run only then). Idempotent."""
    import sys

    import warp as wp
    from warp._src import build

    if getattr(build, "_waitr_announced", False):
        return
    said = []

    def wrap(fn):
        def compile_announced(*args, **kw):
            if not said:
                said.append(True)
                out = stream or sys.stderr
                print(COMPILE_NOTE.format(cache=wp.config.kernel_cache_dir), file=out, flush=True)
            return fn(*args, **kw)

        return compile_announced

    build.build_cpu, build.build_cuda = wrap(build.build_cpu), wrap(build.build_cuda)
    build._waitr_announced = True


@contextmanager
def _native_output_silenced():
    """Send file descriptors 1 and 2 to /dev/null meanwhile (messages printed by native code)."""
    import sys

    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()
        except (AttributeError, ValueError, OSError):
            pass
    saved = []
    try:
        null = os.open(os.devnull, os.O_WRONLY)
    except OSError:
        null = None
    for fd in (1, 2) if null is not None else ():
        try:
            saved.append((fd, os.dup(fd)))
            os.dup2(null, fd)
        except OSError:
            pass
    if null is not None:
        os.close(null)
    try:
        yield
    finally:
        for fd, keep in saved:
            os.dup2(keep, fd)
            os.close(keep)


def _nearest_existing(p: Path) -> Path:
    p = p.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


#: pseudo file systems: nothing a command writes belongs there (os.access may say writable)
_PSEUDO_FS = (Path("/proc"), Path("/sys"))


def _writable_folder(base: Path) -> str | None:
    """Why files cannot be created in the existing folder ``base`` (None: they can).

    A real test, not only ``os.access`` (which says yes to root in a read-only folder): a folder
    without any write bit counts as read-only whoever runs, and a probe file is created and
    removed there (which catches read-only mounts)."""
    resolved = base.resolve()
    for pseudo in _PSEUDO_FS:
        if resolved == pseudo or pseudo in resolved.parents:
            return f"{pseudo} is a pseudo file system; choose a path in a normal folder"
    if not os.access(resolved, os.W_OK | os.X_OK):
        return f"cannot write into {base} (no write permission)"
    if not resolved.stat().st_mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH):
        return f"cannot write into {base} (a read-only folder: mode {stat.S_IMODE(resolved.stat().st_mode):o})"
    try:
        fd, probe = tempfile.mkstemp(prefix=".waitr-probe-", dir=resolved)
    except OSError as e:
        return f"cannot write into {base} ({e.strerror or e})"
    os.close(fd)
    try:
        os.unlink(probe)
    except OSError:
        pass
    return None


def out_file(flag: str, path: Path | None, suffixes: tuple[str, ...] | None = None) -> Path | None:
    """An output file that can be written: not a folder, its folder creatable and writable (checked
    by creating a probe file in the nearest existing folder); nothing is created."""
    if path is None:
        return None
    path = Path(path)
    if str(path) in ("", ".") or path.is_dir():
        raise InputError(CLI, flag, str(path), "is a folder; expected a file name")
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise InputError(CLI, flag, str(path), f"expected a {' or '.join(suffixes)} file")
    if path.exists() and not path.is_file():  # a device or a pipe (/dev/null, /dev/stdout): written in place
        if not os.access(path, os.W_OK):
            raise InputError(CLI, flag, str(path), "cannot be written (not a regular file)")
        return path
    base = _nearest_existing(path.parent)
    if not base.is_dir():
        raise InputError(CLI, flag, str(path), f"{base} is a file, not a folder")
    if path.exists() and (
        not os.access(path, os.W_OK) or not path.stat().st_mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH)
    ):
        raise InputError(CLI, flag, str(path), "exists and is read-only")
    why = _writable_folder(base)
    if why:
        raise InputError(CLI, flag, str(path), why)
    return path


def out_dir(flag: str, path: Path) -> Path:
    """An output folder: an existing folder, or one that can be created (not an existing file), where
    files can be written (a probe file in the nearest existing folder); nothing is created."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(CLI, flag, str(path), "is a file; expected a folder")
    base = _nearest_existing(path)
    if not base.is_dir():
        raise InputError(CLI, flag, str(path), f"{base} is a file, not a folder")
    why = _writable_folder(base)
    if why:
        raise InputError(CLI, flag, str(path), why)
    return path


def in_dir(flag: str, path: Path | None) -> Path | None:
    """An input folder that exists."""
    if path is None:
        return None
    path = Path(path)
    if not path.exists():
        raise InputError(CLI, flag, str(path), "folder not found")
    if not path.is_dir():
        raise InputError(CLI, flag, str(path), "is a file; expected a folder of .toml/.csv worlds")
    return path
