"""Every bad input is one line and exit code 2, never a traceback, a hang or a crash (issue 9).

One table of malformed inputs: command-line values and scenario files (TOML and CSV worlds written
to tmp_path). Each case must exit with code 2 and print exactly one line on stderr, starting with
``error:`` and naming the offending field, before any trial starts (the whole file runs in seconds).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from waitr_warp import cli

ROOT = Path(__file__).resolve().parents[1]
TOML = (ROOT / "scenarios" / "default.toml").read_text()
CSV = (ROOT / "scenarios" / "random" / "world_000.csv").read_text()
CSV_ROWS = CSV.splitlines()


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
    ("toml-goal-outside-limits", "s.toml", toml_set(None, "goal", "[-1.545, 3.0, -0.704, -0.799, -0.573, -1.744, -0.982]"), (), "goal[1]"),
    ("toml-seed-negative", "s.toml", toml_set(None, "seed", "-5"), (), "seed"),
    ("toml-name-number", "s.toml", toml_set(None, "name", "5"), (), "name"),
    ("toml-planner-not-table", "s.toml", toml_set(None, "planner", "5", TOML.replace("[planner]", "[plannerx]")), (), "planner"),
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
    ("toml-object-tiny", "s.toml", toml_set("object", "size", "[1e-9, 1e-9, 1e-9]",
                                            TOML.replace("com_height = 0.029\n", "").replace("contact_radius = 0.029\n", "")
                                            .replace("inertia = [7.385e-5, 7.385e-5, 7.385e-5, 0.0, 0.0, 0.0]\n", "")), (), "object.size"),
    ("toml-object-mass-huge", "s.toml", toml_set("object", "mass", "1e6"), (), "object.mass"),
    ("toml-object-shape", "s.toml", toml_set("object", "shape", '"sphere"'), (), "object.shape"),
    ("toml-object-size-negative", "s.toml", toml_set("object", "size", "[-0.05, 0.05, 0.05]"), (), "object.size"),
    ("toml-uncertainty-100", "s.toml", toml_set("uncertainty", "object_mass_percent", "100.0"), (), "uncertainty.object_mass_percent"),
    ("toml-obstacle-size-zero", "s.toml", TOML + "\n[[obstacles]]\ncenter = [0.5, 0.5, 0.5]\nsize = [0.0, 0.1, 0.1]\n", (), "obstacles[4].size"),
    ("toml-obstacle-unknown-key", "s.toml", TOML + "\n[[obstacles]]\ncentre = [0.5, 0.5, 0.5]\nsize = [0.1, 0.1, 0.1]\n", (), "obstacles[4].centre"),
    ("toml-obstacle-on-base", "s.toml", TOML + "\n[[obstacles]]\ncenter = [0.0, 0.0, 0.05]\nsize = [0.1, 0.1, 0.1]\n", (), "obstacles[4]"),
    ("toml-start-in-collision", "s.toml", TOML + "\n[[obstacles]]\ncenter = [0.45, -0.35, 0.45]\nsize = [0.3, 0.3, 0.3]\n", (), "start"),
    ("toml-too-many-obstacles", "s.toml", TOML + "".join(f"\n[[obstacles]]\ncenter = [5.0, {i * 0.01}, 0.5]\nsize = [0.01, 0.01, 0.01]\n"
                                                         for i in range(1001)), (), "obstacles"),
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
]


def _cuda_available() -> bool:
    import warp as wp

    wp.config.quiet = True
    return wp.is_cuda_available()


if not _cuda_available():
    ARGS += [("run-device-cuda-none", ["run", "{toml}", "--device", "cuda"], "--device"),
             ("study-device-cuda-none", ["study", "--device", "cuda"], "--device")]


def check_one_line(result, field: str):
    err = result.stderr
    assert "Traceback" not in err and "Traceback" not in result.stdout, err
    assert result.exit_code == 2, (result.exit_code, result.stdout[-2000:], err[-2000:])
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("error:"), lines[0]
    assert field in lines[0], (field, lines[0])
    assert len(lines[0]) < 600, lines[0]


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
    result = runner.invoke(cli.app, ["show", str(p), "--renderer", "matplotlib", "--out", str(tmp_path / "x.svg"), *extra])
    check_one_line(result, field)


@pytest.mark.parametrize("name,args,field", ARGS, ids=[c[0] for c in ARGS])
def test_bad_command_line(runner, tmp_path, monkeypatch, name, args, field):
    monkeypatch.chdir(tmp_path)  # a study that wrongly started would write into tmp_path/runs
    (tmp_path / "empty").mkdir()
    toml = tmp_path / "s.toml"
    toml.write_text(TOML)
    args = [a.format(tmp=tmp_path, toml=toml) for a in args]
    result = runner.invoke(cli.app, args)
    check_one_line(result, field)
    assert not (tmp_path / "runs").exists()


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
# Inputs that must be accepted (and how)


def test_csv_with_byte_order_mark_loads(tmp_path):
    from waitr_warp.scenes.scenario import load_scenario

    p = tmp_path / "bom.csv"
    p.write_bytes(b"\xef\xbb\xbf" + CSV.encode())
    assert load_scenario(p).q_start.tolist() == load_scenario(ROOT / "scenarios/random/world_000.csv").q_start.tolist()


@pytest.mark.parametrize("value", ["1e308", "1000", "-7.5", "3.141592653589793", "-3.141592653589793"])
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
            assert np.all(sup[:, c] == -1.0), (kind, j, sup[:, c])
    for j in np.flatnonzero(~cont):
        c = names.index(f"q_hi_{j + 1}")
        assert np.all(np.isfinite(sup[:, c])) and np.all(sup[:, c] < 0)


def test_help_keeps_bracketed_units(runner):
    for args, units in ((["run", "--help"], ["[J]"]), (["demo", "--help"], ["[s]"]),
                        (["worlds", "generate", "--help"], ["[m]", "[deg]", "[rad]"]),
                        (["study", "--help"], ["[J]", "--rerun", "planner.max_iterations"])):
        result = runner.invoke(cli.app, args, terminal_width=200)
        assert result.exit_code == 0, result.output
        for u in units:
            assert u in result.output, (args, u)
