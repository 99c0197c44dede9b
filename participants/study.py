"""The paper's user study as data (Sec. "User Study").

Three collaboration methods (NA, SA, IAGF-SA) × three scenarios (S1 single-minded, S2
goal-switching, S3 indecisive exploration) × two control devices (joystick, haptic), within
subject. Each participant performs 2 tasks per scenario, so
2 tasks × 3 scenarios × 3 methods × 2 devices = 36 trials, after informed consent, a 5-minute
tutorial and a 10-minute practice session (Sec. "Participants and Procedure"). After the trials
of each device, the participant rates every method on the CAS and the SUS.

In this browser product the paper's "haptic" device (3D Systems Touch) is the SpaceMouse /
haptic channel; the names ``joystick`` and ``haptic`` are kept so results line up with the
paper's figures.

Everything here is immutable data; :class:`StudyConfig` is the one knob, and
:meth:`StudyConfig.shortened` gives a protocol short enough for tests.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from enum import Enum

from iagf.devices import Device  # the paper's device conditions (one Device type for the product)
from iagf.errors import IAGFError
from iagf.methods import Method  # the pipeline's collaboration methods (one definition)
from iagf.scenarios import GOALS  # one list of goals for the product
from iagf.scenarios import TASKS as _PIPELINE_TASKS
from iagf.scenarios import Scenario as _PipelineScenario


class TLXMode(str, Enum):
    """Whether and how the NASA-TLX (Hart & Staveland 1988) is given after each device block.

    ``off`` (the paper's protocol: CAS and SUS only), ``raw`` (six 0–100 subscales, score = their
    mean) or ``weighted`` (the six ratings plus the 15 pairwise comparisons, score = Σ w·r / 15).
    """

    OFF = "off"
    RAW = "raw"
    WEIGHTED = "weighted"


@dataclass(frozen=True)
class Task:
    """One task: the goal sequence the participant is asked to follow.

    ``goals[0]`` is the initial goal; each later goal is announced by an audio prompt when the
    end-effector crosses the (invisible) switching line. The trial ends at a successful grasp
    of ``goals[-1]`` or at the timeout.
    """

    goals: tuple[str, ...]

    def __post_init__(self) -> None:
        if not self.goals:
            raise IAGFError("Task.goals must not be empty")
        for g in self.goals:
            if g not in GOALS:
                raise IAGFError(f"Task.goals: unknown goal {g!r}; valid goals are {GOALS}")
        for a, b in zip(self.goals, self.goals[1:]):
            if a == b:
                raise IAGFError(f"Task.goals: consecutive goals must differ, got {self.goals}")

    @property
    def id(self) -> str:
        """Stable ASCII id, e.g. ``"A"``, ``"A>C"``, ``"A>B>A"``."""
        return ">".join(self.goals)

    @property
    def label(self) -> str:
        """The paper's notation, e.g. ``"A → C"``."""
        return " → ".join(self.goals)

    @property
    def final_goal(self) -> str:
        return self.goals[-1]

    def pipeline_task(self):
        """This task as the trial pipeline's :class:`iagf.scenarios.Task` (scenario included)."""
        from iagf.scenarios import Task as PipelineTask

        return PipelineTask.parse("->".join(self.goals))

    @classmethod
    def parse(cls, task_id: str) -> Task:
        return cls(tuple(task_id.split(">")))


@dataclass(frozen=True)
class Scenario:
    """A scenario of the paper with its tasks, in the paper's order."""

    id: str
    name: str
    description: str
    tasks: tuple[Task, ...]


def _tasks(scenario: _PipelineScenario) -> tuple[Task, ...]:
    """The scenario's tasks, from the pipeline's single list (:data:`iagf.scenarios.TASKS`)."""
    return tuple(Task(t.goals) for t in _PIPELINE_TASKS[scenario])


