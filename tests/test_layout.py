"""The package layout: device code only in kernels/, every subpackage installed."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_host_code_defines_no_device_code():
    """Warp kernels, functions and structs live in kernels/ (installed as waitr_warp.kernels)."""
    deco = re.compile(r"^\s*@wp\.(kernel|func|struct|func_native)\b", re.M)
    found = [str(p.relative_to(ROOT)) for p in (ROOT / "waitr_warp").rglob("*.py") if deco.search(p.read_text())]
    assert found == [], f"device code outside kernels/: {found}"


def test_every_subpackage_is_installed():
    """pyproject's explicit package list names every folder with an __init__.py (a wheel would
    silently leave out any that it misses)."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    on_disk = {
        "waitr_warp." + ".".join(p.parent.relative_to(ROOT / "waitr_warp").parts)
        for p in (ROOT / "waitr_warp").rglob("__init__.py")
        if p.parent != ROOT / "waitr_warp"
    }
    on_disk |= {"waitr_warp", "waitr_warp.kernels"}
    assert on_disk - listed == set(), f"not in pyproject [tool.setuptools] packages: {sorted(on_disk - listed)}"
    assert listed - on_disk == set(), f"listed but missing: {sorted(listed - on_disk)}"
    assert cfg["package-dir"]["waitr_warp.kernels"] == "kernels"
