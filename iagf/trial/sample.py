"""The trial's records: :class:`TrialSample`, THE record of one decision step (the paper's time
series), and :class:`TrialState`, what a running trial shows at any tick.

Units SI: positions [m], velocities [m/s], forces [N], times [s]; vectors are plane vectors (2,)
in the planar trial and world vectors (3,) (x, y, z, z up) in a 3-D trial. Records derived from
them (the session's snapshot, the study's recording) are projections
(:func:`iagf.records.project`), not copies field by field.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from iagf.events import TrialEvent, TrialOutcome
from iagf.field import FieldSample


@dataclass(frozen=True, eq=False)
class TrialSample:
    """One decision step's record, taken on the decision step's tick.

    ``x``, ``x_dot``: the end-effector's state at the step; ``v_h`` the human command; ``a_h``,
    ``a_r``, ``a_SA`` the human, robot and blended next positions (NA: ``a_SA`` = ``a_h``, ``beta``
    0); ``posterior`` P_t(g) over :data:`iagf.scenarios.GOALS`, ``g_star`` its argmax, ``C`` the
    confidence, ``beta`` the arbitration β(C). ``field_mode`` ("passive"/"active") and ``d_h``
    the fused field along v_h, None where no field is defined; ``applied`` whether the method
    applies it (IAGF-SA). ``f_c`` the guidance force applied on this step's tick — computed, like
    every tick's, from the controller's measured state (one tick older than ``x``); within the
    step it changes tick by tick with x and ẋ, and it is zero where ``applied`` is False.
    ``m`` the manipulability m(q); ``target`` the goal the participant is asked to pursue now.
    """

    t: float
    x: NDArray[np.float64]
    x_dot: NDArray[np.float64]
    v_h: NDArray[np.float64]
    a_h: NDArray[np.float64]
    a_r: NDArray[np.float64]
    a_SA: NDArray[np.float64]
    posterior: NDArray[np.float64]
    g_star: int
    C: float
    beta: float
    field_mode: str | None
    d_h: float | None
    f_c: NDArray[np.float64]
    m: float
    target: str
    applied: bool


@dataclass(frozen=True, eq=False)
class TrialState:
    """A running trial at one tick (see :class:`TrialSample` for the decision step's fields, here
    of the latest decision step; before the first: uniform posterior, a_h = a_r = a_SA = x).

    ``x``, ``x_dot``, ``z``, ``q`` the arm now; ``f_c`` the force applied on the latest tick;
    ``intent``, ``singular``, ``field`` IntGF, SinGF and the fused field of the latest decision
    step (None where not defined); ``grasp_phase`` the grasp primitive's phase;
    ``outcome`` None while running. ``dims`` 2: plane vectors (2,); 3: world vectors (3,)
    (``z`` = x[2] then).
    """

    t: float
    x: NDArray[np.float64]
    x_dot: NDArray[np.float64]
    z: float
    q: NDArray[np.float64]
    v_h: NDArray[np.float64]
    posterior: NDArray[np.float64]
    g_star: int
    C: float
    beta: float
    a_h: NDArray[np.float64]
    a_r: NDArray[np.float64]
    a_SA: NDArray[np.float64]
    intent: FieldSample | None
    singular: FieldSample | None
    field: FieldSample | None
    f_c: NDArray[np.float64]
    m: float
    target: str
    events: tuple[TrialEvent, ...]
    grasp_phase: str
    done: bool
    outcome: TrialOutcome | None
    dims: int = 2
