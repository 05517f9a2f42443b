"""NoT: the reactive QP controller for non-prehensile transport (Subburaman, Selvaggio, Ruggiero 2023).

Modules, each named for what it holds:

- :mod:`.model`: ``NotModel`` (constants: Pinocchio model of arm + tray, task frames, grasp matrix,
  friction pyramid, limits, Table I gains/weights) and ``dynamics_terms`` (per-step M, h, J, Jdot qd,
  task-space and object dynamics, eq. 2-6).
- :mod:`.tilting`: the adaptive tilting function (eq. 10) and the tilt trajectory built from it.
- :mod:`.motions`: quintic test motions 1 and 2, start configuration, desired task trajectories.
- :mod:`.qp`: the QP (7), sparse matrices built once, OSQP warm-started, values updated per step.
- :mod:`.osc`: the controllers: NoT (QP + multi-task OSC, eq. 11-16) and the baselines ID and OSC.
- :mod:`.experiment`: closed-loop MuJoCo runs, slip / tracking / tilt curves, JSON and plots.
- :mod:`.trial`: NoT on a study world (``not+graph`` in ``waitr study``): the HLP's waypoints as a
  joint path, tracked with the carried object; the WAITR trial's record fields.
"""
