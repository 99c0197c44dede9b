"""Projection of one record onto another: the one way a record's fields reach another record.

A decision step's state is recorded once (:class:`iagf.trial.TrialSample`); what the trial
reports (:class:`iagf.trial.TrialState`), what a session publishes, what a study records and
what a participant's page receives are *projections* of it: the target record takes the
source's attributes that it names, so a field added to a record reaches exactly the records that
declare it, and no hand-copied field list can fall out of step. A whitelist target (one that
declares only what may be shown) therefore cannot leak a field it does not name.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, TypeVar

from iagf.errors import IAGFError

T = TypeVar("T")

_MISSING = object()


def project(source: Any, target_cls: type[T], /, **overrides: Any) -> T:
    """``target_cls`` (a dataclass) built from the attributes of ``source`` that it names.

    Every init field of ``target_cls`` takes, in this order: ``overrides[name]``, else
    ``getattr(source, name)``, else the field's default. A field with none of the three raises
    :class:`IAGFError` naming it; an override that ``target_cls`` does not declare raises too.
    ``source`` is read only (attributes and properties alike); nothing is copied deeply.
    """
    try:
        from_source = _from_source(target_cls, tuple(overrides))
    except TypeError:  # unhashable: not a class at all
        raise IAGFError(f"project() targets a dataclass type, got {target_cls!r}") from None
    values = overrides  # the call's own dict: the overrides, then what the source gives
    for name, required in from_source:
        v = getattr(source, name, _MISSING)
        if v is not _MISSING:
            values[name] = v
        elif required:
            raise IAGFError(f"{target_cls.__name__}.{name} is neither an attribute of "
                            f"{type(source).__name__} nor given")
    return target_cls(**values)


@functools.lru_cache(maxsize=256)
def _from_source(target_cls: type, given: tuple[str, ...]) -> tuple[tuple[str, bool], ...]:
    """(name, required) of the init fields of ``target_cls`` that the overrides ``given`` leave to
    the source, in field order; an override it does not declare raises :class:`IAGFError`."""
    fields, names = _init_fields(target_cls)
    if not names.issuperset(given):
        unknown = sorted(set(given) - names)
        raise IAGFError(f"{target_cls.__name__} has no field(s) {unknown}; its fields: {sorted(names)}")
    return tuple((n, r) for n, r in fields if n not in given)


@functools.lru_cache(maxsize=64)
def _init_fields(target_cls: type) -> tuple[tuple[tuple[str, bool], ...], frozenset[str]]:
    """(name, required) of ``target_cls``'s init fields in order, and their names: read once per
    class (a dataclass's fields are fixed when its class is made)."""
    if not (isinstance(target_cls, type) and dataclasses.is_dataclass(target_cls)):
        raise IAGFError(f"project() targets a dataclass type, got {target_cls!r}")
    fields = tuple((f.name, f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING)
                   for f in dataclasses.fields(target_cls) if f.init)
    return fields, frozenset(n for n, _ in fields)
