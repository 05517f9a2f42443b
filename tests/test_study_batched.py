"""The lockstep (batched) study driver gives the same trials as one world per trial."""

import json

from waitr_warp.trials import study as S


def _strip(r):
    return {
        k: v
        for k, v in r.items()
        if not k.endswith("_s")
        and k not in ("planning_time_s", "planning_times_s", "planning_breakdown_median_s", "simulator", "pid", "started_at")
    }


def test_batched_driver_matches_per_trial(tmp_path):
    methods = S.parse_methods("waitr+sl,armour+sl")
    a = S.make_specs(tmp_path / "single", methods, n_random=2, seed=5, max_iterations=2)
    b = S.make_specs(tmp_path / "batched", methods, n_random=2, seed=5, max_iterations=2)
    ra = S.run_study(a, workers=1)
    # the same MuJoCo C worlds, stepped in lockstep by the batched driver (LoopSim backend)
    rb = S.run_batched(b, "cpu", backend="mujoco")
    assert len(ra) == len(rb) == 4
    for x, y in zip(ra, rb):
        assert (x["world"], x["method"]) == (y["world"], y["method"])
        assert y["simulator"] == "mujoco"
        sx, sy = _strip(x), _strip(y)
        assert sx.keys() == sy.keys()
        for key in ("outcome", "iterations", "braking_iterations", "violations", "stop_reason", "protocol"):
            assert sx[key] == sy[key], key
        assert abs(x["max_slip_m"] - y["max_slip_m"]) < 1e-9
        assert abs(x["goal_distance_rad"] - y["goal_distance_rad"]) < 1e-9
    # every trial file exists once and is valid JSON
    files = sorted((tmp_path / "batched" / "trials").glob("*.json"))
    assert len(files) == 4 and all(json.loads(f.read_text())["outcome"] for f in files)
