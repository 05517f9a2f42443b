"""Reference polynomial zonotopes in plain Python/numpy: clear, slow, obviously right.

A scalar PZ over factors x in [-1, 1]^n (n <= 7, one per trajectory parameter k_j) is the set

    P = { sum_m g_m x^alpha_m + rho  :  x in [-1, 1]^n, |rho| <= r }

held as ``terms`` {packed exponent key: coefficient} (key 0 is the centre) and a radius r >= 0 that
soundly absorbs everything that is not a polynomial in x (time inside an interval, tracking error,
interval inertias, truncated terms). Keys pack 4 bits per factor (exponent <= 15):
key = sum_i alpha_i << (4 i). Vector/matrix PZs are arrays of scalar PZs.

The rules here are the specification the Warp kernels (``waitr_warp.kernels.pz``) follow:
- add: terms merge, r = r1 + r2.
- mul: exact polynomial product; r = r1 B2 + r2 B1 + r1 r2 with B = sum |g_m| (a bound of the
  polynomial part); a product term whose exponent of some factor exceeds 15 goes to r (overflow).
- reduce(M, tol): non-centre terms with |g| < tol go to r; if more than M - 1 non-centre terms
  remain, keep the M - 1 largest |g| (ties: smaller key first), the rest go to r by |g|.
- every op adds ROUND * (bound of its result) to r to cover floating-point rounding.
- bounds: a term whose exponents are all even ranges over [min(0, g), max(0, g)], others [-|g|, |g|].
"""

from __future__ import annotations

import math

import numpy as np

BITS = 4
EMAX = (1 << BITS) - 1
ROUND = 2.0**-50  # relative inflation per operation, covers float64 rounding


def key_of(alpha) -> int:
    k = 0
    for i, a in enumerate(alpha):
        if a > EMAX:
            raise ValueError("exponent overflow")
        k |= int(a) << (BITS * i)
    return k


def alpha_of(key: int, n: int = 7) -> tuple:
    return tuple((key >> (BITS * i)) & EMAX for i in range(n))


def _add_keys(a: int, b: int, n: int = 7):
    """Exponent-wise sum of two keys, or None when a field overflows."""
    out = 0
    for i in range(n):
        e = ((a >> (BITS * i)) & EMAX) + ((b >> (BITS * i)) & EMAX)
        if e > EMAX:
            return None
        out |= e << (BITS * i)
    return out


def _all_even(key: int) -> bool:
    return (key & 0x1111111) == 0  # lowest bit of every 4-bit field


class PZ:
    """Scalar polynomial zonotope (reference). ``overflow`` counts exponent overflows."""

    __slots__ = ("terms", "rad", "overflow")

    def __init__(self, terms=None, rad: float = 0.0, overflow: int = 0):
        self.terms = {k: float(v) for k, v in (terms or {}).items() if v != 0.0 or k == 0}
        self.terms.setdefault(0, 0.0)
        self.rad = float(rad)
        self.overflow = overflow
        assert self.rad >= 0.0

    # construction -------------------------------------------------------------------------------
    @staticmethod
    def const(c: float) -> "PZ":
        return PZ({0: c})

    @staticmethod
    def interval(lo: float, hi: float) -> "PZ":
        """Interval conversion (exact): centre (lo+hi)/2, radius (hi-lo)/2."""
        assert hi >= lo
        return PZ({0: 0.5 * (lo + hi)}, 0.5 * (hi - lo))

    @staticmethod
    def factor(i: int, g: float = 1.0, c: float = 0.0, r: float = 0.0) -> "PZ":
        """c + g x_i + [-r, r]."""
        return PZ({0: c, 1 << (BITS * i): g}, r)

    # queries ------------------------------------------------------------------------------------
    @property
    def center(self) -> float:
        return self.terms.get(0, 0.0)

    def bound(self) -> float:
        """B = sum |g_m| + r: |P| <= B."""
        return sum(abs(v) for v in self.terms.values()) + self.rad

    def sup(self) -> float:
        s = self.center + self.rad
        for k, g in self.terms.items():
            if k:
                s += max(0.0, g) if _all_even(k) else abs(g)
        return s

    def inf(self) -> float:
        s = self.center - self.rad
        for k, g in self.terms.items():
            if k:
                s += min(0.0, g) if _all_even(k) else -abs(g)
        return s

    def eval_poly(self, x) -> float:
        """Value of the polynomial part at x (the slice point), without the radius."""
        x = np.asarray(x, float)
        n = x.shape[0]
        v = 0.0
        for k, g in self.terms.items():
            v += g * float(np.prod(x ** np.array(alpha_of(k, n))))
        return v

    def grad_poly(self, x) -> np.ndarray:
        """d/dx of the polynomial part at x, shape (n,)."""
        x = np.asarray(x, float)
        n = x.shape[0]
        out = np.zeros(n)
        for k, g in self.terms.items():
            a = np.array(alpha_of(k, n))
            for i in range(n):
                if a[i]:
                    b = a.copy()
                    b[i] -= 1
                    out[i] += g * a[i] * float(np.prod(x**b))
        return out

    def slice(self, x):
        """Interval [lo, hi] of the PZ with the factors fixed at x."""
        v = self.eval_poly(x)
        return v - self.rad, v + self.rad

    # arithmetic ---------------------------------------------------------------------------------
    def __add__(self, o):
        if not isinstance(o, PZ):
            o = PZ.const(float(o))
        t = dict(self.terms)
        for k, v in o.terms.items():
            t[k] = t.get(k, 0.0) + v
        out = PZ(t, self.rad + o.rad, self.overflow + o.overflow)
        out.rad += ROUND * out.bound()
        return out

    __radd__ = __add__

    def __neg__(self):
        return PZ({k: -v for k, v in self.terms.items()}, self.rad, self.overflow)

    def __sub__(self, o):
        return self + (-o if isinstance(o, PZ) else -float(o))

    def __rsub__(self, o):
        return (-self) + o

    def scale(self, s: float) -> "PZ":
        out = PZ({k: s * v for k, v in self.terms.items()}, abs(s) * self.rad, self.overflow)
        out.rad += ROUND * out.bound()
        return out

    def __mul__(self, o):
        if not isinstance(o, PZ):
            return self.scale(float(o))
        t, rad, ovf = {}, 0.0, self.overflow + o.overflow
        for ka, va in self.terms.items():
            for kb, vb in o.terms.items():
                k = _add_keys(ka, kb)
                if k is None:
                    rad += abs(va * vb)
                    ovf += 1
                else:
                    t[k] = t.get(k, 0.0) + va * vb
        ba = sum(abs(v) for v in self.terms.values())
        bb = sum(abs(v) for v in o.terms.values())
        rad += self.rad * bb + o.rad * ba + self.rad * o.rad
        out = PZ(t, rad, ovf)
        out.rad += ROUND * out.bound()
        return out

    __rmul__ = __mul__

    def reduce(self, nmono: int, tol: float = 0.0) -> "PZ":
        """Keep at most ``nmono`` terms (centre included), moving the rest to the radius by |g|."""
        rad = self.rad
        rest = []
        for k, g in self.terms.items():
            if k == 0:
                continue
            if abs(g) < tol:
                rad += abs(g)
            else:
                rest.append((k, g))
        rest.sort(key=lambda kg: (-abs(kg[1]), kg[0]))
        keep = rest[: nmono - 1]
        for _, g in rest[nmono - 1 :]:
            rad += abs(g)
        t = {0: self.center}
        t.update(dict(keep))
        return PZ(t, rad, self.overflow)

    def n_terms(self) -> int:
        return len(self.terms)


