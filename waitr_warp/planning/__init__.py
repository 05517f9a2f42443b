"""One planning iteration: waypoint, NLP over k, independent re-check (WAITR Alg. 2).

- :mod:`.hlp`: high-level planners (straight line, graph) giving the waypoint of each iteration
- :mod:`.planner`: :class:`~waitr_warp.planning.planner.Planner`, over a batch of worlds (IPOPT)
- :mod:`.certify`: the certificate checks of a plan (PZ rows at k, and MuJoCo with a free object)
"""
