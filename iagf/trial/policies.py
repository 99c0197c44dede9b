"""The decision loop a trial runs: the packaged policies and command encoder, loaded per trial."""

from __future__ import annotations

from functools import lru_cache

from iagf.config import IAGFConfig
from iagf.decision import DecisionLoop
from iagf.policies.kind import PolicyKind
from iagf.errors import IAGFError


@lru_cache(maxsize=2)
def _encoder(dims: int):
    """The packaged command encoder of ``dims`` (``encoder`` / ``encoder3``); stateless, so one
    instance serves every trial."""
    from iagf.policies.encoder import CommandEncoder

    return CommandEncoder.load() if dims == 2 else CommandEncoder.load(dims=3)


def load_decision(policy: PolicyKind | str, config: IAGFConfig, dims: int = 2) -> DecisionLoop:
    """A fresh decision loop over the packaged policies (:class:`PolicyKind` ACT or ANALYTIC, or
    its string) for ``dims`` 2 (planar) or 3 (the 3-D weights ``act3`` / ``encoder3``).

    Policies keep per-trial state (temporal ensembling, path progress), so every trial gets
    its own instances; the stateless encoder is shared.
    """
    from iagf.policies.act import ACTPolicies
    from iagf.policies.analytic import AnalyticPolicies

    kind = PolicyKind.parse(policy)
    if dims not in (2, 3):
        raise IAGFError(f"dims must be 2 or 3, got {dims!r}")
    if dims == 2:
        policies = ACTPolicies.load() if kind is PolicyKind.ACT else AnalyticPolicies(horizon=config.horizon)
    else:
        policies = (ACTPolicies.load(dims=3) if kind is PolicyKind.ACT
                    else AnalyticPolicies(horizon=config.horizon, dims=3))
    return DecisionLoop(policies, _encoder(dims), config=config)
