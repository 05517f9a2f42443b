"""Device code of the batched closed loop (:mod:`waitr_warp.sim.segment`): the robust controller, the
tracking-bound check and the contact monitor for ``nworld`` MuJoCo-Warp worlds at once.

One simulator step of the loop is five launches, all on device buffers (capturable in a CUDA graph):

1. :func:`controller_kernel` (dim nworld): q, qd from MuJoCo-Warp's qpos/qvel (float32 -> float64),
   the plan's desired state, :func:`waitr_warp.kernels.robust.robust_law` (u, exact w_M, sup V over
   [Delta]), V at the world's true parameters, the tracking check (max |wrap(q_d - q)|, max
   |qd_d - qd| against eps_p, eps_v: first breach step), u -> ``ctrl`` (float32);
2. ``mujoco_warp.step`` + ``mujoco_warp.kinematics`` (the positions at the new qpos, as BatchSim);
3. :func:`contact_kernel` (dim naconmax): arm/tray-obstacle and object-obstacle contacts of the step,
   per world (hit count, deepest penetration, pairs seen);
4. :func:`monitor_kernel` (dim nworld): the object's pose relative to the contact frame (creep-tolerant
   slide as :class:`waitr_warp.sim.monitor.TrialMonitor`, drift, tilt, gap), joint limit breaches,
   events (first step, value, count), non-finite state; sim time and plan time advance by dt.

:func:`segment_reset_kernel` opens a segment (clears the per-segment results), :func:`pack_kernel`
closes it (every per-world result into one (nworld, N_OUT) float64 array: one copy to the host).
Index layouts (``EV_*`` event kinds, ``O_*`` output columns, ``G_*`` geom kinds) are defined here.
"""

import warp as wp

from .robust import N_PRM, P_MODE, P_T, P_VM, S_E, S_ED, S_FINITE, S_R, StepData, robust_world  # noqa: F401

wp.set_module_options({"enable_backward": False})  # forward only: halves the compile

f64 = wp.float64

# event kinds, in waitr_warp.sim.monitor.KINDS order
EV_SLIP, EV_TIP, EV_LIFT, EV_COLL, EV_TORQUE, EV_JOINT, EV_VEL = range(7)
N_EV = 7
# geom kind bits (BatchSim's masks)
G_OBSTACLE, G_ARMSIDE, G_OBJECT = 1, 2, 4
# monitor thresholds (float64 array): slip [m], tilt [rad], gap [m], creep speed [m/s], dt [s]
T_SLIP, T_TILT, T_GAP, T_CREEP, T_DT = range(5)
N_THR = 5

# output columns (float64, per world): the O_* scalars, then q, qd, u (n_q each), then per event kind
# EVF fields (E_*: first step, its time [s], value, count, aux / aux2 ints (joint or geom ids), extra)
O_MAX_E, O_MAX_ED, O_BREACH_STEP, O_BREACH_E, O_BREACH_ED, O_MAX_V, O_LYAP_STEP = range(7)
O_MAX_SLIP, O_TOTAL_SLIP, O_SLIP, O_MAX_DRIFT, O_MAX_TILT, O_MAX_GAP, O_MAX_PEN = range(7, 14)
O_CTRL_FAULT, O_SIM_FAULT, O_TIME, O_PLAN_T, O_STEPS, O_OVERFLOW, O_NCOLL = range(14, 21)
O_BREACH_T, O_FAULT_T = 21, 22
N_FIXED = 23
E_STEP, E_TIME, E_VAL, E_CNT, E_AUX, E_AUX2, E_EXTRA = range(7)
EVF = 7


def n_out(n_q: int) -> int:
    """Columns of the packed output for n_q joints."""
    return N_FIXED + 3 * n_q + EVF * N_EV


