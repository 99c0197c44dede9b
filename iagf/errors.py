"""The library's own exceptions.

Every invalid argument to a public function of :mod:`iagf` raises :class:`IAGFError` (or a
subclass) with a message naming the argument, its value and the valid range. It subclasses
:class:`ValueError` so callers that already catch ``ValueError`` keep working.
"""

from __future__ import annotations

import enum
from typing import TypeVar

E = TypeVar("E", bound=enum.Enum)


class IAGFError(ValueError):
    """An argument outside its documented domain (message names argument and valid range)."""


class CommandRefused(IAGFError):
    """A command to the simulated arm was refused (non-finite or out of range); the arm holds."""


class ModelFormatError(IAGFError):
    """Stored weights do not match the expected format version or shapes."""


def parse_member(cls: type[E], value: "E | object", what: str) -> E:
    """``value`` as a member of the enum ``cls`` (a member or its value), else :class:`IAGFError`
    saying "unknown {what}" and naming the valid values."""
    if isinstance(value, cls):
        return value
    try:
        return cls(value)
    except ValueError:
        raise IAGFError(f"unknown {what} {value!r}; valid: {[k.value for k in cls]}") from None
