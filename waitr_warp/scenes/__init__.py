"""Worlds to plan in: obstacles, start and goal, settings.

- :mod:`.scenario`: TOML/CSV scenarios and the :class:`~waitr_warp.scenes.scenario.World` they load into
- :mod:`.worlds`: random worlds (WAITR Sec. V-C)
- :mod:`.geometry`: exact point geometry of arm, tray and object among box obstacles
- :mod:`.show`: ``waitr show``, a summary and picture of a world
"""
