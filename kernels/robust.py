"""The robust passivity controller's per-step math as Warp functions (device code, any device).

One controller state with a world axis (:class:`StepData`), used by
:class:`waitr_warp.tracking.control.BatchController` (the MuJoCo C trials: one recorded CPU launch per step)
and by :mod:`waitr_warp.kernels.closed_loop` (all worlds of a MuJoCo-Warp batch per launch, CPU or CUDA).
The math is that of the numpy test oracle (tests/oracle/control.py, ``RobustController``):
passivity-RNEA forward pass, body Jacobians, torque and energy regressors contracted on the fly with
Delta_0 and with the interval box (exact w_M and sup V over [Delta]), u = tau(Delta_0) + v.
All float64. Layout constants of the ``prm``, ``sc`` and ``box`` arrays live here.
"""

import warp as wp

# prm layout (float64): constants, then per-launch values
P_KR, P_ALPHA, P_VM, P_ROBUST, P_G, P_TF, P_MODE, P_T, P_RMIN = range(9)
N_PRM = 9
# sc layout (float64 scalar outputs)
# S_E, S_ED, S_R: max_j |wrap(q_d - q)_j|, |qd_d - qd|_j, |r_j| with r = e_dot + K_r e (the tracking
# measurements the monitor holds against eps_p, eps_v and, for the dense (e, r) error layer, eps)
S_VNOM, S_VSUP, S_H, S_LAM, S_VNORM, S_E, S_ED, S_FINITE, S_NR, S_WN, S_R = range(11)
N_SC = 11
# box columns per body: m_lo, m_hi, c_lo (3), c_hi (3), p_lo (6), p_hi (6), i_lo (6), i_hi (6)
B_MLO, B_MHI, B_CLO, B_CHI, B_PLO, B_PHI, B_ILO, B_IHI = 0, 1, 2, 5, 8, 14, 20, 26
N_BOX = 32

wp.set_module_options({"enable_backward": False})  # forward only: halves the compile

f64 = wp.float64


@wp.func
def _bern5(c0: f64, c1: f64, c2: f64, c3: f64, c4: f64, c5: f64, s: f64):
    u = f64(1.0) - s
    return (
        c0 * u * u * u * u * u
        + f64(5.0) * c1 * s * u * u * u * u
        + f64(10.0) * c2 * s * s * u * u * u
        + f64(10.0) * c3 * s * s * s * u * u
        + f64(5.0) * c4 * s * s * s * s * u
        + c5 * s * s * s * s * s
    )


@wp.func
def _bern4(c0: f64, c1: f64, c2: f64, c3: f64, c4: f64, s: f64):
    u = f64(1.0) - s
    return (
        c0 * u * u * u * u
        + f64(4.0) * c1 * s * u * u * u
        + f64(6.0) * c2 * s * s * u * u
        + f64(4.0) * c3 * s * s * s * u
        + c4 * s * s * s * s
    )


@wp.func
def _bern3(c0: f64, c1: f64, c2: f64, c3: f64, s: f64):
    u = f64(1.0) - s
    return c0 * u * u * u + f64(3.0) * c1 * s * u * u + f64(3.0) * c2 * s * s * u + c3 * s * s * s


@wp.func
def _rng(coef: f64, lo: f64, hi: f64):
    """(min, max) of coef * x over x in [lo, hi]."""
    a = coef * lo
    b = coef * hi
    return wp.vec2d(wp.min(a, b), wp.max(a, b))


@wp.func
def _bil(x: wp.vec3d, y: wp.vec3d, k: int):
    """k-th six-coordinate of x^T I y (I symmetric): [x0y0, x1y1, x2y2, x0y1+x1y0, x0y2+x2y0, x1y2+x2y1]."""
    if k < 3:
        return x[k] * y[k]
    if k == 3:
        return x[0] * y[1] + x[1] * y[0]
    if k == 4:
        return x[0] * y[2] + x[2] * y[0]
    return x[1] * y[2] + x[2] * y[1]


