"""The ``waitr`` command line. Every command accepts TOML scenarios and CSV worlds.

Bad input prints one line naming the file, field and value, and exits with code 2.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Optional

import numpy as np
import typer
from rich.markup import escape
from typer.core import TyperGroup

from waitr_warp import checks as C
from waitr_warp.errors import REMOVED_OPTIONS, InputError, WaitrError
from waitr_warp.options import MAX_TILT_DEG, PLANNER

# typer may carry its own copy of click: take its exception classes from the one it exports
_CLICK_ERRORS = {c.__name__: c for c in typer.BadParameter.__mro__}
_ClickException, _UsageError = _CLICK_ERRORS["ClickException"], _CLICK_ERRORS["UsageError"]


class _OneLineErrors(TyperGroup):
    """Usage errors (unknown option, a value of the wrong type, a missing argument) as one line
    ``error: <command line>: ...`` with exit code 2, like every other bad input."""

    def get_command(self, ctx, name):
        cmd = super().get_command(ctx, name)
        for p in getattr(cmd, "params", ()):
            fn = LAZY_HELP.get((name, p.name))
            if fn is not None and not getattr(type(p), "lazy_help", False):
                p.__class__ = _lazy_help_class(type(p), fn)
        return cmd

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        try:
            rv = super().main(args=args, prog_name=prog_name, complete_var=complete_var, standalone_mode=False, **extra)
        except _ClickException as e:
            if not standalone_mode:
                raise
            cmd = f" (see: {e.ctx.command_path} --help)" if getattr(e, "ctx", None) is not None else ""
            msg = " ".join(e.format_message().split())
            typer.echo(f"error: {C.CLI}: {msg}{cmd}", err=True)
            sys.exit(2 if isinstance(e, _UsageError) else e.exit_code)
        except typer.Abort:
            if not standalone_mode:
                raise
            typer.echo("Aborted!", err=True)
            sys.exit(1)
        if standalone_mode:
            sys.exit(rv if isinstance(rv, int) else 0)
        return rv


def _lazy_help_class(base, fn):
    """``base`` (a click parameter class) whose help text is ``fn()``, computed when it is shown (from a
    registry that is slow to import)."""
    return type(
        "Lazy" + base.__name__,
        (base,),
        {"__slots__": (), "lazy_help": True, "help": property(lambda self: fn(), lambda self, v: None)},
    )


def _stages_help() -> str:
    from waitr_warp.bench import stages_help

    return H(stages_help())


LAZY_HELP = {("bench", "stages"): _stages_help}  # (command, parameter) -> help text, built when shown


app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    cls=_OneLineErrors,
    help="WAITR: certifiably safe planning for arms carrying unsecured objects.",
)
worlds_app = typer.Typer(no_args_is_help=True, cls=_OneLineErrors, help="Random obstacle worlds (WAITR Sec. V-C protocol).")
app.add_typer(worlds_app, name="worlds")


def H(text: str) -> str:
    """Help text with its bracketed units ([m], [s], [rad], ...) kept literal (not Rich markup)."""
    return escape(text)


def _given(ctx, *names: str) -> list[str]:
    """The options among ``names`` (parameter names) given on the command line, not left at their default."""

    def given(n):
        src = ctx.get_parameter_source(n)  # an enum of typer's click, which may not be the installed one
        return src is not None and src.name not in ("DEFAULT", "DEFAULT_MAP")

    return [n for n in names if given(n)]


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _fail(e: Exception, code: int = 2):
    typer.secho(f"error: {e}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code)


PICTURE_SUFFIXES = (".png", ".rrd", ".svg", ".pdf", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff", ".webp")


@app.command()
def demo(
    seconds: float = typer.Option(3.0, help=H("Length of the demo trajectory [s], in [0.01, 60] (at least 10 steps of 1 ms).")),
    scenario: Optional[Path] = typer.Option(
        None,
        help=H("Scenario (TOML or CSV): move from its start toward its goal. [default: the embedded world]"),
        show_default=False,
    ),
):
    """Carry the object along a fixed smooth trajectory in MuJoCo and report the measured slip."""
    try:
        C.float_range("--seconds", seconds, C.MIN_SIM_STEPS * C.SIM_TIMESTEP, 60.0, unit="s")
        if scenario is not None:
            from waitr_warp.scenes.scenario import load_scenario

            load_scenario(scenario)  # one clear line for a bad file, before MuJoCo starts
        from waitr_warp.demo import run_demo

        C.quiet_warp_init()  # the demo's monitor runs Warp on the CPU: no CUDA probe
        run_demo(scenario=scenario, seconds=seconds)
    except (InputError, WaitrError) as e:
        _fail(e)


@app.command()
def show(
    scenario: Path = typer.Argument(..., help=H("Scenario TOML or CSV world, or a Fetch (ARMTD) scene.")),
    out: Optional[Path] = typer.Option(
        None,
        help=H(
            "Picture to write: .png (MuJoCo, matplotlib fallback), .rrd (rerun) or another matplotlib format (.svg, .pdf, .jpg, .eps, .ps, .tif, .webp). [default: <scenario>.png next to the scenario]"
        ),
    ),
    renderer: str = typer.Option("auto", help=H("PNG renderer: auto, mujoco or matplotlib.")),
):
    """Print a summary of a world (object, uncertainty, start/goal tilt and clearances, obstacles, settings) and write a picture of it at start and goal."""
    try:
        if renderer not in ("auto", "mujoco", "matplotlib"):
            raise InputError(C.CLI, "--renderer", renderer, "expected auto, mujoco or matplotlib")
        C.out_file("--out", out if out is not None else Path(scenario).with_suffix(".png"), PICTURE_SUFFIXES)
        from waitr_warp.show import show_world

        show_world(scenario, out, renderer=renderer)
    except (InputError, WaitrError) as e:
        _fail(e)


def _wrote(paths, folder, what: str) -> str:
    """One line saying where the files went: the file, or the folder with the first and last names."""
    if len(paths) == 1:
        return f"wrote {paths[0]}"
    return f"wrote {len(paths)} {what} ({Path(paths[0]).name} ... {Path(paths[-1]).name}): {folder}"


@worlds_app.command("generate")
def worlds_generate(
    ctx: typer.Context,
    n: int = typer.Option(..., "--n", help=H("Number of worlds, 1 to 100000.")),
    seed: int = typer.Option(
        0, help=H("Random seed >= 0 (the same seed gives the same worlds; world i depends only on seed and i).")
    ),
    out: Path = typer.Option(..., help=H("Output folder: writes world_000.csv, world_001.csv, ...")),
    obstacles: int = typer.Option(10, help=H("Box obstacles per world (at most 1000).")),
    size_min: float = typer.Option(0.01, help=H("Smallest obstacle side length [m].")),
    size_max: float = typer.Option(0.05, help=H("Largest obstacle side length [m].")),
    region: str = typer.Option(
        "-0.9,0.9,-0.9,0.9,0.0,1.2",
        help=H(
            "Box for obstacle centres xmin,xmax,ymin,ymax,zmin,zmax [m] (also kept within 0.9 m of the shoulder and above the floor)."
        ),
    ),
    max_tilt: float = typer.Option(
        MAX_TILT_DEG, help=H("Largest tilt of the tray's contact normal from vertical at start and goal [deg], in (0, 90].")
    ),
    min_separation: float = typer.Option(0.5, help=H("Smallest ||q_goal - q_start|| [rad].")),
    between: float = typer.Option(
        0.3, help=H("Fraction of obstacles placed near the straight joint-space path from start to goal, in [0, 1].")
    ),
    fmt: str = typer.Option(
        "csv",
        "--format",
        help=H("csv (WAITR world format) or toml (full scenario); --robot fetch writes TOML scenes (ARMTD's format) only."),
    ),
    robot: str = typer.Option(
        "gen3",
        help=H(
            "gen3 (WAITR worlds), or fetch: ARMTD's Random Obstacles (4, 8, ..., 40 boxes of 1-50 cm by world index; --obstacles and the tray options do not apply)."
        ),
    ),
    style: str = typer.Option(
        "paper",
        help=H(
            "With --robot fetch: paper (centres in the arm's reach) or authors (the rules of the ARMTD authors' public generator: centres in a box, 5 cm gaps, base, tower, head and floor as obstacles)."
        ),
    ),
):
    """Generate random worlds (WAITR Sec. V-C): start/goal uniform within joint limits, collision-free, tray near level, object at rest."""
    try:
        from waitr_warp.scenes.scenario import MAX_OBSTACLES

        C.int_range("--n", n, 1, C.MAX_RANDOM_WORLDS)
        C.int_range("--seed", seed, 0)
        if robot not in ("gen3", "fetch"):
            raise InputError(C.CLI, "--robot", robot, "expected gen3 or fetch")
        if robot == "gen3" and style != "paper":
            raise InputError(C.CLI, "--style", style, "applies to --robot fetch only")
        if robot == "fetch":
            from waitr_warp.armtd.scene import STYLES
            from waitr_warp.armtd.scene import generate_cli as fetch_generate

            if style not in STYLES:
                raise InputError(C.CLI, "--style", style, f"expected one of {', '.join(STYLES)}")
            if fmt != "toml" and _given(ctx, "fmt"):
                raise InputError(
                    C.CLI,
                    "--format",
                    fmt,
                    "--robot fetch writes ARMTD scenes, which are TOML only "
                    "(the CSV world format holds Gen3 worlds): leave --format out or give toml",
                )
            for name in _given(ctx, "obstacles", "size_min", "size_max", "region", "max_tilt", "min_separation", "between"):
                raise InputError(
                    C.CLI,
                    _flag(name),
                    ctx.params[name],
                    "does not apply to --robot fetch (ARMTD's Random Obstacles: 4, 8, ..., 40 boxes of 1-50 cm by world index)",
                )
            C.out_dir("--out", out)
            C.quiet_warp_init()  # the scene checks build ARMTD's model on the CPU: no CUDA probe
            paths = fetch_generate(n=n, seed=seed, out=out, style=style)
            print(_wrote(paths, out, "ARMTD scenes"))
            return
        C.int_range("--obstacles", obstacles, 0, MAX_OBSTACLES)
        for flag, v in (
            ("--size-min", size_min),
            ("--size-max", size_max),
            ("--max-tilt", max_tilt),
            ("--min-separation", min_separation),
            ("--between", between),
        ):
            C.float_range(flag, v)
        C.out_dir("--out", out)
        from waitr_warp.scenes.worlds import generate_cli

        paths = generate_cli(
            n=n,
            seed=seed,
            out=out,
            n_obstacles=obstacles,
            size_range=(size_min, size_max),
            region=region,
            fmt=fmt,
            max_tilt_deg=max_tilt,
            min_separation=min_separation,
            between=between,
        )
        print(_wrote(paths, out, "worlds"))
    except (InputError, WaitrError) as e:
        _fail(e)


@app.command()
def bench(
    device: str = typer.Option("cpu", help=H("Warp device: cpu, cuda or cuda:N.")),
    json_out: Optional[Path] = typer.Option(None, "--json", help=H("Write the records (a JSON list) to this file.")),
    repeats: int = typer.Option(20, help=H("Timed calls per stage (after the warm-up), >= 1.")),
    stages: Optional[str] = typer.Option(None, help="(the stage registry's names, filled in when shown)"),
    nmono: str = typer.Option(
        str(PLANNER.nmono),
        help=H("PZ term budget(s) timed by every stage, each 4 to 64, e.g. 8 or 8,16 (8: the planner's default)."),
    ),
    intervals: str = typer.Option("40,128", help=H("Numbers of time intervals, each 1 to 1000, e.g. 40,128.")),
    ref_repeats: int = typer.Option(3, help=H("Timed runs of the numpy PZ reference of the trajectory and fk stages, >= 1.")),
    ref_intervals: int = typer.Option(10, help=H("Time the reference FK on this many intervals, scaled linearly (0: all).")),
    reference: bool = typer.Option(
        True,
        help=H(
            "Time each stage's reference (named under the table: the numpy PZ code, point RNEAs, the same work one world after another, ...) in the same run; ratio = reference median / stage median."
        ),
    ),
    tightness: bool = typer.Option(
        False,
        help=H(
            "Also compute and print the tightness table (PZ widths over sampled ranges, the first --intervals value, each --nmono)."
        ),
    ),
    tightness_json: Optional[Path] = typer.Option(
        None, help=H("Write the tightness rows to this JSON file (implies --tightness).")
    ),
    cold: bool = typer.Option(False, help=H("Use an empty kernel cache so the load column includes compiles.")),
    nworld: str = typer.Option(
        "1,16",
        help=H(
            "Batch size(s) of the batch and planning_batch stages (worlds planned at once; batch: N worlds x 10 obstacles), e.g. 1,16."
        ),
    ),
    error_layer: str = typer.Option(
        PLANNER.error_layer,
        "--error-layer",
        "--dense-err",
        help=H("Tracking errors in the dense affine error layer: off, er ((e, r) factors) or box ((e, e_dot))."),
    ),
    kernel_times: bool = typer.Option(
        False,
        help=H(
            "Print each kernel's time per call after each stage: GPU time from Warp's activity timing on CUDA, wall time of each kernel launch on the CPU (launches run synchronously there)."
        ),
    ),
    solver_procs: int = typer.Option(
        0, help=H("planning_batch: IPOPT worker processes, 0 to 256 (0: one per core but one, at most nworld).")
    ),
    solver: str = typer.Option(
        PLANNER.solver,
        help=H(
            "planning_batch: the NLP solver timed, ipopt (pool and threads) or device (the device solver, IPOPT on the same batch beside it)."
        ),
    ),
    candidates: str = typer.Option(
        "256",
        help=H("candidates: numbers M of candidate k of one world scored against its sets computed once, e.g. 256,4096."),
    ),
    arena_layout: str = typer.Option(
        "auto",
        help=H(
            "Arena memory order(s) timed by rnea+constraints and batch: auto (interleaved on CUDA, thread on the CPU), thread, interleaved or thread,interleaved."
        ),
    ),
    block_dim: str = typer.Option(
        "0",
        help=H(
            "CUDA block size(s) of the per-interval kernels for rnea+constraints and batch: 0 (spread over the SMs) and/or multiples of 32, e.g. 0,256."
        ),
    ),
    nmono_e: Optional[int] = typer.Option(None, "--nmono-e", hidden=True, help="Removed (the keyed error layer)."),
):
    """Time the pipeline's stages (median, p10-p90; kernel load apart), each beside its reference (ratio = reference median / stage median)."""
    try:
        device = C.resolve_device(device)
        C.int_range("--repeats", repeats, 1)
        C.int_range("--ref-repeats", ref_repeats, 1)
        C.int_range("--ref-intervals", ref_intervals, 0)
        C.out_file("--json", json_out)
        C.out_file("--tightness-json", tightness_json)
        if nmono_e is not None:
            raise InputError("<command line>", "--nmono-e", nmono_e, REMOVED_OPTIONS["nmono_e"])
        if error_layer not in ("off", "er", "box"):
            raise InputError("<command line>", "--error-layer", error_layer, "expected off, er or box")
        from waitr_warp.bench import run_cli

        run_cli(
            device=device,
            json_out=json_out,
            repeats=repeats,
            stages=stages,
            nmono=nmono,
            intervals=intervals,
            ref_repeats=ref_repeats,
            ref_intervals=ref_intervals,
            reference=reference,
            tightness_report=tightness or tightness_json is not None,
            tightness_json=tightness_json,
            cold=cold,
            nworld=nworld,
            error_layer=error_layer,
            kernel_times=kernel_times,
            solver_procs=solver_procs,
            solver=solver,
            candidates=candidates,
            arena_layout=arena_layout,
            block_dim=block_dim,
        )
    except (InputError, WaitrError) as e:
        _fail(e)


