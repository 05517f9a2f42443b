"""Bitwise dump of the planning kernels' outputs, for refactors that must not change a bit.

For fixed inputs (1 and 2 worlds, 40 and 12 intervals, nmono 8 and 16, radii and dense_err "er": 16 cases,
random starts with qd0, qdd0 != 0, k range 0.1 rad, 5 % interval inertias, 4 obstacles per world) it dumps
the whole arena read-back, w_M, the constraint sups, the volume zonotopes, and every constraint and collision
row's value and Jacobian at five slice points. Dump before a change, then dump again and compare:

    .venv/bin/python benchmarks/bitwise_dump.py /tmp/old.npz               # before the change
    .venv/bin/python benchmarks/bitwise_dump.py /tmp/new.npz /tmp/old.npz  # after: "496 arrays compared, 0 differ, 0 new"

Exit status 1 when an array differs or is new. Used for docs/nmono_e_removal.md and docs/compile.md.
"""

import argparse
import sys

import numpy as np

from waitr_warp.kernels import layout as L
from waitr_warp.model.robot import ExtendedArm, load_robot
from waitr_warp.model.uncertainty import intervals_from_percent
from waitr_warp.reachability import collision as C
from waitr_warp.reachability import reach as R
from waitr_warp.reachability.arena import read_arena


def problems(arm, rng, nworld):
    q0 = rng.uniform(-1.5, 1.5, (nworld, 7))
    q0[:, 1], q0[:, 3], q0[:, 5] = 0.5, 1.5, 1.0
    return q0, rng.uniform(-0.3, 0.3, (nworld, 7)), rng.uniform(-0.5, 0.5, (nworld, 7))


def dump_one(arm, nworld, n_t, nmono, dense):
    rng = np.random.default_rng(1000 * nworld + 10 * n_t + nmono)
    iv = intervals_from_percent(arm.nominal, 5.0, com_abs=0.002)
    m = R.model_with(arm, device="cpu", intervals=[iv] * nworld, k_range=np.full((nworld, 7), 0.1))
    d = R.make_data(m, n_t=n_t, nmono=nmono, nworld=nworld, error_layer=dense)
    q0, qd0, qdd0 = problems(arm, rng, nworld)
    R.reach_all(m, d, q0, qd0, qdd0)
    H = read_arena(d.arena)
    obs = []
    for w in range(nworld):
        ow = []
        for i in range(4):
            t = w * n_t + (0, n_t - 1)[i % 2]
            c = H.coef[t, L.VOLC + 3 + i % 6, 0, :3] + rng.normal(0, 0.08, 3)
            ow.append((c, rng.uniform(0.02, 0.06, 3)))
        obs.append(ow)
    cd = C.make_collision_data(m, d, obs[0] if nworld == 1 else obs)
    C.build(m, d, cd, check=False)
    out = {
        "key": H.key,
        "coef": H.coef,
        "cnt": H.cnt,
        "rad": H.rad,
        "wid": H.wid,
        "flags": H.flags,
        "wm": d.wm.numpy(),
        "con_sup": d.con_sup.numpy(),
        "vol_gen": d.vol_gen.numpy(),
        "vol_box": d.vol_box.numpy(),
    }
    if H.ecoef is not None:
        out["ecoef"], out["enz"] = H.ecoef, H.enz
    con = R.ConstraintSlicer(m, d, np.arange(d.n_rows * L.NCON, dtype=np.int32), nx=nworld)
    col = C.CollisionSlicer(m, d, cd, C.all_rows(cd), nx=nworld)
    ks = [np.zeros((nworld, 7)), np.ones((nworld, 7))] + [rng.uniform(-1, 1, (nworld, 7)) for _ in range(3)]
    for p, k in enumerate(ks):
        out[f"con_val{p}"], out[f"con_jac{p}"] = con(k)
        out[f"col_val{p}"], out[f"col_jac{p}"] = col(k)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", help="write the dump here (.npz)")
    ap.add_argument("ref", nargs="?", default=None, help="compare with this earlier dump (np.array_equal)")
    args = ap.parse_args()
    arm = ExtendedArm(load_robot())
    res = {}
    for nworld in (1, 2):
        for n_t in (40, 12):
            for nmono in (8, 16):
                for dense in ("", "er"):
                    tag = f"w{nworld}_t{n_t}_m{nmono}_{dense or 'radii'}"
                    for k, v in dump_one(arm, nworld, n_t, nmono, dense).items():
                        res[f"{tag}/{k}"] = v
                    print(tag, flush=True)
    np.savez(args.out, **res)
    if args.ref:
        ref = np.load(args.ref)
        bad = [k for k in ref.files if k not in res or not np.array_equal(ref[k], res[k])]
        extra = [k for k in res if k not in ref.files]
        print(f"{len(ref.files)} arrays compared, {len(bad)} differ, {len(extra)} new: {bad[:10]} {extra[:10]}")
        sys.exit(1 if bad or extra else 0)


if __name__ == "__main__":
    main()
