"""The Monte Carlo study (WAITR Table II): every method on every world, physics-measured outcomes.

Trials are independent: each writes ``OUT/trials/<world>__<method>.json`` when it finishes, so an
interrupted study resumes by skipping the trials already on disk. At the end the study writes
``OUT/summary.json`` (per method: trials, outcome counts, violations by kind, planning
time median/p95/max over all iterations), ``OUT/trials.csv`` and plots (``outcomes.png``,
``planning_time.png``, ``max_slip.png``).

Backends: "local" runs trials in this process (workers = 1) or in worker processes (see
:func:`run_study`); "ray" sends the same trial function to a Ray cluster (address from the usual
RAY_ADDRESS / ray.init settings).

Faults: a trial that raises, whose worker process dies (killed, out of memory, a crash in native
code) or that overruns ``trial_timeout`` is written as outcome "error" with ``error`` = {"kind":
"exception" | "worker_crashed" | "trial_timeout", "detail"} (after ``retries`` reruns for the
last two); the other trials go on. ``summarize`` counts errors apart from goals, safe stops and
violations. Deleting an error's trial file reruns it on resume.

Drivers (:data:`DRIVERS`; every trial is :func:`waitr_warp.trials.run.trial_logic`, each driver only
answers its requests): :func:`run_study` runs one trial per worker process (or Ray task), its own
planner: the reference; the default of ``waitr study`` is
:func:`waitr_warp.trials.service.run_service_study`: trials advance independently in actor processes and
their plans are batched (by one planning service, or on a CPU-only host by each actor over its own trials);
:func:`waitr_warp.trials.lockstep.run_lockstep_study` plans every live trial in one batched call per
iteration (the driver of the batched GPU simulator). All write the same records, with ``driver`` set.

Simulator: ``waitr study --sim auto`` asks :func:`waitr_warp.trials.service.pick_sim` (measured rates:
MuJoCo C on a CPU-only host). MuJoCo C runs each trial in its own world (parallel over workers);
MuJoCo-Warp steps all worlds of a method together in one batch (:func:`run_batched`), the trials'
planning iterations running between the batched steps.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from waitr_warp.errors import InputError, WaitrError
from waitr_warp.options import PLANNER
from waitr_warp.sim.monitor import SLIP_THRESHOLD
from waitr_warp.trials.protocol import OUTCOMES, method_protocol
from waitr_warp.trials.run import VIOLATION_KINDS, TrialConfig, plan_timing_fields

METHODS = ("waitr+sl", "waitr+graph", "armour+graph")
#: the study drivers (waitr study --driver): service (waitr_warp.trials.service), lockstep
#: (waitr_warp.trials.lockstep), process (run_study: one trial per worker process, the reference)
DRIVERS = ("service", "lockstep", "process")
#: the driver of --driver auto on the local backend with MuJoCo C, per planner device (measured,
#: docs/service.md: on a CPU-only host one trial per process beat batching the trials of a process)
DEFAULT_DRIVER = {"cuda": "service", "cpu": "process"}


def default_driver(device: str) -> str:
    """The driver ``waitr study --driver auto`` runs for planner device ``device`` (local backend, MuJoCo C)."""
    return DEFAULT_DRIVER["cuda" if str(device).startswith("cuda") else "cpu"]


PLANNERS = ("waitr", "armour", "not")  # "not": the NoT reactive controller (waitr_warp.trials.reactive)


def parse_methods(text: str) -> list[tuple[str, str]]:
    out = []
    for item in [s.strip() for s in text.split(",") if s.strip()]:
        planner, _, hlp = item.partition("+")
        if not ((planner in PLANNERS and hlp in ("sl", "graph")) or (planner == "armtd" and hlp in ("sl", "rrt"))):
            raise InputError(
                "<cli>",
                "--methods",
                item,
                "expected planner+hlp with planner waitr|armour|not, hlp sl|graph, or armtd+sl|armtd+rrt",
            )
        if (planner, hlp) in out:
            raise InputError("<command line>", "--methods", text, f"{item} given twice (each trial would count twice)")
        out.append((planner, hlp))
    if not out:
        raise InputError("<cli>", "--methods", text, "no method given")
    return out


def world_files(folder: Path) -> list[Path]:
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "--worlds", str(folder), "not a folder")
    files = sorted([p for p in folder.iterdir() if p.suffix.lower() in (".toml", ".csv") and p.is_file()])
    if not files:
        raise InputError(folder, "--worlds", str(folder), "no .toml or .csv worlds in it")
    stems = {}
    for p in files:
        if p.stem in stems:
            raise InputError(
                folder,
                "--worlds",
                str(folder),
                f"{stems[p.stem].name} and {p.name} have the same world name (trial records are named after the file stem)",
            )
        stems[p.stem] = p
    return files


def _trial_name(world_name: str, planner: str, hlp: str) -> str:
    return f"{world_name}__{planner}+{hlp}"


def world_source(spec: dict) -> str:
    """Where a spec's world comes from: the file (absolute path and content hash) or the random index."""
    if spec.get("path"):
        import hashlib

        p = Path(spec["path"])
        try:
            digest = hashlib.sha256(p.read_bytes()).hexdigest()[:16]
        except OSError:
            digest = "unreadable"
        return f"file {p.resolve()} sha256:{digest}"
    if "index" in spec:
        return f"random world {spec['index']} of seed {spec['seed']}"
    return f"world {spec['world']}"


