"""The tutorial's step judge (participants.tutorial) in closed form: each step completes exactly
when its rule is met, only after the step before it, and never from the page's say-so."""

from __future__ import annotations

import pytest

from iagf.errors import IAGFError
from participants.tutorial import (STEER_PATH_M, STILL_HOLD_S, STILL_SPEED, STEPS, TutorialObs,
                                   TutorialProgress, TutorialStep, judge)


def run(obs, p=None):
    p = p or TutorialProgress()
    for o in obs:
        p = judge(p, o)
    return p


def line(n, dx, t0=0.0, dt=0.05, v=(0.1, 0.0)):
    """n observations moving dx [m] each along x."""
    return [TutorialObs(t0 + k * dt, (k * dx, 0.0), v) for k in range(n)]


def test_steer_completes_at_the_path_length_not_before():
    dx = 0.01
    n_needed = round(STEER_PATH_M / dx) + 1  # path after n observations: (n - 1) * dx
    assert run(line(n_needed - 1, dx)).done == ()
    assert run(line(n_needed, dx)).done == ("steer",)
    # back and forth counts as path (it is steering), net displacement does not matter
    wiggle = [TutorialObs(0.05 * k, ((k % 2) * 0.05, 0.0), (0.1, 0.0)) for k in range(5)]
    assert run(wiggle).path_m == pytest.approx(0.2) and run(wiggle).done == ("steer",)


def test_stop_needs_a_still_spell_after_the_steer():
    p = run(line(20, 0.01))
    assert p.done == ("steer",)
    t0 = 1.0
    still = [TutorialObs(t0 + 0.1 * k, (0.19, 0.0), (STILL_SPEED * 0.5, 0.0)) for k in range(11)]
    assert run(still[:10], p).done == ("steer",)  # 0.9 s still
    assert run(still, p).done == ("steer", "stop")  # 1.0 s still
    # a movement in the middle restarts the spell
    broken = still[:6] + [TutorialObs(t0 + 0.6, (0.19, 0.0), (0.05, 0.0))] + \
        [TutorialObs(t0 + 0.7 + 0.1 * k, (0.19, 0.0), (0.0, 0.0)) for k in range(10)]
    assert run(broken, p).done == ("steer",)
    assert STILL_HOLD_S == pytest.approx(1.0)


def test_grasp_and_switch_only_in_order_and_only_the_named_item():
    # a grasp before steering counts for nothing
    early = run([TutorialObs(0.0, (0, 0), (0, 0), grasped="A")])
    assert early.done == ()
    p = run(line(20, 0.01) + [TutorialObs(1.0 + 0.1 * k, (0.19, 0), (0, 0)) for k in range(12)])
    assert p.done == ("steer", "stop")
    p = judge(p, TutorialObs(3.0, (0.19, 0), (0, 0), grasped="B"))
    assert p.done == ("steer", "stop", "grasp") and not p.complete
    # a grasp before any prompt does not complete the switch
    assert judge(p, TutorialObs(4.0, (0.19, 0), (0, 0), grasped="C")).done == p.done
    p = judge(p, TutorialObs(5.0, (0.19, 0), (0, 0), prompt="C"))
    assert p.prompted == "C"
    assert judge(p, TutorialObs(6.0, (0.19, 0), (0, 0), grasped="A")).done == p.done  # not the named item
    done = judge(p, TutorialObs(6.0, (0.19, 0), (0, 0), grasped="C"))
    assert done.done == STEPS and done.complete and done.step is None
    assert [s["done"] for s in done.public()] == [True] * 4
    assert judge(done, TutorialObs(7.0, (0.5, 0), (0.3, 0))) == done  # finished: unchanged


def test_public_steps_name_the_current_step():
    p = TutorialProgress(done=("steer",))
    pub = p.public()
    assert [s["id"] for s in pub] == list(STEPS)
    assert [s["now"] for s in pub] == [False, True, False, False]
    assert all(s["text"] for s in pub)


@pytest.mark.parametrize("bad", [dict(x=(0.0,)), dict(x=(float("nan"), 0)), dict(x_dot=(0, 0, 0)),
                                 dict(t=float("inf"))])
def test_bad_observations_are_refused(bad):
    kw = dict(t=0.0, x=(0.0, 0.0), x_dot=(0.0, 0.0)) | bad
    with pytest.raises(IAGFError):
        TutorialObs(**kw)


def test_time_must_not_go_back():
    p = judge(TutorialProgress(), TutorialObs(1.0, (0, 0), (0, 0)))
    with pytest.raises(IAGFError, match="time order"):
        judge(p, TutorialObs(0.5, (0, 0), (0, 0)))


def test_steps_are_a_str_enum_and_the_page_gets_their_names():
    assert STEPS == tuple(TutorialStep) and [s.value for s in STEPS] == ["steer", "stop", "grasp", "switch"]
    pub = TutorialProgress(done=(TutorialStep.STEER,)).public()
    assert [(type(p["id"]), p["id"], p["done"], p["now"]) for p in pub] == [
        (str, "steer", True, False), (str, "stop", False, True),
        (str, "grasp", False, False), (str, "switch", False, False)]
