"""Batch-first reachability: a batch of worlds (different states, k boxes, [Delta], obstacles) gives,
world by world, exactly what each world gives alone (values, Jacobians, screening, accepted k);
padding never changes a world; per-world containment against Pinocchio by sampling."""

import dataclasses

import numpy as np
import pytest
from conftest import DEVICES
from oracle.reach import desired_state

from waitr_warp.kernels import layout as L
from waitr_warp.kernels import rows as ROWS
from waitr_warp.model.dynamics import contact_constraints
from waitr_warp.model.pinocchio_model import build_model, rnea_extended
from waitr_warp.model.uncertainty import intervals_from_percent, sample_params, vertex_params
from waitr_warp.options import PlannerOptions
from waitr_warp.planning.planner import Planner
from waitr_warp.reachability import collision as C
from waitr_warp.reachability import reach as R
from waitr_warp.reachability.arena import eval_batch, read_arena

N_T, NMONO = 10, 8


def _problems(arm, rng, n=3):
    """n worlds: state, k_range, intervals and obstacles (different counts, some near the arm)."""
    out = []
    for w in range(n):
        q0 = rng.uniform(-1.5, 1.5, 7)
        q0[1], q0[3], q0[5] = 0.5, 1.5, 1.0
        qd0, qdd0 = rng.uniform(-0.3, 0.3, 7), rng.uniform(-0.5, 0.5, 7)
        kr = np.full(7, (np.pi / 72, 0.05, 0.1)[w % 3])
        iv = intervals_from_percent(arm.nominal, (3.0, 5.0, 8.0)[w % 3], com_abs=0.001 * w)
        m1 = R.model_with(arm, device="cpu", k_range=kr, intervals=iv)
        d1 = R.make_data(m1, n_t=N_T, nmono=NMONO)
        R.reach(m1, d1, q0, qd0, qdd0)
        # obstacles around the volume centres at t = 0 and t_f (some pairs active, some screened)
        H = read_arena(d1.arena)
        obs = []
        for i in range(2 + 3 * w):
            t = (0, N_T - 1)[i % 2]
            c = np.array([H.coef[t, L.VOLC + 3 + i % 6, 0, :3]]).ravel() + rng.normal(0, 0.08, 3)
            obs.append((c, rng.uniform(0.02, 0.06, 3)))
        out.append(dict(q0=q0, qd0=qd0, qdd0=qdd0, kr=kr, iv=iv, obs=obs))
    return out


def _single(arm, p, device, max_obstacles=None):
    m = R.model_with(arm, device=device, k_range=p["kr"], intervals=p["iv"])
    d = R.make_data(m, n_t=N_T, nmono=NMONO)
    R.reach_all(m, d, p["q0"], p["qd0"], p["qdd0"])
    cd = C.make_collision_data(m, d, p["obs"], max_obstacles=max_obstacles)
    C.build(m, d, cd)
    return m, d, cd


def _batch(arm, probs, device):
    m = R.model_with(arm, device=device, k_range=np.array([p["kr"] for p in probs]), intervals=[p["iv"] for p in probs])
    d = R.make_data(m, n_t=N_T, nmono=NMONO, nworld=len(probs))
    R.reach_all(m, d, *(np.array([p[f] for p in probs]) for f in ("q0", "qd0", "qdd0")))
    cd = C.make_collision_data(m, d, [p["obs"] for p in probs])
    C.build(m, d, cd)
    return m, d, cd


