"""MuJoCo simulation of the arm carrying the object: world (SimWorld, StepReport), monitor
(TrialMonitor, thresholds), control (ComputedTorque), trajectory (Quintic), rollout (run_tracking),
configs (level-tray configurations) and rig (slip/tip/lift-off test rig)."""
