"""What the driver tests compare: a driver's trial records and accepted k sequences against the process
driver's (tests/test_service.py, tests/test_ray_service.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from waitr_warp.trials import study as S

METHODS = [("waitr", "sl"), ("armour", "sl")]
#: record fields that must be equal, and those equal to 1e-9 (relative)
EXACT = ("world", "method", "planner", "hlp", "outcome", "iterations", "braking_iterations", "controller", "protocol")
EXACT += ("stop_reason", "error")
FLOATS = ("max_slip_m", "max_tilt_rad", "max_gap_m", "max_tracking_error_rad", "goal_distance_rad", "sim_time_s")
FLOATS += ("final_speed_rad_s",)


def specs_of(out: Path, n_random: int, caps: tuple) -> list[dict]:
    """The study specs of METHODS on n_random random worlds (seed 5), world i capped at caps[i] iterations."""
    sp = S.make_specs(out, METHODS, n_random=n_random, seed=5, time_limit=60.0)  # budget far above the plans
    for s in sp:
        s["cfg"]["max_iterations"] = caps[int(s["world"][-3:])]
    return sp


def assert_same_trial(name: str, a: dict, b: dict, driver: str, ref_ks: list, ks: list) -> None:
    """Record b (driver ``driver``) is the process driver's record a: EXACT fields equal, FLOATS to 1e-9, the
    same violations; its accepted k sequence ks equals ref_ks to 1e-9 (None where no plan was certified)."""
    for k in EXACT:
        assert a[k] == b[k], (name, k)
    for k in FLOATS:
        assert b[k] == pytest.approx(a[k], rel=1e-9, abs=1e-12), (name, k)
    assert [(v["kind"], v["time"]) for v in a["violations"]] == [(v["kind"], v["time"]) for v in b["violations"]]
    assert (a["driver"], b["driver"]) == ("process", driver)
    assert len(ks) == len(ref_ks) == b["iterations"] and any(k is not None for k in ks)
    for x, y in zip(ref_ks, ks):
        assert (x is None) == (y is None) and (x is None or np.allclose(x, y, rtol=0, atol=1e-9)), name