@wp.struct
class LoopData:
    """Buffers of the batched loop (leading axis nworld where it has one; n_b = n_q + 1 bodies).

    Controller: ctl (kernels.robust.StepData, world axis nworld): the robust controller's model, inputs,
        scratch and outputs (q .. sc), the one controller state of every tracker.
    Model (constants, per world where shaped so):
        theta_true (nworld, n_b, 16) the simulated parameters (linear coords);
        eps (nworld, 3) eps_p [rad], eps_v [rad/s], eps_r [rad/s]
        (bound on |e_dot + K_r e|, inf: unchecked);
        lower, upper [rad], vlim [rad/s], tlim [N m] (n_q,); thr (N_THR,); qadr, vadr (n_q,) int32;
        site, obody: contact site and object body ids; bottom (k,) vec3d object bottom points [m];
        gkind (ngeom,) int32 G_* bits.
    State (kept across segments): time, plan_t (nworld,) [s]; rel0 (nworld, 3) [m] start pose;
        anchor (nworld, 2) [m], anchor_ok (nworld,) int32, last_t (nworld,) [s], slip (nworld,) [m]
        (TrialMonitor's slip anchor); dead (nworld,) int32 (a fault ended this world's segment).
    Scratch (per world): step_hit (nworld,) int32, step_pen (nworld,)
        float32 (this step's obstacle contacts).
    Segment results: see the O_* columns; ev_step, ev_cnt, ev_aux, ev_aux2 (nworld, N_EV) int32,
        ev_time [s], ev_val, ev_extra (nworld, N_EV) float64; pair_hit (nworld, ngeom, ngeom) int32 (geom a touched obstacle b).
    """

    # Controller
    ctl: StepData
    # Model
    theta_true: wp.array3d(dtype=f64)
    eps: wp.array2d(dtype=f64)
    lower: wp.array(dtype=f64)
    upper: wp.array(dtype=f64)
    vlim: wp.array(dtype=f64)
    tlim: wp.array(dtype=f64)
    thr: wp.array(dtype=f64)
    qadr: wp.array(dtype=wp.int32)
    vadr: wp.array(dtype=wp.int32)
    site: int
    obody: int
    bottom: wp.array(dtype=wp.vec3d)
    gkind: wp.array(dtype=wp.int32)
    # State
    time: wp.array(dtype=f64)
    plan_t: wp.array(dtype=f64)
    rel0: wp.array2d(dtype=f64)
    anchor: wp.array2d(dtype=f64)
    anchor_ok: wp.array(dtype=wp.int32)
    last_t: wp.array(dtype=f64)
    slip: wp.array(dtype=f64)
    dead: wp.array(dtype=wp.int32)
    # Scratch
    step_hit: wp.array(dtype=wp.int32)
    step_pen: wp.array(dtype=wp.float32)
    # Segment results
    res: wp.array2d(dtype=f64)  # (nworld, N_FIXED) the O_* scalars
    ev_step: wp.array2d(dtype=wp.int32)
    ev_time: wp.array2d(dtype=f64)
    ev_val: wp.array2d(dtype=f64)
    ev_extra: wp.array2d(dtype=f64)
    ev_cnt: wp.array2d(dtype=wp.int32)
    ev_aux: wp.array2d(dtype=wp.int32)
    ev_aux2: wp.array2d(dtype=wp.int32)
    pair_hit: wp.array3d(dtype=wp.int32)


@wp.kernel
def segment_reset_kernel(
    # Data out: LoopData (its per-segment results are cleared)
    d: LoopData,
):
    """Clear the per-segment results of every world (dim nworld)."""
    w = wp.tid()
    for i in range(N_FIXED):
        d.res[w, i] = f64(0.0)
    d.res[w, O_BREACH_STEP] = f64(-1.0)
    d.res[w, O_LYAP_STEP] = f64(-1.0)
    d.res[w, O_CTRL_FAULT] = f64(-1.0)
    d.res[w, O_SIM_FAULT] = f64(-1.0)
    d.res[w, O_MAX_GAP] = -f64(wp.inf)
    d.res[w, O_SLIP] = d.slip[w]
    for k in range(N_EV):
        d.ev_step[w, k] = -1
        d.ev_val[w, k] = f64(0.0)
        d.ev_time[w, k] = f64(0.0)
        d.ev_extra[w, k] = f64(0.0)
        d.ev_cnt[w, k] = 0
        d.ev_aux[w, k] = -1
        d.ev_aux2[w, k] = -1
    ng = d.pair_hit.shape[1]
    for a in range(ng):
        for b in range(ng):
            d.pair_hit[w, a, b] = 0
    d.step_hit[w] = 0
    d.step_pen[w] = wp.float32(0.0)
    d.dead[w] = 0


