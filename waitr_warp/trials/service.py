"""The service study driver (issue 25): trials advance independently; one planning service batches
whatever planning requests are pending.

Shape (SEED RL's central inference with CPU actors, an inference server's dynamic batching):

- **Actors**: ``workers`` spawned processes, each holding up to ``per_worker`` trials at once. A trial is
  :func:`waitr_warp.trials.run.trial_logic` (the one trial logic); the actor answers its
  :class:`~waitr_warp.trials.run.TrackRequest` s itself (MuJoCo C, :class:`~waitr_warp.trials.lockstep.CpuTracker`)
  and sends its :class:`~waitr_warp.trials.run.PlanRequest` s to the service, tracking its other trials
  while one waits. It writes each record (``OUT/trials/<world>__<method>.json``) when the trial ends and
  takes the next spec. NoT and ARMTD trials (no batched planner) run whole in an actor
  (:func:`waitr_warp.trials.study.run_one`).
- **Planning service** (``planning="service"``, the default with a CUDA device): this process. It waits
  for any request, drains every request already sent
  (nothing waits for a batch to fill), plans them in one :class:`~waitr_warp.trials.lockstep.PlanBatches`
  call (one batched planner call per compatible group of worlds: :func:`~waitr_warp.trials.lockstep.group_key`),
  answers each trial and goes back to waiting; requests that arrive meanwhile form the next batch.
  On the CPU a group's planner is rebuilt for exactly the pending worlds (the sets of a masked world
  cost as much as a planned one); on CUDA it holds every live trial of the group and plans the pending
  ones through its ``worlds=`` mask (sets of 100 worlds cost ~27 ms there), rebuilt when half have ended.
- **Planning in the actors** (``planning="actors"``, the default on a CPU-only host): each actor batches
  its own trials' requests (one PlanBatches call whenever none of its trials can track), since Warp's
  CPU kernels are single-threaded and one service would plan every trial on one core.

A trial's planning time is its own compute, apart from the latency the service made it wait
(:func:`~waitr_warp.trials.lockstep.share_times`); a batch's time budget is n x the trial's, so
outcomes do not depend on the latency: per trial they are the process driver's (same outcomes,
accepted k equal; tests/test_service.py). Start-up: the planner's and the tracker's kernels are
loaded (compiled once, into Warp's kernel cache) here before any actor starts; shutdown sends every
actor its end and kills what is left after a second.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from waitr_warp.trials.run import PlanRequest, TrackRequest, TrialConfig, trial_logic

#: measured closed-loop rates [simulated s per wall s] of the GPU simulator on the H100 (issue 25,
#: ``bench_gpu_loop.py --device cuda:0``, 2026-12-22): nworld -> rate, for every world together
GPU_LOOP_RATE = {1: 1.81, 16: 22.1, 300: 184.7}
#: measured MuJoCo C rate of one trial on one host core [simulated s per wall s] (issue 25)
CPU_CORE_RATE = 30.0
#: where the plans are batched (run_service_study's ``planning``)
PLANNING = ("service", "actors")
#: the planning of a CPU-only study (measured: docs/service.md)
CPU_PLANNING = "actors"


def pick_sim(device: str, nworld: int, cores: int, gpu_rates: dict | None = None, cpu_rate: float = CPU_CORE_RATE) -> str:
    """The simulator of a study (``--sim auto``): "mujoco_warp" only where its measured rate beats the
    host's MuJoCo C, else "mujoco".

    Args:
        device: the Warp device; not CUDA: always "mujoco" (MuJoCo-Warp on CPU threads is slower than C).
        nworld: trials simulated at once; cores: host cores that run MuJoCo C trials in parallel.
        gpu_rates: {nworld: simulated s per wall s of all worlds together} (default
            :data:`GPU_LOOP_RATE`), interpolated in log-log and held flat past its largest nworld.
        cpu_rate: one core's MuJoCo C rate [simulated s per wall s].
    """
    import numpy as np

    if not str(device).startswith("cuda"):
        return "mujoco"
    rates = sorted((gpu_rates or GPU_LOOP_RATE).items())
    n = np.log(max(1, int(nworld)))
    xs, ys = np.log([k for k, _ in rates]), np.log([v for _, v in rates])
    gpu = float(np.exp(np.interp(n, xs, ys)))
    cpu = cpu_rate * min(max(1, int(cores)), max(1, int(nworld)))
    return "mujoco_warp" if gpu > cpu else "mujoco"


@dataclass
class ServiceStats:
    """What one service run did: batches (planning calls of the service), the trial requests they
    answered, their largest size, Planner builds, seconds planning and in builds, wall seconds
    to start the actors (``start_s``, kernels loaded included) and to stop them (``stop_s``)."""

    batches: int = 0
    requests: int = 0
    max_batch: int = 0
    builds: int = 0
    plan_s: float = 0.0
    build_s: float = 0.0
    start_s: float = 0.0
    stop_s: float = 0.0
    sizes: list = field(default_factory=list)
    #: the Ray driver's planning services: service actor id -> {"node_id", "batches", "requests", "max_batch"}
    services: dict = field(default_factory=dict)


# ------------------------------------------------------------------------------------------------
# the actors


class Actor:
    """One actor process's trials: trial generators, their tracker, and the pipe to the service.

    ``conn`` is what the actor calls: ``send(msg)``, ``poll()`` and ``recv()`` (a multiprocessing pipe
    here; :class:`waitr_warp.trials.ray_service.RayConn` on Ray)."""

    def __init__(self, conn, local=None, tell: bool = False, write: bool = True):
        from waitr_warp.trials.lockstep import CpuTracker

        self.conn, self.cpu = conn, CpuTracker()
        self.write = write  # write each record here (False: the study process writes what it is sent)
        self.trials: dict = {}  # tid -> [spec, gen, req, started_at, world, cfg]
        self.local = local  # a PlanBatches: this actor plans its own trials' requests (None: the service does)
        self.asking: dict = {}  # local planning: tid -> (world, cfg, PlanRequest)
        self.asked: dict = {}
        self.tell = tell  # local planning: send every answer to the service too (its on_plan)

    def start(self, tid, spec):
        from waitr_warp.trials.lockstep import lockstep_capable
        from waitr_warp.trials.study import load_world, run_one

        started = time.time()
        if not lockstep_capable(spec):  # NoT, ARMTD: the whole trial here
            self._send(("result", tid, run_one(spec, write=self.write)))
            return
        try:
            world, cfg = load_world(spec), TrialConfig(**spec["cfg"])
            gen = trial_logic(world, cfg)
            setup = next(gen)
            self.trials[tid] = [spec, gen, None, started, world, cfg]
            self._advance(tid, self.cpu.start(tid, setup))
        except Exception as e:  # noqa: BLE001 - one bad trial stops no study
            self._fail(tid, spec, e, started)

    def _advance(self, tid, answer):
        t = self.trials[tid]
        try:
            t[2] = t[1].send(answer)
        except StopIteration as stop:
            self._finish(tid, stop.value)
            return
        except Exception as e:  # noqa: BLE001
            self._fail(tid, t[0], e, t[3])
            return
        if isinstance(t[2], PlanRequest):
            if self.local is None:
                self._send(("plan", tid, t[2]))
            else:
                self.asking[tid], self.asked[tid] = (t[4], t[5], t[2]), time.perf_counter()

    def _plan_local(self):
        """Local planning: every waiting trial of this actor in one PlanBatches call."""
        asking, asked = self.asking, self.asked
        self.asking, self.asked = {}, {}
        for tid, res in self.local.plan(asking, asked).items():
            if self.tell:
                self._send(("answer", tid, res))
            if tid in self.trials:
                self._advance(tid, res)

    def _finish(self, tid, res):
        from waitr_warp.trials.study import write_result

        spec, _, _, started, *_ = self.trials.pop(tid)
        self.cpu.close(tid)
        res["world"], res["method"], res["driver"] = spec["world"], spec["method"], "service"
        res["started_at"], res["pid"] = started, os.getpid()
        if self.write:
            write_result(spec, res)
        self._send(("result", tid, res))

    def _fail(self, tid, spec, e, started):
        import traceback

        from waitr_warp.trials.study import error_record, write_result

        self.trials.pop(tid, None)
        self.cpu.close(tid)
        tb = traceback.extract_tb(e.__traceback__)
        where = f" ({tb[-1].filename}:{tb[-1].lineno})" if tb else ""
        rec = error_record(spec, "exception", f"{type(e).__name__}: {e}{where}", started, driver="service")
        if self.write:
            write_result(spec, rec)
        self._send(("result", tid, rec))

    def _send(self, msg):
        self.conn.send(msg)

    def handle(self, msg) -> bool:
        """Apply one message of the service; False: the end."""
        if msg is None:
            return False
        kind, tid, payload = msg
        if kind == "spec":
            self.start(tid, payload)
        elif kind == "plan" and tid in self.trials:
            self._advance(tid, payload)
        return True

    def run(self):
        """Until the service sends the end: apply its messages, track one trial's segment at a time
        (round-robin), and block for a message only when every trial waits for its plan."""
        turn = 0
        while True:
            while self.conn.poll():
                if not self.handle(self.conn.recv()):
                    return
            ready = [tid for tid, t in self.trials.items() if isinstance(t[2], TrackRequest)]
            if not ready and self.asking:
                self._plan_local()
                continue
            if not ready:
                if not self.handle(self.conn.recv()):
                    return
                continue
            tid = ready[turn % len(ready)]
            turn += 1
            self._advance(tid, self.cpu.track({tid: self.trials[tid][2]})[tid])


def _actor_main(conn, parent_pid: int, device: str, local: bool = False, tell: bool = False, hide_cuda: bool = False):
    """An actor process (see the module docstring); ends with its parent. ``local``: it plans its own
    trials (one PlanBatches call over those waiting, whenever none can track). ``tell``: it sends
    those answers to the service too. ``hide_cuda``: it tracks on the CPU only (no CUDA context)."""
    from waitr_warp.interrupt import ignore_sigint
    from waitr_warp.trials.lockstep import PlanBatches
    from waitr_warp.trials.study import exit_with_parent, quiet_warp

    ignore_sigint()  # Ctrl-C is the study process's to handle (waitr_warp.interrupt)
    exit_with_parent(parent_pid)
    if hide_cuda:  # nothing here runs on a GPU: no CUDA context per actor (set before Warp initialises)
        os.environ["CUDA_VISIBLE_DEVICES"] = ""
    quiet_warp("cpu" if hide_cuda else device)
    try:
        Actor(conn, PlanBatches() if local else None, tell).run()
    except (EOFError, OSError, BrokenPipeError):
        pass
    finally:
        conn.close()


# ------------------------------------------------------------------------------------------------
# the service


def warm_kernels(specs: list[dict], batches) -> None:
    """Load (compile once, into Warp's kernel cache) the planner's kernels of every group and the
    tracker's, here, before any actor starts: the actors then find the cache warm."""
    from waitr_warp.trials.lockstep import CpuTracker, group_key, lockstep_capable
    from waitr_warp.trials.study import load_world

    seen, tracked = set(), False
    for s in specs:
        if not lockstep_capable(s):
            continue
        cfg = TrialConfig(**s["cfg"])
        w = load_world(s)
        key = group_key(w, cfg)
        if key in seen:
            continue
        seen.add(key)
        batches.warm(key, w, cfg)
        if not tracked:  # a segment of a few steps at rest: the controller's and monitor's kernels
            cpu, z = CpuTracker(), 0.0 * w.q_start
            cpu.start(0, next(trial_logic(w, cfg)))
            cpu.track({0: TrackRequest((w.q_start, z, z), z, 3 * cfg.timestep)})
            tracked = True


def run_service_study(
    specs: list[dict],
    workers: int = 1,
    device: str = "cpu",
    progress=None,
    retries: int = 1,
    solver_procs: int = 0,
    per_worker: int | None = None,
    stats: ServiceStats | None = None,
    on_plan=None,
    planning: str | None = None,
) -> list[dict]:
    """Run the specs whose record is missing with the service driver; returns every result (old and new).

    ``workers`` actor processes (at least 1), each holding ``per_worker`` trials at once (None:
    ceil(n / (2 workers)): half the trials dealt at the start, round-robin, longest first, the others
    to the actors whose trials end, since a static deal left one actor with the long trials, measured
    in docs/service.md). ``solver_procs`` > 0: the service solves each batch's NLPs in a
    :class:`~waitr_warp.planning.solve_pool.SolvePool` of that many processes. An actor that dies has
    its unfinished trials run again (at most ``retries`` times), then written as "error" records
    (kind "worker_crashed"); records already written stand. ``on_plan(spec, PlanResult)`` sees every
    answer the service sends.

    ``planning``: "service" (one planning service, this process, batches the requests of every actor)
    or "actors" (each actor batches its own trials' requests, whenever none of them can track: on a
    CPU-only host the sets are single-threaded Warp CPU kernels, so one service would plan on one core
    for all of them); None: "service" on CUDA, else :data:`CPU_PLANNING`.
    """
    from waitr_warp.trials.lockstep import PlanBatches
    from waitr_warp.trials.study import longest_first

    todo = longest_first([s for s in specs if not Path(s["out"]).exists()])
    done = len(specs) - len(todo)
    stats = ServiceStats() if stats is None else stats
    if progress:
        progress(done, len(specs), None)
    if not todo:
        return [json.loads(Path(s["out"]).read_text()) for s in specs]
    workers = max(1, min(int(workers), len(todo)))
    per_worker = int(per_worker) if per_worker else math.ceil(len(todo) / (2 * workers))

    def on_result(res):
        nonlocal done
        done += 1
        if progress:
            progress(done, len(specs), res)

    cuda = str(device).startswith("cuda")
    planning = planning or ("service" if cuda else CPU_PLANNING)
    if planning not in PLANNING:
        raise ValueError(f"run_service_study: planning {planning!r}, expected one of {PLANNING}")
    pool = None
    t0 = time.perf_counter()
    if solver_procs > 0:
        from waitr_warp.planning.solve_pool import SolvePool

        pool = SolvePool(solver_procs)
    batches = PlanBatches(rebuild_fraction=0.5 if cuda else 1.0, pool=pool, whole_groups=cuda)
    try:
        warm_kernels(todo, batches)
        _serve(todo, workers, per_worker, device, batches, on_result, retries, stats, t0, on_plan, planning == "actors")
    finally:
        if pool is not None:
            pool.close()
    stats.builds, stats.build_s = batches.builds, batches.build_s
    return [json.loads(Path(s["out"]).read_text()) for s in specs]


def _serve(todo, workers, per_worker, device, batches, on_result, retries, stats, t0, on_plan=None, local=False):
    """The service loop: deal specs to actors, batch their pending plan requests, answer them."""
    import multiprocessing as mp
    from multiprocessing.connection import wait

    from waitr_warp.interrupt import children_ignore_sigint
    from waitr_warp.trials.study import death_reason, error_record, load_world, write_result

    ctx = mp.get_context("spawn")
    queue = list(enumerate(todo))
    actors: dict = {}  # conn -> {"proc", "tids": set}
    owner: dict = {}  # tid -> conn
    trials: dict = {}  # tid -> (spec, world, cfg)
    attempts: dict = {}
    pending: dict = {}  # tid -> (world, cfg, PlanRequest)
    asked: dict = {}

    tell = on_plan is not None
    # actors that neither plan nor run a whole trial (NoT, ARMTD) track on the CPU only: no CUDA there
    from waitr_warp.trials.lockstep import lockstep_capable

    hide_cuda = not local and all(lockstep_capable(s) for s in todo)

    def launch():
        parent, child = ctx.Pipe()
        proc = ctx.Process(
            target=_actor_main, args=(child, os.getpid(), device, local, tell, hide_cuda), daemon=True, name="waitr-study-actor"
        )
        with children_ignore_sigint():
            proc.start()
        child.close()
        actors[parent] = {"proc": proc, "tids": set()}
        return parent

    def deal(conn, most: int | None = None):
        """Fill actor ``conn`` up to per_worker trials (``most``: at most that many more)."""
        n = 0
        while queue and len(actors[conn]["tids"]) < per_worker and (most is None or n < most):
            n += 1
            tid, spec = queue.pop(0)
            try:
                world = load_world(spec)
                cfg = TrialConfig(**spec["cfg"])
            except Exception:  # noqa: BLE001 - the actor writes this trial's error record
                world = cfg = None
            trials[tid] = (spec, world, cfg)
            if world is not None:
                batches.join(tid, world, cfg)
            owner[tid] = conn
            actors[conn]["tids"].add(tid)
            conn.send(("spec", tid, spec))

    def ended(tid):
        batches.leave(tid)
        pending.pop(tid, None)
        conn = owner.pop(tid, None)
        if conn in actors:
            actors[conn]["tids"].discard(tid)
        trials.pop(tid, None)

    def lost(conn):
        a = actors.pop(conn)
        conn.close()
        a["proc"].join(5)
        for tid in sorted(a["tids"]):
            spec = trials[tid][0]
            ended(tid)
            if Path(spec["out"]).exists():  # it died after writing this record: it stands
                on_result(json.loads(Path(spec["out"]).read_text()))
                continue
            n = attempts[spec["out"]] = attempts.get(spec["out"], 0) + 1
            if n <= retries:
                queue.insert(0, (tid, spec))
            else:
                why = death_reason(a["proc"]) + (f" (after {n} attempts)" if n > 1 else "")
                rec = error_record(spec, "worker_crashed", why, attempts=n, driver="service")
                write_result(spec, rec)
                on_result(rec)
        if queue:
            deal(launch())

    try:
        for conn in [launch() for _ in range(workers)]:  # round-robin: the longest trials spread over the actors
            deal(conn, 1)
        while queue and any(len(a["tids"]) < per_worker for a in actors.values()):
            for conn in list(actors):
                deal(conn, 1)
        stats.start_s = time.perf_counter() - t0
        while actors:
            for conn in wait(list(actors)):
                try:
                    while conn.poll():  # drain: every request already sent joins this batch
                        kind, tid, payload = conn.recv()
                        if kind == "plan":
                            _, world, cfg = trials[tid]
                            pending[tid], asked[tid] = (world, cfg, payload), time.perf_counter()
                        elif kind == "answer" and on_plan is not None:  # local planning's answers
                            on_plan(trials[tid][0], payload)
                        elif kind == "result":
                            ended(tid)
                            on_result(payload)
                            deal(conn)
                except (EOFError, OSError):
                    lost(conn)
            for conn in [c for c, a in actors.items() if not a["tids"] and not queue]:
                _stop_actor(actors.pop(conn)["proc"], conn)
            if pending:
                t = time.perf_counter()
                answers = batches.plan(pending, asked)
                stats.plan_s += time.perf_counter() - t
                stats.batches += 1
                stats.requests += len(pending)
                stats.max_batch = max(stats.max_batch, len(pending))
                stats.sizes.append(len(pending))
                pending.clear()
                for tid, res in answers.items():
                    if on_plan is not None:
                        on_plan(trials[tid][0], res)
                    conn = owner.get(tid)
                    if conn in actors:
                        try:
                            conn.send(("plan", tid, res))
                        except (BrokenPipeError, OSError):
                            pass  # its death shows on its next wait()
    finally:
        t = time.perf_counter()
        for conn, a in list(actors.items()):
            _stop_actor(a["proc"], conn)
        stats.stop_s = time.perf_counter() - t


def _stop_actor(proc, conn, grace: float = 1.0):
    """End an actor without waiting on it: its end message, then a kill after ``grace`` seconds."""
    try:
        conn.send(None)
    except (BrokenPipeError, OSError):
        pass
    proc.join(grace)
    if proc.is_alive():
        proc.kill()
        proc.join()
    conn.close()
