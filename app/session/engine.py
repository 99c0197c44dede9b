"""What a session drives, and what it shows: the engine protocol and the published snapshot.

A session's loop thread only needs three things of its simulation (``Engine``): take the human
command (``command(v_h, grasp)``, v_h [m/s] in the desk plane, or in space in the 3-D mode),
advance one physics step (``tick()``) and describe itself (``observe()`` -> :class:`Snapshot`).
The one implementation is :class:`app.session.trial_engine.TrialEngine`, a thin adapter over
``iagf.trial.Trial``, the pipeline the demos, the evaluation and the study drive too — the app
contains no physics or decision code.

A :class:`Snapshot` is immutable: the loop thread makes one at the publish rate and the
publisher thread renders it, so neither thread ever sees the other's half-written state. It is
a projection of the trial's state (:class:`iagf.trial.TrialState`, by
:func:`iagf.records.project`) plus what the session adds (bodies, lease, overlay, outcome).

What a participant's page may receive is a whitelist projection of a snapshot,
:class:`ParticipantState` (:func:`participant_state`): it declares only the fields a
participant may see, so a field added to :class:`Snapshot` (or to a subclass) never reaches the
page unless it is added there too — the blinding of study mode cannot leak the method.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from app.session.input import LeasedCommand
from iagf.errors import IAGFError
from iagf.field import FieldMode, FieldSample
from iagf.methods import Method
from iagf.outcome import Outcome
from iagf.records import project

#: The three fields the overlay can show, in drawing order.
FIELD_KEYS = ("IntGF", "SinGF", "fused")


@dataclass(frozen=True, eq=False)
class Snapshot:
    """One published state of a session (world frame: base at the origin, +x away from it).

    Attributes:
        t: simulated time [s].
        body_names: MuJoCo bodies to render (URDF link names, items); body_pos (n, 3) [m] and
            body_quat (n, 4) (w, x, y, z) their world poses.
        x, x_dot: end-effector position [m] and velocity [m/s] in the desk plane (3-D mode: in
            world axes, (3,)); z its height [m].
        v_h: the human command velocity [m/s] the loop executed (0 when the lease lapsed).
        goals: goal names ("A", "B", "C"); goal_pos (G, 2) their positions [m].
        posterior: P(g) per goal; g_star: index of the most probable goal (None: no inference
            yet); C: confidence; beta: arbitration β; m: manipulability m(q).
        fields: IntGF, SinGF (None while inactive) and the fused field the controller used.
        f_c: the guidance force [N] (zero in NA and SA).
        grasp: whether the grasp command is on; events: recent trial events (strings).
        standing: the fields' shapes where ``fields`` has none because the human gives no
            direction (:mod:`iagf.field_shape`); None: nothing beyond ``fields``. The overlay
            draws :attr:`overlay_fields`.
        outcome: what the free-play round came to (:mod:`iagf.outcome`), None while it runs;
            reset_in: simulated seconds until the scene resets by itself (None: it does not).
        dims: the session's mode — 2 (the paper's planar protocol) or 3 (the 3-D field mode):
            the engine's ``dims`` attribute, 2 for an engine that has none. The input
            websocket's state message carries it, so the page sends u_z in 3-D only.

    Invariants (:meth:`__post_init__`): t, z, C, beta, m are floats; v_h, posterior, f_c float
    arrays (a float array given stays the same object); dims is 2 or 3.
    """

    t: float
    method: str
    body_names: tuple[str, ...]
    body_pos: NDArray[np.float64]
    body_quat: NDArray[np.float64]
    x: NDArray[np.float64]
    x_dot: NDArray[np.float64]
    z: float
    v_h: NDArray[np.float64]
    goals: tuple[str, ...]
    goal_pos: NDArray[np.float64]
    posterior: NDArray[np.float64]
    g_star: int | None
    C: float
    beta: float
    m: float
    fields: dict[str, FieldSample | None]
    f_c: NDArray[np.float64]
    grasp: bool
    lease: LeasedCommand
    events: tuple[str, ...] = field(default=())
    standing: dict[str, FieldSample | None] | None = None
    outcome: Outcome | None = None
    reset_in: float | None = None
    dims: int = 2

    def __post_init__(self) -> None:
        if self.dims not in (2, 3) or isinstance(self.dims, bool):
            raise ValueError(f"Snapshot.dims must be 2 or 3, got {self.dims!r}")
        for name in _FLOATS:
            object.__setattr__(self, name, float(getattr(self, name)))
        for name in _FLOAT_ARRAYS:
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))

    @property
    def overlay_fields(self) -> dict[str, FieldSample | None]:
        """Per key of :data:`FIELD_KEYS`, the field to draw: the one acting along v_h, else its
        standing shape (no human direction), else None."""
        if self.standing is None:
            return self.fields
        return {k: self.fields.get(k) or self.standing.get(k) for k in FIELD_KEYS}

    @property
    def resistance(self) -> float:
        """Rumble strength in [0, 1] encoding the field's resistance to the current input.

        The guidance force is only applied where the method applies the field
        (:attr:`iagf.methods.Method.applies_field`), so only there is there anything to feel.
        A damping (passive) field resists motion with K_d·d_h; d_h ∈ [d1 − d2, d1 + d2] ⊂
        [0, 2·d1], so d_h / (2·d1) is the share of the strongest damping the field can give.
        A stiffness (active) field pulls along — no resistance. No input: nothing to resist.
        """
        fused = self.fields.get("fused")
        if fused is None or not self.lease.live or not _applies_field(self.method):
            return 0.0
        v = self.v_h
        speed = float(np.hypot(v[0], v[1])) if len(v) == 2 else float(np.linalg.norm(v))
        if speed < 1e-9 or fused.mode is not FieldMode.PASSIVE:
            return 0.0
        return float(np.clip(fused.d_h / (2.0 * fused.d1), 0.0, 1.0))

    def to_json(self) -> dict[str, Any]:
        """JSON-able view for the API (no body poses)."""
        return {
            "t": self.t,
            "method": self.method,
            "x": self.x.tolist(),
            "x_dot": self.x_dot.tolist(),
            "z": self.z,
            "v_h": self.v_h.tolist(),
            "goals": list(self.goals),
            "posterior": self.posterior.tolist(),
            "g_star": self.g_star,
            "C": self.C,
            "beta": self.beta,
            "m": self.m,
            "f_c": self.f_c.tolist(),
            "grasp": self.grasp,
            "fields": {k: (None if v is None else v.as_dict()) for k, v in self.fields.items()},
            "events": list(self.events),
            "outcome": None if self.outcome is None else self.outcome.as_dict(),
        }

    def input_feedback(self, *, t_echo: float) -> dict[str, Any]:
        """The message for the tab's input websocket: applied seq, echoed timestamp, lease,
        and ``dims`` (the page sends [u_x, u_y, u_z] when it is 3, [u_x, u_y] otherwise)."""
        return {
            "type": "state",
            "seq": self.lease.seq,
            "t": t_echo,
            "live": self.lease.live,
            "reason": self.lease.reason,
            "x": [round(float(v), 5) for v in self.x],
            "v_h": [round(float(v), 4) for v in self.v_h],
            "method": self.method,
            "resistance": round(self.resistance, 3),
            "dims": self.dims,
        }


#: Snapshot fields held as floats / as float arrays (:meth:`Snapshot.__post_init__`).
_FLOATS = ("t", "z", "C", "beta", "m")
_FLOAT_ARRAYS = ("v_h", "posterior", "f_c")


@lru_cache(maxsize=16)
def _applies_field(method: str) -> bool:
    """Whether ``method`` (a :class:`iagf.methods.Method` or its name) applies the guidance
    field; False for a name that is no method (a replay of a file without one)."""
    try:
        return Method.parse(method).applies_field
    except IAGFError:
        return False


@dataclass(frozen=True, eq=False)
class ParticipantState:
    """What a participant's page may receive of a session's state: the whitelist.

    Built by :func:`participant_state` as a projection of a :class:`Snapshot` by field name, so
    only what is declared here can reach the page, whatever the snapshot carries. The page is
    never sent the method: ``mode_label`` (the block's "Mode k") goes out under the key
    ``method``, and no field quantity (posterior, C, β, d_h, f_c, resistance) is declared.

    Attributes:
        t: trial time [s]. x: end-effector position [m] (desk plane, or world axes in 3-D);
            z: its height [m]; x_dot: its velocity [m/s]; v_h: the command the loop executed
            [m/s] (the participant's own).
        lease: the input lease (only seq, live and reason are sent).
        mode_label: the block's label for the method ("Mode 2").
        study: the public trial state (trial clock, prompts, end).
        rumble: the rumble strength in [0, 1] the page plays (0: none).
    """

    t: float
    x: NDArray[np.float64]
    z: float
    x_dot: NDArray[np.float64]
    v_h: NDArray[np.float64]
    lease: LeasedCommand
    mode_label: str
    study: dict[str, Any]
    rumble: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """The page's state (the API's view of a study session)."""
        return {"t": self.t, "method": self.mode_label, "x": self.x.tolist(), "z": self.z,
                "study": self.study}

    def input_feedback(self, *, t_echo: float) -> dict[str, Any]:
        """The input websocket's state message: applied seq, echoed timestamp ``t_echo``
        [ms], lease, the arm's motion rounded (x 10 µm, v_h 0.1 mm/s, x_dot 10 µm/s), the mode
        label, the rumble (3 decimals) and the public trial state."""
        lease = self.lease
        return {"type": "state", "seq": lease.seq, "t": t_echo, "live": lease.live,
                "reason": lease.reason, "x": [round(float(v), 5) for v in self.x],
                "v_h": [round(float(v), 4) for v in self.v_h], "method": self.mode_label,
                "x_dot": [round(float(v), 5) for v in self.x_dot],
                "rumble": round(self.rumble, 3), "study": self.study}


def participant_state(snapshot: Snapshot, /, **study_extras: Any) -> ParticipantState:
    """The participant's view of ``snapshot``: :class:`ParticipantState` projected from it by
    field name (:func:`iagf.records.project`); ``study_extras`` (e.g. ``mode_label``,
    ``study``, ``rumble``) override or add what the snapshot does not carry. A snapshot with
    neither a ``mode_label`` nor one given raises :class:`iagf.errors.IAGFError`: a page is
    never sent a state that is not labelled for the participant."""
    return project(snapshot, ParticipantState, **study_extras)


class Engine(Protocol):
    """The simulation one session drives (owned by its loop thread).

    ``model`` is its compiled MuJoCo model, read (never written) by the scene to draw the desk
    and the items.
    """

    model: Any

    def command(self, v_h: NDArray[np.float64], grasp: bool) -> None:
        """The human command for the next ticks: v_h [m/s] (2 or 3 components as the page
        sent them: an engine takes ``v_h[:dims]``, a missing z as 0), grasp button."""

    def tick(self) -> None:
        """Advance one physics step (1 ms); decisions run inside at their own rate."""

    def observe(self, *, method: str, lease: LeasedCommand) -> Snapshot:
        """An immutable snapshot of the current state."""


EngineFactory = Callable[[str], Engine]
