"""Durable study storage (SQLAlchemy 2 Core): SQLite file by default, any SQLAlchemy URL.

Tables: ``studies``, ``participants``, ``trials`` (the schedule, one row per planned trial with
its status and summary metrics), ``answers`` (one row per questionnaire item) and ``events``.

Durability: every state change is its own transaction (``engine.begin()``), so a trial's end
(status, metrics, MCAP path) and a questionnaire form are each committed atomically; a crash
loses at most the trial in progress. SQLite runs in WAL mode with ``synchronous=FULL`` and
foreign keys on. A trial left ``running`` by a crash is re-run on resume: the next trial is
the first that is ``pending`` or ``running``.

Privacy: a participant is a pseudonymous code (``P-XXXXXX``) and the SHA-256 hash of their
access token (``secrets.token_urlsafe(32)``, returned once at creation). No table has a field
for a name, an e-mail address or any other personal data.
"""

from __future__ import annotations

import enum
import hashlib
import math
import secrets
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from types import MappingProxyType

import sqlalchemy as sa
from sqlalchemy.engine import Engine

from iagf.errors import IAGFError
from iagf.events import TrialOutcome
from iagf.metrics import METRIC_NAMES, TrialMetrics
from participants.questionnaires import Response
from participants.recording import INPUT_KEYS, NETWORK_KEYS, SAMPLE_DEVICES, driving_device
from participants.schedule import make_schedule
from participants.study import Device, Method, PhaseKind, StudyConfig, Task


class NotFound(IAGFError):
    """No such study, participant or trial."""


class Conflict(IAGFError):
    """The request does not fit the current state (already done, out of order)."""


#: A trial's network quality (``participants.recording.NETWORK_KEYS``), stored in nullable
#: ``net_<key>`` columns of ``trials`` (Float; None where not measured or for trials ended before
#: these columns existed). A database made before them gets them on open (:func:`_add_columns`).
NETWORK_COLUMNS = tuple(f"net_{k}" for k in NETWORK_KEYS)
#: A trial's input devices (``participants.recording.INPUT_KEYS``): ``input_device`` the device
#: that drove most of its decision steps (None: no live input), ``input_samples_<device>`` the
#: steps each device drove (``_none``: no live input), ``input_wrong_device`` the readings
#: refused as from another device than its block's. Nullable (None for trials ended before
#: these columns existed); an older database gets them on open (:func:`_add_columns`).
INPUT_COUNT_COLUMNS = tuple(f"input_samples_{d}" for d in SAMPLE_DEVICES) + ("input_wrong_device",)
INPUT_COLUMNS = ("input_device",) + INPUT_COUNT_COLUMNS
#: Participant columns added after the first schema (added on open to an older database).
PARTICIPANT_ADDED_COLUMNS = ("declined_at",)


class TrialStatus(enum.StrEnum):
    """A scheduled trial's state in the store: ``pending`` → ``running`` → one of the ended
    states (:data:`ENDED_STATUSES`). A trial left ``running`` by a crash is re-run; an ended
    trial never changes again. Stored as its string value (the ``trial_status`` constraint)."""

    PENDING = "pending"
    RUNNING = "running"
    COMPLETED = "completed"  # the final goal was grasped (TrialOutcome.SUCCESS)
    TIMEOUT = "timeout"
    WRONG_ITEM = "wrong_item"  # the participant grasped another item than the final goal

    @property
    def ended(self) -> bool:
        """Whether the trial is over (its metrics and recording are committed)."""
        return self in ENDED_STATUSES


#: The states of a trial that is over, in the order error messages list them.
ENDED_STATUSES = (TrialStatus.COMPLETED, TrialStatus.TIMEOUT, TrialStatus.WRONG_ITEM)
#: A trial's outcome (:class:`iagf.events.TrialOutcome`) → its status in the store.
STATUS_OF_OUTCOME: Mapping[TrialOutcome, TrialStatus] = MappingProxyType({
    TrialOutcome.SUCCESS: TrialStatus.COMPLETED, TrialOutcome.TIMEOUT: TrialStatus.TIMEOUT,
    TrialOutcome.WRONG_ITEM: TrialStatus.WRONG_ITEM})


def ended_status(status: object) -> TrialStatus:
    """``status`` (a :class:`TrialStatus` or its string) as an ended status; :class:`IAGFError`
    listing the ended statuses otherwise."""
    if isinstance(status, str) and status in ENDED_STATUSES:
        return TrialStatus(status)
    raise IAGFError(f"status must be one of {tuple(s.value for s in ENDED_STATUSES)}, got {status!r}")