def _check_trial_options(max_iterations, v_m, device, max_failures=None, goal_tolerance=None) -> str:
    C.int_range("--max-iterations", max_iterations, 1, C.MAX_ITERATIONS)
    C.int_range("--max-failures", max_failures, 1, C.MAX_ITERATIONS)
    C.float_range("--goal-tolerance", goal_tolerance, C.GOAL_TOLERANCE_MIN, float(np.pi), unit="rad")
    lo, hi = C.V_M_RANGE
    C.float_range("--v-m", v_m, lo, hi, unit="J")
    return C.resolve_device(device)


MAX_IT_HELP = H(
    "Planning iterations per trial, 1 to 100000 (the cap ends a trial as iteration_limit). [default: the scenario's planner.max_iterations, else the protocol's: waitr/armour 2000 for sl, 1000 for graph; armtd 200 (1000 with --protocol authors)]"
)
MAX_FAIL_HELP = H(
    "Consecutive failed plans that end a trial as safe_stop. [default: the scenario's planner.max_failures, else the protocol's: waitr/armour 6 for sl, 3 for graph; armtd 5]"
)
GOAL_TOL_HELP = H(
    "Goal test: every joint within this of the goal (wrapped), at rest [rad], in [1e-5, pi] (1e-5: one 1 ms step at the rest speed). [default: the scenario's planner.goal_tolerance, pi/30]"
)
NMONO_HELP = H(
    "PZ term budget of the planner, 4 to 64 (8 by default; 10 with --error-layer er certifies V_M 0.015 with the authors' k range)."
)
ERR_HELP = H(
    "Tracking errors in the PZ-RNEA: off (independent radii), er or box (the dense affine error layer, (e, r) or (e, e_dot) factors)."
)


