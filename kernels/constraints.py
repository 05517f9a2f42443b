"""Constraint PZs per interval and their slicing with Jacobians (WAITR eq. 16-19, ARMOUR input bound).

Constraints (each must be <= 0 for every t in the interval and every Delta in [Delta]):
  0 h_sep  = -f_z
  1 h_slip = f_x^2 + f_y^2 - mu^2 f_z^2
  2 h_tip  = n_x^2 + n_y^2 - r^2 f_z^2       ((n_hat x n_o)^2 - r^2 (n_hat . f_o)^2, n_hat = z)
  3+j      =  tau_j(Delta_0) + v_bound_j - u_lim_j
  10+j     = -tau_j(Delta_0) + v_bound_j - u_lim_j
  17+j, 24+j = q_j - q_hi_j, q_lo_j - q_j       (position limits; a continuous joint's limits are
                                                 +-inf and its rows the constant -1: never binding)
  31+j, 38+j = qd_j - qd_lim_j, -qd_lim_j - qd_j (velocity limits)
with the robust input bound v_bound_j = max(ARMOUR's alpha eps (sigma_M - sigma_m) + (||w_M|| + w_M,j) / 2,
||w_M|| + alpha eps (sigma_M - sigma_m) / 2) and w_M,j = sup over the interval's reachable set of
|tau_j(Delta) - tau_j(Delta_0)|. The second term is what the control law itself implies
(|v_j| <= lambda <= ||w_M|| + alpha (sigma_M - sigma_m) ||r|| / 2 with ||r|| <= eps): ARMOUR's form alone does
not follow from the law when alpha eps (sigma_M - sigma_m) < ||w_M|| - w_M,j (a counterexample is in
tests/test_control.py), so the constraint takes the larger of the two.
The optimizer sees sup(h(k)) = slice value + radius and its gradient in k.
"""

import warp as wp

from .layout import CON, NCON, NQ, QD, TAU, TS1, TS2, TS3, WOF, WON, Q
from .pz import (
    Arena,
    fp_pad,
    monomial_dx,
    pz_add_const,
    pz_dense_mag,
    pz_dense_sup,
    pz_dense_sup_dx,
    pz_eval_c,
    pz_inf,
    pz_mul,
    pz_scale,
    pz_set_scalar,
    pz_sup,
    pz_sup_padded,
    vec9d,
)
from .rnea import pz_component
from .rows import C_Q_HI, C_QD_HI, C_SEP, C_SLIP, C_TAU_HI, C_TAU_LO, C_TIP

wp.set_module_options({"enable_backward": False, "max_unroll": 1})