metadata = sa.MetaData()

studies = sa.Table(
    "studies", metadata,
    sa.Column("id", sa.String(32), primary_key=True),
    sa.Column("title", sa.String(200), nullable=False),
    sa.Column("seed", sa.Integer, nullable=False),
    sa.Column("config", sa.Text, nullable=False),  # StudyConfig.to_json()
    sa.Column("consent_version", sa.String(64), nullable=False),
    sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
)

participants = sa.Table(
    "participants", metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("study_id", sa.String(32), sa.ForeignKey("studies.id"), nullable=False),
    sa.Column("ordinal", sa.Integer, nullable=False),  # enrolment order → schedule row
    sa.Column("code", sa.String(16), nullable=False, unique=True),
    sa.Column("token_sha256", sa.String(64), nullable=False, unique=True),
    sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
    sa.Column("consent_version", sa.String(64)),
    sa.Column("consented_at", sa.DateTime(timezone=True)),
    sa.Column("tutorial_done_at", sa.DateTime(timezone=True)),
    sa.Column("practice_done_at", sa.DateTime(timezone=True)),
    sa.Column("declined_at", sa.DateTime(timezone=True)),  # consent declined: participation over
    sa.UniqueConstraint("study_id", "ordinal"),
)

trials = sa.Table(
    "trials", metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("participant_id", sa.Integer, sa.ForeignKey("participants.id"), nullable=False),
    sa.Column("idx", sa.Integer, nullable=False),
    sa.Column("device", sa.String(16), nullable=False),
    sa.Column("method", sa.String(16), nullable=False),
    sa.Column("scenario", sa.String(8), nullable=False),
    sa.Column("task", sa.String(16), nullable=False),  # Task.id, e.g. "A>B>A"
    sa.Column("device_block", sa.Integer, nullable=False),
    sa.Column("mode_label", sa.String(16), nullable=False),
    sa.Column("seed", sa.BigInteger, nullable=False),
    sa.Column("timeout_s", sa.Float, nullable=False),
    sa.Column("status", sa.String(16), nullable=False, default=TrialStatus.PENDING.value),
    sa.Column("attempts", sa.Integer, nullable=False, default=0),
    sa.Column("started_at", sa.DateTime(timezone=True)),
    sa.Column("ended_at", sa.DateTime(timezone=True)),
    sa.Column("duration_s", sa.Float),
    *(sa.Column(name, sa.Float) for name in METRIC_NAMES),
    sa.Column("mcap_path", sa.String(1000)),
    *(sa.Column(name, sa.Float) for name in NETWORK_COLUMNS),
    sa.Column("input_device", sa.String(16)),
    *(sa.Column(name, sa.Integer) for name in INPUT_COUNT_COLUMNS),
    sa.UniqueConstraint("participant_id", "idx"),
    sa.CheckConstraint(f"status IN {tuple(s.value for s in TrialStatus)!r}", name="trial_status"),
)

answers = sa.Table(
    "answers", metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("participant_id", sa.Integer, sa.ForeignKey("participants.id"), nullable=False),
    sa.Column("device", sa.String(16), nullable=False),
    sa.Column("method", sa.String(16), nullable=False),
    sa.Column("instrument", sa.String(8), nullable=False),
    sa.Column("item", sa.String(8), nullable=False),
    sa.Column("value", sa.Float, nullable=False),
    sa.Column("touched", sa.Boolean, nullable=False),
    sa.Column("submitted_at", sa.DateTime(timezone=True), nullable=False),
    sa.UniqueConstraint("participant_id", "device", "method", "instrument", "item"),
)

events = sa.Table(
    "events", metadata,
    sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
    sa.Column("participant_id", sa.Integer, sa.ForeignKey("participants.id")),
    sa.Column("trial_idx", sa.Integer),
    sa.Column("at", sa.DateTime(timezone=True), nullable=False),
    sa.Column("kind", sa.String(64), nullable=False),
    sa.Column("data", sa.JSON),
)


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def _now() -> datetime:
    return datetime.now(UTC)


def _url(url_or_path: str | Path) -> str:
    s = str(url_or_path)
    return s if "://" in s else f"sqlite:///{Path(s).resolve()}"


