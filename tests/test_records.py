"""iagf.records.project: one record's fields onto another by name, in closed form."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import pytest

from iagf.errors import IAGFError
from iagf.records import _direct_plan, project, record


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


# -- record(): a frozen record filled directly -------------------------------------------------


@dataclass(frozen=True)
class Checked:
    speed: float

    def __post_init__(self) -> None:
        if self.speed < 0:
            raise ValueError(f"speed must be >= 0, got {self.speed}")


@dataclass(frozen=True)
class Listed:
    name: str
    items: list = field(default_factory=list)
    count: int = 3
    derived: int = field(init=False, default=7)
    log: list = field(init=False, default_factory=list)


def test_record_is_the_instance_the_class_call_gives_field_for_field_and_in_order():
    from iagf.trial.sample import TrialSample

    values = dict(t=0.5, x=np.zeros(2), x_dot=np.ones(2), v_h=np.zeros(2), a_h=np.zeros(2),
                  a_r=np.zeros(2), a_SA=np.zeros(2), posterior=np.full(3, 1 / 3), g_star=1, C=0.1,
                  beta=0.2, field_mode="passive", d_h=0.3, f_c=np.zeros(2), m=0.08, target="A",
                  applied=True)
    shuffled = dict(reversed(list(values.items())))
    a, b = record(TrialSample, **shuffled), TrialSample(**values)
    assert type(a) is TrialSample
    assert list(vars(a)) == list(vars(b)) == list(values)  # the declaration's order, not the call's
    assert all(vars(a)[k] is vars(b)[k] for k in values)
    assert _direct_plan(TrialSample) is not None  # filled directly, without __init__
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.t = 1.0


def test_record_fills_defaults_factories_and_init_false_fields_as_init_does():
    a, b = record(Listed, name="n"), Listed(name="n")
    assert vars(a) == vars(b) == {"name": "n", "items": [], "count": 3, "log": []}  # derived: the class's
    assert a.derived == b.derived == 7
    assert record(Listed, name="m").items is not a.items  # the factory called anew
    assert record(Listed, name="n", count=5).count == 5


def test_record_refuses_what_the_class_call_refuses_and_names_it():
    with pytest.raises(TypeError, match="missing required argument: 'name'"):
        record(Listed, count=1)
    with pytest.raises(TypeError, match=r"unexpected keyword argument\(s\) \['colour'\]"):
        record(Listed, name="n", colour="red")
    with pytest.raises(TypeError, match=r"unexpected keyword argument\(s\) \['derived'\]"):
        record(Listed, name="n", items=[], count=1, derived=2)  # as many names as init fields


def test_record_calls_classes_it_cannot_fill_directly():
    assert _direct_plan(Checked) is None  # __post_init__ runs
    with pytest.raises(ValueError, match="speed must be >= 0"):
        record(Checked, speed=-1.0)
    assert record(Checked, speed=2.0).speed == 2.0

    @dataclass(frozen=True)
    class Own:
        a: int

        def __init__(self, a: int) -> None:  # its own __init__, not the generated one
            object.__setattr__(self, "a", a * 2)

    Plain = dataclasses.make_dataclass("Plain", [("a", int)])  # not frozen: its __init__ is cheap
    assert _direct_plan(Own) is None and record(Own, a=2).a == 4
    assert _direct_plan(Plain) is None and record(Plain, a=2).a == 2
