"""The tracking-error layer of the reachable sets: radii vs the dense affine layer (`dense_err`), the
figures of docs/error_factors.md. Run from the repository root; each subcommand prints one table:

    .venv/bin/python benchmarks/bench_error_layer.py rows --V-M 0.001,0.015 --nmono 8,16,32 --layers radii --starts level
        "Where the slack is": sup h_sep / h_slip / h_tip at k = 0 over the 40 intervals and the first plan
    .venv/bin/python benchmarks/bench_error_layer.py rows [--nmono 8,12,16] [--time-limit 5] [--no-plan]
        "A dense affine error layer": the same, V_M 0.015, radii / dense box / dense er, level and tilted start
    .venv/bin/python benchmarks/bench_error_layer.py slip-ratio
        worst |f_t| / (mu f_n) over the tracking-error box at rest, V_M 1e-3 and 0.015 (vertex search)
    .venv/bin/python benchmarks/bench_error_layer.py hslip
        worst h_slip over the (e, e_dot) box at rest, level and tilted start, V_M 0.015 (the "truth" column)
    .venv/bin/python benchmarks/bench_error_layer.py cost [--rounds 20]
        rnea+constraints, one CPU thread, radii vs dense, interleaved in one process: median / p10 [ms]
    .venv/bin/python benchmarks/bench_error_layer.py wrench
        width / sampled spread of the contact wrench (`waitr_warp.bench.wrench_tightness`), radii vs dense
    .venv/bin/python benchmarks/bench_error_layer.py trial [--max-iterations 20]
        closed-loop trials (MuJoCo, WAITR+SL) of scenarios/default.toml, radii nmono 8 vs dense er nmono 10

All use the authors' k range [pi/32, pi/32, pi/72, pi/72, pi/72, pi/32, pi/72] and scenarios/default.toml;
"tilted" is its start with joint 6 + 0.2 rad (tray 6.5 deg). Until 0e8deb0354 these were the scripts
benchmarks/notes/{slip_rows_at_k0, dense_rows_at_k0, worst_slip_at_rest, worst_hslip_at_start, dense_cost,
dense_wrench_tightness, dense_trial}.py.
"""

import argparse
import dataclasses
import math
import time

import numpy as np
import warp as wp

wp.config.log_level = 30

from waitr_warp.bench import WRENCH_NAMES, BenchConfig, tracked_state, wrench_tightness  # noqa: E402
from waitr_warp.model.dynamics import contact_constraints, passivity_rnea_batch  # noqa: E402
from waitr_warp.model.robot import ExtendedArm, load_robot  # noqa: E402
from waitr_warp.options import PlannerOptions  # noqa: E402
from waitr_warp.planning.planner import Planner  # noqa: E402
from waitr_warp.reachability import reach as R  # noqa: E402
from waitr_warp.reachability.collision import build  # noqa: E402
from waitr_warp.scenes.scenario import load_scenario  # noqa: E402
from waitr_warp.sim.configs import tray_tilt  # noqa: E402
from waitr_warp.trials.run import TrialConfig, run_trial  # noqa: E402

KA = (math.pi / 32, math.pi / 32, math.pi / 72, math.pi / 72, math.pi / 72, math.pi / 32, math.pi / 72)
SCENARIO = "scenarios/default.toml"
STARTS = {"level": 0.0, "tilted": 0.2}  # added to joint 6 of the scenario's start
LAYERS = {"radii": False, "box": "box", "er": "er"}


def _scenario():
    w = load_scenario(SCENARIO)
    w.planner = dataclasses.replace(w.planner, k_range=KA)
    return w


def _ints(s):
    return [int(x) for x in s.split(",")]


def rows(args):
    """sup of the contact rows at k = 0 over the 40 intervals, and the first plan's status."""
    w = _scenario()
    for label in args.starts.split(","):
        q0 = np.array(w.q_start, float)
        q0[5] += STARTS[label]
        print(f"{label} start: tray tilt {math.degrees(tray_tilt(w.arm, q0)):.1f} deg", flush=True)
        for vm in (float(x) for x in args.V_M.split(",")):
            for nm in _ints(args.nmono):
                for layer in args.layers.split(","):
                    dense = LAYERS[layer]
                    pl = Planner([w], PlannerOptions(V_M=vm, nmono=nm, error_layer=dense, time_limit=args.time_limit))
                    z = np.zeros(7)
                    R.reach_all(pl.m, pl.d, q0, z, z)
                    build(pl.m, pl.d, pl.cd)
                    v, _ = pl.recheck_con(np.zeros(7))
                    names = np.array(R.CONSTRAINT_NAMES)[pl.all_con_rows % R.L.NCON]
                    out = {n: round(float(v[names == n].max()), 3) for n in ("h_sep", "h_slip", "h_tip") if (names == n).any()}
                    msg = ""
                    if not args.no_plan:
                        t = time.perf_counter()
                        res = pl.plan(q0, z, z, w.q_goal)[0]
                        msg = f"; first plan {res.status} ({time.perf_counter() - t:.1f} s) {(res.reason or '')[:70]}"
                    print(
                        f"  V_M {vm} nmono {nm:2d} {'dense ' + dense if dense else 'radii'}: rows at k=0 {out}{msg}", flush=True
                    )


