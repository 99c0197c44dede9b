"""Which parts of the field overlay one tab shows: the toggles of its panel.

One mutable record per tab, shared by the tab's panel (which sets it from its checkboxes, on
viser's callback threads) and its scene (which reads it at each publish). Each attribute is
read whole, so a toggle takes effect at the next publish.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class OverlayFlags:
    """Which overlay parts are shown (the researcher panel's toggles)."""

    IntGF: bool = True
    SinGF: bool = True
    fused: bool = True
    arrows: bool = True
