"""Imported once by the loop processes' fork server (:data:`app.session.process_context.LOOP_PRELOAD`):
the compiled kernels and the ACT network are loaded there, so every session's forked loop
process starts with them instead of loading numba's cached code and the weights itself.

A failure here must not take the fork server down: it is logged, and each loop process then
loads what it needs itself (and reports any error to its page).
"""

from __future__ import annotations

import logging

try:
    from iagf.config import IAGFConfig
    from iagf.policies.act import ACTPolicies
    from iagf.sim import osc_kernel  # noqa: F401  (the 1 kHz torque kernel)
    from iagf.trial.policies import load_decision  # (and the arm's decision read, iagf.sim.arm)

    ACTPolicies.load()  # the packaged network, built once and shared (iagf.policies.act._cached_net)
    load_decision("act", IAGFConfig())  # its decision step's one compiled call (iagf.decision_kernel.act_decide)
    from iagf.trial import Trial, TrialSpec

    # a planar trial's first decision step: the arm's read, the ACT step and the guide in one
    # compiled call (iagf.trial.decide_kernel.decide_and_guide, compiled at its first call: ~6 s
    # where uncached)
    Trial(TrialSpec(method="IAGF-SA", task="A->C", policy="act")).run(1)
except Exception:  # noqa: BLE001 - see the module docstring
    logging.getLogger("iagf.app.session.loop_warm").exception("warming the loop processes failed")
