"""MuJoCo contact physics of the object on the tray: rest, Coulomb slip onset, tipping, lift-off,
creep on a static tilted tray and on a rotating tray vs. real slides (the slip rule of
waitr_warp.sim.monitor), collisions and limit breaches, and the tracking controller."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from waitr_warp.model.objects import ObjectSpec
from waitr_warp.model.robot import ExtendedArm, load_robot
from waitr_warp.sim.configs import HOME_LEVEL, level_config, tray_tilt
from waitr_warp.sim.control import ComputedTorque
from waitr_warp.sim.monitor import GAP_THRESHOLD, SLIP_THRESHOLD, TILT_THRESHOLD, TrialMonitor
from waitr_warp.sim.rig import SlipRig
from waitr_warp.sim.rollout import run_tracking
from waitr_warp.sim.trajectory import Quintic
from waitr_warp.sim.world import SimWorld

G = 9.81


@pytest.fixture(scope="module")
def arm():
    return ExtendedArm(load_robot())


@pytest.fixture(scope="module")
def rig():
    return SlipRig()


def _hold(world, ctrl, seconds):
    mon = TrialMonitor()
    for _ in range(int(round(seconds / world.model.opt.timestep))):
        world.step(ctrl.gravity(world.q))
        mon.update(world.report())
    return mon


# --- (a) at rest -------------------------------------------------------------------------------


@pytest.mark.parametrize("guess", [HOME_LEVEL, np.array([1.0, -0.5, 0.3, -1.5, 0.2, -1.0, 0.1])])
def test_object_stays_put_under_gravity_compensation(arm, guess):
    q0 = level_config(arm, guess)
    assert tray_tilt(arm, q0) < 1e-6
    world = SimWorld(arm, q0=q0)
    mon = _hold(world, ComputedTorque(arm), 1.0)
    print(
        f"\nrest 1 s at {np.round(q0, 3)}: slip {mon.max_slip * 1e3:.4f} mm, tilt {mon.max_tilt:.2e} rad, "
        f"gap {mon.max_gap * 1e3:.3f} mm, arm drift {np.abs(world.q - q0).max():.1e} rad"
    )
    assert mon.max_slip < 1e-3 and mon.max_tilt < 0.01
    assert np.abs(world.q - q0).max() < 1e-4
    assert not mon.failed


def test_tilted_tray_beyond_friction_angle_slides(arm):
    """Hold the tray tilted 0.7 rad (> atan(0.6) = 0.54): the object must slide off."""
    q0 = HOME_LEVEL.copy()
    q0[5] += 0.7
    assert tray_tilt(arm, q0) == pytest.approx(0.7, abs=1e-3)
    mon = _hold(SimWorld(arm, q0=q0), ComputedTorque(arm), 0.5)
    assert mon.max_slip > 0.02 and mon.first_event.kind == "slip"


# --- (b) slip onset on the rig ---------------------------------------------------------------


def _planar(ratio, mu, deg):
    th = np.radians(deg)
    return ratio * mu * G * np.array([np.cos(th), np.sin(th), 0.0])


@pytest.mark.parametrize("deg", [0.0, 45.0, 120.0, 200.0])
def test_slip_above_and_not_below_mu_g(rig, deg):
    above = rig.run(_planar(1.2, 0.6, deg), 0.5)
    below = rig.run(_planar(0.8, 0.6, deg), 0.5)
    print(f"\n{deg:5.1f} deg: slip at 1.2 mu g {above.max_slip * 1e3:.1f} mm, at 0.8 mu g {below.max_slip * 1e3:.3f} mm")
    assert above.max_slip > 0.05  # ideal Coulomb: 0.5 * 0.2 * mu g * 0.25 s^2 = 74 mm
    assert below.max_slip < 1e-3


def test_slip_onset_ratio_is_isotropic():
    """Bisection for the onset a / (mu g) (elliptic cone: 1 in every direction; pyramidal: 0.71 at 45 deg)."""
    rows = []
    for mu in (0.6, 0.36):
        rig = SlipRig(ObjectSpec(mu=mu))
        for deg in (0.0, 45.0, 120.0):
            rows.append((mu, deg, rig.onset_ratio(deg, 0.9, 1.1, iters=7)))
    print("\nslip onset a/(mu g): " + ", ".join(f"mu={mu} {deg:g} deg: {r:.4f}" for mu, deg, r in rows))
    for mu, deg, r in rows:
        assert abs(r - 1.0) < 0.01, (mu, deg, r)


def test_cylinder_slip_onset():
    rig = SlipRig(ObjectSpec(shape="cylinder", size=(0.08, 0.08, 0.04), inertia=None, com_height=0.02))
    r0, r45 = rig.onset_ratio(0.0, 0.9, 1.1, iters=6), rig.onset_ratio(45.0, 0.9, 1.1, iters=6)
    print(f"\ncylinder onset a/(mu g): 0 deg {r0:.4f}, 45 deg {r45:.4f}")
    assert abs(r0 - 1) < 0.01 and abs(r45 - 1) < 0.01


def test_creep_below_threshold_is_small(rig):
    """2 s at 0.99 mu g: soft-contact creep stays far below SLIP_THRESHOLD and is not a slip."""
    res = rig.run(_planar(0.99, 0.6, 30.0), 2.0)
    assert res.max_slip < 0.1 * SLIP_THRESHOLD
    assert not _monitor(res).failed


# --- static tilt: creep vs. slides (the slip rule) ------------------------------------------------


def _monitor(res):
    mon = TrialMonitor()
    for r in res.reports():
        mon.update(r)
    return mon


def _bump(peak_deg, T, base_deg=20.0):
    """Tilt [rad] at t: base, raised to peak and back as base + (peak - base) sin^2(pi t / T) for t < T."""
    return lambda t: np.radians(base_deg + (peak_deg - base_deg) * np.sin(np.pi * min(t, T) / T) ** 2)


def test_static_tilt_120s_no_slip_mujoco_c(rig):
    """A tray held at 20 deg (below atan 0.6 = 31 deg) for 120 s: no slip event. With noslip (the
    MJCF default) the object drifts ~1e-4 mm; without it MuJoCo's soft friction creeps ~0.09 mm per
    10 s (~1 mm in 120 s, half the old 2 mm distance-from-start threshold): the slip rule tolerates
    that too."""
    on = rig.hold_tilted(np.radians(20.0), 120.0, every=10)
    off = rig.hold_tilted(np.radians(20.0), 120.0, every=10, noslip_iterations=0)
    m_on, m_off = _monitor(on), _monitor(off)
    print(
        f"\n20 deg 120 s, MuJoCo C: drift {on.slip[-1] * 1e3:.5f} mm with noslip, {off.slip[-1] * 1e3:.3f} mm "
        f"without; slide {m_on.max_slip * 1e3:.4f} / {m_off.max_slip * 1e3:.4f} mm"
    )
    assert on.slip.max() < 5e-6 and not m_on.failed and m_on.max_slip < 1e-6
    assert 0.5e-3 < off.slip[-1] < 2e-3  # the creep noslip removes (~0.09 mm / 10 s)
    assert not m_off.failed and m_off.max_slip < 1e-6


def test_static_tilt_arm_world_120s_no_slip(arm):
    """The arm world (world_mjcf, noslip on) holding its tray at 20 deg for 120 s: no slip event."""
    q0 = HOME_LEVEL.copy()
    q0[5] += np.radians(20.0)
    assert tray_tilt(arm, q0) == pytest.approx(np.radians(20.0), abs=1e-3)
    world, ctrl, z = SimWorld(arm, q0=q0), ComputedTorque(arm), np.zeros(7)
    assert world.model.opt.noslip_iterations > 0
    mon = TrialMonitor()
    for k in range(120_000):
        world.step(ctrl(world.q, world.qd, q0, z, z))
        if k % 10 == 9:
            mon.update(world.report())
    print(f"\narm world 20 deg 120 s: drift {mon.max_drift * 1e3:.5f} mm, slide {mon.max_slip * 1e3:.5f} mm")
    assert mon.max_drift < 2e-5 and not mon.failed


@pytest.mark.parametrize("noslip", [None, 0])
def test_half_mm_slide_caught_creep_not(rig, noslip):
    """Tilt raised from 20 to 33 deg (> the 31 deg friction angle) and back within 170 ms: the object
    slides ~0.5 mm and the slip event fires; the same 1 s held at 20 deg (creep only) does not."""
    slide = rig.hold_tilted(_bump(33.0, 0.17), 1.0, noslip_iterations=noslip)
    creep = rig.hold_tilted(np.radians(20.0), 1.0, noslip_iterations=noslip)
    ms, mc = _monitor(slide), _monitor(creep)
    print(
        f"\nnoslip {noslip}: bump slide {slide.slip.max() * 1e3:.3f} mm (measure {ms.max_slip * 1e3:.3f} mm), "
        f"20 deg creep {creep.slip.max() * 1e3:.5f} mm (measure {mc.max_slip * 1e3:.5f} mm)"
    )
    assert 0.4e-3 < slide.slip.max() < 0.7e-3
    assert ms.first_event.kind == "slip" and ms.max_slip > SLIP_THRESHOLD
    assert not mc.failed and mc.max_slip < 1e-6


# --- tipping and lift-off ----------------------------------------------------------------------


def test_tall_box_tips_about_an_edge():
    """Tipping (not sliding) at a/g = (w/2)/h_com = 1/3 along x; along the diagonal sqrt(2)/3."""
    tall = ObjectSpec(size=(0.04, 0.04, 0.12), inertia=None, com_height=0.06, mu=0.8)
    rig = SlipRig(tall)
    tip = (0.02 / 0.06) * G
    tips = rig.run([1.15 * tip, 0, 0], 0.5)
    stays = rig.run([0.8 * tip, 0, 0], 0.5)
    diag = rig.run(1.15 * tip * np.array([np.sqrt(0.5), np.sqrt(0.5), 0]), 0.5)  # < sqrt(2)/3 g: no tip
    print(f"\ntip: 1.15x {tips.tilt.max():.3f} rad, 0.8x {stays.tilt.max():.4f} rad, diagonal {diag.tilt.max():.4f} rad")
    assert tips.tilt.max() > 1.0
    assert stays.tilt.max() < 0.3 * TILT_THRESHOLD and diag.tilt.max() < 0.5 * TILT_THRESHOLD
    assert stays.max_slip < 1e-3


def test_lift_off_when_tray_falls_faster_than_g(rig):
    falls = rig.run([0, 0, -1.2 * G], 0.2)
    holds = rig.run([0, 0, -0.7 * G], 0.2)
    assert falls.gap.max() > 10 * GAP_THRESHOLD
    assert holds.gap.max() < 0.0  # still pressed into the soft contact


# --- arm world: creep on a rotating tray, collisions, breaches, controller ---------------------


def test_rotating_tray_creep_is_small(arm):
    """A 0.5 rad joint-1 swing in 1 s (centripetal 0.6 m/s^2): MuJoCo's missing J'qd term makes the
    object creep outward at a_c / b; solreffriction = 2 ms keeps it < 0.3 mm (20 ms gave 2.2 mm)."""
    world = SimWorld(arm, q0=HOME_LEVEL)
    ref = Quintic(HOME_LEVEL, HOME_LEVEL + [0.5, 0, 0, 0, 0, 0, 0], 1.0)
    mon = run_tracking(world, ComputedTorque(arm), ref, 1.2)
    print(f"\njoint-1 swing creep {mon.max_drift * 1e3:.3f} mm (slide measure {mon.max_slip * 1e3:.4f} mm)")
    assert mon.max_drift < 3e-4 and not mon.failed


def test_fast_rotation_creep_is_not_a_slip(arm):
    """Joints 1, 2, 4 swung together near their velocity limits (1.34 rad/s peak, 1.4 s): the
    rotating-tray creep (noslip does not remove it) moves the object ~0.47 mm at <= ~0.85 mm/s,
    which the slip rule (CREEP_SPEED 2 mm/s) must not flag."""
    world = SimWorld(arm, q0=HOME_LEVEL)
    ref = Quintic(HOME_LEVEL, HOME_LEVEL + [1.0, 0.5, 0, 0.8, 0, 0, 0], 1.4)
    mon = run_tracking(world, ComputedTorque(arm), ref, 1.7)
    print(f"\nfast swing creep {mon.max_drift * 1e3:.3f} mm (slide measure {mon.max_slip * 1e3:.4f} mm)")
    assert 0.2e-3 < mon.max_drift < 1e-3  # the creep is there ...
    assert mon.max_slip < 0.2 * SLIP_THRESHOLD and not mon.failed  # ... and is not a slip


def test_computed_torque_tracks(arm):
    for form in ("rnea", "passivity"):
        world = SimWorld(arm, q0=HOME_LEVEL)
        ref = Quintic(HOME_LEVEL, HOME_LEVEL + [0.4, 0.3, 0, 0.3, 0, 0.2, 0.3], 1.5)
        ctrl = ComputedTorque(arm, form=form, kd=40.0 if form == "rnea" else 100.0)
        err = []
        run_tracking(world, ctrl, ref, 1.8, on_step=lambda w, r: err.append(np.abs(r.q - ref(r.time)[0]).max()))
        print(f"\n{form}: max tracking error {max(err):.2e} rad")
        assert max(err) < 2e-3 and err[-1] < 1e-4


def test_collision_detected_with_names(arm):
    # a box in the path of the tray during a joint-1 swing
    from waitr_warp.model.mjcf import contact_pose

    q1 = HOME_LEVEL + [0.5, 0, 0, 0, 0, 0, 0]
    box_c = contact_pose(arm, q1)[:3, 3] + [0.0, 0.0, -0.021]  # top 1 mm above the tray bottom
    world = SimWorld(arm, [(box_c, (0.08, 0.08, 0.04))], q0=HOME_LEVEL)
    mon = run_tracking(world, ComputedTorque(arm), Quintic(HOME_LEVEL, q1, 1.0), 1.0)
    assert mon.first_event.kind == "collision"
    assert ("tray", "obstacle_0") in mon.collisions and mon.max_penetration > 0
    # far away: no collision
    clear = SimWorld(arm, [((-0.6, 0.6, 0.1), (0.1, 0.1, 0.1))], q0=HOME_LEVEL)
    mon = run_tracking(clear, ComputedTorque(arm), Quintic(HOME_LEVEL, q1, 1.0), 0.5)
    assert "collision" not in mon.events


def test_object_obstacle_contact_reported(arm):
    from waitr_warp.model.mjcf import contact_pose

    Tc = contact_pose(arm, HOME_LEVEL)
    top = Tc[:3, 3] + [0, 0, 0.058 + 0.02 - 0.002]  # box overlapping the object's top by 2 mm
    world = SimWorld(arm, [(top, (0.02, 0.02, 0.04))], q0=HOME_LEVEL)
    world.step(ComputedTorque(arm).gravity(world.q))
    r = world.report()
    assert any(o == "obstacle_0" for o, _ in r.object_contacts)
    assert not r.arm_contacts


def test_limit_breaches_classified(arm):
    q0 = HOME_LEVEL.copy()
    q0[1] = 2.5  # beyond joint 2's 2.41
    world = SimWorld(arm, q0=q0)
    world.reset(q0, qd0=np.array([0, 0, 0, 0, 0, 0, 1.5]))  # joint 7 above 1.2218 rad/s
    world.step(np.full(7, 60.0))  # above every torque limit
    mon = TrialMonitor()
    mon.update(world.report())
    assert {"joint_limit", "velocity_limit", "torque_limit"} <= set(mon.events)
    kinds = {(b.joint, b.kind) for b in world.report().breaches}
    assert (1, "position") in kinds and (6, "velocity") in kinds and (0, "torque") in kinds


def test_monitor_thresholds_and_summary():
    from waitr_warp.sim.world import StepReport

    mon = TrialMonitor()
    x = lambda d: np.array([d, 0.0, 0.0])  # noqa: E731  object position in the contact frame [m]
    mon.update(StepReport(0.0, x(0.0), 0.0, 0.0, -1e-4))
    mon.update(StepReport(0.1, x(0.5 * SLIP_THRESHOLD), 0.5 * SLIP_THRESHOLD, 0.5 * TILT_THRESHOLD, -1e-4))
    assert not mon.failed  # 0.125 mm in 0.1 s, 0.2 mm tolerated as creep: slide 0 (the anchor caught up)
    assert mon.max_slip == pytest.approx(0.0, abs=1e-12)
    mon.new_plan(0.1)
    mon.update(StepReport(0.11, x(0.5 * SLIP_THRESHOLD + 3 * SLIP_THRESHOLD), 4 * SLIP_THRESHOLD, 0.0, -1e-4))
    slide = 3 * SLIP_THRESHOLD - 0.01 * mon.creep_speed
    assert mon.max_slip == pytest.approx(slide) and mon.events["slip"].time == 0.11
    mon.update(
        StepReport(
            0.3,
            x(0.5 * SLIP_THRESHOLD + 3 * SLIP_THRESHOLD),
            4 * SLIP_THRESHOLD,
            2 * TILT_THRESHOLD,
            2 * GAP_THRESHOLD,
            arm_contacts=[("tray", "obstacle_3", 1e-3)],
        )
    )
    s = mon.summary()
    assert s["first_event"] == "slip" and set(s["events"]) == {"slip", "tip", "lift_off", "collision"}
    assert s["collisions"] == ["tray - obstacle_3"] and s["max_slip_m"] == pytest.approx(slide)
    assert s["max_drift_m"] == 4 * SLIP_THRESHOLD and s["total_slip_m"] == pytest.approx(slide)
    assert s["plan_max_slip_m"] == pytest.approx([0.0, slide]) and mon.plan_starts == [0.0, 0.1]
    assert mon.slip == pytest.approx(slide - 0.19 * mon.creep_speed)  # the anchor follows at creep_speed


# --- demo --------------------------------------------------------------------------------------


def test_demo_runs_clean(capsys):
    from waitr_warp.demo import run_demo

    out = run_demo(seconds=1.5)
    text = capsys.readouterr().out
    assert "max slip" in text
    assert out["max_slip_mm"] < 1.0 and not out["events"] and out["collisions"] == []
    assert out["sim_s"] == pytest.approx(2.0, abs=2e-3)


def test_demo_with_scenario(monkeypatch, tmp_path, arm):
    """The scenario path uses waitr_warp.scenes.scenario.load_scenario (stubbed here)."""
    from waitr_warp.demo import run_demo

    sc = types.SimpleNamespace(
        arm=arm,
        obstacles=[types.SimpleNamespace(center=np.array([-0.6, 0.5, 0.2]), size=np.array([0.1, 0.1, 0.1]))],
        q_start=HOME_LEVEL.copy(),
        q_goal=HOME_LEVEL + [1.0, 0, 0, 0, 0, 0, 0],
    )
    stub = types.ModuleType("waitr_warp.scenes.scenario")
    stub.load_scenario = lambda path: sc
    monkeypatch.setitem(sys.modules, "waitr_warp.scenes.scenario", stub)
    out = run_demo(scenario=tmp_path / "x.toml", seconds=1.0, quiet=True)
    assert out["collisions"] == [] and out["max_slip_mm"] < 1.0
