"""The lockstep study driver: every live trial plans in one batched call per iteration, then every
trial tracks its plan for its segment; finished trials drop out.

Each trial is :func:`waitr_warp.trials.run.trial_logic` (the one trial logic; :func:`~waitr_warp.trials.run.run_trial`
answers the same generator for one trial). Its requests are answered here:

- :class:`PlanRequest` by a :class:`PlanBatches`: the live trials are grouped by what one
  :class:`~waitr_warp.planning.planner.Planner` must share (:func:`group_key`: planner kind (WAITR's
  contact rows or ARMOUR), device, nmono, error layer, time limit, V_M, IPOPT Hessian, arm, controller settings, t_plan /
  t_final / n_intervals) and each group plans in one ``Planner.plan`` call.
- :class:`TrackRequest` by a :class:`SegmentTracker`: "track every listed trial's plan for one
  segment". :class:`CpuTracker` gives each trial its own MuJoCo C :class:`~waitr_warp.sim.world.SimWorld`
  and fast tracker (:class:`~waitr_warp.trials.run.PlanTracker`); :class:`BatchSimTracker` steps the
  trials of one :class:`~waitr_warp.sim.batch.BatchSim` (``--sim mujoco_warp``) together, worlds
  without a segment frozen. A GPU tracker (controller and monitor in kernels) implements the same
  two methods.

Time limit: a batch of n trials gets n times the per-trial budget for its iteration (the solves run
one after another on one core; each trial's own budget is what a robot with its own computer would
have). Results per trial are identical to the one-trial driver's as long as no time limit cuts a solve.

Workers: :func:`run_lockstep_study` splits the trials over ``workers`` processes, each a lockstep
driver of its share (cyipopt holds the GIL during a solve and the per-step tracker is Python, so
threads would not run in parallel; see docs/lockstep.md).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from waitr_warp.trials.run import PlanRequest, TrackRequest, TrialConfig, TrialFault, TrialSetup, make_tracker, trial_logic

#: planners whose trials this driver runs (other methods run one trial per process, study.run_study)
LOCKSTEP_PLANNERS = ("waitr", "armour")
#: simulators of run_lockstep (see there)
SIMS = ("mujoco", "mujoco_warp", "mujoco_loop")
#: a batch is rebuilt for its live worlds once at most this fraction of it is still live (1.0: whenever
#: a trial ends). Measured (docs/lockstep.md): a rebuild costs 6-31 ms, while planning 1 live
#: world of 6 through the mask costs 333 ms against 105 ms in a rebuilt batch of 1 (the sets of every
#: world are still computed), so the default rebuilds at once.
REBUILD_FRACTION = 1.0


def lockstep_capable(spec: dict) -> bool:
    """Whether a study spec's trial is a :func:`~waitr_warp.trials.run.trial_logic` trial planned by Planner."""
    return spec["cfg"].get("planner") in LOCKSTEP_PLANNERS


def group_key(world, cfg: TrialConfig) -> tuple:
    """What the trials of one Planner must share (Planner's own checks plus its arguments)."""
    from waitr_warp.planning.planner import arm_signature

    p = world.planner
    return (
        cfg.planner == "waitr",
        cfg.device,
        cfg.nmono,
        cfg.error_layer,
        cfg.time_limit,
        cfg.V_M,
        cfg.hessian,
        cfg.solver,
        arm_signature(world.arm),
        repr(world.controller),
        p.t_plan,
        p.t_final,
        p.n_intervals,
    )


# ------------------------------------------------------------------------------------------------
# planning