def _vertex_search(f, rng):
    """Maximise f over the corners of [-1, 1]^14: best of 20000 random corners, then coordinate flips."""
    X = rng.choice([-1.0, 1.0], size=(20000, 14))
    h = f(X)
    i = h.argmax()
    best, x = h[i], X[i].copy()
    for _ in range(30):
        improved = False
        for j in range(14):
            y = x.copy()
            y[j] = -y[j]
            hy = f(y[None])[0]
            if hy > best:
                best, x, improved = hy, y, True
        if not improved:
            break
    return best


def slip_ratio(args):
    """Worst slip ratio |f_t| / (mu f_n) over the tracking-error box at rest (k = 0), nominal parameters."""
    arm = ExtendedArm(load_robot())
    p = arm.nominal
    mu = arm.object.mu if hasattr(arm, "object") else 0.6
    rng = np.random.default_rng(0)
    q0 = np.array([-0.384, 1.583, -0.851, -1.069, -0.474, -1.483, -0.959])[None]
    for vm in (0.001, 0.015):
        m = R.model_with(arm, V_M=vm)
        ep, ev = m.eps_p, m.eps_v

        def ratio(x, m=m, ep=ep, ev=ev):
            e, ed = x[:, :7] * ep, x[:, 7:] * ev
            st = tracked_state(m, np.repeat(q0, len(x), 0), np.zeros_like(e), np.zeros_like(e), e, ed)
            _, wr = passivity_rnea_batch(arm, p.mass, p.com, p.inertia, *st)
            return np.hypot(wr[:, 0], wr[:, 1]) / (mu * wr[:, 2]), wr

        best = _vertex_search(lambda x: ratio(x)[0], rng)
        _, w0 = ratio(np.zeros((1, 14)))
        print(
            f"V_M {vm}: eps_p {ep:.4f} eps_v {ev:.4f} mu {mu}; at rest f = {w0[0, :3].round(3)}; "
            f"worst |f_t|/(mu f_n) = {best:.3f} (vertex search)"
        )


def hslip(args):
    """Worst h_slip over the (e, e_dot) box at rest (k = 0), nominal parameters, V_M 0.015."""
    w = load_scenario(SCENARIO)
    arm = w.arm
    m = Planner([w], PlannerOptions(V_M=0.015, nmono=8)).m
    p = arm.nominal
    rng = np.random.default_rng(0)
    for dq in STARTS.values():
        q0 = np.array(w.q_start, float)
        q0[5] += dq

        def hs(x, q0=q0):
            e, ed = x[:, :7] * m.eps_p, x[:, 7:] * m.eps_v
            st = tracked_state(m, np.repeat(q0[None], len(x), 0), np.zeros_like(e), np.zeros_like(e), e, ed)
            _, wr = passivity_rnea_batch(arm, p.mass, p.com, p.inertia, *st)
            return contact_constraints(wr, arm.obj.mu, arm.obj.contact_radius)[:, 1]

        best = _vertex_search(hs, rng)
        print(
            f"dq {dq}: eps_p {m.eps_p:.4f} eps_v {m.eps_v:.4f}: worst h_slip (nominal params, at rest, vertex search) "
            f"{best:.3f}; at e=0 {hs(np.zeros((1, 14)))[0]:.3f}"
        )


