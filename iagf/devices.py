"""The product's two kinds of device: the paper's device conditions and the browser's inputs.

:class:`Device` is what a trial is run with in the paper's protocol — its Xbox 360 controller
(``joystick``) or its 3D Systems Touch (``haptic``; here a SpaceMouse / 3D mouse) — and what the
simulated operators model. :class:`InputDevice` is what a browser page actually reads. The one
mapping between them is :data:`INPUT_DEVICE_OF`; the keyboard drives free play only, it is no
condition of the study.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from types import MappingProxyType

from iagf.errors import IAGFError


class Device(enum.StrEnum):
    """A device condition of the paper's study (``TrialSpec.device``, a study block)."""

    JOYSTICK = "joystick"  #: the paper's Xbox 360 controller; a gamepad in the browser
    HAPTIC = "haptic"  #: the paper's 3D Systems Touch; a SpaceMouse in the browser

    @classmethod
    def parse(cls, value: object) -> "Device":
        """``value`` as a Device (a member or its string); :class:`IAGFError` naming the valid ones."""
        try:
            return cls(value)
        except ValueError:
            raise IAGFError(f"device must be one of {[d.value for d in cls]}, got {value!r}") from None


class InputDevice(enum.StrEnum):
    """The input device a browser message came from (what ``web_assets/iagf_input.js`` reads)."""

    GAMEPAD = "gamepad"
    SPACEMOUSE = "spacemouse"
    KEYBOARD = "keyboard"


#: The input device that drives trials of each study device; read-only.
INPUT_DEVICE_OF: Mapping[Device, InputDevice] = MappingProxyType({
    Device.JOYSTICK: InputDevice.GAMEPAD,
    Device.HAPTIC: InputDevice.SPACEMOUSE,
})