def trial_config(spec: dict) -> dict:
    """The full configuration of one trial, stored in its record: the TrialConfig fields, the method
    and the world source. A resumed study compares it with the record on disk."""
    return {**spec["cfg"], "method": spec["method"], "world_source": world_source(spec)}


def write_result(spec: dict, res: dict):
    """Write trial record ``res`` (with the spec's config) to ``spec["out"]``, atomically (process and lockstep drivers)."""
    res["config"] = trial_config(spec)
    out = Path(spec["out"])
    tmp = out.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(json.dumps(res, indent=1))
    os.replace(tmp, out)  # atomic: a killed trial leaves no half-written result


def _differences(old: dict | None, new: dict) -> list[str]:
    if not isinstance(old, dict):
        return ["config (not recorded: an older record)"]
    if "solver" not in old and "hessian" in old:  # a record from before the device solver: IPOPT's
        old = {**old, "solver": PLANNER.solver}
    return [
        f"{k} {old.get(k, '<missing>')!r} -> {new.get(k, '<missing>')!r}"
        for k in sorted(set(old) | set(new))
        if old.get(k, "<missing>") != new.get(k, "<missing>")
    ]


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_count(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _num_or_none(v) -> bool:
    return v is None or _is_num(v)


#: the fields of a trial record the study's table, CSV and plots read: (field, test, what it must be)
RECORD_FIELDS = (
    ("world", lambda v: isinstance(v, str), "a string"),
    ("method", lambda v: isinstance(v, str), "a string"),
    ("outcome", lambda v: v in OUTCOMES, f"one of {', '.join(OUTCOMES)}"),
    ("iterations", _is_count, "an integer >= 0"),
    ("braking_iterations", _is_count, "an integer >= 0"),
    (
        "violations",
        lambda v: isinstance(v, list) and all(isinstance(x, dict) and isinstance(x.get("kind"), str) for x in v),
        "a list of {kind, ...} tables",
    ),
    ("max_slip_m", _num_or_none, "a finite number or null"),
    ("max_tilt_rad", _num_or_none, "a finite number or null"),
    ("goal_distance_rad", _num_or_none, "a finite number or null"),
    ("wall_time_s", _num_or_none, "a finite number or null"),
    (
        "planning_time_s",
        lambda v: isinstance(v, dict) and all(_num_or_none(v.get(k)) for k in ("median", "p95", "max")),
        "a table {median, p95, max} of numbers or null",
    ),
)


def check_record(rec, path: Path, spec: dict | None = None) -> None:
    """A trial record read back on resume holds what the study reads from it, of the right types
    (InputError naming the file and the field; delete the file to run that trial again)."""
    fix = "delete the file to run that trial again"
    if not isinstance(rec, dict):
        raise InputError(path, "record", f"<{type(rec).__name__}>", f"expected a JSON object; {fix}")
    for fld, ok, what in RECORD_FIELDS:
        if fld not in rec:
            raise InputError(path, fld, None, f"missing from the trial record; {fix}")
        if not ok(rec[fld]):
            raise InputError(path, fld, rec[fld], f"expected {what}; {fix}")
    times = rec.get("planning_times_s", [])
    if not (isinstance(times, list) and all(_is_num(t) for t in times)):
        raise InputError(path, "planning_times_s", times, f"expected a list of finite numbers; {fix}")
    err = rec.get("error")
    if err is not None and not (isinstance(err, dict) and isinstance(err.get("kind", ""), str)):
        raise InputError(path, "error", err, f"expected null or a table {{kind, time, detail}}; {fix}")
    if spec is not None:
        for fld in ("world", "method"):
            if rec[fld] != spec[fld]:
                raise InputError(path, fld, rec[fld], f"this record's file is for {fld} {spec[fld]!r}; {fix}")


def resume(specs: list[dict], rerun: bool = False) -> tuple[int, int]:
    """Check the trial records already on disk against these specs, before any trial starts.

    A record whose stored configuration differs from its spec's (other --max-iterations, --v-m,
    --device, world file contents, ...) is refused with one InputError naming the differing fields,
    or, with ``rerun``, deleted so that the trial runs again. Unreadable records also count as
    differing. Returns (trials already done and kept, trials to re-run)."""
    changed = []
    done = 0
    for s in specs:
        out = Path(s["out"])
        if not out.exists():
            continue
        try:
            rec = json.loads(out.read_text())
            diff = _differences(rec.get("config"), trial_config(s))
        except (OSError, ValueError, AttributeError):
            diff = ["record (unreadable)"]
        if diff:
            changed.append((s, diff))
        else:
            check_record(rec, out, s)
            done += 1
    if changed and not rerun:
        fields = sorted({x.split(" ")[0] for _, diffs in changed for x in diffs})
        s, diff = changed[0]
        out_dir = Path(s["out"]).parent.parent
        raise InputError(
            "<command line>",
            "--out",
            str(out_dir),
            f"{len(changed)} trial record(s) there were run with other settings "
            f"({', '.join(fields)}; e.g. {s['world']} {s['method']}: {'; '.join(diff)}); "
            "use a new --out, or --rerun to run those trials again",
        )
    for s, _ in changed:
        Path(s["out"]).unlink()
    for folder in {Path(s["out"]).parent for s in specs}:
        remove_stale_tmp(folder)
    return done, len(changed)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_tmp(folder: Path) -> list[Path]:
    """Delete the half-written records (``<trial>.<pid>.tmp``, see write_result) whose writer process
    is gone (a worker of a killed study can end between its write and its rename); returns them."""
    gone = []
    for f in Path(folder).glob("*.tmp"):
        pid = f.suffixes[-2][1:] if len(f.suffixes) >= 2 else ""
        if pid.isdigit() and not _alive(int(pid)):
            f.unlink(missing_ok=True)
            gone.append(f)
    return gone


def error_record(spec: dict, kind: str, detail: str, started_at: float | None = None, **extra) -> dict:
    """The result of a trial that produced none: outcome "error", why, and empty measurements."""
    cfg = spec.get("cfg", {})
    rec = {
        "world": spec["world"],
        "method": spec["method"],
        "planner": cfg.get("planner"),
        "hlp": cfg.get("hlp"),
        "device": cfg.get("device"),
        "outcome": "error",
        "error": {"kind": kind, "time": None, "detail": detail},
        "violations": [],
        "iterations": 0,
        "braking_iterations": 0,
        "stop_reason": f"{kind}: {detail}",
        **plan_timing_fields([]),
        "planning_breakdown_median_s": {},
        "max_slip_m": None,
        "max_tilt_rad": None,
        "max_gap_m": None,
        "max_tracking_error_rad": None,
        "max_tracking_velocity_error_rad_s": None,
        "goal_distance_rad": None,
        "sim_time_s": None,
        "wall_time_s": 0.0 if started_at is None else time.time() - started_at,
        "started_at": started_at,
        "pid": os.getpid(),
    }
    rec.update(extra)
    return rec


def run_one(spec: dict, write: bool = True) -> dict:
    """Run one trial from a picklable spec (world source or random index, method, config).

    Writes (``write``) and returns its result; a trial that raises gives an "error" record (kind "exception",
    the exception in ``detail``) instead of an exception, so one bad trial stops no study.
    """
    started_at = time.time()
    try:
        res = _run_one(spec)
    except Exception as e:  # noqa: BLE001 - recorded, with its reason, as the trial's outcome
        import traceback

        tb = traceback.extract_tb(e.__traceback__)
        where = f" ({tb[-1].filename}:{tb[-1].lineno})" if tb else ""
        res = error_record(spec, "exception", f"{type(e).__name__}: {e}{where}", started_at)
    res["world"] = spec["world"]
    res["method"] = spec["method"]
    res.setdefault("driver", "process")
    res["started_at"] = started_at  # wall clock [s since epoch] and process: tell reruns apart on resume
    res["pid"] = os.getpid()
    if write:
        write_result(spec, res)
    return res


def quiet_warp(device: str) -> None:
    """Warp without per-module load lines (and, for a CPU study, without the CUDA warning)."""
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING  # no per-module load lines
    if str(device).startswith("cpu"):
        from waitr_warp.checks import quiet_warp_init

        quiet_warp_init()  # no CUDA warning in a CPU study's worker processes


def _run_one(spec: dict) -> dict:
    quiet_warp(spec["cfg"].get("device", "cpu"))
    if spec["cfg"].get("planner") == "armtd":  # ARMTD on the Fetch: its scenes and trial loop
        from waitr_warp.armtd.run import run_spec

        return run_spec(spec)
    from waitr_warp.scenes.scenario import load_scenario
    from waitr_warp.scenes.worlds import generate_world
    from waitr_warp.trials.run import run_trial

    if spec.get("path"):
        world = load_scenario(spec["path"])
    else:
        world = generate_world(spec["index"], spec["seed"])
        world.name = spec["world"]
    cfg = TrialConfig(**spec["cfg"])
    if cfg.planner == "not":
        from waitr_warp.trials.reactive import run_not_trial

        return run_not_trial(world, cfg)
    return run_trial(world, cfg)


def exit_with_parent(parent_pid: int, period: float = 0.5):
    """Pool-worker initializer: end this worker as soon as the study process is gone.

    A killed study (SIGKILL or SIGTERM of the main process only) would otherwise leave its workers
    finishing their current trials, which a prompt rerun would then run a second time.
    """
    import threading

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(period)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


STARTED = ("started",)  # a worker's acknowledgement that it has begun the spec it was sent
STARTUP_GRACE_S = 120.0  # [s] allowed for a new worker process to start (spawn + imports) before its first trial


def _worker_main(conn, parent_pid: int, trial_fn):
    """A study worker: runs the specs the study sends over ``conn`` until it sends None or goes."""
    from waitr_warp.interrupt import ignore_sigint

    ignore_sigint()  # Ctrl-C is the study process's to handle (waitr_warp.interrupt)
    exit_with_parent(parent_pid)
    while True:
        try:
            spec = conn.recv()
        except (EOFError, OSError):
            return
        if spec is None:
            return
        try:
            conn.send(STARTED)  # the trial's clock starts now, not while this process was starting
        except (BrokenPipeError, OSError):
            return
        res = trial_fn(spec)
        try:
            conn.send(res)
        except (BrokenPipeError, OSError):
            return


def death_reason(proc) -> str:
    """Why a worker process ended without a result: the signal that killed it or its exit code."""
    import signal

    code = proc.exitcode
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = "unknown"
        return f"worker process {proc.pid} died from signal {-code} ({name})"
    return f"worker process {proc.pid} exited with code {code} without a result"


def _run_workers(todo: list[dict], workers: int, trial_fn, on_result, retries: int, trial_timeout: float | None):
    """Run ``todo`` on ``workers`` spawned processes, one trial per process at a time.

    Each worker holds one trial, so a worker that dies is known by its trial: that trial is run
    again (at most ``retries`` times) or written as an "error" record ("worker_crashed", or
    "trial_timeout" for one killed after ``trial_timeout`` seconds), a new worker takes its place,
    and the other workers go on undisturbed. Workers end with the study (``exit_with_parent``).
    """
    import multiprocessing as mp
    from multiprocessing.connection import wait

    from waitr_warp.interrupt import children_ignore_sigint

    ctx = mp.get_context("spawn")
    queue = list(todo)
    attempts: dict[str, int] = {}
    idle, busy, everyone = [], {}, []  # busy: conn -> (proc, spec, started, deadline)

    def start():
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_worker_main, args=(child, os.getpid(), trial_fn), daemon=True, name="waitr-study-worker")
        with children_ignore_sigint():
            proc.start()
        child.close()
        everyone.append((proc, parent))
        return proc, parent

    def lost(proc, conn, spec, started, why, kind):
        conn.close()
        proc.join(5)  # reaped first: its exit code (the signal) is known only then
        if why is None:
            why = death_reason(proc)
        if Path(spec["out"]).exists():  # it died after its result was written: that result stands
            on_result(json.loads(Path(spec["out"]).read_text()))
            return
        n = attempts[spec["out"]] = attempts.get(spec["out"], 0) + 1
        if n <= retries:
            queue.insert(0, spec)
            return
        detail = why + (f" (after {n} attempts)" if n > 1 else "")
        rec = error_record(spec, kind, detail, started_at=started, attempts=n)
        write_result(spec, rec)
        on_result(rec)

    try:
        for _ in range(min(workers, len(queue))):
            idle.append(start())
        while queue or busy:
            while idle and queue:
                proc, conn = idle.pop()
                if not proc.is_alive():
                    conn.close()
                    idle.append(start())
                    continue
                spec = queue.pop(0)
                try:
                    conn.send(spec)
                except (BrokenPipeError, OSError):  # died idle: the spec was never started
                    queue.insert(0, spec)
                    conn.close()
                    idle.append(start())
                    continue
                now = time.time()
                busy[conn] = (proc, spec, now, None if trial_timeout is None else now + trial_timeout + STARTUP_GRACE_S)
            if not busy:
                if queue and not idle:
                    idle.append(start())
                continue
            timeout = None
            if trial_timeout is not None:
                timeout = max(0.0, min(dl for *_, dl in busy.values()) - time.time())
            ready = wait(list(busy) + [b[0].sentinel for b in busy.values()], timeout=timeout)
            for conn, (proc, spec, started, deadline) in list(busy.items()):
                res = None
                if conn in ready or proc.sentinel in ready:
                    try:
                        if conn.poll():
                            res = conn.recv()
                    except (EOFError, OSError):
                        res = None
                    if res == STARTED:  # the trial began: its clock starts now
                        now = time.time()
                        busy[conn] = (proc, spec, now, None if trial_timeout is None else now + trial_timeout)
                        continue
                    del busy[conn]
                    if res is not None:
                        on_result(res)
                        idle.append((proc, conn))
                    else:
                        lost(proc, conn, spec, started, None, "worker_crashed")
                elif deadline is not None and time.time() >= deadline:
                    del busy[conn]
                    proc.kill()
                    lost(proc, conn, spec, started, f"killed after {trial_timeout:g} s (trial_timeout)", "trial_timeout")
                else:
                    continue
                if queue and len(idle) + len(busy) < min(workers, len(queue) + len(busy)):
                    idle.append(start())
    finally:
        for proc, conn in everyone:
            try:
                conn.send(None)
            except (BrokenPipeError, OSError):
                pass
        for proc, conn in everyone:
            proc.join(5)
            if proc.is_alive():
                proc.kill()
                proc.join()
            conn.close()


