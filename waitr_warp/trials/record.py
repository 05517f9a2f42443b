"""Recording of one closed-loop trial: a rerun ``.rrd`` and a constraint-margin plot (WAITR Fig. 1c-e).

:class:`Recorder` is handed to :func:`waitr_warp.trials.run.run_trial`, which calls

* ``recorder.step(sim)`` after every MuJoCo step: every ``every_n_steps``-th step keeps the time, the
  arm's joint positions, the world pose of every MuJoCo body and the object's pose relative to the
  tray (slip, tilt, gap from :meth:`SimWorld.report`);
* ``recorder.plan(planner, res, t)`` after every planning iteration: the status, the certified k and,
  for a certified plan, the contact constraints sliced at k on every interval (h_sep [N],
  h_slip [N^2], h_tip [N^2 m^2], each the sup over the interval's set: slice value + radius, exactly
  the rows the planner's re-check certified <= 0) and the interval-wise axis-aligned boxes around the
  planner's volumes at k (link capsules, tray, object, gripper) (centre c(k) from arena slot VOLC + v; half widths |G|
  row sums + the
  k-independent box + the capsule's ball radius).

Plan timing follows run_trial's schedule (Alg. 3): an iteration that starts while a certified plan is
being tracked plans from that plan's state at t_p, so its plan begins t_p after the time it was
planned at; after a failure (the previous plan brakes to rest) or at the start, it begins at once.
A certified plan is executed for its first t_p seconds when the next iteration certifies, and to
rest (all of [0, t_f]) otherwise.

:meth:`Recorder.save_rrd` writes the recording offline (no viewer; works headless) on the timeline
``sim_time``:

=================================  ===========================================================
``world/bodies/<body>``            Transform3D per recorded step (MuJoCo xpos/xquat)
``world/bodies/<body>/<geom>``     static shape in the body frame: Capsules3D / Boxes3D /
                                   Cylinders3D / Ellipsoids3D (links, gripper, tray, object)
``world/static/<geom>``            static world geoms (base capsule)
``world/obstacles``                static Boxes3D of the world's obstacles
``world/plan/reach``               Boxes3D: the current plan's reachable volume boxes, all
                                   intervals, logged at the plan's start time
``margins/h_sep|h_slip|h_tip``     Scalars: the executed windows of the certified plans (StepAfter)
``measured/slip_mm|tilt_deg|gap_mm``  Scalars from the physics
``robot/q/joint_<j>``              Scalars [rad]
``plan/status``                    TextLog per iteration; ``plan/certified``, ``plan/time_s`` Scalars
                                   (the plan's own compute, as the trial record's planning_times_s)
=================================  ===========================================================

:meth:`Recorder.plot_margins` draws the PNG (matplotlib, Agg; no display needed).
:func:`record_trial` runs a trial with a recorder and writes both.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from waitr_warp.kernels import layout as L
from waitr_warp.kernels import rows as ROWS
from waitr_warp.reachability.arena import eval_batch, read_arena

CONTACT_NAMES = ROWS.CONTACT_NAMES  # columns ROWS.CONTACT_ROWS of the constraint table
CONTACT_LABELS = (
    "separation  $h_{sep} = -f_z$ [N]",
    "slip  $h_{slip} = f_x^2 + f_y^2 - \\mu^2 f_z^2$ [N$^2$]",
    "tip  $h_{tip} = n_x^2 + n_y^2 - r^2 f_z^2$ [N$^2$ m$^2$]",
)
# MuJoCo geom types (mjtGeom)
_PLANE, _HFIELD, _SPHERE, _CAPSULE, _ELLIPSOID, _CYLINDER, _BOX, _MESH = range(8)


def _wxyz_to_xyzw(q) -> np.ndarray:
    q = np.asarray(q, float)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def _quat_rotate(q_wxyz, v) -> np.ndarray:
    """Rotate v (3,) by the unit quaternion (w, x, y, z)."""
    w, u = q_wxyz[0], np.asarray(q_wxyz[1:], float)
    v = np.asarray(v, float)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


class Recorder:
    """Collects a trial's states and plans inside run_trial's loop (cheap: numpy copies only).

    Args:
        world: the :class:`waitr_warp.scenes.scenario.World` of the trial (obstacles, t_p, t_f, names).
        every_n_steps: keep every n-th MuJoCo step (the first one included).
    Attributes:
        steps: dict of lists: ``t``, ``q`` (n_q,), ``xpos`` (n_body, 3), ``xquat`` (n_body, 4) (w, x, y, z),
            ``slip`` [m], ``tilt`` [rad], ``gap`` [m], ``rel`` (3,) object bottom centre in the contact frame.
        plans: one dict per planning iteration: ``iteration``, ``t`` (sim time when planned),
            ``t_start`` (when the plan begins), ``status``, ``reason``, ``ok``, ``k``, ``plan_time``,
            and for certified plans ``h`` (n_t, 3) contact constraint values, ``box_c``, ``box_h``
            (n_t, n_vol, 3) box centres / half widths [m]; ``n_t``, ``t_f``.
        vol_names: names of the volumes (links, then ``tray``, ``object``, ``gripper``).
    """

    def __init__(self, world, every_n_steps: int = 20):
        if every_n_steps < 1:
            raise ValueError(f"every_n_steps must be >= 1, got {every_n_steps}")
        self.world = world
        self.every = int(every_n_steps)
        self.t_plan = float(world.planner.t_plan)
        self.t_final = float(world.planner.t_final)
        self.steps = {k: [] for k in ("t", "q", "xpos", "xquat", "slip", "tilt", "gap", "rel")}
        self.plans: list[dict] = []
        self.vol_names: list[str] = []
        self.bodies: list[str] = []
        self.geoms: list[dict] = []
        self._n_step = 0
        self._tracking = False  # a certified plan is being tracked when the next iteration plans
        self._planner = None
        self._slicer = None

    # --- collection (inside the trial loop) ----------------------------------------------------
    def _init_model(self, sim):
        import mujoco

        m = sim.model
        self.bodies = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}" for b in range(m.nbody)]
        self.geoms = []
        for g in range(m.ngeom):
            self.geoms.append(
                {
                    "name": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom_{g}",
                    "type": int(m.geom_type[g]),
                    "size": m.geom_size[g].copy(),
                    "body": int(m.geom_bodyid[g]),
                    "pos": m.geom_pos[g].copy(),
                    "quat": m.geom_quat[g].copy(),
                    "rgba": m.geom_rgba[g].copy(),
                }
            )

    def step(self, sim) -> None:
        """After a MuJoCo step: keep every n-th state."""
        n = self._n_step
        self._n_step += 1
        if n % self.every:
            return
        if not self.geoms:
            self._init_model(sim)
        rep = sim.report()  # also brings xpos/xquat to the current qpos (mj_kinematics)
        s = self.steps
        s["t"].append(float(sim.time))
        s["q"].append(sim.q)
        s["xpos"].append(sim.data.xpos.copy())
        s["xquat"].append(sim.data.xquat.copy())
        s["slip"].append(rep.slip)
        s["tilt"].append(rep.tilt)
        s["gap"].append(rep.gap)
        s["rel"].append(np.asarray(rep.rel, float).copy())

    def _contact_slicer(self, planner):
        if self._planner is not planner:
            from waitr_warp.reachability.reach import ConstraintSlicer

            n_t = planner.d.n_t
            rows = (np.arange(n_t)[:, None] * L.NCON + np.array(ROWS.CONTACT_ROWS)[None, :]).ravel()
            self._slicer = ConstraintSlicer(planner.m, planner.d, rows.astype(np.int32))
            self._planner = planner
            self.vol_names = list(planner.m.vol_names)
        return self._slicer

    def plan(self, planner, res, t: float) -> None:
        """After a planning iteration at sim time ``t`` (before the arm moves on)."""
        d = planner.d
        n_t = d.n_t
        t_start = float(t) + (self.t_plan if self._tracking else 0.0)
        rec = {
            "iteration": len(self.plans) + 1,
            "t": float(t),
            "t_start": t_start,
            "status": res.status,
            "reason": res.reason,
            "ok": bool(res.ok),
            "k": None if res.k is None else np.array(res.k, float),
            "plan_time": float(res.times.get("compute", res.times.get("total", np.nan))),  # the plan's own compute
            "n_t": n_t,
            "t_f": float(planner.t_final),
        }
        if res.ok:
            k = np.asarray(res.k, float)
            v, _ = self._contact_slicer(planner)(k)
            rec["h"] = v.reshape(n_t, len(CONTACT_NAMES))
            H = read_arena(d.arena)
            t_idx = np.arange(n_t)
            X = np.broadcast_to(k, (n_t, k.size))
            n_vol = len(planner.m.vol_names)
            cen = np.empty((n_t, n_vol, 3))
            rad = np.empty((n_t, n_vol, 3))
            for vi in range(n_vol):
                cen[:, vi], rad[:, vi] = eval_batch(H, t_idx, L.VOLC + vi, X)
            G = d.vol_gen.numpy()  # (n_t, n_vol, 3, 3) columns = generators
            box = d.vol_box.numpy()  # (n_t, n_vol, 3)
            rec["box_c"] = cen
            rec["box_h"] = np.abs(G).sum(axis=-1) + box + rad + planner.m.vol_ball[None, :, None]
        self.plans.append(rec)
        self._tracking = bool(res.ok)

    # --- derived series ------------------------------------------------------------------------
    def windows(self) -> list[tuple[dict, float]]:
        """(certified plan, end of its executed window [s]) in time order."""
        out = []
        for i, p in enumerate(self.plans):
            if not p["ok"]:
                continue
            nxt = self.plans[i + 1] if i + 1 < len(self.plans) else None
            dur = self.t_plan if (nxt is not None and nxt["ok"]) else p["t_f"]
            out.append((p, p["t_start"] + dur))
        return out

    def margin_series(self) -> tuple[np.ndarray, np.ndarray]:
        """Executed planned contact constraints as a step series.

        Returns (t (N,), h (N, 3)): interval start times (each plan's executed intervals; the value
        holds until the next time) and the values; a NaN row closes each window.
        """
        ts, hs = [], []
        for p, end in self.windows():
            e = p["t_start"] + np.linspace(0.0, p["t_f"], p["n_t"] + 1)
            keep = e[:-1] < end - 1e-9
            ts.append(e[:-1][keep])
            hs.append(p["h"][keep])
            ts.append([min(e[1:][keep][-1], end)])
            hs.append(p["h"][keep][-1:])
        if not ts:
            return np.zeros(0), np.zeros((0, 3))
        return np.concatenate(ts), np.concatenate(hs)

    def measured(self) -> dict:
        """numpy arrays of the recorded steps."""
        return {k: np.asarray(v, float) for k, v in self.steps.items()}

    # --- outputs --------------------------------------------------------------------------------
    def save_rrd(self, path) -> Path:
        """Write the rerun recording (offline, no viewer) to ``path``; returns the path."""
        import rerun as rr

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        rec = rr.RecordingStream("waitr_trial")
        rec.save(str(path))
        rec.set_log_time_enabled(False)  # one timeline: simulation time
        TL = "sim_time"
        try:
            self._log_static(rec, rr)
            st = self.measured()
            if st["t"].size:
                tcol = rr.TimeColumn(TL, duration=st["t"])
                for b, name in enumerate(self.bodies):
                    if b == 0:
                        continue
                    rec.send_columns(
                        f"world/bodies/{name}",
                        indexes=[tcol],
                        columns=rr.Transform3D.columns(
                            translation=st["xpos"][:, b], quaternion=_wxyz_to_xyzw(st["xquat"][:, b])
                        ),
                    )
                for key, scale, label in (
                    ("slip", 1e3, "slip_mm"),
                    ("tilt", np.degrees(1.0), "tilt_deg"),
                    ("gap", 1e3, "gap_mm"),
                ):
                    rec.send_columns(f"measured/{label}", indexes=[tcol], columns=rr.Scalars.columns(scalars=st[key] * scale))
                for j in range(st["q"].shape[1]):
                    rec.send_columns(
                        f"robot/q/joint_{j + 1}", indexes=[tcol], columns=rr.Scalars.columns(scalars=st["q"][:, j])
                    )
            tm, hm = self.margin_series()
            if tm.size:
                for c, name in enumerate(CONTACT_NAMES):
                    rec.log(f"margins/{name}", rr.SeriesLines(interpolation_mode="StepAfter", names=name), static=True)
                    rec.send_columns(
                        f"margins/{name}",
                        indexes=[rr.TimeColumn(TL, duration=tm)],
                        columns=rr.Scalars.columns(scalars=hm[:, c]),
                    )
            for p in self.plans:
                rec.set_time(TL, duration=p["t"])
                msg = f"iteration {p['iteration']}: {p['status']}" + (f" ({p['reason']})" if p["reason"] else "")
                rec.log("plan/status", rr.TextLog(msg, level="INFO" if p["ok"] else "WARN"))
                rec.log("plan/certified", rr.Scalars(1.0 if p["ok"] else 0.0))
                rec.log("plan/time_s", rr.Scalars(p["plan_time"]))
                if p["ok"]:
                    rec.set_time(TL, duration=p["t_start"])
                    n_t, n_vol = p["box_c"].shape[:2]
                    labels = [f"{n} t{i}" for i in range(n_t) for n in self.vol_names[:n_vol]]
                    rec.log(
                        "world/plan/reach",
                        rr.Boxes3D(
                            centers=p["box_c"].reshape(-1, 3),
                            half_sizes=p["box_h"].reshape(-1, 3),
                            colors=[150, 80, 210, 40],
                            fill_mode="solid",
                            labels=labels,
                            show_labels=False,
                        ),
                    )
            rec.flush()
        finally:
            rec.disconnect()
        return path

    def _log_static(self, rec, rr):
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        obs = list(self.world.obstacles)
        if obs:
            rec.log(
                "world/obstacles",
                rr.Boxes3D(
                    centers=[o.center for o in obs],
                    half_sizes=[0.5 * o.size for o in obs],
                    colors=[200, 50, 50, 160],
                    fill_mode="solid",
                ),
                static=True,
            )
        for g in self.geoms:
            if g["name"].startswith("obstacle_") or g["type"] in (_PLANE, _HFIELD, _MESH):
                continue  # obstacles come from the world; the floor is left out
            parent = "world/static" if g["body"] == 0 else f"world/bodies/{self.bodies[g['body']]}"
            col = (np.clip(g["rgba"], 0, 1) * 255).astype(np.uint8)
            col[3] = max(col[3], 120)
            pos, quat, size = g["pos"], g["quat"], g["size"]
            q_xyzw = rr.Quaternion(xyzw=_wxyz_to_xyzw(quat))
            t = g["type"]
            if t == _CAPSULE:  # MuJoCo: centred, along local z, half length size[1]; rerun: from 0 to +z
                shape = rr.Capsules3D(
                    lengths=[2 * size[1]],
                    radii=[size[0]],
                    translations=[pos + _quat_rotate(quat, [0.0, 0.0, -size[1]])],
                    quaternions=[q_xyzw],
                    colors=[col],
                )
            elif t == _BOX:
                shape = rr.Boxes3D(half_sizes=[size], centers=[pos], quaternions=[q_xyzw], colors=[col], fill_mode="solid")
            elif t == _CYLINDER:
                shape = rr.Cylinders3D(
                    lengths=[2 * size[1]], radii=[size[0]], centers=[pos], quaternions=[q_xyzw], colors=[col], fill_mode="solid"
                )
            elif t == _SPHERE:
                shape = rr.Ellipsoids3D(radii=[size[0]], centers=[pos], colors=[col], fill_mode="solid")
            elif t == _ELLIPSOID:
                shape = rr.Ellipsoids3D(half_sizes=[size], centers=[pos], quaternions=[q_xyzw], colors=[col], fill_mode="solid")
            else:
                continue
            rec.log(f"{parent}/{g['name']}", shape, static=True)

    def plot_margins(self, path, title: str | None = None):
        """PNG like WAITR Fig. 1c-e: planned h_sep, h_slip, h_tip over time (the executed part of each
        certified plan, step curves, each plan in the legend, zero in red, failed iterations dotted)
        and the object's measured drift [mm] from its start point on the tray (creep included: the
        trial's max_drift_m; the slip event uses the creep-tolerant slide) and tilt [deg]. Returns
        the matplotlib Figure."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig = Figure(figsize=(9, 10), layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(4, 1, sharex=True)
        windows = list(self.windows())
        cmap = matplotlib_colors(len(windows))
        each = len(windows) <= 12  # a legend entry per plan; beyond that, the first and the last
        for i, (p, end) in enumerate(windows):
            e = p["t_start"] + np.linspace(0.0, p["t_f"], p["n_t"] + 1)
            keep = e[:-1] < end - 1e-9
            edges = np.append(e[:-1][keep], min(e[1:][keep][-1], end))
            named = each or i in (0, len(windows) - 1)
            label = f"plan {i + 1} (certified at {p['t_start']:.2f} s, executed part)" if named else None
            for c, ax in enumerate(axes[:3]):
                v = p["h"][keep, c]
                ax.step(edges, np.append(v, v[-1]), where="post", color=cmap[i], lw=1.4, label=label)
        for c, ax in enumerate(axes[:3]):
            ax.axhline(0.0, color="red", lw=1.2, label="constraint boundary (<= 0 holds)")
            ax.set_ylabel(CONTACT_LABELS[c].split("  ")[0] + "\n" + CONTACT_LABELS[c].split("  ")[1], fontsize=8)
            ax.grid(alpha=0.3)
        failed = [p for p in self.plans if not p["ok"]]
        for j, p in enumerate(failed):
            for ax in axes:
                ax.axvline(
                    p["t_start"],
                    color="0.4",
                    ls=":",
                    lw=1.0,
                    label="no plan certified (braking)" if j == 0 and ax is axes[0] else None,
                )
        st = self.measured()
        ax = axes[3]
        lines = []
        if st["t"].size:
            lines += ax.plot(
                st["t"], st["slip"] * 1e3, color="tab:blue", label="drift from the start point [mm] (creep included)"
            )
            tw = ax.twinx()
            lines += tw.plot(st["t"], np.degrees(st["tilt"]), color="tab:orange", label="tilt on the tray [deg]")
            tw.set_ylabel("measured tilt [deg]", color="tab:orange")
            ax.legend(lines, [ln.get_label() for ln in lines], loc="best", fontsize=8)
        ax.set_ylabel("measured drift [mm]", color="tab:blue")
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
        if axes[0].get_legend_handles_labels()[0]:
            axes[0].legend(loc="upper right", fontsize=7, ncol=2 if len(windows) > 6 else 1)
        n_ok = sum(p["ok"] for p in self.plans)
        fig.suptitle(
            (title or self.world.name) + f"\ncontact constraints of the {n_ok} certified plans of {len(self.plans)} iterations",
            fontsize=10,
        )
        fig.savefig(path, dpi=100)
        return fig


