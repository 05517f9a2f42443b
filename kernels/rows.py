"""The one table of constraint rows per time interval (names, kinds, per-joint counts).

Every other place derives from :data:`TABLE`: the kernels' Warp constants (``C_SEP`` ...), the
number of rows per interval :data:`NCON`, the row names :data:`NAMES` (``h_sep``, ``tau_hi_1``, ...),
the contact rows the ARMOUR baseline drops (:data:`CONTACT_ROWS`) and the groups of
:func:`rows_of_group` used by reports. A flattened row index is ``r * NCON + c`` with ``r`` the
arena row (``w * n_t + t``: world w, interval t) and ``c`` the column of this table.

    c        kind     count  group    meaning (each must be <= 0)
    0        SEP      1      contact  -f_z                               (separation, WAITR eq. 16)
    1        SLIP     1      contact  f_x^2 + f_y^2 - mu^2 f_z^2          (slip, eq. 17)
    2        TIP      1      contact  n_x^2 + n_y^2 - r^2 f_z^2           (tip, eq. 18-19)
    3 + j    TAU_HI   7      tau       tau_j(Delta_0) + v_bound_j - u_lim_j
    10 + j   TAU_LO   7      tau      -tau_j(Delta_0) + v_bound_j - u_lim_j
    17 + j   Q_HI     7      joint    q_j - q_hi_j
    24 + j   Q_LO     7      joint    q_lo_j - q_j
    31 + j   QD_HI    7      joint    qd_j - qd_lim_j
    38 + j   QD_LO    7      joint    -qd_lim_j - qd_j
"""

from __future__ import annotations

import warp as wp

NQ = 7


class Kind:
    """Constraint kinds, in row order (plain ints: kernels/ imports only warp)."""

    SEP = 0
    SLIP = 1
    TIP = 2
    TAU_HI = 3
    TAU_LO = 4
    Q_HI = 5
    Q_LO = 6
    QD_HI = 7
    QD_LO = 8


#: (kind, name, rows, group); per-joint kinds have NQ rows named ``{name}_{j + 1}``
TABLE = (
    (Kind.SEP, "h_sep", 1, "contact"),
    (Kind.SLIP, "h_slip", 1, "contact"),
    (Kind.TIP, "h_tip", 1, "contact"),
    (Kind.TAU_HI, "tau_hi", NQ, "tau"),
    (Kind.TAU_LO, "tau_lo", NQ, "tau"),
    (Kind.Q_HI, "q_hi", NQ, "joint"),
    (Kind.Q_LO, "q_lo", NQ, "joint"),
    (Kind.QD_HI, "qd_hi", NQ, "joint"),
    (Kind.QD_LO, "qd_lo", NQ, "joint"),
)

#: first column of each kind
OFFSET = {}
NAMES: list[str] = []
KIND_OF: list[int] = []
for _kind, _name, _n, _group in TABLE:
    OFFSET[_kind] = len(NAMES)
    NAMES += [_name] if _n == 1 else [f"{_name}_{j + 1}" for j in range(_n)]
    KIND_OF += [_kind] * _n
#: constraint rows per interval
NCON = len(NAMES)
GROUPS = tuple(dict.fromkeys(g for *_, g in TABLE))


def rows_of_group(group: str) -> list[int]:
    """Columns of the rows of a group ("contact", "tau", "joint")."""
    if group not in GROUPS:
        raise ValueError(f"unknown constraint group {group!r}; known: {', '.join(GROUPS)}")
    kinds = {k for k, _, _, g in TABLE if g == group}
    return [c for c, k in enumerate(KIND_OF) if k in kinds]


#: the contact rows (separation, slip, tip): what the ARMOUR baseline leaves out
CONTACT_ROWS = tuple(int(c) for c in rows_of_group("contact"))
CONTACT_NAMES = tuple(NAMES[c] for c in CONTACT_ROWS)

# Warp constants of the kernels (kernels/constraints.py)
C_SEP = wp.constant(OFFSET[Kind.SEP])
C_SLIP = wp.constant(OFFSET[Kind.SLIP])
C_TIP = wp.constant(OFFSET[Kind.TIP])
C_TAU_HI = wp.constant(OFFSET[Kind.TAU_HI])
C_TAU_LO = wp.constant(OFFSET[Kind.TAU_LO])
C_Q_HI = wp.constant(OFFSET[Kind.Q_HI])
C_Q_LO = wp.constant(OFFSET[Kind.Q_LO])
C_QD_HI = wp.constant(OFFSET[Kind.QD_HI])
C_QD_LO = wp.constant(OFFSET[Kind.QD_LO])