@pytest.mark.parametrize("device", DEVICES)
def test_batch_equals_each_world_alone(arm, device):
    rng = np.random.default_rng(3)
    probs = _problems(arm, rng)
    mb, db, cdb = _batch(arm, probs, device)
    Hb = read_arena(db.arena)
    K = rng.uniform(-1, 1, (len(probs), 7))
    # one batched slice of every row of every world, each at its own k
    con_all = np.arange(db.n_rows * L.NCON, dtype=np.int32)
    vb, jb = R.ConstraintSlicer(mb, db, con_all, nx=len(probs))(K)
    col_all = C.all_rows(cdb)
    cvb, cjb = C.CollisionSlicer(mb, db, cdb, col_all, nx=len(probs))(K)
    screen_b = R.split_rows(R.screen(db), len(probs), N_T * L.NCON)
    act_b = C.active_rows(cdb)
    n_active_col = 0
    for w, p in enumerate(probs):
        m, d, cd = _single(arm, p, device)
        H = read_arena(d.arena)
        r = db.rows_of(w)
        for f in ("key", "coef", "cnt", "rad", "wid", "flags"):
            assert np.array_equal(getattr(Hb, f)[r], getattr(H, f)), (w, f)
        for f in ("con_sup", "wm", "vol_gen", "vol_box"):
            assert np.array_equal(getattr(db, f).numpy()[r], getattr(d, f).numpy()), (w, f)
        # constraint rows: values, Jacobians, screening
        v, j = R.ConstraintSlicer(m, d, np.arange(N_T * L.NCON, dtype=np.int32))(K[w])
        sel = slice(w * N_T * L.NCON, (w + 1) * N_T * L.NCON)
        assert np.array_equal(vb[sel], v) and np.array_equal(jb[sel], j)
        assert np.array_equal(screen_b[w] - w * N_T * L.NCON, R.screen(d))
        # collision rows of the real obstacles (world w padded to cdb.n_o slots)
        n_o = len(p["obs"])
        for f in ("A", "b", "n_rows", "active", "aabb_active"):
            assert np.array_equal(getattr(cdb, f).numpy()[r][:, :, :n_o], getattr(cd, f).numpy()), (w, f)
            assert not getattr(cdb, f).numpy()[r][:, :, n_o:].any()  # padding stays empty
        rows = C.all_rows(cd)
        cv, cj = C.CollisionSlicer(m, d, cd, rows)(K[w])
        mine = cdb.world_of(col_all) == w
        assert np.array_equal(cvb[mine], cv) and np.array_equal(cjb[mine], cj)
        aw = act_b[cdb.world_of(act_b) == w]
        t, v_, o = cdb.unflatten(aw)
        assert np.array_equal(cd.pair_index(t, v_, o), C.active_rows(cd))
        assert C.screened_fraction(cdb, w) == C.screened_fraction(cd)
        n_active_col += len(aw)
    assert 0 < n_active_col < len(col_all)  # the test exercises both screened and active pairs


def test_padding_never_changes_a_world(arm):
    rng = np.random.default_rng(5)
    p = _problems(arm, rng, 1)[0]
    m, d, cd = _single(arm, p, "cpu")
    m2, d2, cd2 = _single(arm, p, "cpu", max_obstacles=len(p["obs"]) + 7)
    n_o = len(p["obs"])
    for f in ("A", "b", "n_rows", "active", "aabb_active"):
        assert np.array_equal(getattr(cd2, f).numpy()[:, :, :n_o], getattr(cd, f).numpy())
    k = rng.uniform(-1, 1, 7)
    a = C.CollisionSlicer(m, d, cd, C.all_rows(cd))(k)
    b = C.CollisionSlicer(m2, d2, cd2, C.all_rows(cd2))(k)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    # the same world next to others with more obstacles (probs[1:] have 5 and 8)
    probs = [p] + _problems(arm, np.random.default_rng(6), 3)[1:]
    mb, db, cdb = _batch(arm, probs, "cpu")
    assert cdb.n_o > n_o
    rows = cdb.pair_index(*cd.unflatten(C.all_rows(cd)), w=0)
    c = C.CollisionSlicer(mb, db, cdb, rows)(k)
    assert np.array_equal(a[0], c[0]) and np.array_equal(a[1], c[1])


