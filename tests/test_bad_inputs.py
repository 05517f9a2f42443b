"""Every bad input is one line and exit code 2, never a traceback, a hang or a crash (issues 9, 21).

Tables of malformed inputs: scenario files (TOML scenarios, CSV worlds, Fetch (ARMTD) scenes, written
to tmp_path), command-line values and output paths of every command, resumed study records, and the
Python entry points that read files. Each command-line case must exit with code 2 and print exactly
one line on stderr, starting with ``error:`` and naming the offending field, with no traceback and
nothing written (tmp_path holds the same files afterwards); each API case raises InputError naming
the field. Ctrl-C during a study: exit 130, one line, no worker traceback. The file runs in about a
minute on two cores.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from waitr_warp import cli

ROOT = Path(__file__).resolve().parents[1]
TOML = (ROOT / "scenarios" / "default.toml").read_text()
CSV = (ROOT / "scenarios" / "random" / "world_000.csv").read_text()
CSV_ROWS = CSV.splitlines()
FETCH_PATH = ROOT / "scenarios" / "armtd" / "hard_1_table.toml"
FETCH = FETCH_PATH.read_text()


def fetch_set(key: str, value: str, text: str = FETCH) -> str:
    """The Fetch scene with the top-level ``key = value`` (replaced, or added after ``robot``)."""
    lines = [ln for ln in text.splitlines() if not re.match(rf"{re.escape(key)}\s*=", ln)]
    i = next(k for k, ln in enumerate(lines) if ln.startswith("robot"))
    return "\n".join(lines[: i + 1] + [f"{key} = {value}"] + lines[i + 1 :]) + "\n"


def tree(folder: Path) -> set:
    """Every path under ``folder`` (what a refused command must leave as it was)."""
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def toml_set(section: str | None, key: str, value: str, text: str = TOML) -> str:
    """The default scenario with ``key = value`` set in [section] (None: the top level)."""
    lines = text.splitlines()
    if section is None:
        lines = [ln for ln in lines if not re.match(rf"{re.escape(key)}\s*=", ln)]
        return f"{key} = {value}\n" + "\n".join(lines) + "\n"
    out, cur, done = [], None, False
    for ln in lines:
        m = re.match(r"\[+([^\]]+)\]+", ln)
        if m:
            if cur == section and not done:
                out.append(f"{key} = {value}")
                done = True
            cur = m.group(1)
        if cur == section and re.match(rf"{re.escape(key)}\s*=", ln):
            continue
        out.append(ln)
    if not done:
        out += [f"[{section}]", f"{key} = {value}"] if cur != section else [f"{key} = {value}"]
    return "\n".join(out) + "\n"


def csv_with(row: int, text: str) -> str:
    rows = list(CSV_ROWS)
    rows[row] = text
    return "\n".join(rows) + "\n"


def start_row(j: int, value: str) -> str:
    cells = CSV_ROWS[0].split(",")
    cells[j] = value
    return ",".join(cells)


# (id, file name, content (str or bytes) or None for no file, extra args, field named in the message)
FILES = [
    ("toml-syntax", "s.toml", "start = [1, 2\n", (), "<toml>"),
    ("toml-empty", "s.toml", "", (), "scenario"),
    ("toml-binary", "s.toml", b"\x00\x01\x02garbage\xff", (), "scenario"),
    ("toml-not-utf8", "s.toml", b"name = '\xff\xfe'\n", (), "scenario"),
    ("toml-unknown-top-key", "s.toml", toml_set(None, "strat", "[0, 0, 0, 0, 0, 0, 0]"), (), "strat"),
    ("toml-typo-object-key", "s.toml", toml_set("object", "muu", "0.6"), (), "object.muu"),
    ("toml-start-wrong-type", "s.toml", toml_set(None, "start", '"home"'), (), "start"),
    ("toml-start-6-values", "s.toml", toml_set(None, "start", "[0, 0, 0, 0, 0, 0]"), (), "start"),
    ("toml-goal-nan", "s.toml", toml_set(None, "goal", "[nan, 1.57, -0.704, -0.799, -0.573, -1.744, -0.982]"), (), "goal"),
    ("toml-start-inf", "s.toml", toml_set(None, "start", "[inf, 1.583, -0.851, -1.069, -0.474, -1.483, -0.959]"), (), "start"),
    (
        "toml-goal-outside-limits",
        "s.toml",
        toml_set(None, "goal", "[-1.545, 3.0, -0.704, -0.799, -0.573, -1.744, -0.982]"),
        (),
        "goal[1]",
    ),
    ("toml-seed-negative", "s.toml", toml_set(None, "seed", "-5"), (), "seed"),
    ("toml-name-number", "s.toml", toml_set(None, "name", "5"), (), "name"),
    (
        "toml-planner-not-table",
        "s.toml",
        toml_set(None, "planner", "5", TOML.replace("[planner]", "[plannerx]")),
        (),
        "planner",
    ),
    ("toml-n-intervals-huge", "s.toml", toml_set("planner", "n_intervals", "100000000"), (), "planner.n_intervals"),
    ("toml-n-intervals-float", "s.toml", toml_set("planner", "n_intervals", "1e8"), (), "planner.n_intervals"),
    ("toml-n-intervals-zero", "s.toml", toml_set("planner", "n_intervals", "0"), (), "planner.n_intervals"),
    ("toml-t-plan-above-t-final", "s.toml", toml_set("planner", "t_plan", "3.0"), (), "planner.t_plan"),
    ("toml-max-iterations-zero", "s.toml", toml_set("planner", "max_iterations", "0"), (), "planner.max_iterations"),
    ("toml-max-failures-zero", "s.toml", toml_set("planner", "max_failures", "0"), (), "planner.max_failures"),
    ("toml-hlp-unknown", "s.toml", toml_set("planner", "hlp", '"rrt"'), (), "planner.hlp"),
    ("toml-k-range-negative", "s.toml", toml_set("planner", "k_range", "-0.1"), (), "planner.k_range"),
    ("toml-sigma-m-huge", "s.toml", toml_set("controller", "sigma_m", "1e9"), (), "controller.sigma_m"),
    ("toml-v-m-negative", "s.toml", toml_set("controller", "V_M", "-1.0"), (), "controller.V_M"),
    ("toml-mu-huge", "s.toml", toml_set("object", "mu", "1e308"), (), "object.mu"),
    (
        "toml-object-tiny",
        "s.toml",
        toml_set(
            "object",
            "size",
            "[1e-9, 1e-9, 1e-9]",
            TOML.replace("com_height = 0.029\n", "")
            .replace("contact_radius = 0.029\n", "")
            .replace("inertia = [7.385e-5, 7.385e-5, 7.385e-5, 0.0, 0.0, 0.0]\n", ""),
        ),
        (),
        "object.size",
    ),
    ("toml-object-mass-huge", "s.toml", toml_set("object", "mass", "1e6"), (), "object.mass"),
    ("toml-object-shape", "s.toml", toml_set("object", "shape", '"sphere"'), (), "object.shape"),
    ("toml-object-size-negative", "s.toml", toml_set("object", "size", "[-0.05, 0.05, 0.05]"), (), "object.size"),
    (
        "toml-uncertainty-100",
        "s.toml",
        toml_set("uncertainty", "object_mass_percent", "100.0"),
        (),
        "uncertainty.object_mass_percent",
    ),
    (
        "toml-obstacle-size-zero",
        "s.toml",
        TOML + "\n[[obstacles]]\ncenter = [0.5, 0.5, 0.5]\nsize = [0.0, 0.1, 0.1]\n",
        (),
        "obstacles[4].size",
    ),
    (
        "toml-obstacle-unknown-key",
        "s.toml",
        TOML + "\n[[obstacles]]\ncentre = [0.5, 0.5, 0.5]\nsize = [0.1, 0.1, 0.1]\n",
        (),
        "obstacles[4].centre",
    ),
    (
        "toml-obstacle-on-base",
        "s.toml",
        TOML + "\n[[obstacles]]\ncenter = [0.0, 0.0, 0.05]\nsize = [0.1, 0.1, 0.1]\n",
        (),
        "obstacles[4]",
    ),
    (
        "toml-start-in-collision",
        "s.toml",
        TOML + "\n[[obstacles]]\ncenter = [0.45, -0.35, 0.45]\nsize = [0.3, 0.3, 0.3]\n",
        (),
        "start",
    ),
    (
        "toml-too-many-obstacles",
        "s.toml",
        TOML + "".join(f"\n[[obstacles]]\ncenter = [5.0, {i * 0.01}, 0.5]\nsize = [0.01, 0.01, 0.01]\n" for i in range(1001)),
        (),
        "obstacles",
    ),
    ("toml-robot-file-dir", "s.toml", toml_set("robot", "file", "'.'"), (), "robot.file"),
    ("toml-robot-file-missing", "s.toml", toml_set("robot", "file", "'nope.toml'"), (), "robot.file"),
    ("csv-wrong-columns", "w.csv", csv_with(0, ",".join(CSV_ROWS[0].split(",")[:6])), (), "start"),
    ("csv-not-a-number", "w.csv", csv_with(1, CSV_ROWS[1].replace(",", ",abc,", 1)), (), "row 2, column 2"),
    ("csv-goal-nan", "w.csv", csv_with(1, ",".join(["nan"] * 7)), (), "goal"),
    ("csv-start-inf", "w.csv", csv_with(0, start_row(0, "inf")), (), "start"),
    ("csv-no-separator", "w.csv", csv_with(2, CSV_ROWS[3]), (), "row 3"),
    ("csv-obstacle-negative-size", "w.csv", CSV + "0.5,0.5,0.5,-0.1,0.1,0.1,NaN\n", (), "obstacles"),
    ("csv-obstacle-5-columns", "w.csv", CSV + "0.5,0.5,0.5,0.1,0.1\n", (), "obstacles"),
    ("csv-two-rows", "w.csv", "\n".join(CSV_ROWS[:2]) + "\n", (), "rows"),
    ("csv-100k-obstacles", "w.csv", CSV + "5.0,5.0,0.5,0.01,0.01,0.01,NaN\n" * 100_000, (), "scenario"),
    ("csv-2000-obstacles", "w.csv", CSV + "5.0,5.0,0.5,0.01,0.01,0.01,NaN\n" * 2000, (), "rows"),
    ("csv-limited-joint-1e308", "w.csv", csv_with(0, start_row(1, "1e308")), (), "start[1]"),
    ("scenario-missing", "missing.toml", None, (), "scenario"),
    # issue 21: physical ranges derived from the model (the 1 ms step, the arm, float64)
    ("toml-tray-10m-from-gripper", "s.toml", toml_set("tray", "xyz", "[10.0, 0.0, 0.0]"), (), "tray.xyz"),
    ("toml-tray-center-far", "s.toml", toml_set("tray", "center", "[0.0, -2.0, 0.0]"), (), "tray.center"),
    ("toml-tray-contact-far", "s.toml", toml_set("tray", "contact_xyz", "[0.0, 0.0, 3.0]"), (), "tray.contact_xyz"),
    ("toml-tray-com-far", "s.toml", toml_set("tray", "com", "[1.0, 1.0, 0.0]"), (), "tray.com"),
    ("toml-t-plan-1e-9", "s.toml", toml_set("planner", "t_plan", "1e-9"), (), "planner.t_plan"),
    ("toml-t-plan-half-step", "s.toml", toml_set("planner", "t_plan", "0.5005"), (), "planner.t_plan"),
    (
        "toml-t-final-5-steps",
        "s.toml",
        toml_set("planner", "t_final", "0.005", toml_set("planner", "t_plan", "0.01")),
        (),
        "planner.t_final",
    ),
    ("toml-t-final-not-steps", "s.toml", toml_set("planner", "t_final", "1.99999"), (), "planner.t_final"),
    (
        "toml-start-1e20",
        "s.toml",
        toml_set(None, "start", "[1e20, 1.583, -0.851, -1.069, -0.474, -1.483, -0.959]"),
        (),
        "start[0]",
    ),
    (
        "toml-goal-1e308",
        "s.toml",
        toml_set(None, "goal", "[-1.545, 1.57, -0.704, -0.799, -0.573, -1.744, 1e308]"),
        (),
        "goal[6]",
    ),
    (
        "toml-goal-minus-1e5",
        "s.toml",
        toml_set(None, "goal", "[-1e5, 1.57, -0.704, -0.799, -0.573, -1.744, -0.982]"),
        (),
        "goal[0]",
    ),
    (
        "toml-start-limited-1e20",
        "s.toml",
        toml_set(None, "start", "[-0.384, 1e20, -0.851, -1.069, -0.474, -1.483, -0.959]"),
        (),
        "start[1]",
    ),
    ("toml-v-m-1e-300", "s.toml", toml_set("controller", "V_M", "1e-300"), (), "controller.V_M"),
    ("toml-v-m-1e-10", "s.toml", toml_set("controller", "V_M", "1e-10"), (), "controller.V_M"),
    ("toml-goal-tolerance-1e-300", "s.toml", toml_set("planner", "goal_tolerance", "1e-300"), (), "planner.goal_tolerance"),
    ("toml-goal-tolerance-1e-6", "s.toml", toml_set("planner", "goal_tolerance", "1e-6"), (), "planner.goal_tolerance"),
    ("csv-start-1e20", "w.csv", csv_with(0, start_row(0, "1e20")), (), "start[0]"),
    ("csv-goal-1e308", "w.csv", csv_with(1, ",".join(CSV_ROWS[1].split(",")[:6] + ["1e308"])), (), "goal[6]"),
    ("csv-start-minus-2e4", "w.csv", csv_with(0, start_row(2, "-2e4")), (), "start[2]"),
    # Fetch (ARMTD) scenes: show draws them, so their errors come from the scene reader
    ("fetch-start-1e20", "f.toml", fetch_set("start", "[1e20, 0.93, -0.18, 0.15, 0.62, -1.05, 0.0]"), (), "start[0]"),
    ("fetch-goal-1e308", "f.toml", fetch_set("goal", "[-0.13, 0.0, 1.97, 0.07, 2.3, 0.72, 1e308]"), (), "goal[6]"),
    ("fetch-start-6-values", "f.toml", fetch_set("start", "[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]"), (), "start"),
    ("fetch-start-nan", "f.toml", fetch_set("start", "[nan, 0.93, -0.18, 0.15, 0.62, -1.05, 0.0]"), (), "start"),
    ("fetch-goal-outside-limits", "f.toml", fetch_set("goal", "[-0.13, 5.0, 1.97, 0.07, 2.3, 0.72, 0.0]"), (), "goal[1]"),
    ("fetch-unknown-key", "f.toml", fetch_set("strat", "[0.0]"), (), "strat"),
    ("fetch-link-radius", "f.toml", fetch_set("link_radius", "2.0"), (), "link_radius"),
    (
        "fetch-obstacle-size",
        "f.toml",
        FETCH.replace("size = [0.6, 1.2, 0.04]", "size = [0.6, -1.2, 0.04]"),
        (),
        "obstacles[0].size",
    ),
    (
        "fetch-obstacle-far",
        "f.toml",
        FETCH.replace("center = [0.85, 0.0, 0.55]", "center = [850.0, 0.0, 0.55]"),
        (),
        "obstacles[0].center",
    ),
    (
        "fetch-obstacle-unknown-key",
        "f.toml",
        FETCH.replace("size = [0.6, 1.2, 0.04]", "sise = [0.6, 1.2, 0.04]"),
        (),
        "obstacles[0].sise",
    ),
    ("fetch-obstacles-not-array", "f.toml", FETCH.split("[[obstacles]]")[0] + "obstacles = 5\n", (), "obstacles"),
    ("fetch-syntax", "f.toml", 'robot = "fetch"\nstart = [1, 2\n', (), "<toml>"),
]

# (id, args (with {tmp} for tmp_path, {toml} for a valid scenario), field)
ARGS = [
    ("run-seed-option", ["run", "{toml}", "--seed", "-5"], "--seed"),
    ("run-planner", ["run", "{toml}", "--planner", "rrt"], "--planner"),
    ("run-hlp", ["run", "{toml}", "--hlp", "prm"], "--hlp"),
    ("run-device-bogus", ["run", "{toml}", "--device", "tpu"], "--device"),
    ("run-max-iterations-0", ["run", "{toml}", "--max-iterations", "0"], "--max-iterations"),
    ("run-max-iterations-neg", ["run", "{toml}", "--max-iterations", "-1"], "--max-iterations"),
    ("run-max-iterations-text", ["run", "{toml}", "--max-iterations", "many"], "--max-iterations"),
    ("run-max-failures-0", ["run", "{toml}", "--max-failures", "0"], "--max-failures"),
    ("run-goal-tolerance-0", ["run", "{toml}", "--goal-tolerance", "0"], "--goal-tolerance"),
    ("run-goal-tolerance-4", ["run", "{toml}", "--goal-tolerance", "4"], "--goal-tolerance"),
    ("study-max-failures-neg", ["study", "--max-failures", "-2"], "--max-failures"),
    ("study-ipopt-hessian", ["study", "--ipopt-hessian", "newton"], "--ipopt-hessian"),
    ("run-v-m-negative", ["run", "{toml}", "--v-m", "-1"], "--v-m"),
    ("run-v-m-nan", ["run", "{toml}", "--v-m", "nan"], "--v-m"),
    ("run-nmono-small", ["run", "{toml}", "--nmono", "2"], "--nmono"),
    ("run-error-layer", ["run", "{toml}", "--error-layer", "dense"], "--error-layer"),
    ("run-json-dir", ["run", "{toml}", "--json", "{tmp}"], "--json"),
    ("run-json-under-file", ["run", "{toml}", "--json", "{toml}/x.json"], "--json"),
    ("run-rrd-suffix", ["run", "{toml}", "--rrd", "{tmp}/x.png"], "--rrd"),
    ("run-png-dir", ["run", "{toml}", "--png", "{tmp}"], "--png"),
    ("run-missing-argument", ["run"], "scenario"),
    ("run-unknown-option", ["run", "{toml}", "--fast"], "--fast"),
    ("study-workers-0", ["study", "--workers", "0"], "--workers"),
    ("study-random-0", ["study", "--random", "0"], "--random"),
    ("study-seed-negative", ["study", "--seed", "-5"], "--seed"),
    ("study-duplicate-methods", ["study", "--methods", "waitr+sl,waitr+sl"], "--methods"),
    ("study-bad-method", ["study", "--methods", "waitr+rrt"], "--methods"),
    ("study-out-is-file", ["study", "--out", "{toml}"], "--out"),
    ("study-max-iterations-0", ["study", "--max-iterations", "0"], "--max-iterations"),
    ("study-v-m-nan", ["study", "--v-m", "nan"], "--v-m"),
    ("study-error-layer", ["study", "--error-layer", "keyed"], "--error-layer"),
    ("study-backend", ["study", "--backend", "slurm"], "--backend"),
    ("study-sim", ["study", "--sim", "bullet"], "--sim"),
    ("study-worlds-missing", ["study", "--worlds", "{tmp}/nope"], "--worlds"),
    ("study-worlds-is-file", ["study", "--worlds", "{toml}"], "--worlds"),
    ("study-worlds-and-random", ["study", "--worlds", "{tmp}", "--random", "2"], "--random"),
    ("study-worlds-empty", ["study", "--worlds", "{tmp}/empty"], "--worlds"),
    ("worlds-n-0", ["worlds", "generate", "--n", "0", "--out", "{tmp}/w"], "--n"),
    ("worlds-seed-negative", ["worlds", "generate", "--n", "1", "--seed", "-5", "--out", "{tmp}/w"], "--seed"),
    ("worlds-out-is-file", ["worlds", "generate", "--n", "1", "--out", "{toml}"], "--out"),
    ("worlds-obstacles-huge", ["worlds", "generate", "--n", "1", "--obstacles", "100000", "--out", "{tmp}/w"], "--obstacles"),
    ("worlds-size-nan", ["worlds", "generate", "--n", "1", "--size-min", "nan", "--out", "{tmp}/w"], "--size-min"),
    ("worlds-region", ["worlds", "generate", "--n", "1", "--region", "1,2,3", "--out", "{tmp}/w"], "--region"),
    ("worlds-format", ["worlds", "generate", "--n", "1", "--format", "json", "--out", "{tmp}/w"], "--format"),
    ("bench-repeats-0", ["bench", "--repeats", "0"], "--repeats"),
    ("bench-json-dir", ["bench", "--json", "{tmp}"], "--json"),
    ("bench-device-bogus", ["bench", "--device", "cuda:x"], "--device"),
    ("bench-nmono-e-removed", ["bench", "--nmono-e", "56"], "--error-layer er"),
    ("show-renderer", ["show", "{toml}", "--renderer", "povray"], "--renderer"),
    ("show-out-suffix", ["show", "{toml}", "--out", "{tmp}/x.docx"], "--out"),
    ("demo-seconds-negative", ["demo", "--seconds", "-1"], "--seconds"),
    ("demo-seconds-inf", ["demo", "--seconds", "inf"], "--seconds"),
    # issue 21: output paths that cannot be written, refused before any work ({ro}: a chmod 0o500 folder)
    ("run-json-proc", ["run", "{toml}", "--json", "/proc/nonexistent/x.json"], "--json"),
    ("run-json-read-only", ["run", "{toml}", "--json", "{ro}/x.json"], "--json"),
    ("run-json-read-only-sub", ["run", "{toml}", "--json", "{ro}/sub/x.json"], "--json"),
    ("run-json-read-only-file", ["run", "{toml}", "--json", "{tmp}/locked.json"], "--json"),
    ("bench-json-read-only-file", ["bench", "--json", "{tmp}/locked.json"], "--json"),
    ("run-png-read-only", ["run", "{toml}", "--png", "{ro}/x.png"], "--png"),
    ("run-rrd-sys", ["run", "{toml}", "--rrd", "/sys/x/x.rrd"], "--rrd"),
    ("run-armtd-json-read-only", ["run", "{fetch}", "--planner", "armtd", "--json", "{ro}/x.json"], "--json"),
    ("show-out-read-only", ["show", "{toml}", "--out", "{ro}/x.png"], "--out"),
    ("show-out-proc", ["show", "{toml}", "--out", "/proc/nonexistent/x.svg"], "--out"),
    ("show-default-out-read-only", ["show", "{ro}/s.toml"], "--out"),
    ("show-fetch-out-read-only", ["show", "{fetch}", "--out", "{ro}/f.png"], "--out"),
    ("not-json-read-only", ["not", "1", "--json", "{ro}/x.json"], "--json"),
    ("not-png-proc", ["not", "1", "--png", "/proc/nonexistent/x.png"], "--png"),
    ("worlds-out-read-only", ["worlds", "generate", "--n", "1", "--out", "{ro}/w"], "--out"),
    ("worlds-out-proc", ["worlds", "generate", "--n", "1", "--out", "/proc/nonexistent/w"], "--out"),
    ("worlds-fetch-out-read-only", ["worlds", "generate", "--n", "1", "--robot", "fetch", "--out", "{ro}/w"], "--out"),
    ("bench-json-read-only", ["bench", "--json", "{ro}/b.json"], "--json"),
    ("bench-tightness-json-proc", ["bench", "--tightness-json", "/proc/nonexistent/t.json"], "--tightness-json"),
    ("study-out-read-only", ["study", "--out", "{ro}/s"], "--out"),
    ("study-out-sys", ["study", "--out", "/sys/waitr-study"], "--out"),
    # bench: documented ranges
    ("bench-nmono-1", ["bench", "--nmono", "1"], "--nmono"),
    ("bench-nmono-100000", ["bench", "--nmono", "16,100000"], "--nmono"),
    ("bench-intervals-2000000", ["bench", "--intervals", "2000000"], "--intervals"),
    ("bench-intervals-0", ["bench", "--intervals", "0"], "--intervals"),
    ("bench-solver-procs-neg", ["bench", "--stages", "planning_batch", "--solver-procs", "-3"], "--solver-procs"),
    ("bench-solver-procs-huge", ["bench", "--stages", "planning_batch", "--solver-procs", "100000"], "--solver-procs"),
    ("bench-stage-unknown", ["bench", "--stages", "warp_speed"], "--stages"),
    ("bench-nworld-0", ["bench", "--nworld", "0"], "--nworld"),
    ("bench-error-layer", ["bench", "--error-layer", "keyed"], "--error-layer"),
    ("bench-dense-err-alias", ["bench", "--dense-err", "keyed"], "--error-layer"),
    # floors derived from the simulation step and float precision
    ("run-v-m-1e-300", ["run", "{toml}", "--v-m", "1e-300"], "--v-m"),
    ("study-v-m-1e-300", ["study", "--v-m", "1e-300"], "--v-m"),
    ("run-goal-tolerance-1e-300", ["run", "{toml}", "--goal-tolerance", "1e-300"], "--goal-tolerance"),
    ("study-goal-tolerance-1e-300", ["study", "--goal-tolerance", "1e-300"], "--goal-tolerance"),
    (
        "run-armtd-goal-tolerance-1e-300",
        ["run", "{fetch}", "--planner", "armtd", "--goal-tolerance", "1e-300"],
        "--goal-tolerance",
    ),
    ("demo-seconds-0.0001", ["demo", "--seconds", "0.0001"], "--seconds"),
    ("demo-seconds-1000", ["demo", "--seconds", "1000"], "--seconds"),
    # options that do not apply are refused, not ignored
    ("run-armtd-error-layer", ["run", "{fetch}", "--planner", "armtd", "--error-layer", "er"], "--error-layer"),
    ("run-armtd-v-m", ["run", "{fetch}", "--planner", "armtd", "--v-m", "0.01"], "--v-m"),
    ("run-armtd-nmono", ["run", "{fetch}", "--planner", "armtd", "--nmono", "10"], "--nmono"),
    ("run-armtd-rrd", ["run", "{fetch}", "--planner", "armtd", "--rrd", "{tmp}/x.rrd"], "--rrd"),
    ("run-armtd-hlp-graph", ["run", "{fetch}", "--planner", "armtd", "--hlp", "graph"], "--hlp"),
    ("run-armtd-device-cuda", ["run", "{fetch}", "--planner", "armtd", "--device", "cuda"], "--device"),
    (
        "run-armtd-hlp-options",
        ["run", "{fetch}", "--planner", "armtd", "--hlp", "rrt", "--hlp-options", "warp=9"],
        "--hlp-options",
    ),
    ("study-armtd-nmono", ["study", "--methods", "armtd+sl", "--nmono", "10"], "--nmono"),
    ("study-armtd-error-layer", ["study", "--methods", "armtd+sl,armtd+rrt", "--error-layer", "er"], "--error-layer"),
    (
        "worlds-fetch-format-csv",
        ["worlds", "generate", "--n", "1", "--robot", "fetch", "--format", "csv", "--out", "{tmp}/w"],
        "--format",
    ),
    (
        "worlds-fetch-obstacles",
        ["worlds", "generate", "--n", "1", "--robot", "fetch", "--obstacles", "3", "--out", "{tmp}/w"],
        "--obstacles",
    ),
    (
        "worlds-fetch-style",
        ["worlds", "generate", "--n", "1", "--robot", "fetch", "--style", "mine", "--out", "{tmp}/w"],
        "--style",
    ),
    ("worlds-gen3-style", ["worlds", "generate", "--n", "1", "--style", "authors", "--out", "{tmp}/w"], "--style"),
    ("worlds-robot", ["worlds", "generate", "--n", "1", "--robot", "ur5", "--out", "{tmp}/w"], "--robot"),
    # infeasible generator settings: refused within seconds, naming what to change
    (
        "worlds-1000-big-obstacles",
        ["worlds", "generate", "--n", "1", "--obstacles", "1000", "--size-min", "0.5", "--size-max", "0.5", "--out", "{tmp}/w"],
        "--obstacles",
    ),
    ("worlds-max-tilt-tiny", ["worlds", "generate", "--n", "1", "--max-tilt", "0.001", "--out", "{tmp}/w"], "--max-tilt"),
    ("worlds-max-tilt-0", ["worlds", "generate", "--n", "1", "--max-tilt", "0", "--out", "{tmp}/w"], "--max-tilt"),
    (
        "worlds-min-separation-100",
        ["worlds", "generate", "--n", "1", "--min-separation", "100", "--out", "{tmp}/w"],
        "--min-separation",
    ),
    (
        "worlds-region-out-of-reach",
        ["worlds", "generate", "--n", "1", "--region", "5,6,5,6,0,1", "--out", "{tmp}/w"],
        "--region",
    ),
    (
        "worlds-region-below-floor",
        ["worlds", "generate", "--n", "1", "--region", "-0.9,0.9,-0.9,0.9,0,0.01", "--size-min", "0.05", "--out", "{tmp}/w"],
        "--region",
    ),
    (
        "worlds-size-min-above-max",
        ["worlds", "generate", "--n", "1", "--size-min", "0.2", "--size-max", "0.1", "--out", "{tmp}/w"],
        "--size-min/--size-max",
    ),
    ("worlds-between-2", ["worlds", "generate", "--n", "1", "--between", "2", "--out", "{tmp}/w"], "--between"),
    # a scene handed to the wrong planner says which planners it is for
    ("run-waitr-on-fetch-scene", ["run", "{fetch}"], "robot"),
    ("run-armour-on-fetch-scene", ["run", "{fetch}", "--planner", "armour"], "robot"),
    ("run-armtd-on-gen3-toml", ["run", "{toml}", "--planner", "armtd"], "robot"),
    ("run-armtd-on-csv", ["run", "{csv}", "--planner", "armtd"], "scene"),
    ("demo-on-fetch-scene", ["demo", "--scenario", "{fetch}"], "robot"),
    ("study-waitr-on-fetch-scenes", ["study", "--methods", "waitr+sl", "--worlds", "{root}/scenarios/armtd"], "--methods"),
    ("study-not-on-fetch-scenes", ["study", "--methods", "not+graph", "--worlds", "{root}/scenarios/armtd"], "--methods"),
    ("study-armtd-on-gen3-worlds", ["study", "--methods", "armtd+sl", "--worlds", "{root}/scenarios/main"], "--methods"),
    ("study-armtd-on-csv-worlds", ["study", "--methods", "armtd+rrt", "--worlds", "{root}/scenarios/random"], "--methods"),
    ("study-solver-procs-process", ["study", "--solver-procs", "2", "--driver", "process"], "--solver-procs"),
    ("study-solver-procs-neg", ["study", "--solver-procs", "-3"], "--solver-procs"),
    ("study-driver", ["study", "--driver", "fast"], "--driver"),
]


def _cuda_available() -> bool:
    import warp as wp

    wp.config.quiet = True
    return wp.is_cuda_available()


if not _cuda_available():
    ARGS += [
        ("run-device-cuda-none", ["run", "{toml}", "--device", "cuda"], "--device"),
        ("study-device-cuda-none", ["study", "--device", "cuda"], "--device"),
        ("bench-device-cuda-none", ["bench", "--device", "cuda"], "--device"),
    ]
else:  # a bench run whose only stage cannot run on the device: refused, not "no records"
    ARGS += [("bench-cpu-only-stage-on-cuda", ["bench", "--device", "cuda", "--stages", "closed_loop"], "--stages")]
ARGS += [("bench-cuda-only-stage-on-cpu", ["bench", "--stages", "trajectory+fk/graph"], "--stages")]


def check_one_line(result, field: str):
    err = result.stderr
    assert "Traceback" not in err and "Traceback" not in result.stdout, err
    assert result.exit_code == 2, (result.exit_code, result.stdout[-2000:], err[-2000:])
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("error:"), lines[0]
    assert field in lines[0], (field, lines[0])
    assert len(lines[0]) < 600, lines[0]


@pytest.fixture
def read_only(tmp_path):
    """tmp_path/ro: a folder with mode 0o500 (holding s.toml), refused as an output folder even by root."""
    ro = tmp_path / "ro"
    ro.mkdir()
    (ro / "s.toml").write_text(TOML)
    (tmp_path / "locked.json").write_text("[]")
    (tmp_path / "locked.json").chmod(0o444)
    ro.chmod(0o500)
    yield ro
    ro.chmod(0o700)


@pytest.fixture(scope="module")
def runner():
    import warp as wp

    wp.config.quiet = True
    return CliRunner()


@pytest.mark.parametrize("name,fname,content,extra,field", FILES, ids=[c[0] for c in FILES])
def test_bad_scenario_file(runner, tmp_path, name, fname, content, extra, field):
    p = tmp_path / fname
    if isinstance(content, bytes):
        p.write_bytes(content)
    elif content is not None:
        p.write_text(content)
    # show loads and validates the world before drawing anything; run does the same before planning
    before = tree(tmp_path)
    result = runner.invoke(cli.app, ["show", str(p), "--renderer", "matplotlib", "--out", str(tmp_path / "x.svg"), *extra])
    check_one_line(result, field)
    assert tree(tmp_path) == before  # no picture, nothing else


@pytest.mark.parametrize("name,args,field", ARGS, ids=[c[0] for c in ARGS])
def test_bad_command_line(runner, tmp_path, read_only, monkeypatch, name, args, field):
    monkeypatch.chdir(tmp_path)  # a study that wrongly started would write into tmp_path/runs
    (tmp_path / "empty").mkdir()
    toml = tmp_path / "s.toml"
    toml.write_text(TOML)
    csv = tmp_path / "w.csv"
    csv.write_text(CSV)
    args = [a.format(tmp=tmp_path, toml=toml, csv=csv, fetch=FETCH_PATH, ro=read_only, root=ROOT) for a in args]
    before = tree(tmp_path)
    t0 = time.perf_counter()
    result = runner.invoke(cli.app, args)
    check_one_line(result, field)
    assert tree(tmp_path) == before  # nothing written: no output file, no runs/, no world folder
    assert time.perf_counter() - t0 < 15, "a refusal must come within seconds"


def test_bad_world_in_study_folder(runner, tmp_path):
    """A study validates every world before the first trial: the bad one is named."""
    d = tmp_path / "worlds"
    d.mkdir()
    (d / "a.csv").write_text(CSV)
    (d / "b.csv").write_text(csv_with(1, ",".join(["nan"] * 7)))
    result = runner.invoke(cli.app, ["study", "--worlds", str(d), "--out", str(tmp_path / "out")])
    check_one_line(result, "goal")
    assert "b.csv" in result.stderr


def test_same_world_name_twice_in_study_folder(runner, tmp_path):
    d = tmp_path / "worlds"
    d.mkdir()
    (d / "a.csv").write_text(CSV)
    (d / "a.toml").write_text(TOML)
    result = runner.invoke(cli.app, ["study", "--worlds", str(d), "--out", str(tmp_path / "out")])
    check_one_line(result, "--worlds")


# ----------------------------------------------------------------------------------------------
# Resumed study records (OUT/trials/*.json) with a field the study cannot read


def _set(key, value):
    return lambda r: r.__setitem__(key, value)


# (id, change to a valid record, field named in the message)
RECORDS = [
    ("record-outcome-unknown", _set("outcome", "won"), "outcome"),
    ("record-outcome-number", _set("outcome", 5), "outcome"),
    ("record-outcome-missing", lambda r: r.pop("outcome"), "outcome"),
    ("record-iterations-text", _set("iterations", "many"), "iterations"),
    ("record-iterations-negative", _set("iterations", -1), "iterations"),
    ("record-iterations-bool", _set("iterations", True), "iterations"),
    ("record-braking-float", _set("braking_iterations", 1.5), "braking_iterations"),
    ("record-violations-text", _set("violations", "none"), "violations"),
    ("record-violations-no-kind", _set("violations", [{"time": 1.0}]), "violations"),
    ("record-max-slip-text", _set("max_slip_m", "big"), "max_slip_m"),
    ("record-max-tilt-nan", _set("max_tilt_rad", float("nan")), "max_tilt_rad"),
    ("record-goal-distance-list", _set("goal_distance_rad", [1.0]), "goal_distance_rad"),
    ("record-wall-time-text", _set("wall_time_s", "1 s"), "wall_time_s"),
    ("record-planning-time-list", _set("planning_time_s", []), "planning_time_s"),
    ("record-planning-time-median-text", _set("planning_time_s", {"median": "x", "p95": None, "max": None}), "planning_time_s"),
    ("record-planning-times-text", _set("planning_times_s", "fast"), "planning_times_s"),
    ("record-error-text", _set("error", "oops"), "error"),
    ("record-world-number", _set("world", 5), "world"),
    ("record-method-other", _set("method", "waitr+graph"), "method"),
]


def _study_with_record(tmp_path, change):
    """OUT with one trial record of ``study --random 1 --methods armour+sl`` (its settings), changed."""
    from waitr_warp.trials import study as S

    out = tmp_path / "study"
    specs = S.make_specs(
        out,
        [("armour", "sl")],
        n_random=1,
        seed=0,
        device="cpu",
        max_iterations=None,
        V_M=None,
        max_failures=None,
        goal_tolerance=None,
        nmono=8,
        error_layer="off",
        hessian="cost",
    )
    rec = {**S.error_record(specs[0], "exception", "a stand-in record"), "config": S.trial_config(specs[0])}
    change(rec)
    Path(specs[0]["out"]).write_text(json.dumps(rec))
    return out, Path(specs[0]["out"])


@pytest.mark.parametrize("name,change,field", RECORDS, ids=[c[0] for c in RECORDS])
def test_bad_resumed_record(runner, tmp_path, name, change, field):
    out, record = _study_with_record(tmp_path, change)
    before = tree(tmp_path)
    result = runner.invoke(cli.app, ["study", "--random", "1", "--methods", "armour+sl", "--out", str(out)])
    check_one_line(result, field)
    assert record.name in result.stderr
    assert tree(tmp_path) == before and not (out / "summary.json").exists()


def test_valid_resumed_record_is_kept(tmp_path):
    from waitr_warp.trials import study as S

    out, _ = _study_with_record(tmp_path, lambda r: None)
    specs = S.make_specs(
        out,
        [("armour", "sl")],
        n_random=1,
        seed=0,
        device="cpu",
        max_iterations=None,
        V_M=None,
        max_failures=None,
        goal_tolerance=None,
        nmono=8,
        error_layer="off",
        hessian="cost",
    )
    assert S.resume(specs) == (1, 0)


# ----------------------------------------------------------------------------------------------
# Python entry points that read files or take the same settings: InputError naming the field


def _api_file(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def _api_load_scenario(text, name="s.toml"):
    def call(tmp_path):
        from waitr_warp.scenes.scenario import load_scenario

        load_scenario(_api_file(tmp_path, name, text))

    return call


def _api_load_scene(text, name="f.toml"):
    def call(tmp_path):
        from waitr_warp.armtd.scene import load_scene

        load_scene(_api_file(tmp_path, name, text))

    return call


def _api_generate(**kw):
    def call(tmp_path):
        from waitr_warp.scenes.worlds import generate_worlds

        generate_worlds(1, 0, **kw)

    return call


def _api_make_world(**kw):
    def call(tmp_path):
        import numpy as np

        from waitr_warp.scenes.scenario import load_scenario, make_world

        w = load_scenario(ROOT / "scenarios/default.toml")
        args = {"q_start": w.q_start, "q_goal": w.q_goal, **kw}
        make_world(np.asarray(args["q_start"], float), np.asarray(args["q_goal"], float))

    return call


def _api_check_record(change):
    def call(tmp_path):
        from waitr_warp.trials import study as S

        _, record = _study_with_record(tmp_path, change)
        S.check_record(json.loads(record.read_text()), record)

    return call


API = [
    (
        "load_scenario-start-1e20",
        _api_load_scenario(toml_set(None, "start", "[1e20, 1.583, -0.851, -1.069, -0.474, -1.483, -0.959]")),
        "start[0]",
    ),
    ("load_scenario-t-plan-1e-9", _api_load_scenario(toml_set("planner", "t_plan", "1e-9")), "planner.t_plan"),
    ("load_scenario-tray-far", _api_load_scenario(toml_set("tray", "xyz", "[10.0, 0.0, 0.0]")), "tray.xyz"),
    ("load_scenario-csv-goal-1e308", _api_load_scenario(csv_with(1, ",".join(["1e308"] * 7)), "w.csv"), "goal[0]"),
    ("load_scenario-fetch-scene", _api_load_scenario(FETCH, "f.toml"), "robot"),
    ("load_scene-gen3-scenario", _api_load_scene(TOML, "s.toml"), "robot"),
    ("load_scene-csv-world", _api_load_scene(CSV, "w.csv"), "scene"),
    ("load_scene-start-1e20", _api_load_scene(fetch_set("start", "[1e20, 0.93, -0.18, 0.15, 0.62, -1.05, 0.0]")), "start[0]"),
    ("make_world-start-1e20", _api_make_world(q_start=[1e20, 1.583, -0.851, -1.069, -0.474, -1.483, -0.959]), "start[0]"),
    ("generate_worlds-region-out-of-reach", _api_generate(region=(5, 6, 5, 6, 0, 1)), "region"),
    ("generate_worlds-min-separation", _api_generate(min_separation=100.0), "min_separation"),
    ("generate_worlds-big-obstacles", _api_generate(n_obstacles=1000, size_range=(0.5, 0.5)), "n_obstacles"),
    ("check_record-outcome", _api_check_record(_set("outcome", "won")), "outcome"),
    ("check_record-iterations", _api_check_record(_set("iterations", "3")), "iterations"),
]


@pytest.mark.parametrize("name,call,field", API, ids=[c[0] for c in API])
def test_bad_api_input(tmp_path, name, call, field):
    from waitr_warp.errors import InputError

    with pytest.raises(InputError) as e:
        call(tmp_path)
    assert e.value.field == field or field in str(e.value), (field, str(e.value))
    assert "\n" not in str(e.value)


# ----------------------------------------------------------------------------------------------
# Ctrl-C during a lockstep study with worker processes: exit 130, one line, no worker traceback


def test_sigint_during_lockstep_study(tmp_path):
    out = tmp_path / "study"
    cmd = [
        sys.executable,
        "-m",
        "waitr_warp.cli",
        "study",
        "--random",
        "2",
        "--methods",
        "armour+sl",
        "--workers",
        "2",
        "--driver",
        "lockstep",
        "--max-iterations",
        "50",
        "--out",
        str(out),
    ]
    p = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path, start_new_session=True
    )  # its own process group, as a terminal's foreground job
    try:
        t0 = time.perf_counter()
        while not (out / "trials").exists() and p.poll() is None and time.perf_counter() - t0 < 60:
            time.sleep(0.1)
        time.sleep(3.0)  # the workers are starting or running (their imports take seconds)
        assert p.poll() is None, p.communicate()
        os.killpg(p.pid, signal.SIGINT)  # what Ctrl-C does: every process of the group gets it
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, (p.returncode, stderr[-2000:])
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr[-3000:]
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("interrupted:") and "resume with the same command" in lines[0], stderr


# ----------------------------------------------------------------------------------------------
# Inputs that must be accepted (and how)


def test_csv_with_byte_order_mark_loads(tmp_path):
    from waitr_warp.scenes.scenario import load_scenario

    p = tmp_path / "bom.csv"
    p.write_bytes(b"\xef\xbb\xbf" + CSV.encode())
    assert load_scenario(p).q_start.tolist() == load_scenario(ROOT / "scenarios/random/world_000.csv").q_start.tolist()


@pytest.mark.parametrize("value", ["10000", "1000", "-7.5", "3.141592653589793", "-3.141592653589793"])
def test_continuous_joints_wrapped_at_load(tmp_path, value):
    import math

    import numpy as np

    from waitr_warp.scenes.scenario import load_scenario

    ref = load_scenario(ROOT / "scenarios/random/world_000.csv")
    p = tmp_path / "w.csv"
    rows = list(CSV_ROWS)
    base = float(rows[0].split(",")[0])
    v = float(value)
    rows[0] = start_row(0, value)
    p.write_text("\n".join(rows) + "\n")
    try:
        w = load_scenario(p)
    except Exception as e:  # a wrapped angle may put the arm in collision: a clear InputError only
        from waitr_warp.errors import InputError

        assert isinstance(e, InputError) and e.field == "start", e
        return
    assert -math.pi < w.q_start[0] <= math.pi
    assert np.isclose(math.remainder(w.q_start[0] - v, 2 * math.pi), 0.0, atol=1e-9 * max(1.0, abs(v) * 1e-7)) or abs(v) > 1e15
    assert w.q_start[1:].tolist() == ref.q_start[1:].tolist()
    del base


def test_continuous_joint_rows_never_bind():
    """Position-limit rows of continuous joints are constant -1 (screened out), others are real limits."""
    import numpy as np

    from waitr_warp.reachability import reach as R
    from waitr_warp.scenes.scenario import load_scenario

    w = load_scenario(ROOT / "scenarios/default.toml")
    m = R.model_with(w.arm, intervals=w.intervals, device="cpu")
    lo, hi = m.q_lo.numpy(), m.q_hi.numpy()
    cont = ~np.isfinite(w.arm.lower)
    assert cont.any() and np.all(np.isinf(lo[cont])) and np.all(np.isinf(hi[cont]))
    d = R.make_data(m, n_t=4, nmono=8)
    R.reach_all(m, d, w.q_start)
    sup = d.con_sup.numpy()
    names = R.CONSTRAINT_NAMES
    for j in np.flatnonzero(cont):
        for kind in ("q_hi", "q_lo"):
            c = names.index(f"{kind}_{j + 1}")
            # -1 plus the screening sup's rounding pad (kernels/pz.py fp_pad: 2^-44 of |-1|)
            assert np.all((sup[:, c] >= -1.0) & (sup[:, c] <= -1.0 + 1e-12)), (kind, j, sup[:, c])
    for j in np.flatnonzero(~cont):
        c = names.index(f"q_hi_{j + 1}")
        assert np.all(np.isfinite(sup[:, c])) and np.all(sup[:, c] < 0)


def test_help_keeps_bracketed_units(runner):
    for args, units in (
        (["run", "--help"], ["[J]"]),
        (["demo", "--help"], ["[s]"]),
        (["worlds", "generate", "--help"], ["[m]", "[deg]", "[rad]"]),
        (["study", "--help"], ["[J]", "--rerun", "planner.max_iterations"]),
    ):
        result = runner.invoke(cli.app, args, terminal_width=200)
        assert result.exit_code == 0, result.output
        for u in units:
            assert u in result.output, (args, u)
