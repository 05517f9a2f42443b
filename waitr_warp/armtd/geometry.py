"""Point geometry of ARMTD's volumes (numpy): the link prisms at configurations, exact box-box overlap.

Used to generate scenes (start and goal free of collision and self-intersection) and by the path
planner; the planner's guarantees never rest on it.
"""

from __future__ import annotations

import numpy as np

from ..hlp import batch_link_frames


def prisms(arm, volumes, Q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World oriented boxes of the volumes' prisms at configurations Q (N, n_q).

    Returns centres (N, n_v, 3) [m], axes (N, n_v, 3, 3) (unit columns) and half sizes (n_v, 3) [m].
    """
    Rf, pf = batch_link_frames(arm, Q)
    cs, axes, halves = [], [], []
    for v in volumes:
        mid, G = v.prism()
        h = np.linalg.norm(G, axis=0)
        U = G / h
        R = Rf[:, v.frame]
        cs.append(pf[:, v.frame] + R @ mid)
        axes.append(R @ U)
        halves.append(h)
    return np.stack(cs, 1), np.stack(axes, 1), np.array(halves)


def obb_overlap(c1, A1, h1, c2, A2, h2, eps: float = 1e-12) -> np.ndarray:
    """Separating-axis test of oriented boxes (centres (..., 3), axes (..., 3, 3) as unit columns,
    half sizes (..., 3)): True where they overlap (touching counts as overlap)."""
    c1, A1, h1, c2, A2, h2 = (np.asarray(a, float) for a in (c1, A1, h1, c2, A2, h2))
    batch = np.broadcast_shapes(c1.shape[:-1], h1.shape[:-1], c2.shape[:-1], h2.shape[:-1], A1.shape[:-2], A2.shape[:-2])
    c1, h1, c2, h2 = (np.broadcast_to(a, batch + (3,)) for a in (c1, h1, c2, h2))
    A1, A2 = (np.broadcast_to(a, batch + (3, 3)) for a in (A1, A2))
    d = c2 - c1
    axes = [A1[..., :, i] for i in range(3)] + [A2[..., :, i] for i in range(3)]
    for i in range(3):
        for j in range(3):
            axes.append(np.cross(A1[..., :, i], A2[..., :, j]))
    sep = np.zeros(d.shape[:-1], bool)
    for L in axes:
        n = np.linalg.norm(L, axis=-1)
        ok = n > 1e-9
        Lu = L / np.where(ok, n, 1.0)[..., None]
        r1 = np.sum(h1 * np.abs(np.einsum("...i,...ij->...j", Lu, A1)), -1)
        r2 = np.sum(h2 * np.abs(np.einsum("...i,...ij->...j", Lu, A2)), -1)
        sep |= ok & (np.abs(np.sum(d * Lu, -1)) > r1 + r2 + eps)
    return ~sep


def config_checks(arm, volumes, pairs, Q, obstacles) -> tuple[np.ndarray, np.ndarray]:
    """(collides (N,), self_intersects (N,)) of configurations Q against box obstacles
    [(center, size)] [m], with the prisms (which contain ARMTD's cylinders)."""
    Q = np.atleast_2d(np.asarray(Q, float))
    c, A, h = prisms(arm, volumes, Q)
    hit = np.zeros(Q.shape[0], bool)
    eye = np.eye(3)
    for oc, os in obstacles:
        hit |= obb_overlap(c, A, h[None], np.asarray(oc, float), eye, 0.5 * np.asarray(os, float)).any(-1)
    selfx = np.zeros(Q.shape[0], bool)
    for a, b in pairs:
        selfx |= obb_overlap(c[:, a], A[:, a], h[a], c[:, b], A[:, b], h[b])
    return hit, selfx
