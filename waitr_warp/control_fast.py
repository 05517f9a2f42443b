"""The robust passivity controller of :mod:`waitr_warp.control` as one Warp CPU kernel per step.

Same math as :class:`waitr_warp.control.RobustController` (the reference and test oracle): the
passivity-RNEA forward pass and body Jacobians, the torque and energy regressors contracted on the
fly with Delta_0 and with the interval box (exact w_M and sup V over [Delta], as
``BoxBound.range``), and the law u = tau(Delta_0) + v. Results agree with the reference to
rounding (~1e-15 relative; tests/test_control_fast.py asserts 1e-9).

Why a kernel: the per-step numbers are ~10^4 flops on (8, 7, 3) arrays in an 8-step recursion; in
numpy that is hundreds of tiny calls (the reference: ~500 us a step), while a Warp CPU kernel does
it in a few microseconds, and a *recorded* launch (``wp.launch(..., record_cmd=True)``) costs ~2 us
from Python (a plain ``wp.launch`` ~20 us). All inputs and outputs are numpy buffers shared
zero-copy with the kernel, allocated once: a step is a few buffer writes, one launch and reads.

Two modes per launch: desired state given (``step``: q_d, qd_d, qdd_d copied into the input
buffers) or evaluated in the kernel from the Bernstein plan of the current segment (``set_plan`` +
``track``: the plan's coefficients are computed once per segment as
:func:`waitr_warp.reference.reach.desired_state` does, then q_d(t) is evaluated at the measured time,
holding the final position at rest for t >= t_f, like :func:`waitr_warp.certify.plan_reference`).
``track`` also returns the tracking-bound measurements of :func:`waitr_warp.run.trial_process`
(max |wrap(q_d - q)|, max |qd_d - qd|) and whether u is finite.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .control import BoxBound, theta_of
from .reference.reach import bernstein_coefficients

wp.config.quiet = True
wp.set_module_options({"enable_backward": False})

# prm layout (float64): constants, then per-launch values
P_KR, P_ALPHA, P_VM, P_ROBUST, P_G, P_TF, P_MODE, P_T, P_RMIN = range(9)
N_PRM = 9
# sc layout (float64 scalar outputs)
S_VNOM, S_VSUP, S_H, S_LAM, S_VNORM, S_E, S_ED, S_FINITE, S_NR, S_WN = range(10)
N_SC = 10
# box columns per body: m_lo, m_hi, c_lo (3), c_hi (3), p_lo (6), p_hi (6), i_lo (6), i_hi (6)
B_MLO, B_MHI, B_CLO, B_CHI, B_PLO, B_PHI, B_ILO, B_IHI = 0, 1, 2, 5, 8, 14, 20, 26
N_BOX = 32

f64 = wp.float64


@wp.func
def _bern5(c0: f64, c1: f64, c2: f64, c3: f64, c4: f64, c5: f64, s: f64):
    u = f64(1.0) - s
    return (c0 * u * u * u * u * u + f64(5.0) * c1 * s * u * u * u * u + f64(10.0) * c2 * s * s * u * u * u
            + f64(10.0) * c3 * s * s * s * u * u + f64(5.0) * c4 * s * s * s * s * u + c5 * s * s * s * s * s)


@wp.func
def _bern4(c0: f64, c1: f64, c2: f64, c3: f64, c4: f64, s: f64):
    u = f64(1.0) - s
    return (c0 * u * u * u * u + f64(4.0) * c1 * s * u * u * u + f64(6.0) * c2 * s * s * u * u
            + f64(4.0) * c3 * s * s * s * u + c4 * s * s * s * s)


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


@wp.struct
class StepData:
    """All buffers of one controller (one struct: a single launch argument; ctypes marshals
    each kernel argument separately, ~0.5 us apiece)."""

    joint_R: wp.array(dtype=wp.mat33d)
    joint_p: wp.array(dtype=wp.vec3d)
    theta0: wp.array2d(dtype=f64)
    box: wp.array2d(dtype=f64)
    armature: wp.array(dtype=f64)
    cont: wp.array(dtype=wp.int32)
    prm: wp.array(dtype=f64)
    beta: wp.array2d(dtype=f64)
    q: wp.array(dtype=f64)
    qd: wp.array(dtype=f64)
    q_d: wp.array(dtype=f64)
    qd_d: wp.array(dtype=f64)
    qdd_d: wp.array(dtype=f64)
    RW: wp.array(dtype=wp.mat33d)
    PW: wp.array(dtype=wp.vec3d)
    A: wp.array(dtype=wp.vec3d)
    W: wp.array(dtype=wp.vec3d)
    WA: wp.array(dtype=wp.vec3d)
    WD: wp.array(dtype=wp.vec3d)
    Jv: wp.array2d(dtype=wp.vec3d)
    Jw: wp.array2d(dtype=wp.vec3d)
    Y: wp.array2d(dtype=f64)
    e: wp.array(dtype=f64)
    e_dot: wp.array(dtype=f64)
    r: wp.array(dtype=f64)
    qd_a: wp.array(dtype=f64)
    qdd_a: wp.array(dtype=f64)
    u: wp.array(dtype=f64)
    tau0: wp.array(dtype=f64)
    w_M: wp.array(dtype=f64)
    v: wp.array(dtype=f64)
    E: wp.array2d(dtype=f64)
    sc: wp.array(dtype=f64)


@wp.kernel
def robust_step_kernel(d: StepData):
    n = d.q.shape[0]
    nb = n + 1
    K_r = d.prm[P_KR]
    zero = f64(0.0)
    # --- desired state (mode 1: the segment's Bernstein plan at time d.prm[P_T]) ---
    if d.prm[P_MODE] > f64(0.5):
        t_f = d.prm[P_TF]
        t = d.prm[P_T]
        for j in range(n):
            if t >= t_f:
                d.q_d[j] = d.beta[j, 5]
                d.qd_d[j] = zero
                d.qdd_d[j] = zero
            else:
                s = wp.max(t, zero) / t_f
                b0 = d.beta[j, 0]
                b1 = d.beta[j, 1]
                b2 = d.beta[j, 2]
                b3 = d.beta[j, 3]
                b4 = d.beta[j, 4]
                b5 = d.beta[j, 5]
                d.q_d[j] = _bern5(b0, b1, b2, b3, b4, b5, s)
                d0 = f64(5.0) * (b1 - b0) / t_f
                d1 = f64(5.0) * (b2 - b1) / t_f
                d2 = f64(5.0) * (b3 - b2) / t_f
                d3 = f64(5.0) * (b4 - b3) / t_f
                d4 = f64(5.0) * (b5 - b4) / t_f
                d.qd_d[j] = _bern4(d0, d1, d2, d3, d4, s)
                d.qdd_d[j] = _bern3(f64(4.0) * (d1 - d0) / t_f, f64(4.0) * (d2 - d1) / t_f,
                                  f64(4.0) * (d3 - d2) / t_f, f64(4.0) * (d4 - d3) / t_f, s)
    # --- errors, tracking-bound measurements ---
    e_max = zero
    ed_max = zero
    pi = wp.acos(f64(-1.0))  # (a Python float literal would enter the kernel as float32)
    two_pi = f64(2.0) * pi
    rr = zero
    for j in range(n):
        ej = d.q_d[j] - d.q[j]
        edj = d.qd_d[j] - d.qd[j]
        d.e[j] = ej
        d.e_dot[j] = edj
        d.qd_a[j] = d.qd_d[j] + K_r * ej
        d.qdd_a[j] = d.qdd_d[j] + K_r * edj
        d.r[j] = d.qd_a[j] - d.qd[j]
        rr += d.r[j] * d.r[j]
        ew = ej
        if d.cont[j] != 0:  # numpy's (d + pi) % (2 pi) - pi (floor modulo)
            m = wp.mod(ej + pi, two_pi)
            if m != zero and m < zero:
                m = m + two_pi
            ew = m - pi
        e_max = wp.max(e_max, wp.abs(ew))
        ed_max = wp.max(ed_max, wp.abs(edj))
    d.sc[S_E] = e_max
    d.sc[S_ED] = ed_max
    # --- forward pass (control.kinematics) ---
    a = wp.vec3d(zero, zero, d.prm[P_G])
    w = wp.vec3d()
    wa = wp.vec3d()
    wd = wp.vec3d()
    Rw = wp.identity(n=3, dtype=f64)
    pw = wp.vec3d()
    for f in range(nb):
        R = d.joint_R[f]
        if f < n:
            c = wp.cos(d.q[f])
            s = wp.sin(d.q[f])
            R = R * wp.mat33d(c, -s, zero, s, c, zero, zero, zero, f64(1.0))
        p = d.joint_p[f]
        Rt = wp.transpose(R)
        a = Rt * (a + wp.cross(wd, p) + wp.cross(w, wp.cross(wa, p)))
        wa_prev = Rt * wa
        if f < n:
            w = Rt * w + wp.vec3d(zero, zero, d.qd[f])
            wa = wa_prev + wp.vec3d(zero, zero, d.qd_a[f])
            wd = Rt * wd + wp.vec3d(d.qd[f] * wa_prev[1], -d.qd[f] * wa_prev[0], d.qdd_a[f])
        else:
            w = Rt * w
            wa = wa_prev
            wd = Rt * wd
        pw = pw + Rw * p
        Rw = Rw * R
        d.A[f] = a
        d.W[f] = w
        d.WA[f] = wa
        d.WD[f] = wd
        d.RW[f] = Rw
        d.PW[f] = pw
    # --- body Jacobians (body frame), zero for joints after the body ---
    for b in range(nb):
        RbT = wp.transpose(d.RW[b])
        for j in range(n):
            if j <= b:
                zj = wp.vec3d(d.RW[j][0, 2], d.RW[j][1, 2], d.RW[j][2, 2])
                d.Jv[b, j] = RbT * wp.cross(zj, d.PW[b] - d.PW[j])
                d.Jw[b, j] = RbT * zj
            else:
                d.Jv[b, j] = wp.vec3d()
                d.Jw[b, j] = wp.vec3d()
    # --- torque regressor rows (one body at a time), tau0 and the box range per joint ---
    wn2 = zero
    for j in range(n):
        t0 = zero
        lo = zero
        hi = zero
        for b in range(j, nb):  # Jv, Jw vanish for bodies before joint j (exact: the terms are zeros)
            jv = d.Jv[b, j]
            jw = d.Jw[b, j]
            ab = d.A[b]
            wb = d.W[b]
            wab = d.WA[b]
            wdb = d.WD[b]
            d.Y[b, 0] = wp.dot(jv, ab)
            yh = wp.cross(jv, wdb) + wp.cross(wp.cross(jv, wb), wab) - wp.cross(jw, ab)
            d.Y[b, 1] = yh[0]
            d.Y[b, 2] = yh[1]
            d.Y[b, 3] = yh[2]
            uu = wp.cross(jw, wab)
            jwd = wp.dot(jw, wdb)
            for k in range(6):
                yi = _bil(jw, wdb, k) + _bil(uu, wb, k)
                d.Y[b, 4 + k] = yi
                yp = -yi
                if k < 3:
                    yp = jwd - yi
                d.Y[b, 10 + k] = yp
            for k in range(16):
                t0 += d.Y[b, k] * d.theta0[b, k]
            rg = _box_range(d.Y, b, d.box, b)
            lo += rg[0]
            hi += rg[1]
        ta = d.armature[j] * d.qdd_a[j]
        t0 = t0 + ta
        d.tau0[j] = t0
        wm = wp.max(hi + ta - t0, t0 - (lo + ta))
        d.w_M[j] = wm
        wn2 += wm * wm
    # --- energy regressor at r, V at Delta_0 and its sup over the box ---
    vnom = zero
    vsup = zero
    for b in range(nb):
        vb = wp.vec3d()
        ob = wp.vec3d()
        for j in range(wp.min(b + 1, n)):
            vb = vb + d.Jv[b, j] * d.r[j]
            ob = ob + d.Jw[b, j] * d.r[j]
        d.E[b, 0] = wp.dot(vb, vb)
        x = f64(2.0) * wp.cross(vb, ob)
        d.E[b, 1] = x[0]
        d.E[b, 2] = x[1]
        d.E[b, 3] = x[2]
        oo = wp.dot(ob, ob)
        for k in range(6):
            qk = _bil(ob, ob, k)
            d.E[b, 4 + k] = qk
            if k < 3:
                d.E[b, 10 + k] = oo - qk
            else:
                d.E[b, 10 + k] = -qk
        for k in range(16):
            vnom += d.E[b, k] * d.theta0[b, k]
        vsup += _box_range(d.E, b, d.box, b)[1]
    rar = zero
    for j in range(n):
        rar += d.armature[j] * d.r[j] * d.r[j]
    V_nom = f64(0.5) * (vnom + rar)
    V_sup = f64(0.5) * (vsup + rar)
    h = d.prm[P_VM] - V_sup
    nr = wp.sqrt(rr)
    wn = wp.sqrt(wn2)
    lam = zero
    if d.prm[P_ROBUST] > f64(0.5) and nr > f64(1e-12):
        lam = wp.max(zero, wn - d.prm[P_ALPHA] * h / nr)
    finite = f64(1.0)
    vn2 = zero
    for j in range(n):
        vj = zero
        if lam != zero:
            vj = lam * d.r[j] / nr
        d.v[j] = vj
        vn2 += vj * vj
        uj = d.tau0[j] + vj
        d.u[j] = uj
        if not wp.isfinite(uj):
            finite = zero
    d.sc[S_VNOM] = V_nom
    d.sc[S_VSUP] = V_sup
    d.sc[S_H] = h
    d.sc[S_LAM] = lam
    d.sc[S_VNORM] = wp.sqrt(vn2)
    d.sc[S_FINITE] = finite
    d.sc[S_NR] = nr
    d.sc[S_WN] = wn


def direct_launcher(cmd):
    """A zero-argument callable that replays the recorded CPU launch ``cmd`` (wp.Launch) by calling
    the compiled kernel directly with its argument structure built once (``Launch.launch`` rebuilds
    it on every call: ~1.5 us of a ~4 us step). Falls back to ``cmd.launch`` where this Warp's
    internals differ or a CPU graph capture is active."""
    import ctypes

    cmd.launch()  # fills the kernel's invoke cache
    try:
        from warp._src import context as _ctx

        params = cmd.params
        ArgsStruct, fields = cmd.kernel._invoke_cache[(tuple(type(p) for p in params[1:]), False)]
        args = ArgsStruct()
        for i, f in enumerate(fields):
            setattr(args, f[0], params[1 + i])
        fwd, bounds, argp = cmd.hooks.forward, ctypes.byref(params[0]), ctypes.byref(args)
        capture = _ctx._get_apic_capture_for_device
        dev = cmd.device
        if cmd.adjoint or cmd.block_dim > 1 or capture(dev) is not None:
            return cmd.launch
    except Exception:  # noqa: BLE001 - any mismatch: the public path
        return cmd.launch

    def launch():
        fwd(bounds, argp)

    launch._keep = (params, args)  # the structures the pointers refer to
    return launch


def box_table(box: BoxBound) -> np.ndarray:
    """(n_b, N_BOX) the BoxBound's per-body intervals in the kernel's column layout."""
    return np.ascontiguousarray(np.concatenate(
        [box.m_lo[:, None], box.m_hi[:, None], box.c_lo, box.c_hi, box.p_lo, box.p_hi, box.i_lo, box.i_hi], 1))


class FastRobustController:
    """:class:`waitr_warp.control.RobustController` (same arguments, same results) as one recorded
    Warp CPU launch per step.

    :meth:`step` returns (u, info) like the reference (info without ``kin``; numpy copies);
    :meth:`set_plan` + :meth:`track` is the closed-loop path (u and the tracking measurements).
    """

    def __init__(self, arm, intervals, settings, robust: bool = True, nominal=None):
        self.arm, self.intervals, self.settings, self.robust = arm, intervals, settings, robust
        n = self.n = arm.n_q
        nb = n + 1
        dev = "cpu"
        self.armature = np.ascontiguousarray(arm.armature, float)
        self.theta0 = np.ascontiguousarray(theta_of(intervals.nominal if nominal is None else nominal))
        self.box = BoxBound(intervals)
        self._prm = np.zeros(N_PRM)
        self._prm[[P_KR, P_ALPHA, P_VM, P_ROBUST, P_G]] = [settings.K_r, settings.alpha, settings.V_M,
                                                           1.0 if robust else 0.0, arm.robot.gravity]
        self._prm[P_TF] = 1.0
        self._prm[P_RMIN] = 1e-12  # ||r|| below which v = 0 (RobustController.step)
        self._beta = np.zeros((n, 6))
        self._cont = np.ascontiguousarray((~np.isfinite(arm.lower)).astype(np.int32))
        z = lambda *s: np.zeros(s)  # noqa: E731
        self.q, self.qd, self.q_d, self.qd_d, self.qdd_d = z(n), z(n), z(n), z(n), z(n)
        self.e, self.e_dot, self.r, self.qd_a, self.qdd_a = z(n), z(n), z(n), z(n), z(n)
        self.u, self.tau0, self.w_M, self.v = z(n), z(n), z(n), z(n)
        self.E, self.sc = z(nb, 16), z(N_SC)
        self._keep = []  # numpy buffers the kernel arrays alias

        def arr(x, dtype=wp.float64):
            self._keep.append(x)
            return wp.array(x, dtype=dtype, device=dev, copy=False)

        jr = np.ascontiguousarray(arm.joint_R, float)
        jp = np.ascontiguousarray(arm.joint_p, float)
        sd = StepData()
        vals = dict(joint_R=arr(jr, wp.mat33d), joint_p=arr(jp, wp.vec3d), theta0=arr(self.theta0),
                    box=arr(box_table(self.box)), armature=arr(self.armature), cont=arr(self._cont, wp.int32),
                    prm=arr(self._prm), beta=arr(self._beta), q=arr(self.q), qd=arr(self.qd), q_d=arr(self.q_d),
                    qd_d=arr(self.qd_d), qdd_d=arr(self.qdd_d), RW=arr(np.zeros((nb, 3, 3)), wp.mat33d),
                    Jv=arr(np.zeros((nb, n, 3)), wp.vec3d), Jw=arr(np.zeros((nb, n, 3)), wp.vec3d),
                    Y=arr(np.zeros((nb, 16))), e=arr(self.e), e_dot=arr(self.e_dot), r=arr(self.r),
                    qd_a=arr(self.qd_a), qdd_a=arr(self.qdd_a), u=arr(self.u), tau0=arr(self.tau0),
                    w_M=arr(self.w_M), v=arr(self.v), E=arr(self.E), sc=arr(self.sc))
        for name in ("PW", "A", "W", "WA", "WD"):
            vals[name] = arr(np.zeros((nb, 3)), wp.vec3d)
        for name, val in vals.items():
            setattr(sd, name, val)
        self._data = sd
        args = [sd]
        self._cmd = wp.launch(robust_step_kernel, dim=1, inputs=args, device=dev, record_cmd=True)
        self._launch = direct_launcher(self._cmd)

    # --- per step --------------------------------------------------------------------------------
    def _info(self) -> dict:
        sc = self.sc
        return dict(e=self.e.copy(), e_dot=self.e_dot.copy(), r=self.r.copy(), qd_a=self.qd_a.copy(),
                    qdd_a=self.qdd_a.copy(), tau0=self.tau0.copy(), w_M=self.w_M.copy(),
                    V_nominal=float(sc[S_VNOM]), V_sup=float(sc[S_VSUP]), h=float(sc[S_H]),
                    lam=float(sc[S_LAM]), v=self.v.copy(), v_norm=float(sc[S_VNORM]), E=self.E.copy())

    def step(self, q, qd, q_d, qd_d, qdd_d):
        """One control step with the desired state given: (u (n_q,), info) as RobustController.step
        (info has no ``kin``; ``E`` is the energy regressor at r)."""
        self.q[:], self.qd[:] = q, qd
        self.q_d[:], self.qd_d[:], self.qdd_d[:] = q_d, qd_d, qdd_d
        self._prm[P_MODE] = 0.0
        self._launch()
        return self.u.copy(), self._info()

    def __call__(self, q, qd, q_d, qd_d, qdd_d) -> np.ndarray:
        """u only (the ``run_tracking`` controller signature)."""
        self.q[:], self.qd[:] = q, qd
        self.q_d[:], self.qd_d[:], self.qdd_d[:] = q_d, qd_d, qdd_d
        self._prm[P_MODE] = 0.0
        self._launch()
        return self.u.copy()

    def lyapunov(self, info, params) -> float:
        """V = 1/2 r^T M(q; params) r at the state of ``info`` (as RobustController.lyapunov)."""
        r = info["r"]
        th = params if isinstance(params, np.ndarray) else theta_of(params)
        return 0.5 * (float(np.sum(info["E"] * th)) + float(self.armature @ (r * r)))

    # --- closed loop: the desired state from the segment's plan -----------------------------------
    def set_plan(self, q0, qd0, qdd0, kr, k, t_f):
        """Track the Bernstein plan (q0, qd0, qdd0; k scaled by kr) of final time t_f from now on:
        its coefficients, as :func:`waitr_warp.reference.reach.desired_state` forms them."""
        a, c = bernstein_coefficients(q0, qd0, qdd0, t_f)
        self._beta[:] = a + np.outer(np.asarray(kr, float) * np.asarray(k, float), c)
        self._prm[P_TF] = float(t_f)

    def track(self, t: float, q, qd) -> np.ndarray:
        """u (a buffer, overwritten by the next call) at plan time t [s] and the measured (q, qd);
        afterwards ``sc[S_E]``, ``sc[S_ED]`` hold max |wrap(q_d - q)|, max |qd_d - qd| and
        ``sc[S_FINITE]`` is 1.0 when u is finite; q_d, qd_d, qdd_d hold the desired state."""
        self.q[:], self.qd[:] = q, qd
        prm = self._prm
        prm[P_MODE] = 1.0
        prm[P_T] = t
        self._launch()
        return self.u