def _check_planner_options(nmono: int, error_layer: str) -> None:
    C.int_range("--nmono", nmono, 4, 64)
    if error_layer not in ("off", "er", "box"):
        raise InputError(C.CLI, "--error-layer", error_layer, "expected off, er or box")


V_M_HELP = H(
    "Override the controller's V_M [J], in [1e-9, 1] (below 1e-9 the tracking bounds are under what a 1 ms step resolves). [default: the scenario's controller.V_M, 0.001 for CSV worlds]"
)


SOLVER_HELP = H(
    "WAITR/ARMOUR NLP solver: ipopt (per world on the host, the reference) or device (the batched SQP / interior-point solver on the Warp device; every k still passes the exact re-check)."
)


def _check_solver(solver: str) -> None:
    from waitr_warp.api_checks import SOLVERS

    if solver not in SOLVERS:
        raise InputError(C.CLI, "--solver", solver, f"expected {' or '.join(SOLVERS)}")


#: options of the WAITR/ARMOUR planner (PZ reachability) that ARMTD has no use for
PZ_OPTIONS = ("v_m", "nmono", "error_layer")


def _refuse_for_armtd(ctx) -> None:
    """ARMTD (zonotopes of a kinematic arm, no robust controller) takes no PZ options: refuse those given."""
    for name in _given(ctx, *PZ_OPTIONS):
        raise InputError(
            C.CLI,
            _flag(name),
            ctx.params[name],
            "does not apply to ARMTD (its reachable sets have "
            "no tracking-error layer, term budget or V_M): only --planner waitr/armour take it",
        )


