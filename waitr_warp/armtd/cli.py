"""``waitr run SCENE --planner armtd``: one ARMTD trial on a Fetch scene, printed as a table."""

from __future__ import annotations

import json

from rich.markup import escape
from rich.table import Table

from waitr_warp import checks as C
from waitr_warp.errors import InputError


def run_armtd(scenario, hlp, device, json_out, max_iterations, max_failures, goal_tolerance, quiet, console, hlp_options=None):
    """Validate the options, run the trial, print the result (and write JSON with ``--json``)."""
    from .rrt import RrtOptions
    from .run import GOAL_TOLERANCE, run_trial
    from .scene import load_scene

    if hlp not in ("sl", "rrt"):
        raise InputError(C.CLI, "--hlp", hlp, "ARMTD takes sl (straight line) or rrt (RRT-Connect path)")
    if hlp_options and hlp != "rrt":
        raise InputError(C.CLI, "--hlp-options", hlp_options, "only --hlp rrt takes options")
    opts = RrtOptions.parse(hlp_options, C.CLI) if hlp == "rrt" else None
    if device != "cpu":
        raise InputError(C.CLI, "--device", device, "ARMTD runs on cpu here")
    C.quiet_warp_init()  # CUDA was not asked for: no CUDA-driver warning
    mi = 200 if max_iterations is None else C.int_range("--max-iterations", max_iterations, 1, 100000)
    mf = 5 if max_failures is None else C.int_range("--max-failures", max_failures, 1, 100000)
    tol = GOAL_TOLERANCE if goal_tolerance is None else goal_tolerance
    C.float_range("--goal-tolerance", tol, C.GOAL_TOLERANCE_MIN, 3.1416, unit="rad")
    C.out_file("--json", json_out)
    scene = load_scene(scenario)

    def log(i, res):
        if not quiet:
            console.print(
                escape(
                    f"iter {i:3d}  {res.status:10s} {1e3 * res.times.get('total', 0):7.1f} ms  "
                    f"active {res.n_active:4d}/{res.n_rows}  {res.reason}"
                )
            )

    r = run_trial(scene, hlp=hlp, max_iterations=mi, max_failures=mf, goal_tolerance=tol, log=log, hlp_options=opts)
    t = Table(title=escape(f"{scene.name}: armtd+{hlp} on cpu (kinematic tracking, MuJoCo playback)"))
    t.add_column("field")
    t.add_column("value")
    pt = r["planning_time_s"]
    for a, b in (
        ("outcome", r["outcome"]),
        ("iterations", r["iterations"]),
        ("braking iterations", r["braking_iterations"]),
        ("violations", ", ".join(f"{v['kind']}@{v['time']:.2f}s" for v in r["violations"]) or "none"),
        ("solve time mean/median/max [ms]", "/".join(f"{1e3 * pt[k]:.1f}" for k in ("mean", "median", "max"))),
        ("normalized path distance", r["normalized_path_distance"]),
        ("goal distance [rad]", f"{r['goal_distance_rad']:.3f}"),
        ("max |torque| / effort (inverse dynamics)", f"{r['max_torque_ratio']:.2f}"),
        *(
            (
                (
                    "RRT path",
                    (
                        f"found: {len(r['hlp_info']['path'])} points, {r['hlp_info']['length_rad']:.2f} rad, "
                        if r["hlp_info"]["found"]
                        else "NOT found (straight line used), "
                    )
                    + f"{r['hlp_info']['samples']} samples, {r['hlp_info']['time_s']:.1f} s",
                ),
            )
            if hlp == "rrt"
            else ()
        ),
        ("stop reason", r["stop_reason"] or "-"),
        ("wall time [s]", f"{r['wall_time_s']:.1f}"),
    ):
        t.add_row(escape(a), escape(str(b)))
    console.print(t)
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps(r, indent=2))
        console.print(escape(f"wrote {json_out}"))
