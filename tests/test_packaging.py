"""Runtime dependencies are what the package needs to run: pytest and Ray are extras (``test``, ``ray``),
no module of the package imports them at import time, and a missing Ray is one line naming the extra."""

import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _name(req: str) -> str:
    return req.split(";")[0].split("[")[0].split("<")[0].split(">")[0].split("=")[0].split("!")[0].strip().lower()


def test_pytest_and_ray_are_extras_not_runtime_dependencies():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    runtime = {_name(r) for r in project["dependencies"]}
    extras = {k: {_name(r) for r in v} for k, v in project["optional-dependencies"].items()}
    assert not runtime & {"pytest", "pytest-xdist", "ray"}, runtime
    assert "pytest" in extras["test"] and extras["ray"] == {"ray"}, extras


# Every module of the package imports with pytest and ray made unimportable.
BLOCKED = textwrap.dedent("""
    import importlib, pkgutil, sys
    sys.modules["ray"] = None
    sys.modules["pytest"] = None
    import waitr_warp
    bad = []
    for m in pkgutil.walk_packages(waitr_warp.__path__, "waitr_warp."):
        try:
            importlib.import_module(m.name)
        except ImportError as e:
            if e.name in ("ray", "pytest"):
                bad.append(f"{m.name}: {e}")
    print("\\n".join(bad))
    sys.exit(1 if bad else 0)
""")


def test_no_module_imports_pytest_or_ray_at_import_time():
    r = subprocess.run([sys.executable, "-c", BLOCKED], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 0, f"modules that need pytest or ray to import:\n{r.stdout}{r.stderr[-2000:]}"


def test_missing_ray_is_one_line_naming_the_extra(monkeypatch):
    from waitr_warp.errors import WaitrError
    from waitr_warp.trials import study as S

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(WaitrError) as e:
        S.import_ray()
    assert str(e.value) == "--backend ray needs the ray extra: pip install waitr_warp[ray]"
    with pytest.raises(WaitrError, match="ray extra"):
        S.run_study([{"world": "w", "method": "waitr+sl", "cfg": {}, "out": "/nonexistent/never_written.json"}], backend="ray")


def test_cli_backend_ray_without_ray_fails_before_any_world(tmp_path):
    code = (
        "import sys; sys.modules['ray'] = None; sys.argv = ['waitr', 'study', '--backend', 'ray', "
        f"'--random', '1', '--out', {str(tmp_path / 'out')!r}]; from waitr_warp.cli import main; main()"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert lines == ["error: --backend ray needs the ray extra: pip install waitr_warp[ray]"], r.stderr
    assert not (tmp_path / "out").exists()