#: The paper's three scenarios, exactly as listed in Sec. "Task and Scenarios".
SCENARIOS: tuple[Scenario, ...] = (
    Scenario(
        "S1",
        "Single-minded",
        "The user selects one goal at the start and maintains it throughout the task.",
        _tasks(_PipelineScenario.S1),
    ),
    Scenario(
        "S2",
        "Goal-switching",
        "The user changes goals during execution.",
        _tasks(_PipelineScenario.S2),
    ),
    Scenario(
        "S3",
        "Indecisive-exploration",
        "The user exhibits hesitation and repeatedly alternates between goals.",
        _tasks(_PipelineScenario.S3),
    ),
)
SCENARIO_BY_ID: dict[str, Scenario] = {s.id: s for s in SCENARIOS}


class PhaseKind(str, Enum):
    TUTORIAL = "tutorial"
    PRACTICE = "practice"


@dataclass(frozen=True)
class Phase:
    """A phase before the trials. Paper: 5-minute tutorial, 10-minute practice."""

    kind: PhaseKind
    duration_s: float  # [s]
    text: str


@dataclass(frozen=True)
class Consent:
    """The informed-consent text shown to the participant, and its version (stored on consent)."""

    version: str
    text: str


#: Consent text. It asks for no name or e-mail; the participant is known only by a code. It
#: names every input device the page reads (gamepad, 3D mouse, keyboard); the researcher's
#: contact for questions is shown beside it (StudyConfig.contact_name / contact_email).
CONSENT = Consent(
    version="2026-12-v3",
    text=(
        "You are invited to take part in a study of shared-autonomy teleoperation of a simulated "
        "robot arm. You will steer the arm with a gamepad and with a 3D mouse (SpaceMouse) to "
        "grasp items on a desk; the keyboard may be used to try the controls outside the "
        "recorded trials. You will work "
        "under three collaboration modes, and answer two short questionnaires after each device. "
        "The session takes about 60 minutes. We record your control inputs, the simulated "
        "robot's states and your questionnaire answers under a pseudonymous code; we do not ask "
        "for or store your name, e-mail address or any other personal data. A researcher may "
        "watch your session live on their screen (the simulated robot and your control inputs; "
        "no camera, no microphone). Participation is "
        "voluntary and you may stop at any time without giving a reason; data recorded until "
        "then may be kept in pseudonymised form unless you ask the researcher to delete it. "
        "By pressing 'I agree' you confirm that you have read this text and consent to take part; "
        "by pressing 'I do not agree' you decline, and nothing further is asked of you."
    ),
)


#: Defaults of the paper's protocol (Sec. "Participants and Procedure").
TUTORIAL_S = 5 * 60.0
PRACTICE_S = 10 * 60.0
#: Trial timeout [s]: the paper gives none; 120 s is several times a typical grasp (~10–30 s).
TRIAL_TIMEOUT_S = 120.0
TASKS_PER_SCENARIO = 2
#: Study input settings (set by the researcher, the same for every participant and method;
#: the trial page shows them read-only). Defaults and ranges are the device tester's in
#: ``web_assets/iagf_input.js``: radial deadzone 0.12 of full deflection, in [0, 0.5] (past half
#: the stick's travel nothing small moves the arm); sensitivity (gain on the deflection after
#: the deadzone) 1.0, in [0.2, 1.5]; the dead-man (gamepad LB held to move) off.
DEADZONE = 0.12
DEADZONE_RANGE = (0.0, 0.5)
SENSITIVITY = 1.0
SENSITIVITY_RANGE = (0.2, 1.5)
#: Longest contact name / e-mail address shown on the consent page [characters].
MAX_CONTACT_CHARS = 200


