"""Tracking a certified plan: the robust passivity controller of WAITR Lemma 5.

- :mod:`.control`: the reference controller in numpy, its sound per-step bounds (the test oracle)
- :mod:`.control_fast`: the same controller as one recorded Warp CPU launch per step
"""