@app.command()
def run(
    ctx: typer.Context,
    scenario: Path = typer.Argument(..., help=H("Scenario TOML or CSV world.")),
    planner: str = typer.Option(
        "waitr", help=H("waitr, armour (no contact constraints) or armtd (ARMTD on the Fetch; a Fetch scene, hlp sl or rrt).")
    ),
    hlp: str = typer.Option("sl", help=H("High-level planner: sl (straight line) or graph; rrt for armtd.")),
    device: str = typer.Option("cpu", help=H("Warp device for the reachable sets: cpu, cuda or cuda:N.")),
    json_out: Optional[Path] = typer.Option(None, "--json", help=H("Write the trial result as JSON to this file.")),
    rrd: Optional[Path] = typer.Option(None, help=H("Write a rerun recording (.rrd) of the run.")),
    png: Optional[Path] = typer.Option(None, help=H("Write a PNG of the contact-constraint margins.")),
    max_iterations: Optional[int] = typer.Option(None, help=MAX_IT_HELP, show_default=False),
    max_failures: Optional[int] = typer.Option(None, help=MAX_FAIL_HELP, show_default=False),
    goal_tolerance: Optional[float] = typer.Option(None, help=GOAL_TOL_HELP, show_default=False),
    v_m: Optional[float] = typer.Option(None, "--v-m", help=V_M_HELP, show_default=False),
    nmono: int = typer.Option(PLANNER.nmono, help=NMONO_HELP),
    error_layer: str = typer.Option(PLANNER.error_layer, help=ERR_HELP),
    solver: str = typer.Option(PLANNER.solver, help=SOLVER_HELP),
    quiet: bool = typer.Option(False, help=H("No per-iteration lines.")),
    hlp_options: Optional[str] = typer.Option(
        None,
        help=H("ARMTD's --hlp rrt options, key=value,... (seed, step, margin, max_samples, shortcut, lookahead, planned)."),
        show_default=False,
    ),
):
    """Run one closed-loop trial: plan in receding horizon, track in MuJoCo, measure violations."""
    import json

    from rich.console import Console
    from rich.table import Table

    console = Console(width=None if sys.stdout.isatty() else 140)
    try:  # every check before the scenario's kernels load
        if planner == "armtd":  # ARMTD on the Fetch (waitr_warp.armtd): its own scene format and trial
            from waitr_warp.armtd.cli import run_armtd

            _refuse_for_armtd(ctx)
            if solver != PLANNER.solver:
                raise InputError(C.CLI, "--solver", solver, "ARMTD plans with IPOPT only: only --planner waitr/armour take it")
            if rrd is not None or png is not None:
                raise InputError(
                    C.CLI,
                    "--rrd" if rrd is not None else "--png",
                    str(rrd or png),
                    "the rerun recording and the margin plot are of WAITR/ARMOUR trials: only --json with armtd",
                )
            return run_armtd(
                scenario, hlp, device, json_out, max_iterations, max_failures, goal_tolerance, quiet, console, hlp_options
            )
        if planner not in ("waitr", "armour"):
            raise InputError(C.CLI, "--planner", planner, "expected waitr, armour or armtd")
        if hlp_options is not None:
            raise InputError(C.CLI, "--hlp-options", hlp_options, "only --planner armtd --hlp rrt takes options")
        if hlp not in ("sl", "graph"):
            raise InputError(C.CLI, "--hlp", hlp, "expected sl or graph")
        dev = _check_trial_options(max_iterations, v_m, device, max_failures, goal_tolerance)
        _check_planner_options(nmono, error_layer)
        _check_solver(solver)
        C.out_file("--json", json_out)
        C.out_file("--rrd", rrd, (".rrd",))
        C.out_file("--png", png, (".png",))
        from waitr_warp.scenes.scenario import load_scenario
        from waitr_warp.trials.run import TrialConfig, run_trial

        world = load_scenario(scenario)
        cfg = TrialConfig(
            planner=planner,
            hlp=hlp,
            device=dev,
            max_iterations=max_iterations,
            V_M=v_m,
            max_failures=max_failures,
            goal_tolerance=goal_tolerance,
            nmono=nmono,
            error_layer=error_layer,
            solver=solver,
        )

        def log(i, res):
            if not quiet:
                console.print(
                    escape(
                        f"iter {i:3d}  {res.status:10s} {1e3 * res.times.get('total', 0):7.1f} ms  "
                        f"active {res.n_active:4d}/{res.n_rows}  {res.reason}"
                    )
                )

        if rrd is not None or png is not None:
            from waitr_warp.trials.record import record_trial

            result = record_trial(world, cfg, rrd=rrd, png=png, log=log)
        else:
            result = run_trial(world, cfg, log=log)
    except (InputError, WaitrError) as e:
        _fail(e)
    t = Table(title=escape(f"{world.name}: {planner}+{hlp} on {dev}"))
    t.add_column("field")
    t.add_column("value")
    pt = result["planning_time_s"]
    rows = [
        ("outcome", result["outcome"]),
        ("iterations", result["iterations"]),
        ("braking iterations", result["braking_iterations"]),
        ("violations", ", ".join(f"{v['kind']}@{v['time']:.2f}s" for v in result["violations"]) or "none"),
        (
            "planning time median/p95/max [ms]",
            "/".join(f"{1e3 * pt[k]:.1f}" if pt[k] is not None else "-" for k in ("median", "p95", "max")),
        ),
        ("max slip [mm]", f"{1e3 * result['max_slip_m']:.3f}"),
        ("max tilt [deg]", f"{np.degrees(result['max_tilt_rad']):.3f}"),
        ("goal distance [rad]", f"{result['goal_distance_rad']:.3f}"),
        ("stop reason", result["stop_reason"] or "-"),
        ("wall time [s]", f"{result['wall_time_s']:.1f}"),
    ]
    for a, b in rows:
        t.add_row(escape(a), escape(str(b)))
    console.print(t)
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps(result, indent=2))
    for p in (json_out, rrd, png):
        if p is not None:
            console.print(escape(f"wrote {p}"), soft_wrap=True)


