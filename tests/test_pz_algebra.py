"""PZ algebra kernels against the numpy reference, op by op, on every device.

Layer 1 of the test plan: exact operations are exact at sampled factor values, the radius and
sup/inf contain every sample, overflow of exponents or of the term budget is reported and sound.
"""

import numpy as np
import pytest
from conftest import DEVICES
from oracle import pz as ref
from oracle.arena import arena_pz, upload_pzs
from oracle.pz import PZ

from waitr_warp.reachability.arena import Program, eval_batch, make_arena, read_arena

NF = 7


def rand_keys(rng, n, max_exp=3):
    keys = set()
    while len(keys) < n:
        alpha = np.zeros(NF, int)
        for i in rng.choice(NF, size=rng.integers(1, 3), replace=False):
            alpha[i] = rng.integers(1, max_exp + 1)
        keys.add(ref.key_of(alpha))
    return sorted(keys)


def rand_pz_array(rng, shape, n_terms=4, with_rad=True):
    """Object array of scalar PZs of ``shape`` sharing random keys (as a kernel slot would)."""
    keys = rand_keys(rng, n_terms)
    size = int(np.prod(shape)) if shape else 1
    out = []
    for _ in range(size):
        terms = {0: rng.normal()}
        terms.update({k: rng.normal() * 0.5 for k in keys})
        out.append(PZ(terms, abs(rng.normal()) * 0.1 if with_rad else 0.0))
    return out[0] if not shape else np.array(out, dtype=object).reshape(shape)


def ref_op(op, a, b):
    if op == "ss":
        return a * b
    if op == "sv":
        return np.array([a * y for y in b], dtype=object)
    if op == "vs":
        return np.array([x * b for x in a], dtype=object)
    if op == "sm":
        return np.array([[a * y for y in row] for row in b], dtype=object)
    if op == "mv":
        return ref.matvec(a, b)
    if op == "mtv":
        return ref.matvec(a.T, b)
    if op == "mm":
        return ref.matmul(a, b)
    if op == "mtm":
        return ref.matmul(a.T.copy(), b)
    if op == "cross":
        return ref.cross(a, b)
    if op == "dot":
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    raise ValueError(op)


SHAPES = {
    "ss": ((), ()),
    "sv": ((), (3,)),
    "vs": ((3,), ()),
    "sm": ((), (3, 3)),
    "mv": ((3, 3), (3,)),
    "mtv": ((3, 3), (3,)),
    "mm": ((3, 3), (3, 3)),
    "mtm": ((3, 3), (3, 3)),
    "cross": ((3,), (3,)),
    "dot": ((3,), (3,)),
}


def assert_same(kpz, rpz, tol=1e-12):
    """Kernel and reference PZs have the same polynomial and (up to rounding guards) radius."""
    for k, r in zip(np.ravel(np.asarray(kpz, dtype=object)), np.ravel(np.asarray(rpz, dtype=object))):
        keys = set(k.terms) | set(r.terms)
        diff = max(abs(k.terms.get(x, 0.0) - r.terms.get(x, 0.0)) for x in keys)
        assert diff <= tol * (1 + r.bound()), (diff, k.terms, r.terms)
        assert k.rad >= r.rad * (1 - 1e-9) - 1e-15, (k.rad, r.rad)
        assert k.rad <= r.rad * (1 + 1e-9) + 1e-12 * (1 + r.bound()), (k.rad, r.rad)


def run(device, items, build, nmono=128, n_slots=8, n_t=2):
    A = make_arena(n_t, n_slots, nmono=nmono, device=device)
    upload_pzs(A, {(t, s): v for t in range(n_t) for s, v in items.items()})
    p = Program()
    build(p)
    p.run(A, n_t, device=device)
    return read_arena(A)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("op", list(SHAPES))
