"""The service driver on a Ray cluster (issue 25, item 3): one planning service per node.

The local service driver (:mod:`waitr_warp.trials.service`) spread over the nodes of a cluster:

- **A planning service per node** (:class:`PlanService`, an async Ray actor pinned to its node by
  ``NodeAffinitySchedulingStrategy``, no CPU reserved, the node's GPU with ``--device cuda``). It
  batches whatever PlanRequests of its node's trials are pending, as the local service does: the first
  request starts a :class:`~waitr_warp.trials.lockstep.PlanBatches` call at once, those that arrive
  meanwhile form the next batch. Every Warp call (kernel loads, joins, plans) runs in one thread of
  the actor, so the event loop keeps taking requests while a batch plans; a batch is every request pending
  when that thread is free (those that came during the kernel loads or the previous batch).
- **Trial actors** (:class:`TrialActor`, one CPU each, pinned to the node; as many per node as it has
  CPUs): each runs :class:`~waitr_warp.trials.service.Actor`, the local driver's actor loop (trials
  tracked round-robin on MuJoCo C, one waiting for its plan while the others track), through
  :class:`RayConn`: its plans go to its own node's service, its specs come from the :class:`Hub`
  and its records go back to it.
- **The hub** (:class:`Hub`, an async actor beside the study process): the queue of specs (longest
  first), dealt to the trial actors as their trials end, and the records they send back. The study
  process writes every record (``OUT/trials/<world>__<method>.json`` on its own disk: the nodes need
  no shared file system, only the package and, for ``--worlds``, the world files at the same path).

A record says where it ran: ``driver`` "service" and ``driver_info`` = {"backend": "ray", "node_id",
"actor", "planned_by": the ids of the services that answered its plans}. Per trial the results are
the process driver's (same outcomes, accepted k equal to 1e-9 on the CPU; tests/test_ray_service.py).
A trial actor that dies has its unfinished trials run again (at most ``retries`` times) on a new actor
of the same node, then written as "error" records (kind "worker_crashed"). Shutdown kills every actor
(``ray.kill``): nothing waits on an idle worker.

Ray is imported only here, inside the functions (the ``ray`` extra); the classes are plain Python,
made actors by :func:`run_ray_service_study`.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import threading
import time
from collections import deque
from pathlib import Path

from waitr_warp.errors import WaitrError
from waitr_warp.trials.run import TrialConfig
from waitr_warp.trials.service import Actor, ServiceStats, warm_kernels

#: [s] the study process's longest wait for records before it checks its actors again
COLLECT_S = 0.5
#: requests one planning service can hold at once (Ray's concurrency of an async actor)
MAX_PENDING = 10_000


def _runtime_ids() -> tuple[str, str | None]:
    """(node id, actor id or None) of the calling Ray worker, hex strings."""
    import ray

    ctx = ray.get_runtime_context()
    return ctx.get_node_id(), ctx.get_actor_id()


# ------------------------------------------------------------------------------------------------
# the planning service of a node


class PlanService:
    """One node's planning service: the pending PlanRequests of its node's trials, batched.

    Args:
        device: the planners' Warp device ("cpu", or "cuda": Ray gives the actor one GPU of its node).
        solver_procs: > 0: each batch's NLPs in a SolvePool of that many processes.
        tell: keep every answer per trial (:meth:`report` returns them: the tests' k sequences).
    """

    def __init__(self, device: str = "cpu", solver_procs: int = 0, tell: bool = False):
        from concurrent.futures import ThreadPoolExecutor

        from waitr_warp.trials.lockstep import PlanBatches
        from waitr_warp.trials.study import quiet_warp

        quiet_warp(device)
        cuda = str(device).startswith("cuda")
        self.pool = None
        if solver_procs > 0:
            from waitr_warp.planning.solve_pool import SolvePool

            self.pool = SolvePool(solver_procs)
        self.batches = PlanBatches(rebuild_fraction=0.5 if cuda else 1.0, pool=self.pool, whole_groups=cuda)
        self.warp = ThreadPoolExecutor(1, thread_name_prefix="waitr-plan")  # every Warp call in this one thread
        self.trials: dict = {}  # tid -> (world, cfg)
        self.pending: dict = {}  # tid -> (PlanRequest, asked [perf_counter s], future, spec or None)
        self.lock = threading.Lock()  # pending: filled by the event loop, taken by the Warp thread
        self.draining = False
        self.stats = ServiceStats()
        self.told: dict | None = {} if tell else None
        self.node_id, self.id = _runtime_ids()

    async def _in_warp(self, fn, *args):
        return await asyncio.get_running_loop().run_in_executor(self.warp, fn, *args)

    async def warm(self, specs: list[dict]) -> dict:
        """Load (compile once per machine, into Warp's kernel cache) the kernels of every group of ``specs``;
        returns {"node_id", "service"} (the actor's ids)."""
        t0 = time.perf_counter()
        await self._in_warp(warm_kernels, specs, self.batches)
        self.stats.start_s = time.perf_counter() - t0
        return {"node_id": self.node_id, "service": self.id}

    def _leave(self, tid):
        self.trials.pop(tid, None)
        self.batches.leave(tid)

    async def leave(self, tid) -> None:
        """Trial ``tid`` has ended (or its actor died)."""
        await self._in_warp(self._leave, tid)

    async def plan(self, tid, req, spec: dict | None = None):
        """Trial ``tid``'s PlanRequest, answered in the next batch: (this service's id, PlanResult).
        ``spec``: the trial's spec, on its first request (the service loads its world)."""
        fut = asyncio.get_running_loop().create_future()
        with self.lock:
            self.pending[tid] = (req, time.perf_counter(), fut, spec)
        if not self.draining:  # nothing waits for a batch to fill: the first request starts one
            self.draining = True
            asyncio.ensure_future(self._drain())
        return await fut

    def _plan_pending(self):
        """In the Warp thread: every request pending now (those that came while it was busy included), planned
        in one PlanBatches call; returns (batch, answers)."""
        from waitr_warp.trials.study import load_world

        with self.lock:
            batch, self.pending = self.pending, {}
        for tid, (_, _, _, spec) in batch.items():
            if spec is not None:  # a trial's first request (a rerun's too: its answers start again)
                if self.told is not None:
                    self.told[tid] = []
                world, cfg = load_world(spec), TrialConfig(**spec["cfg"])
                self.trials[tid] = (world, cfg)
                self.batches.join(tid, world, cfg)
        reqs = {tid: (*self.trials[tid], req) for tid, (req, *_) in batch.items()}
        t0 = time.perf_counter()
        answers = self.batches.plan(reqs, {tid: a for tid, (_, a, *_) in batch.items()})
        s = self.stats
        s.plan_s += time.perf_counter() - t0
        s.batches, s.requests, s.max_batch = s.batches + 1, s.requests + len(batch), max(s.max_batch, len(batch))
        s.sizes.append(len(batch))
        if self.told is not None:
            for tid in batch:
                self.told.setdefault(tid, []).append(answers[tid])
        return batch, answers

    async def _drain(self):
        batch: dict = {}
        try:
            while self.pending:
                batch, answers = await self._in_warp(self._plan_pending)
                for tid, (_, _, fut, _) in batch.items():
                    if not fut.done():
                        fut.set_result((self.id, answers[tid]))
                batch = {}
        except Exception as e:  # noqa: BLE001 - every waiting trial hears of it (its actor fails, its trials rerun)
            with self.lock:
                left, self.pending = list(batch.values()) + list(self.pending.values()), {}
            for _, _, fut, _ in left:
                if not fut.done():
                    fut.set_exception(e)
        finally:
            self.draining = False

    async def report(self) -> dict:
        """What this service did: its ids, :class:`ServiceStats` fields, and (``tell``) every answer per trial."""
        s = self.stats
        s.builds, s.build_s = self.batches.builds, self.batches.build_s
        return {"node_id": self.node_id, "service": self.id, "stats": vars(s), "told": self.told}

    async def close(self) -> None:
        if self.pool is not None:
            self.pool.close()


# ------------------------------------------------------------------------------------------------
# the hub: specs out, records in


class Hub:
    """The study's queue of (tid, spec) and the records sent back, between the study process and the actors."""

    def __init__(self, items: list):
        self.queue = list(items)
        self.held: dict = {}  # actor key -> {tid: spec} dealt and not yet answered
        self.records: list = []
        self.event = None

    def _event(self):
        if self.event is None:
            self.event = asyncio.Event()
        return self.event

    async def take(self, key: str, n: int) -> list:
        """At most ``n`` more specs for actor ``key`` (fewer: the queue is empty)."""
        out, self.queue = self.queue[:n], self.queue[n:]
        self.held.setdefault(key, {}).update(dict(out))
        return out

    async def record(self, key: str, tid, rec: dict) -> None:
        self.held.get(key, {}).pop(tid, None)
        self.records.append((tid, rec))
        self._event().set()

    async def collect(self, timeout: float) -> list:
        """The records sent since the last call, waiting at most ``timeout`` s for one."""
        ev = self._event()
        if not self.records and timeout > 0:
            try:
                await asyncio.wait_for(ev.wait(), timeout)
            except asyncio.TimeoutError:
                pass
        out, self.records = self.records, []
        ev.clear()
        return out

    async def lost(self, key: str) -> list:
        """The (tid, spec) that actor ``key`` held and never answered (it died)."""
        return sorted(self.held.pop(key, {}).items(), key=lambda x: x[0])

    async def requeue(self, items: list) -> None:
        self.queue[:0] = items

    async def left(self) -> int:
        """Specs not dealt yet."""
        return len(self.queue)


# ------------------------------------------------------------------------------------------------
# the trial actors


class RayConn:
    """The pipe of a :class:`~waitr_warp.trials.service.Actor` over Ray (its ``send``, ``poll``, ``recv``).

    Plan requests go to the node's ``service`` (a trial's first one with its spec); specs come from the
    ``hub`` whenever fewer than ``per_worker`` trials are held (one call per trial that ends; none
    once the hub's queue was found empty); records go to the hub with ``driver_info``. The end (None)
    comes when no trial is held and the queue is empty.
    """

    def __init__(self, hub, service, key: str, per_worker: int):
        self.hub, self.service, self.key, self.per_worker = hub, service, key, max(1, int(per_worker))
        self.node_id, _ = _runtime_ids()
        self.inbox: deque = deque()
        self.waiting: dict = {}  # ObjectRef -> tid
        self.specs: dict = {}  # tid -> spec, held
        self.joined: set = set()
        self.planned_by: dict = {}  # tid -> {service ids that answered}
        self.empty = False  # the hub's queue was found empty
        self.trials = 0

    def send(self, msg) -> None:
        import ray

        kind, tid, payload = msg
        if kind == "plan":
            first = tid not in self.joined  # its first request carries the spec: the service loads the world
            self.joined.add(tid)
            self.waiting[self.service.plan.remote(tid, payload, self.specs[tid] if first else None)] = tid
        elif kind == "result":
            self.specs.pop(tid, None)
            if tid in self.joined:
                self.joined.discard(tid)
                self.service.leave.remote(tid)
            payload["driver_info"] = {
                "backend": "ray",
                "node_id": self.node_id,
                "actor": self.key,
                "planned_by": sorted(self.planned_by.pop(tid, set())),
            }
            self.trials += 1
            ray.get(self.hub.record.remote(self.key, tid, payload))

    def _fill(self):
        import ray

        want = self.per_worker - len(self.specs)
        if self.empty or want <= 0:
            return
        got = ray.get(self.hub.take.remote(self.key, want))
        self.empty = len(got) < want
        for tid, spec in got:
            self.specs[tid] = spec
            self.inbox.append(("spec", tid, spec))

    def _collect(self, block: bool):
        import ray

        self._fill()
        if self.waiting:
            refs = list(self.waiting)
            if block:  # one answer, then every other one already there
                ray.wait(refs, num_returns=1)
            ready, _ = ray.wait(refs, num_returns=len(refs), timeout=0)
            for ref in ready:
                tid = self.waiting.pop(ref)
                service_id, res = ray.get(ref)
                self.planned_by.setdefault(tid, set()).add(service_id)
                self.inbox.append(("plan", tid, res))
        elif block and not self.inbox:
            if self.specs:
                raise RuntimeError(f"ray actor {self.key}: {len(self.specs)} trials held, none tracking or waiting")
        if not self.inbox and not self.specs and self.empty:
            self.inbox.append(None)

    def poll(self) -> bool:
        if not self.inbox:
            self._collect(False)
        return bool(self.inbox)

    def recv(self):
        if not self.inbox:
            self._collect(False)
        if not self.inbox:
            self._collect(True)
        return self.inbox.popleft()


class TrialActor:
    """A Ray actor (one CPU) that runs trials: :class:`~waitr_warp.trials.service.Actor` over :class:`RayConn`.

    ``hide_cuda``: it tracks on the CPU only (no CUDA context; every trial's planning is its service's).
    """

    def __init__(self, device: str = "cpu", hide_cuda: bool = False):
        from waitr_warp.trials.study import quiet_warp

        if hide_cuda:  # before Warp initialises
            os.environ["CUDA_VISIBLE_DEVICES"] = ""
        quiet_warp("cpu" if hide_cuda else device)

    def run(self, hub, service, key: str, per_worker: int) -> int:
        """Trials from ``hub`` until its queue is empty, planned by ``service``; returns how many it ran."""
        conn = RayConn(hub, service, key, per_worker)
        Actor(conn, write=False).run()
        return conn.trials


# ------------------------------------------------------------------------------------------------
# the study process


def ray_nodes(ray, cuda: bool) -> dict:
    """The cluster's alive nodes that can run trials: node id -> CPUs (with ``cuda``, only nodes with a GPU)."""
    out = {}
    for n in ray.nodes():
        res = n.get("Resources", {})
        if n.get("Alive") and res.get("CPU", 0) >= 1 and (not cuda or res.get("GPU", 0) >= 1):
            out[n["NodeID"]] = int(res["CPU"])
    return out


def run_ray_service_study(
    specs: list[dict],
    device: str = "cpu",
    progress=None,
    retries: int = 1,
    solver_procs: int = 0,
    per_worker: int | None = None,
    actors_per_node: int | None = None,
    stats: ServiceStats | None = None,
    on_plan=None,
    address: str | None = None,
) -> list[dict]:
    """Run the specs whose record is missing on a Ray cluster, one planning service per node; returns
    every result (old and new), the records written here.

    Joins the cluster at ``address`` (else ``RAY_ADDRESS``, else the one started on this machine by
    ``ray start``, else a new local one: :func:`~waitr_warp.trials.study.connect_ray`). Every alive node
    with a CPU (with ``--device cuda``: and a GPU) gets a :class:`PlanService` and ``actors_per_node``
    trial actors (None: one per CPU of the node). ``per_worker``: trials an actor holds at once (None:
    ceil(n / (2 actors)), as the local service driver). ``solver_procs``: each service's SolvePool.
    ``stats`` gets the services' sums, and per service (``stats.services``) its node and counts.
    ``on_plan(spec, PlanResult)``: every answer of every service, called once the trials have ended.
    """
    from waitr_warp.trials.lockstep import lockstep_capable
    from waitr_warp.trials.study import connect_ray, error_record, import_ray, longest_first, write_result

    ray = import_ray()  # a missing Ray: one line naming the extra
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy as Pin

    todo = longest_first([s for s in specs if not Path(s["out"]).exists()])
    done = len(specs) - len(todo)
    stats = ServiceStats() if stats is None else stats
    if progress:
        progress(done, len(specs), None)
    if not todo:
        return [json.loads(Path(s["out"]).read_text()) for s in specs]
    cuda = str(device).startswith("cuda")
    if cuda and str(device) not in ("cuda", "cuda:0"):
        raise WaitrError(f"ray: --device {device}: each node's planning service gets one GPU of its node: use --device cuda")
    connect_ray(address)
    nodes = ray_nodes(ray, cuda)
    if not nodes:
        raise WaitrError("ray: no alive node of the cluster has a CPU" + (" and a GPU (--device cuda)" if cuda else ""))
    by_tid = dict(enumerate(todo))
    n_actors = {nid: max(1, int(actors_per_node or cpus)) for nid, cpus in nodes.items()}
    per_worker = int(per_worker) if per_worker else math.ceil(len(todo) / (2 * sum(n_actors.values())))
    hide_cuda = all(lockstep_capable(s) for s in todo)
    here, _ = _runtime_ids()

    t0 = time.perf_counter()
    hub = ray.remote(Hub).options(num_cpus=0, scheduling_strategy=Pin(here, soft=True)).remote(list(by_tid.items()))
    service_cls, on = ray.remote(PlanService), dict(num_cpus=0, num_gpus=1 if cuda else 0, max_concurrency=MAX_PENDING)
    services = {
        nid: service_cls.options(**on, scheduling_strategy=Pin(nid, soft=False)).remote(
            device, solver_procs, on_plan is not None
        )
        for nid in nodes
    }
    # the kernels load while the trial actors start: one spec per method and world file (random worlds share a group)
    firsts = list({(s["method"], s.get("path")): s for s in reversed(todo)}.values())
    warmed = [s.warm.remote(firsts) for s in services.values()]
    actor_cls = ray.remote(TrialActor)
    runs: dict = {}  # ObjectRef of run -> (key, node id, actor)
    attempts: dict = {}
    serial, study = 0, os.urandom(3).hex()

    def launch(nid):
        nonlocal serial
        key = f"waitr-trials-{study}-{nid[:8]}-{serial}"  # also the actor's name (ray.get_actor)
        serial += 1
        pin = Pin(nid, soft=False)
        actor = actor_cls.options(name=key, num_cpus=1, max_restarts=0, scheduling_strategy=pin).remote(device, hide_cuda)
        runs[actor.run.remote(hub, services[nid], key, per_worker)] = (key, nid, actor)

    def take_records(timeout):
        nonlocal done
        for tid, rec in ray.get(hub.collect.remote(timeout)):
            write_result(by_tid[tid], rec)
            done += 1
            if progress:
                progress(done, len(specs), rec)

    def lost(key, nid, err):
        again = []
        for tid, spec in ray.get(hub.lost.remote(key)):
            for s in services.values():
                s.leave.remote(tid)
            n = attempts[tid] = attempts.get(tid, 0) + 1
            if n <= retries:
                again.append((tid, spec))
                continue
            detail = f"ray: {type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
            rec = error_record(spec, "worker_crashed", detail + (f" (after {n} attempts)" if n > 1 else ""), attempts=n)
            rec["driver"], rec["driver_info"] = "service", {"backend": "ray", "node_id": nid, "actor": key, "planned_by": []}
            ray.get(hub.record.remote(key, tid, rec))
        if again:
            ray.get(hub.requeue.remote(again))
        if ray.get(hub.left.remote()):  # a new actor on its node takes them (the others may have found the queue empty)
            alive = ray_nodes(ray, cuda)
            launch(nid if nid in alive else next(n for n in services if n in alive))

    reports = []
    try:
        for _ in range(max(n_actors.values())):  # round-robin over the nodes: the longest trials spread
            for nid, n in n_actors.items():
                if sum(1 for k, m, _ in runs.values() if m == nid) < n:
                    launch(nid)
        ray.get(warmed)
        stats.start_s = time.perf_counter() - t0
        while runs:
            take_records(COLLECT_S)
            ended, _ = ray.wait(list(runs), num_returns=len(runs), timeout=0)
            for ref in ended:
                key, nid, actor = runs.pop(ref)
                try:
                    ray.get(ref)
                except Exception as e:  # noqa: BLE001 - a lost actor (or its node): its trials run again
                    lost(key, nid, e)
                ray.kill(actor, no_restart=True)  # its CPU goes back at once
        take_records(0)
        reports = ray.get([s.report.remote() for s in services.values()])
        ray.get([s.close.remote() for s in services.values()])
    finally:
        t = time.perf_counter()
        for _, _, actor in runs.values():
            ray.kill(actor, no_restart=True)
        for s in list(services.values()) + [hub]:
            ray.kill(s, no_restart=True)
        stats.stop_s = time.perf_counter() - t
    for r in reports:
        s = r["stats"]
        stats.batches += s["batches"]
        stats.requests += s["requests"]
        stats.max_batch = max(stats.max_batch, s["max_batch"])
        stats.sizes += s["sizes"]
        stats.builds += s["builds"]
        stats.plan_s += s["plan_s"]
        stats.build_s += s["build_s"]
        stats.services[r["service"]] = {"node_id": r["node_id"], **{k: s[k] for k in ("batches", "requests", "max_batch")}}
        for tid, answers in (r["told"] or {}).items():
            for res in answers:
                on_plan(by_tid[tid], res)
    return [json.loads(Path(s["out"]).read_text()) for s in specs]
