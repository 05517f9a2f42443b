"""One ARMTD trial: receding-horizon planning (Alg. 1 of the paper) with plans played back in MuJoCo.

Each iteration plans from the current plan's state at t_p while the arm moves along the current plan
for t_p; when no plan is certified the arm follows the current plan's braking tail to rest and plans
again from rest; ``max_failures`` consecutive failures end the trial as a safe stop (stuck).

Tracking is kinematic, as ARMTD assumes (perfect tracking of the planned trajectory): at every
MuJoCo step (1 ms) the arm's qpos/qvel are set to the plan's, MuJoCo's collision detection looks for
contacts of the arm's geoms (the three cylinders of radius 0.146 m, ``data/fetch.toml``) with the
obstacles and, through explicit pairs, between the first and third physical links; ``mj_inverse``
gives the torques the motion needs (reported against the URDF efforts, not enforced: ARMTD has no
torque model). A crash is any such contact; joint position/speed limits are checked at every step.
"""

from __future__ import annotations

import math
import time

import mujoco
import numpy as np

from waitr_warp.errors import InputError
from waitr_warp.model.joint_space import wrap_diff
from waitr_warp.model.mjcf import world_mjcf

from . import trajectory as T
from .planner import ArmtdPlanner

GOAL_TOLERANCE = math.pi / 30  # every joint within this of the goal [rad], at rest
SL_STEP = 1.0  # straight-line waypoint distance ahead of q [rad, max norm]; the paper gives none
#: goal rules: "rest", a certified plan's rest point within GOAL_TOLERANCE of the goal on every joint
#: (the arm then stops there; ours); "pass", any executed 1 ms state within it, moving or not (the
#: authors' public code checks every stored state of the trajectory: docs/armtd.md)
GOAL_RULES = ("rest", "pass")
#: norms of the straight-line lookahead: "max" (ours) or "2" (the authors' code: 2-norm in joint space)
SL_NORMS = ("max", "2")
#: the protocol of the authors' public code (docs/armtd.md, armtd8): links of radius
#: 0.073 m (model.fetch_arm), a 0.2 rad 2-norm lookahead, the pass rule, 1000 iterations per trial
AUTHORS = {"link_radius": 0.073, "sl_step": 0.2, "sl_norm": "2", "goal_rule": "pass", "max_iterations": 1000}
#: link volumes of a trial: "cylinder" (cylinders of the link radius around the link segments, ours and the
#: paper's text) or "cube" (each segment swept by an axis-aligned cube of half-side the link radius: the
#: authors' code, which buffers every obstacle by ``buffer_dist / 2 * eye(3)``)
VOLUMES = ("cylinder", "cube")
#: radius [m] of the planning arm's cylinders with the cube volume: the segment itself, up to 1 um
#: (the cube, added to each volume's box by ``ArmtdSettings.cube``, is the whole buffer)
CUBE_CORE = 1e-6
#: the trial protocols ``waitr study --protocol`` selects for ARMTD (run_trial keyword arguments):
#: "project" (run_trial's defaults: 0.146 m cylinders, 1 rad max-norm lookahead, rest rule, 200
#: iterations, 5 failures) and "authors" (the authors' public code: the cube of half-side 0.073 m,
#: the whole robot collidable, 0.2 rad 2-norm lookahead, pass rule, 1000 iterations)
PROTOCOLS = {
    "project": {},
    "authors": {
        "volume": "cube",
        "link_radius": 0.073,
        "robot_body": True,
        "sl_step": 0.2,
        "sl_norm": "2",
        "goal_rule": "pass",
        "max_iterations": 1000,
    },
}
#: the outcome of a trial refused before it starts: its start is in contact for the set-up's volumes
REFUSED = "refused"


def _with_self_pairs(xml: str, geoms: list) -> str:
    pairs = "".join(f'<pair geom1="{a}" geom2="{b}"/>' for a, b in geoms)
    return xml.replace("<actuator>", f"<contact>{pairs}</contact><actuator>", 1) if pairs else xml


