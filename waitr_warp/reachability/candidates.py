"""The candidate axis: M trajectory parameters k scored per world against sets computed once.

For sampling-based or learned planners that import the engine: after one ``reach_all`` and one
``collision.build`` of nworld worlds, :class:`CandidateScorer` evaluates every constraint row and every
obstacle pair of each candidate's world at each candidate in two launches (``kernels/candidates.py``)
and copies back four numbers per candidate. Each value is computed by the formula of the planner's
re-check (the same operations, so the same bits: tests/test_candidates.py), so ``certified[j]`` is the
re-check's verdict at k = K[j]: every row <= 0, for every time of every interval and every inertial
parameter in the world's intervals, NaN never certified.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from waitr_warp.kernels import candidates as kc
from waitr_warp.kernels import layout as L
from waitr_warp.kernels import rows as ROWS
from waitr_warp.reachability.reach import CONSTRAINT_NAMES


@dataclass
class CandidateScores:
    """Scores of M candidates (arrays (M,)).

    Attributes:
        world: the world of each candidate.
        con_h: max over the world's constraint rows of sup h(k) (<= 0: every constraint holds).
        con_row: the local row it * NCON + c of that max (-1: no rows).
        col_h: max over its (volume, obstacle, interval) pairs of h(k) [m] (<= 0: collision-free;
            -1e308 without obstacles).
        col_pair: the local pair (it * n_v + v) * n_o + o of that max (-1: no pair).
        certified: con_h <= 0 and col_h <= 0 (a NaN is never certified).
        margin: max(con_h, col_h), the candidate's worst row.
        cost: the planner's cost at each candidate when waypoints were given (``Engine.candidates``), else None.
    """

    world: np.ndarray
    con_h: np.ndarray
    con_row: np.ndarray
    col_h: np.ndarray
    col_pair: np.ndarray
    certified: np.ndarray
    margin: np.ndarray
    cost: np.ndarray | None = None


class CandidateScorer:
    """Scores candidates against the sets now in ``d`` / ``cd`` (of ``m``'s nworld worlds).

    ``contact=False`` leaves out the separation, slip and tip rows (ARMOUR). The buffers are sized for
    the last M and kept while M stays."""

    def __init__(self, m, d, cd, contact: bool = True):
        self.m, self.d, self.cd = m, d, cd
        con = np.arange(L.NCON, dtype=np.int32)
        if not contact:
            con = con[~np.isin(con, ROWS.CONTACT_ROWS)]
        self.con = wp.array(con, dtype=wp.int32, device=m.device)
        self.cap = 0

    def _grow(self, M: int):
        dev, n_t = self.m.device, self.d.n_t
        self.cap = M
        self.x = wp.zeros((M, self.m.n_q), dtype=wp.float64, device=dev)
        self.world = wp.zeros(M, dtype=wp.int32, device=dev)
        parts = (n_t, 1 + self.cd.n_v, M)
        self.part = [wp.zeros(parts, dtype=dt, device=dev) for dt in (wp.float64, wp.int32)]
        self.out = [wp.zeros(M, dtype=dt, device=dev) for dt in (wp.float64, wp.int32, wp.float64, wp.int32)]

    def __call__(self, K: np.ndarray, world: np.ndarray) -> CandidateScores:
        """K (M, n_q) in [-1, 1] (checked by the caller), world (M,) ints in [0, nworld)."""
        K = np.ascontiguousarray(K, dtype=np.float64)
        world = np.ascontiguousarray(world, dtype=np.int32)
        M = K.shape[0]
        if M != self.cap:  # the part buffers' last axis is M
            self._grow(M)
        self.x.assign(K)
        self.world.assign(world)
        cd, dev = self.cd, self.m.device
        wp.launch(
            kc.score_parts,
            dim=(self.d.n_t, 1 + cd.n_v, M),
            device=dev,
            inputs=[self.d.n_t, int(L.VOLC), self.d.arena, self.x, self.world, self.con, cd.A, cd.b, cd.n_rows, cd.obs_n],
            outputs=self.part,
        )
        wp.launch(kc.reduce_candidates, dim=M, device=dev, inputs=[cd.n_v * cd.n_o, *self.part], outputs=self.out)
        con_h, con_row, col_h, col_pair = (a.numpy().copy() for a in self.out)
        certified = (con_h <= 0.0) & (col_h <= 0.0)
        return CandidateScores(world, con_h, con_row, col_h, col_pair, certified, np.fmax(con_h, col_h))

    def why(self, s: CandidateScores, j: int) -> str:
        """The worst row of candidate j in words ("" when it is certified)."""
        if s.certified[j]:
            return ""
        out = []
        if not s.con_h[j] <= 0.0:
            r = int(s.con_row[j])
            out.append(f"{CONSTRAINT_NAMES[r % L.NCON]} = {s.con_h[j]:.3g} in interval {r // L.NCON}")
        if not s.col_h[j] <= 0.0:
            p = int(s.col_pair[j])
            it, v, o = self.cd.unflatten(np.array([p]))
            out.append(
                f"collision of {self.m.vol_names[int(v[0])]} with obstacle {int(o[0])} in interval {int(it[0])} "
                f"(h = {s.col_h[j]:.3g})"
            )
        return "; ".join(out)
