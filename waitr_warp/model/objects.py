"""The tray fixed to the gripper and the unsecured object resting on it (WAITR Sec. III-A)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from waitr_warp.model.spatial import inertia_matrix


@dataclass(frozen=True)
class TraySpec:
    """A flat plate fixed to the gripper.

    Attributes:
        size: full side lengths (x, y, thickness) of the plate [m], in the tray frame.
        center: plate centre in the tray frame [m], shape (3,).
        mass: [kg]. com: (3,) in the tray frame [m]. inertia: six entries about the COM [kg m^2].
        xyz, rpy: pose of the tray frame in the gripper frame [m], [rad].
        contact_xyz: origin of the contact frame in the tray frame [m]; the contact frame is not
            rotated, its z axis is the contact normal (pointing into the object).
        friction: the plate's Coulomb coefficient in simulation (the object's mu governs the pair).
    """

    size: tuple = (0.15, 0.15, 0.00254)
    center: tuple = (0.0, -0.075, 0.0)
    mass: float = 0.044
    com: tuple = (0.0, -0.05717, 0.0)
    inertia: tuple = (3.615e-5, 3.615e-5, 7.225e-5, 0.0, 0.0, 0.0)
    xyz: tuple = (0.0, -0.14948, 0.0)
    rpy: tuple = (0.0, 1.570796327, 0.0)
    contact_xyz: tuple = (0.0, -0.075, 0.00127)

    @property
    def inertia_matrix(self) -> np.ndarray:
        return inertia_matrix(self.inertia)


@dataclass(frozen=True)
class ObjectSpec:
    """The unsecured object (box or cylinder) resting on the tray.

    Attributes:
        shape: "box" or "cylinder".
        size: box full side lengths (x, y, z) [m]; for a cylinder (diameter, diameter, height).
        mass: [kg].
        inertia: six entries about the COM [kg m^2]; None derives it from shape, size and mass.
        com_height: height of the COM above the contact plane [m] (along the contact normal).
        contact_radius: radius r of the circular contact patch assumed by the tip constraint [m].
        mu: static friction coefficient between object and tray.
    """

    shape: str = "box"
    size: tuple = (0.058, 0.058, 0.058)
    mass: float = 0.172
    inertia: tuple | None = (7.385e-5, 7.385e-5, 7.385e-5, 0.0, 0.0, 0.0)
    com_height: float = 0.029
    contact_radius: float = 0.029
    mu: float = 0.6

    @property
    def inertia_matrix(self) -> np.ndarray:
        if self.inertia is not None:
            return inertia_matrix(self.inertia)
        m = self.mass
        if self.shape == "box":
            x, y, z = self.size
            return np.diag([m * (y * y + z * z), m * (x * x + z * z), m * (x * x + y * y)]) / 12.0
        rad, h = 0.5 * self.size[0], self.size[2]
        ixx = m * (3 * rad * rad + h * h) / 12.0
        return np.diag([ixx, ixx, 0.5 * m * rad * rad])

    @property
    def com(self) -> np.ndarray:
        """COM in the contact frame [m], shape (3,)."""
        return np.array([0.0, 0.0, self.com_height])

    @property
    def height(self) -> float:
        return float(self.size[2])

    @property
    def box_center(self) -> np.ndarray:
        """Centre of the object's solid in the contact frame [m] (it stands on the contact plane)."""
        return np.array([0.0, 0.0, 0.5 * self.height])

    @property
    def box_half(self) -> np.ndarray:
        """(3,) half side lengths of the smallest contact-frame box containing the object [m].

        A box: its own half sizes. A cylinder (axis along the contact normal, radius size[0] / 2 as
        in the MuJoCo geom of :mod:`waitr_warp.model.mjcf`): the circumscribed square prism."""
        if self.shape == "box":
            return 0.5 * np.asarray(self.size, float)
        r = 0.5 * float(self.size[0])
        return np.array([r, r, 0.5 * self.height])
