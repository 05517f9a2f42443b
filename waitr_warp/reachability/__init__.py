"""Reachable sets of one planning iteration, for a batch of worlds (host side of ``waitr_warp.kernels``).

- :mod:`.reach`: Model/Data of the reachability engine; trajectory PZs, PZ-FK, volumes, PZ-RNEA, rows
- :mod:`.arena`: the PZ arena (allocation, read-back, op builder)
- :mod:`.collision`: obstacle-avoidance rows (ARMTD eq. 27-31) for every moving volume
"""
