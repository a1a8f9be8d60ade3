"""Typed errors of the offline tooling; messages name the field and the value."""
from __future__ import annotations

import reprlib

# Short, one-line, recursion-safe reprs: a value in a message may be a 5000-deep list or a megabyte string.
_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxstring, _REPR.maxother = 3, 8, 60, 60


class DdtrackError(Exception):
    """Base of every error ddtrack reports to a user as one line."""


class ParamError(DdtrackError, ValueError):
    """A parameter (file field, command-line option, input file) is missing, malformed or out of range.

    Attributes `field`, `value` and `reason`; the message names all three.
    """

    def __init__(self, field: str, value: object, reason: str) -> None:
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field} = {_REPR.repr(value)}: {reason}")


class DesignError(DdtrackError, ValueError):
    """The model or the weights do not admit a controller design."""