class Playback:
    """MuJoCo model of the Fetch and the scene's boxes, driven kinematically along plans."""

    def __init__(
        self,
        arm,
        volumes,
        pairs,
        obstacles,
        q0,
        timestep: float = 0.001,
        goal=None,
        goal_tolerance: float = GOAL_TOLERANCE,
        cube: float = 0.0,
    ):
        """``cube`` > 0 [m]: the link volumes are the authors' (segments swept by that cube); contacts are
        then found by ``geometry.cube_checks`` at every state (exact), besides MuJoCo's cylinders (which
        should be of radius ``cube``, inside the cube volume, for the torques)."""
        self.cube, self.volumes, self.pairs, self.obstacles = float(cube), volumes, pairs, obstacles
        self.arm = arm
        names = [j.child for j in arm.robot.joints]
        geoms = []  # each ARMTD volume is the cylinders of its frame and the frame before it
        for a, b in pairs:
            ga = [f"{names[f]}_capsule" for f in (volumes[a].frame - 1, volumes[a].frame)]
            gb = [f"{names[f]}_capsule" for f in (volumes[b].frame - 1, volumes[b].frame)]
            geoms += [(x, y) for x in ga for y in gb]
        xml = _with_self_pairs(world_mjcf(arm, obstacles, q0, timestep, object_mode="none"), geoms)
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.dt = timestep
        self.time = 0.0
        self.n_q = arm.n_q
        self.obst = {mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"obstacle_{i}") for i in range(len(obstacles))}
        self.lo, self.hi = np.asarray(arm.lower), np.asarray(arm.upper)
        self.effort = np.asarray(arm.torque_limit)
        self.events: list = []
        self.max_torque_ratio = 0.0
        self.max_speed = 0.0
        self.path_length = 0.0
        self.q = np.asarray(q0, float).copy()
        # the first executed state within goal_tolerance of ``goal`` on every joint (time [s]), if any
        self.goal, self.goal_tol, self.goal_time = (None if goal is None else np.asarray(goal, float)), goal_tolerance, None
        self.cont = ~np.isfinite(self.lo)
        self.set(self.q, np.zeros(self.n_q), np.zeros(self.n_q))

    def set(self, q, qd, qdd, cube_hits=None):
        """Put the arm at (q, qd, qdd) and record its contacts; ``cube_hits``: this state's (collides,
        self-intersects) by ``geometry.cube_checks`` when already computed (``follow`` batches them)."""
        d = self.data
        d.qpos[: self.n_q], d.qvel[: self.n_q], d.qacc[: self.n_q] = q, qd, qdd
        mujoco.mj_forward(self.model, d)
        d.qacc[: self.n_q] = qdd  # mj_forward overwrote it with the free (unactuated) acceleration
        for i in range(d.ncon):
            c = d.contact[i]
            if c.dist < 0.0:
                g1, g2 = int(c.geom1), int(c.geom2)
                kind = "collision" if (g1 in self.obst or g2 in self.obst) else "self_intersection"
                self._event(
                    kind,
                    f"{mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, g1)} / "
                    f"{mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, g2)}, depth {-c.dist:.2e} m",
                )
        if self.cube > 0:
            if cube_hits is None:
                h, x = self._cube_checks(np.asarray(q)[None])
                cube_hits = (h[0], x[0])
            if cube_hits[0]:
                self._event("collision", f"the {self.cube} m cube-swept links touch an obstacle")
            if cube_hits[1]:
                self._event("self_intersection", f"the {self.cube} m cube-swept links touch each other")
        mujoco.mj_inverse(self.model, d)
        self.max_torque_ratio = max(self.max_torque_ratio, float(np.max(np.abs(d.qfrc_inverse[: self.n_q]) / self.effort)))
        bad = np.flatnonzero((q < self.lo - 1e-9) | (q > self.hi + 1e-9))
        if bad.size:
            self._event("joint_limit", f"joint {int(bad[0]) + 1} at {q[bad[0]]:.4f}")
        self.path_length += float(np.linalg.norm(np.asarray(q) - self.q))
        self.q = np.asarray(q, float).copy()
        if (
            self.goal is not None
            and self.goal_time is None
            and np.abs(wrap_diff(self.q - self.goal, self.cont)).max() <= self.goal_tol
        ):
            self.goal_time = self.time
        self.max_speed = max(self.max_speed, float(np.abs(qd).max()))

    def contacts_at(self, q) -> list[str]:
        """The contacts of the volumes at configuration q (obstacles and self pairs; "" details), without
        moving the playback (its state, events and statistics are unchanged)."""
        d, out = self.data, []
        d.qpos[: self.n_q] = q
        mujoco.mj_forward(self.model, d)
        for i in range(d.ncon):
            c = d.contact[i]
            if c.dist < 0.0:
                g1, g2 = (mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in (c.geom1, c.geom2))
                out.append(f"{g1} / {g2}, depth {-c.dist:.2e} m")
        if self.cube > 0:
            h, x = self._cube_checks(np.asarray(q, float)[None])
            out += (["cube-swept links touch an obstacle"] if h[0] else []) + (
                ["cube-swept links touch each other"] if x[0] else []
            )
        d.qpos[: self.n_q] = self.q
        mujoco.mj_forward(self.model, d)
        return out

    def _cube_checks(self, Q):
        from .geometry import cube_checks

        return cube_checks(self.arm, self.volumes, self.pairs, Q, self.obstacles, self.cube)

    def passed(self) -> str:
        """The stop reason of a trial ended by the "pass" goal rule."""
        return f"passed within the goal tolerance at t = {self.goal_time:.3f} s"

    def _event(self, kind, detail):
        if not any(e["kind"] == kind for e in self.events):
            self.events.append({"kind": kind, "time": self.time, "detail": detail})

    def follow(self, q0, qd0, ka, t_from: float, t_to: float, t_p: float, t_f: float):
        """Move along the plan (q0, qd0, ka) from plan time t_from to t_to, one MuJoCo step at a time."""
        n = max(int(round((t_to - t_from) / self.dt)), 0)
        states = [T.state(q0, qd0, ka, t_from + i * self.dt, t_p, t_f) for i in range(1, n + 1)]
        hits = self._cube_checks(np.array([x[0] for x in states])) if self.cube > 0 and n else None
        for i in range(1, n + 1):
            q, qd, qdd = states[i - 1]
            self.time += self.dt
            if hits is None:
                self.set(q, qd, qdd)
            else:
                self.set(q, qd, qdd, (hits[0][i - 1], hits[1][i - 1]))
            if self.goal_time is not None:  # goal rule "pass": the trial ends at this state
                break


