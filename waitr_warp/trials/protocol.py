"""The evaluation protocol of WAITR's simulation study (Sec. V; Table II), as data.

Each value below is the default of a trial; every one of them can be overridden from a scenario
TOML (``[planner]`` table) or the command line, and the values a trial ran with are stored in its
record (``result["protocol"]``).

Sources:
- t_p = 1 s, t_f = 2 s: WAITR Sec. V-B.2 ("In all experiments, t_p = 1.0 s and t_f = 2.0 s").
- k range pi/72 rad on every joint in simulation: WAITR Sec. V-B.2.
- 40 time intervals over t_f (50 ms each), iteration caps (SL-HLP 2000, GB-HLP 1000), the
  consecutive-failure streak that ends a trial (SL-HLP 6, GB-HLP 3) and the goal test (every joint
  within pi/30 rad of the goal, continuous joints wrapped, at rest): the authors' simulation
  scripts for Table II (settings only, as facts; no code taken).

Outcomes (``OUTCOMES``), each trial exactly one:
- ``goal``: the arm came to rest with every joint within ``goal_tolerance`` of the goal;
- ``safe_stop``: ``max_failures`` consecutive planning iterations failed, and the arm braked to rest;
- ``iteration_limit``: the iteration cap ended the trial (the paper counts it as a safe stop);
- ``violation``: the physics measured a constraint violation (slip, tip, lift-off, collision,
  limits, tracking bound) — whatever else happened;
- ``error``: the trial could not run to an end (a non-finite or diverging simulation, a crashed
  worker); never counted as a goal or a safe stop;
- ``refused``: the trial was not run, its start being in contact for its set-up's volumes (ARMTD on
  the authors' scenes, ``waitr_warp.armtd.run.REFUSED``); never a goal, a safe stop or a crash.
"""

from __future__ import annotations

from dataclasses import dataclass

from waitr_warp.checks import GOAL_TOLERANCE, REST_SPEED  # noqa: F401  (the goal test)

OUTCOMES = ("goal", "safe_stop", "iteration_limit", "violation", "error", "refused")

# the goal test, GOAL_TOLERANCE [rad] per joint (max norm, wrapped) at rest (joint speeds <= REST_SPEED [rad/s]),
# is imported above from waitr_warp.checks: below the scenario parser, which takes it as goal_tolerance's default


@dataclass(frozen=True)
class MethodProtocol:
    """Per-HLP trial limits: ``max_iterations`` planning iterations, ``max_failures`` in a row."""

    max_iterations: int
    max_failures: int


HLP_PROTOCOL = {"sl": MethodProtocol(2000, 6), "graph": MethodProtocol(1000, 3)}


def method_protocol(hlp: str) -> MethodProtocol:
    """The authors' caps for a high-level planner kind ("sl" or "graph")."""
    try:
        return HLP_PROTOCOL[hlp]
    except KeyError:
        raise ValueError(f"unknown high-level planner {hlp!r} (sl or graph)") from None


def final_outcome(outcome: str, stop_reason: str, violations: list[dict], error: dict | None) -> tuple[str, str]:
    """The trial's outcome and stop reason once its loop has ended: an error (the trial could not run to
    its end) wins over everything, then any measured violation (the earliest names the reason), else
    the loop's own ``outcome`` / ``stop_reason``. ``violations``: dicts with kind, time [s], detail."""
    if violations and error is None:
        outcome = "violation"
        first = min(violations, key=lambda v: v["time"])
        stop_reason = f"{first['kind']} at t = {first['time']:.3f} s" + (f" ({first['detail']})" if first["detail"] else "")
    if error is not None:
        outcome = "error"
    return outcome, stop_reason


def paper_columns(summary_row: dict) -> tuple[int, int, int]:
    """(goals, safe stops, violations) as Table II counts them: the iteration cap is a safe stop.

    Trials that ended in ``error`` are in none of the three columns (they are shown apart)."""
    return (summary_row["goals"], summary_row["safe_stops"] + summary_row["iteration_limits"], summary_row["violations"])


TABLE_II = {"waitr+sl": (44, 56, 0), "waitr+graph": (91, 9, 0), "armour+graph": (64, 30, 6)}
"""WAITR Table II (100 random worlds): goals / safe stops / violations per method."""
