"""Slot layout of the per-interval PZ arena shared by the trajectory, FK and RNEA kernels.

Vectors take 3 consecutive slots, matrices 9 (row-major). n_q = 7 joints (one factor k_j each),
frames f = 0..6 are the link frames 1..7 and f = 7 the contact frame; volumes v = 0..6 are the
link capsules and v = 7 the tray.
"""

import warp as wp

NQ = 7
NFRAME = 8
NVOL = 8

Q = wp.constant(0)  # q_j = q_d + eps_p            (7)
QD = wp.constant(7)  # qd_j = qd_d + eps_v         (7)
QDA = wp.constant(14)  # qd_a = qd_d + K_r eps_p    (7)
QDDA = wp.constant(21)  # qdd_a = qdd_d + K_r eps_v (7)
COS = wp.constant(28)  # cos q_j                   (7)
SIN = wp.constant(35)  # sin q_j                   (7)
R0 = wp.constant(42)  # world rotation of frame f  (8 x 9)
P0 = wp.constant(114)  # world origin of frame f   (8 x 3)
TA = wp.constant(138)  # temporary matrix          (9)
TV = wp.constant(147)  # temporary vector          (3)
TD = wp.constant(150)  # Taylor scratch            (1)
TP = wp.constant(151)  # Taylor scratch            (1)
VOLC = wp.constant(152)  # volume centres (sliceable part), 8 x 3
N_SLOTS_FK = 176
