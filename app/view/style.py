"""The field overlay's visual style: scale, colours, line styles, opacities, and the legend.

Style encodes the field's mode (paper, Fig. "Representations of the IAGF"): a *damping*
(passive) field is blue, a *stiffness* (active) field is orange; the fused field the controller
uses is drawn solid and thick, IntGF dashed, SinGF dotted. The human direction v_h is red, the
robot's intended direction v_r dark green. A field that does not act (f_c = 0: SA, NA;
:attr:`iagf.methods.Method.applies_field` false) is drawn greyed and thinner.

Colours are RGB 0-255; lengths are metres of drawing in the scene.
"""

from __future__ import annotations

from iagf.field import FieldMode
from iagf.methods import Method

#: Display scale of the field: metres of drawing per unit of radial length d (d1 = 2 -> 14 cm).
FIELD_SCALE_M = 0.07
#: Height [m] of the field overlay's plane above the desk (above the footprint's marks).
OVERLAY_Z = 0.004
#: Height [m] of the item labels above the desk.
LABEL_Z = 0.14
#: Points on each field outline (a dash or dot is a few of its segments: ~0.5 cm at d = d1).
OUTLINE_POINTS = 144
#: Colours (RGB 0-255). Damping = blue, stiffness = orange; arrows as in the paper's figure.
COLOR_PASSIVE = (37, 99, 235)
COLOR_ACTIVE = (234, 88, 12)
COLOR_HUMAN = (220, 38, 38)
COLOR_ROBOT = (21, 128, 61)
COLOR_GOAL_LOW = (190, 190, 190)
COLOR_GOAL_HIGH = (22, 163, 74)
#: Line style per field: (thickness [m], segments on, segments off): solid, dashed, dotted.
FIELD_STYLE = {"fused": (0.007, 1, 0), "IntGF": (0.0045, 4, 3), "SinGF": (0.0065, 1, 2)}
#: A field that is not applied (SA, NA) is drawn at this share of the thickness, its colour
#: mixed this much toward :data:`COLOR_NOT_APPLIED`.
NOT_APPLIED_THICKNESS = 0.6
NOT_APPLIED_GREY = 0.6
COLOR_NOT_APPLIED = (150, 150, 150)
#: The isotropic reference circle d = d1.
COLOR_REFERENCE = (110, 110, 110)
#: 3-D overlay: directions of each field's surface (points of the Fibonacci lattice of
#: :func:`iagf.field.field_outline`). Criterion: the fused surface's facets stay under ~10°
#: (≈ sqrt(4π/n) rad; ~2.5 cm at d = d1) so its silhouette reads as a smooth body, at
#: 12 bytes per vertex per shape change; the wireframes of IntGF and SinGF are coarser so that
#: their cages stay readable over the filled surface.
SURFACE_POINTS = {"fused": 400, "IntGF": 160, "SinGF": 160}
#: 3-D overlay: opacity of each field's surface, and its share where the field is not applied.
#: Criterion: the arm, the items and the arrows inside the surface stay visible through it, and
#: the fused surface (what the controller uses) reads first: the wireframes of its parts are
#: fainter (IntGF is the fused field itself wherever SinGF is off, its cage then lies on it).
#: Only the faces toward the camera are drawn (one translucent layer over the arrows).
SURFACE_OPACITY = {"fused": 0.4, "IntGF": 0.22, "SinGF": 0.3}
NOT_APPLIED_OPACITY = 0.6
#: Arrows' (shaft radius, head radius, head length) [m] on the desk (2-D) and in space (3-D).
#: Criterion: in 3-D they are seen through the translucent surface, so they are drawn thicker.
ARROW_SIZE = {2: (0.004, 0.011, 0.022), 3: (0.006, 0.016, 0.03)}


def field_applied(method: Method | str) -> bool:
    """Whether the guidance force f_c acts under ``method`` (:attr:`Method.applies_field`);
    False for a name that is no method."""
    try:
        return Method(method).applies_field
    except ValueError:
        return False


def mode_color(mode: FieldMode, *, applied: bool = True) -> tuple[int, int, int]:
    """Blue (passive) or orange (active); mixed toward grey where the field is not applied."""
    c = COLOR_PASSIVE if mode is FieldMode.PASSIVE else COLOR_ACTIVE
    if applied:
        return c
    w = NOT_APPLIED_GREY
    return tuple(round((1 - w) * a + w * g) for a, g in zip(c, COLOR_NOT_APPLIED))  # type: ignore


def not_applied_note(method: Method | str) -> str:
    """The overlay's label where no guidance force acts ("" where it does), naming the method."""
    if field_applied(method):
        return ""
    return f"would act — not applied in {getattr(method, 'value', method)} (f_c = 0)"


def goal_color(p: float) -> tuple[int, int, int]:
    """Marker colour for posterior probability ``p``: grey (0) to green (1)."""
    p = min(1.0, max(0.0, float(p)))
    lo, hi = COLOR_GOAL_LOW, COLOR_GOAL_HIGH
    return (round(lo[0] + (hi[0] - lo[0]) * p), round(lo[1] + (hi[1] - lo[1]) * p),
            round(lo[2] + (hi[2] - lo[2]) * p))


def hex_color(rgb: tuple[int, int, int]) -> str:
    """``(r, g, b)`` 0-255 as a CSS ``#rrggbb``."""
    return "#{:02x}{:02x}{:02x}".format(*rgb)


#: The overlay's legend (markdown) shown beside its toggles: the colours and line styles above.
LEGEND_MD = f"""
<span style="color:{hex_color(COLOR_PASSIVE)}">■</span> damping field (passive) &nbsp;
<span style="color:{hex_color(COLOR_ACTIVE)}">■</span> stiffness field (active)<br>
thick solid = fused &nbsp;·&nbsp; dashed = IntGF &nbsp;·&nbsp; dotted = SinGF<br>
3-D: translucent surface = fused &nbsp;·&nbsp; wireframes = IntGF, SinGF<br>
<span style="color:{hex_color(COLOR_HUMAN)}">➜</span> human v_h (length d_h) &nbsp;
<span style="color:{hex_color(COLOR_ROBOT)}">➜</span> robot v_r
"""