def share_times(times: dict, n: int, parallel: int = 1, latency: float | None = None) -> dict:
    """Add one trial's planning times to ``times`` (a PlanResult's, of a batched call that planned ``n``
    worlds); returns it. The one definition of the study's planning time (issue 25 item 6):

    - ``compute`` [s]: the trial's share of the batch's compute, what its own planner would take: the
      stages the batch shares (sets, collision build, screening, re-check: ``total - ipopt``) divided by
      ``n``, plus its share of the solves: the batch's IPOPT wall x ``parallel`` (the processes that ran
      them at once; 1 for the lockstep threads, which solve one after another under the GIL) / ``n``.
      For n = 1 it is the call's ``total``.
    - ``latency`` [s]: what the driver made the trial wait, request to answer (queueing and the whole
      batch); None: the call's total.
    - ``batch_size``: n; ``batch_s`` [s]: the batched call's wall time (``total``).

    The time budget is the batch's (n x the trial's, :class:`PlanBatches`), so no trial's outcome
    depends on how long the driver made it wait.
    """
    total = float(times.get("total", 0.0))
    ipopt = min(float(times.get("ipopt", 0.0)), total)
    par = max(1, min(int(parallel), n))
    times["compute"] = (total - ipopt) / n + ipopt * par / n
    times["latency"] = total if latency is None else float(latency)
    times["batch_size"], times["batch_s"] = n, total
    return times


class PlanBatches:
    """Answers the PlanRequests of many trials with one Planner call per group and iteration.

    A group's Planner is built for its members when first needed; trials that end are masked
    out of it (``Planner.plan(worlds=...)``), and it is rebuilt for the live members once at
    most ``rebuild_fraction`` of its worlds are still live (or a new trial joins). Attributes:
    ``builds`` (Planner constructions) and ``build_s`` / ``plan_s`` (seconds spent in each).
    ``pool``: a :class:`~waitr_warp.planning.solve_pool.SolvePool`: the groups' NLPs run in its worker
    processes (see Planner).
    """

    def __init__(self, rebuild_fraction: float = REBUILD_FRACTION, pool=None, whole_groups: bool = False):
        self.rebuild_fraction = rebuild_fraction
        self.pool = pool  # a SolvePool shared by every group's Planner (None: threads in lockstep)
        self.whole_groups = whole_groups  # build for every joined trial of a group (see join), not the askers
        self.groups: dict = {}  # key -> {"planner", "ids": [trial ids in world order]}
        self.joined: dict = {}  # trial id -> (world, cfg) (whole_groups: the live trials, see join)
        self.builds, self.build_s, self.plan_s, self.calls = 0, 0.0, 0.0, 0

    def join(self, tid, world, cfg: TrialConfig) -> None:
        """A live trial that will ask (whole_groups: a rebuilt planner holds it; others plan through the mask)."""
        self.joined[tid] = (world, cfg)

    def leave(self, tid) -> None:
        self.joined.pop(tid, None)

    def build(self, worlds: list, cfg: TrialConfig):
        """The one Planner construction: ``worlds`` planned with a trial's resolved options."""
        from waitr_warp.planning.planner import Planner

        return Planner(worlds, cfg.planner_options(), device=cfg.device, pool=self.pool)

    def warm(self, key, world, cfg: TrialConfig) -> None:
        """Load (compile on a cache miss) a group's kernels before any trial asks (outside every budget)."""
        if key not in self.groups:
            t0 = time.perf_counter()
            self.build([world], cfg).warmup()
            self.build_s += time.perf_counter() - t0

    def _planner(self, key, members: dict):
        """The group's Planner and the world index of each trial id (rebuilt when it does not fit)."""
        g = self.groups.get(key)
        ids = sorted(members)
        live = len(ids)
        if self.whole_groups and g is not None:
            live = sum(t in self.joined for t in g["ids"])
        if g is not None and (ids == g["ids"] or (set(ids) <= set(g["ids"]) and live > self.rebuild_fraction * len(g["ids"]))):
            return g["planner"], {tid: g["ids"].index(tid) for tid in ids}, g
        t0 = time.perf_counter()
        cfg, askers = members[ids[0]][1], ids
        if self.whole_groups:  # every live trial of the group that will ask: the askers plan through the mask
            more = {t: (w, c) for t, (w, c) in self.joined.items() if t not in members and group_key(w, c) == key}
            ids = sorted(set(ids) | set(more))
            members = {**more, **members}
        planner = self.build([members[t][0] for t in ids], cfg)
        if g is None:
            planner.warmup()  # kernel loads (compiles on a cache miss) before any budget runs
        g = self.groups[key] = {
            "planner": planner,
            "ids": ids,
            "worlds": [members[t][0] for t in ids],
            "budget": planner.time_limit,
        }
        self.builds += 1
        self.build_s += time.perf_counter() - t0
        return planner, {tid: ids.index(tid) for tid in askers}, g

    def plan(self, requests: dict, asked: dict | None = None) -> dict:
        """requests: trial id -> (world, cfg, PlanRequest); returns trial id -> PlanResult, its ``times``
        completed by :func:`share_times`. ``asked``: trial id -> time.perf_counter() of its request
        (default: this call's start), for the latency."""
        from waitr_warp.trials.run import failed_plan

        t_call, asked = time.perf_counter(), asked or {}
        by_key: dict = {}
        for tid, (world, cfg, req) in requests.items():
            by_key.setdefault(group_key(world, cfg), {})[tid] = (world, cfg, req)
        out = {}
        for key, members in by_key.items():
            try:
                planner, index, g = self._planner(key, members)
                nw, n = planner.nworld, planner.m.n_q
                # worlds not planned get their start at rest: sets that fit (they did at warmup) and no result
                Q0 = np.array([w.q_start for w in g["worlds"]], float)
                QD0, QDD0, WP = np.zeros((nw, n)), np.zeros((nw, n)), Q0.copy()
                for tid, (_, _, req) in members.items():
                    i = index[tid]
                    Q0[i], QD0[i], QDD0[i], WP[i] = req.q0, req.qd0, req.qdd0, req.waypoint
                planner.time_limit = g["budget"] * len(members)
                t0 = time.perf_counter()
                res = planner.plan(Q0, QD0, QDD0, WP, worlds=sorted(index.values()))
                self.plan_s += time.perf_counter() - t0
                self.calls += 1
                par = self.pool.procs if self.pool is not None and len(members) > 1 else 1
                for tid, i in index.items():
                    wait = time.perf_counter() - asked.get(tid, t_call)
                    out[tid] = res[i]
                    share_times(res[i].times, len(members), par, wait)
            except Exception as e:  # noqa: BLE001 - a planner that fails brakes, it never ends a trial unsafely
                for tid in members:
                    out[tid] = failed_plan("planner_error", f"{type(e).__name__}: {e}")
        return out


