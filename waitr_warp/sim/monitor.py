"""Accumulate :class:`~waitr_warp.sim.world.StepReport` s over a trial and classify failures.

Thresholds (chosen by experiment, MuJoCo 4.1.0 / mujoco-warp 4.0.0, 1 ms step, contact settings of
waitr_warp.model.mjcf, noslip on; the numbers are re-measured by tests/test_sim_physics.py and
tests/test_batch_sim.py):

- Slip: measured as relative sliding, not as distance from the trial's start pose. ``StepReport.slip``
  (distance from the start pose) also grows by creep, which is not sliding: (1) on a static tilted
  tray MuJoCo's soft friction creeps downhill 0.023 / 0.044 / 0.065 / 0.088 mm per 10 s at 5 / 10 /
  15 / 20 deg (mu 0.6; the same in MuJoCo C and MuJoCo-Warp, rig and arm world), i.e. ~1 mm over
  a 120 s trial; waitr_warp.model.mjcf's noslip_iterations = 10 removes it (<= 2e-4 mm per 10 s in both,
  drift <= 0.005 mm in 120 s). (2) On a rotating tray the object drifts outward at a speed growing
  with the centripetal acceleration (a step-discretisation effect that noslip does NOT remove):
  0.11 mm during a 1 s, 0.5 rad joint-1 swing (<= 0.27 mm/s), 0.47 mm at <= 0.83 mm/s when joints
  1, 2, 4 swing together near their velocity limits (1.34 rad/s), 0.7 mm per 1 s at 1.6 rad/s of
  joint 1 (above its limit). That creep is as large as the slides to be caught, so a per-plan
  displacement threshold cannot separate them; speed can: real slides move at tens of mm/s.
  Rule: the monitor keeps an anchor that follows the object (its position ``StepReport.rel`` in
  the contact plane) at most ``CREEP_SPEED = 2 mm/s`` (2.4x the fastest creep measured); the slide
  is the distance of the object from the anchor, and ``SLIP_THRESHOLD = 0.25 mm`` of slide is a
  slip event. Creep never accumulates a slide (measured slide 0 on every creep case above); a slide
  at speed v accumulates at v - 2 mm/s. Measured on the rig with the tilt raised from 20 deg past
  the 31 deg friction angle and back (sin^2 bump, real slides at 20-90 mm/s peak): a 0.28 mm slide
  (33 deg, 140 ms) measures 0.21 mm and is not flagged, 0.42 mm (160 ms) measures 0.32 mm and is
  flagged, 0.49 mm (170 ms) 0.38 mm, 0.61 mm (40 deg, 50 ms) 0.54 mm: the smallest slide caught is
  ~0.3-0.4 mm (what is reported: :class:`TrialMonitor`).
- ``TILT_THRESHOLD = 0.05 rad`` (2.9 deg): soft-contact rocking stays below 0.015 rad away from the
  tipping limit (0.025 rad at 97% of it); a box that tips passes 0.05 rad within ~0.1 s.
- ``GAP_THRESHOLD = 1 mm``: the resting soft contact penetrates ~0.11 mm (gap ~ -0.1 mm); a tray
  falling at 1.1 g leaves the object 44 mm behind in 0.3 s.
- collisions: any arm/tray-obstacle or object-obstacle contact (geom margins are 0, so a contact
  means penetration).

Event kinds (``KINDS``): "slip", "tip", "lift_off", "collision", "torque_limit", "joint_limit"
(position limit) and "velocity_limit" (kept separate from "joint_limit"). Once an object slides
MuJoCo's box contacts chatter, so a slip is often followed by tip/lift_off events: the primary cause
is :attr:`TrialMonitor.first_event`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .world import StepReport

SLIP_THRESHOLD = 0.00025  # [m] slide beyond creep
CREEP_SPEED = 0.002  # [m/s] relative speed tolerated as creep
TILT_THRESHOLD = 0.05  # [rad]
GAP_THRESHOLD = 0.001  # [m]
KINDS = ("slip", "tip", "lift_off", "collision", "torque_limit", "joint_limit", "velocity_limit")
_BREACH_KIND = {"position": "joint_limit", "velocity": "velocity_limit", "torque": "torque_limit"}


@dataclass
class Event:
    """First occurrence of one failure kind.

    Attributes:
        kind: one of KINDS. time: first time it was seen [s]. value: the measurement then (slip [m],
            tilt [rad], gap [m], penetration [m], or the joint value). detail: e.g. geom or joint names.
        count: number of steps on which it was seen.
    """

    kind: str
    time: float
    value: float
    detail: str = ""
    count: int = 1


@dataclass
class TrialMonitor:
    """Running maxima and failure events over a trial.

    Attributes:
        slip_threshold [m], tilt_threshold [rad], gap_threshold [m]: event thresholds.
        creep_speed [m/s]: relative object speed the slip measure tolerates as creep.
        slip [m]: the current slide (creep-tolerant, see the module docstring); max_slip [m]: its
            maximum; total_slip [m]: the sum of its increases (the distance slid in excess of creep);
            max_drift [m]: the largest ``StepReport.slip`` (distance from the trial's start pose,
            creep included); plan_slips [m] / plan_starts [s]: max slide per plan window
            (:meth:`new_plan` starts one; the first window starts with the first report).
        max_tilt [rad], max_gap [m] (lowest-point height above the contact plane),
        max_penetration [m] of obstacle contacts, collisions: set of (geom, obstacle) pairs seen,
        events: {kind: Event}, steps: reports seen.
    """

    slip_threshold: float = SLIP_THRESHOLD
    tilt_threshold: float = TILT_THRESHOLD
    gap_threshold: float = GAP_THRESHOLD
    creep_speed: float = CREEP_SPEED
    max_slip: float = 0.0
    total_slip: float = 0.0
    max_drift: float = 0.0
    plan_slips: list = field(default_factory=list)
    plan_starts: list = field(default_factory=list)
    max_tilt: float = 0.0
    max_gap: float = float("-inf")
    max_penetration: float = 0.0
    collisions: set = field(default_factory=set)
    events: dict = field(default_factory=dict)
    steps: int = 0
    slip: float = 0.0
    _ax: float | None = None  # the slip anchor (x, y) in the contact plane [m]
    _ay: float = 0.0
    _last_t: float = 0.0

    def _event(self, kind, t, value, detail=""):
        ev = self.events.get(kind)
        if ev is None:
            self.events[kind] = Event(kind, t, float(value), detail)
        else:
            ev.count += 1

    def new_plan(self, t: float | None = None) -> None:
        """Mark a plan boundary at time ``t`` [s] (default: the last report's time): the following
        reports count towards a new entry of :attr:`plan_slips`. The slip measure itself runs on
        across plan boundaries (a slide that straddles one is measured whole)."""
        self.plan_starts.append(self._last_t if t is None else float(t))
        self.plan_slips.append(0.0)

    def _update_slip(self, r: StepReport) -> float:
        """Creep-tolerant slide: distance of the object from an anchor that follows it at most
        ``creep_speed`` (see the module docstring). Plain float math (the anchor is kept as two floats)."""
        rel = r.rel
        px, py = float(rel[0]), float(rel[1])
        t = r.time
        dt = t - self._last_t
        if self._ax is None or dt < 0.0:  # first report, or a reset world
            self._ax, self._ay, self._last_t = px, py, t
            return 0.0
        dx, dy = px - self._ax, py - self._ay
        n = math.hypot(dx, dy)
        step = self.creep_speed * dt
        if n <= step:
            self._ax, self._ay = px, py
        else:
            f = step / n
            self._ax, self._ay = self._ax + dx * f, self._ay + dy * f
        self._last_t = t
        return math.hypot(px - self._ax, py - self._ay)

    def update(self, r: StepReport) -> None:
        """Fold in one report."""
        self.steps += 1
        slip = self._update_slip(r)
        if slip > self.slip:
            self.total_slip += slip - self.slip
        self.slip = slip
        if slip > self.max_slip:
            self.max_slip = slip
        if not self.plan_slips:
            self.plan_starts.append(r.time)
            self.plan_slips.append(0.0)
        if slip > self.plan_slips[-1]:
            self.plan_slips[-1] = slip
        if r.slip > self.max_drift:
            self.max_drift = r.slip
        if r.tilt > self.max_tilt:
            self.max_tilt = r.tilt
        if r.gap > self.max_gap:
            self.max_gap = r.gap
        if slip > self.slip_threshold:
            self._event("slip", r.time, slip, f"drift from start {1e3 * r.slip:.3g} mm")
        if r.tilt > self.tilt_threshold:
            self._event("tip", r.time, r.tilt)
        if r.gap > self.gap_threshold:
            self._event("lift_off", r.time, r.gap)
        if r.arm_contacts or r.object_contacts:
            hits = [(a, b, p) for a, b, p in r.arm_contacts] + [("object", b, p) for b, p in r.object_contacts]
            for a, b, p in hits:
                self.collisions.add((a, b))
                self.max_penetration = max(self.max_penetration, p)
            a, b, p = max(hits, key=lambda h: h[2])
            self._event("collision", r.time, p, f"{a} - {b}")
        for br in r.breaches:
            self._event(_BREACH_KIND[br.kind], r.time, br.value, f"joint {br.joint + 1} limit {br.limit:g}")

    @property
    def failed(self) -> bool:
        return bool(self.events)

    @property
    def first_event(self) -> Event | None:
        """The earliest event (the primary cause of failure), or None."""
        return min(self.events.values(), key=lambda e: e.time, default=None)

    def summary(self) -> dict:
        """Plain-JSON summary: maxima (SI units), event kinds with first time and value."""
        first = self.first_event
        return {
            "max_slip_m": self.max_slip,
            "total_slip_m": self.total_slip,
            "max_drift_m": self.max_drift,
            "plan_max_slip_m": list(self.plan_slips),
            "max_tilt_rad": self.max_tilt,
            "max_gap_m": self.max_gap if self.steps else 0.0,
            "max_penetration_m": self.max_penetration,
            "collisions": sorted(f"{a} - {b}" for a, b in self.collisions),
            "events": {
                k: {"time": e.time, "value": e.value, "detail": e.detail, "steps": e.count} for k, e in self.events.items()
            },
            "first_event": None if first is None else first.kind,
            "failed": self.failed,
            "steps": self.steps,
        }
