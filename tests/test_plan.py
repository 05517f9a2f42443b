"""planning/plan.py (the production plan) against the numpy oracle's own copy (tests/oracle/reach.py)."""

from __future__ import annotations

import numpy as np
from oracle import reach as RR

from waitr_warp.planning import plan as P


def test_plan_equals_the_oracle_bitwise():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q0, qd0, qdd0 = rng.uniform(-2, 2, 7), rng.uniform(-1, 1, 7), rng.uniform(-3, 3, 7)
        kr, k, t_f = rng.uniform(0.01, 0.5, 7), rng.uniform(-1, 1, 7), float(rng.uniform(0.5, 3))
        for a, b in zip(P.bernstein_coefficients(q0, qd0, qdd0, t_f), RR.bernstein_coefficients(q0, qd0, qdd0, t_f)):
            assert np.array_equal(a, b)
        for t in (0.0, 0.3 * t_f, t_f, np.linspace(0, t_f, 5)):
            for a, b in zip(P.desired_state(q0, qd0, qdd0, kr, k, t, t_f), RR.desired_state(q0, qd0, qdd0, kr, k, t, t_f)):
                assert np.array_equal(a, b)


def test_plan_reference_holds_the_rest_point():
    q0, z, kr, k = np.linspace(-1, 1, 7), np.zeros(7), np.full(7, 0.2), np.linspace(-1, 1, 7)
    ref = P.plan_reference(q0, z, z, kr, k, 1.5)
    q_end = P.end_state(q0, z, z, kr, k, 1.5)
    assert np.allclose(q_end, q0 + kr * k)
    for t in (1.5, 2.0, 10.0):
        q, qd, qdd = ref(t)
        assert np.array_equal(q, q_end) and not qd.any() and not qdd.any()
    assert np.array_equal(ref(-1.0)[0], P.desired_state(q0, z, z, kr, k, 0.0, 1.5)[0])
