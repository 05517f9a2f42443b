"""The ``waitr`` command line. Every command accepts TOML scenarios and CSV worlds.

Bad input prints one line naming the file, field and value, and exits with code 2.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import numpy as np
import typer

from .errors import InputError, WaitrError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="WAITR: certifiably safe planning for arms carrying unsecured objects.")
worlds_app = typer.Typer(no_args_is_help=True, help="Random obstacle worlds (WAITR Sec. V-C protocol).")
app.add_typer(worlds_app, name="worlds")


def _fail(e: Exception, code: int = 2):
    typer.secho(f"error: {e}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code)


@app.command()
def demo(
    seconds: float = typer.Option(3.0, help="Length of the demo trajectory [s]."),
    scenario: Optional[Path] = typer.Option(None, help="Scenario (TOML or CSV); default: the embedded one."),
):
    """Carry the object along a fixed smooth trajectory in MuJoCo and report the measured slip."""
    try:
        from .demo import run_demo
        run_demo(scenario=scenario, seconds=seconds)
    except (InputError, WaitrError) as e:
        _fail(e)


@app.command()
def show(
    scenario: Path = typer.Argument(..., help="Scenario TOML or CSV world."),
    out: Optional[Path] = typer.Option(None, help="Picture to write: .png (MuJoCo, matplotlib fallback), .rrd (rerun) or .svg/.pdf (matplotlib); default <scenario>.png next to the scenario."),
    renderer: str = typer.Option("auto", help="PNG renderer: auto, mujoco or matplotlib."),
):
    """Print a summary of a world (object, uncertainty, start/goal tilt and clearances, obstacles, settings) and write a picture of it at start and goal."""
    try:
        if renderer not in ("auto", "mujoco", "matplotlib"):
            raise InputError("<command line>", "--renderer", renderer, "expected auto, mujoco or matplotlib")
        from .show import show_world
        show_world(scenario, out, renderer=renderer)
    except (InputError, WaitrError) as e:
        _fail(e)


@worlds_app.command("generate")
def worlds_generate(
    n: int = typer.Option(..., "--n", help="Number of worlds."),
    seed: int = typer.Option(0, help="Random seed (the same seed gives the same worlds; world i depends only on seed and i)."),
    out: Path = typer.Option(..., help="Output folder: writes world_000.csv, world_001.csv, ..."),
    obstacles: int = typer.Option(10, help="Box obstacles per world."),
    size_min: float = typer.Option(0.01, help="Smallest obstacle side length [m]."),
    size_max: float = typer.Option(0.05, help="Largest obstacle side length [m]."),
    region: str = typer.Option("-0.9,0.9,-0.9,0.9,0.0,1.2", help="Box for obstacle centres xmin,xmax,ymin,ymax,zmin,zmax [m] (also kept within 0.9 m of the shoulder and above the floor)."),
    max_tilt: float = typer.Option(17.0, help="Largest tilt of the tray's contact normal from vertical at start and goal [deg]."),
    min_separation: float = typer.Option(0.5, help="Smallest ||q_goal - q_start|| [rad]."),
    between: float = typer.Option(0.3, help="Fraction of obstacles placed near the straight joint-space path from start to goal."),
    fmt: str = typer.Option("csv", "--format", help="csv (WAITR world format) or toml (full scenario)."),
):
    """Generate random worlds (WAITR Sec. V-C): start/goal uniform within joint limits, collision-free, tray near level, object at rest."""
    try:
        from .worlds import generate_cli
        generate_cli(n=n, seed=seed, out=out, n_obstacles=obstacles, size_range=(size_min, size_max),
                     region=region, fmt=fmt, max_tilt_deg=max_tilt, min_separation=min_separation,
                     between=between)
    except (InputError, WaitrError) as e:
        _fail(e)


@app.command()
def bench(
    device: str = typer.Option("cpu", help="Warp device: cpu, cuda or cuda:N."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Write the records (a JSON list) to this file."),
    repeats: int = typer.Option(20, help="Timed calls per stage (after the warm-up)."),
    stages: Optional[str] = typer.Option(None, help="Comma-separated stages (default: all that run on the device): trajectory, fk, trajectory+fk, trajectory+fk/graph (CUDA)."),
    nmono: str = typer.Option("16", help="PZ term budget(s), e.g. 16 or 16,32."),
    intervals: str = typer.Option("40,128", help="Numbers of time intervals, e.g. 40,128."),
    ref_repeats: int = typer.Option(3, help="Timed runs of the numpy reference."),
    ref_intervals: int = typer.Option(10, help="Time the reference FK on this many intervals, scaled linearly (0: all)."),
    reference: bool = typer.Option(True, help="Time the numpy reference in the same run (ratio column)."),
    tightness: bool = typer.Option(True, help="Print the tightness table (PZ widths over sampled ranges)."),
    tightness_json: Optional[Path] = typer.Option(None, help="Write the tightness rows to this JSON file."),
    cold: bool = typer.Option(False, help="Use an empty kernel cache so the load column includes compiles."),
):
    """Time the reachability stages (median, p10-p90; kernel load apart) and compare with the numpy reference."""
    try:
        from .bench import run_cli
        run_cli(device=device, json_out=json_out, repeats=repeats, stages=stages, nmono=nmono,
                intervals=intervals, ref_repeats=ref_repeats, ref_intervals=ref_intervals, reference=reference,
                tightness_report=tightness, tightness_json=tightness_json, cold=cold)
    except (InputError, WaitrError) as e:
        _fail(e)


@app.command()
def run(
    scenario: Path = typer.Argument(..., help="Scenario TOML or CSV world."),
    planner: str = typer.Option("waitr", help="waitr, or armour (no contact constraints)."),
    hlp: str = typer.Option("sl", help="High-level planner: sl (straight line) or graph."),
    device: str = typer.Option("cpu", help="Warp device for the reachable sets: cpu or cuda."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Write the trial result as JSON."),
    rrd: Optional[Path] = typer.Option(None, help="Write a rerun recording (.rrd) of the run."),
    png: Optional[Path] = typer.Option(None, help="Write a PNG of the contact-constraint margins."),
    max_iterations: Optional[int] = typer.Option(None, help="Planning iterations before giving up."),
    v_m: Optional[float] = typer.Option(None, "--v-m", help="Override the controller's V_M [J]."),
    quiet: bool = typer.Option(False, help="No per-iteration lines."),
):
    """Run one closed-loop trial: plan in receding horizon, track in MuJoCo, measure violations."""
    import json

    from rich.console import Console
    from rich.table import Table

    if planner not in ("waitr", "armour"):
        _fail(InputError("<cli>", "--planner", planner, "expected waitr or armour"))
    if hlp not in ("sl", "graph"):
        _fail(InputError("<cli>", "--hlp", hlp, "expected sl or graph"))
    dev = {"cuda": "cuda:0"}.get(device, device)
    console = Console(width=None if sys.stdout.isatty() else 140)
    try:
        from .run import TrialConfig, run_trial
        from .scenario import load_scenario

        world = load_scenario(scenario)
        cfg = TrialConfig(planner=planner, hlp=hlp, device=dev, max_iterations=max_iterations, V_M=v_m)

        def log(i, res):
            if not quiet:
                console.print(f"iter {i:3d}  {res.status:10s} {1e3 * res.times.get('total', 0):7.1f} ms  "
                              f"active {res.n_active:4d}/{res.n_rows}  {res.reason}")

        if rrd is not None or png is not None:
            from .record import record_trial

            result = record_trial(world, cfg, rrd=rrd, png=png, log=log)
        else:
            result = run_trial(world, cfg, log=log)
    except (InputError, WaitrError) as e:
        _fail(e)
    t = Table(title=f"{world.name}: {planner}+{hlp} on {dev}")
    t.add_column("field")
    t.add_column("value")
    pt = result["planning_time_s"]
    rows = [("outcome", result["outcome"]), ("iterations", result["iterations"]),
            ("braking iterations", result["braking_iterations"]),
            ("violations", ", ".join(f"{v['kind']}@{v['time']:.2f}s" for v in result["violations"]) or "none"),
            ("planning time median/p95/max [ms]",
             "/".join(f"{1e3 * pt[k]:.1f}" if pt[k] is not None else "-" for k in ("median", "p95", "max"))),
            ("max slip [mm]", f"{1e3 * result['max_slip_m']:.3f}"), ("max tilt [deg]", f"{np.degrees(result['max_tilt_rad']):.3f}"),
            ("goal distance [rad]", f"{result['goal_distance_rad']:.3f}"), ("stop reason", result["stop_reason"] or "-"),
            ("wall time [s]", f"{result['wall_time_s']:.1f}")]
    for a, b in rows:
        t.add_row(a, str(b))
    console.print(t)
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps(result, indent=2))
        console.print(f"wrote {json_out}")


@app.command()
def study(
    worlds: Optional[Path] = typer.Option(None, help="Folder of TOML/CSV worlds (default: random worlds)."),
    random: int = typer.Option(3, "--random", help="Number of random worlds when --worlds is not given."),
    seed: int = typer.Option(0, help="Seed of the random worlds."),
    methods: str = typer.Option(",".join(("waitr+sl", "waitr+graph", "armour+graph")), help="Comma-separated planner+hlp."),
    device: str = typer.Option("cpu", help="Warp device: cpu or cuda."),
    workers: int = typer.Option(1, help="Parallel trial processes (local backend)."),
    backend: str = typer.Option("local", help="local or ray."),
    out: Path = typer.Option(Path("runs/study"), help="Output folder (re-running resumes it)."),
    max_iterations: Optional[int] = typer.Option(None, help="Planning iterations per trial."),
    v_m: Optional[float] = typer.Option(None, "--v-m", help="Override the controller's V_M [J]."),
    sim: str = typer.Option("auto", help="Simulator: auto (the faster for these worlds on the device), mujoco (MuJoCo C per trial) or mujoco_warp (all worlds of a method batched)."),
):
    """Run every method on every world (WAITR Table II), resumable; writes summary.json, CSV, plots."""
    import time as _time

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from . import study as S

    console = Console(width=None if sys.stdout.isatty() else 140)
    if backend not in ("local", "ray"):
        _fail(InputError("<cli>", "--backend", backend, "expected local or ray"))
    dev = {"cuda": "cuda:0"}.get(device, device)
    t0 = _time.perf_counter()
    try:
        mlist = S.parse_methods(methods)
        specs = S.make_specs(out, mlist, worlds_dir=worlds, n_random=random, seed=seed, device=dev,
                             max_iterations=max_iterations, V_M=v_m)
        from .sim.batch import describe_backend, pick_backend

        if sim not in ("auto", "mujoco", "mujoco_warp"):
            raise InputError("<cli>", "--sim", sim, "expected auto, mujoco or mujoco_warp")
        n_worlds = len(specs) // len(mlist)
        sim_backend = pick_backend(dev, n_worlds) if sim == "auto" else sim
        sim_line = describe_backend(sim_backend, dev, n_worlds if sim_backend == "mujoco_warp" else 1)
        console.print(sim_line + (" [picked as the faster for this device and world count]" if sim == "auto" else ""))
        with Progress(TextColumn("[bold]study"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      TextColumn("{task.description}"), console=console) as prog:
            task = prog.add_task("", total=len(specs))

            def progress(done, total, res):
                desc = "" if res is None else f"{res['world']} {res['method']}: {res['outcome']}"
                prog.update(task, completed=done, description=desc)

            if sim_backend == "mujoco_warp":
                results = S.run_batched(specs, dev, progress=progress)
            else:
                results = S.run_study(specs, workers=workers, backend=backend, progress=progress)
        summary = S.summarize(results, mlist)
        S.write_outputs(out, results, summary)
    except (InputError, WaitrError) as e:
        _fail(e)
    t = Table(title=f"study: {len(specs) // len(mlist)} worlds, planner device {dev}; {sim_line}")
    from rich.markup import escape

    from .protocol import TABLE_II, paper_columns

    for c in ("method", "trials", "goals / safe stops / violations", "of the safe stops: cap", "errors",
              "paper (100 worlds)", "violations by kind", "plan median/p95/max [ms]"):
        t.add_column(escape(c))
    for name, r in summary.items():
        pt = r["planning_time_s"]
        kinds = ", ".join(f"{k} {v}" for k, v in r["violations_by_kind"].items() if v) or "-"
        times = "/".join(f"{1e3 * pt[k]:.0f}" if pt[k] is not None else "-" for k in ("median", "p95", "max"))
        paper = "/".join(map(str, TABLE_II[name])) if name in TABLE_II else "-"
        t.add_row(name, str(r["trials"]), "/".join(map(str, paper_columns(r))), str(r["iteration_limits"]),
                  str(r["errors"]), paper, kinds, times)
    console.print(t)
    console.print("goals / safe stops / violations as WAITR Table II counts them (a trial ended by the iteration "
                  "cap is a safe stop); 'cap' shows how many of the safe stops the cap ended.")
    console.print(f"wrote {out}/summary.json, trials.csv, outcomes.png, planning_time.png, max_slip.png "
                  f"({_time.perf_counter() - t0:.0f} s)")


def main():
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING  # no per-module load lines
    app()


if __name__ == "__main__":
    main()
