"""Arm configurations with a level tray (contact normal along world +z)."""

from __future__ import annotations

import numpy as np

#: Kinova's "home" posture with joint 7 turned so that the tray is level (normal within 5e-6 rad of +z) [rad].
HOME_LEVEL = np.array([0.0, 0.2618, 3.1416, -2.2689, 0.0, 0.9599, 0.0])