@wp.kernel
def controller_kernel(
    # Model: LoopData, which also carries the loop's state, scratch and results (written here)
    d: LoopData,
    # Data in:
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    # Data out:
    ctrl: wp.array2d(dtype=float),
):
    """Robust control of every world at its current state (dim nworld): u into ``ctrl``."""
    w = wp.tid()
    c = d.ctl
    n = c.q.shape[1]
    if d.dead[w] != 0:
        for j in range(n):
            ctrl[w, j] = float(0.0)
        return
    for j in range(n):
        c.q[w, j] = f64(qpos[w, d.qadr[j]])
        c.qd[w, j] = f64(qvel[w, d.vadr[j]])
    c.prm[w, P_MODE] = f64(1.0)
    c.prm[w, P_T] = d.plan_t[w]
    robust_world(c, w)
    k = d.res[w, O_STEPS]
    # tracking bound (PlanTracker's check, on the state before the step)
    e = c.sc[w, S_E]
    ed = c.sc[w, S_ED]
    d.res[w, O_MAX_E] = wp.max(d.res[w, O_MAX_E], e)
    d.res[w, O_MAX_ED] = wp.max(d.res[w, O_MAX_ED], ed)
    if (e > d.eps[w, 0] or ed > d.eps[w, 1] or c.sc[w, S_R] > d.eps[w, 2]) and d.res[w, O_BREACH_STEP] < f64(0.0):
        d.res[w, O_BREACH_STEP] = k
        d.res[w, O_BREACH_T] = d.time[w]
        d.res[w, O_BREACH_E] = e
        d.res[w, O_BREACH_ED] = ed
    # V = 1/2 r^T M(q; true parameters) r (Lemma 5 keeps it <= V_M)
    vt = f64(0.0)
    nb = c.E.shape[1]
    for b in range(nb):
        for i in range(16):
            vt += c.E[w, b, i] * d.theta_true[w, b, i]
    for j in range(n):
        vt += c.armature[j] * c.r[w, j] * c.r[w, j]
    ratio = f64(0.5) * vt / c.prm[w, P_VM]
    d.res[w, O_MAX_V] = wp.max(d.res[w, O_MAX_V], ratio)
    if ratio > f64(1.0) and d.res[w, O_LYAP_STEP] < f64(0.0):
        d.res[w, O_LYAP_STEP] = k
    if c.sc[w, S_FINITE] == f64(0.0):  # the trial would end here (controller_nonfinite)
        d.res[w, O_CTRL_FAULT] = k
        d.res[w, O_FAULT_T] = d.time[w]
        d.dead[w] = 1
        for j in range(n):
            ctrl[w, j] = float(0.0)
        return
    for j in range(n):
        ctrl[w, j] = float(c.u[w, j])


