"""The robot and what it carries, from the one description (``waitr_warp/data/*.toml``).

- :mod:`.robot`: the robot description and the WAITR extended arm built from it
- :mod:`.objects`: the tray fixed to the gripper and the unsecured object on it
- :mod:`.uncertainty`: interval inertial parameters [Delta] and a sampler inside them
- :mod:`.spatial`: small rigid-body helpers (rotations, inertia packing)
- :mod:`.dynamics`: point dynamics (passivity RNEA) in numpy, the oracle of the set-valued code
- :mod:`.pinocchio_model`, :mod:`.mjcf`: the Pinocchio and MuJoCo models of the same description
"""