@dataclass(frozen=True)
class ParticipantRow:
    id: int
    study_id: str
    ordinal: int
    code: str
    consent_version: str | None
    tutorial_done: bool
    practice_done: bool
    declined: bool = False  # the participant declined consent: no further steps


@dataclass(frozen=True)
class TrialRow:
    participant_id: int
    index: int
    device: Device
    method: Method
    scenario: str
    task: Task
    device_block: int
    mode_label: str
    seed: int
    timeout_s: float
    status: TrialStatus
    attempts: int
    duration_s: float | None
    metrics: TrialMetrics | None
    mcap_path: str | None
    network: dict | None = None  # NETWORK_KEYS → number or None; None: nothing recorded
    #: input devices: {"device": the one that drove most steps or None, "samples_<device>": n,
    #: "wrong_device": n}; None: nothing recorded
    input: dict | None = None


def _participant(r) -> ParticipantRow:
    return ParticipantRow(r.id, r.study_id, r.ordinal, r.code, r.consent_version,
                          r.tutorial_done_at is not None, r.practice_done_at is not None,
                          r.declined_at is not None)


def _nan_if_none(v):
    return math.nan if v is None else float(v)


def _trial(r) -> TrialRow:
    metrics = None
    status = TrialStatus(r.status)
    if status.ended:
        metrics = TrialMetrics(**{n: _nan_if_none(getattr(r, n)) for n in METRIC_NAMES})
    net = {k: getattr(r, c) for k, c in zip(NETWORK_KEYS, NETWORK_COLUMNS)}
    inp = None
    if r.input_wrong_device is not None:
        inp = {"device": r.input_device, "wrong_device": r.input_wrong_device,
               **{f"samples_{d}": getattr(r, f"input_samples_{d}") for d in SAMPLE_DEVICES}}
    return TrialRow(r.participant_id, r.idx, Device(r.device), Method(r.method), r.scenario,
                    Task.parse(r.task), r.device_block, r.mode_label, r.seed, r.timeout_s,
                    status, r.attempts, r.duration_s, metrics, r.mcap_path,
                    net if any(v is not None for v in net.values()) else None, inp)


