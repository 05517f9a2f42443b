"""The batched device NLP solver (issue 23 item 1; ``PlannerOptions(solver="device")``).

- Against IPOPT on the same batch (same worlds, sets, screened rows, starts): the same status, the
  cost within 1 % where both certify, k close.
- Every device-certified k passes the exact re-check and an independent sampled check: Pinocchio
  wrenches and torques along the planned trajectory at sampled true parameters (contact constraints,
  torque and position limits), by point computations that share no code with the sets.
- An obstacle on the only way to the waypoint: a world whose start is boxed in is never certified and
  brakes with the worst row named.
- CUDA against the CPU (skipped without CUDA, with the reason).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import HAS_CUDA
from oracle.reach import desired_state

from waitr_warp.bench.planning import batch_problems, cost_gaps
from waitr_warp.errors import InputError
from waitr_warp.model.dynamics import contact_constraints
from waitr_warp.model.pinocchio_model import build_model, rnea_extended
from waitr_warp.model.uncertainty import sample_params, vertex_params
from waitr_warp.options import PlannerOptions
from waitr_warp.planning.planner import Planner
from waitr_warp.scenes import geometry
from waitr_warp.scenes.scenario import load_scenario, make_world

NW = 6


@pytest.fixture(scope="module")
def batch():
    worlds, q0, qd0, wps = batch_problems(NW)
    opts = PlannerOptions(time_limit=600.0)
    ipo = Planner(worlds, opts)
    dev = Planner(worlds, dataclasses.replace(opts, solver="device"))
    ri = ipo.plan(q0, qd0, None, wps)
    rd = dev.plan(q0, qd0, None, wps)
    return dict(worlds=worlds, q0=q0, qd0=qd0, wps=wps, ipo=ipo, dev=dev, ri=ri, rd=rd)


def test_solver_option_is_checked():
    with pytest.raises(InputError, match="solver"):
        PlannerOptions(solver="gurobi")


def test_device_matches_ipopt_on_the_same_batch(batch):
    ri, rd = batch["ri"], batch["rd"]
    assert [r.status for r in rd] == [r.status for r in ri]
    assert sum(r.ok for r in rd) >= NW - 1  # clear cases: the batch's worlds are planned
    gaps = cost_gaps(rd, ri)
    assert len(gaps) == sum(r.ok for r in ri)
    assert max(abs(g) for g in gaps) < 1e-2, gaps
    for a, b in zip(rd, ri):
        if a.ok and b.ok:
            assert np.abs(a.k - b.k).max() < 0.1
            assert a.ipopt_status.startswith("device SQP") and a.times["solver"] == a.times["ipopt"] > 0


def test_device_matches_ipopt_on_random_states():
    """Random initial states as tests/test_planner.py draws them (some fast: infeasible): per problem the same
    status as IPOPT, the cost within 1 % where both certify; both outcomes are exercised."""
    from waitr_warp.scenes.worlds import generate_worlds

    rng = np.random.default_rng(0)
    seen, gaps = set(), []
    for w in [load_scenario("scenarios/default.toml")] + generate_worlds(1, seed=3):
        pi = Planner([w], PlannerOptions(time_limit=600.0))
        pd = Planner([w], PlannerOptions(time_limit=600.0, solver="device"))
        for trial in range(8):
            qd0 = rng.uniform(-0.6, 0.6, 7) * (trial % 3 == 2)
            q0 = w.q_start + rng.uniform(-0.05, 0.05, 7)
            wpt = q0 + rng.uniform(-0.5, 0.5, 7)
            a = pi.plan(q0, qd0, np.zeros(7), wpt)[0]
            b = pd.plan(q0, qd0, np.zeros(7), wpt)[0]
            assert a.status == b.status, (a.reason, b.reason)
            seen.add(b.status)
            if a.ok:
                gaps.append(abs(b.cost - a.cost) / max(abs(a.cost), 1e-12))
                assert pd.recheck(b.k)[0][0]
            else:
                assert b.k is None and b.reason
    assert {"certified", "infeasible"} <= seen, seen
    assert max(gaps) < 1e-2, gaps


def _sampled_violations(planner, w, world, q0, qd0, k, rng, n=60) -> int:
    """Pinocchio at n sampled times of world w's plan at k (true parameters sampled in [Delta] and at its
    vertices): contact constraints > 0, |nominal torque| > limit, q outside the limits. Returns the count."""
    arm = world.arm
    kr = planner.m.kr_of(w)
    models = [build_model(arm, sample_params(world.intervals, rng)) for _ in range(2)]
    models += [build_model(arm, vertex_params(world.intervals, rng)) for _ in range(2)]
    datas = [m.createData() for m in models]
    nom = build_model(arm)
    nom_d = nom.createData()
    bad = 0
    t_f = world.planner.t_final
    for s, t in enumerate(rng.uniform(0, t_f, n)):
        q, qd, qdd = desired_state(q0, qd0, np.zeros(7), kr, k, t, t_f)
        c = s % len(models)
        wr = rnea_extended(models[c], datas[c], q, qd, qdd)[1]
        bad += int((contact_constraints(wr, arm.obj.mu, arm.obj.contact_radius) > 0).sum())
        tau = rnea_extended(nom, nom_d, q, qd, qdd)[0]
        bad += int((np.abs(tau) > np.asarray(arm.torque_limit)).sum())
        bad += int(((q > arm.upper + 1e-12) | (q < arm.lower - 1e-12)).sum())
    return bad


def test_every_device_certified_k_passes_the_recheck_and_samples(batch):
    dev, rd = batch["dev"], batch["rd"]
    rng = np.random.default_rng(5)
    K = np.array([r.k if r.ok else np.zeros(7) for r in rd])
    verdicts = dev.recheck(K)
    n_cert = 0
    for w, r in enumerate(rd):
        if not r.ok:
            continue
        n_cert += 1
        assert np.all(np.abs(r.k) <= 1.0)
        ok, why = verdicts[w]
        assert ok, why
        assert _sampled_violations(dev, w, batch["worlds"][w], batch["q0"][w], batch["qd0"][w], r.k, rng) == 0
    assert n_cert >= 1


def test_sampled_check_can_fail(batch):
    """The sampled check is not vacuous: at a fast start far from rest, k = 1 breaks a torque or contact limit."""
    dev, w = batch["dev"], 0
    world = batch["worlds"][w]
    rng = np.random.default_rng(1)
    fast = np.full(7, 3.0)
    assert _sampled_violations(dev, w, world, batch["q0"][w], fast, np.ones(7), rng, n=30) > 0


def test_boxed_in_world_is_never_certified():
    """Obstacles around the tray's start pose (every k's plan starts there): no k is collision-free;
    the device solver's answer fails the re-check, the world brakes with the collision named."""
    w0 = load_scenario("scenarios/default.toml")
    _, p_tray, _ = geometry.tray_box(w0.arm, w0.q_start)
    w = make_world(w0.q_start, w0.q_goal, [(p_tray, (0.02, 0.02, 0.02))], arm=w0.arm, validate=False)
    p = Planner([w], PlannerOptions(time_limit=600.0, solver="device"))
    r = p.plan(w.q_start, np.zeros(7), np.zeros(7), w.q_goal)[0]
    assert r.status == "infeasible" and r.k is None
    assert "collision" in r.reason, r.reason
    assert "device SQP" in r.ipopt_status