# ------------------------------------------------------------------------------------------------
# tracking


class SegmentTracker:
    """Interface: the simulators and trackers of many trials, one segment per trial and call.

    ``start(tid, setup)`` builds trial ``tid``'s simulator (true parameters ``setup.params``) and
    returns its tracking state (attributes ``rep`` and ``last`` (StepReport), ``monitor``
    (TrialMonitor), ``tracking`` (dict max_e, max_edot, event), ``fault`` (TrialFault or None),
    ``controller_kind``); ``track({tid: TrackRequest})`` runs every listed trial's segment and
    returns {tid: tracking state}; ``close(tid)`` frees a finished trial's simulator.
    """

    def start(self, tid, setup: TrialSetup):
        raise NotImplementedError

    def track(self, segments: dict) -> dict:
        raise NotImplementedError

    def close(self, tid) -> None:
        pass


def drive_segment(trk, segment, step, report):
    """Run one PlanTracker segment against a per-step simulator (``step(u)``, ``report()``)."""
    trk.fault = None
    gen = trk.execute(segment.state, segment.k, segment.duration, segment.t_in)
    try:
        u = next(gen)
        while True:
            try:
                step(u)
                rep = report()
            except Exception as e:  # noqa: BLE001 - a simulator that raises ends the trial with its reason
                gen.throw(TrialFault("sim_diverged", trk.last.time, f"the simulator raised {type(e).__name__}: {e}"))
                raise AssertionError("unreachable")  # the throw leaves execute with the TrialFault
            u = gen.send(rep)
    except StopIteration:
        pass
    except TrialFault as f:
        trk.fault = f
    return trk


