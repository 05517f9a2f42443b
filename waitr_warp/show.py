"""``waitr show``: a printed summary of a world and a picture of it at start and goal.

Pictures by file suffix:
  * ``.png``: MuJoCo's offscreen renderer on the world MJCF (:func:`waitr_warp.model.mjcf.world_mjcf`),
    start and goal side by side. Headless rendering needs an OpenGL backend: ``MUJOCO_GL=egl`` is
    used when MUJOCO_GL is unset (osmesa is not installed here); if rendering fails the PNG is
    drawn with matplotlib instead and the summary says so.
  * ``.rrd``: a rerun recording (boxes and capsules, timeline ``pose``: 0 = start, 1 = goal).
  * any other suffix matplotlib can write (``.svg``, ``.pdf``, ...): a matplotlib 3-D drawing.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numpy as np

from waitr_warp.scenes import geometry
from waitr_warp.scenes.scenario import World, load_scenario

# --------------------------------------------------------------------------------------------------
# Summary


def _vec(v, fmt="{:.4g}") -> str:
    return "(" + ", ".join(fmt.format(float(x)) for x in np.atleast_1d(v)) + ")"


def summary_tables(w: World):
    """Rich tables describing the world: overview, start/goal, obstacles (returned as a list)."""
    from rich.markup import escape
    from rich.table import Table

    arm = w.arm
    o, tray, u, p, c = arm.obj, arm.tray, w.uncertainty, w.planner, w.controller

    rows = [
        ("robot", f"{arm.robot.name}, {arm.n_q} joints ({arm.robot.source})"),
        ("tray", f"plate {_vec(tray.size)} m, {tray.mass:.4g} kg"),
        ("object", f"{o.shape} {_vec(o.size)} m, {o.mass:.4g} kg, COM {o.com_height:.4g} m above contact"),
        ("contact", f"mu = {o.mu:.3g}, contact radius r = {o.contact_radius:.4g} m"),
        (
            "uncertainty",
            f"links: mass +-{u.link_mass_percent}%, inertia +-{u.link_inertia_percent}%, "
            f"COM +-{u.link_com_abs} m; object: mass +-{u.object_mass_percent}%, "
            f"inertia +-{u.object_inertia_percent}%, COM +-{u.object_com_abs} m",
        ),
        (
            "planner",
            f"t_p = {p.t_plan} s, t_f = {p.t_final} s, {p.n_intervals} intervals, "
            f"k_range = {_vec(p.k_range, '{:.4f}')} rad, {p.hlp}, "
            f"max {p.max_iterations if p.max_iterations is not None else 'protocol (per HLP)'} iterations, "
            f"goal tolerance {p.goal_tolerance} rad",
        ),
        (
            "controller",
            f"alpha = {c.alpha}, V_M = {c.V_M}, K_r = {c.K_r}, sigma_m = {c.sigma_m} "
            f"-> eps_p = {c.eps_p:.4f} rad, eps_v = {c.eps_v:.4f} rad/s",
        ),
        ("seed", str(w.seed)),
    ]
    info = Table(title=escape(f"world {w.name!r}  ({w.source})"), show_header=False)
    info.add_column("item", style="bold")
    info.add_column("value")
    for k, v in rows:
        info.add_row(k, escape(v))

    names = geometry.body_names(arm)
    pose = Table(title="start and goal")
    for col in ("", "q [rad]", "tilt [deg]", "f_z [N]", "slip / tip use", "min clearance [m]"):
        pose.add_column(escape(col))
    dists = {}
    for label, q in (("start", w.q_start), ("goal", w.q_goal)):
        wr = geometry.static_wrench(arm, q)
        f, n = wr[:3], wr[3:]
        slip_use = math.hypot(f[0], f[1]) / (o.mu * f[2]) if f[2] > 0 else math.inf
        tip_use = math.hypot(n[0], n[1]) / (o.contact_radius * f[2]) if f[2] > 0 else math.inf
        if w.obstacles:
            d = geometry.arm_obstacle_distances(arm, q, w.obstacles)
            dists[label] = d
            b, i = np.unravel_index(int(np.argmin(d)), d.shape)
            clear = f"{d[b, i]:.3f} ({names[b]} - obstacle {i})"
        else:
            clear = "no obstacles"
        pose.add_row(
            label,
            _vec(q, "{:.3f}"),
            f"{math.degrees(geometry.contact_normal_tilt(arm, q)):.2f}",
            f"{f[2]:.3f}",
            f"{slip_use:.2f} / {tip_use:.2f} (< 1 rests)",
            escape(clear),
        )

    obs = Table(title=f"{len(w.obstacles)} obstacles (clearance: exact distance to the nearest body)")
    for col in ("#", "center [m]", "size [m]", "clearance at start [m]", "clearance at goal [m]"):
        obs.add_column(escape(col), justify="right" if col == "#" else "left")
    for i, ob in enumerate(w.obstacles):
        cells = []
        for label in ("start", "goal"):
            col = dists[label][:, i]
            b = int(np.argmin(col))
            cells.append(f"{col[b]:.3f} ({names[b]})")
        obs.add_row(str(i), _vec(ob.center, "{:.3f}"), _vec(ob.size, "{:.3f}"), *map(escape, cells))
    return [info, pose, obs]


# --------------------------------------------------------------------------------------------------
# Pictures


def _render_pair(arm, obstacles, qs, object_mode, lookat, distance, width, height) -> np.ndarray:
    """(height, 2 width, 3) uint8: the world MJCF at the two configurations ``qs`` side by side, MuJoCo
    offscreen (camera at ``lookat`` [m], ``distance`` [m], azimuth 200 deg, elevation -20 deg)."""
    if "mujoco" not in sys.modules:
        os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from waitr_warp.model.mjcf import world_mjcf

    model = mujoco.MjModel.from_xml_string(world_mjcf(arm, obstacles, qs[0], object_mode=object_mode))
    data = mujoco.MjData(model)
    cam = mujoco.MjvCamera()
    cam.lookat[:], cam.distance, cam.azimuth, cam.elevation = lookat, distance, 200.0, -20.0
    images = []
    renderer = mujoco.Renderer(model, height, width)
    try:
        for q in qs:
            data.qpos[: arm.n_q] = q
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam)
            images.append(renderer.render().copy())
    finally:
        renderer.close()
    return np.concatenate(images, axis=1)


def render_mujoco(w: World, width: int = 640, height: int = 480) -> np.ndarray:
    """(height, 2 width, 3) uint8 image: the world at start (left) and goal (right), MuJoCo offscreen."""
    obstacles = [(o.center, o.size) for o in w.obstacles]
    return _render_pair(w.arm, obstacles, (w.q_start, w.q_goal), "welded", (0.3, 0.0, 0.35), 1.7, width, height)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _set_axes(ax, lim, title: str) -> None:
    """Axis limits ((x0, x1), (y0, y1), (z0, z1)) [m] at true aspect, labels and title of a 3-D subplot."""
    for axis, (lo, hi) in zip("xyz", lim):
        getattr(ax, f"set_{axis}lim")(lo, hi)
        getattr(ax, f"set_{axis}label")(f"{axis} [m]")
    ax.set_box_aspect(tuple(hi - lo for lo, hi in lim))
    ax.set_title(title)


def _rerun_obstacles(rec, rr, centers, sizes) -> None:
    """Log the obstacle boxes (centres, full sizes [m]) to a rerun recording, once (static)."""
    if len(centers):
        half = [0.5 * np.asarray(s) for s in sizes]
        rec.log("world/obstacles", rr.Boxes3D(centers=list(centers), half_sizes=half, colors=[200, 50, 50]), static=True)


def _write_picture(out: Path, renderer: str, rerun, mujoco, matplotlib) -> str:
    """Dispatch on the suffix of ``out`` (.rrd: ``rerun(out)``; .png: ``mujoco()``'s image, matplotlib when
    it fails and ``renderer`` is "auto"; else ``matplotlib(out)``); returns how it was made."""
    out.parent.mkdir(parents=True, exist_ok=True)
    suffix = out.suffix.lower()
    if suffix == ".rrd":
        rerun(out)
        return "rerun"
    if suffix == ".png" and renderer in ("auto", "mujoco"):
        try:
            _pyplot().imsave(out, mujoco())
            return "mujoco"
        except Exception as e:  # no OpenGL backend: fall back to matplotlib
            if renderer == "mujoco":
                raise
            print(f"note: MuJoCo rendering failed ({type(e).__name__}: {e}); drawing with matplotlib", file=sys.stderr)
    matplotlib(out)
    return "matplotlib"


def _box_faces(R, p, half):
    corners = p + (geometry.UNIT_CORNERS * half) @ np.asarray(R).T
    idx = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]]
    return [[corners[i] for i in f] for f in idx]


def draw_matplotlib(w: World, path: Path) -> None:
    """Matplotlib 3-D drawing (capsule axes as thick lines, boxes as faces), start and goal."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    plt = _pyplot()
    fig = plt.figure(figsize=(12, 6))
    arm = w.arm
    for k, (label, q) in enumerate((("start", w.q_start), ("goal", w.q_goal))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        a, b, r = geometry.capsule_points(arm, q)
        bc = arm.robot.base_capsule
        for s, e, rad in [(bc.a, bc.b, bc.radius)] + list(zip(a, b, r)):
            ax.plot(*np.stack([s, e]).T, color="0.45", lw=rad * 300, solid_capstyle="round", alpha=0.8)
        for box, col in ((geometry.tray_box(arm, q), "tab:blue"), (geometry.object_box(arm, q), "tab:orange")):
            ax.add_collection3d(Poly3DCollection(_box_faces(*box), facecolor=col, edgecolor="k", alpha=0.8))
        for o in w.obstacles:
            faces = _box_faces(np.eye(3), o.center, 0.5 * o.size)
            ax.add_collection3d(Poly3DCollection(faces, facecolor="tab:red", edgecolor="darkred", alpha=0.6))
        tilt = math.degrees(geometry.contact_normal_tilt(arm, q))
        _set_axes(ax, ((-0.9, 0.9), (-0.9, 0.9), (0.0, 1.2)), f"{w.name}: {label} (tray tilt {tilt:.1f} deg)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def record_rerun(w: World, path: Path) -> None:
    """Write a rerun .rrd recording: obstacles, base, link capsules, tray and object at start/goal."""
    import rerun as rr

    rec = rr.RecordingStream("waitr_show")
    rec.save(str(path))
    _rerun_obstacles(rec, rr, [o.center for o in w.obstacles], [o.size for o in w.obstacles])
    bc = w.arm.robot.base_capsule
    rec.log("world/base", rr.LineStrips3D([np.stack([bc.a, bc.b])], radii=[bc.radius]), static=True)
    for t, q in enumerate((w.q_start, w.q_goal)):
        rec.set_time("pose", sequence=t)
        a, b, r = geometry.capsule_points(w.arm, q)
        rec.log("world/links", rr.LineStrips3D([np.stack(s) for s in zip(a, b)], radii=r, colors=[150, 150, 170]))
        for name, (R, p, half), col in (
            ("tray", geometry.tray_box(w.arm, q), [60, 110, 200]),
            ("object", geometry.object_box(w.arm, q), [240, 150, 40]),
        ):
            quat = _quat_xyzw(R)
            rec.log(
                f"world/{name}",
                rr.Boxes3D(
                    centers=[p], half_sizes=[half], quaternions=[rr.Quaternion(xyzw=quat)], colors=[col], fill_mode="solid"
                ),
            )
    rec.flush()


def _quat_xyzw(R) -> np.ndarray:
    """Rotation matrix -> unit quaternion (x, y, z, w)."""
    import pinocchio as pin

    return np.asarray(pin.Quaternion(np.asarray(R, float)).coeffs())


def write_picture(w: World, out: Path, renderer: str = "auto") -> str:
    """Write the picture; returns how it was made ("mujoco", "matplotlib", "rerun")."""
    return _write_picture(
        Path(out), renderer, lambda p: record_rerun(w, p), lambda: render_mujoco(w), lambda p: draw_matplotlib(w, p)
    )


def show_world(path, out=None, renderer: str = "auto", console=None) -> Path:
    """Print a summary of the world in ``path`` and write a picture of it.

    Args:
        path: TOML scenario or CSV world, or a Fetch (ARMTD) scene (:func:`show_fetch_scene`).
        out: picture path (.png, .rrd, or a matplotlib format); default ``<scenario>.png`` next to it.
        renderer: "auto" (MuJoCo for PNG, matplotlib fallback), "mujoco" or "matplotlib".
    Returns:
        the path written.
    """
    from rich.console import Console

    from waitr_warp.armtd.scene import is_armtd_scene

    if is_armtd_scene(path):  # a Fetch (ARMTD) scene: its own summary and drawing
        return show_fetch_scene(path, out, renderer, console)
    console = console or Console(width=160)
    w = load_scenario(path)
    for t in summary_tables(w):
        console.print(t)
    out = Path(out) if out is not None else Path(path).with_suffix(".png")
    how = write_picture(w, out, renderer)
    console.print(f"wrote {out} (picture: {how})", soft_wrap=True, markup=False)
    return out


# --------------------------------------------------------------------------------------------------
# Fetch (ARMTD) scenes: the same summary and pictures, of ARMTD's link volumes


def _fetch_parts(scene):
    """(arm, volumes, pairs) of a Fetch scene (its link radius, else the default 0.146 m)."""
    from waitr_warp.armtd.model import fetch_arm, load_volumes

    arm = scene.arm() or fetch_arm()
    vols, pairs = load_volumes(arm)
    return arm, vols, pairs


def fetch_segments(arm, vols, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World end points a, b (n_v, 3) [m] and radii (n_v,) [m] of ARMTD's link cylinders at q."""
    from waitr_warp.scenes.geometry_batch import batch_link_frames

    Rf, pf = batch_link_frames(arm, np.asarray(q, float)[None])
    a = np.array([pf[0, v.frame] + Rf[0, v.frame] @ v.a for v in vols])
    b = np.array([pf[0, v.frame] + Rf[0, v.frame] @ v.b for v in vols])
    return a, b, np.array([v.radius for v in vols])


def fetch_summary_tables(scene, arm, vols, pairs):
    """Rich tables of a Fetch scene: overview, start/goal (clear for ARMTD's volumes and for the RRT), obstacles."""
    from rich.markup import escape
    from rich.table import Table

    from waitr_warp.armtd.geometry import config_checks
    from waitr_warp.armtd.rrt import RrtOptions

    margin = RrtOptions().margin
    info = Table(title=escape(f"Fetch (ARMTD) scene {scene.name!r}  ({scene.source})"), show_header=False)
    info.add_column("item", style="bold")
    info.add_column("value")
    for k, v in (
        ("robot", f"{arm.robot.name}, {arm.n_q} joints ({arm.robot.source})"),
        ("link cylinders", f"{len(vols)} of radius {vols[0].radius:g} m"),
        ("planners", "ARMTD only: waitr run SCENE --planner armtd --hlp sl|rrt, study --methods armtd+sl,armtd+rrt"),
        ("obstacles", str(len(scene.obstacles))),
    ):
        info.add_row(k, escape(v))
    pose = Table(title="start and goal")
    for col in ("", "q [rad]", "collision / self-intersection", f"clear by the RRT's {margin:g} m"):
        pose.add_column(escape(col))
    for label, q in (("start", scene.start), ("goal", scene.goal)):
        hit, selfx = config_checks(arm, vols, pairs, q[None], scene.obstacles)
        hit_m, selfx_m = config_checks(arm, vols, pairs, q[None], scene.obstacles, margin, octagon=True)
        pose.add_row(
            label,
            _vec(q, "{:.3f}"),
            f"{'yes' if hit[0] else 'no'} / {'yes' if selfx[0] else 'no'}",
            "no" if (hit_m[0] or selfx_m[0]) else "yes",
        )
    obs = Table(title=f"{len(scene.obstacles)} obstacles")
    for col in ("#", "center [m]", "size [m]"):
        obs.add_column(escape(col))
    for i, (c, sz) in enumerate(scene.obstacles):
        obs.add_row(str(i), _vec(c, "{:.3f}"), _vec(sz, "{:.3f}"))
    return [info, pose, obs]


def render_fetch_mujoco(scene, arm, width: int = 640, height: int = 480) -> np.ndarray:
    """(height, 2 width, 3) uint8: the Fetch scene at start (left) and goal (right), MuJoCo offscreen."""
    return _render_pair(arm, scene.obstacles, (scene.start, scene.goal), "none", (0.4, 0.0, 0.6), 3.6, width, height)


def draw_fetch_matplotlib(scene, arm, vols, path: Path) -> None:
    """Matplotlib 3-D drawing of a Fetch scene: link cylinders as thick lines, boxes as faces."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    plt = _pyplot()
    fig = plt.figure(figsize=(12, 6))
    for k, (label, q) in enumerate((("start", scene.start), ("goal", scene.goal))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        a, b, r = fetch_segments(arm, vols, q)
        for s, e, rad in zip(a, b, r):
            ax.plot(*np.stack([s, e]).T, color="0.45", lw=rad * 60, solid_capstyle="round", alpha=0.8)
        for c, sz in scene.obstacles:
            faces = _box_faces(np.eye(3), np.asarray(c), 0.5 * np.asarray(sz))
            ax.add_collection3d(Poly3DCollection(faces, facecolor="tab:red", edgecolor="darkred", alpha=0.5))
        _set_axes(ax, ((-0.5, 1.5), (-1.0, 1.0), (0.0, 1.8)), f"{scene.name}: {label} (Fetch, ARMTD link cylinders)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def record_fetch_rerun(scene, arm, vols, path: Path) -> None:
    """A rerun .rrd recording of a Fetch scene: obstacles and the link cylinders at start and goal."""
    import rerun as rr

    rec = rr.RecordingStream("waitr_show")
    rec.save(str(path))
    _rerun_obstacles(rec, rr, [c for c, _ in scene.obstacles], [s for _, s in scene.obstacles])
    for t, q in enumerate((scene.start, scene.goal)):
        rec.set_time("pose", sequence=t)
        a, b, r = fetch_segments(arm, vols, q)
        rec.log("world/links", rr.LineStrips3D([np.stack(s) for s in zip(a, b)], radii=r, colors=[150, 150, 170]))
    rec.flush()


def show_fetch_scene(path, out=None, renderer: str = "auto", console=None) -> Path:
    """:func:`show_world` for a Fetch (ARMTD) scene file."""
    from rich.console import Console

    from waitr_warp.armtd.scene import load_scene

    console = console or Console(width=160)
    scene = load_scene(path)
    arm, vols, pairs = _fetch_parts(scene)
    for t in fetch_summary_tables(scene, arm, vols, pairs):
        console.print(t)
    out = Path(out) if out is not None else Path(path).with_suffix(".png")
    how = _write_picture(
        out,
        renderer,
        lambda p: record_fetch_rerun(scene, arm, vols, p),
        lambda: render_fetch_mujoco(scene, arm),
        lambda p: draw_fetch_matplotlib(scene, arm, vols, p),
    )
    console.print(f"picture ({how}): {out}")
    return out
