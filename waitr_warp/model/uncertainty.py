"""Interval inertial parameters [Delta] (WAITR Assumption 3) and a sampler of true parameters inside.

Every moving body of the extended arm (n_q links, the last lumping bracelet + gripper + tray, then
the object) has intervals on its mass, COM (in the body frame) and COM inertia entries. Intervals
are set per body by a percentage of the nominal value or by explicit bounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from waitr_warp.errors import InputError
from waitr_warp.model.robot import InertialParams
from waitr_warp.model.spatial import inertia_matrix, inertia_six, is_physical_inertia


@dataclass(frozen=True)
class InertialIntervals:
    """Interval inertial parameters, one row per body (shape (n_b, ...)).

    Attributes:
        mass_lo, mass_hi: (n_b,) [kg]. com_lo, com_hi: (n_b, 3) [m].
        inertia_lo, inertia_hi: (n_b, 6) six COM-inertia entries [ixx iyy izz ixy ixz iyz] [kg m^2].
        nominal: the point parameters the controller uses (Delta_0), inside the intervals.
    """

    mass_lo: np.ndarray
    mass_hi: np.ndarray
    com_lo: np.ndarray
    com_hi: np.ndarray
    inertia_lo: np.ndarray
    inertia_hi: np.ndarray
    nominal: InertialParams

    @property
    def n_bodies(self) -> int:
        return int(self.mass_lo.shape[0])

    def inertia_matrix_bounds(self):
        """Entry-wise (n_b, 3, 3) lower and upper bounds of the COM inertia tensors."""
        return (np.stack([inertia_matrix(r) for r in self.inertia_lo]), np.stack([inertia_matrix(r) for r in self.inertia_hi]))

    def contains(self, p: InertialParams, tol: float = 1e-12) -> bool:
        six = np.stack([inertia_six(i) for i in p.inertia])
        bounds = (
            (p.mass, self.mass_lo, self.mass_hi),
            (p.com, self.com_lo, self.com_hi),
            (six, self.inertia_lo, self.inertia_hi),
        )
        return all(np.all(x >= lo - tol) and np.all(x <= hi + tol) for x, lo, hi in bounds)


def _interval(nominal: np.ndarray, pct: np.ndarray):
    d = np.abs(nominal) * pct[(...,) + (None,) * (nominal.ndim - 1)] / 100.0
    return nominal - d, nominal + d


def intervals_from_percent(
    nominal: InertialParams,
    mass_pct,
    inertia_pct=None,
    com_pct=0.0,
    com_abs=0.0,
    source: str = "<api>",
    field: str = "uncertainty",
):
    """Intervals of +-pct % of each nominal value, per body.

    Args:
        nominal: point parameters (n_b bodies).
        mass_pct, inertia_pct, com_pct: a number or (n_b,) percentages [%] (inertia defaults to mass).
        com_abs: extra absolute half-width on every COM coordinate [m], a number or (n_b,).
    """
    n = nominal.n_bodies

    def per_body(v, name):
        a = np.broadcast_to(np.asarray(v, float), (n,)).copy() if np.ndim(v) == 0 else np.asarray(v, float)
        if a.shape != (n,):
            raise InputError(source, f"{field}.{name}", list(np.atleast_1d(v)), f"expected a number or {n} numbers")
        if not np.all(np.isfinite(a)) or np.any(a < 0):
            raise InputError(source, f"{field}.{name}", list(a), "must be finite and >= 0")
        return a

    mp = per_body(mass_pct, "mass_percent")
    ip = per_body(mass_pct if inertia_pct is None else inertia_pct, "inertia_percent")
    if np.any(mp >= 100):
        raise InputError(source, f"{field}.mass_percent", list(mp), "must be below 100 (masses stay positive)")
    cp = per_body(com_pct, "com_percent")
    ca = per_body(com_abs, "com_abs")
    m_lo, m_hi = _interval(nominal.mass, mp)
    c_lo, c_hi = _interval(nominal.com, cp)
    c_lo, c_hi = c_lo - ca[:, None], c_hi + ca[:, None]
    six = np.stack([inertia_six(i) for i in nominal.inertia])
    i_lo, i_hi = _interval(six, ip)
    return InertialIntervals(m_lo, m_hi, c_lo, c_hi, i_lo, i_hi, nominal)


def sample_params(iv: InertialIntervals, rng: np.random.Generator, max_tries: int = 1000) -> InertialParams:
    """Draw true parameters uniformly inside [Delta], rejecting non-physical inertias per body.

    Each body's inertia is drawn until it is positive semi-definite and meets the triangle
    inequalities (Assumption 3); the nominal inertia is physical, so this ends quickly for the
    few-percent intervals used here. Raises RuntimeError if a body needs more than ``max_tries``.
    """
    n = iv.n_bodies
    mass = rng.uniform(iv.mass_lo, iv.mass_hi)
    com = rng.uniform(iv.com_lo, iv.com_hi)
    inert = np.empty((n, 3, 3))
    for b in range(n):
        for _ in range(max_tries):
            mat = inertia_matrix(rng.uniform(iv.inertia_lo[b], iv.inertia_hi[b]))
            if is_physical_inertia(mat):
                inert[b] = mat
                break
        else:
            raise RuntimeError(f"body {b}: no physical inertia found inside the interval in {max_tries} draws")
    return InertialParams(mass, com, inert)


def vertex_params(iv: InertialIntervals, rng: np.random.Generator) -> InertialParams:
    """Parameters at random corners of [Delta] (mass and COM), inertia sampled as in sample_params.

    Corners stress the set bounds harder than uniform draws; used by the containment tests.
    """
    p = sample_params(iv, rng)
    pick = rng.integers(0, 2, size=iv.mass_lo.shape).astype(bool)
    mass = np.where(pick, iv.mass_hi, iv.mass_lo)
    pick3 = rng.integers(0, 2, size=iv.com_lo.shape).astype(bool)
    com = np.where(pick3, iv.com_hi, iv.com_lo)
    return InertialParams(mass, com, p.inertia)