@wp.kernel
def contact_kernel(
    # Model: LoopData, which also carries the loop's state, scratch and results (written here)
    d: LoopData,
    # Data in:
    nacon: wp.array(dtype=int),
    geom: wp.array(dtype=wp.vec2i),
    dist: wp.array(dtype=float),
    worldid: wp.array(dtype=int),
):
    """Obstacle contacts of the step (dim naconmax): per world a hit count, the deepest penetration
    [m] and the (geom, obstacle) pairs (BatchSim.contacts' classification)."""
    c = wp.tid()
    if c >= nacon[0]:
        return
    g = geom[c]
    if g[0] < 0 or g[1] < 0:
        return
    w = worldid[c]
    if d.dead[w] != 0:
        return
    pen = wp.max(float(0.0), -dist[c])
    for o in range(2):
        a = g[o]
        b = g[1 - o]
        if (d.gkind[b] & G_OBSTACLE) != 0 and ((d.gkind[a] & G_ARMSIDE) != 0 or (d.gkind[a] & G_OBJECT) != 0):
            wp.atomic_add(d.step_hit, w, 1)
            wp.atomic_max(d.step_pen, w, pen)
            d.pair_hit[w, a, b] = 1


@wp.func
def _event(d: LoopData, w: int, kind: int, k: f64, t: f64, value: f64, aux: int, aux2: int, count: int, extra: f64):
    """TrialMonitor._event: the first occurrence (step, time, value, ids, extra) and a count."""
    if d.ev_step[w, kind] < 0:
        d.ev_step[w, kind] = int(k)
        d.ev_time[w, kind] = t
        d.ev_extra[w, kind] = extra
        d.ev_val[w, kind] = value
        d.ev_aux[w, kind] = aux
        d.ev_aux2[w, kind] = aux2
    d.ev_cnt[w, kind] = d.ev_cnt[w, kind] + count


@wp.func
def mat33_f64(m: wp.mat33f) -> wp.mat33d:
    """A float32 3x3 (MuJoCo-Warp's poses) as float64, element by element."""
    return wp.mat33d(
        f64(m[0, 0]),
        f64(m[0, 1]),
        f64(m[0, 2]),
        f64(m[1, 0]),
        f64(m[1, 1]),
        f64(m[1, 2]),
        f64(m[2, 0]),
        f64(m[2, 1]),
        f64(m[2, 2]),
    )