@wp.func
def _box_range(y: wp.array2d(dtype=f64), row: int, box: wp.array2d(dtype=f64), b: int):
    """(lo, hi) of y[row] . theta_b over body b's box (BoxBound.range for one body)."""
    hl = f64(0.0)
    hh = f64(0.0)
    for i in range(3):
        r = _rng(y[row, 1 + i], box[b, B_CLO + i], box[b, B_CHI + i])
        hl += r[0]
        hh += r[1]
    pl = f64(0.0)
    ph = f64(0.0)
    il = f64(0.0)
    ih = f64(0.0)
    for i in range(6):
        r = _rng(y[row, 10 + i], box[b, B_PLO + i], box[b, B_PHI + i])
        pl += r[0]
        ph += r[1]
        ri = _rng(y[row, 4 + i], box[b, B_ILO + i], box[b, B_IHI + i])
        il += ri[0]
        ih += ri[1]
    g_lo = y[row, 0] + hl + pl
    g_hi = y[row, 0] + hh + ph
    mg_lo = g_lo * box[b, B_MLO]
    if g_lo < f64(0.0):
        mg_lo = g_lo * box[b, B_MHI]
    mg_hi = g_hi * box[b, B_MLO]
    if g_hi > f64(0.0):
        mg_hi = g_hi * box[b, B_MHI]
    return wp.vec2d(mg_lo + il, mg_hi + ih)