@wp.kernel
def constraints_pz(
    # Model:
    mu: wp.float64,
    r: wp.float64,
    u_lim: wp.array(dtype=wp.float64),
    alpha_eps_dsigma: wp.float64,
    q_lo: wp.array(dtype=wp.float64),
    q_hi: wp.array(dtype=wp.float64),
    qd_lim: wp.array(dtype=wp.float64),
    # Data in:
    n_t: int,
    # Data out:
    A: Arena,
    wm_out: wp.array2d(dtype=wp.float64),
):
    """Build the NCON constraint PZs (table: kernels/rows.py) of world w, interval t (thread) from TAU
    and WOF/WON. A: arena rows w * n_t + t; wm_out: (nworld * n_t, n_q) mismatch bounds w_M [N m]."""
    w, it = wp.tid()
    t = w * n_t + it
    one = wp.float64(1.0)
    # contact constraints from the interval-parameter wrench
    pz_component(A, t, TS1, WOF, 0)
    pz_component(A, t, TS2, WOF, 1)
    pz_component(A, t, TS3, WOF, 2)
    pz_scale(A, t, CON + C_SEP, TS3, -one)
    pz_mul(A, t, CON + C_SLIP, TS1, TS1, one, 0)
    pz_mul(A, t, CON + C_SLIP, TS2, TS2, one, 1)
    pz_mul(A, t, CON + C_SLIP, TS3, TS3, -mu * mu, 1)
    pz_mul(A, t, CON + C_TIP, TS3, TS3, -r * r, 0)
    pz_component(A, t, TS1, WON, 0)
    pz_component(A, t, TS2, WON, 1)
    pz_mul(A, t, CON + C_TIP, TS1, TS1, one, 1)
    pz_mul(A, t, CON + C_TIP, TS2, TS2, one, 1)
    # model-mismatch bound w_M per joint over the whole interval set
    norm2 = wp.float64(0.0)
    for j in range(NQ):
        wm = wp.max(pz_sup(A, t, TAU + 7 + j, 0), -pz_inf(A, t, TAU + 7 + j, 0))
        wm_out[t, j] = wm
        norm2 += wm * wm
    norm = wp.sqrt(norm2)
    for j in range(NQ):
        vb = wp.max(alpha_eps_dsigma + wp.float64(0.5) * (norm + wm_out[t, j]), norm + wp.float64(0.5) * alpha_eps_dsigma)
        c = vec9d()
        c[0] = vb - u_lim[j]
        pz_scale(A, t, CON + C_TAU_HI + j, TAU + j, one)
        pz_add_const(A, t, CON + C_TAU_HI + j, c)
        pz_scale(A, t, CON + C_TAU_LO + j, TAU + j, -one)
        pz_add_const(A, t, CON + C_TAU_LO + j, c)
    # joint position and velocity limits over the interval (PZ bounds with the tracking error);
    # side 1 is the _LO kind, NQ rows after the _HI kind (kernels/rows.py)
    for j in range(NQ):
        for side in range(2):
            sg = one - wp.float64(2.0 * float(side))
            c = vec9d()
            lim = vec9d()
            lim_q = q_hi[j]
            if side == 1:
                lim_q = -q_lo[j]
            if wp.isfinite(lim_q):
                pz_scale(A, t, CON + C_Q_HI + NQ * side + j, Q + j, sg)
                c[0] = -lim_q
                pz_add_const(A, t, CON + C_Q_HI + NQ * side + j, c)
            else:
                # no position limit (continuous joint): a constant -1 row, screened out as always satisfied
                pz_set_scalar(A, t, CON + C_Q_HI + NQ * side + j, -one, wp.float64(0.0))
            pz_scale(A, t, CON + C_QD_HI + NQ * side + j, QD + j, sg)
            lim[0] = -qd_lim[j]
            pz_add_const(A, t, CON + C_QD_HI + NQ * side + j, lim)


@wp.kernel
def constraint_sup(
    # Data in:
    n_t: int,
    A: Arena,
    # Data out:
    sup_out: wp.array2d(dtype=wp.float64),
):
    """sup over the whole box K of every constraint PZ, (nworld * n_t, NCON): <= 0 holds for all k."""
    w, it, c = wp.tid()
    t = w * n_t + it
    sup_out[t, c] = pz_sup_padded(A, t, CON + c, 0)


@wp.func
def con_row_value(A: Arena, t: int, s: int, x: wp.array(dtype=wp.float64)) -> wp.float64:
    """sup of constraint slot s of arena row t at k = x: slice + radius + the dense error part's sup +
    the bound of its own rounding (``fp_pad``). The one formula of every certified constraint value
    (the slicers, the re-check, the candidate scorer)."""
    r0 = A.rad[t, s][0]
    pv = pz_eval_c(A, t, s, x, x.shape[0], 0)
    return pv[0] + r0 + pz_dense_sup(A, t, s, x, 0) + fp_pad(pv[1] + r0 + pz_dense_mag(A, t, s, x, 0))


@wp.kernel
def slice_constraints(
    # Data in:
    n_t: int,
    A: Arena,
    x: wp.array2d(dtype=wp.float64),
    rows: wp.array(dtype=wp.int32),
    want_jac: int,
    # Data out:
    val: wp.array(dtype=wp.float64),
    jac: wp.array2d(dtype=wp.float64),
):
    """Listed constraints at their world's k: val[i] = sup h(k) (slice + radius + dense error part +
    the bound of its own rounding, ``fp_pad``), jac[i, :] = dh/dk.

    rows: (n_rows,) flattened indices (w * n_t + t) * NCON + c; x: (nx, n_q) slice points, row i of
    world w is sliced at x[w % nx] (nx = 1: one point for every listed row). want_jac = 0: values
    only (jac is not written).
    """
    i = wp.tid()
    row = rows[i]
    t = row // NCON
    s = CON + row % NCON
    xw = x[(t // n_t) % x.shape[0]]
    nf = xw.shape[0]
    val[i] = con_row_value(A, t, s, xw)
    if want_jac == 0:
        return
    for d in range(nf):
        g = wp.float64(0.0)
        for m in range(1, A.cnt[t, s]):
            g += A.coef[t, s, m][0] * monomial_dx(A.key[t, s, m], xw, nf, d)
        jac[i, d] = g + pz_dense_sup_dx(A, t, s, xw, 0, d)