@wp.kernel
def monitor_kernel(
    # Model: LoopData, which also carries the loop's state, scratch and results (written here)
    d: LoopData,
    # Data in:
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    site_xpos: wp.array2d(dtype=wp.vec3),
    site_xmat: wp.array2d(dtype=wp.mat33),
    xpos: wp.array2d(dtype=wp.vec3),
    xmat: wp.array2d(dtype=wp.mat33),
    nacon: wp.array(dtype=int),
    geom: wp.array(dtype=wp.vec2i),
    dist: wp.array(dtype=float),
    worldid: wp.array(dtype=int),
):
    """The state after the step (dim nworld): TrialMonitor.update's measurements and events."""
    w = wp.tid()
    dt = d.thr[T_DT]
    t_prev = d.time[w]
    t = t_prev + dt  # BatchSim.time after the step (float64, one dt per step)
    d.time[w] = t
    d.plan_t[w] = d.plan_t[w] + dt
    k = d.res[w, O_STEPS]
    d.res[w, O_STEPS] = k + f64(1.0)
    hits = d.step_hit[w]
    pen = f64(d.step_pen[w])
    d.step_hit[w] = 0
    d.step_pen[w] = wp.float32(0.0)
    if d.dead[w] != 0:
        return
    # non-finite state: the simulator diverged (run.sim_fault); the trial would end before this report
    finite = int(1)
    for i in range(qpos.shape[1]):
        if not wp.isfinite(qpos[w, i]):
            finite = 0
    for i in range(qvel.shape[1]):
        if not wp.isfinite(qvel[w, i]):
            finite = 0
    if finite == 0:
        d.res[w, O_SIM_FAULT] = k
        d.res[w, O_FAULT_T] = t_prev  # the last good state's time (run.sim_fault's convention)
        d.dead[w] = 1
        return
    # object pose relative to the contact frame (BatchSim._object_rel, float64 from float32)
    sp = site_xpos[w, d.site]
    sR = site_xmat[w, d.site]
    op = xpos[w, d.obody]
    oR = xmat[w, d.obody]
    R = mat33_f64(sR)
    Ro = mat33_f64(oR)
    dp = wp.vec3d(f64(op[0]) - f64(sp[0]), f64(op[1]) - f64(sp[1]), f64(op[2]) - f64(sp[2]))
    rel = wp.transpose(R) * dp
    Rrel = wp.transpose(R) * Ro
    dx = rel[0] - d.rel0[w, 0]
    dy = rel[1] - d.rel0[w, 1]
    drift = wp.sqrt(dx * dx + dy * dy)
    tilt = wp.atan2(wp.sqrt(Rrel[0, 2] * Rrel[0, 2] + Rrel[1, 2] * Rrel[1, 2]), Rrel[2, 2])
    z = wp.vec3d(Rrel[2, 0], Rrel[2, 1], Rrel[2, 2])
    gap = rel[2] + wp.dot(d.bottom[0], z)
    for i in range(1, d.bottom.shape[0]):
        gap = wp.min(gap, rel[2] + wp.dot(d.bottom[i], z))
    # creep-tolerant slide (TrialMonitor._update_slip)
    px = rel[0]
    py = rel[1]
    slide = f64(0.0)
    if d.anchor_ok[w] == 0 or t - d.last_t[w] < f64(0.0):
        d.anchor[w, 0] = px
        d.anchor[w, 1] = py
        d.anchor_ok[w] = 1
    else:
        ax = d.anchor[w, 0]
        ay = d.anchor[w, 1]
        ddx = px - ax
        ddy = py - ay
        nrm = wp.sqrt(ddx * ddx + ddy * ddy)
        stp = d.thr[T_CREEP] * (t - d.last_t[w])
        if nrm <= stp:
            ax = px
            ay = py
        else:
            f = stp / nrm
            ax = ax + ddx * f
            ay = ay + ddy * f
        d.anchor[w, 0] = ax
        d.anchor[w, 1] = ay
        slide = wp.sqrt((px - ax) * (px - ax) + (py - ay) * (py - ay))
    d.last_t[w] = t
    if slide > d.slip[w]:
        d.res[w, O_TOTAL_SLIP] = d.res[w, O_TOTAL_SLIP] + (slide - d.slip[w])
    d.slip[w] = slide
    d.res[w, O_SLIP] = slide
    d.res[w, O_MAX_SLIP] = wp.max(d.res[w, O_MAX_SLIP], slide)
    d.res[w, O_MAX_DRIFT] = wp.max(d.res[w, O_MAX_DRIFT], drift)
    d.res[w, O_MAX_TILT] = wp.max(d.res[w, O_MAX_TILT], tilt)
    d.res[w, O_MAX_GAP] = wp.max(d.res[w, O_MAX_GAP], gap)
    if slide > d.thr[T_SLIP]:
        _event(d, w, EV_SLIP, k, t, slide, -1, -1, 1, drift)
    if tilt > d.thr[T_TILT]:
        _event(d, w, EV_TIP, k, t, tilt, -1, -1, 1, f64(0.0))
    if gap > d.thr[T_GAP]:
        _event(d, w, EV_LIFT, k, t, gap, -1, -1, 1, f64(0.0))
    if hits > 0:
        d.res[w, O_MAX_PEN] = wp.max(d.res[w, O_MAX_PEN], pen)
        d.res[w, O_NCOLL] = d.res[w, O_NCOLL] + f64(1.0)
        if d.ev_step[w, EV_COLL] < 0:  # first collision: the deepest pair (a rare, one-off scan)
            ba = int(-1)
            bb = int(-1)
            best = float(-1.0)
            for c in range(nacon[0]):
                g = geom[c]
                if worldid[c] == w and g[0] >= 0 and g[1] >= 0:
                    p = wp.max(float(0.0), -dist[c])
                    for o in range(2):
                        a = g[o]
                        b = g[1 - o]
                        if (d.gkind[b] & G_OBSTACLE) != 0 and ((d.gkind[a] & G_ARMSIDE) != 0 or (d.gkind[a] & G_OBJECT) != 0):
                            if p > best:
                                best = p
                                ba = a
                                bb = b
            _event(d, w, EV_COLL, k, t, pen, ba, bb, 1, f64(0.0))
        else:
            d.ev_cnt[w, EV_COLL] = d.ev_cnt[w, EV_COLL] + 1
    # joint limits (limit_breaches' order: below lower, above upper, velocity, torque)
    n = d.ctl.q.shape[1]
    nlo = int(0)
    nvel = int(0)
    ntq = int(0)
    jp = int(-1)
    jv = int(-1)
    jt = int(-1)
    for j in range(n):
        qj = f64(qpos[w, d.qadr[j]])
        if qj < d.lower[j]:
            nlo += 1
            if jp < 0:
                jp = j
    for j in range(n):
        qj = f64(qpos[w, d.qadr[j]])
        if qj > d.upper[j]:
            nlo += 1
            if jp < 0:
                jp = j
    for j in range(n):
        vj = f64(qvel[w, d.vadr[j]])
        if wp.abs(vj) > d.vlim[j]:
            nvel += 1
            if jv < 0:
                jv = j
        if wp.abs(d.ctl.u[w, j]) > d.tlim[j]:
            ntq += 1
            if jt < 0:
                jt = j
    if nlo > 0:
        _event(d, w, EV_JOINT, k, t, f64(qpos[w, d.qadr[jp]]), jp, -1, nlo, f64(0.0))
    if nvel > 0:
        _event(d, w, EV_VEL, k, t, f64(qvel[w, d.vadr[jv]]), jv, -1, nvel, f64(0.0))
    if ntq > 0:
        _event(d, w, EV_TORQUE, k, t, d.ctl.u[w, jt], jt, -1, ntq, f64(0.0))