class CpuTracker(SegmentTracker):
    """MuJoCo C: each trial its own SimWorld and fast tracker (PlanTracker); segments run one after another."""

    def __init__(self):
        self.trials: dict = {}

    def start(self, tid, setup):
        from waitr_warp.sim.world import SimWorld

        w = setup.world
        sim = SimWorld(w.arm, w.obstacles, q0=w.q_start, timestep=setup.cfg.timestep, params=setup.params)
        trk = make_tracker(setup, sim.report())
        self.trials[tid] = (sim, trk)
        return trk

    def track(self, segments):
        out = {}
        for tid, seg in segments.items():
            sim, trk = self.trials[tid]
            out[tid] = drive_segment(trk, seg, sim.step, sim.report)
        return out

    def close(self, tid):
        self.trials.pop(tid, None)


class BatchSimTracker(SegmentTracker):
    """The trials of one batched simulator (``sim.batch.make_batch``: MuJoCo-Warp, or LoopSim) stepped
    together: each step sends every tracking world's torque in one ``step``; a world whose segment
    has ended, or that has none, gets gravity torques and is put back to its saved state when the
    call ends, so it is frozen in time exactly as a one-trial driver would leave it.

    Args: setups (TrialSetup per trial id, every trial of the batch), device, backend.
    """

    def __init__(self, setups: dict, device: str = "cpu", backend: str = "mujoco_warp"):
        from waitr_warp.sim.batch import make_batch

        self.ids = list(setups)
        ws = [setups[t].world for t in self.ids]
        self.arm = ws[0].arm
        self.sim = make_batch(
            self.arm,
            [w.obstacles for w in ws],
            [w.q_start for w in ws],
            timestep=setups[self.ids[0]].cfg.timestep,
            params=[setups[t].params for t in self.ids],
            device=device,
            backend=backend,
        )
        self.backend = self.sim.backend if hasattr(self.sim, "backend") else backend
        reps = self.sim.reports()
        self.trk = {t: make_tracker(setups[t], reps[i]) for i, t in enumerate(self.ids)}
        self.index = {t: i for i, t in enumerate(self.ids)}

    def start(self, tid, setup):
        return self.trk[tid]

    def _snap(self):
        """(device state arrays, per-world times) of every world (BatchSim keeps the times on the host)."""
        return self.sim._save(), np.array(self.sim.time, float)

    def track(self, segments):
        from waitr_warp.sim.batch import gravity_torque

        nw, n = len(self.ids), self.arm.n_q
        per_world = getattr(self.sim, "worlds", None)  # LoopSim: step only the tracking worlds
        gens, us = {}, np.zeros((nw, n))
        for t in segments:
            trk, seg = self.trk[t], segments[t]
            trk.fault = None
            g = trk.execute(seg.state, seg.k, seg.duration, seg.t_in)
            try:
                us[self.index[t]] = next(g)
                gens[t] = g
            except StopIteration:
                pass
        snap = self._snap() if per_world is None else None  # frozen worlds' state at the call's start
        frozen = {i: snap for t, i in self.index.items() if t not in gens}
        hold: dict = {}
        while gens:
            if per_world is None:
                for i in frozen:
                    if i not in hold:
                        q = self.sim.report(i).q
                        hold[i] = gravity_torque(self.arm, q) if np.all(np.isfinite(q)) else np.zeros(n)
                    us[i] = hold[i]
                self.sim.step(us)
                reps = self.sim.reports()
            else:
                reps = {}
                for t in gens:
                    i = self.index[t]
                    per_world[i].step(us[i])
                    reps[i] = per_world[i].report()
            for t in list(gens):
                i = self.index[t]
                try:
                    us[i] = gens[t].send(reps[i])
                    continue
                except StopIteration:
                    pass
                except TrialFault as f:
                    self.trk[t].fault = f
                del gens[t]
                if per_world is None:
                    frozen[i] = self._snap()
        if per_world is None and frozen:
            cur, times = self._snap()
            for i, (s, t) in frozen.items():
                for k in cur:
                    cur[k][i] = s[k][i]
                times[i] = t[i]
            self.sim._restore(cur)
            self.sim.time[:] = times
        return {t: self.trk[t] for t in segments}