def check_world_for_methods(path: Path, fetch: bool, methods) -> None:
    """Every method can run on the world file ``path``: ARMTD on Fetch scenes (robot = "fetch") only,
    WAITR, ARMOUR and NoT on Gen3 scenarios and CSV worlds only (InputError naming file and method)."""
    for planner, hlp in methods:
        if fetch and planner != "armtd":
            raise InputError(
                path,
                "--methods",
                f"{planner}+{hlp}",
                "a Fetch (ARMTD) scene: only armtd+sl and "
                "armtd+rrt run on it; keep Gen3 worlds and Fetch scenes in separate --worlds folders",
            )
        if not fetch and planner == "armtd":
            raise InputError(
                path,
                "--methods",
                f"{planner}+{hlp}",
                "a Gen3 (WAITR) world: armtd runs on Fetch "
                'scenes (robot = "fetch") only; keep Gen3 worlds and Fetch scenes in separate --worlds folders',
            )


def make_specs(
    out: Path,
    methods,
    worlds_dir: Path | None = None,
    n_random: int = 0,
    seed: int = 0,
    device: str = "cpu",
    max_iterations: int | None = None,
    V_M: float | None = None,
    armtd_protocol: str | None = None,
    **overrides,
) -> list[dict]:
    """One spec per (world, method). ``overrides`` are further TrialConfig fields (max_failures, ...).
    ``armtd_protocol``: the ARMTD trials' protocol (``waitr_warp.armtd.run.PROTOCOLS``; None: "project",
    recorded in no spec, so that earlier studies resume unchanged)."""
    trials = out / "trials"
    worlds = []
    if worlds_dir is not None:
        from waitr_warp.armtd.scene import is_armtd_scene, load_scene
        from waitr_warp.scenes.scenario import load_scenario

        for p in world_files(worlds_dir):
            fetch = is_armtd_scene(p)
            check_world_for_methods(p, fetch, methods)
            load_scene(p) if fetch else load_scenario(p)  # validate every world before any trial starts
            worlds.append({"world": p.stem, "path": str(p)})
    else:
        worlds = [{"world": f"random_{seed}_{i:03d}", "index": i, "seed": seed} for i in range(n_random)]
    if trials.exists() and not trials.is_dir():
        raise InputError("<command line>", "--out", str(out), f"{trials} is a file, not a folder")
    trials.mkdir(parents=True, exist_ok=True)  # only once every world is valid
    specs = []
    for w in worlds:
        for planner, hlp in methods:
            name = _trial_name(w["world"], planner, hlp)
            if planner == "armtd":  # ARMTD's own trial (armtd.run.run_spec): not a TrialConfig (Gen3 planners only)
                cfg = {"planner": planner, "hlp": hlp, "device": device, "max_iterations": max_iterations}
                cfg.update({k: overrides.get(k) for k in ARMTD_CFG if overrides.get(k) is not None})
                if armtd_protocol not in (None, "project"):
                    cfg["armtd_protocol"] = armtd_protocol
            else:
                cfg = asdict(
                    TrialConfig(planner=planner, hlp=hlp, device=device, max_iterations=max_iterations, V_M=V_M, **overrides)
                )
            specs.append({**w, "method": f"{planner}+{hlp}", "cfg": cfg, "out": str(trials / f"{name}.json")})
    return specs


