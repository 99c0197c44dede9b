"""The paper's three collaboration methods (Sec. "Independent Variables").

They differ only in action blending (absent in NA) and in the guidance force f_c (applied in
IAGF-SA only); control rate, input pipeline and impedance controller are shared.
"""

from __future__ import annotations

import enum

from iagf.errors import IAGFError


class Method(enum.Enum):
    NA = "NA"  # pure teleoperation: the raw human input
    SA = "SA"  # shared autonomy: the blended action
    IAGF_SA = "IAGF-SA"  # the blended action plus the guidance force f_c

    @classmethod
    def parse(cls, value: "Method | str") -> "Method":
        """``Method``, ``"NA"``, ``"SA"``, ``"IAGF-SA"`` (or ``"IAGF_SA"``) → the method."""
        if isinstance(value, cls):
            return value
        for m in cls:
            if str(value).strip().upper().replace("_", "-") == m.value:
                return m
        raise IAGFError(f"unknown method {value!r}; valid: {[m.value for m in cls]}")

    @property
    def blends(self) -> bool:
        return self is not Method.NA

    @property
    def applies_field(self) -> bool:
        return self is Method.IAGF_SA