def matplotlib_colors(n: int) -> list:
    """``n`` distinct colours, none red (red is the constraint boundary): tab10 less its red, else viridis."""
    import matplotlib

    if n <= 9:
        return [matplotlib.colormaps["tab10"](i) for i in (0, 1, 2, 4, 5, 6, 7, 8, 9)[:n]]
    return [matplotlib.colormaps["viridis"](i / max(1, n - 1)) for i in range(n)]


def record_trial(
    world, cfg=None, rrd=None, png=None, every_n_steps: int = 20, recorder: Recorder | None = None, log=None
) -> dict:
    """Run one trial with a :class:`Recorder`; write the ``.rrd`` and/or the margin PNG.

    Returns run_trial's result with ``rrd`` and ``png`` (paths written, or None) added.
    """
    from waitr_warp.trials.run import TrialConfig, run_trial

    cfg = TrialConfig() if cfg is None else cfg
    recorder = Recorder(world, every_n_steps) if recorder is None else recorder
    out = run_trial(world, cfg, log=log, recorder=recorder)
    out["rrd"] = str(recorder.save_rrd(rrd)) if rrd is not None else None
    if png is not None:
        recorder.plot_margins(
            png,
            title=f"{world.name} ({cfg.planner}): {out['outcome']}, "
            f"{out['iterations']} iterations, max slip {out['max_slip_m'] * 1e3:.3g} mm, "
            f"max drift {out['max_drift_m'] * 1e3:.3g} mm",
        )
        out["png"] = str(png)
    else:
        out["png"] = None
    return out