def cos_sin(p: PZ, order: int = 3, nmono: int | None = None) -> tuple[PZ, PZ]:
    """Taylor enclosures of cos(P) and sin(P) about the centre, with the Lagrange remainder.

    cos(c + d) = sum_{m <= order} cos^(m)(c) d^m / m! + R, |R| <= |d|^(order+1) / (order+1)!
    (all derivatives of cos and sin are bounded by 1); the same for sin.
    """
    c0 = p.center
    d = PZ({k: v for k, v in p.terms.items() if k}, p.rad, p.overflow)
    dmax = d.bound()
    cs, sn = math.cos(c0), math.sin(c0)
    dc = [cs, -sn, -cs, sn]  # derivatives of cos at c0, cyclic
    ds = [sn, cs, -sn, -cs]
    cpz, spz = PZ.const(cs), PZ.const(sn)
    power = PZ.const(1.0)
    fact = 1.0
    for m in range(1, order + 1):
        power = power * d
        if nmono is not None:
            power = power.reduce(nmono)
        fact *= m
        cpz = cpz + power.scale(dc[m % 4] / fact)
        spz = spz + power.scale(ds[m % 4] / fact)
    rem = dmax ** (order + 1) / math.factorial(order + 1)
    cpz.rad += rem
    spz.rad += rem
    if nmono is not None:
        cpz, spz = cpz.reduce(nmono), spz.reduce(nmono)
    return cpz, spz


# vector / matrix helpers ---------------------------------------------------------------------------


def vec(*items) -> np.ndarray:
    return np.array(items, dtype=object)


def const_vec(v) -> np.ndarray:
    return np.array([PZ.const(float(x)) for x in v], dtype=object)


def matvec(R, v, nmono=None):
    """PZ (3,3) x PZ (3,) (either side may be float arrays)."""
    out = []
    for i in range(3):
        acc = PZ.const(0.0)
        for j in range(3):
            a, b = R[i, j], v[j]
            term = a * b if isinstance(a, PZ) else (b.scale(float(a)) if isinstance(b, PZ) else PZ.const(float(a) * float(b)))
            acc = acc + term
        out.append(acc.reduce(nmono) if nmono else acc)
    return np.array(out, dtype=object)


def matmul(A, B, nmono=None):
    out = np.empty((3, 3), dtype=object)
    for j in range(3):
        col = matvec(A, B[:, j], nmono)
        out[:, j] = col
    return out


def cross(a, b, nmono=None):
    def m(x, y):
        if isinstance(x, PZ):
            return x * y if isinstance(y, PZ) else x.scale(float(y))
        return y.scale(float(x)) if isinstance(y, PZ) else PZ.const(float(x) * float(y))

    out = [m(a[1], b[2]) - m(a[2], b[1]), m(a[2], b[0]) - m(a[0], b[2]), m(a[0], b[1]) - m(a[1], b[0])]
    return np.array([o.reduce(nmono) if nmono else o for o in out], dtype=object)


def transpose(R):
    return R.T.copy()


def bounds(arr) -> tuple[np.ndarray, np.ndarray]:
    """Elementwise inf/sup of an array of PZs."""
    f = np.vectorize(lambda p: p.inf(), otypes=[float])
    g = np.vectorize(lambda p: p.sup(), otypes=[float])
    return f(arr), g(arr)


def slice_bounds(arr, x) -> tuple[np.ndarray, np.ndarray]:
    lo = np.vectorize(lambda p: p.slice(x)[0], otypes=[float])(arr)
    hi = np.vectorize(lambda p: p.slice(x)[1], otypes=[float])(arr)
    return lo, hi