@wp.func
def robust_law(
    # Model:
    joint_R: wp.array(dtype=wp.mat33d),  # (n_b,) fixed joint rotations
    joint_p: wp.array(dtype=wp.vec3d),  # (n_b,) joint offsets [m]
    theta0: wp.array2d(dtype=f64),  # (n_b, 16) Delta_0 in linear coordinates
    box: wp.array2d(dtype=f64),  # (n_b, N_BOX) the interval box [Delta]
    armature: wp.array(dtype=f64),  # (n_q,) [kg m^2]
    cont: wp.array(dtype=wp.int32),  # (n_q,) 1 = continuous joint (errors wrapped)
    prm: wp.array(dtype=f64),  # (N_PRM,) gains, V_M, gravity, plan final time, mode, plan time
    beta: wp.array2d(dtype=f64),  # (n_q, 6) Bernstein coefficients of the plan [rad]
    # Data in:
    q: wp.array(dtype=f64),  # (n_q,) [rad]
    qd: wp.array(dtype=f64),  # (n_q,) [rad/s]
    # Data in (mode 0) / out (mode 1): the desired state
    q_d: wp.array(dtype=f64),
    qd_d: wp.array(dtype=f64),
    qdd_d: wp.array(dtype=f64),
    # scratch: world rotations/positions, origin acceleration, w, w_a, w_dot per body, Jacobians, Y
    RW: wp.array(dtype=wp.mat33d),
    PW: wp.array(dtype=wp.vec3d),
    A: wp.array(dtype=wp.vec3d),
    W: wp.array(dtype=wp.vec3d),
    WA: wp.array(dtype=wp.vec3d),
    WD: wp.array(dtype=wp.vec3d),
    Jv: wp.array2d(dtype=wp.vec3d),  # (n_b, n_q)
    Jw: wp.array2d(dtype=wp.vec3d),  # (n_b, n_q)
    Y: wp.array2d(dtype=f64),  # (n_b, 16)
    # Data out:
    e: wp.array(dtype=f64),
    e_dot: wp.array(dtype=f64),
    r: wp.array(dtype=f64),
    qd_a: wp.array(dtype=f64),
    qdd_a: wp.array(dtype=f64),
    u: wp.array(dtype=f64),  # (n_q,) torque [N m]
    tau0: wp.array(dtype=f64),
    w_M: wp.array(dtype=f64),
    v: wp.array(dtype=f64),
    E: wp.array2d(dtype=f64),  # (n_b, 16) energy regressor at r
    sc: wp.array(dtype=f64),  # (N_SC,) scalars (V, h, lambda, tracking measurements, finite flag)
):
    """One control step of one world (mode prm[P_MODE] = 0: q_d, qd_d, qdd_d given; 1: from
    the Bernstein plan ``beta`` at plan time prm[P_T] [s], held at rest for t >= prm[P_TF])."""
    n = q.shape[0]
    nb = n + 1
    K_r = prm[P_KR]
    zero = f64(0.0)
    # --- desired state (mode 1: the segment's Bernstein plan at time prm[P_T]) ---
    if prm[P_MODE] > f64(0.5):
        t_f = prm[P_TF]
        t = prm[P_T]
        for j in range(n):
            if t >= t_f:
                q_d[j] = beta[j, 5]
                qd_d[j] = zero
                qdd_d[j] = zero
            else:
                s = wp.max(t, zero) / t_f
                b0 = beta[j, 0]
                b1 = beta[j, 1]
                b2 = beta[j, 2]
                b3 = beta[j, 3]
                b4 = beta[j, 4]
                b5 = beta[j, 5]
                q_d[j] = _bern5(b0, b1, b2, b3, b4, b5, s)
                d0 = f64(5.0) * (b1 - b0) / t_f
                d1 = f64(5.0) * (b2 - b1) / t_f
                d2 = f64(5.0) * (b3 - b2) / t_f
                d3 = f64(5.0) * (b4 - b3) / t_f
                d4 = f64(5.0) * (b5 - b4) / t_f
                qd_d[j] = _bern4(d0, d1, d2, d3, d4, s)
                qdd_d[j] = _bern3(
                    f64(4.0) * (d1 - d0) / t_f,
                    f64(4.0) * (d2 - d1) / t_f,
                    f64(4.0) * (d3 - d2) / t_f,
                    f64(4.0) * (d4 - d3) / t_f,
                    s,
                )
    # --- errors, tracking-bound measurements ---
    e_max = zero
    ed_max = zero
    r_max = zero
    pi = wp.acos(f64(-1.0))  # (a Python float literal would enter the kernel as float32)
    two_pi = f64(2.0) * pi
    rr = zero
    for j in range(n):
        ej = q_d[j] - q[j]
        edj = qd_d[j] - qd[j]
        e[j] = ej
        e_dot[j] = edj
        qd_a[j] = qd_d[j] + K_r * ej
        qdd_a[j] = qdd_d[j] + K_r * edj
        r[j] = qd_a[j] - qd[j]
        rr += r[j] * r[j]
        ew = ej
        if cont[j] != 0:  # numpy's (d + pi) % (2 pi) - pi (floor modulo)
            m = wp.mod(ej + pi, two_pi)
            if m != zero and m < zero:
                m = m + two_pi
            ew = m - pi
        e_max = wp.max(e_max, wp.abs(ew))
        ed_max = wp.max(ed_max, wp.abs(edj))
        r_max = wp.max(r_max, wp.abs(edj + K_r * ew))
    sc[S_E] = e_max
    sc[S_ED] = ed_max
    sc[S_R] = r_max
    # --- forward pass (control.kinematics) ---
    a = wp.vec3d(zero, zero, prm[P_G])
    w = wp.vec3d()
    wa = wp.vec3d()
    wd = wp.vec3d()
    Rw = wp.identity(n=3, dtype=f64)
    pw = wp.vec3d()
    for f in range(nb):
        R = joint_R[f]
        if f < n:
            c = wp.cos(q[f])
            s = wp.sin(q[f])
            R = R * wp.mat33d(c, -s, zero, s, c, zero, zero, zero, f64(1.0))
        p = joint_p[f]
        Rt = wp.transpose(R)
        a = Rt * (a + wp.cross(wd, p) + wp.cross(w, wp.cross(wa, p)))
        wa_prev = Rt * wa
        if f < n:
            w = Rt * w + wp.vec3d(zero, zero, qd[f])
            wa = wa_prev + wp.vec3d(zero, zero, qd_a[f])
            wd = Rt * wd + wp.vec3d(qd[f] * wa_prev[1], -qd[f] * wa_prev[0], qdd_a[f])
        else:
            w = Rt * w
            wa = wa_prev
            wd = Rt * wd
        pw = pw + Rw * p
        Rw = Rw * R
        A[f] = a
        W[f] = w
        WA[f] = wa
        WD[f] = wd
        RW[f] = Rw
        PW[f] = pw
    # --- body Jacobians (body frame), zero for joints after the body ---
    for b in range(nb):
        RbT = wp.transpose(RW[b])
        for j in range(n):
            if j <= b:
                zj = wp.vec3d(RW[j][0, 2], RW[j][1, 2], RW[j][2, 2])
                Jv[b, j] = RbT * wp.cross(zj, PW[b] - PW[j])
                Jw[b, j] = RbT * zj
            else:
                Jv[b, j] = wp.vec3d()
                Jw[b, j] = wp.vec3d()
    # --- torque regressor rows (one body at a time), tau0 and the box range per joint ---
    wn2 = zero
    for j in range(n):
        t0 = zero
        lo = zero
        hi = zero
        for b in range(j, nb):  # Jv, Jw vanish for bodies before joint j (exact: the terms are zeros)
            jv = Jv[b, j]
            jw = Jw[b, j]
            ab = A[b]
            wb = W[b]
            wab = WA[b]
            wdb = WD[b]
            Y[b, 0] = wp.dot(jv, ab)
            yh = wp.cross(jv, wdb) + wp.cross(wp.cross(jv, wb), wab) - wp.cross(jw, ab)
            Y[b, 1] = yh[0]
            Y[b, 2] = yh[1]
            Y[b, 3] = yh[2]
            uu = wp.cross(jw, wab)
            jwd = wp.dot(jw, wdb)
            for k in range(6):
                yi = _bil(jw, wdb, k) + _bil(uu, wb, k)
                Y[b, 4 + k] = yi
                yp = -yi
                if k < 3:
                    yp = jwd - yi
                Y[b, 10 + k] = yp
            for k in range(16):
                t0 += Y[b, k] * theta0[b, k]
            rg = _box_range(Y, b, box, b)
            lo += rg[0]
            hi += rg[1]
        ta = armature[j] * qdd_a[j]
        t0 = t0 + ta
        tau0[j] = t0
        wm = wp.max(hi + ta - t0, t0 - (lo + ta))
        w_M[j] = wm
        wn2 += wm * wm
    # --- energy regressor at r, V at Delta_0 and its sup over the box ---
    vnom = zero
    vsup = zero
    for b in range(nb):
        vb = wp.vec3d()
        ob = wp.vec3d()
        for j in range(wp.min(b + 1, n)):
            vb = vb + Jv[b, j] * r[j]
            ob = ob + Jw[b, j] * r[j]
        E[b, 0] = wp.dot(vb, vb)
        x = f64(2.0) * wp.cross(vb, ob)
        E[b, 1] = x[0]
        E[b, 2] = x[1]
        E[b, 3] = x[2]
        oo = wp.dot(ob, ob)
        for k in range(6):
            qk = _bil(ob, ob, k)
            E[b, 4 + k] = qk
            if k < 3:
                E[b, 10 + k] = oo - qk
            else:
                E[b, 10 + k] = -qk
        for k in range(16):
            vnom += E[b, k] * theta0[b, k]
        vsup += _box_range(E, b, box, b)[1]
    rar = zero
    for j in range(n):
        rar += armature[j] * r[j] * r[j]
    V_nom = f64(0.5) * (vnom + rar)
    V_sup = f64(0.5) * (vsup + rar)
    h = prm[P_VM] - V_sup
    nr = wp.sqrt(rr)
    wn = wp.sqrt(wn2)
    lam = zero
    if prm[P_ROBUST] > f64(0.5) and nr > prm[P_RMIN]:
        lam = wp.max(zero, wn - prm[P_ALPHA] * h / nr)
    finite = f64(1.0)
    vn2 = zero
    for j in range(n):
        vj = zero
        if lam != zero:
            vj = lam * r[j] / nr
        v[j] = vj
        vn2 += vj * vj
        uj = tau0[j] + vj
        u[j] = uj
        if not wp.isfinite(uj):
            finite = zero
    sc[S_VNOM] = V_nom
    sc[S_VSUP] = V_sup
    sc[S_H] = h
    sc[S_LAM] = lam
    sc[S_VNORM] = wp.sqrt(vn2)
    sc[S_FINITE] = finite
    sc[S_NR] = nr
    sc[S_WN] = wn


