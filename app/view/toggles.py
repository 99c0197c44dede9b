"""The field overlay's toggles in a tab's GUI: one checkbox per part, and the legend.

Each checkbox sets its attribute of the tab's :class:`app.view.flags.OverlayFlags` (on viser's
callback thread); the scene reads the flags at its next update. Used alike by the researcher
panel, the spectator's panel and the replay page.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from app.view.flags import OverlayFlags
from app.view.style import LEGEND_MD

#: The checkboxes' labels by flag, in the GUI's order.
TOGGLE_LABELS = {"fused": "Fused field", "IntGF": "IntGF (intent)",
                 "SinGF": "SinGF (singularity)", "arrows": "Direction arrows"}


def add_overlay_toggles(gui: Any, flags: OverlayFlags, title: str,
                        on_change: Callable[[], None] | None = None) -> dict[str, Any]:
    """The checkboxes (at ``flags``' values) and the legend in a folder ``title`` of ``gui``;
    a click sets the flag, then calls ``on_change`` (if given). Returns the checkboxes by flag."""
    with gui.add_folder(title):
        toggles = {key: gui.add_checkbox(label, initial_value=getattr(flags, key))
                   for key, label in TOGGLE_LABELS.items()}
        gui.add_markdown(LEGEND_MD)
    for key, box in toggles.items():
        def bind(key: str = key, box: Any = box) -> None:
            @box.on_update
            def _(_: Any) -> None:
                setattr(flags, key, bool(box.value))
                if on_change is not None:
                    on_change()
        bind()
    return toggles
