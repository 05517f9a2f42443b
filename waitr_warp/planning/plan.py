"""The plan: WAITR's degree-5 Bernstein trajectory q_d(t; k) from the state at the start of an iteration.

Each joint j follows a Bernstein polynomial in s = t / t_f whose first three coefficients match the
initial state (q0, qd0, qdd0), and whose last three rest at q0 + k_scale_j k_j (at rest at t_f). The k-free part
A_j(s) and the k part C(s) (the same for every joint) have the coefficients of
:func:`bernstein_coefficients`; :func:`desired_state` evaluates the plan at a time, :func:`plan_reference`
holds its final position after t_f. The planners (the cost's q_d(t_p; k)), the tracking controllers (the
desired state they track), the segment kernels (the coefficients they evaluate) and the trials use these.

The trajectory kernels (``kernels/trajectory.py``) enclose the same polynomials over the box of k; the
numpy test oracle (``tests/oracle/reach.py``) has its own copy of these formulas, and the tests compare
the two (tests/test_plan.py).
"""

from __future__ import annotations

from math import comb

import numpy as np


def bernstein_coefficients(q0, qd0, qdd0, t_f):
    """(n_q, 6) Bernstein coefficients of A_j(s) (the k-free part) and (6,) of C(s) (the k part, times k_scale_j k_j)."""
    q0, qd0, qdd0 = (np.asarray(x, float) for x in (q0, qd0, qdd0))
    a = np.stack([q0, q0 + t_f * qd0 / 5, q0 + 2 * t_f * qd0 / 5 + t_f**2 * qdd0 / 20, q0, q0, q0], axis=1)
    return a, np.array([0.0, 0, 0, 1, 1, 1])


def _bernstein(coefs, s):
    """Bernstein polynomial(s) of the coefficient rows ``coefs`` at s in [0, 1]."""
    n = coefs.shape[-1] - 1
    basis = np.array([comb(n, i) * s**i * (1 - s) ** (n - i) for i in range(n + 1)])
    return coefs @ basis


def desired_state(q0, qd0, qdd0, k_scale, k, t, t_f):
    """Desired q_d, qd_d, qdd_d (each (n_q,)) at time t in [0, t_f] [s] of the plan with parameter k (n_q,) in
    [-1, 1]^n_q and k scale k_scale (n_q,) [rad]."""
    a, c = bernstein_coefficients(q0, qd0, qdd0, t_f)
    beta = a + np.outer(np.asarray(k_scale) * np.asarray(k), c)
    s = t / t_f
    d1 = 5 * np.diff(beta, axis=1) / t_f
    d2 = 4 * np.diff(d1, axis=1) / t_f
    return _bernstein(beta, s), _bernstein(d1, s), _bernstein(d2, s)


def end_state(q0, qd0, qdd0, k_scale, k, t_f):
    """(n_q,) where the plan comes to rest at t_f."""
    return desired_state(q0, qd0, qdd0, k_scale, k, t_f, t_f)[0]


def plan_reference(q0, qd0, qdd0, k_scale, k, t_f):
    """t [s] -> (q_d, qd_d, qdd_d) of the plan; holds the final position (at rest) for t > t_f."""
    q0, qd0, qdd0, k_scale, k = (np.asarray(x, float) for x in (q0, qd0, qdd0, k_scale, k))
    q_end = end_state(q0, qd0, qdd0, k_scale, k, t_f)
    z = np.zeros_like(q0)

    def ref(t: float):
        if t >= t_f:
            return q_end, z, z
        return desired_state(q0, qd0, qdd0, k_scale, k, max(t, 0.0), t_f)

    return ref