#: the study options an ARMTD trial's spec carries (besides planner, hlp, device, max_iterations)
ARMTD_CFG = ("max_failures", "goal_tolerance")


#: the one line a missing Ray gives (Ray is an optional dependency: ``pip install waitr_warp[ray]``)
RAY_MISSING = "--backend ray needs the ray extra: pip install waitr_warp[ray]"


def import_ray():
    """The ``ray`` module, imported only where ``--backend ray`` is used; a missing Ray is a
    :class:`WaitrError` naming the extra that installs it."""
    try:
        import ray
    except ImportError as e:
        raise WaitrError(RAY_MISSING) from e
    return ray


def connect_ray(address: str | None = None, num_cpus: int | None = None) -> str:
    """Join the Ray cluster at ``address`` (or ``RAY_ADDRESS``), or start a local one; returns its GCS address.

    Follows Ray's own rules for the installed version (>= 2.52): token authentication is left to
    Ray (local clusters generate and use their token, on by default since 2.59; a remote cluster's
    token comes from ``RAY_AUTH_TOKEN`` / ``RAY_AUTH_TOKEN_PATH`` / ``~/.ray/auth_token``), and
    ``RAY_AUTH_MODE`` is never changed here, since Ray reads it once at ``import ray``. A local
    cluster starts without the dashboard. A driver that already called ``ray.init`` is kept.
    """
    ray = import_ray()

    if not ray.is_initialized():
        address = address or os.environ.get("RAY_ADDRESS") or None
        kw = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
        if address is None and num_cpus is not None:
            kw["num_cpus"] = int(num_cpus)
        try:
            ray.init(address=address, **kw)
        except Exception as e:  # a cluster that cannot be reached or refuses the token: one clear line
            raise WaitrError(
                f"ray: cannot {'join ' + address if address else 'start a local cluster'}: "
                f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
            ) from e
    return ray.get_runtime_context().gcs_address


