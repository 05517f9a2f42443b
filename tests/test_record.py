"""Trial recording (waitr_warp.trials.record): .rrd contents, the margin PNG, recorded values vs the planner's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import waitr_warp.trials.run as run_mod
from waitr_warp.reachability.reach import vol_geom_name
from waitr_warp.scenes.scenario import load_scenario
from waitr_warp.trials.record import CONTACT_NAMES, Recorder, _quat_rotate, record_trial
from waitr_warp.trials.run import TrialConfig

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "scenarios" / "default.toml"
N_ITER = 3


class _TowardGoal:
    """Stand-in high-level planner (where waitr_warp.planning.hlp is missing): a point 0.2 rad towards the goal."""

    def waypoint(self, q_now, q_goal):
        d = np.asarray(q_goal, float) - q_now
        n = np.linalg.norm(d)
        return q_goal if n <= 0.2 else q_now + 0.2 * d / n


class _CheckingRecorder(Recorder):
    """Also keeps the planner's own re-check values of the contact rows at the certified k."""

    def __init__(self, world, **kw):
        super().__init__(world, **kw)
        self.reference = []

    def plan(self, planner, res, t):
        super().plan(planner, res, t)
        if res.ok:
            v, _ = planner.recheck_con(res.k)
            rows = planner.all_con_rows
            keep = rows % 45 < len(CONTACT_NAMES)
            self.reference.append((rows[keep] // 45, rows[keep] % 45, v[keep]))


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    world = load_scenario(DEFAULT)
    out_dir = tmp_path_factory.mktemp("record")
    rrd, png = out_dir / "trial.rrd", out_dir / "trial.png"
    rec = _CheckingRecorder(world, every_n_steps=10)
    # a generous planning budget: the first iteration may include kernel compilation
    cfg = TrialConfig(max_iterations=N_ITER, V_M=0.001, time_limit=60.0)
    with pytest.MonkeyPatch.context() as mp:
        try:
            run_mod.make_hlp(cfg.hlp, world)
        except Exception:  # noqa: BLE001 - no high-level planner yet: a straight step to the goal
            mp.setattr(run_mod, "make_hlp", lambda kind, w: _TowardGoal())
        out = record_trial(world, cfg, rrd=rrd, png=png, recorder=rec)
    return world, rec, out, rrd, png


def test_recorded_margins_equal_the_certified_values(trial):
    _, rec, out, _, _ = trial
    assert len(rec.plans) == out["iterations"] == N_ITER
    certified = [p for p in rec.plans if p["ok"]]
    assert certified, [p["status"] + ": " + p["reason"] for p in rec.plans]
    assert len(certified) == len(rec.reference)
    for p, (t, c, v) in zip(certified, rec.reference):
        assert p["h"].shape == (p["n_t"], 3)
        np.testing.assert_array_equal(p["h"][t, c], v)
        assert np.all(p["h"] <= 0.0)  # WAITR certified every contact row
        assert np.all(np.isfinite(p["box_c"])) and np.all(p["box_h"] > 0.0)
    tm, hm = rec.margin_series()
    assert tm.size and np.all(np.diff(tm) >= 0.0) and np.all(hm <= 0.0)
    # schedule: the first plan begins at once, a plan planned while another is tracked t_p later
    assert rec.plans[0]["t_start"] == 0.0
    for a, b in zip(rec.plans, rec.plans[1:]):
        assert b["t_start"] == pytest.approx(b["t"] + (rec.t_plan if a["ok"] else 0.0))


def test_arm_stays_inside_the_recorded_reach_boxes(trial):
    """Measured capsule axes and tray corners lie in the recorded boxes of the executed interval."""
    _, rec, out, _, _ = trial
    if any(v["kind"] == "tracking_bound" for v in out["violations"]):
        pytest.skip("tracking left the controller's bound: the sets need not contain the arm")
    st = rec.measured()
    geoms = {g["name"]: g for g in rec.geoms}
    ball = rec._planner.m.vol_ball
    checked = 0
    for p, end in rec.windows():
        dt = p["t_f"] / p["n_t"]
        for s in np.flatnonzero((st["t"] >= p["t_start"]) & (st["t"] < end)):
            i = min(int((st["t"][s] - p["t_start"]) / dt), p["n_t"] - 1)
            for v, name in enumerate(rec.vol_names):
                g = geoms[vol_geom_name(name)]
                size = g["size"]
                if g["type"] == 3:  # capsule: the segment's ends
                    loc = [g["pos"] + _quat_rotate(g["quat"], [0.0, 0.0, e * size[1]]) for e in (-1, 1)]
                elif g["type"] == 2:
                    loc = [g["pos"]]
                else:  # box: its corners
                    loc = [
                        g["pos"] + _quat_rotate(g["quat"], np.array([a, b, c]) * size)
                        for a in (-1, 1)
                        for b in (-1, 1)
                        for c in (-1, 1)
                    ]
                xp, xq = st["xpos"][s, g["body"]], st["xquat"][s, g["body"]]
                pts = np.array([xp + _quat_rotate(xq, x) for x in loc])
                excess = np.abs(pts - p["box_c"][i, v]) - (p["box_h"][i, v] - ball[v])
                assert excess.max() <= 1e-9, (name, p["iteration"], i, excess.max())
                checked += 1
    assert checked > 100


def test_rrd_contents(trial):
    world, rec, _, rrd, _ = trial
    assert rrd.exists() and rrd.stat().st_size > 20_000
    chunk = pytest.importorskip("rerun.chunk")
    chunks = list(chunk.RrdReader(rrd).stream())
    paths = {c.entity_path for c in chunks}
    expected = {
        "/world/obstacles",
        "/world/plan/reach",
        "/world/bodies/object",
        "/world/bodies/object/object",
        "/world/bodies/bracelet_link/tray",
        "/world/static/base_capsule",
        "/measured/slip_mm",
        "/measured/tilt_deg",
        "/plan/status",
        "/robot/q/joint_1",
    }
    expected |= {f"/margins/{n}" for n in CONTACT_NAMES}
    expected |= {f"/world/bodies/{j.child}" for j in world.arm.robot.joints}
    assert expected <= paths, expected - paths

    def rows(path):
        return sum(c.num_rows for c in chunks if c.entity_path == path and not c.is_static)

    n_steps = len(rec.steps["t"])
    assert n_steps > 50
    assert rows("/measured/slip_mm") == n_steps == rows("/world/bodies/object")
    assert rows("/world/plan/reach") == sum(p["ok"] for p in rec.plans)
    assert rows("/plan/status") == len(rec.plans)
    tm, hm = rec.margin_series()
    got = []
    for c in chunks:
        if c.entity_path == "/margins/h_slip" and not c.is_static:
            rb = c.to_record_batch()
            got.append(np.asarray(rb.column("Scalars:scalars").flatten()))
    np.testing.assert_allclose(np.concatenate(got), hm[:, 1])


def test_margin_png(trial):
    _, rec, _, _, png = trial
    assert png.exists() and png.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    fig = rec.plot_margins(png.with_name("again.png"))
    assert 4 <= len(fig.axes) <= 5  # separation, slip, tip, measured (+ its twin axis)
    for ax in fig.axes[:3]:
        zero = [ln for ln in ax.get_lines() if np.allclose(ln.get_ydata(), 0.0) and ln.get_color() == "red"]
        assert zero, "no red zero boundary"
        steps = [ln for ln in ax.get_lines() if ln.get_drawstyle().startswith("steps")]
        assert len(steps) == sum(p["ok"] for p in rec.plans)


def test_windows_follow_the_schedule():
    """Executed windows: t_p when the next iteration certifies, the whole plan (braking) otherwise."""
    world = load_scenario(DEFAULT)
    rec = Recorder(world)
    t_p, t_f = rec.t_plan, rec.t_final
    for ok, t0 in ((True, 0.0), (True, 1.0), (False, 2.0), (True, 4.1)):
        rec.plans.append(
            {
                "ok": ok,
                "t_start": t0,
                "t_f": t_f,
                "n_t": 4,
                "h": -np.ones((4, 3)),
                "status": "certified" if ok else "infeasible",
                "reason": "",
                "t": t0,
                "iteration": 0,
                "plan_time": 0.1,
            }
        )
    ends = [e for _, e in rec.windows()]
    assert ends == [1.0, 1.0 + t_f, 4.1 + t_f] and t_p == 1.0
    t, h = rec.margin_series()
    assert t.size == 2 + 1 + 4 + 1 + 4 + 1 and h.shape == (t.size, 3)