def test_time_limit_applies():
    worlds, q0, qd0, wps = batch_problems(2)
    p = Planner(worlds, PlannerOptions(time_limit=1e-4, solver="device"))
    for r in p.plan(q0, qd0, None, wps):
        assert r.status == "timeout" and r.k is None and "time limit" in r.reason


def test_engine_plans_with_the_device_solver():
    from waitr_warp.api import Engine

    w = load_scenario("scenarios/default.toml")
    with pytest.raises(InputError, match="solver"):
        Engine(w, solver="cplex")
    eng = Engine(w, solver="device", time_limit=600.0)
    assert eng.options.solver == "device"
    wpt = w.q_start + 0.1 * (w.q_goal - w.q_start)
    r = eng.plan(w.q_start, np.zeros(7), np.zeros(7), wpt)[0]
    assert r.ok and r.ipopt_status.startswith("device SQP")
    assert eng.planner.recheck(r.k)[0][0]


def test_capacity_overflow_is_a_capacity_status():
    from waitr_warp.planning.device_solver import DeviceSolver

    worlds, q0, qd0, wps = batch_problems(2)
    p = Planner(worlds, PlannerOptions(time_limit=600.0, solver="device"))
    p.device_solver = DeviceSolver(2, 3)  # fewer rows than the screening keeps
    for r in p.plan(q0, qd0, None, wps):
        assert r.status == "capacity" and r.k is None and "exceed its capacity of 3" in r.reason


