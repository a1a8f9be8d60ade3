"""Typed errors of the offline tooling; messages name the field and the value."""
from __future__ import annotations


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
        super().__init__(f"{field} = {value!r}: {reason}")


class DesignError(DdtrackError, ValueError):
    """The model or the weights do not admit a controller design."""
