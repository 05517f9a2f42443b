"""README.md cannot drift from the code: the option table is --help's, every command of the summary
parses, every Python block runs (on the CPU), and every output field is described."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from waitr_warp import cli_table
from waitr_warp.cli import app

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
SKIP = "# not executed:"  # the first line of a README block that the suite does not run, with the reason


def _readme() -> str:
    return README.read_text()


def python_blocks(text: str) -> list[str]:
    """Every ```python block of ``text``, in order."""
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def summary_commands(text: str) -> list[list[str]]:
    """The commands of the README's command summary (the first block under "## Command line")."""
    sec = text.split("## Command line", 1)[1]
    block = re.search(r"^```\n(.*?)^```", sec, flags=re.S | re.M).group(1)
    cmds = []
    for line in block.splitlines():
        m = re.match(r"\s*waitr ((?:[a-z]+ )*?[a-z]+)(?: |$)", line)
        if m:
            words = m.group(1).split()
            cmds.append(words[:2] if words[0] == "worlds" else words[:1])
    return cmds


def test_option_table_matches_help():
    text = _readme()
    assert cli_table.rewrite(text) == text, (
        f"README.md's option table differs from `waitr COMMAND --help`: run `{cli_table.UPDATE}`"
    )


def test_option_table_lists_every_option():
    """The table names every visible option of every command (and the stages of the registry)."""
    table = cli_table.table()
    for name, cmd in cli_table.commands():
        for p in cmd.params:
            if not getattr(p, "hidden", False) and p.param_type_name == "option":
                assert f"`{p.opts[0]}" in table, (name, p.opts)
    import waitr_warp.bench as bench

    bench.load_stage_modules()
    assert all(s in table for s in bench.STAGES), "bench --stages help must list every registered stage"


def test_summary_commands_parse():
    cmds = summary_commands(_readme())
    assert {c[0] for c in cmds} >= {"show", "worlds", "run", "study", "bench", "demo", "not"}, cmds
    runner = CliRunner()
    for c in cmds:
        r = runner.invoke(app, c + ["--help"])
        assert r.exit_code == 0, (c, r.output)
        assert "Usage" in r.output, (c, r.output)


BLOCKS = python_blocks(_readme())


def test_blocks_found_and_only_marked_ones_skipped():
    assert len(BLOCKS) >= 3
    skipped = [b for b in BLOCKS if b.startswith(SKIP)]
    for b in skipped:  # a stated reason, not a bare marker
        assert len(b.splitlines()[0]) > len(SKIP) + 10, b.splitlines()[0]
    assert len(skipped) <= 1, "only the blocks that cannot run on a CPU may be marked"


@pytest.mark.parametrize("i", range(len(BLOCKS)))
def test_readme_python_block_runs(i):
    """Each block in a fresh interpreter from the repository root, CUDA hidden (the CPU only).
    Long by necessity: a fresh interpreter loads the planner's kernels (block 0, 1: 3-14 s) and the
    BatchTracker block MuJoCo-Warp's (16-31 s on 2 busy cores with a warm kernel cache; ~95 s when the
    cache is cold and it compiles them)."""
    code = BLOCKS[i]
    if code.startswith(SKIP):
        pytest.skip(code.splitlines()[0])
    env = dict(os.environ, CUDA_VISIBLE_DEVICES="", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"README python block {i} failed:\n{code}\n--- stderr:\n{r.stderr[-3000:]}"


def _outputs_section(text: str) -> str:
    return text.split("## Outputs", 1)[1].split("\n## ", 1)[0]


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    """A real study: 1 world x waitr+sl, 2 iterations (CPU)."""
    tmp = tmp_path_factory.mktemp("study")
    (tmp / "worlds").mkdir()
    (tmp / "worlds" / "random_0_000.toml").write_text((ROOT / "scenarios/main/random_0_000.toml").read_text())
    out = tmp / "out"
    r = subprocess.run(
        [
            sys.executable,
            "-c",
            "from waitr_warp.cli import main; main()",
            "study",
            "--worlds",
            str(tmp / "worlds"),
            "--methods",
            "waitr+sl",
            "--max-iterations",
            "2",
            "--out",
            str(out),
        ],
        cwd=ROOT,
        env=dict(os.environ, CUDA_VISIBLE_DEVICES=""),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    assert "CUDA" not in r.stderr, r.stderr  # a CPU study probes no CUDA
    return out, r.stdout


def test_study_outputs_described(tiny_study):
    """Every key of summary.json, column of trials.csv and field of a trial record is in README's Outputs."""
    import csv
    import json

    out, _ = tiny_study
    doc = _outputs_section(_readme())
    summary = json.loads((out / "summary.json").read_text())
    keys = {k for m in summary.values() for k in m} | {k for m in summary.values() for k in m["planning_time_s"]}
    kinds = {k for m in summary.values() for k in m["violations_by_kind"]}
    with open(out / "trials.csv") as f:
        columns = next(csv.reader(f))
    record = json.loads(next((out / "trials").glob("*.json")).read_text())
    fields = set(record) | set(record["planning_breakdown_median_s"]) | {k for v in record["violations"] for k in v}
    missing = sorted(
        f"{what} {k}"
        for what, ks in (("summary.json", keys), ("trials.csv", columns), ("trial record", fields))
        for k in ks
        if f"`{k}`" not in doc
    )
    assert not missing, f"README.md '## Outputs' does not describe: {', '.join(missing)}"
    assert not [k for k in kinds if f"`{k}`" not in _readme()], kinds


def test_study_says_what_it_wrote(tiny_study):
    out, stdout = tiny_study
    wrote = [ln.split(" ", 1)[1] for ln in stdout.splitlines() if ln.startswith("wrote ")]
    for name in ("summary.json", "trials.csv", "outcomes.png", "planning_time.png", "max_slip.png"):
        assert str(out / name) in wrote and (out / name).exists(), (name, wrote)
    assert any(w.startswith(str(out / "trials")) for w in wrote), wrote