@pytest.mark.cuda
@pytest.mark.skipif(not HAS_CUDA, reason="no CUDA device on this machine")
def test_cuda_agrees_with_cpu():
    from waitr_warp.options import DEVICE_SOLVER
    from waitr_warp.planning.device_solver import DeviceSolver

    worlds, q0, qd0, wps = batch_problems(4)
    opts = PlannerOptions(time_limit=600.0, solver="device")
    rc = Planner(worlds, opts, device="cpu").plan(q0, qd0, None, wps)
    for bd in (1, 64):  # one lane per world, and the world's rows strided over 64 lanes (tile reductions)
        pg = Planner(worlds, opts, device="cuda:0")
        cap = pg.device_solver.m.capacity
        pg.device_solver = DeviceSolver(4, cap, settings=dataclasses.replace(DEVICE_SOLVER, block_dim=bd), device="cuda:0")
        rg = pg.plan(q0, qd0, None, wps)
        assert [r.status for r in rc] == [r.status for r in rg], bd
        for a, b in zip(rc, rg):
            if a.ok:
                # (CUDA may contract to FMAs and the lanes sum in another order: the SQP path may differ in its last bits)
                assert np.abs(a.k - b.k).max() < 1e-4 and abs(a.cost - b.cost) <= 1e-6 * max(1e-3, abs(a.cost)), bd


# Two worlds of the 1000-world bench batch (``batch_problems(1000)``: worlds 303 and 620, each moving at 0.05 rad/s
# toward its waypoint), where the first H100 run's device solver missed IPOPT: 303 converged in 3 iterations to
# another local minimum (cost 35 % above IPOPT's; the cost's minimiser as a second start finds IPOPT's), 620 was
# still moving after 30 SQP iterations (an infeasible point; it converges in 35).
_HARD = {
    303: dict(
        q_start=[
            -0.6536981554316026,
            -1.1756872133530467,
            -1.233326657218619,
            2.2693048913929657,
            -2.4666489490265233,
            1.949667151783792,
            -1.3868079348691342,
        ],
        q_goal=[
            0.13283192451843595,
            -0.3684541679754294,
            -0.6482461236152148,
            -1.1551153718237597,
            -1.0902704984511669,
            0.965907632036902,
            1.5540402130351856,
        ],
        wp=[
            -0.6221421521675641,
            -1.1433005961541294,
            -1.2098529164186649,
            2.131915337251094,
            -2.41142791681671,
            1.9101981989649326,
            -1.2688195500381243,
        ],
        obs=[
            (
                [-0.4620349822702849, -0.14953540552071742, 0.8320633677925807],
                [0.016471059937520766, 0.030052701896341627, 0.04173498514232876],
            ),
            (
                [-0.7861581537114332, -0.045835586731512015, 0.3951508455573394],
                [0.04595327219935846, 0.04412751258850367, 0.026269675769149965],
            ),
            (
                [-0.7511014427507612, 0.022635927959215298, 0.7370421933944264],
                [0.019204166518855956, 0.023420350854123254, 0.03593718980243167],
            ),
            (
                [0.659719866222927, 0.0788165369218643, 0.2857131456398293],
                [0.013096830708859586, 0.03026837771036893, 0.0228685127194711],
            ),
            (
                [0.55953024302453, -0.09817169186055252, 0.4323412846434116],
                [0.02013322399392485, 0.024707801088722933, 0.02788716316680232],
            ),
            (
                [-0.27595293018053324, -0.8185407742605904, 0.4568826953527778],
                [0.021570112480209798, 0.048776220791667387, 0.03692636934791814],
            ),
            (
                [-0.24887895329830567, 0.5951553612488741, 0.30632988673413775],
                [0.0329079560594452, 0.014902137311186173, 0.014114101451398877],
            ),
            (
                [-0.41987378395264907, -0.19545841941042985, 0.15266992712183894],
                [0.01390981976362002, 0.03145585749360061, 0.029544592553391154],
            ),
            (
                [-0.026229853618790044, 0.6296072385541361, 0.34027870426489487],
                [0.04833197343421118, 0.04566290663314495, 0.04228252741143493],
            ),
            (
                [-0.09515260464619313, 0.3578626587110677, 1.0152692998964248],
                [0.019683754970024833, 0.022437945058400584, 0.04925268238606009],
            ),
        ],
    ),
    620: dict(
        q_start=[
            -1.1100022439855053,
            -1.42300172010769,
            -1.0010600958144362,
            2.4374492581119425,
            -2.104409995618173,
            0.8837090467838111,
            -2.184738911747587,
        ],
        q_goal=[
            2.7185354929765575,
            0.4385698573915704,
            1.7345147145200652,
            2.2777175128894607,
            -1.5997191233903019,
            -0.7248872689748689,
            -2.4150113195430807,
        ],
        wp=[
            -0.9666408611185004,
            -1.353294303336092,
            -0.8986252199715016,
            2.4314680283432564,
            -2.085511610298781,
            0.8234744067865252,
            -2.193361569557373,
        ],
        obs=[
            (
                [-0.04038732334993281, 0.05738414778629942, 0.5056522033610982],
                [0.03859034333845486, 0.03918894020782102, 0.024348146434640436],
            ),
            (
                [0.2796256947817861, 0.4358570418272822, 0.6876267326659453],
                [0.022711585271989028, 0.036954897748106307, 0.02963226686896645],
            ),
            (
                [0.32763875141480003, 0.11632010135472627, 0.6173883279147309],
                [0.031249661790462277, 0.017059707873389587, 0.01263295225981452],
            ),
            (
                [0.34192421364024905, -0.24424683163160632, 0.4177672725806101],
                [0.022262957802912584, 0.03050064992488658, 0.04548938761729049],
            ),
            (
                [-0.051229057644754605, -0.38279951132386847, 0.6393283286160825],
                [0.045657239829269815, 0.021136834709973046, 0.04522784669150026],
            ),
            (
                [-0.6945128193581842, 0.06468691031831886, 0.15156427788165047],
                [0.04861017646012055, 0.028309995246290492, 0.04939670572847737],
            ),
            (
                [0.7315844105656703, -0.41916887566466543, 0.4409706980967861],
                [0.020744645933691547, 0.04413539918753859, 0.0373626815890127],
            ),
            (
                [-0.09086380110299308, -0.23518370350311735, 0.8287598704402495],
                [0.023746534060322264, 0.025452096743751852, 0.042527691388817526],
            ),
            (
                [0.8113086812731177, 0.09829427808074509, 0.5585365255165261],
                [0.03619019156357167, 0.04119264767960556, 0.047021426471150166],
            ),
            (
                [0.21941628215219844, 0.5112367959429, 0.8546276529463063],
                [0.016324212475640663, 0.037842914832000314, 0.013536651388208676],
            ),
        ],
    ),
}


