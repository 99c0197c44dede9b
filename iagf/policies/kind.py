"""Which policy library produces the per-goal actions a_g: the learned ACT policies or the
analytic ones. A vocabulary module (no numerics imported), so the server can name a policy
kind without loading the compiled decision step."""

from __future__ import annotations

import enum

from iagf.errors import parse_member


class PolicyKind(enum.StrEnum):
    """Which policy library produces a_g."""

    ACT = "act"  # learned ACT policies (the paper's method), default
    ANALYTIC = "analytic"  # straight line, minimum-jerk speed (ablations, quick tests)

    @classmethod
    def parse(cls, value: "PolicyKind | str") -> "PolicyKind":
        """``value`` as a PolicyKind (a member or its name); :class:`IAGFError` naming the valid ones."""
        return parse_member(cls, value, "policy")