# ------------------------------------------------------------------------------------------------
# the driver


@dataclass
class _Trial:
    tid: int
    spec: dict
    world: object
    cfg: TrialConfig
    gen: object
    req: object = None
    started_at: float = field(default_factory=time.time)


@dataclass
class LockstepStats:
    """What one driver run did: iterations (batched planning rounds), plan calls, Planner builds
    and the seconds in planning, tracking and batch builds."""

    rounds: int = 0
    plan_calls: int = 0
    builds: int = 0
    plan_s: float = 0.0
    track_s: float = 0.0
    build_s: float = 0.0


def run_lockstep(
    specs: list[dict],
    sim: str = "mujoco",
    device: str = "cpu",
    on_result=None,
    stats: LockstepStats | None = None,
    log=None,
    rebuild_fraction: float = REBUILD_FRACTION,
    solver_procs: int = 0,
) -> list[dict]:
    """Run the lockstep-capable specs (:func:`lockstep_capable`) whose record is missing, in this process.

    Every record is written (``OUT/trials/<world>__<method>.json``, as study.run_one does) as soon
    as its trial ends; ``on_result(res)`` sees it. ``sim``: "mujoco" (CpuTracker), "mujoco_warp"
    (one BatchSimTracker per method on ``device``) or "mujoco_loop" (BatchSimTracker over MuJoCo C
    worlds: the batched path's logic with the CPU tracker's physics, for tests). ``log(spec, iteration, PlanResult)`` sees
    every planning iteration. ``rebuild_fraction``: see :class:`PlanBatches`. ``solver_procs`` > 0:
    the NLPs of each batched iteration run in that many worker processes (a
    :class:`~waitr_warp.planning.solve_pool.SolvePool` for the whole run). Returns the new results.
    """
    from waitr_warp.trials.study import error_record, load_world, write_result

    todo = [s for s in specs if not Path(s["out"]).exists()]
    bad = [s["method"] for s in todo if not lockstep_capable(s)]
    if bad:
        raise ValueError(f"run_lockstep: methods {sorted(set(bad))} are not planned by Planner")
    stats = LockstepStats() if stats is None else stats
    results: list[dict] = []

    def finish(t: _Trial, res: dict):
        res["world"], res["method"], res["driver"] = t.spec["world"], t.spec["method"], "lockstep"
        res["started_at"], res["pid"] = t.started_at, os.getpid()
        write_result(t.spec, res)
        results.append(res)
        if on_result is not None:
            on_result(res)

    def fail(t: _Trial, e: Exception):
        import traceback

        tb = traceback.extract_tb(e.__traceback__)
        where = f" ({tb[-1].filename}:{tb[-1].lineno})" if tb else ""
        finish(t, error_record(t.spec, "exception", f"{type(e).__name__}: {e}{where}", t.started_at))

    live: dict[int, _Trial] = {}
    setups: dict[int, TrialSetup] = {}
    for tid, s in enumerate(todo):
        t = _Trial(tid, s, None, TrialConfig(**s["cfg"]), None)
        try:
            t.world = load_world(s)
            t.gen = trial_logic(t.world, t.cfg, None if log is None else (lambda i, r, s=s: log(s, i, r)))
            setups[tid] = next(t.gen)
            live[tid] = t
        except Exception as e:  # noqa: BLE001 - one bad trial stops no study
            fail(t, e)
    trackers: dict = {}
    if sim not in SIMS:
        raise ValueError(f"run_lockstep: sim {sim!r}, expected one of {SIMS}")
    if sim != "mujoco":
        for method in sorted({live[t].spec["method"] for t in live}):
            ids = [t for t in live if live[t].spec["method"] == method]
            tr = BatchSimTracker(
                {t: setups[t] for t in ids}, device=device, backend="mujoco" if sim == "mujoco_loop" else "mujoco_warp"
            )
            trackers.update({t: tr for t in ids})
    else:
        cpu = CpuTracker()
        trackers = {t: cpu for t in live}

    def advance(t: _Trial, answer) -> None:
        try:
            t.req = t.gen.send(answer)
        except StopIteration as stop:
            trackers[t.tid].close(t.tid)
            del live[t.tid]
            finish(t, stop.value)
        except Exception as e:  # noqa: BLE001
            trackers[t.tid].close(t.tid)
            del live[t.tid]
            fail(t, e)

    for tid in list(live):
        try:
            trk = trackers[tid].start(tid, setups[tid])
        except Exception as e:  # noqa: BLE001
            t = live.pop(tid)
            fail(t, e)
            continue
        advance(live[tid], trk)
    pool = None
    if solver_procs > 0 and live:
        from waitr_warp.planning.solve_pool import SolvePool

        pool = SolvePool(solver_procs)
    try:
        _lockstep_loop(live, trackers, advance, fail, stats, PlanBatches(rebuild_fraction, pool=pool))
    finally:
        if pool is not None:
            pool.close()
    return results


