"""The guidance the trial applies: the fields along the human's direction and the force f_c.

Once per decision step, :func:`fields_along` evaluates IntGF (Eq. 2 about the intent
direction v_r,I, scaled by the confidence C), SinGF (about v_r,S, by m(q)) and their fusion along
v̂_h = v_h/‖v_h‖, as floats; :meth:`Guidance.of_length` (:meth:`Guidance.of` for a
:class:`~iagf.field.FieldSample`) turns the fused field's mode and d_h into the gains the ticks
apply until the next decision step. On every tick, :meth:`Guidance.force` is THE f_c of the trial —
what the arm is stepped with and what the decision step's :class:`~iagf.trial.TrialSample`
records (the force of the tick the sample is taken on), the paper's Eq. 4/5 (Sec. "Passive
Mode" / "Active Mode"):

* PASSIVE: f_c = −K_d·d_h·ẋ            (damps the motion: f_cᵀẋ ≤ 0)
* ACTIVE:  f_c = K_p·d_h·(x_d − x) + D_a·(ẋ_d − ẋ)
  with D_a = :func:`iagf.field.active_damping` (K_p·d_h), the damping matched to the added
  stiffness (0 for ``field_damping_ratio`` 0: the paper's term alone);
* none (no field, NA, SA, or a finished trial): f_c = 0.

The same formula as :func:`iagf.field.guidance_force`, on the float tuples of the 1 kHz loop.
Units: K_p [N/m], K_d, D_a [N·s/m], x, x_d [m], ẋ, ẋ_d [m/s], f_c [N].
"""

from __future__ import annotations

from dataclasses import dataclass, field

from iagf.config import IAGFConfig
from iagf.decision import DecisionOutput
from iagf.field import FieldMode, FieldSample, _active_damping, field_lengths
from iagf.sim.osc_kernel import FC_ACTIVE, FC_GIVEN, FC_PASSIVE


def fields_along(v_h: tuple[float, ...], speed: float, out: DecisionOutput, *, m: float,
                 v_r_S: tuple[float, ...] | None, config: IAGFConfig, use_intent: bool,
                 use_singularity: bool) -> tuple:
    """IntGF, SinGF and their fusion along v_h [m/s] (float tuple) of length ``speed`` = ‖v_h‖
    ≥ min_speed (the caller's idle test), at m = m(q) and the singularity direction v_r,S
    (unit float tuple, None: none defined): :func:`iagf.field.field_lengths`' floats (intent,
    singular, the fused field's mode and d_h), which :func:`iagf.field.samples_of` turns into
    the three :class:`~iagf.field.FieldSample` objects where they are read.

    IntGF needs a robot direction (v_r,I ≠ 0) and ``use_intent``; SinGF ``use_singularity``;
    the fused field is their power-mean fusion (exponent ``config.alpha``), or SinGF alone
    without IntGF. None where a field is not defined. The same floats as
    :func:`~iagf.field.intent_field`, :func:`~iagf.field.singularity_field` and
    :func:`~iagf.field.fuse` (the decision step's inputs are valid by construction).
    """
    cfg = config
    v_hat = tuple([c / speed for c in v_h])
    r_I = out.v_r_I.tolist()
    v_r_I = tuple(r_I) if use_intent and any(r_I) else None
    return field_lengths(v_hat, v_r_I, v_r_S if use_singularity else None, C=out.C, m=m,
                         C_th=cfg.C_th, m_th=cfg.m_th, m_crit=cfg.m_crit, d1=cfg.d1, alpha=cfg.alpha)


@dataclass(frozen=True, slots=True)
class Guidance:
    """The gains one decision step gives the ticks: ``mode`` (None: no force), ``k`` (PASSIVE:
    −K_d·d_h [N·s/m]; ACTIVE: K_p·d_h [N/m]) and ``D_a`` [N·s/m] (ACTIVE only, else 0).

    ``law``: ``mode`` as the arm's compiled tick names it (``osc_kernel.FC_PASSIVE`` /
    ``FC_ACTIVE``, ``FC_GIVEN`` for none; ``SimArm._tick_guided_xy``), which then evaluates
    :meth:`force`'s arithmetic on the same measured state with k and D_a.
    """

    mode: FieldMode | None = None
    k: float = 0.0
    D_a: float = 0.0
    law: int = field(init=False, default=FC_GIVEN)  # derived from mode (__post_init__)

    def __post_init__(self) -> None:
        object.__setattr__(self, "law", _LAW_OF[self.mode])

    @classmethod
    def of(cls, fused: FieldSample | None, *, applies: bool, config: IAGFConfig) -> "Guidance":
        """The gains of the fused field where the method applies it (IAGF-SA), else none."""
        if fused is None:
            return NO_GUIDANCE
        return cls.of_length(fused.mode, fused.d_h, applies=applies, config=config)

    @classmethod
    def of_length(cls, mode: FieldMode | None, d_h: float | None, *, applies: bool,
                  config: IAGFConfig) -> "Guidance":
        """:meth:`of` a fused field of ``mode`` and radial length ``d_h`` (None: no field)."""
        if not applies or mode is None:
            return NO_GUIDANCE
        cfg = config
        if mode is FieldMode.PASSIVE:
            return cls(FieldMode.PASSIVE, -cfg.K_d * d_h)
        K_a = cfg.K_p * d_h  # ≥ 0, and the config validated: active_damping's core
        return cls(FieldMode.ACTIVE, K_a, _active_damping(K_a, cfg.K, cfg.M, cfg.field_damping_ratio))

    def force(self, x_d: tuple[float, ...], xd_dot: tuple[float, ...],
              measured: tuple[float, ...]) -> tuple[float, ...]:
        """f_c [N] (dims floats) at the tick's x_d [m] and ẋ_d [m/s] (dims floats each) and the
        ``measured`` state (x..., ẋ...) [m, m/s] (2·dims floats, as the arm's controller measured
        it); see the module docstring. dims is 2 or 3."""
        mode = self.mode
        if mode is None:
            return _ZERO2 if len(x_d) == 2 else _ZERO3
        k = self.k
        if len(x_d) == 2:
            x0, x1, v0, v1 = measured
            if mode is FieldMode.PASSIVE:
                return k * v0, k * v1
            r0, r1 = x_d
            s0, s1 = xd_dot
            c = self.D_a
            return k * (r0 - x0) + c * (s0 - v0), k * (r1 - x1) + c * (s1 - v1)
        x0, x1, x2, v0, v1, v2 = measured
        if mode is FieldMode.PASSIVE:
            return k * v0, k * v1, k * v2
        r0, r1, r2 = x_d
        s0, s1, s2 = xd_dot
        c = self.D_a
        return k * (r0 - x0) + c * (s0 - v0), k * (r1 - x1) + c * (s1 - v1), k * (r2 - x2) + c * (s2 - v2)


_LAW_OF = {None: FC_GIVEN, FieldMode.PASSIVE: FC_PASSIVE, FieldMode.ACTIVE: FC_ACTIVE}
_ZERO2 = (0.0, 0.0)
_ZERO3 = (0.0, 0.0, 0.0)

#: No guidance force (NA, SA, no field defined, a finished trial).
NO_GUIDANCE = Guidance()
