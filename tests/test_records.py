"""iagf.records.project: one record's fields onto another by name, in closed form."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import pytest

from iagf.errors import IAGFError
from iagf.records import project


@dataclass(frozen=True)
class Source:
    t: float
    x: np.ndarray
    C: float
    secret: str = "IAGF-SA"

    @property
    def speed(self) -> float:
        return float(np.linalg.norm(self.x))


@dataclass(frozen=True)
class Target:
    t: float
    x: np.ndarray
    speed: float
    label: str = "Mode 1"
    tags: tuple[str, ...] = field(default_factory=tuple)
    derived: int = field(init=False, default=0)


def test_fields_by_name_properties_included_nothing_copied():
    s = Source(t=1.5, x=np.array([3.0, 4.0]), C=0.2)
    t = project(s, Target)
    assert (t.t, t.speed, t.label, t.tags, t.derived) == (1.5, 5.0, "Mode 1", (), 0)
    assert t.x is s.x
    assert not hasattr(t, "secret") and not hasattr(t, "C")


def test_overrides_win_over_the_source_and_the_defaults():
    s = Source(t=1.5, x=np.zeros(2), C=0.2)
    t = project(s, Target, t=2.0, label="Mode 3", tags=("a",))
    assert (t.t, t.label, t.tags, t.speed) == (2.0, "Mode 3", ("a",), 0.0)


def test_a_required_field_neither_in_source_nor_given_is_named():
    with pytest.raises(IAGFError, match=r"Target\.speed is neither an attribute of SimpleNamespace"):
        from types import SimpleNamespace

        project(SimpleNamespace(t=0.0, x=np.zeros(2)), Target)


def test_an_override_the_target_does_not_declare_is_refused():
    s = Source(t=0.0, x=np.zeros(2), C=0.0)
    with pytest.raises(IAGFError, match=r"no field\(s\) \['derived', 'secret'\]"):
        project(s, Target, secret="x", derived=1)


def test_the_target_must_be_a_dataclass_type():
    s = Source(t=0.0, x=np.zeros(2), C=0.0)
    for bad in (dict, s, Target(0.0, np.zeros(2), 0.0)):
        with pytest.raises(IAGFError, match="targets a dataclass type"):
            project(s, bad)


def test_a_subclass_target_gets_its_own_fields_too():
    Wider = dataclasses.make_dataclass("Wider", [("C", float, field(default=-1.0))],
                                       bases=(Target,), frozen=True)
    w = project(Source(t=0.0, x=np.ones(2), C=0.25), Wider)
    assert w.C == 0.25 and w.speed == pytest.approx(np.sqrt(2))
