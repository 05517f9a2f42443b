"""Slot layout of the per-interval PZ arena shared by the trajectory, FK and RNEA kernels.

A slot holds one scalar, 3-vector or 3x3-matrix PZ. n_q = 7 joints (one factor k_j each); frames
f = 0..6 are the link frames 1..7 and f = 7 the contact frame; volumes v = 0..6 are the link
capsules, v = 7 the tray, v = 8 the object and v = 9 the gripper (see ``waitr_warp.reachability.reach.make_model``).
"""

import warp as wp

from .rows import NCON, NQ  # noqa: F401  (the constraint table: kernels/rows.py)

NFRAME = 8
NVOL = 10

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
VOLC = wp.constant(63)  # volume centres (sliceable)     NVOL = 10 vectors
TG = wp.constant(73)  # temporary vector
N_SLOTS_FK = 74

# --- PZ-RNEA (kernels/rnea.py) and contact/torque constraints (kernels/constraints.py) ---
NB = 8  # moving bodies of the extended arm: 7 links + the object
RL = wp.constant(74)  # local rotation R_f^{f-1}        8 matrices
FWD = wp.constant(82)  # forward state, two buffers of [w, w_a, w_dot, a] (8 vectors)
T1 = wp.constant(90)  # temporary vectors T1..T4
T2 = wp.constant(91)
T3 = wp.constant(92)
T4 = wp.constant(93)
MS = wp.constant(94)  # body mass (scalar PZ with interval radius)
CV = wp.constant(95)  # body COM (vector)
IM = wp.constant(96)  # body inertia about the COM (matrix)
FB = wp.constant(97)  # body forces F_f, two parameter sets x 8 vectors (nominal, interval [Delta])
NBM = wp.constant(113)  # body moments N_f, two sets x 8 vectors
FC = wp.constant(129)  # backward running force / moment (child), and the parent's
NC = wp.constant(130)
FO = wp.constant(131)
NO = wp.constant(132)
TAU = wp.constant(133)  # joint torques: nominal tau(Delta_0) (133..139), mismatch tau(Delta) - tau(Delta_0) (140..146)
WOF = wp.constant(147)  # contact force f_o (interval parameters), contact frame
WON = wp.constant(148)  # contact moment n_o about the contact-frame origin
# constraints per interval: NCON rows of the table in kernels/rows.py
TS1 = wp.constant(149)  # temporary scalars
TS2 = wp.constant(150)
TS3 = wp.constant(151)
DF = wp.constant(152)  # body force mismatch F(Delta) - F(Delta_0), 8 vectors
DN = wp.constant(160)  # body moment mismatch about the frame origin, 8 vectors
CON = wp.constant(168)  # NCON scalars
N_SLOTS = 168 + NCON