def _lockstep_loop(live, trackers, advance, fail, stats, batches):
    """Plan every asking trial in one batched call, then track every trial to its next request; until none is live."""
    while live:
        asking = {tid: (t.world, t.cfg, t.req) for tid, t in live.items() if isinstance(t.req, PlanRequest)}
        if asking:
            t0 = time.perf_counter()
            answers = batches.plan(asking)
            stats.plan_s += time.perf_counter() - t0
            stats.rounds += 1
            for tid, res in answers.items():
                advance(live[tid], res)
        t0 = time.perf_counter()
        while True:  # every trial tracks until it asks for its next plan (or ends)
            segs = {tid: t.req for tid, t in live.items() if isinstance(t.req, TrackRequest)}
            if not segs:
                break
            by_tracker: dict = {}
            for tid, seg in segs.items():
                by_tracker.setdefault(id(trackers[tid]), (trackers[tid], {}))[1][tid] = seg
            for tr, group in by_tracker.values():
                try:
                    done = tr.track(group)
                except Exception as e:  # noqa: BLE001 - a tracker that raises ends its trials as errors
                    for tid in group:
                        trackers[tid].close(tid)
                        fail(live.pop(tid), e)
                    continue
                for tid, trk in done.items():
                    advance(live[tid], trk)
        stats.track_s += time.perf_counter() - t0
    stats.plan_calls, stats.builds, stats.build_s = (
        stats.plan_calls + batches.calls,
        stats.builds + batches.builds,
        stats.build_s + batches.build_s,
    )


def _shard_main(conn, parent_pid: int, specs: list[dict], sim: str, device: str, solver_procs: int = 0):
    """A worker process: one lockstep driver over its share of the trials, results sent as they end."""
    from waitr_warp.interrupt import ignore_sigint
    from waitr_warp.trials.study import exit_with_parent, quiet_warp

    ignore_sigint()  # Ctrl-C is the study process's to handle (waitr_warp.interrupt)
    exit_with_parent(parent_pid)
    quiet_warp(device)
    stats = LockstepStats()
    run_lockstep(
        specs, sim=sim, device=device, on_result=lambda r: conn.send(("result", r)), stats=stats, solver_procs=solver_procs
    )
    conn.send(("stats", stats.__dict__))
    conn.close()