def iteration_cap(spec: dict) -> int:
    """The planning-iteration cap a spec's trial runs under: its ``max_iterations``, else the
    protocol's for its HLP (0 for methods the protocol does not cap, e.g. NoT's reactive loop)."""
    cap = spec["cfg"].get("max_iterations")
    if cap is not None:
        return int(cap)
    try:
        return method_protocol(spec["cfg"].get("hlp", "")).max_iterations
    except ValueError:
        return 0


def longest_first(todo: list[dict]) -> list[dict]:
    """Trials ordered by descending iteration cap (stable): on a worker pool the long trials (the
    SL-HLP's 2000-iteration cap) start first instead of running alone at the end of the study."""
    return sorted(todo, key=lambda s: -iteration_cap(s))


def ray_trial(trial_fn, spec: dict) -> dict:
    """A Ray task of the process driver: ``trial_fn(spec)``'s record, with ``driver_info`` = {"backend": "ray",
    "node_id"}. The study process writes it, on its own disk (:func:`run_one` writes nothing on the node)."""
    import ray

    res = run_one(spec, write=False) if trial_fn is run_one else trial_fn(spec)
    res["driver_info"] = {"backend": "ray", "node_id": ray.get_runtime_context().get_node_id()}
    return res


def run_study(
    specs: list[dict],
    workers: int = 1,
    backend: str = "local",
    progress=None,
    retries: int = 1,
    trial_timeout: float | None = None,
    trial_fn=None,
) -> list[dict]:
    """Run the specs whose result file is missing; returns every result (old and new).

    With ``workers`` > 1 (local backend) each trial runs in a worker process; a trial whose worker
    dies is rerun up to ``retries`` times, then written as outcome "error" (kind "worker_crashed"),
    and one still running after ``trial_timeout`` seconds is killed and treated alike (kind
    "trial_timeout"); the other trials are not affected. A trial that raises is an "error" record
    (kind "exception") on every backend. ``trial_fn`` (a picklable module-level function of a spec,
    default :func:`run_one`) must write the spec's result file and return the result.
    """
    trial_fn = run_one if trial_fn is None else trial_fn
    todo = longest_first([s for s in specs if not Path(s["out"]).exists()])
    done = len(specs) - len(todo)
    if progress:
        progress(done, len(specs), None)
    if backend == "ray":
        ray = import_ray()
        connect_ray()
        remote = ray.remote(ray_trial)
        pending = {remote.remote(trial_fn, s): s for s in todo}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            spec = pending.pop(ready[0])
            try:
                res = ray.get(ready[0])
            except Exception as e:  # noqa: BLE001 - a lost worker (after Ray's own retries) is an error record
                res = error_record(
                    spec, "worker_crashed", f"ray: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
                )
                res["driver_info"] = {"backend": "ray"}
            write_result(spec, res)  # here, on the study's disk (the nodes need no shared file system)
            done += 1
            if progress:
                progress(done, len(specs), res)
    elif workers > 1 and len(todo) > 1:

        def on_result(res):
            nonlocal done
            done += 1
            if progress:
                progress(done, len(specs), res)

        _run_workers(todo, workers, trial_fn, on_result, retries, trial_timeout)
    else:
        for s in todo:
            res = trial_fn(s)
            done += 1
            if progress:
                progress(done, len(specs), res)
    return [json.loads(Path(s["out"]).read_text()) for s in specs]


