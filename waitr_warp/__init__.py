"""waitr_warp: certifiably safe motion planning for arms carrying unsecured objects.

WAITR (Brei et al. 2023) on ARMOUR's polynomial-zonotope reachability, in Warp kernels.
"""

__version__ = "0.1.0"

from waitr_warp.errors import CapacityError, InputError, WaitrError  # noqa: F401
from waitr_warp.model.objects import ObjectSpec, TraySpec  # noqa: F401
from waitr_warp.model.robot import ExtendedArm, InertialParams, load_robot  # noqa: F401
