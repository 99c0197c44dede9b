"""The guidance field with no human input: its shape d(φ), which the overlay draws.

Eq. 2, d(φ) = d1 ∓ d2·u(φ)ᵀv_r, is a curve over every direction u(φ); the human's direction
v_h only picks the one radial length d_h that scales f_c. The curve itself depends on the robot's
state alone: IntGF on the confidence C (d2(C), the mode sign(C − C_th)) and the intended
direction v_r,I of π_{g*}; SinGF on the manipulability m(q) (d2(m), its mode) and the direction
v_r,S. So with the stick released the field still *exists* — it says how the arm would respond
to a push in each direction — while no force acts (d_h is undefined, f_c = 0; the trial holds
the arm, :mod:`iagf.trial`). This module builds that standing field for display.

A standing :class:`~iagf.field.FieldSample` carries v_h := v_r and d_h := d(v_r) only to be a
well-formed sample; nothing may read its d_h as a force scale (``source`` ends in
``"-standing"`` to tell it apart).
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from iagf.config import IAGFConfig
from iagf.field import FieldSample, fuse, intent_field, singularity_field

STANDING = "-standing"


def _mark(sample: FieldSample | None) -> FieldSample | None:
    if sample is None:
        return None
    return FieldSample(mode=sample.mode, d1=sample.d1, d2=sample.d2, d_h=sample.d_h,
                       v_r=sample.v_r, v_h=sample.v_h, source=sample.source + STANDING,
                       components=sample.components, alpha=sample.alpha)


def standing_fields(*, v_r_I: ArrayLike | None, C: float, m: float, v_r_S: ArrayLike | None,
                    config: IAGFConfig) -> dict[str, FieldSample | None]:
    """IntGF, SinGF and their fusion as curves, for a released stick (keys as the overlay's).

    ``v_r_I``: unit direction of π_{g*}'s action, None or zero when it commands no motion (no
    IntGF); ``C`` ∈ [0, 1]; ``m`` ≥ 0 the manipulability; ``v_r_S``: unit singularity
    direction, None where undefined (no SinGF). Same laws and parameters as the acting fields
    (:mod:`iagf.field`), so the curve a push would meet is the curve drawn.
    """
    intent = singular = None
    if v_r_I is not None and any(float(v) != 0.0 for v in v_r_I):  # type: ignore[union-attr]
        intent = intent_field(v_r_I, v_r_I, C=C, C_th=config.C_th, d1=config.d1)
    if v_r_S is not None:
        singular = singularity_field(v_r_S, v_r_S, m=m, m_th=config.m_th, m_crit=config.m_crit,
                                     d1=config.d1)
    fused = fuse(intent, singular, alpha=config.alpha) if intent is not None else singular
    return {"IntGF": _mark(intent), "SinGF": _mark(singular), "fused": _mark(fused)}
