"""Tracking a certified plan: the robust passivity controller of WAITR Lemma 5.

- :mod:`.control`: :class:`~.control.BatchController`, the controllers of nworld worlds as one Warp state
  with a world axis (one launch per step), its parameter box and input bounds; its numpy oracle is
  tests/oracle/control.py
"""