def run_lockstep_study(
    specs: list[dict],
    workers: int = 1,
    sim: str = "mujoco",
    device: str = "cpu",
    progress=None,
    retries: int = 1,
    stats: LockstepStats | None = None,
    solver_procs: int = 0,
) -> list[dict]:
    """Run the specs whose record is missing with the lockstep driver; returns every result (old and new).

    Methods the driver does not plan (:func:`lockstep_capable`) run one trial per process
    (study.run_study). With ``workers`` > 1 the trials are dealt round-robin to ``workers`` spawned
    processes, each a lockstep driver of its share (``sim="mujoco_warp"`` stays in this process: one
    device batch). A process that dies has its unfinished trials run again (at most ``retries``
    times), then written as "error" records (kind "worker_crashed"); records already written stand.
    ``solver_procs`` > 0: each lockstep driver solves its batches' NLPs in that many worker processes.
    """
    from waitr_warp.trials.study import error_record, run_study, write_result

    todo = [s for s in specs if not Path(s["out"]).exists()]
    done = len(specs) - len(todo)
    stats = LockstepStats() if stats is None else stats
    if progress:
        progress(done, len(specs), None)

    def on_result(res):
        nonlocal done
        done += 1
        if progress:
            progress(done, len(specs), res)

    other = [s for s in todo if not lockstep_capable(s)]
    mine = [s for s in todo if lockstep_capable(s)]
    if other:
        run_study(other, workers=workers, progress=lambda d, t, r: r is not None and on_result(r))
    nproc = min(workers, len(mine)) if sim != "mujoco_warp" else 1
    if nproc <= 1:
        if mine:
            run_lockstep(mine, sim=sim, device=device, on_result=on_result, stats=stats, solver_procs=solver_procs)
    else:
        _run_shards(mine, nproc, sim, device, on_result, retries, stats, write_result, error_record, solver_procs)
    return [json.loads(Path(s["out"]).read_text()) for s in specs]


def _run_shards(todo, nproc, sim, device, on_result, retries, stats, write_result, error_record, solver_procs=0):
    import multiprocessing as mp
    from multiprocessing.connection import wait

    from waitr_warp.interrupt import children_ignore_sigint
    from waitr_warp.trials.study import death_reason

    ctx = mp.get_context("spawn")
    attempts: dict[str, int] = {}
    running = {}  # conn -> (proc, specs)

    def launch(share):
        parent, child = ctx.Pipe()
        proc = ctx.Process(
            target=_shard_main,
            args=(child, os.getpid(), share, sim, device, solver_procs),
            daemon=True,
            name="waitr-lockstep-worker",
        )
        with children_ignore_sigint():
            proc.start()
        child.close()
        running[parent] = (proc, share)

    try:
        for i in range(nproc):
            launch(todo[i::nproc])
        while running:
            ready = wait(list(running))
            for conn in ready:
                proc, share = running[conn]
                try:
                    kind, payload = conn.recv()
                except (EOFError, OSError):
                    kind, payload = "died", None
                if kind == "result":
                    on_result(payload)
                    continue
                del running[conn]
                conn.close()
                proc.join(5)
                if kind == "stats":
                    for k, v in payload.items():
                        setattr(stats, k, getattr(stats, k) + v)
                    continue
                lost = [s for s in share if not Path(s["out"]).exists()]
                again = []
                for s in lost:
                    n = attempts[s["out"]] = attempts.get(s["out"], 0) + 1
                    if n <= retries:
                        again.append(s)
                    else:
                        rec = error_record(
                            s, "worker_crashed", death_reason(proc) + (f" (after {n} attempts)" if n > 1 else ""), attempts=n
                        )
                        write_result(s, rec)
                        on_result(rec)
                if again:
                    launch(again)
    finally:
        for conn, (proc, _) in running.items():
            proc.kill()
            proc.join()
            conn.close()
