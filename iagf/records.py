"""Projection of one record onto another: the one way a record's fields reach another record.

A decision step's state is recorded once (:class:`iagf.trial.TrialSample`); what the trial
reports (:class:`iagf.trial.TrialState`), what a session publishes, what a study records and
what a participant's page receives are *projections* of it: the target record takes the
source's attributes that it names, so a field added to a record reaches exactly the records that
declare it, and no hand-copied field list can fall out of step. A whitelist target (one that
declares only what may be shown) therefore cannot leak a field it does not name.

A frozen record is built by :func:`record` (what :func:`project` returns too): the instance a
call of its class gives, without the generated ``__init__``'s one ``object.__setattr__`` per
field (a decision step builds a :class:`~iagf.trial.TrialSample` of 17 fields; its cost:
``benchmarks.tick``).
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
    return record(target_cls, **values)


def record(cls: type[T], /, **values: Any) -> T:
    """``cls(**values)``, the same instance field for field, for a dataclass ``cls``.

    A frozen dataclass whose ``__init__`` is the one :func:`dataclasses.dataclass` generated —
    no ``__post_init__``, no ``InitVar`` or ``ClassVar`` pseudo-field, no ``__slots__``, no
    ``__new__`` of its own — is filled directly: each field in declaration order takes
    ``values[name]``, else its default (``default_factory()`` called anew), else (a required
    field) a TypeError names it, as the call would; a name it does not declare raises
    TypeError too; a field with ``init=False`` is set only where it has a default factory (a
    plain default stays the class attribute), as the generated ``__init__`` does. Every other class is called. The instance stays frozen (its ``__setattr__``
    is the dataclass's), and is equal attribute for attribute to what ``cls(**values)`` gives.
    """
    plan = _direct_plan(cls)
    if plan is None:
        return cls(**values)
    names, fields = plan
    obj = object.__new__(cls)
    d = obj.__dict__
    if names is not None and len(values) == len(names):  # every field given: filled in C
        try:
            d.update(zip(names, map(values.__getitem__, names)))
            return obj
        except KeyError:  # as many names, not the same: the loop below names what is wrong
            d.clear()
    given = 0
    for name, init, default, factory in fields:
        if not init:  # the generated __init__ sets only a factory's value (a default is the class's)
            if factory is not None:
                d[name] = factory()
            continue
        v = values.get(name, _MISSING)
        if v is not _MISSING:
            given += 1
        elif factory is not None:
            v = factory()
        elif default is not _MISSING:
            v = default
        else:
            raise TypeError(f"{cls.__name__}.__init__() missing required argument: '{name}'")
        d[name] = v
    if given != len(values):
        unknown = sorted(set(values) - {f[0] for f in fields if f[1]})
        raise TypeError(f"{cls.__name__}.__init__() got unexpected keyword argument(s) {unknown}")
    return obj


@functools.lru_cache(maxsize=64)
def _direct_plan(cls: type) -> tuple[tuple[str, ...] | None, tuple[tuple[str, bool, Any, Any], ...]] | None:
    """Where :func:`record` may fill an instance of ``cls`` directly (see there): the names of
    its fields in order where every field is an init field (else None), and (name, init,
    default, default_factory) of each field in order (``_MISSING`` / None where it has none);
    else None. Read once per class."""
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        return None
    params = cls.__dataclass_params__
    init = cls.__init__
    code = getattr(init, "__code__", None)
    generated = (code is not None and code.co_filename == "<string>"  # exec'd by dataclasses
                 and init.__qualname__.endswith(".__init__"))
    fields = dataclasses.fields(cls)
    if not (params.frozen and params.init and generated) or hasattr(cls, "__post_init__") \
            or hasattr(cls, "__slots__") or cls.__new__ is not object.__new__ \
            or len(fields) != len(cls.__dataclass_fields__):  # an InitVar or ClassVar pseudo-field
        return None
    plan = tuple((f.name, f.init, _MISSING if f.default is dataclasses.MISSING else f.default,
                  None if f.default_factory is dataclasses.MISSING else f.default_factory) for f in fields)
    all_init = all(f.init for f in fields)
    return (tuple(f.name for f in fields) if all_init else None), plan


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
