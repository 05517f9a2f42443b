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


#: keyword arguments / options that were removed, with what to use instead
REMOVED_OPTIONS = {
    "nmono_e": "the keyed tracking-error layer (nmono_e, --nmono-e) was removed: use the dense error layer, "
    "error_layer='er' in Python or --error-layer er on the command line",
    "reference": "the numpy reference loop (RobustController, reference=True) moved to the tests (tests/oracle/): "
    "trials always track with the Warp controller (waitr_warp.tracking.control.BatchController)",
}


def reject_removed(where: str, kwargs: dict) -> None:
    """Raise for the leftover keyword arguments ``kwargs`` of ``where``: InputError naming a removed option
    and its replacement (:data:`REMOVED_OPTIONS`), TypeError for any other unknown one."""
    for name, value in kwargs.items():
        if name in REMOVED_OPTIONS:
            raise InputError("<api>", f"{where}({name}=...)", value, REMOVED_OPTIONS[name])
        raise TypeError(f"{where}() got an unexpected keyword argument {name!r}")