@wp.kernel
def pack_kernel(
    # Model: LoopData, which also carries the loop's state, scratch and results (written here)
    d: LoopData,
    # Data in:
    qpos: wp.array2d(dtype=float),
    qvel: wp.array2d(dtype=float),
    overflow: wp.array(dtype=int),
    # Data out:
    out: wp.array2d(dtype=f64),
):
    """Every per-world result of the segment into one row of ``out`` (dim nworld)."""
    w = wp.tid()
    n = d.ctl.q.shape[1]
    d.res[w, O_TIME] = d.time[w]
    d.res[w, O_PLAN_T] = d.plan_t[w]
    d.res[w, O_OVERFLOW] = f64(overflow[w])
    for i in range(N_FIXED):
        out[w, i] = d.res[w, i]
    for j in range(n):
        out[w, N_FIXED + j] = f64(qpos[w, d.qadr[j]])
        out[w, N_FIXED + n + j] = f64(qvel[w, d.vadr[j]])
        out[w, N_FIXED + 2 * n + j] = d.ctl.u[w, j]
    base = N_FIXED + 3 * n
    for kk in range(N_EV):
        o = base + EVF * kk
        out[w, o + E_STEP] = f64(d.ev_step[w, kk])
        out[w, o + E_TIME] = d.ev_time[w, kk]
        out[w, o + E_VAL] = d.ev_val[w, kk]
        out[w, o + E_CNT] = f64(d.ev_cnt[w, kk])
        out[w, o + E_AUX] = f64(d.ev_aux[w, kk])
        out[w, o + E_AUX2] = f64(d.ev_aux2[w, kk])
        out[w, o + E_EXTRA] = d.ev_extra[w, kk]


@wp.kernel
def countdown_kernel(
    # Data out:
    remaining: wp.array(dtype=wp.int32),
    cond: wp.array(dtype=wp.int32),
):
    """One step done (dim 1): the condition of a device-side step loop (wp.capture_while)."""
    r = remaining[0] - 1
    remaining[0] = r
    if r > 0:
        cond[0] = 1
    else:
        cond[0] = 0