def test_batch_contains_pinocchio_per_world(arm, capsys):
    """Per world of a batch (its own [Delta], k box and state): sampled k, t and true parameters in
    [Delta]; Pinocchio's contact wrench and nominal torques lie in the sliced PZs, and the contact
    constraints of the wrench below the constraint PZs."""
    rng = np.random.default_rng(11)
    probs = _problems(arm, rng)
    n_t = 20
    mb = R.model_with(arm, device="cpu", k_range=np.array([p["kr"] for p in probs]), intervals=[p["iv"] for p in probs])
    db = R.make_data(mb, n_t=n_t, nmono=12, nworld=len(probs))
    R.reach_all(mb, db, *(np.array([p[f] for p in probs]) for f in ("q0", "qd0", "qdd0")))
    H = read_arena(db.arena)
    nom_model = build_model(arm)
    nom_data = nom_model.createData()
    misses, n = 0, 150
    for w, p in enumerate(probs):
        models = [
            build_model(arm, prm)
            for prm in [sample_params(p["iv"], rng) for _ in range(3)] + [vertex_params(p["iv"], rng) for _ in range(3)]
        ]
        datas = [md.createData() for md in models]
        i = rng.integers(0, n_t, n)
        t = (i + rng.uniform(0, 1, n)) * mb.t_f / n_t
        k = rng.uniform(-1, 1, (n, 7))
        k[: n // 4] = np.sign(k[: n // 4])
        wr, tau = np.zeros((n, 6)), np.zeros((n, 7))
        for s in range(n):
            q, qd, qdd = desired_state(p["q0"], p["qd0"], p["qdd0"], p["kr"], k[s], t[s], mb.t_f)
            tau[s] = rnea_extended(nom_model, nom_data, q, qd, qdd)[0]
            c = s % len(models)
            wr[s] = rnea_extended(models[c], datas[c], q, qd, qdd)[1]
        rows = w * n_t + i
        val, rad = eval_batch(H, rows, L.WOF, k)
        misses += int((np.abs(wr[:, :3] - val) > rad + 1e-9).sum())
        val, rad = eval_batch(H, rows, L.WON, k)
        misses += int((np.abs(wr[:, 3:] - val) > rad + 1e-9).sum())
        for j in range(7):
            val, rad = eval_batch(H, rows, L.TAU + j, k)
            misses += int((np.abs(tau[:, j] - val[:, 0]) > rad[:, 0] + 1e-9).sum())
        hc = contact_constraints(wr, arm.obj.mu, arm.obj.contact_radius)
        for c in ROWS.CONTACT_ROWS:
            val, rad = eval_batch(H, rows, L.CON + c, k)
            misses += int((hc[:, c] > val[:, 0] + rad[:, 0] + 1e-9).sum())
    with capsys.disabled():
        print(f"\n[batch of {len(probs)}] {n} Pinocchio samples per world, misses {misses}")
    assert misses == 0


def test_constraint_table():
    assert ROWS.NCON == L.NCON == 45 and len(R.CONSTRAINT_NAMES) == ROWS.NCON
    assert ROWS.CONTACT_NAMES == ("h_sep", "h_slip", "h_tip")
    assert R.CONSTRAINT_NAMES[ROWS.OFFSET[ROWS.Kind.TAU_LO]] == "tau_lo_1"
    assert R.CONSTRAINT_NAMES[ROWS.OFFSET[ROWS.Kind.QD_LO] + 6] == "qd_lo_7"
    assert list(ROWS.rows_of_group("tau")) == list(range(3, 17))


def test_batch_planner_matches_each_world_planned_alone():
    from waitr_warp.scenes.worlds import generate_worlds

    worlds = generate_worlds(3, seed=0)
    # per-world boxes and [Delta] differ
    worlds[1] = dataclasses.replace(worlds[1], planner=dataclasses.replace(worlds[1].planner, k_range=(0.05,) * 7))
    worlds[2] = dataclasses.replace(worlds[2], intervals=intervals_from_percent(worlds[2].arm.nominal, 6.0))
    q0 = np.array([w.q_start for w in worlds])
    qd0 = np.tile(np.full(7, 0.05), (3, 1))
    wps = np.array([w.q_start + 0.2 * (w.q_goal - w.q_start) / np.linalg.norm(w.q_goal - w.q_start) for w in worlds])
    opts = PlannerOptions(time_limit=120.0)
    bp = Planner(worlds, opts)
    res_b = bp.plan(q0, qd0, None, wps)
    assert bp.last_rounds >= max(r.iterations for r in res_b)
    for w, world in enumerate(worlds):
        p = Planner([world], opts)
        r = p.plan(q0[w], qd0[w], np.zeros(7), wps[w])[0]
        assert r.status == res_b[w].status and r.n_active == res_b[w].n_active and r.n_rows == res_b[w].n_rows
        assert r.iterations == res_b[w].iterations
        if r.k is None:
            assert res_b[w].k is None
        else:
            assert np.array_equal(r.k, res_b[w].k)
    assert any(r.ok for r in res_b)


@pytest.mark.parametrize("dense", ["", "er"])
def test_interleaved_arena_layout_gives_identical_results(arm, dense):
    """The arena's memory order (thread-major or interleaved, arena.LAYOUTS) changes no bit of any
    set, row, screening flag or slice: 2 worlds, different intervals and obstacles."""
    ivs = [intervals_from_percent(arm.nominal, p) for p in (3.0, 6.0)]
    rng = np.random.default_rng(3)
    q0 = rng.uniform(-1, 1, (2, 7))
    qd0 = rng.uniform(-0.3, 0.3, (2, 7))
    obs = [[((0.4, 0.1, 0.5), (0.1, 0.1, 0.1))], [((0.3, -0.2, 0.6), (0.05, 0.2, 0.1)), ((0.0, 0.5, 0.4), (0.1, 0.1, 0.1))]]
    out = {}
    for layout in ("thread", "interleaved"):
        m = R.make_model(arm, intervals=ivs)
        d = R.make_data(m, 6, 8, nworld=2, error_layer=dense or False, layout=layout)
        cd = C.make_collision_data(m, d, obs)
        R.reach_all(m, d, q0, qd0, np.zeros((2, 7)))
        C.build(m, d, cd)
        H = read_arena(d.arena)
        k = rng.uniform(-1, 1, (2, 7)) if layout == "thread" else out["thread"]["k"]
        rows = np.arange(2 * 6 * L.NCON, dtype=np.int32)
        v, J = R.ConstraintSlicer(m, d, rows, nx=2)(k)
        out[layout] = dict(
            k=k,
            key=H.key,
            coef=H.coef,
            cnt=H.cnt,
            rad=H.rad,
            flags=H.flags,
            wm=d.wm.numpy(),
            sup=d.con_sup.numpy(),
            active=cd.active.numpy(),
            v=v,
            J=J,
            ecoef=None if H.ecoef is None else H.ecoef,
        )
    assert not out["interleaved"]["key"].flags["C_CONTIGUOUS"]  # the other layout really is in use
    for name, a in out["thread"].items():
        b = out["interleaved"][name]
        if a is None:
            assert b is None
            continue
        assert np.array_equal(a, b), name


def test_auto_layout_is_thread_on_cpu_interleaved_on_cuda(arm):
    """The default arena layout ("auto") is thread-major on the CPU and interleaved on CUDA (the
    faster of the two on each: docs/batch_planning.md); bad names are clear errors."""
    from waitr_warp.reachability.arena import resolve_layout

    assert resolve_layout("auto", "cpu") == "thread"
    assert resolve_layout("interleaved", "cpu") == "interleaved"
    d = R.make_data(R.make_model(arm, device="cpu"), 4, 8)
    assert d.arena.key.is_contiguous  # thread-major on the CPU
    with pytest.raises(ValueError, match="unknown arena layout 'rows'"):
        R.make_data(R.make_model(arm, device="cpu"), 4, 8, layout="rows")
    if __import__("warp").is_cuda_available():
        assert resolve_layout("auto", "cuda:0") == "interleaved"
        dc = R.make_data(R.make_model(arm, device="cuda:0"), 4, 8)
        assert not dc.arena.key.is_contiguous


def test_block_size_spreads_threads_over_the_sms(arm):
    assert R.spread_block(40, 132) == 32  # one world: the smallest block
    assert R.spread_block(4000, 132) == 32  # 100 worlds x 40 intervals: 125 blocks for 132 SMs
    assert R.spread_block(8000, 132) == 64
    assert R.spread_block(100000, 132) == 256  # capped at Warp's default
    assert -(-8000 // R.spread_block(8000, 132)) <= 132  # never more blocks than needed to fill the SMs
    with pytest.raises(ValueError, match="multiple of 32"):
        R.make_data(R.make_model(arm), 4, 8, block=40)


@pytest.mark.skipif(not __import__("warp").is_cuda_available(), reason="no CUDA device on this machine")
@pytest.mark.parametrize("layout", ["thread", "interleaved"])
def test_cuda_block_size_and_layout_change_no_result(arm, layout):
    """On CUDA: Warp's 256-thread blocks, blocks spread over the SMs, and either arena layout give
    the same arena, rows and sups bit for bit."""
    from waitr_warp.reachability.arena import read_arena

    ivs = [intervals_from_percent(arm.nominal, p) for p in (3.0, 6.0, 4.0)]
    rng = np.random.default_rng(4)
    q0, qd0 = rng.uniform(-1, 1, (3, 7)), rng.uniform(-0.3, 0.3, (3, 7))
    got = []
    for block, lay in ((256, "thread"), (0, layout)):
        m = R.make_model(arm, intervals=ivs, device="cuda:0")
        d = R.make_data(m, 8, 8, nworld=3, layout=lay, block=block)
        R.reach_all(m, d, q0, qd0, np.zeros((3, 7)))
        H = read_arena(d.arena)
        got.append((H.key, H.coef, H.cnt, H.rad, H.flags, d.con_sup.numpy(), d.wm.numpy()))
    for a, b in zip(*got):
        assert np.array_equal(a, b)
