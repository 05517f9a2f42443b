"""NoT ablations (issue 24 item 5): the contact model and the QP's weights, max slip beside the paper's.

Each variant changes one thing against the project's NoT (elliptic cone, impratio 10, MuJoCo's solref /
solimp, grasp-slack weight 1e5, W4 = 1 on each pyramid coefficient) and runs test motions 1 and 2 with
and without the adaptive tilting (``waitr_warp.reactive.experiment.run``), plus ID and OSC once.

    .venv/bin/python benchmarks/bench_not_ablation.py --json runs/not_ablation.json
    .venv/bin/python benchmarks/bench_not_ablation.py --variants base,pyramidal --motions 2

Variants: base; pyramidal (cone); impratio1 (MuJoCo's default impratio); solref_soft (normal time
constant 0.04 s instead of 0.02); solimp_stiff (solimp 0.95 0.99 0.001); grasp1e4, grasp1e6
(grasp-slack weight); w4_2e4 (Table I's printed W4 = 2e4 on each pyramid coefficient); paper_qp (the
paper-literal QP, ``waitr_warp.reactive.qp.PaperQP``: J+ joint rows, torque slack, no self-motion
variable, no null-space damping; the project's weights, torque slack 1e6); paper_qp_table1 (the same QP
with Table I's weights, ``reactive.model.TABLE_I_WEIGHTS``: W4 = 2e4, torque / velocity slacks 200 /
100); paper_qp_pyramidal (paper_qp under MuJoCo's pyramidal cone); paper_qp_table1_grasp (paper_qp_table1 plus
Table I's slack on the grasp relation, weight 1: ``qp.PaperGraspSlackQP``). The contact
constants are module constants of ``waitr_warp.model.mjcf`` (read when the MJCF is written): a variant
sets them for its runs only and restores them.

Paper (Subburaman et al. 2023, Sec. VI, figures read off the plots): motion 2 with tilting < 5 mm,
without ~26 mm, ID / OSC ~45 mm; motion 1 with tilting peaks at ~6 mm. The grasp-slack weight 1e5 was
chosen on motion 2 (not held out).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np

PAPER_MM = {("2", "not", True): "< 5", ("2", "not", False): "~26", ("2", "id", None): "~45", ("1", "not", True): "~6"}
CONTACT = {
    "pyramidal": {"CONE": "pyramidal"},
    "impratio1": {"IMPRATIO": 1.0},
    "solref_soft": {"SOLREF": (0.04, 1.0)},
    "solimp_stiff": {"SOLIMP": (0.95, 0.99, 0.001, 0.5, 2.0)},
    "paper_qp_pyramidal": {"CONE": "pyramidal"},
}
WEIGHTS = {"grasp1e4": {"grasp_slack": 1e4}, "grasp1e6": {"grasp_slack": 1e6}, "w4_2e4": {"lam": 2e4}}
#: variants that solve the paper-literal QP (experiment.run(qp="paper")), with the weights they use
PAPER_QP = {"paper_qp": None, "paper_qp_table1": "table1", "paper_qp_pyramidal": None, "paper_qp_table1_grasp": "table1"}
VARIANTS = tuple(dict.fromkeys(("base",) + tuple(CONTACT) + tuple(WEIGHTS) + tuple(PAPER_QP)))


def run_variant(name: str, motions, baselines: bool) -> list[dict]:
    from waitr_warp.model import mjcf
    from waitr_warp.reactive import experiment as E
    from waitr_warp.reactive.model import TABLE_I_WEIGHTS, Weights, iiwa_model

    saved = {k: getattr(mjcf, k) for k in CONTACT.get(name, {})}
    for k, v in CONTACT.get(name, {}).items():
        setattr(mjcf, k, v)
    try:
        weights = TABLE_I_WEIGHTS if PAPER_QP.get(name) == "table1" else replace(Weights(), **WEIGHTS.get(name, {}))
        model = iiwa_model(weights=weights)
        qp = "paper_grasp_slack" if name == "paper_qp_table1_grasp" else ("paper" if name in PAPER_QP else "project")
        if name == "paper_qp_table1_grasp":
            weights = replace(weights, grasp_slack=1.0)
        rows = []
        cases = [(m, "not", t) for m in motions for t in (True, False)]
        if baselines:
            cases += [(m, c, None) for m in motions for c in ("id", "osc")]
        for motion, ctrl, tilt in cases:
            t0 = time.perf_counter()
            res = E.run(motion, ctrl, tilt=bool(tilt), model=model, qp=qp if ctrl == "not" else "project")
            r = res.summary()
            fy = np.abs(res.fy_opt[np.isfinite(res.fy_opt)])
            rows.append(
                {
                    "variant": name,
                    "motion": motion,
                    "controller": ctrl,
                    "tilt": tilt,
                    "max_slip_mm": 1e3 * r["max_slip_m"],
                    "final_slip_mm": 1e3 * r["final_slip_m"],
                    "max_tracking_error_mm": 1e3 * r["max_tracking_error_m"],
                    "max_qd_over_limit": r["max_qd_over_limit"],
                    "max_tau_over_limit": r["max_tau_over_limit"],
                    # the object's body-frame y force the controller applies (NaN for ID), against mu m g
                    "max_fy_opt_n": float(fy.max()) if fy.size else None,
                    "mu_m_g_n": model.mu * model.mass_o * model.gravity,
                    "qp": r["qp"],
                    "paper_mm": PAPER_MM.get((motion, ctrl if ctrl != "osc" else "id", tilt)),
                    "wall_s": time.perf_counter() - t0,
                }
            )
            print(json.dumps(rows[-1]), flush=True)
        return rows
    finally:
        for k, v in saved.items():
            setattr(mjcf, k, v)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--motions", default="1,2")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    names = [v for v in a.variants.split(",") if v]
    bad = [v for v in names if v not in VARIANTS]
    if bad:
        raise SystemExit(f"--variants: unknown {bad[0]!r} (one of {', '.join(VARIANTS)})")
    motions = [m for m in a.motions.split(",") if m]
    rows = []
    for v in names:
        rows += run_variant(v, motions, baselines=(v == "base"))
    print("| variant | motion | controller | tilt | max slip [mm] | paper [mm] | final slip [mm] | max tracking error [mm] |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['variant']} | {r['motion']} | {r['controller']} | {r['tilt']} | {r['max_slip_mm']:.2f} | "
            f"{r['paper_mm'] or '-'} | {r['final_slip_mm']:.2f} | {r['max_tracking_error_mm']:.1f} |"
        )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
