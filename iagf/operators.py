"""Simulated operators: a goal-directed human model driving a joystick or a haptic device.

Used by the smoke test, the headless evaluation and the demonstrations. Every parameter below
comes from the motor-control literature or is a stated assumption; none is tuned to make one
method win. All randomness comes from a seeded ``numpy.random.Generator``.

Human model (:class:`GoalDirectedOperator`)
    * Intent follows the task's schedule: the first goal at the start, the next goal once a
      switch prompt has been heard and ``switch_reaction`` [s] has passed (auditory choice
      reaction time ≈ 0.4–0.6 s; Luce 1986). In S3 the operator also *hesitates* at each
      switch: it slows to ``hesitation_speed`` of its pace for ``hesitation`` [s].
    * Visual feedback is delayed by ``visual_delay`` [s] (visuomotor loop ≈ 0.15–0.25 s;
      Miall et al. 1993): the operator acts on where it saw the end-effector, not where it is.
    * Planned speed: a proportional approach to the goal, v = k·(g − x̂), saturated at the
      operator's preferred pace; k = ``approach_gain`` [1/s]. Near the goal this produces the
      slow fine-tuning phase that the paper's alignment time measures.
    * Motor noise: signal-dependent, σ = ``noise_sd``·|v| per axis, plus a constant
      ``noise_floor`` (Harris & Wolpert 1998), low-pass filtered at ``noise_tau`` [s]
      (tremor-free voluntary noise is coloured, not white).
    * Grasp: pressed once the seen end-effector stays within ``grasp_radius`` [m] of the final
      goal at under ``grasp_speed`` [m/s] for ``grasp_dwell`` [s].

Devices
    * :class:`JoystickDevice` (Xbox stick): rate control; the deflection is the intended
      velocity over the speed cap, with a ``deadzone`` and saturation. The operator feels
      nothing and corrects only from the end-effector's observed response.
    * :class:`HapticDevice` (3D Systems Touch class): the handle's deflection commands the
      velocity (rate control); the human arm holds the handle through a neuromuscular impedance
      (stiffness ``K_arm`` [N/m], damping ``B_arm`` [N·s/m], handle+hand mass ``m_hand`` [kg];
      arm endpoint stiffness of a relaxed grip ≈ 200–500 N/m, Mussa-Ivaldi et al. 1985; haptic
      shared control models of this form, Abbink et al. 2012), and the guidance force f_c acts
      on the handle scaled by ``force_scale`` so that it fits the device's ≈ 3.3 N peak force.

3-D mode (beyond the paper)
    The observation's vectors are (x, y, z) [m, m/s, N] and the goal of an item is its pre-grasp
    point (:class:`iagf.trial.Trial3D`); the human model is the same law on 3-vectors (proportional
    approach to the goal point, the same motor noise per axis, the grasp once within
    ``grasp_radius`` of the goal point in 3-D). The joystick is two sticks: the left one gives
    x, y (its deadzone and saturation on the 2-D deflection, as in the plane), the right one's
    vertical axis gives z (:data:`VERTICAL_DEADZONE`); the device's norm over all three is
    capped at 1 (:meth:`iagf.command.HumanCommand.from_deflection`). The haptic handle moves on
    its three translation axes under the same arm impedance per axis (the Touch renders force
    on all three). The operator sees the layout's shelves and keeps the hand clear above one it
    passes over when its goal lies lower (:func:`_over_shelves`), as a person lifts the hand
    over a box rather than pushing into it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from iagf.command import HumanCommand
from iagf.devices import Device
from iagf.errors import IAGFError


@dataclass(frozen=True, eq=False)
class OperatorObservation:
    """What a simulated operator perceives at time t.

    Attributes:
        t: trial time [s].
        x: end-effector plane position [m] (true; the operator delays it itself); (3,) in 3-D.
        x_dot: end-effector plane velocity [m/s]; (3,) in 3-D.
        goals: plane position [m] of every item, by name; in 3-D its goal point (3,).
        goal_sequence: the task's goals (the operator's instructions).
        prompts: times [s] of the switch prompts heard so far.
        f_c: the guidance force [N] currently applied at the end-effector (zero in NA / SA), of
            the trial's dimension.
        grasp_busy: the grasp primitive is running.
        shelves: 3-D only — the raised boxes on the desk the operator sees, each as (x_min,
            x_max, y_min, y_max, top_z) [m] (:func:`_over_shelves`); empty in the plane.
    """

    t: float
    x: NDArray[np.float64]
    x_dot: NDArray[np.float64]
    goals: dict[str, NDArray[np.float64]]
    goal_sequence: tuple[str, ...]
    prompts: tuple[float, ...] = ()
    f_c: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))
    grasp_busy: bool = False
    shelves: tuple[tuple[float, float, float, float, float], ...] = ()


@dataclass(frozen=True)
class OperatorParams:
    """Parameters of the human model (see the module docstring for their sources)."""

    pace: float = 0.6  # preferred speed as a fraction of the speed cap
    approach_gain: float = 2.5  # [1/s]
    visual_delay: float = 0.2  # [s]
    switch_reaction: float = 0.5  # [s]
    hesitation: float = 0.0  # [s] (set for S3)
    hesitation_speed: float = 0.3  # fraction of pace while hesitating
    noise_sd: float = 0.10  # signal-dependent motor noise, fraction of |v|
    noise_floor: float = 0.004  # [m/s]
    noise_tau: float = 0.1  # [s]
    grasp_radius: float = 0.006  # [m]
    grasp_speed: float = 0.015  # [m/s]
    grasp_dwell: float = 0.2  # [s]

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not math.isfinite(value) or value < 0:
                raise IAGFError(f"OperatorParams.{name} must be finite and >= 0, got {value!r}")
        if not 0 < self.pace <= 1:
            raise IAGFError(f"OperatorParams.pace must lie in (0, 1], got {self.pace!r}")

    @classmethod
    def sample(cls, rng: np.random.Generator, *, hesitant: bool = False) -> "OperatorParams":
        """One simulated participant: between-subject variability of pace, delays and noise.

        Assumed spreads: pace log-normal around 0.6 (σ_log 0.2), visual delay N(0.2, 0.03) s,
        switch reaction N(0.5, 0.08) s, noise N(0.10, 0.03); hesitation N(0.6, 0.15) s in S3.
        """
        return cls(
            pace=float(np.clip(0.6 * math.exp(rng.normal(0, 0.2)), 0.3, 1.0)),
            visual_delay=float(np.clip(rng.normal(0.2, 0.03), 0.1, 0.35)),
            switch_reaction=float(np.clip(rng.normal(0.5, 0.08), 0.3, 0.8)),
            noise_sd=float(np.clip(rng.normal(0.10, 0.03), 0.02, 0.2)),
            hesitation=float(np.clip(rng.normal(0.6, 0.15), 0.2, 1.2)) if hesitant else 0.0,
        )


@dataclass(frozen=True)
class JoystickDevice:
    """Rate-control stick: deflection = v_intended / v_max, with deadzone and saturation."""

    deadzone: float = 0.05

    kind: Device = Device.JOYSTICK


@dataclass(frozen=True)
class HapticDevice:
    """Rate-control haptic handle held through the operator's arm impedance.

    Handle range ``reach`` [m] maps to full deflection; the guidance force acts on the handle
    times ``force_scale`` (dimensionless). Integration substep ``dt`` [s].

    ``force_scale`` maps the largest guidance force the field produces at the speed cap,
    K_d·(d1 + d2)·v_max = 10·4·0.25 = 10 N, onto the device's 3.3 N peak force (3D Systems
    Touch): 3.3 / 10 = 0.33.
    """

    reach: float = 0.04
    K_arm: float = 300.0
    B_arm: float = 12.0
    m_hand: float = 0.4
    force_scale: float = 0.33
    dt: float = 0.001

    kind: Device = Device.HAPTIC


DeviceModel = JoystickDevice | HapticDevice

#: Deadzone of the joystick's vertical (z) axis, the right stick's, as a fraction of its range.
#: Criterion: the same as the left stick's default ``JoystickDevice.deadzone`` (one pad, one
#: deadzone rule), applied on |deflection_z| alone since that stick's other axis is unused.
VERTICAL_DEADZONE = JoystickDevice().deadzone


def device_named(device: Device | str) -> DeviceModel:
    """The device model, with default parameters, of a :class:`iagf.devices.Device` (or its
    string); :class:`IAGFError` naming the valid devices otherwise."""
    if Device.parse(device) is Device.JOYSTICK:
        return JoystickDevice()
    return HapticDevice()


def _norm2(v: NDArray[np.float64]) -> float:
    """‖v‖ of a plane (or 3-D) vector: sqrt(v·v), what np.linalg.norm computes, in fewer calls."""
    return math.sqrt(float(v @ v))


#: Height [m] above a shelf's top at which the operator keeps the TCP while the hand is over
#: the shelf and its goal lies lower (stated assumption: a person lifts the hand clear of a box
#: it sees rather than pushing it into the box's top; 3 cm is a little more than the fingertips'
#: depth below the TCP plus the motor noise's few millimetres).
SHELF_CLEARANCE = 0.03
#: Margin [m] around a shelf's footprint within which the hand counts as over it: the Panda
#: hand's half-length along the fingers' axis (≈ 32 mm) plus 8 mm.
HAND_MARGIN = 0.04
#: How far ahead [m] along its horizontal heading the operator looks for a shelf under the hand.
SHELF_LOOKAHEAD = 0.05


def _over_shelves(err: NDArray[np.float64], x_seen: NDArray[np.float64],
                  shelves: tuple[tuple[float, float, float, float, float], ...]) -> NDArray[np.float64]:
    """The 3-D error the operator steers by, given the shelves it sees (3-D mode only).

    Where the seen hand is over a shelf (its footprint grown by :data:`HAND_MARGIN`), now or
    :data:`SHELF_LOOKAHEAD` ahead along the horizontal heading, and the goal lies below the
    shelf's top plus :data:`SHELF_CLEARANCE`, the operator aims no lower than that height: it
    moves off the shelf first and descends beside it. Elsewhere the error is unchanged.
    """
    if err.shape[0] != 3:
        return err
    z_goal = float(x_seen[2] + err[2])
    d = math.hypot(float(err[0]), float(err[1]))
    ahead = (x_seen[:2] + err[:2] * (min(d, SHELF_LOOKAHEAD) / d)) if d > 1e-9 else x_seen[:2]
    floor = -math.inf
    for x_lo, x_hi, y_lo, y_hi, top in shelves:
        for px, py in ((float(x_seen[0]), float(x_seen[1])), (float(ahead[0]), float(ahead[1]))):
            if x_lo - HAND_MARGIN <= px <= x_hi + HAND_MARGIN and y_lo - HAND_MARGIN <= py <= y_hi + HAND_MARGIN:
                floor = max(floor, top + SHELF_CLEARANCE)
    if z_goal >= floor:
        return err
    return np.array([err[0], err[1], floor - float(x_seen[2])])


def _two_sticks(deflection: NDArray[np.float64], deadzone: float) -> NDArray[np.float64]:
    """A 3-D deflection as a gamepad gives it: left stick (x, y) with ``deadzone`` and saturated
    onto the unit circle, right stick's vertical axis z with :data:`VERTICAL_DEADZONE`, in [−1, 1]."""
    xy = deflection[:2]
    n = _norm2(xy)
    if n < deadzone:
        xy = np.zeros(2)
    elif n > 1.0:
        xy = xy / n
    z = float(deflection[2])
    z = 0.0 if abs(z) < VERTICAL_DEADZONE else max(-1.0, min(1.0, z))
    return np.array([xy[0], xy[1], z])


