"""``waitr show``: summary printed, picture written (PNG via MuJoCo or matplotlib, .rrd via rerun)."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from waitr_warp.cli import app
from waitr_warp.scenes.scenario import load_scenario
from waitr_warp.show import write_picture

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "scenarios" / "default.toml"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "name,renderer,magic",
    [("w.png", "auto", PNG), ("w_mpl.png", "matplotlib", PNG), ("w.rrd", "auto", None), ("w.svg", "auto", b"<?xml")],
)
def test_show_writes_a_picture(name, renderer, magic, tmp_path):
    out = tmp_path / name
    r = CliRunner().invoke(app, ["show", str(DEFAULT), "--out", str(out), "--renderer", renderer])
    assert r.exit_code == 0, r.output
    assert out.exists() and out.stat().st_size > 1000
    if magic:
        assert out.read_bytes().startswith(magic)
    for text in ("kinova_gen3", "mu = 0.6", "tilt", "obstacles", "clearance", "t_p = 1.0 s"):
        assert text in r.output


def test_show_on_a_csv_world_defaults_next_to_it(tmp_path):
    src = ROOT / "scenarios" / "random" / "world_000.csv"
    dst = tmp_path / "world_000.csv"
    dst.write_text(src.read_text())
    r = CliRunner().invoke(app, ["show", str(dst), "--renderer", "matplotlib"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "world_000.png").stat().st_size > 1000


def test_mujoco_png_is_not_blank(tmp_path):
    """Where MuJoCo renders headless (EGL), the picture has the arm in it, not one flat colour."""
    import matplotlib.pyplot as plt
    import numpy as np

    how = write_picture(load_scenario(DEFAULT), tmp_path / "m.png", renderer="auto")
    img = plt.imread(tmp_path / "m.png")
    assert img.shape[0] > 100 and img.shape[1] > 100
    assert np.std(img[..., :3]) > 0.05
    assert how in ("mujoco", "matplotlib")


@pytest.mark.parametrize("suffix", [".svg", ".rrd"])
def test_show_draws_a_fetch_scene(tmp_path, suffix):
    """Fetch (ARMTD) scenes are shown too: their summary names the planner they are for."""
    out = tmp_path / f"f{suffix}"
    r = CliRunner().invoke(app, ["show", str(ROOT / "scenarios/armtd/hard_1_table.toml"), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "ARMTD" in r.output and out.stat().st_size > 1000
