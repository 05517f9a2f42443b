"""Point geometry of ARMTD's volumes (numpy): the link prisms at configurations, exact box-box overlap.

Used to generate scenes (start and goal free of collision and self-intersection) and by the path
planner; the planner's guarantees never rest on it.
"""

from __future__ import annotations

import math

import numpy as np

from waitr_warp.scenes.geometry_batch import batch_link_frames

#: clearance [m] of start and goal that the RRT high-level planner demands (``RrtOptions.margin``'s default,
#: octagonal prisms) and that the scene generator (``armtd.scene.random_scene``) guarantees, so that every
#: generated scene is valid for ``--hlp sl`` and ``--hlp rrt`` alike
CLEARANCE = 0.02


def prisms(arm, volumes, Q, turn: float = 0.0, frames=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World oriented boxes of the volumes' prisms at configurations Q (N, n_q), each prism turned by
    ``turn`` [rad] about its cylinder's axis (any turn still contains the cylinder). ``frames``: the
    (R, p) of geometry_batch.batch_link_frames(arm, Q) when already computed.

    Returns centres (N, n_v, 3) [m], axes (N, n_v, 3, 3) (unit columns) and half sizes (n_v, 3) [m].
    """
    Rf, pf = batch_link_frames(arm, Q) if frames is None else frames
    cs, axes, halves = [], [], []
    ct, st = np.cos(turn), np.sin(turn)
    for v in volumes:
        mid, G = v.prism()
        G = np.column_stack([G[:, 0], ct * G[:, 1] + st * G[:, 2], -st * G[:, 1] + ct * G[:, 2]])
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


def sat_overlap(t, R, ha, hb, eps: float = 1e-9) -> np.ndarray:
    """Separating-axis test of box a (axis-aligned in its own frame, half sizes ha (..., 3)) and box b
    (centre t (..., 3) and unit axes as the columns of R (..., 3, 3), both in a's frame, half sizes
    hb (..., 3)) [m]: True where they may overlap. The 15 axes in closed form (|R| + eps guards the
    near-parallel cross axes, so the test errs only toward "overlap")."""
    aR = np.abs(R) + eps
    sep = np.any(np.abs(t) > ha + np.einsum("...kj,...j->...k", aR, hb), -1)
    tb = np.einsum("...k,...kj->...j", t, R)
    sep |= np.any(np.abs(tb) > np.einsum("...k,...kj->...j", ha, aR) + hb, -1)
    for k in range(3):
        k1, k2 = (k + 1) % 3, (k + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            ra = ha[..., k1] * aR[..., k2, j] + ha[..., k2] * aR[..., k1, j]
            rb = hb[..., j1] * aR[..., k, j2] + hb[..., j2] * aR[..., k, j1]
            sep |= np.abs(t[..., k2] * R[..., k1, j] - t[..., k1] * R[..., k2, j]) > ra + rb
    return ~sep


def config_checks(
    arm, volumes, pairs, Q, obstacles, margin: float = 0.0, octagon: bool = False, turns: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """(collides (N,), self_intersects (N,)) of configurations Q (N, n_q) [rad] against box obstacles
    [(center, size)] [m], with the prisms (which contain ARMTD's cylinders).

    ``margin`` [m] >= 0 demands clearance: each box is grown by it on every side and, for the
    self-intersection pairs, the first volume's prism by 2 margin (both volumes may move); a volume
    point moved by at most ``margin`` then still cannot touch what the check said it was clear of.

    ``octagon``: each cylinder is also bounded by its prism turned by pi/4 (the two prisms' intersection
    is an octagonal prism, circumradius 1.08 r instead of 1.41 r); a pair is clear when either prism of
    a volume is clear of it, which is still conservative for the cylinders (they lie in both).
    ``turns`` = n > 0 (instead): the n prisms turned by k pi / (2 n), k < n, a 4n-gonal prism of
    circumradius r / cos(pi / (4 n)) (n = 2 is ``octagon``; n = 4: 1.02 r), for starts and goals nearer
    the boxes than the octagon's corners.
    """
    Q = np.atleast_2d(np.asarray(Q, float))
    fr = batch_link_frames(arm, Q)
    n_turn = int(turns) if turns else (2 if octagon else 1)
    if n_turn < 1:
        raise ValueError(f"turns = {turns!r}: expected an integer >= 1 (or 0: by ``octagon``)")
    boxes = [prisms(arm, volumes, Q, k * math.pi / (2 * n_turn), fr) for k in range(n_turn)]
    hit = np.zeros(Q.shape[0], bool)
    if len(obstacles):
        oc = np.array([o[0] for o in obstacles], float)  # (n_o, 3)
        oh = 0.5 * np.array([o[1] for o in obstacles], float) + margin
        pair_hit = np.ones((Q.shape[0], len(volumes), len(obstacles)), bool)
        for c, A, h in boxes:  # each box (axis-aligned) is box a; the prism is box b
            pair_hit &= sat_overlap(
                c[:, :, None] - oc[None, None],
                A[:, :, None],
                oh[None, None],
                np.broadcast_to(h[:, None], (len(volumes), len(obstacles), 3)),
            )
        hit = pair_hit.any((-1, -2))
    selfx = np.zeros(Q.shape[0], bool)
    for a, b in pairs:
        both = np.ones(Q.shape[0], bool)
        for ca, Aa, ha in boxes:
            for cb, Ab, hb in boxes:
                AaT = np.swapaxes(Aa[:, a], -1, -2)
                both &= sat_overlap(
                    np.einsum("nij,nj->ni", AaT, cb[:, b] - ca[:, a]),
                    AaT @ Ab[:, b],
                    np.broadcast_to(ha[a] + 2.0 * margin, (Q.shape[0], 3)),
                    np.broadcast_to(hb[b], (Q.shape[0], 3)),
                )
        selfx |= both
    return hit, selfx


def segments(arm, volumes, Q, frames=None) -> tuple[np.ndarray, np.ndarray]:
    """World midpoints (N, n_v, 3) and half vectors (N, n_v, 3) [m] of the volumes' axis segments a -> b
    at configurations Q (N, n_q)."""
    Rf, pf = batch_link_frames(arm, np.atleast_2d(np.asarray(Q, float))) if frames is None else frames
    mids, halves = [], []
    for v in volumes:
        R = Rf[:, v.frame]
        mids.append(pf[:, v.frame] + R @ (0.5 * (v.a + v.b)))
        halves.append(R @ (0.5 * (v.b - v.a)))
    return np.stack(mids, 1), np.stack(halves, 1)


def _cross(a, b) -> np.ndarray:
    """a x b over the last axis (..., 3) (np.cross without its axis handling, for small batches)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -1)


def _sep(L, d, gens, hb) -> np.ndarray:
    """True where the axis L (..., 3) separates the zonotope d + sum_i [-1, 1] g_i from the origin-centred
    axis-aligned box of half sizes hb (..., 3); L = 0 separates nothing."""
    r = np.sum(np.abs(L) * hb, -1)
    for g in gens:
        r = r + np.abs(np.sum(L * g, -1))
    return (np.linalg.norm(L, axis=-1) > 1e-12) & (np.abs(np.sum(L * d, -1)) > r * (1 + 1e-12) + 1e-12)


def cube_checks(arm, volumes, pairs, Q, obstacles, cube: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact (collides (N,), self_intersects (N,)) of the authors' link volumes at configurations Q: each
    volume's segment swept by the axis-aligned cube of half-side ``cube`` [m], against box obstacles
    [(centre, size)] and for the self pairs. Separating axes: segment + cube against a box is the segment
    against the box grown by ``cube`` (axes e_i and u x e_i); two swept segments meet where the
    parallelogram of their difference meets the cube of half-side 2 ``cube`` (axes e_i, u_a x u_b,
    u_a x e_i, u_b x e_i). Touching counts as contact."""
    Q = np.atleast_2d(np.asarray(Q, float))
    m, g = segments(arm, volumes, Q)
    E = np.eye(3)
    hit = np.zeros(Q.shape[0], bool)
    if len(obstacles):
        oc = np.array([o[0] for o in obstacles], float)
        oh = 0.5 * np.array([o[1] for o in obstacles], float) + cube
        d = m[:, :, None] - oc[None, None]  # (N, n_v, n_o, 3)
        gg = np.broadcast_to(g[:, :, None], d.shape)
        hb = np.broadcast_to(oh[None, None], d.shape)
        # the axes e_i (the boxes' bounds) first, the cross axes only for the pairs they leave
        sep = np.any(np.abs(d) > (np.abs(gg) + hb) * (1 + 1e-12) + 1e-12, -1)
        left = np.nonzero(~sep)
        if left[0].size:
            dl, gl, hl = d[left], gg[left], hb[left]
            sl = np.zeros(dl.shape[0], bool)
            for k in range(3):
                sl |= _sep(_cross(gl, E[k]), dl, [gl], hl)
            sep[left] = sl
        hit = (~sep).any((-1, -2))
    selfx = np.zeros(Q.shape[0], bool)
    for a, b in pairs:
        d, ga, gb = m[:, a] - m[:, b], g[:, a], g[:, b]
        hb = np.full(d.shape, 2.0 * cube)
        axes = [np.broadcast_to(E[k], d.shape) for k in range(3)] + [_cross(ga, gb)]
        axes += [_cross(ga, E[k]) for k in range(3)] + [_cross(gb, E[k]) for k in range(3)]
        sep = np.zeros(Q.shape[0], bool)
        for L in axes:
            sep |= _sep(L, d, [ga, gb], hb)
        selfx |= ~sep
    return hit, selfx