@app.command()
def study(
    ctx: typer.Context,
    worlds: Optional[Path] = typer.Option(
        None, help=H("Folder of .toml/.csv worlds (distinct file stems). [default: random worlds]"), show_default=False
    ),
    random: Optional[int] = typer.Option(
        None,
        "--random",
        help=H("Number of random worlds (1 to 100000) when --worlds is not given; not with --worlds. [default: 3]"),
        show_default=False,
    ),
    seed: int = typer.Option(0, help=H("Seed of the random worlds, >= 0.")),
    methods: str = typer.Option(
        ",".join(("waitr+sl", "waitr+graph", "armour+graph")),
        help=H(
            "Comma-separated planner+hlp, each at most once (planner waitr|armour|not, hlp sl|graph; not = the NoT reactive controller; or armtd+sl, armtd+rrt on Fetch scenes)."
        ),
    ),
    device: str = typer.Option("cpu", help=H("Warp device: cpu, cuda or cuda:N.")),
    workers: int = typer.Option(
        1, help=H("Parallel trial processes (local backend; Ray uses every CPU of its nodes), 1 to 256.")
    ),
    backend: str = typer.Option(
        "local",
        help=H(
            "local or ray: a Ray cluster (RAY_ADDRESS, else the one `ray start` started on this machine, else a new local one; docs/service.md)."
        ),
    ),
    out: Path = typer.Option(
        Path("runs/study"),
        help=H(
            "Output folder. Re-running resumes it: trials already done with the same settings are skipped; trials done with other settings are refused (see --rerun)."
        ),
    ),
    max_iterations: Optional[int] = typer.Option(None, help=MAX_IT_HELP, show_default=False),
    max_failures: Optional[int] = typer.Option(None, help=MAX_FAIL_HELP, show_default=False),
    goal_tolerance: Optional[float] = typer.Option(None, help=GOAL_TOL_HELP, show_default=False),
    protocol: str = typer.Option(
        "project",
        help=H(
            "ARMTD trials' protocol: project (links as cylinders of the scene's radius, default 0.146 m; 1 rad max-norm lookahead; a plan resting within the goal tolerance; 200 iterations, 5 failures) or authors (the authors' code: links swept by a 0.073 m cube, the robot's base, tower, head and floor collidable, 0.2 rad 2-norm lookahead, any executed state within the tolerance, 1000 iterations, 5 failures). A start in contact for the volumes is refused (outcome refused)."
        ),
    ),
    v_m: Optional[float] = typer.Option(None, "--v-m", help=V_M_HELP, show_default=False),
    nmono: int = typer.Option(PLANNER.nmono, help=NMONO_HELP),
    error_layer: str = typer.Option(PLANNER.error_layer, help=ERR_HELP),
    sim: str = typer.Option(
        "auto",
        help=H(
            "Simulator: auto (picked from measured rates for the device, world count and cores: MuJoCo C on a CPU-only host, and with the service and process drivers), mujoco (MuJoCo C per trial) or mujoco_warp (all worlds of a method batched; the lockstep driver)."
        ),
    ),
    rerun: bool = typer.Option(
        False,
        "--rerun",
        help=H("Run again the trials in --out whose recorded settings differ from these (instead of refusing)."),
    ),
    ipopt_hessian: str = typer.Option(
        "cost",
        help=H(
            "WAITR/ARMOUR IPOPT Hessian: cost (the cost's exact Hessian, constraint curvature left out) or lbfgs (limited-memory, the earlier default)."
        ),
    ),
    solver: str = typer.Option(PLANNER.solver, help=SOLVER_HELP),
    driver: str = typer.Option(
        "auto",
        help=H(
            "service (trials advance independently in --workers processes on MuJoCo C; their plans are batched: by one planning service for all of them with --device cuda, by each process over its own trials on the CPU), lockstep (every live trial plans in one batched call per iteration, then tracks; --workers splits the trials over processes; the driver of --sim mujoco_warp), process (one trial per worker process, its own planner: the reference) or auto (service with --device cuda, process on the CPU: the faster measured; lockstep with --sim mujoco_warp); NoT and ARMTD trials run one per process. With --backend ray: service runs a planning service and one trial actor per CPU on every node, process one trial per Ray task."
        ),
    ),
    solver_procs: int = typer.Option(
        0,
        help=H(
            "Service and lockstep drivers: solve each batch's NLPs (IPOPT) in this many worker processes, on the screened rows copied to the host once per batch, 0 to 256 (0: in threads, one after another; cyipopt holds the GIL)."
        ),
    ),
):
    """Run every method on every world (WAITR Table II), resumable; writes summary.json, CSV, plots."""
    import time as _time

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from waitr_warp.trials import study as S

    console = Console(width=None if sys.stdout.isatty() else 140)
    t0 = _time.perf_counter()
    try:  # every check before the first world loads
        if backend not in ("local", "ray"):
            raise InputError(C.CLI, "--backend", backend, "expected local or ray")
        if driver not in ("auto",) + S.DRIVERS:
            raise InputError(C.CLI, "--driver", driver, f"expected auto, {', '.join(S.DRIVERS)}")
        C.int_range("--solver-procs", solver_procs, 0, 256)
        if sim not in ("auto", "mujoco", "mujoco_warp"):
            raise InputError(C.CLI, "--sim", sim, "expected auto, mujoco or mujoco_warp")
        if driver == "auto":
            driver = "lockstep" if sim == "mujoco_warp" else S.default_driver(device)
        if solver_procs and driver == "process":
            raise InputError(
                C.CLI,
                "--solver-procs",
                solver_procs,
                "only the service and lockstep drivers batch their NLPs: use --driver service (or leave --solver-procs at 0)",
            )
        if driver == "lockstep" and backend == "ray":
            raise InputError(
                C.CLI,
                "--driver",
                driver,
                "the Ray backend runs the service driver (a planning service per node) or the process driver (a trial per task)",
            )
        if driver == "service" and sim == "mujoco_warp":
            raise InputError(
                C.CLI, "--sim", sim, "the service driver simulates with MuJoCo C in its workers: use --driver lockstep"
            )
        if backend == "ray":
            S.import_ray()  # a missing Ray (the ray extra) fails here, before any world loads
        C.int_range("--workers", workers, 1, C.MAX_WORKERS)
        C.int_range("--seed", seed, 0)
        if worlds is not None and random is not None:
            raise InputError(C.CLI, "--random", random, "give either --worlds or --random, not both")
        C.in_dir("--worlds", worlds)
        n_random = 3 if random is None else C.int_range("--random", random, 1, C.MAX_RANDOM_WORLDS)
        mlist = S.parse_methods(methods)
        from waitr_warp.armtd.run import PROTOCOLS

        if protocol not in PROTOCOLS:
            raise InputError(C.CLI, "--protocol", protocol, f"expected {' or '.join(PROTOCOLS)}")
        if protocol != "project" and not any(p == "armtd" for p, _ in mlist):
            raise InputError(C.CLI, "--protocol", protocol, "selects the ARMTD trials' protocol: add armtd+sl or armtd+rrt")
        if all(p == "armtd" for p, _ in mlist):
            _refuse_for_armtd(ctx)
        dev = _check_trial_options(max_iterations, v_m, device, max_failures, goal_tolerance)
        _check_planner_options(nmono, error_layer)
        from waitr_warp.planning.nlp import HESSIANS

        if ipopt_hessian not in HESSIANS:
            raise InputError(C.CLI, "--ipopt-hessian", ipopt_hessian, f"expected {' or '.join(HESSIANS)}")
        _check_solver(solver)
        C.out_dir("--out", out)
        specs = S.make_specs(
            out,
            mlist,
            worlds_dir=worlds,
            n_random=n_random,
            seed=seed,
            device=dev,
            max_iterations=max_iterations,
            V_M=v_m,
            armtd_protocol=protocol,
            max_failures=max_failures,
            goal_tolerance=goal_tolerance,
            nmono=nmono,
            error_layer=error_layer,
            hessian=ipopt_hessian,
            solver=solver,
        )
        kept, again = S.resume(specs, rerun=rerun)
        if kept or again:
            console.print(
                escape(
                    f"resuming {out}: {kept} of {len(specs)} trials already done, skipped"
                    + (f"; {again} with other settings run again (--rerun)" if again else "")
                )
            )
        from waitr_warp.sim.batch import describe_backend
        from waitr_warp.trials.service import pick_sim

        n_worlds = len(specs) // len(mlist)
        sim_backend = sim
        if sim == "auto":  # the service and process drivers simulate with MuJoCo C
            sim_backend = pick_sim(dev, n_worlds, os.cpu_count() or 1) if driver == "lockstep" else "mujoco"
        sim_line = describe_backend(sim_backend, dev, n_worlds if sim_backend == "mujoco_warp" else 1)
        console.print(
            escape(
                f"driver: {driver}; "
                + sim_line
                + (" [picked from the measured rates for this device and world count]" if sim == "auto" else "")
            )
        )
        with Progress(
            TextColumn("[bold]study"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("{task.description}", markup=False),
            console=console,
        ) as prog:
            task = prog.add_task("", total=len(specs))

            def progress(done, total, res):
                desc = "" if res is None else f"{res['world']} {res['method']}: {res['outcome']}"
                prog.update(task, completed=done, description=desc)

            if driver == "service" and backend == "ray":
                from waitr_warp.trials.ray_service import run_ray_service_study

                results = run_ray_service_study(specs, device=dev, progress=progress, solver_procs=solver_procs)
            elif driver == "service":
                from waitr_warp.trials.service import run_service_study

                results = run_service_study(specs, workers=workers, device=dev, progress=progress, solver_procs=solver_procs)
            elif driver == "lockstep":
                from waitr_warp.trials.lockstep import run_lockstep_study

                results = run_lockstep_study(
                    specs, workers=workers, sim=sim_backend, device=dev, progress=progress, solver_procs=solver_procs
                )
            elif sim_backend == "mujoco_warp":
                results = S.run_batched(specs, dev, progress=progress)
            else:
                results = S.run_study(specs, workers=workers, backend=backend, progress=progress)
        summary = S.summarize(results, mlist)
        S.write_outputs(out, results, summary)
    except (InputError, WaitrError) as e:
        _fail(e)
    except KeyboardInterrupt:  # the workers ignore Ctrl-C (waitr_warp.interrupt) and end with this process
        todo = locals().get("specs") or []
        n_done = sum(Path(s["out"]).exists() for s in todo)
        typer.echo(
            f"interrupted: {n_done} of {len(todo)} trials done (records in {out / 'trials'}); resume with the same command",
            err=True,
        )
        raise typer.Exit(130)
    from waitr_warp.trials.protocol import TABLE_II, paper_columns

    t = Table(title=escape(f"study: {len(specs) // len(mlist)} worlds, planner device {dev}; {sim_line}"))
    for c in (
        "method",
        "trials",
        "goals / safe stops / violations",
        "of the safe stops: cap",
        "errors",
        "refused (start in contact)",
        "paper (100 worlds)",
        "violations by kind",
        "plan compute median/p95/max [ms]",
        "plan latency median/p95/max [ms]",
    ):
        t.add_column(escape(c))
    for name, r in summary.items():
        kinds = ", ".join(f"{k} {v}" for k, v in r["violations_by_kind"].items() if v) or "-"
        times, waits = (
            "/".join(f"{1e3 * pt[k]:.0f}" if pt[k] is not None else "-" for k in ("median", "p95", "max"))
            for pt in (r["planning_time_s"], r["planning_latency_s"])
        )
        paper = "/".join(map(str, TABLE_II[name])) if name in TABLE_II else "-"
        t.add_row(
            name,
            str(r["trials"]),
            "/".join(map(str, paper_columns(r))),
            str(r["iteration_limits"]),
            str(r["errors"]),
            str(r.get("refusals", 0)),
            paper,
            kinds,
            times,
            waits,
        )
    console.print(t)
    console.print(
        "plan compute: each plan's own compute (its share of a batched call; what one robot's planner would "
        "take, the figure to set beside the paper's); plan latency: the time the driver made the trial wait "
        "for it (queueing and the whole batch)."
    )
    console.print(
        "goals / safe stops / violations as WAITR Table II counts them (a trial ended by the iteration "
        "cap is a safe stop); 'cap' shows how many of the safe stops the cap ended."
    )
    console.print(escape(f"study done in {_time.perf_counter() - t0:.0f} s"))
    for line in S.written(out):
        console.print(escape(line), soft_wrap=True)


@app.command("not")
def not_(
    motion: str = typer.Argument(
        ..., help=H("Test motion of the NoT paper: 1 (0.6 m along +Y in 1 s) or 2 (0.6 m in 0.85 s), quintic.")
    ),
    controller: str = typer.Option(
        "not",
        help=H("not (QP + OSC, adaptive tilting), id (inverse dynamics on IK references) or osc (OSC with object dynamics)."),
    ),
    no_tilt: bool = typer.Option(False, "--no-tilt", help=H("NoT without the adaptive tilting function (tray kept level).")),
    no_constraints: bool = typer.Option(
        False,
        "--no-constraints",
        help=H("NoT without the system constraints (joint position, velocity, torque rows of the QP)."),
    ),
    qp: str = typer.Option(
        "project",
        "--qp",
        help=H(
            "NoT's QP: project (ours: joint rows on the whole torque's motion, self-motion variable, null-space damping) "
            "or paper (eq. 7 as printed: J+ joint rows, torque slack, no self-motion variable, no damping)."
        ),
    ),
    json_out: Optional[Path] = typer.Option(
        None, "--json", help=H("Write the summary and the curves (slip, tracking, tilt, f_y, joint velocities) as JSON.")
    ),
    png: Optional[Path] = typer.Option(None, "--png", help=H("Write the curves as a PNG plot (as the paper's Fig. 4-7).")),
):
    """Simulate the NoT paper's test motion on the KUKA iiwa 7 in MuJoCo (1 kHz control) and report slip and tracking."""
    try:
        if motion not in ("1", "2"):
            raise InputError(C.CLI, "MOTION", motion, "expected 1 or 2")
        if controller not in ("not", "id", "osc"):
            raise InputError(C.CLI, "--controller", controller, "expected not, id or osc")
        if controller != "not" and (no_tilt or no_constraints):
            raise InputError(C.CLI, "--no-tilt/--no-constraints", controller, "only apply to --controller not")
        if qp not in ("project", "paper"):
            raise InputError(C.CLI, "--qp", qp, "expected project or paper")
        if controller != "not" and qp != "project":
            raise InputError(C.CLI, "--qp", controller, "only applies to --controller not")
        C.out_file("--json", json_out, (".json",))
        C.out_file("--png", png, (".png",))
        from waitr_warp.reactive.experiment import plot, run, write_json

        C.quiet_warp_init()  # the contact monitor runs Warp on the CPU: no CUDA probe
        r = run(motion, controller, tilt=not no_tilt, constraints=not no_constraints, qp=qp)
        for p in (json_out, png):
            if p is not None:
                Path(p).parent.mkdir(parents=True, exist_ok=True)
        if json_out is not None:
            write_json(r, json_out)
        if png is not None:
            plot(r, png)
        s = r.summary()
        typer.echo(
            f"test motion {motion}, {controller}{' (paper QP)' if qp == 'paper' else ''}: max slip {s['max_slip_m'] * 1e3:.1f} mm, "
            f"max tracking error {s['max_tracking_error_m'] * 1e3:.1f} mm, "
            f"tilt about X [{np.degrees(s['tilt_x_min_rad']):.1f}, {np.degrees(s['tilt_x_max_rad']):.1f}] deg, "
            f"max |qd|/limit {s['max_qd_over_limit']:.2f}"
            + (f", QP solve median {s['qp_solve_median_s'] * 1e3:.3f} ms" if "qp_solve_median_s" in s else "")
        )
        for p in (json_out, png):
            if p is not None:
                typer.echo(f"wrote {p}")
    except (InputError, WaitrError) as e:
        _fail(e)


def main():
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING  # no per-module load lines
    C.announce_compiles()  # one line on stderr before the first kernel compile (a cache miss)
    app()


if __name__ == "__main__":
    main()