def cost(args):
    """rnea+constraints (one CPU thread, 40 intervals, the bench's moving start), interleaved per round."""
    cfg = BenchConfig()
    m = R.make_model(ExtendedArm(load_robot()), device="cpu")
    confs = [
        ("radii", 8, False),
        ("radii", 16, False),
        ("dense box", 8, "box"),
        ("dense er", 8, "er"),
        ("dense er", 10, "er"),
        ("dense er", 12, "er"),
        ("dense er", 16, "er"),
    ]
    data = []
    for _, nm, de in confs:
        d = R.make_data(m, 40, nm, error_layer=de)
        R.set_initial_state(m, d, cfg.q0, cfg.qd0, cfg.qdd0)
        R.trajectory(m, d)
        R.fk(m, d)
        R.rnea(m, d)
        R.constraints(m, d)
        wp.synchronize()
        data.append(d)
    times = [[] for _ in confs]
    for _ in range(args.rounds):
        for c, d in enumerate(data):
            R.trajectory(m, d)
            R.fk(m, d)
            t = time.perf_counter()
            R.rnea(m, d)
            R.constraints(m, d)
            wp.synchronize()
            times[c].append(1e3 * (time.perf_counter() - t))
    base = np.median(times[0])
    for (name, nm, _), ts in zip(confs, times):
        print(
            f"{name:9s} nmono {nm:2d}: median {np.median(ts):7.1f} ms  p10 {np.percentile(ts, 10):7.1f} ms  "
            f"({np.median(ts) / base:.2f}x radii nmono 8)"
        )


def wrench(args):
    """Width / sampled spread of the contact wrench, V_M 0.015 (sample: box = (e, e_dot), er = (e, r))."""
    ka = np.array(KA)
    for nm, de, smp in (
        (8, False, "box"),
        (8, "box", "box"),
        (8, False, "er"),
        (8, "er", "er"),
        (10, "er", "er"),
        (16, False, "er"),
        (16, "er", "er"),
    ):
        r = wrench_tightness(V_M=0.015, k_range=ka, nmono=nm, error_layer=de, sample=smp)
        print(
            f"| nmono {nm}, {de or 'radii'}, sample {smp} | "
            + " | ".join(f"{r['ratio'][n]:.2f}" for n in WRENCH_NAMES)
            + f" | {r['outside']} |",
            flush=True,
        )


def trial(args):
    """Closed-loop trials, V_M 0.015: the planner option is not a TrialConfig field, so the planner class
    that waitr_warp.trials.run builds is wrapped."""
    keys = (
        "outcome",
        "iterations",
        "braking_iterations",
        "violations",
        "max_slip_m",
        "max_tilt_rad",
        "goal_distance_rad",
        "sim_time_s",
    )
    for label, dq in STARTS.items():
        for name, nm, de in (("radii", 8, False), ("dense er", 10, "er")):
            w = _scenario()
            q0 = np.array(w.q_start, float)
            q0[5] += dq
            w = dataclasses.replace(w, q_start=q0) if dataclasses.is_dataclass(w) else w
            t = time.perf_counter()
            r = run_trial(w, TrialConfig(V_M=0.015, nmono=nm, error_layer=de or "off", max_iterations=args.max_iterations))
            print(
                f"{label} {name} nmono {nm}: "
                + ", ".join(f"{k} {r.get(k)}" for k in keys if k in r)
                + f" ({time.perf_counter() - t:.0f} s)",
                flush=True,
            )


def main(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.split("\n")[2:]),
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("rows", help=rows.__doc__)
    p.add_argument("--nmono", default="8,12,16", help="comma-separated term budgets (default 8,12,16)")
    p.add_argument("--layers", default="radii,box,er", help="comma-separated: radii, box, er (default all)")
    p.add_argument("--V-M", dest="V_M", default="0.015", help="comma-separated V_M (default 0.015)")
    p.add_argument("--starts", default="level,tilted", help="comma-separated: level, tilted (default both)")
    p.add_argument("--time-limit", type=float, default=None, help="per plan [s] (default the scenario's t_plan)")
    p.add_argument("--no-plan", action="store_true", help="rows at k = 0 only, no first plan")
    sub.add_parser("slip-ratio", help=slip_ratio.__doc__)
    sub.add_parser("hslip", help=hslip.__doc__)
    p = sub.add_parser("cost", help=cost.__doc__)
    p.add_argument("--rounds", type=int, default=15)
    sub.add_parser("wrench", help=wrench.__doc__)
    p = sub.add_parser("trial", help=trial.__doc__)
    p.add_argument("--max-iterations", type=int, default=20)
    args = ap.parse_args(argv)
    for a in ("layers", "starts"):
        bad = [x for x in getattr(args, a, "").split(",") if x and x not in (LAYERS if a == "layers" else STARTS)]
        if bad:
            ap.error(f"--{a}: unknown {', '.join(bad)}")
    {"rows": rows, "slip-ratio": slip_ratio, "hslip": hslip, "cost": cost, "wrench": wrench, "trial": trial}[args.cmd](args)


if __name__ == "__main__":
    main()
