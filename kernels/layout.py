"""Slot layout of the per-interval PZ arena shared by the trajectory, FK and RNEA kernels.

A slot holds one scalar, 3-vector or 3x3-matrix PZ. n_q = 7 joints (one factor k_j each); frames
f = 0..6 are the link frames 1..7 and f = 7 the contact frame; volumes v = 0..6 are the link
capsules and v = 7 the tray.
"""

import warp as wp

NQ = 7
NFRAME = 8
NVOL = 8

Q = wp.constant(0)  # q_j = q_d + eps_p                 7 scalars
QD = wp.constant(7)  # qd_j = qd_d + eps_v              7 scalars
QDA = wp.constant(14)  # qd_a = qd_d + K_r eps_p         7 scalars
QDDA = wp.constant(21)  # qdd_a = qdd_d + K_r eps_v      7 scalars
COS = wp.constant(28)  # cos q_j                        7 scalars
SIN = wp.constant(35)  # sin q_j                        7 scalars
R0 = wp.constant(42)  # world rotation of frame f       8 matrices
P0 = wp.constant(50)  # world origin of frame f         8 vectors
TA = wp.constant(58)  # temporary matrix
TV = wp.constant(59)  # temporary vector
TD = wp.constant(60)  # Taylor scratch
TP = wp.constant(61)  # Taylor scratch
RZ = wp.constant(62)  # joint rotation Rz(q_f)          matrix
VOLC = wp.constant(63)  # volume centres (sliceable)     8 vectors
TG = wp.constant(71)  # temporary vector
N_SLOTS_FK = 72