# ------------------------------------------------------------------------------------------------
# the controller's state with a world axis (waitr_warp.tracking.control.BatchController; the batched
# loop of waitr_warp.kernels.closed_loop carries one as LoopData.ctl)


@wp.struct
class StepData:
    """All buffers of the controllers of nworld worlds (one struct: a single launch argument; ctypes
    marshals each kernel argument separately, ~0.5 us apiece). n_b = n_q + 1 bodies.

    Model: joint_R (n_b,) mat33d, joint_p (n_b,) vec3d [m], armature (n_q,) [kg m^2], cont (n_q,) int32
        (1: continuous joint); theta0 (nworld, n_b, 16) Delta_0 in linear coordinates; box (nworld, n_b,
        N_BOX) [Delta]; prm (nworld, N_PRM) gains, V_M, gravity, plan final time, mode, plan time;
        beta (nworld, n_q, 6) Bernstein coefficients of the plan [rad].
    Data in: q (nworld, n_q) [rad], qd [rad/s]; q_d, qd_d, qdd_d (nworld, n_q) in (mode 0) or out (mode 1).
    Scratch: RW, PW, A, W, WA, WD (nworld, n_b); Jv, Jw (nworld, n_b, n_q); Y (nworld, n_b, 16).
    Data out: e, e_dot, r, qd_a, qdd_a, u [N m], tau0, w_M, v (nworld, n_q); E (nworld, n_b, 16) energy
        regressor at r; sc (nworld, N_SC) scalars.
    """

    # Model
    joint_R: wp.array(dtype=wp.mat33d)
    joint_p: wp.array(dtype=wp.vec3d)
    armature: wp.array(dtype=f64)
    cont: wp.array(dtype=wp.int32)
    theta0: wp.array3d(dtype=f64)
    box: wp.array3d(dtype=f64)
    prm: wp.array2d(dtype=f64)
    beta: wp.array3d(dtype=f64)
    # Data in
    q: wp.array2d(dtype=f64)
    qd: wp.array2d(dtype=f64)
    q_d: wp.array2d(dtype=f64)
    qd_d: wp.array2d(dtype=f64)
    qdd_d: wp.array2d(dtype=f64)
    # Scratch
    RW: wp.array2d(dtype=wp.mat33d)
    PW: wp.array2d(dtype=wp.vec3d)
    A: wp.array2d(dtype=wp.vec3d)
    W: wp.array2d(dtype=wp.vec3d)
    WA: wp.array2d(dtype=wp.vec3d)
    WD: wp.array2d(dtype=wp.vec3d)
    Jv: wp.array3d(dtype=wp.vec3d)
    Jw: wp.array3d(dtype=wp.vec3d)
    Y: wp.array3d(dtype=f64)
    # Data out
    e: wp.array2d(dtype=f64)
    e_dot: wp.array2d(dtype=f64)
    r: wp.array2d(dtype=f64)
    qd_a: wp.array2d(dtype=f64)
    qdd_a: wp.array2d(dtype=f64)
    u: wp.array2d(dtype=f64)
    tau0: wp.array2d(dtype=f64)
    w_M: wp.array2d(dtype=f64)
    v: wp.array2d(dtype=f64)
    E: wp.array3d(dtype=f64)
    sc: wp.array2d(dtype=f64)


@wp.func
def robust_world(
    # Data in/out: StepData (world w's row of every per-world buffer)
    d: StepData,
    w: int,
):
    """One control step (:func:`robust_law`) of world ``w``."""
    robust_law(
        d.joint_R,
        d.joint_p,
        d.theta0[w],
        d.box[w],
        d.armature,
        d.cont,
        d.prm[w],
        d.beta[w],
        d.q[w],
        d.qd[w],
        d.q_d[w],
        d.qd_d[w],
        d.qdd_d[w],
        d.RW[w],
        d.PW[w],
        d.A[w],
        d.W[w],
        d.WA[w],
        d.WD[w],
        d.Jv[w],
        d.Jw[w],
        d.Y[w],
        d.e[w],
        d.e_dot[w],
        d.r[w],
        d.qd_a[w],
        d.qdd_a[w],
        d.u[w],
        d.tau0[w],
        d.w_M[w],
        d.v[w],
        d.E[w],
        d.sc[w],
    )


@wp.kernel
def robust_step_kernel(
    # Data out: StepData (the controllers' model, inputs and outputs in one struct)
    d: StepData,
):
    """One controller step of every world (dim nworld)."""
    robust_world(d, wp.tid())