def test_hard_worlds_of_the_1000_batch_match_ipopt():
    """A local minimum (world 303) and a slow convergence (world 620): the device solver certifies both, as IPOPT
    does on the same worlds, with a cost at most 1 % above IPOPT's, and its k passes the exact re-check."""
    from waitr_warp.scenes.scenario import Obstacle

    arm = load_scenario("scenarios/default.toml").arm
    worlds = [
        make_world(
            np.array(h["q_start"]),
            np.array(h["q_goal"]),
            [Obstacle(center=np.array(c), size=np.array(s)) for c, s in h["obs"]],
            arm=arm,
            validate=False,
        )
        for h in _HARD.values()
    ]
    q0 = np.array([h["q_start"] for h in _HARD.values()])
    qd0 = np.full((len(worlds), 7), 0.05)
    wps = np.array([h["wp"] for h in _HARD.values()])
    opts = PlannerOptions(time_limit=600.0)
    ri = Planner(worlds, opts).plan(q0, qd0, None, wps)
    pd = Planner(worlds, dataclasses.replace(opts, solver="device"))
    rd = pd.plan(q0, qd0, None, wps)
    assert [r.status for r in ri] == ["certified", "certified"], [r.reason for r in ri]
    assert [r.status for r in rd] == ["certified", "certified"], [r.ipopt_status for r in rd]
    for a, b in zip(rd, ri):
        assert a.cost <= b.cost * (1 + 1e-2), (a.cost, b.cost, a.ipopt_status)
    verdicts = pd.recheck(np.array([r.k for r in rd]))
    assert all(v[0] for v in verdicts), verdicts
