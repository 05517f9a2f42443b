"""The ``waitr`` command line. Every command accepts TOML scenarios and CSV worlds.

Bad input prints one line naming the file, field and value, and exits with code 2.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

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


def main():
    app()


if __name__ == "__main__":
    main()