def summarize(results: list[dict], methods) -> dict:
    """Per method: trials, outcome counts (goals, safe_stops, iteration_limits, violations, errors;
    see waitr_warp.trials.protocol.OUTCOMES), violation counts by kind (a trial counts once per kind), times:
    ``planning_time_s`` over every iteration's own compute (``planning_times_s``: the figure beside the
    paper's), ``planning_latency_s`` over the waits the driver made (``planning_latencies_s``; records
    without them count their compute), ``drivers`` the drivers that ran the method's trials, ``backends``
    where ("local", "ray": a record's ``driver_info``)."""
    summary = {}
    for planner, hlp in methods:
        name = f"{planner}+{hlp}"
        rs = [r for r in results if r["method"] == name]
        times = [t for r in rs for t in r.get("planning_times_s", [])]
        waits = [t for r in rs for t in r.get("planning_latencies_s", r.get("planning_times_s", []))]
        by_kind = {k: 0 for k in VIOLATION_KINDS}
        for r in rs:
            for kind in {v["kind"] for v in r["violations"]}:
                by_kind[kind] = by_kind.get(kind, 0) + 1
        summary[name] = {
            "trials": len(rs),
            "goals": sum(r["outcome"] == "goal" for r in rs),
            "safe_stops": sum(r["outcome"] == "safe_stop" for r in rs),
            "iteration_limits": sum(r["outcome"] == "iteration_limit" for r in rs),
            "violations": sum(r["outcome"] == "violation" for r in rs),
            "errors": sum(r["outcome"] == "error" for r in rs),
            "refusals": sum(r["outcome"] == "refused" for r in rs),
            "errors_by_kind": _count_errors(rs),
            "violations_by_kind": by_kind,
            "planning_time_s": _stats(times),
            "planning_latency_s": _stats(waits),
            "drivers": sorted({r.get("driver", "process") for r in rs}),
            "backends": sorted({(r.get("driver_info") or {}).get("backend", "local") for r in rs}),
            "max_slip_m": max((r["max_slip_m"] for r in rs if r["max_slip_m"] is not None), default=0.0),
        }
    return summary


