"""Headless trials driven by a simulated operator (:mod:`iagf.operators`).

The one function :func:`run_trial` is what the smoke test, the batch evaluation and the
demonstration tools call: it builds a :class:`~iagf.trial.Trial`, lets a
:class:`~iagf.operators.GoalDirectedOperator` act at ``operator_rate`` [Hz] on what it
perceives, and steps the trial tick by tick until it ends (success, wrong item or timeout).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from iagf.decision import DecisionLoop
from iagf.errors import IAGFError
from iagf.events import EventKind, TrialOutcome
from iagf.operators import GoalDirectedOperator, OperatorObservation, OperatorParams, device_named
from iagf.scenarios import Scenario
from iagf.trial import Trial, TrialSpec


#: How often the simulated operator acts [Hz]: the browser app samples the gamepad / SpaceMouse /
#: keyboard and sends the command at 60 Hz (``web_assets/iagf_input.js`` SEND_HZ), so the
#: simulated operator reaches the trial through the same input rate as a person does (the human
#: model's own time constants — 0.2 s visual delay, 0.1 s noise filter — are far slower).
OPERATOR_RATE = 60.0


@dataclass(frozen=True)
class OperatorRun:
    """A finished headless trial and the operator that drove it."""

    trial: Trial
    params: OperatorParams

    @property
    def outcome(self) -> TrialOutcome | None:
        return self.trial.outcome


def observe(trial: Trial) -> OperatorObservation:
    """What the operator perceives of ``trial`` now (plane vectors, or (3,) in a 3-D trial)."""
    shelves: tuple = ()
    if trial.dims == 3:
        x, x_dot = trial.arm.position, trial.arm.velocity
        shelves = _shelf_boxes(trial)
    else:
        x, x_dot = trial.arm.x, trial.arm.x_dot
    return OperatorObservation(
        t=trial.t,
        x=x,
        x_dot=x_dot,
        goals=trial.goal_positions,
        goal_sequence=trial.spec.task.goals,
        prompts=trial.prompts,
        f_c=trial.f_c,
        grasp_busy=trial.arm.grasp_primitive.active,
        shelves=shelves,
    )


def _shelf_boxes(trial: Trial) -> tuple[tuple[float, float, float, float, float], ...]:
    """The layout's shelves as (x_min, x_max, y_min, y_max, top_z) [m], what the operator sees."""
    return tuple((s.centre_xy[0] - s.size[0], s.centre_xy[0] + s.size[0],
                  s.centre_xy[1] - s.size[1], s.centre_xy[1] + s.size[1], float(s.top_z))
                 for s in getattr(trial.arm.layout, "shelves", ()))


def run_trial(
    spec: TrialSpec,
    *,
    params: OperatorParams | None = None,
    operator_seed: int = 0,
    operator_rate: float = OPERATOR_RATE,
    decision: DecisionLoop | None = None,
    on_tick: Callable[[Trial], None] | None = None,
    on_start: Callable[[Trial], None] | None = None,
) -> OperatorRun:
    """Run ``spec`` to its end with a simulated operator; returns the finished trial.

    ``params`` default to the nominal operator, hesitant in S3. The operator's noise is seeded
    by ``operator_seed``; the desk by ``spec.seed``; both runs of one pair are identical.
    ``on_tick``, if given, is called with the trial after every tick (benchmarks read it there);
    without it, the ticks up to the operator's next act run in one :meth:`Trial.run` call (the
    same ticks). ``on_start``, if given, is called once with the built trial before its first tick.
    """
    if not (operator_rate > 0 and np.isfinite(operator_rate)):
        raise IAGFError(f"operator_rate must be > 0 [Hz], got {operator_rate!r}")
    if params is None:
        params = OperatorParams(hesitation=0.6 if spec.scenario is Scenario.S3 else 0.0)
    trial = Trial(spec, decision=decision)
    operator = GoalDirectedOperator(
        params,
        device_named(spec.device),
        max_speed=spec.config.max_speed,
        rng=np.random.default_rng(operator_seed),
    )
    # act on the ticks where ⌊tick·rate·dt⌋ steps up: operator_rate on average, like a browser timer
    per_tick = operator_rate * trial.dt
    seen = 0
    tick = 0
    slot = -1
    if on_start is not None:
        on_start(trial)
    while not trial.done:
        now = int(tick * per_tick + 1e-9)
        if now != slot:
            slot = now
            trial.set_command(operator.act(observe(trial)))
        if on_tick is None:  # up to the operator's next act in one call (Trial.run: the same ticks)
            n = 1
            while int((tick + n) * per_tick + 1e-9) == slot:
                n += 1
            tick += trial.run(n)
        else:
            trial.tick()
            on_tick(trial)
            tick += 1
        if len(trial.events) > seen:
            if any(e.kind is EventKind.GRASP_MISSED for e in trial.events[seen:]):
                operator.retry_grasp()
            seen = len(trial.events)
    return OperatorRun(trial=trial, params=params)
