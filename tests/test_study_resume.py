"""Resume that notices changed settings (issue 9, part 4).

Each trial record stores its full configuration (TrialConfig fields, method, world source); a
re-run into the same --out with other settings is refused with one line naming the differing
fields, ``--rerun`` runs those trials again, and a re-run says how many trials it skipped. Tiny
studies: one random world, one method, one planning iteration.
"""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path

import pytest
from typer.testing import CliRunner

from waitr_warp import cli
from waitr_warp.errors import InputError
from waitr_warp.trials import study as S
from waitr_warp.trials.run import TrialConfig

METHODS = [("armour", "sl")]


def specs(out: Path, **kw) -> list[dict]:
    sp = S.make_specs(out, METHODS, n_random=1, seed=0, max_iterations=kw.pop("max_iterations", 1), **kw)
    for s in sp:
        s["cfg"]["time_limit"] = 5.0
    return sp


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    out = tmp_path_factory.mktemp("resume")
    sp = specs(out)
    res = S.run_study(sp)
    return out, sp, res


def test_record_stores_full_configuration(done):
    out, sp, res = done
    rec = json.loads(Path(sp[0]["out"]).read_text())
    cfg = rec["config"]
    assert {f.name for f in fields(TrialConfig)} <= set(cfg)
    assert cfg["max_iterations"] == 1 and cfg["time_limit"] == 5.0 and cfg["method"] == "armour+sl"
    assert cfg["world_source"] == "random world 0 of seed 0"
    assert S.resume(sp) == (1, 0)  # same settings: kept, nothing to re-run


def test_changed_settings_refused_then_rerun(done, tmp_path):
    out, sp, _ = done
    changed = specs(out, max_iterations=2, V_M=0.002)
    before = Path(sp[0]["out"]).read_bytes()
    with pytest.raises(InputError) as e:
        S.resume(changed)
    msg = str(e.value)
    assert e.value.field == "--out" and "max_iterations" in msg and "V_M" in msg and "--rerun" in msg
    assert "\n" not in msg
    assert Path(sp[0]["out"]).read_bytes() == before  # refused: nothing touched
    # --rerun on a copy (the module's study stays as it was)
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    changed = specs(copy, max_iterations=2, V_M=0.002)
    assert S.resume(changed, rerun=True) == (0, 1)
    assert not Path(changed[0]["out"]).exists()  # will run again


def test_changed_world_file_is_noticed(tmp_path):
    root = Path(__file__).resolve().parents[1]
    wdir = tmp_path / "worlds"
    wdir.mkdir()
    w = wdir / "w.csv"
    w.write_text((root / "scenarios/random/world_000.csv").read_text())
    sp = S.make_specs(tmp_path / "out", METHODS, worlds_dir=wdir, max_iterations=1)
    rec = {**S.error_record(sp[0], "exception", "a stand-in record"), "config": S.trial_config(sp[0])}
    Path(sp[0]["out"]).write_text(json.dumps(rec))
    assert S.resume(sp) == (1, 0)
    w.write_text(w.read_text() + "5.0,5.0,0.5,0.01,0.01,0.01,NaN\n")
    sp = S.make_specs(tmp_path / "out", METHODS, worlds_dir=wdir, max_iterations=1)
    with pytest.raises(InputError, match="world_source"):
        S.resume(sp)


def test_cli_refuses_then_reruns_and_reports_skipped(done, tmp_path):
    import shutil

    import warp as wp

    wp.config.quiet = True
    out, _, _ = done
    copy = tmp_path / "study"
    shutil.copytree(out, copy)
    runner = CliRunner()
    base = ["study", "--random", "1", "--seed", "0", "--methods", "armour+sl", "--out", str(copy), "--sim", "mujoco"]
    r = runner.invoke(cli.app, base + ["--max-iterations", "2"])
    assert r.exit_code == 2 and "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and "max_iterations" in lines[0] and "time_limit" in lines[0]
    # the stored record has time_limit 5.0 (set by the fixture); the CLI's is None: both fields differ
    rec = json.loads((copy / "trials" / "random_0_000__armour+sl.json").read_text())
    rec["config"]["time_limit"] = None  # make the record the CLI's own except max_iterations
    (copy / "trials" / "random_0_000__armour+sl.json").write_text(json.dumps(rec))
    r = runner.invoke(cli.app, base + ["--max-iterations", "1"])
    assert r.exit_code == 0, r.output
    assert "1 of 1 trials already done, skipped" in r.output