class StudyStore:
    """The study database. ``StudyStore("study.sqlite")`` or ``StudyStore("postgresql+psycopg://…")``."""

    def __init__(self, url_or_path: str | Path) -> None:
        self.url = _url(url_or_path)
        self.engine: Engine = sa.create_engine(self.url)
        if self.engine.dialect.name == "sqlite":
            sa.event.listen(self.engine, "connect", _sqlite_pragmas)
        metadata.create_all(self.engine)
        _add_columns(self.engine, trials, NETWORK_COLUMNS + INPUT_COLUMNS)
        _add_columns(self.engine, participants, PARTICIPANT_ADDED_COLUMNS)

    def close(self) -> None:
        self.engine.dispose()

    # --- studies ---------------------------------------------------------------------------
    def create_study(self, config: StudyConfig, *, title: str = "IAGF-SA user study",
                     study_id: str | None = None) -> str:
        sid = study_id or uuid.uuid4().hex
        with self.engine.begin() as c:
            c.execute(studies.insert().values(
                id=sid, title=title, seed=config.seed, config=config.to_json(),
                consent_version=config.consent.version, created_at=_now()))
        return sid

    def study_ids(self) -> list[str]:
        with self.engine.connect() as c:
            return [r.id for r in c.execute(sa.select(studies.c.id).order_by(studies.c.created_at))]

    def study_config(self, study_id: str) -> StudyConfig:
        with self.engine.connect() as c:
            r = c.execute(sa.select(studies.c.config).where(studies.c.id == study_id)).first()
        if r is None:
            raise NotFound(f"no study with id {study_id!r}")
        return StudyConfig.from_json(r.config)

    # --- participants ----------------------------------------------------------------------
    def create_participant(self, study_id: str) -> tuple[ParticipantRow, str]:
        """Enrol the next participant: code, hashed token and the whole schedule, atomically.

        Returns the row and the plain token (shown once; only its hash is stored).
        """
        config = self.study_config(study_id)
        for _ in range(5):  # retry on a concurrent enrolment taking the same ordinal
            token = secrets.token_urlsafe(32)
            code = "P-" + secrets.token_hex(3).upper()
            try:
                with self.engine.begin() as c:
                    ordinal = c.execute(sa.select(sa.func.count()).select_from(participants)
                                        .where(participants.c.study_id == study_id)).scalar_one()
                    pid = c.execute(participants.insert().values(
                        study_id=study_id, ordinal=ordinal, code=code,
                        token_sha256=hash_token(token), created_at=_now())).inserted_primary_key[0]
                    sched = make_schedule(config, ordinal)
                    c.execute(trials.insert(), [dict(
                        participant_id=pid, idx=t.index, device=t.device.value,
                        method=t.method.value, scenario=t.scenario, task=t.task.id,
                        device_block=t.device_block, mode_label=t.mode_label, seed=t.seed,
                        timeout_s=t.timeout_s, status=TrialStatus.PENDING.value, attempts=0,
                    ) for t in sched.trials])
                    c.execute(events.insert().values(participant_id=pid, at=_now(), kind="enrolled",
                                                     data={"ordinal": ordinal}))
                return self.participant(pid), token
            except sa.exc.IntegrityError:
                continue
        raise Conflict("could not enrol a participant (concurrent enrolments); try again")

    def participant(self, participant_id: int) -> ParticipantRow:
        with self.engine.connect() as c:
            r = c.execute(sa.select(participants).where(participants.c.id == participant_id)).first()
        if r is None:
            raise NotFound(f"no participant with id {participant_id!r}")
        return _participant(r)

    def participant_by_token(self, token: str) -> ParticipantRow | None:
        if not isinstance(token, str) or not token:
            return None
        with self.engine.connect() as c:
            r = c.execute(sa.select(participants)
                          .where(participants.c.token_sha256 == hash_token(token))).first()
        return None if r is None else _participant(r)

    def participants(self, study_id: str) -> list[ParticipantRow]:
        with self.engine.connect() as c:
            rows = c.execute(sa.select(participants).where(participants.c.study_id == study_id)
                             .order_by(participants.c.ordinal))
            return [_participant(r) for r in rows]

    def record_consent(self, participant_id: int, version: str) -> None:
        with self.engine.begin() as c:
            n = c.execute(participants.update()
                          .where(participants.c.id == participant_id, participants.c.consented_at.is_(None),
                                 participants.c.declined_at.is_(None))
                          .values(consent_version=version, consented_at=_now())).rowcount
            if n != 1:
                raise Conflict("consent was already given or declined")
            c.execute(events.insert().values(participant_id=participant_id, at=_now(), kind="consent",
                                             data={"version": version}))

    def record_decline(self, participant_id: int, version: str) -> None:
        """The participant declined consent (version ``version``): their participation ends
        here; the decline and its time are stored, nothing else about them is asked or kept."""
        with self.engine.begin() as c:
            n = c.execute(participants.update()
                          .where(participants.c.id == participant_id,
                                 participants.c.consented_at.is_(None),
                                 participants.c.declined_at.is_(None))
                          .values(declined_at=_now())).rowcount
            if n != 1:
                raise Conflict("consent was already given or declined")
            c.execute(events.insert().values(participant_id=participant_id, at=_now(),
                                             kind="consent_declined", data={"version": version}))

    def rotate_token(self, participant_id: int) -> str:
        """A new access token for the participant (returned once; only its hash is stored):
        the old token stops working at once. Recorded as a ``token_rotated`` event."""
        token = secrets.token_urlsafe(32)
        with self.engine.begin() as c:
            n = c.execute(participants.update().where(participants.c.id == participant_id)
                          .values(token_sha256=hash_token(token))).rowcount
            if n != 1:
                raise NotFound(f"no participant with id {participant_id!r}")
            c.execute(events.insert().values(participant_id=participant_id, at=_now(),
                                             kind="token_rotated"))
        return token

    def mark_phase_done(self, participant_id: int, phase: PhaseKind) -> None:
        col = {PhaseKind.TUTORIAL: "tutorial_done_at", PhaseKind.PRACTICE: "practice_done_at"}[PhaseKind(phase)]
        with self.engine.begin() as c:
            c.execute(participants.update().where(participants.c.id == participant_id)
                      .values({col: _now()}))
            c.execute(events.insert().values(participant_id=participant_id, at=_now(),
                                             kind=f"{PhaseKind(phase).value}_done"))

    # --- trials ----------------------------------------------------------------------------
    def trials(self, participant_id: int) -> list[TrialRow]:
        with self.engine.connect() as c:
            rows = c.execute(sa.select(trials).where(trials.c.participant_id == participant_id)
                             .order_by(trials.c.idx))
            return [_trial(r) for r in rows]

    def trial(self, participant_id: int, index: int) -> TrialRow:
        with self.engine.connect() as c:
            r = c.execute(sa.select(trials).where(trials.c.participant_id == participant_id,
                                                  trials.c.idx == index)).first()
        if r is None:
            raise NotFound(f"participant {participant_id} has no trial {index!r}")
        return _trial(r)

    def next_pending_trial(self, participant_id: int) -> TrialRow | None:
        """First trial not yet ended (a ``running`` one was interrupted and is re-run)."""
        with self.engine.connect() as c:
            r = c.execute(sa.select(trials)
                          .where(trials.c.participant_id == participant_id,
                                 trials.c.status.in_((TrialStatus.PENDING.value, TrialStatus.RUNNING.value)))
                          .order_by(trials.c.idx).limit(1)).first()
        return None if r is None else _trial(r)

    def start_trial(self, participant_id: int, index: int) -> TrialRow:
        nxt = self.next_pending_trial(participant_id)
        if nxt is None or nxt.index != index:
            raise Conflict(f"trial {index} is not the next trial "
                           f"(next: {None if nxt is None else nxt.index})")
        with self.engine.begin() as c:
            if nxt.status is TrialStatus.RUNNING:
                c.execute(events.insert().values(participant_id=participant_id, trial_idx=index,
                                                 at=_now(), kind="trial_interrupted"))
            c.execute(trials.update().where(trials.c.participant_id == participant_id, trials.c.idx == index)
                      .values(status=TrialStatus.RUNNING.value, attempts=trials.c.attempts + 1, started_at=_now()))
            c.execute(events.insert().values(participant_id=participant_id, trial_idx=index,
                                             at=_now(), kind="trial_started"))
        return self.trial(participant_id, index)

    def finish_trial(self, participant_id: int, index: int, *, status: TrialStatus | str, metrics: TrialMetrics,
                     duration_s: float, mcap_path: str | None = None,
                     network: dict | None = None, input: dict | None = None) -> TrialRow:
        """Commit a trial's end (status, summary metrics, MCAP path and, when given, its network
        summary: :data:`NETWORK_KEYS` → finite number or None, and its input summary:
        ``participants.recording.INPUT_KEYS`` → counts) in one transaction."""
        status = ended_status(status)
        if not isinstance(metrics, TrialMetrics):
            raise IAGFError(f"metrics must be a TrialMetrics, got {type(metrics).__name__}")
        if isinstance(duration_s, bool) or not isinstance(duration_s, (int, float)) \
                or not math.isfinite(duration_s) or duration_s < 0:
            raise IAGFError(f"duration_s must be a finite number >= 0 [s], got {duration_s!r}")
        values = {n: (None if math.isnan(v) else v) for n, v in metrics.as_dict().items()}
        if network is not None:
            unknown = set(network) - set(NETWORK_KEYS)
            if unknown:
                raise IAGFError(f"network has unknown key(s) {sorted(unknown)}; known: {list(NETWORK_KEYS)}")
            for k, v in network.items():
                if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                                      or not math.isfinite(v)):
                    raise IAGFError(f"network {k} must be a finite number or None, got {v!r}")
            values.update({f"net_{k}": (None if v is None else float(v)) for k, v in network.items()})
        if input is not None:
            if set(input) != set(INPUT_KEYS):
                raise IAGFError(f"input must have exactly the keys {list(INPUT_KEYS)}, got {sorted(input)}")
            for k in INPUT_KEYS[1:]:
                v = input[k]
                if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                    raise IAGFError(f"input {k} must be a count >= 0, got {v!r}")
            values.update({f"input_{k}": input[k] for k in INPUT_KEYS[1:]})
            values["input_device"] = driving_device(input)
        with self.engine.begin() as c:
            n = c.execute(trials.update()
                          .where(trials.c.participant_id == participant_id, trials.c.idx == index,
                                 trials.c.status == TrialStatus.RUNNING.value)
                          .values(status=status.value, ended_at=_now(), duration_s=float(duration_s),
                                  mcap_path=mcap_path, **values)).rowcount
            if n != 1:
                raise Conflict(f"trial {index} is not running")
            c.execute(events.insert().values(participant_id=participant_id, trial_idx=index,
                                             at=_now(), kind=f"trial_{status.value}"))
        return self.trial(participant_id, index)

    # --- questionnaires --------------------------------------------------------------------
    def submit_answers(self, participant_id: int, *, device: Device, method: Method,
                       response: Response) -> None:
        now = _now()
        touched = dict(response.touched)
        rows = [dict(participant_id=participant_id, device=Device(device).value,
                     method=Method(method).value, instrument=response.instrument.value, item=k,
                     value=v, touched=touched[k], submitted_at=now) for k, v in response.answers]
        try:
            with self.engine.begin() as c:
                c.execute(answers.insert(), rows)
                c.execute(events.insert().values(
                    participant_id=participant_id, at=now, kind="questionnaire",
                    data={"device": rows[0]["device"], "method": rows[0]["method"],
                          "instrument": response.instrument.value}))
        except sa.exc.IntegrityError:
            raise Conflict(f"{response.instrument.value} for {Device(device).value}/"
                           f"{Method(method).value} was already submitted") from None

    def answered(self, participant_id: int) -> set[tuple[str, str, str]]:
        """Submitted forms as {(device, method, instrument)}."""
        with self.engine.connect() as c:
            rows = c.execute(sa.select(answers.c.device, answers.c.method, answers.c.instrument)
                             .where(answers.c.participant_id == participant_id).distinct())
            return {(r.device, r.method, r.instrument) for r in rows}

    def answers(self, participant_id: int) -> list[dict]:
        with self.engine.connect() as c:
            rows = c.execute(sa.select(answers).where(answers.c.participant_id == participant_id)
                             .order_by(answers.c.id))
            return [dict(r._mapping) for r in rows]

    # --- events and export -----------------------------------------------------------------
    def add_event(self, kind: str, *, participant_id: int | None = None,
                  trial_idx: int | None = None, data: dict | None = None) -> None:
        with self.engine.begin() as c:
            c.execute(events.insert().values(participant_id=participant_id, trial_idx=trial_idx,
                                             at=_now(), kind=kind, data=data))

    def events_of(self, participant_id: int, kind: str) -> list[dict]:
        """The participant's events of ``kind``, oldest first: ``{"at", "trial_idx", "data"}``."""
        with self.engine.connect() as c:
            rows = c.execute(sa.select(events.c.at, events.c.trial_idx, events.c.data)
                             .where(events.c.participant_id == participant_id, events.c.kind == kind)
                             .order_by(events.c.id)).all()
        return [{"at": r.at, "trial_idx": r.trial_idx, "data": r.data} for r in rows]

    def frames(self, study_id: str) -> dict:
        """Every table of one study as pandas DataFrames (token hashes excluded)."""
        import pandas as pd

        with self.engine.connect() as c:
            pids = sa.select(participants.c.id).where(participants.c.study_id == study_id)
            out = {
                "studies": pd.read_sql(sa.select(studies).where(studies.c.id == study_id), c),
                "participants": pd.read_sql(
                    sa.select(*[col for col in participants.c if col.name != "token_sha256"])
                    .where(participants.c.study_id == study_id).order_by(participants.c.ordinal), c),
                "trials": pd.read_sql(sa.select(trials).where(trials.c.participant_id.in_(pids))
                                      .order_by(trials.c.participant_id, trials.c.idx), c),
                "answers": pd.read_sql(sa.select(answers).where(answers.c.participant_id.in_(pids))
                                       .order_by(answers.c.id), c),
                "events": pd.read_sql(sa.select(events).where(events.c.participant_id.in_(pids))
                                      .order_by(events.c.id), c),
            }
        return out


def _add_columns(engine: Engine, table: sa.Table, names: tuple[str, ...]) -> None:
    """Add the nullable columns ``names`` of ``table`` that an older database lacks (``ALTER
    TABLE … ADD COLUMN``, SQLite and PostgreSQL alike; existing rows read None)."""
    have = {c["name"] for c in sa.inspect(engine).get_columns(table.name)}
    missing = [table.c[n] for n in names if n not in have]
    if not missing:
        return
    with engine.begin() as c:
        for col in missing:
            kind = col.type.compile(dialect=engine.dialect)
            c.execute(sa.text(f'ALTER TABLE {table.name} ADD COLUMN {col.name} {kind}'))


def _sqlite_pragmas(dbapi_conn, _record) -> None:
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA synchronous=FULL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA busy_timeout=5000")
    cur.close()