class GoalDirectedOperator:
    """The human model of the module docstring, driving one device.

    Call :meth:`act` at a fixed rate (every ``dt`` seconds of trial time, e.g. 10 ms); it
    returns the :class:`HumanCommand` the device emits.
    """

    def __init__(
        self,
        params: OperatorParams,
        device: DeviceModel,
        *,
        max_speed: float,
        rng: np.random.Generator,
    ) -> None:
        if max_speed <= 0 or not math.isfinite(max_speed):
            raise IAGFError(f"max_speed must be > 0, got {max_speed!r}")
        self.params = params
        self.device = device
        self.max_speed = float(max_speed)
        self.rng = rng
        self._seen: deque[tuple[float, NDArray[np.float64]]] = deque()
        self._noise = np.zeros(2)
        self._near_since: float | None = None
        self._grasped = False
        self._last_t: float | None = None
        # haptic handle state [m], [m/s]
        self._p = np.zeros(2)
        self._p_dot = np.zeros(2)
        self._haptic_t: float | None = None

    # -- intent ---------------------------------------------------------------------------------

    def current_goal(self, obs: OperatorObservation) -> str:
        """The goal the operator pursues now: one step along the sequence per heard prompt."""
        k = sum(1 for t_p in obs.prompts if obs.t >= t_p + self.params.switch_reaction)
        return obs.goal_sequence[min(k, len(obs.goal_sequence) - 1)]

    def _hesitating(self, obs: OperatorObservation) -> bool:
        h = self.params.hesitation
        return h > 0 and any(t_p <= obs.t < t_p + self.params.switch_reaction + h for t_p in obs.prompts)

    def _seen_position(self, obs: OperatorObservation) -> NDArray[np.float64]:
        self._seen.append((obs.t, np.array(obs.x, dtype=float)))
        cutoff = obs.t - self.params.visual_delay + 1e-9  # tolerate float time stamps
        while len(self._seen) > 1 and self._seen[1][0] <= cutoff:
            self._seen.popleft()
        return self._seen[0][1]

    # -- one decision ---------------------------------------------------------------------------

    def intended_velocity(self, obs: OperatorObservation) -> tuple[NDArray[np.float64], bool]:
        """The velocity [m/s] the operator wants and whether it presses grasp."""
        p = self.params
        dt = 0.0 if self._last_t is None else max(0.0, obs.t - self._last_t)
        self._last_t = obs.t
        x_seen = self._seen_position(obs)
        goal = self.current_goal(obs)
        final = goal == obs.goal_sequence[-1] and len(obs.prompts) >= len(obs.goal_sequence) - 1
        err = obs.goals[goal] - x_seen
        if self._noise.shape != err.shape:  # the first observation fixes the dimension (2 or 3)
            self._noise = np.zeros(err.shape[0])
        pace = p.pace * self.max_speed * (p.hesitation_speed if self._hesitating(obs) else 1.0)
        aim = _over_shelves(err, x_seen, obs.shelves) if obs.shelves else err
        v = p.approach_gain * aim
        speed = _norm2(v)
        if speed > pace:
            v *= pace / speed
            speed = pace
        # coloured, signal-dependent motor noise (Harris & Wolpert 1998)
        if dt > 0:
            a = math.exp(-dt / p.noise_tau)
            sd = p.noise_sd * speed + p.noise_floor
            self._noise = a * self._noise + math.sqrt(1 - a * a) * self.rng.normal(0, sd, self._noise.shape[0])
        v = v + self._noise
        grasp = False
        if final and not self._grasped and not obs.grasp_busy:
            close = _norm2(err) < p.grasp_radius
            slow = _norm2(obs.x_dot) < p.grasp_speed
            if close and slow:
                self._near_since = obs.t if self._near_since is None else self._near_since
                if obs.t - self._near_since >= p.grasp_dwell:
                    grasp = True
                    self._grasped = True
            else:
                self._near_since = None
        if obs.grasp_busy or self._grasped:
            v = np.zeros(v.shape[0])
        return v, grasp

    def retry_grasp(self) -> None:
        """Called after a failed grasp: the operator realigns and tries again."""
        self._grasped = False
        self._near_since = None

    def act(self, obs: OperatorObservation) -> HumanCommand:
        v, grasp = self.intended_velocity(obs)
        deflection = v / self.max_speed
        dims = deflection.shape[0]
        if isinstance(self.device, JoystickDevice):
            if dims == 2:
                n = _norm2(deflection)
                if n < self.device.deadzone:
                    deflection = np.zeros(2)
                elif n > 1.0:
                    deflection = deflection / n
            else:
                deflection = _two_sticks(deflection, self.device.deadzone)
        else:
            deflection = self._haptic(deflection, obs)
        n = _norm2(deflection)
        if n > 1.0:
            deflection = deflection / n
        deflection = np.clip(deflection, -1.0, 1.0)
        return HumanCommand.from_deflection(deflection, grasp=grasp, max_speed=self.max_speed, dims=dims)

    def _haptic(self, deflection: NDArray[np.float64], obs: OperatorObservation) -> NDArray[np.float64]:
        """Integrate the handle held by the arm impedance under the guidance force."""
        d = self.device
        assert isinstance(d, HapticDevice)
        if self._p.shape != deflection.shape:  # the handle's axes: the trial's dimension
            self._p = np.zeros(deflection.shape[0])
            self._p_dot = np.zeros(deflection.shape[0])
        p_int = deflection * d.reach
        span = 0.0 if self._haptic_t is None else obs.t - self._haptic_t
        self._haptic_t = obs.t
        steps = max(1, int(round(span / d.dt))) if span > 0 else 1
        f_dev = d.force_scale * np.asarray(obs.f_c, dtype=float)
        for _ in range(steps):
            f = d.K_arm * (p_int - self._p) - d.B_arm * self._p_dot + f_dev
            self._p_dot = self._p_dot + d.dt * f / d.m_hand
            self._p = np.clip(self._p + d.dt * self._p_dot, -d.reach, d.reach)
        return self._p / d.reach


def with_hesitation(params: OperatorParams, seconds: float) -> OperatorParams:
    """The same operator, hesitating ``seconds`` at each switch (S3)."""
    return replace(params, hesitation=seconds)
