"""Exceptions that carry the context a user needs to fix their input."""

from __future__ import annotations


class WaitrError(Exception):
    """Base class of every error raised by waitr_warp on purpose."""


class InputError(WaitrError, ValueError):
    """Bad user input: names the file, the field and the offending value.

    Attributes:
        file: path of the file (or "<api>" for values passed in Python).
        field: dotted field name, e.g. ``obstacles[3].size``.
        value: the offending value, as given.
        reason: what is wrong with it.
    """

    def __init__(self, file: str, field: str, value, reason: str):
        self.file, self.field, self.value, self.reason = str(file), field, value, reason
        shown = repr(value)
        if len(shown) > 200:  # one readable line, whatever the value
            shown = shown[:160] + f"... ({len(shown)} characters)"
        super().__init__(" ".join(f"{self.file}: {field} = {shown}: {reason}".split()))


class CapacityError(WaitrError, RuntimeError):
    """A fixed capacity was exceeded where the result could not stay sound."""