@dataclass(frozen=True)
class StudyConfig:
    """The protocol. Defaults are the paper's; :meth:`shortened` for tests.

    Args:
        seed: study seed; schedules (counterbalancing) and trial seeds derive from it.
        methods, devices: conditions, in canonical order.
        scenario_ids: which scenarios of :data:`SCENARIOS` are run.
        tasks_per_scenario: tasks each participant does per scenario (paper: 2).
        tutorial_s, practice_s: durations of the phases [s] (paper: 300 s, 600 s). Guidance,
            not minimums: the page gives them as the expected length, and a guided phase ends
            when its content is done (see ``guided_phases``; criterion in :mod:`app.study.phases`).
        trial_timeout_s: a trial without a successful grasp ends after this [s].
        consent: text and version.
        tlx: NASA-TLX after each device block, one form per method next to CAS and SUS
            (:class:`TLXMode`; default ``off``, so the paper's protocol is unchanged).
        spectator_sees_method: a researcher watching a trial live (``app.watch.spectate``) sees the
            trial's method name; default False: the live view shows the blind mode label only.
        breaks: a break screen ("take a rest; continue when ready") after the questionnaires
            of each device block but the last, before the next block's first trial; the
            participant ends it (default True; :meth:`shortened` turns it off).
        guided_phases: the tutorial and the practice run live in the 3-D scene
            (:mod:`app.study.phases`: the tutorial's steps judged by the server, one practice
            trial per mode and device with outcome feedback) and end only when done; off: each
            is a page with a "finished" button (default True; :meth:`shortened` turns it off).
        deadzone: radial deadzone of the trial's device, fraction of full deflection, in
            :data:`DEADZONE_RANGE`; sensitivity: gain after the deadzone, in
            :data:`SENSITIVITY_RANGE`; deadman: the gamepad moves the arm only while LB is held
            (enforced by the server). The trial page gets them and shows them read-only.
        contact_name, contact_email: the researcher to ask about the study, shown with the
            consent ("" = not given; at most :data:`MAX_CONTACT_CHARS` characters each).
    """

    seed: int = 0
    methods: tuple[Method, ...] = tuple(Method)
    devices: tuple[Device, ...] = tuple(Device)
    scenario_ids: tuple[str, ...] = ("S1", "S2", "S3")
    tasks_per_scenario: int = TASKS_PER_SCENARIO
    tutorial_s: float = TUTORIAL_S
    practice_s: float = PRACTICE_S
    trial_timeout_s: float = TRIAL_TIMEOUT_S
    consent: Consent = CONSENT
    tlx: TLXMode = TLXMode.OFF
    spectator_sees_method: bool = False
    breaks: bool = True
    guided_phases: bool = True
    deadzone: float = DEADZONE
    sensitivity: float = SENSITIVITY
    deadman: bool = False
    contact_name: str = ""
    contact_email: str = ""

    def __post_init__(self) -> None:
        self._check_input_and_contact()
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise IAGFError(f"StudyConfig.seed must be a non-negative integer, got {self.seed!r}")
        for name, enum in (("methods", Method), ("devices", Device)):
            try:
                object.__setattr__(self, name, tuple(enum(v) for v in getattr(self, name)))
            except ValueError:
                raise IAGFError(
                    f"StudyConfig.{name}: {getattr(self, name)!r} has an unknown value; "
                    f"valid: {[e.value for e in enum]}"
                ) from None
        for name in ("methods", "devices", "scenario_ids"):
            vals = getattr(self, name)
            if not vals or len(set(vals)) != len(vals):
                raise IAGFError(f"StudyConfig.{name} must be non-empty and distinct, got {vals!r}")
        for sid in self.scenario_ids:
            if sid not in SCENARIO_BY_ID:
                raise IAGFError(
                    f"StudyConfig.scenario_ids: unknown scenario {sid!r}; valid: {tuple(SCENARIO_BY_ID)}"
                )
        smallest = min(len(SCENARIO_BY_ID[s].tasks) for s in self.scenario_ids)
        if not 1 <= self.tasks_per_scenario <= smallest:
            raise IAGFError(
                f"StudyConfig.tasks_per_scenario must lie in [1, {smallest}], got {self.tasks_per_scenario!r}"
            )
        for name in ("tutorial_s", "practice_s", "trial_timeout_s"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not v >= 0 or v == float("inf"):
                raise IAGFError(f"StudyConfig.{name} must be a finite number >= 0, got {v!r}")
        if self.trial_timeout_s <= 0:
            raise IAGFError(f"StudyConfig.trial_timeout_s must be > 0, got {self.trial_timeout_s!r}")
        if not isinstance(self.guided_phases, bool):
            raise IAGFError(f"StudyConfig.guided_phases must be true or false, got {self.guided_phases!r}")
        if not isinstance(self.breaks, bool):
            raise IAGFError(f"StudyConfig.breaks must be true or false, got {self.breaks!r}")
        if not isinstance(self.spectator_sees_method, bool):
            raise IAGFError("StudyConfig.spectator_sees_method must be true or false, "
                            f"got {self.spectator_sees_method!r}")
        try:
            object.__setattr__(self, "tlx", TLXMode(self.tlx))
        except ValueError:
            raise IAGFError(f"StudyConfig.tlx: {self.tlx!r} is not one of "
                            f"{[m.value for m in TLXMode]}") from None

    def _check_input_and_contact(self) -> None:
        for name, (lo, hi) in (("deadzone", DEADZONE_RANGE), ("sensitivity", SENSITIVITY_RANGE)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
                raise IAGFError(f"StudyConfig.{name} must be a number in [{lo}, {hi}], got {v!r}")
            object.__setattr__(self, name, float(v))
        if not isinstance(self.deadman, bool):
            raise IAGFError(f"StudyConfig.deadman must be true or false, got {self.deadman!r}")
        for name in ("contact_name", "contact_email"):
            v = getattr(self, name)
            if not isinstance(v, str) or len(v) > MAX_CONTACT_CHARS or any(c in v for c in "\r\n<>"):
                raise IAGFError(f"StudyConfig.{name} must be one line of at most {MAX_CONTACT_CHARS} "
                                f"characters without < or >, got {str(v)[:60]!r}")
        e = self.contact_email
        if e and (e.count("@") != 1 or " " in e or not all(e.split("@"))):
            raise IAGFError(f"StudyConfig.contact_email must be an e-mail address (name@host), got {e!r}")

    @property
    def instruments(self) -> tuple[str, ...]:
        """The questionnaires given for every method after each device block, in order."""
        return ("CAS", "SUS") + (("TLX",) if self.tlx is not TLXMode.OFF else ())

    @property
    def scenarios(self) -> tuple[Scenario, ...]:
        return tuple(SCENARIO_BY_ID[s] for s in self.scenario_ids)

    @property
    def n_trials(self) -> int:
        """Trials per participant (paper: 2 × 3 × 3 × 2 = 36)."""
        return self.tasks_per_scenario * len(self.scenario_ids) * len(self.methods) * len(self.devices)

    @property
    def phases(self) -> tuple[Phase, ...]:
        return (
            Phase(PhaseKind.TUTORIAL, self.tutorial_s,
                  "How the robot, the desk and the items look; how to steer and grasp with each device."),
            Phase(PhaseKind.PRACTICE, self.practice_s,
                  "Free practice with both devices; nothing is recorded for analysis."),
        )

    @classmethod
    def shortened(cls, *, seed: int = 0, trial_timeout_s: float = 5.0, **overrides) -> StudyConfig:
        """A short protocol for tests: 1 task per scenario, no phase durations, no break
        screens, 5 s timeout.

        Still 3 methods × 2 devices × 3 scenarios (18 trials) unless overridden, so every
        analysis cell exists.
        """
        opts = dict(seed=seed, tasks_per_scenario=1, tutorial_s=0.0, practice_s=0.0,
                    trial_timeout_s=trial_timeout_s, breaks=False, guided_phases=False)
        opts.update(overrides)
        return cls(**opts)

    def to_json(self) -> str:
        d = asdict(self)
        d["methods"] = [m.value for m in self.methods]
        d["devices"] = [x.value for x in self.devices]
        d["tlx"] = self.tlx.value
        return json.dumps(d, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> StudyConfig:
        d = json.loads(text)
        d["consent"] = Consent(**d["consent"])
        for k in ("methods", "devices", "scenario_ids"):
            d[k] = tuple(d[k])
        return cls(**d)


__all__ = [
    "CONSENT", "Consent", "Device", "GOALS", "Method", "Phase", "PhaseKind", "SCENARIOS",
    "SCENARIO_BY_ID", "Scenario", "StudyConfig", "TLXMode", "Task",
]
