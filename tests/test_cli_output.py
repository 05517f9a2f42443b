"""What a CPU run prints: no CUDA warning where CUDA was not asked for, one note before a kernel
compile, and a line naming every file written."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
WAITR = [sys.executable, "-c", "from waitr_warp.cli import main; main()"]


def _env(**kw):
    return dict(os.environ, CUDA_VISIBLE_DEVICES="", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), **kw)


def _waitr(*args, env=None, timeout=300):
    return subprocess.run(WAITR + list(args), cwd=ROOT, env=env or _env(), capture_output=True, text=True, timeout=timeout)


# the commands that once printed Warp's CUDA-driver warning on a CPU run (fast variants)
CPU_COMMANDS = {
    "demo": ["demo", "--seconds", "0.05"],
    "not": ["not", "1"],
    "run_armtd": ["run", "scenarios/armtd/hard_1_table.toml", "--planner", "armtd", "--max-iterations", "1", "--quiet"],
    "worlds_fetch": ["worlds", "generate", "--robot", "fetch", "--n", "1", "--out", "{tmp}/fetch"],
}


@pytest.mark.parametrize("name", CPU_COMMANDS)
def test_no_cuda_warning_on_cpu(name, tmp_path):
    args = [a.format(tmp=tmp_path) for a in CPU_COMMANDS[name]]
    r = _waitr(*args)
    assert r.returncode == 0, r.stderr
    assert "CUDA" not in r.stderr, r.stderr


def test_worlds_and_not_say_what_they_wrote(tmp_path):
    r = _waitr("worlds", "generate", "--n", "2", "--out", str(tmp_path / "w"))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == f"wrote 2 worlds (world_000.csv ... world_001.csv): {tmp_path / 'w'}"
    j, p = tmp_path / "n.json", tmp_path / "n.png"
    r = _waitr("not", "2", "--json", str(j), "--png", str(p))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-2:] == [f"wrote {j}", f"wrote {p}"] and j.exists() and p.exists()


KERNEL = """
import warp as wp
from waitr_warp.checks import quiet_warp_init

@wp.kernel
def twice(a: wp.array(dtype=float)):
    i = wp.tid()
    a[i] = 2.0 * a[i]

quiet_warp_init()
wp.launch(twice, dim=4, inputs=[wp.ones(4, dtype=float, device="cpu")], device="cpu")
wp.synchronize()
"""


def test_compile_note_only_on_a_cache_miss(tmp_path):
    """One line before Warp compiles (an empty kernel cache), none when the cache has the module."""
    env = _env(WARP_CACHE_PATH=str(tmp_path / "cache"))
    script = tmp_path / "twice.py"  # Warp kernels need a source file
    script.write_text(KERNEL)
    first = subprocess.run([sys.executable, str(script)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    notes = [ln for ln in first.stderr.splitlines() if ln.startswith("compiling Warp kernels")]
    assert len(notes) == 1 and str(tmp_path / "cache") in notes[0], first.stderr
    again = subprocess.run([sys.executable, str(script)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "compiling" not in again.stderr, again.stderr
