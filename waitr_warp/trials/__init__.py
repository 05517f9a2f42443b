"""Closed-loop trials and the Monte Carlo study (WAITR Alg. 3, Table II).

- :mod:`.protocol`: the evaluation protocol's defaults, as data
- :mod:`.run`: one trial (plan, track for t_p, repeat), its outcome and record
- :mod:`.lockstep`: the lockstep driver: every live trial plans in one batched call, then tracks
- :mod:`.study`: the study over worlds x methods (workers, resume, summary)
- :mod:`.record`: rerun recordings and constraint-margin plots of a trial
"""
