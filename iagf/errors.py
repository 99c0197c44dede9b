"""The library's own exceptions.

Every invalid argument to a public function of :mod:`iagf` raises :class:`IAGFError` (or a
subclass) with a message naming the argument, its value and the valid range. It subclasses
:class:`ValueError` so callers that already catch ``ValueError`` keep working.
"""

from __future__ import annotations


class IAGFError(ValueError):
    """An argument outside its documented domain (message names argument and valid range)."""


class CommandRefused(IAGFError):
    """A command to the simulated arm was refused (non-finite or out of range); the arm holds."""


class ModelFormatError(IAGFError):
    """Stored weights do not match the expected format version or shapes."""