def test_products_match_reference(device, op, rng):
    for trial in range(3):
        sa, sb = SHAPES[op]
        a, b = rand_pz_array(rng, sa), rand_pz_array(rng, sb)
        w = float(rng.choice([1.0, -0.7]))
        H = run(device, {0: a, 1: b}, lambda p: p.prod(2, 0, 1, op=op, w=w))
        expect = ref_op(op, a, b)
        expect = expect.scale(w) if isinstance(expect, PZ) else np.vectorize(lambda x: x.scale(w), otypes=[object])(expect)
        assert_same(arena_pz(H, 1, 2), expect)
        assert H.flag_dict()["exponent_overflow"] == 0


@pytest.mark.parametrize("device", DEVICES)
def test_linear_ops_match_reference(device, rng):
    a, b = rand_pz_array(rng, (3,)), rand_pz_array(rng, (3,))
    m = rand_pz_array(rng, (3, 3))
    C = rng.normal(size=(3, 3))
    v = rng.normal(size=3)
    H = run(
        device,
        {0: a, 1: b, 2: m},
        lambda p: (
            p.axpby(3, 0, 0.5, 1, -2.0)
            .scale(4, 0, -3.0)
            .lin_const(5, 2, "mm", C, const_left=False)
            .lin_const(6, 2, "mv", v, const_left=False)
            .copy(7, 2)
        ),
    )
    assert_same(
        arena_pz(H, 0, 3),
        a * 0.5 + b * -2.0 if False else np.array([x.scale(0.5) + y.scale(-2.0) for x, y in zip(a, b)], dtype=object),
    )
    assert_same(arena_pz(H, 0, 4), np.array([x.scale(-3.0) for x in a], dtype=object))
    assert_same(arena_pz(H, 0, 5), ref.matmul(m, C))
    assert_same(arena_pz(H, 0, 6), ref.matvec(m, v))
    assert_same(arena_pz(H, 0, 7), m, tol=0.0)


@pytest.mark.parametrize("device", DEVICES)
def test_accumulate_matches_reference(device, rng):
    a, b, c = rand_pz_array(rng, (3, 3)), rand_pz_array(rng, (3,)), rand_pz_array(rng, (3,))
    H = run(device, {0: a, 1: b, 2: c}, lambda p: p.prod(3, 0, 1, op="mv").prod(3, 1, 2, op="cross", w=-1.0, acc=True))
    cr = ref.cross(b, c)
    expect = ref.matvec(a, b) + np.array([x.scale(-1.0) for x in cr], dtype=object)
    assert_same(arena_pz(H, 0, 3), expect, tol=1e-11)