def _stats(times) -> dict:
    return {
        "median": float(np.median(times)) if times else None,
        "p95": float(np.percentile(times, 95)) if times else None,
        "max": float(np.max(times)) if times else None,
    }


def _count_errors(rs) -> dict:
    out = {}
    for r in rs:
        if r["outcome"] == "error":
            kind = (r.get("error") or {}).get("kind", "unknown")
            out[kind] = out.get(kind, 0) + 1
    return out


def _num(x, fmt: str) -> str:
    return "" if x is None else format(x, fmt)


CSV_FIELDS = (
    "world",
    "method",
    "outcome",
    "iterations",
    "braking_iterations",
    "violation_kinds",
    "max_slip_m",
    "max_tilt_rad",
    "goal_distance_rad",
    "planning_median_s",
    "planning_max_s",
    "wall_time_s",
)


def write_outputs(out: Path, results: list[dict], summary: dict):
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    with open(out / "trials.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_FIELDS)
        for r in sorted(results, key=lambda r: (r["world"], r["method"])):
            pt = r["planning_time_s"]
            w.writerow(
                [
                    r["world"],
                    r["method"],
                    r["outcome"],
                    r["iterations"],
                    r["braking_iterations"],
                    ";".join(sorted({v["kind"] for v in r["violations"]})),
                    _num(r["max_slip_m"], ".6g"),
                    _num(r["max_tilt_rad"], ".6g"),
                    _num(r["goal_distance_rad"], ".4g"),
                    pt["median"],
                    pt["max"],
                    _num(r["wall_time_s"], ".2f"),
                ]
            )
    _plots(out, results, summary)


PLOTS = ("outcomes.png", "planning_time.png", "max_slip.png")


def written(out: Path) -> list[str]:
    """One ``wrote PATH`` line per file :func:`write_outputs` writes, and one for the trial records."""
    out = Path(out)
    lines = [f"wrote {out / n}" for n in ("summary.json", "trials.csv") + PLOTS]
    n = len(list((out / "trials").glob("*.json"))) if (out / "trials").is_dir() else 0
    return lines + [f"wrote {out / 'trials'}/ ({n} trial records, <world>__<method>.json)"]


def _plots(out: Path, results, summary):
    """outcomes.png (trials per outcome and method), planning_time.png (histogram of the planning
    time per iteration, per method) and max_slip.png (each trial's max slip, by world and method)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    names = list(summary)
    n_worlds = len({r["world"] for r in results})
    fig, ax = plt.subplots(figsize=(6, 3.5))
    x = np.arange(len(names))
    bars = (
        ("goals", "tab:green"),
        ("safe_stops", "tab:blue"),
        ("iteration_limits", "tab:cyan"),
        ("violations", "tab:red"),
        ("errors", "tab:gray"),
    )
    for i, (key, color) in enumerate(bars):
        ax.bar(x + (i - 2) * 0.17, [summary[n].get(key, 0) for n in names], 0.17, label=key, color=color)
    ax.set_xticks(x, names)
    ax.set_ylabel("trials")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(fontsize=8)
    ax.set_title(f"Outcomes per method, {n_worlds} worlds (the table counts iteration_limits as safe stops)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "outcomes.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.5))
    times = {n: [1e3 * v for r in results if r["method"] == n for v in r.get("planning_times_s", [])] for n in names}
    every = np.array([v for t in times.values() for v in t if v > 0])
    logx = every.size > 1 and every.max() > 20 * every.min()
    bins = (np.geomspace(every.min(), every.max(), 31) if logx else np.histogram_bin_edges(every, 30)) if every.size else 30
    for n, t in times.items():  # the same bins for every method
        if t:
            ax.hist(t, bins=bins, alpha=0.5, label=f"{n} ({len(t)} iterations)")
    if logx:
        ax.set_xscale("log")
    ax.set_xlabel("planning time per iteration [ms]")
    ax.set_ylabel("iterations")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title(f"Planning time per iteration, all trials of each method ({n_worlds} worlds)", fontsize=9)
    if ax.get_legend_handles_labels()[0]:  # no histogram when no trial planned (e.g. all crashed)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "planning_time.png", dpi=120)
    plt.close(fig)

    worlds = sorted({r["world"] for r in results})
    fig, ax = plt.subplots(figsize=(max(6, 0.35 * len(worlds) + 2), 3.8))
    width = 0.8 / max(1, len(names))
    for i, n in enumerate(names):  # one marker per trial at its world: nothing joins two worlds
        rs = [r for r in results if r["method"] == n and r["max_slip_m"] is not None]
        xs = [worlds.index(r["world"]) + (i - (len(names) - 1) / 2) * width for r in rs]
        ax.plot(xs, [1e3 * r["max_slip_m"] for r in rs], "o", ls="none", label=n)
    ax.axhline(1e3 * SLIP_THRESHOLD, color="red", lw=1, ls="--", label="slip threshold")
    ax.set_xticks(
        np.arange(len(worlds)),
        worlds,
        rotation=45 if len(worlds) > 4 else 0,
        ha="right" if len(worlds) > 4 else "center",
        fontsize=7 if len(worlds) > 20 else 9,
    )
    ax.set_xlim(-0.6, len(worlds) - 0.4)
    ax.set_xlabel("world")
    ax.set_ylabel("max slip [mm]")
    ax.set_yscale("symlog", linthresh=0.01)  # 0 stays on the axis; linear below 0.01 mm, log above
    top = max([1e3 * r["max_slip_m"] for r in results if r["max_slip_m"] is not None] + [1e3 * SLIP_THRESHOLD])
    ax.set_ylim(0.0, 2.0 * top)  # the non-negative range only (room above the largest marker)
    ax.set_title("Max slip of the object on the tray, per trial (a slip event above the threshold)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "max_slip.png", dpi=120)
    plt.close(fig)


def load_world(spec):
    """The World of a trial spec: its scenario file, or random world ``index`` of ``seed``."""
    from waitr_warp.scenes.scenario import load_scenario
    from waitr_warp.scenes.worlds import generate_world

    if spec.get("path"):
        return load_scenario(spec["path"])
    w = generate_world(spec["index"], spec["seed"])
    w.name = spec["world"]
    return w


def run_batched(specs: list[dict], device: str, progress=None, backend: str = "mujoco_warp") -> list[dict]:
    """Run the unfinished specs of each method in lockstep: one batched simulator per method.

    Worlds of one batch must share the robot, tray and object (true parameters and obstacles may
    differ); trials that finish hold their last pose with gravity torques until the batch ends.
    """
    from waitr_warp.sim.batch import gravity_torque, make_batch
    from waitr_warp.trials.run import TrialConfig, trial_process

    todo = [s for s in specs if not Path(s["out"]).exists()]
    done = len(specs) - len(todo)
    if progress:
        progress(done, len(specs), None)
    for method in sorted({s["method"] for s in todo}):
        group = [s for s in todo if s["method"] == method]
        if method.partition("+")[0] == "not":  # NoT has no batched controller: MuJoCo C, trial by trial
            for s in group:
                res = run_one(s)
                done += 1
                if progress:
                    progress(done, len(specs), res)
            continue
        worlds = [load_world(s) for s in group]
        arm = worlds[0].arm
        gens = [trial_process(w, TrialConfig(**s["cfg"])) for w, s in zip(worlds, group)]
        params = [next(g)[1] for g in gens]
        sim = make_batch(
            arm,
            [w.obstacles for w in worlds],
            [w.q_start for w in worlds],
            timestep=group[0]["cfg"]["timestep"],
            params=params,
            device=device,
            backend=backend,
        )
        reps = sim.reports()
        us = [g.send(r) for g, r in zip(gens, reps)]
        live = [True] * len(gens)
        while any(live):
            sim.step(np.stack(us))
            reps = sim.reports()
            for i, g in enumerate(gens):
                if not live[i]:
                    continue
                try:
                    us[i] = g.send(reps[i])
                except StopIteration as stop:
                    res = stop.value
                    res["world"], res["method"] = group[i]["world"], method
                    res["simulator"], res["driver"] = sim.backend, "batched"
                    write_result(group[i], res)
                    live[i] = False
                    q = reps[i].q
                    # a diverged world gets no torque: NaNs stay out of the batch
                    us[i] = gravity_torque(arm, q) if np.all(np.isfinite(q)) else np.zeros(arm.n_q)
                    done += 1
                    if progress:
                        progress(done, len(specs), res)
    return [json.loads(Path(s["out"]).read_text()) for s in specs]
