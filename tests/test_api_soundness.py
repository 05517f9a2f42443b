"""Soundness of what an importer can call (issue 21, part 1).

- Every argument of the API (Engine, the planner) is checked: a NaN, a wrong shape, a
  value outside its range raises InputError (a ValueError) naming it; nothing is planned from it.
- Every error layer ("off", "er", "box") is reachable through Engine, and ``Engine.bounds``
  contains every term of the sets: sampled true states inside the layer's own assumptions (torques
  and contact wrench from the numpy point passivity RNEA, itself checked against Pinocchio in the
  same test) lie inside the bounds, zero misses; one world, and each world of a batch of two with
  different obstacles and start states (its own samples inside its own bounds).
- The "er" layer assumes |r_j| = |e_dot_j + K_r e_j| <= eps: the trial's tracking monitor checks it.
- Rounding cannot flip a verdict: every certified value and screening sup is padded by a bound on
  its float64 evaluation error; checked at a constructed edge and against exact rational arithmetic.
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np
import pytest
import warp as wp
from conftest import DEVICES, HAS_CUDA

from waitr_warp.api import Bounds, Engine, EngineBatch
from waitr_warp.bench import desired_q_qd_qdd
from waitr_warp.errors import InputError
from waitr_warp.kernels import constraints as kcon
from waitr_warp.kernels import layout as L
from waitr_warp.model.dynamics import contact_constraints, passivity_rnea_batch
from waitr_warp.model.pinocchio_model import build_model, rnea_passivity
from waitr_warp.model.uncertainty import sample_params, vertex_params
from waitr_warp.options import PlannerOptions
from waitr_warp.planning.planner import Planner
from waitr_warp.reachability import reach as R
from waitr_warp.reachability.arena import key_exponents, read_arena
from waitr_warp.scenes.scenario import load_scenario

N_T = 8  # intervals: enough to cover the plan, few enough for a fast suite


@pytest.fixture(scope="module")
def world():
    w = load_scenario("scenarios/default.toml")
    return dataclasses.replace(w, planner=dataclasses.replace(w.planner, n_intervals=N_T))


@pytest.fixture(scope="module")
def engine(world):
    return Engine(world)


# ------------------------------------------------------------------------------------------------
# 1. every argument checked


def _bad_calls(world):
    q, z = np.asarray(world.q_start, float), np.zeros(7)
    nan = np.full(7, np.nan)
    return [
        ("plan-waypoint-nan", lambda e: e.plan(q, z, z, nan), "waypoints"),
        ("plan-waypoint-3", lambda e: e.plan(q, z, z, np.zeros(3)), "waypoints"),
        ("plan-waypoint-inf", lambda e: e.plan(q, z, z, np.full(7, np.inf)), "waypoints"),
        ("plan-waypoint-string", lambda e: e.plan(q, z, z, "goal"), "waypoints"),
        ("plan-waypoint-complex", lambda e: e.plan(q, z, z, q + 1j), "waypoints"),
        ("plan-waypoint-ragged", lambda e: e.plan(q, z, z, [[1, 2], [3]]), "waypoints"),
        ("plan-q0-nan", lambda e: e.plan(nan, z, z, q), "q0"),
        ("plan-q0-huge", lambda e: e.plan(q + 1e20, z, z, q), "q0"),
        ("plan-q0-2-worlds", lambda e: e.plan(np.stack([q, q]), z, z, q), "q0"),
        ("plan-q0-3d", lambda e: e.plan(q[None, None], z, z, q), "q0"),
        ("plan-qd0-nan", lambda e: e.plan(q, nan, z, q), "qd0"),
        ("plan-qdd0-8", lambda e: e.plan(q, z, np.zeros(8), q), "qdd0"),
        ("plan-k-init-outside", lambda e: e.plan(q, z, z, q, k_init=np.full(7, 1.5)), "k_init"),
        ("plan-k-init-nan", lambda e: e.plan(q, z, z, q, k_init=nan), "k_init"),
        ("sets-q0-nan", lambda e: e.reachable_sets(nan), "q0"),
        ("sets-qd0-shape", lambda e: e.reachable_sets(q, np.zeros(6)), "qd0"),
        ("bounds-k-nan", lambda e: (e.reachable_sets(q), e.bounds(nan)), "K"),
        ("bounds-k-outside", lambda e: (e.reachable_sets(q), e.bounds(np.full(7, 1.01))), "K"),
        ("bounds-k-shape", lambda e: (e.reachable_sets(q), e.bounds(np.zeros(6))), "K"),
        ("bounds-k-2-worlds", lambda e: (e.reachable_sets(q), e.bounds(np.zeros((2, 7)))), "K"),
    ]


def test_engine_arguments_are_checked(world, engine):
    """Each bad call raises InputError naming the argument; a good call after each still certifies
    (nothing was left half-done)."""
    for name, call, field in _bad_calls(world):
        with pytest.raises(InputError) as ei:
            call(engine)
        assert ei.value.file == "<api>" and ei.value.field == field, (name, str(ei.value))
        assert isinstance(ei.value, ValueError)
    res = engine.plan(world.q_start, None, None, world.q_goal)[0]
    assert res.status == "certified" and res.k is not None and np.all(np.isfinite(res.k))


@pytest.mark.parametrize(
    "kw,field",
    [
        (dict(nmono=2), "nmono"),
        (dict(nmono=100000), "nmono"),
        (dict(nmono=8.5), "nmono"),
        (dict(error_layer="dense"), "error_layer"),
        (dict(V_M=0.0), "V_M"),
        (dict(V_M=float("nan")), "V_M"),
        (dict(V_M=2.0), "V_M"),
        (dict(time_limit=-1.0), "time_limit"),
        (dict(contact="yes"), "contact"),
        (dict(device="gpu"), "device"),
        (dict(device=0), "device"),
        (dict(hessian="exact"), "hessian"),
        (dict(options="fast"), "options"),
        (dict(solver_procs=-1), "solver_procs"),
    ],
)
def test_engine_options_are_checked(world, kw, field):
    with pytest.raises(InputError) as ei:
        Engine(world, **kw)
    assert ei.value.field == field, str(ei.value)


def test_engine_batch_arguments_are_checked(world):
    for kw, field in (
        (dict(solver_procs=-3), "solver_procs"),
        (dict(nmono=1), "nmono"),
        (dict(error_layer="x"), "error_layer"),
        (dict(max_obstacles=-1), "max_obstacles"),
        (dict(options=PlannerOptions(), nmono=3), "nmono"),
    ):
        with pytest.raises(InputError) as ei:
            Engine([world, world], **kw)
        assert ei.value.field == field
    for worlds in ([], [world, "world"], "world"):
        with pytest.raises(InputError) as ei:
            Engine(worlds)
        assert ei.value.field == "worlds"
    with pytest.raises(TypeError, match="nmonoo"):
        Engine(world, nmonoo=8)
    eb = Engine([world, world])
    Q = np.array([world.q_start, world.q_start])
    for call, field in (
        (lambda: eb.plan(Q, None, None, np.zeros((3, 7))), "waypoints"),
        (lambda: eb.plan(Q, None, None, np.full((2, 7), np.nan)), "waypoints"),
        (lambda: eb.plan(Q * np.nan, None, None, Q), "q0"),
        (lambda: eb.plan(Q, None, None, Q, k_init=np.ones((1, 7))), "k_init"),
        (lambda: eb.reachable_sets(Q[:, :3]), "q0"),
        (lambda: eb.constraints(np.full((2, 7), np.nan)), "K"),
        (lambda: eb.bounds(np.zeros((3, 7))), "K"),
    ):
        with pytest.raises(InputError) as ei:
            call()
        assert ei.value.field == field
    res = eb.plan(Q, None, None, np.array([world.q_goal, world.q_goal]))
    assert [r.status for r in res] == ["certified", "certified"]


def test_planner_checks_its_arguments(world):
    p = Planner([world])
    with pytest.raises(InputError):
        p.plan(world.q_start, None, None, np.full(7, np.nan))
    with pytest.raises(InputError):
        Planner([world], PlannerOptions(error_layer="dense"))
    with pytest.raises(TypeError, match="PlannerOptions"):
        Planner([world], {"nmono": 8})
    with pytest.raises(TypeError, match="list of World"):
        Planner(world)
    with pytest.raises(TypeError, match="unexpected keyword argument 'nmono'"):
        Planner([world], nmono=8)  # the options travel in one PlannerOptions


def test_engine_batch_is_a_deprecated_alias(world):
    with pytest.warns(DeprecationWarning, match="EngineBatch"):
        eb = EngineBatch([world], nmono=10)
    assert isinstance(eb, Engine) and eb.nworld == 1 and eb.options.nmono == 10


@pytest.mark.parametrize("layer,expect", [("off", ""), ("er", "er"), ("box", "box"), (True, "er"), (False, "")])
def test_every_error_layer_is_reachable_through_the_api(world, layer, expect):
    eng = Engine(world, error_layer=layer)
    assert eng.planner.d.dense_err == expect and eng.options.error_layer == (expect or "off")
    eb = Engine([world, world], options=PlannerOptions(error_layer=layer))
    assert eb.planner.d.dense_err == expect


# ------------------------------------------------------------------------------------------------
# 2. Engine.bounds contains every term: sampling against Pinocchio / the numpy point RNEA


def _samples(eng, w, world, rng, k, n_per, layer, qd0):
    """Per interval, n_per samples of (t, e, e_dot, parameters) of world w (its start (q_start, qd0, 0),
    its k scale and [Delta]) inside the layer's assumptions, at k."""
    m = eng.m
    n_t = eng.d.n_t
    i = np.repeat(np.arange(n_t), n_per)
    u = rng.uniform(0, 1, i.size)
    u[: i.size // 10] = rng.choice([0.0, 1.0], i.size // 10)
    t = (i + u) * m.t_f / n_t
    x = rng.uniform(-1, 1, (i.size, 14))
    corner = rng.uniform(size=i.size) < 0.7
    x[corner] = np.sign(x[corner])
    e = x[:, :7] * m.eps_p
    if layer == "er":  # |r| <= eps = K_r eps_p: e_dot = r - K_r e
        ed = x[:, 7:] * m.k_r * m.eps_p - m.k_r * e
    else:  # the box |e_dot| <= eps_v
        ed = x[:, 7:] * m.eps_v
    K = np.broadcast_to(k, (i.size, 7))
    q_d, qd_d, qdd_d = desired_q_qd_qdd(world.q_start, qd0, np.zeros(7), m.kr_of(w), K, t, m.t_f)
    q, qd, qd_a, qdd_a = q_d - e, qd_d - ed, qd_d + m.k_r * e, qdd_d + m.k_r * ed
    iv = world.intervals
    pool = [sample_params(iv, rng) for _ in range(20)] + [vertex_params(iv, rng) for _ in range(20)]
    pick = rng.integers(0, len(pool), size=i.size)
    return i, pool, pick, (q, qd, qd_a, qdd_a)


def _misses(lo, hi, truth, tol=1e-9):
    return int(((truth < lo - tol) | (truth > hi + tol)).sum())


def _containment(eng, w, world, rng, layer, Ks, qd0=np.zeros(7), n_per=150, bounds_of=None):
    """Sampled true states of world w at its k against the bounds of world ``bounds_of`` (default w) of
    ``eng.bounds(K)`` for each K of ``Ks`` ((n_q,): every world's k, or (nworld, n_q): world w's is K[w]):
    (misses per quantity, largest sampled spread of f_n, largest bound width of f_n)."""
    arm = world.arm
    model = build_model(arm, arm.nominal)
    data = model.createData()
    bw = w if bounds_of is None else bounds_of
    misses, spread, width = {}, 0.0, 0.0
    for K in Ks:
        b = {key: Bounds(v.lo[bw], v.hi[bw], v.times) for key, v in eng.bounds(K).items()}
        k = K if np.ndim(K) == 1 else K[w]
        i, pool, pick, (q, qd, qd_a, qdd_a) = _samples(eng, w, world, rng, k, n_per, layer, qd0)
        mass, com, inert = (np.stack([getattr(p, a) for p in pool])[pick] for a in ("mass", "com", "inertia"))
        nom = arm.nominal
        tau_i, wr = passivity_rnea_batch(arm, mass, com, inert, q, qd, qd_a, qdd_a)
        tau_n, _ = passivity_rnea_batch(arm, nom.mass, nom.com, nom.inertia, q, qd, qd_a, qdd_a)
        # the point oracle against Pinocchio on a subset, where the passivity form is unique (qd_a = qd:
        # C(q, qd) qd is the Coriolis vector; for qd_a != qd each skew-consistent C gives its own form,
        # and the engine's is the numpy recursion's, ARMOUR's)
        sub = rng.choice(i.size, 100, replace=False)
        tau_pin = np.array([rnea_passivity(model, data, q[s], qd[s], qd[s], qdd_a[s])[:7] for s in sub])
        tau_ref, _ = passivity_rnea_batch(arm, nom.mass, nom.com, nom.inertia, q[sub], qd[sub], qd[sub], qdd_a[sub])
        np.testing.assert_allclose(tau_pin, tau_ref, atol=1e-8)
        for key, truth in (("q", q), ("qd", qd), ("tau", tau_n), ("tau_mismatch", tau_i - tau_n), ("wrench", wr)):
            misses[key] = misses.get(key, 0) + _misses(b[key].lo[i], b[key].hi[i], truth)
        hc = contact_constraints(wr, arm.obj.mu, arm.obj.contact_radius)
        misses["contact_rows"] = misses.get("contact_rows", 0) + int((hc > b["constraints"].hi[i, :3] + 1e-9).sum())
        spread = max(spread, float(np.ptp(wr[:, 2])))
        width = max(width, float((b["wrench"].hi[:, 2] - b["wrench"].lo[:, 2]).max()))
    return misses, spread, width


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("layer,nmono,V_M", [("off", 8, None), ("er", 10, 0.015), ("box", 8, 0.015)])
def test_engine_bounds_contain_sampled_truth(world, layer, nmono, V_M, device):
    rng = np.random.default_rng(7)
    eng = Engine(world, error_layer=layer, nmono=nmono, V_M=V_M, device=device)
    eng.reachable_sets(world.q_start)
    ks = [np.zeros(7), np.ones(7), -np.ones(7), rng.uniform(-1, 1, 7), np.sign(rng.uniform(-1, 1, 7))]
    misses, spread, width = _containment(eng, 0, world, rng, layer, ks)
    assert misses == {k: 0 for k in misses}, misses
    # the bounds are not vacuous: the normal force's width within 20x its sampled spread
    assert 0 < width < 20 * spread, (width, spread)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("layer,nmono,V_M", [("off", 8, None), ("er", 10, 0.015)])
def test_engine_batch_bounds_contain_each_worlds_truth(world, layer, nmono, V_M, device):
    """Two worlds in one Engine, with different obstacles, start states (q0, qd0), k boxes and [Delta]:
    each world's sampled truth lies inside its own bounds (one slice launch for both, world w at K[w]),
    and world 0's truth is not inside world 1's bounds (the world axis is not mixed up)."""
    from waitr_warp.model.uncertainty import intervals_from_percent

    rng = np.random.default_rng(11)
    q1 = np.asarray(world.q_start, float) + np.array([0.3, -0.2, 0.2, 0.25, -0.3, 0.2, 0.4])
    w1 = dataclasses.replace(
        world,
        q_start=q1,
        obstacles=list(world.obstacles[:2]),
        intervals=intervals_from_percent(world.arm.nominal, 6.0),
        planner=dataclasses.replace(world.planner, k_range=(0.05,) * 7),
    )
    worlds, qd0s = [world, w1], [np.zeros(7), np.full(7, 0.05)]
    assert len(w1.obstacles) != len(world.obstacles)
    eng = Engine(worlds, error_layer=layer, nmono=nmono, V_M=V_M, device=device)
    eng.reachable_sets(np.array([w.q_start for w in worlds]), np.array(qd0s))
    Ks = [np.zeros((2, 7)), np.array([np.ones(7), -np.ones(7)]), rng.uniform(-1, 1, (2, 7)), np.full(7, 0.5)]
    for w in (0, 1):
        misses, spread, width = _containment(eng, w, worlds[w], rng, layer, Ks, qd0=qd0s[w], n_per=60)
        assert misses == {k: 0 for k in misses}, (w, misses)
        assert 0 < width < 20 * spread, (w, width, spread)
    # world 0's states (its start, its k) against world 1's bounds: nearly every q sample lies outside
    cross, _, _ = _containment(eng, 0, world, rng, layer, Ks[:1], n_per=20, bounds_of=1)
    assert cross["q"] > 0.9 * 7 * 20 * eng.d.n_t, cross


def test_engine_bounds_include_the_dense_part():
    """With the dense layer the wrench bounds are wider than the polynomial part's radius alone
    would make them: the slice kernel adds sum_i |G_i(k)| (the gap issue 21 measured: 19-30 %)."""
    w = load_scenario("scenarios/default.toml")
    w = dataclasses.replace(w, planner=dataclasses.replace(w.planner, n_intervals=N_T))
    eng = Engine(w, error_layer="er", nmono=10, V_M=0.015)
    eng.reachable_sets(w.q_start)
    b = eng.bounds(np.zeros(7))
    H = read_arena(eng.d.arena)
    r_only = H.rad[:N_T, L.WOF, :3]
    width = 0.5 * (b["wrench"].hi[0, :, :3] - b["wrench"].lo[0, :, :3])
    assert (width > 1.5 * r_only).any() and (width >= r_only).all()


# ------------------------------------------------------------------------------------------------
# 3. the er layer's assumption is monitored


def _one_step_event(world, layer, reference):
    """Track a plan for one step from a state with |e| <= eps_p, |e_dot| <= eps_v but |r| = 2.7 eps."""
    from waitr_warp.sim.monitor import TrialMonitor
    from waitr_warp.sim.world import SimWorld
    from waitr_warp.trials.lockstep import drive_segment
    from waitr_warp.trials.run import PlanTracker, TrackRequest, TrialConfig, make_controller, tracking_bounds, tracking_eps_r

    cfg = TrialConfig(planner="waitr", error_layer=layer)
    eps_p, eps_v, kr = tracking_bounds(world, cfg)
    eps_r, K_r = tracking_eps_r(world, cfg)
    q0 = np.asarray(world.q_start, float)
    e, ed = np.full(7, 0.9 * eps_p), np.full(7, 0.9 * eps_v)
    sim = SimWorld(world.arm, world.obstacles, q0=q0 - e, timestep=0.001, params=world.arm.nominal)
    sim.reset(q0 - e, -ed)
    if reference:  # the numpy oracle: controller and per-step loop
        from oracle.loop import ReferenceTracker, numpy_controller

        ctrl, tracker = numpy_controller(world), ReferenceTracker
    else:
        (ctrl, _), tracker = make_controller(world, world.arm.nominal), PlanTracker
    trk = tracker(
        ctrl,
        TrialMonitor(),
        ~np.isfinite(world.arm.lower),
        eps_p,
        eps_v,
        kr,
        world.planner.t_final,
        0.001,
        sim.report(),
        eps_r=eps_r,
        K_r=K_r,
    )
    drive_segment(trk, TrackRequest((q0, np.zeros(7), np.zeros(7)), np.zeros(7), 0.001), sim.step, sim.report)
    return trk.tracking, eps_r


@pytest.mark.parametrize("reference", [False, True])
def test_er_layer_monitor_checks_r(world, reference):
    tr_off, eps_off = _one_step_event(world, "off", reference)
    tr_er, eps_er = _one_step_event(world, "er", reference)
    assert math.isinf(eps_off) and tr_off["event"] is None
    cs = world.controller
    assert eps_er == pytest.approx(cs.eps) and eps_er == pytest.approx(cs.K_r * cs.eps_p)
    assert tr_er["event"] is not None and tr_er["event"]["kind"] == "tracking_bound"
    assert "|r|" in tr_er["event"]["detail"]
    assert tr_er["max_r"] == pytest.approx(2.7 * eps_er, rel=1e-6)


# ------------------------------------------------------------------------------------------------
# 4. rounding cannot flip a verdict


def _craft(d, row: int, c: int, terms):
    """Write constraint slot CON + c of arena row ``row`` as sum of coef * k^key terms (CPU arena)."""
    A = d.arena
    s = L.CON + c
    key, coef, cnt, rad = A.key.numpy(), A.coef.numpy(), A.cnt.numpy(), A.rad.numpy()
    coef[row, s] = 0.0
    rad[row, s] = 0.0
    for m, (kk, cf) in enumerate(terms):
        key[row, s, m] = kk
        coef[row, s, m, 0] = cf
    cnt[row, s] = len(terms)


def test_rounding_cannot_flip_a_verdict_at_the_edge(world):
    """Terms 1e16 + 1 k_0^2 - 1e16 k_0^4 at k_0 = 1: float64 sums them to 0 (1e16 + 1 rounds to
    1e16), the exact value is 1 > 0. The slice (the re-check's value) and the screening sup must
    say "not certified"; an honest margin (-1 + 1e-3 k_0^2) stays certified."""
    m = R.make_model(world.arm, world.planner, world.controller, intervals=world.intervals, device="cpu")
    d = R.make_data(m, n_t=N_T, nmono=8)
    R.reach_all(m, d, world.q_start)
    _craft(d, 0, 0, [(0, 1e16), (2, 1.0), (4, -1e16)])
    _craft(d, 1, 0, [(0, -1.0), (2, 1e-3)])
    assert 1e16 + 1.0 - 1e16 == 0.0  # the unpadded float64 sum would certify
    sl = R.ConstraintSlicer(m, d, np.array([0 * L.NCON, 1 * L.NCON], np.int32), jacobian=False)
    v, _ = sl(np.array([1.0, 0, 0, 0, 0, 0, 0]))
    assert v[0] > 0.0 and v[1] < 0.0
    sup = wp.zeros((d.n_rows, L.NCON), dtype=wp.float64, device="cpu")
    wp.launch(kcon.constraint_sup, dim=(1, d.n_t, L.NCON), device="cpu", inputs=[d.n_t, d.arena], outputs=[sup])
    s = sup.numpy()
    assert s[0, 0] > 0.0 and s[1, 0] < 0.0
    assert 0 in R.screen(dataclasses.replace(d, con_sup=sup))


def _exact_row(H, t, s, x):
    """P(x) + rad of component 0 in exact rational arithmetic (floats are exact rationals)."""
    nf = len(x)
    alpha = key_exponents(H.key[t, s, : H.cnt[t, s]].astype(np.int64), nf)
    xs = [Fraction(float(v)) for v in x]
    tot = Fraction(float(H.rad[t, s, 0]))
    for mi in range(int(H.cnt[t, s])):
        mono = Fraction(1)
        for j in range(nf):
            mono *= xs[j] ** int(alpha[mi, j])
        tot += Fraction(float(H.coef[t, s, mi, 0])) * mono
    return tot


def test_padded_slices_bound_the_exact_values(world):
    """On real rows of the default scenario, the device's padded slice at k is >= the exact value of
    the row's PZ at k, and the padded sup >= the exact sup over K (dense layer off: no G_i)."""
    rng = np.random.default_rng(3)
    m = R.make_model(world.arm, world.planner, world.controller, intervals=world.intervals, device="cpu")
    d = R.make_data(m, n_t=N_T, nmono=8)
    R.reach_all(m, d, world.q_start)
    H = read_arena(d.arena)
    rows = np.arange(N_T * L.NCON, dtype=np.int32)
    sl = R.ConstraintSlicer(m, d, rows, jacobian=False)
    sup = d.con_sup.numpy()
    worst = 0.0
    for _ in range(3):
        x = rng.uniform(-1, 1, 7)
        x[:3] = np.sign(x[:3])
        v, _ = sl(x)
        for r in rng.choice(rows, 60, replace=False):
            t, c = divmod(int(r), L.NCON)
            exact = _exact_row(H, t, L.CON + c, x)
            assert Fraction(float(v[r])) >= exact, (r, float(v[r]), float(exact))
            assert Fraction(float(sup[t, c])) >= exact
            worst = max(worst, float(Fraction(float(v[r])) - exact))
    assert worst < 1e-9  # the pad is a rounding bound, not a margin that costs plans


def test_certified_plan_passes_with_padding(world, engine):
    """The pads (~1e-13 of a row's magnitude) leave plans certifiable: the default world's first plan."""
    res = engine.plan(world.q_start, None, None, world.q_goal)[0]
    assert res.status == "certified"
    ok, why = engine.planner.recheck(res.k)[0]
    assert ok, why


@pytest.mark.cuda
@pytest.mark.skipif(not HAS_CUDA, reason="no CUDA device on this machine")
@pytest.mark.parametrize("layer", ["off", "er"])
def test_engine_bounds_cuda_agree_with_cpu(world, layer):
    """The same bounds (rows, pads, dense part) on CUDA as on the CPU, float64 both, to rounding."""
    out = []
    for dev in ("cpu", "cuda:0"):
        eng = Engine(world, error_layer=layer, nmono=10, V_M=0.015, device=dev)
        eng.reachable_sets(world.q_start)
        out.append(eng.bounds(np.full(7, 0.3)))
    for key in ("q", "qd", "tau", "wrench", "constraints"):
        scale = 1.0 + np.abs(out[0][key].hi).max()
        np.testing.assert_allclose(out[1][key].lo, out[0][key].lo, rtol=1e-9, atol=1e-10 * scale)
        np.testing.assert_allclose(out[1][key].hi, out[0][key].hi, rtol=1e-9, atol=1e-10 * scale)