class StraightLineHLP:
    """Waypoint on the straight joint-space line from q to the goal, ``step`` [rad] ahead of q (in the
    max norm, or the 2-norm with ``norm="2"``), or the goal itself when it is nearer. goal: (n_q,) [rad]; cont: (n_q,)
    bool, the continuous joints,
    on which the line takes the shorter way round (wrapped difference in [-pi, pi))."""

    def __init__(self, goal, cont, step: float = SL_STEP, norm: str = "max"):
        if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
            raise ValueError(f"straight-line step = {step!r}: must be a finite number > 0 [rad]")
        if norm not in SL_NORMS:
            raise ValueError(f"straight-line norm = {norm!r}: expected one of {', '.join(SL_NORMS)}")
        self.goal, self.cont, self.step = np.asarray(goal, float), np.asarray(cont, bool), float(step)
        self.norm = norm

    def waypoint(self, q):
        """(n_q,) waypoint [rad] for the configuration q (n_q,) [rad], in q's unwrapped coordinates."""
        d = wrap_diff(self.goal - q, self.cont)
        n = np.abs(d).max() if self.norm == "max" else float(np.linalg.norm(d))
        return q + (d if n <= self.step else d * (self.step / n))


def run_trial(
    scene,
    hlp: str = "sl",
    settings=None,
    device: str = "cpu",
    max_iterations: int = 200,
    max_failures: int = 5,
    goal_tolerance: float = GOAL_TOLERANCE,
    log=None,
    planner=None,
    hlp_options=None,
    warm_start: bool = False,
    sl_step: float = SL_STEP,
    sl_norm: str = "max",
    goal_rule: str = "rest",
    volume: str = "cylinder",
    link_radius: float | None = None,
    robot_body: bool = False,
) -> dict:
    """Run ARMTD on ``scene`` (waitr_warp.armtd.scene.Scene) with the straight-line ("sl") or the
    RRT-Connect ("rrt", waitr_warp.armtd.rrt) high-level planner; returns a JSON-ready result (outcome,
    violations, times, path). ``hlp_options``: RrtOptions, a dict or a "key=value,..." string (rrt only).
    When the RRT finds no path the waypoints fall back to the straight line (``hlp_info.found`` false;
    ``hlp_info.not_searched`` says why when the start or the goal is not clear by the RRT's margin).
    ``warm_start``: IPOPT starts from the executing plan's k^a (in the new K^a's coordinates,
    clipped), else from the centre of K^a. ``sl_step``: the straight-line waypoint's distance ahead of
    the current q [rad] in the ``sl_norm`` ("max" or "2"; StraightLineHLP; also the RRT's fallback
    line). ``goal_rule`` (:data:`GOAL_RULES`): "rest" (a certified plan that comes to rest within
    ``goal_tolerance`` of the goal; the arm stops there) or "pass" (the first executed state within
    it ends the trial as a goal, as the authors' code counts). Without ``planner`` the arm's link
    cylinders are the scene's ``link_radius`` (default 0.146 m); the result's ``link_radius`` is the
    radius the trial planned and detected crashes with.

    ``volume`` (:data:`VOLUMES`): "cylinder" (links of radius ``link_radius``, default the scene's) or
    "cube" (each link segment swept by the axis-aligned cube of half-side ``link_radius``, default 0.073
    m: the authors' volume; planned as the segment plus ``ArmtdSettings.cube``, crashes found exactly by
    ``geometry.cube_checks``). ``robot_body``: the Fetch's floor, base, torso tower and head
    (``scene.BODY``) are obstacles too, for planning and crash detection (scenes that carry them
    already, e.g. the authors', are unchanged). A start in contact for these volumes (obstacles or
    self-intersection) refuses the trial before it starts: outcome :data:`REFUSED`, no plan, no crash;
    a goal in contact is flagged (``goal_in_contact``)."""
    from dataclasses import replace

    from .model import ArmtdSettings, fetch_arm
    from .scene import AUTHORS_RADIUS, with_body

    if goal_rule not in GOAL_RULES:
        raise ValueError(f"goal_rule = {goal_rule!r}: expected one of {', '.join(GOAL_RULES)}")
    if volume not in VOLUMES:
        raise ValueError(f"volume = {volume!r}: expected one of {', '.join(VOLUMES)}")
    t_wall = time.perf_counter()
    obstacles = with_body(scene.obstacles) if robot_body else list(scene.obstacles)
    r = link_radius if link_radius is not None else scene.link_radius
    cube = 0.0
    if planner is not None:
        cube = float(planner.m.settings.cube)
        sim_arm = fetch_arm(cube) if cube > 0 else planner.m.arm
    elif volume == "cube":
        cube = float(AUTHORS_RADIUS if r is None else r)
        settings = replace(settings or ArmtdSettings(), cube=cube)
        plan_arm, sim_arm = fetch_arm(CUBE_CORE), fetch_arm(cube)
    else:
        plan_arm = None if r is None else fetch_arm(r)
        sim_arm = plan_arm if plan_arm is not None else fetch_arm()
    from .model import load_volumes

    vols, pairs = load_volumes(sim_arm)
    sim = Playback(
        sim_arm,
        vols,
        pairs,
        obstacles,
        scene.start,
        goal=scene.goal if goal_rule == "pass" else None,
        goal_tolerance=goal_tolerance,
        cube=cube,
    )
    refused = [e for e in sim.events if e["kind"] in ("collision", "self_intersection")]  # at the start
    goal_contact = sim.contacts_at(scene.goal)
    if refused:
        return _refused_result(scene, hlp, device, refused, goal_contact, goal_rule, vols, cube, volume, robot_body, t_wall)
    pl = planner or ArmtdPlanner(obstacles, arm=plan_arm, settings=settings, device=device)
    m = pl.m
    arm, s = m.arm, m.settings
    t_p, t_f = s.t_plan, s.t_final
    cont = ~np.isfinite(arm.lower)
    pl.warmup(scene.start)
    if hlp == "sl":
        H = StraightLineHLP(scene.goal, cont, sl_step, sl_norm)
        hlp_info = {"sl_step": float(sl_step), "sl_norm": sl_norm}
    elif hlp == "rrt":
        from .rrt import PathFollowerHLP, RrtOptions, RrtPlanner

        opt = (
            hlp_options
            if isinstance(hlp_options, RrtOptions)
            else (RrtOptions.from_dict(hlp_options) if isinstance(hlp_options, dict) else RrtOptions.parse(hlp_options))
        )
        # the cube volume: checked exactly (segments swept by the cube), obstacles and self pairs
        rrt_obs = [(np.asarray(c, float), np.asarray(sz, float)) for c, sz in obstacles]
        try:
            r = RrtPlanner(m, rrt_obs, opt, cube).plan(scene.start, scene.goal)
        except InputError as e:  # start or goal not clear by the RRT's margin (e.g. a goal in contact)
            r = {"found": False, "path": None, "not_searched": str(e)}
            # a start or goal nearer the boxes than the margin (or, for cylinders, than the octagonal
            # prisms' corners) but clear: search with no margin, then with the 16-gonal prisms
            for margin, turns in ((0.0, 2), (0.0, 4)) if cube == 0 else ((0.0, 2),):
                try:
                    r = RrtPlanner(m, rrt_obs, replace(opt, margin=margin), cube, turns).plan(scene.start, scene.goal)
                    r["margin_used"], r["turns_used"] = margin, turns
                    break
                except InputError as e0:  # not clear for these prisms (in contact: nothing to search toward)
                    r["not_searched"] = str(e0)
        H = (
            PathFollowerHLP(r["path"], cont, opt.lookahead)
            if r["found"]
            else StraightLineHLP(scene.goal, cont, sl_step, sl_norm)
        )
        hlp_info = {k: v for k, v in r.items() if k != "path"}
        hlp_info["path"] = r["path"].tolist() if r["found"] else None
        hlp_info["options"] = {k: getattr(opt, k) for k in opt.__dataclass_fields__}
    else:
        raise ValueError(f"unknown high-level planner {hlp!r} (ARMTD has sl and rrt)")
    z = np.zeros(arm.n_q)
    q, qd = scene.start.copy(), z.copy()
    plan = None  # (q0, qd0, ka) of the plan being executed
    times, iterations, failures, braking = [], 0, 0, 0
    outcome, stop_reason = "iteration_limit", f"iteration limit ({max_iterations}) reached"
    while iterations < max_iterations:
        if plan is not None:
            q, qd, _ = T.state(*plan, t_p, t_p, t_f)
        k_init = None
        if warm_start and plan is not None:
            # the executing plan's acceleration in the new iteration's K^a coordinates (eq. 36-37)
            c, dk = s.ka_box(qd)
            k_init = np.clip((plan[2] - c) / dk, -1.0, 1.0)
        res = pl.plan(q, qd, H.waypoint(q), k_init=k_init)[0]
        iterations += 1
        times.append(res.times.get("total", 0.0))
        if log:
            log(iterations, res)
        if plan is not None:
            sim.follow(*plan, 0.0, t_p, t_p, t_f)
        if sim.events:
            break
        if sim.goal_time is not None:  # goal_rule "pass": an executed state reached the goal box
            outcome, stop_reason = "goal", sim.passed()
            plan = None  # the trial ends here (the authors' rule), the arm is not brought to rest
            break
        if res.ok:
            failures = 0
            plan = (q.copy(), qd.copy(), pl.ka(0, res.k))
            q_end = T.state(*plan, t_f, t_p, t_f)[0]
            if np.abs(wrap_diff(q_end - scene.goal, cont)).max() <= goal_tolerance:
                sim.follow(*plan, 0.0, t_f, t_p, t_f)
                outcome, stop_reason = "goal", ""
                if sim.goal_time is not None:
                    stop_reason = sim.passed()
                break
        else:
            failures += 1
            braking += 1
            stop_reason = f"iteration {iterations}: {res.status} ({res.reason})"
            if plan is not None:
                sim.follow(*plan, t_p, t_f, t_p, t_f)
                q, qd = T.state(*plan, t_f, t_p, t_f)[0], z.copy()
                plan = None
            if sim.goal_time is not None:
                outcome, stop_reason = "goal", sim.passed()
                break
            if failures >= max_failures:
                outcome, stop_reason = "safe_stop", f"{max_failures} consecutive failed plans; last: {stop_reason}"
                break
        if sim.events:
            break
    if plan is not None and outcome not in ("goal",) and not sim.events:
        sim.follow(*plan, 0.0, t_f, t_p, t_f)
    if sim.events:
        outcome = "violation"
        e = sim.events[0]
        stop_reason = f"{e['kind']} at t = {e['time']:.3f} s ({e['detail']})"
    dist = float(np.linalg.norm(wrap_diff(scene.goal - scene.start, cont)))
    arr = np.array(times)
    return {
        "world": scene.name,
        "planner": "armtd",
        "hlp": hlp,
        "device": device,
        "outcome": outcome,
        "crashed": any(e["kind"] in ("collision", "self_intersection") for e in sim.events),
        "error": None,
        "violations": sim.events,
        "iterations": iterations,
        "braking_iterations": braking,
        "stop_reason": stop_reason,
        "planning_time_s": {
            "mean": float(arr.mean()) if arr.size else None,
            "median": float(np.median(arr)) if arr.size else None,
            "p95": float(np.percentile(arr, 95)) if arr.size else None,
            "max": float(arr.max()) if arr.size else None,
        },
        "planning_times_s": [float(x) for x in times],
        "normalized_path_distance": sim.path_length / dist if outcome == "goal" and dist > 0 else None,
        "goal_distance_rad": float(np.abs(wrap_diff(sim.q - scene.goal, cont)).max()),
        "max_torque_ratio": sim.max_torque_ratio,
        "max_speed_rad_s": sim.max_speed,
        "max_slip_m": None,
        "max_tilt_rad": None,
        "hlp_info": hlp_info,
        "goal_rule": goal_rule,
        "link_radius": float(cube if cube > 0 else m.volumes[0].radius),
        "volume": "cube" if cube > 0 else "cylinder",
        "robot_body": bool(robot_body),
        "goal_in_contact": goal_contact,
        "sim_time_s": sim.time,
        "wall_time_s": time.perf_counter() - t_wall,
    }