def sample_set(p: PZ, rng, n):
    """Points of the set P: polynomial at random factors (corners included) plus rho in the radius."""
    X = rng.uniform(-1, 1, size=(n, NF))
    X[: n // 4] = np.sign(X[: n // 4])
    vals = np.array([p.eval_poly(x) for x in X])
    return vals + rng.uniform(-1, 1, size=n) * p.rad, X


@pytest.mark.parametrize("device", DEVICES)
def test_exact_ops_are_exact_and_bounds_contain_samples(device, rng):
    """With no radii, products/sums are exact: kernel slices equal point arithmetic at samples."""
    a, b = rand_pz_array(rng, (3, 3), with_rad=False), rand_pz_array(rng, (3,), with_rad=False)
    H = run(device, {0: a, 1: b}, lambda p: p.prod(2, 0, 1, op="mv").prod(3, 2, 1, op="cross"))
    X = rng.uniform(-1, 1, size=(500, NF))
    t_idx = np.zeros(500, int)
    va = np.array([[x.eval_poly(xx) for x in a.ravel()] for xx in X]).reshape(-1, 3, 3)
    vb = np.array([[x.eval_poly(xx) for x in b] for xx in X])
    mv = np.einsum("nij,nj->ni", va, vb)
    cr = np.cross(mv, vb)
    for slot, expect in ((2, mv), (3, cr)):
        val, rad = eval_batch(H, t_idx, slot, X)
        np.testing.assert_allclose(val, expect, rtol=1e-12, atol=1e-12)
        assert np.all(rad < 1e-12 * (1 + np.abs(expect)))
        kp = arena_pz(H, 0, slot)
        lo = np.array([x.inf() for x in kp])
        hi = np.array([x.sup() for x in kp])
        assert np.all(expect >= lo - 1e-12) and np.all(expect <= hi + 1e-12)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("order", [1, 3, 5])
def test_cos_sin_enclose_samples(device, order, rng):
    for trial in range(4):
        q = PZ(
            {
                0: rng.uniform(-3, 3),
                ref.key_of([0, 1, 0, 0, 0, 0, 0]): rng.uniform(0.01, 0.3),
                ref.key_of([1, 0, 0, 0, 0, 0, 0]): rng.uniform(-0.05, 0.05),
            },
            rng.uniform(0, 0.05),
        )
        H = run(device, {0: q}, lambda p: p.cos_sin(0, 1, 2, 3, 4, order=order))
        kc, ks = arena_pz(H, 0, 1), arena_pz(H, 0, 2)
        rc, rs = ref.cos_sin(q, order)
        assert_same(kc, rc, tol=1e-11)
        assert_same(ks, rs, tol=1e-11)
        vals, X = sample_set(q, rng, 4000)
        cv, sv = np.cos(vals), np.sin(vals)
        # the sliced enclosure at each sample's factors contains cos/sin of every point
        for pz_, truth in ((kc, cv), (ks, sv)):
            pv = np.array([pz_.eval_poly(x) for x in X])
            assert np.all(np.abs(truth - pv) <= pz_.rad + 1e-15)
            assert truth.min() >= pz_.inf() - 1e-15 and truth.max() <= pz_.sup() + 1e-15


@pytest.mark.parametrize("device", DEVICES)
def test_exponent_overflow_reported_and_sound(device, rng):
    hi = PZ({0: 0.5, ref.key_of([9, 0, 0, 0, 0, 0, 0]): 0.8, ref.key_of([1, 0, 0, 0, 0, 0, 0]): 0.3}, 0.01)
    H = run(device, {0: hi}, lambda p: p.prod(1, 0, 0))
    assert H.flag_dict()["exponent_overflow"] > 0
    out = arena_pz(H, 0, 1)
    assert all(max(ref.alpha_of(k)) <= ref.EMAX for k in out.terms)
    X = rng.uniform(-1, 1, size=(3000, NF))
    X[:500] = np.sign(X[:500])
    for x in X:
        v = hi.eval_poly(x)
        for rho in (-hi.rad, hi.rad):
            truth = (v + rho) ** 2
            lo, up = out.slice(x)
            assert lo - 1e-14 <= truth <= up + 1e-14


@pytest.mark.parametrize("device", DEVICES)
def test_budget_truncation_reported_and_sound(device, rng):
    a, b = rand_pz_array(rng, (3, 3), n_terms=6), rand_pz_array(rng, (3,), n_terms=6)
    Hfull = run(device, {0: a, 1: b}, lambda p: p.prod(2, 0, 1, op="mv"), nmono=128)
    Hcut = run(device, {0: a, 1: b}, lambda p: p.prod(2, 0, 1, op="mv"), nmono=8)
    flags = Hcut.flag_dict()
    assert flags["truncations"] > 0 and flags["max_terms"] > 8
    assert Hfull.flag_dict()["truncations"] == 0
    cut = arena_pz(Hcut, 0, 2)
    assert all(c.n_terms() <= 8 for c in cut)
    full = arena_pz(Hfull, 0, 2)
    X = rng.uniform(-1, 1, size=(2000, NF))
    X[:400] = np.sign(X[:400])
    for x in X:
        for f, c in zip(full, cut):
            lo, hi = f.slice(x)
            clo, chi = c.slice(x)
            assert clo <= lo + 1e-12 and chi >= hi - 1e-12  # truncated set contains the full one
