"""The command line's choices: the domain vocabulary's values, as argparse shows them.

Methods and devices come from their enums (:class:`iagf.methods.Method`,
:class:`iagf.devices.Device`, both light to import). The policy kinds and the loop isolations
are spelled out: their enums' packages load NumPy (:class:`iagf.policies.kind.PolicyKind`,
:class:`app.session.settings.Isolation`), too slow to import for building the parser; ``tests/test_cli.py`` checks they name the same values.
"""

from __future__ import annotations

from iagf.devices import Device
from iagf.methods import Method

#: The collaboration methods (``Method`` values, in the paper's order).
METHODS = tuple(m.value for m in Method)
#: The paper's device conditions (``Device`` values).
DEVICES = tuple(d.value for d in Device)
#: The robot's policy kinds (``iagf.policies.kind.PolicyKind`` values).
POLICIES = ("act", "analytic")
#: Where a session's loop runs (``app.session.settings.Isolation`` values).
ISOLATIONS = ("process", "thread")

__all__ = ["DEVICES", "ISOLATIONS", "METHODS", "POLICIES"]