def _refused_result(scene, hlp, device, contacts, goal_contact, goal_rule, vols, cube, volume, robot_body, t_wall) -> dict:
    """The result of a trial refused before it starts (its start in contact): outcome REFUSED."""
    return {
        "world": scene.name,
        "planner": "armtd",
        "hlp": hlp,
        "device": device,
        "outcome": REFUSED,
        "crashed": False,
        "error": None,
        "violations": [],
        "start_contacts": contacts,
        "iterations": 0,
        "braking_iterations": 0,
        "stop_reason": f"refused: the start is in contact for these volumes ({contacts[0]['detail']})",
        "planning_time_s": {"mean": None, "median": None, "p95": None, "max": None},
        "planning_times_s": [],
        "normalized_path_distance": None,
        "goal_distance_rad": None,
        "max_torque_ratio": None,
        "max_speed_rad_s": 0.0,
        "max_slip_m": None,
        "max_tilt_rad": None,
        "hlp_info": {},
        "goal_rule": goal_rule,
        "link_radius": float(cube if cube > 0 else vols[0].radius),
        "volume": "cube" if cube > 0 else "cylinder",
        "robot_body": bool(robot_body),
        "goal_in_contact": goal_contact,
        "sim_time_s": 0.0,
        "wall_time_s": time.perf_counter() - t_wall,
    }


def run_spec(spec: dict) -> dict:
    """A study spec (waitr_warp.trials.study) of method armtd+sl / armtd+rrt: a scene file or a Random
    Obstacles index of a seed."""
    from .scene import load_scene, random_scene

    cfg = spec["cfg"]
    scene = load_scene(spec["path"]) if spec.get("path") else random_scene(spec["index"], spec["seed"])
    scene.name = spec["world"]
    proto = cfg.get("armtd_protocol") or "project"
    if proto not in PROTOCOLS:
        raise ValueError(f"armtd_protocol = {proto!r}: expected one of {', '.join(PROTOCOLS)}")
    kw = dict(PROTOCOLS[proto])
    kw.update(
        {
            k: cfg[k]
            for k in ("max_iterations", "max_failures", "goal_tolerance", "hlp_options", "sl_step", "sl_norm", "goal_rule")
            if cfg.get(k) is not None
        }
    )
    res = run_trial(scene, hlp=cfg.get("hlp", "sl"), **kw)
    res["armtd_protocol"] = proto
    return res
