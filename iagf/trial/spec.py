"""What one trial is: :class:`TrialSpec` (method, task, device, layout, seed, limits, ablations)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from iagf.config import IAGFConfig
from iagf.policies.kind import PolicyKind
from iagf.devices import Device
from iagf.errors import IAGFError
from iagf.methods import Method
from iagf.scenarios import Scenario, Task
from iagf.sim.scene import LAYOUTS


@dataclass(frozen=True)
class TrialSpec:
    """What one trial is: method, task (hence scenario), device, desk layout and seed.

    device: the paper's device condition (:class:`iagf.devices.Device`; its string accepted).
    timeout_s: the trial ends unsuccessfully after this much simulated time [s].
    policy: :class:`iagf.policies.kind.PolicyKind` — ACT (learned policies, the paper's method) or
        ANALYTIC (ablation, fast); its string accepted.
    use_intent_field / use_singularity_field: ablations of IntGF / SinGF in IAGF-SA.
    free_play: the browser's free play — grasping any item ends the trial successfully (the
        task's goals still seed the switch prompts, which free play does not use).
    dims: 2 — the paper's planar protocol (default) — or 3, the 3-D mode beyond the paper
        (:class:`iagf.trial.Trial3D`): the layout must support it (``Layout.dims``) and ACT in 3-D
        needs the 3-D weights (``iagf-sa collect --dims 3`` then ``iagf-sa train --dims 3``).
    """

    method: Method
    task: Task
    device: Device = Device.JOYSTICK
    layout: str = "default"
    seed: int = 0
    timeout_s: float = 60.0
    policy: PolicyKind = PolicyKind.ACT
    use_intent_field: bool = True
    use_singularity_field: bool = True
    free_play: bool = False
    config: IAGFConfig = field(default_factory=IAGFConfig)
    dims: int = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "method", Method.parse(self.method))
        if isinstance(self.task, str):
            object.__setattr__(self, "task", Task.parse(self.task))
        if not isinstance(self.task, Task):
            raise IAGFError(f"task must be a Task or a name like 'A->C', got {self.task!r}")
        object.__setattr__(self, "device", Device.parse(self.device))
        if self.layout not in LAYOUTS:
            raise IAGFError(f"unknown layout {self.layout!r}; valid: {sorted(LAYOUTS)}")
        try:
            object.__setattr__(self, "policy", PolicyKind(self.policy))
        except ValueError:
            raise IAGFError(f"policy must be one of {[k.value for k in PolicyKind]}, got {self.policy!r}") from None
        if not (isinstance(self.seed, int) and not isinstance(self.seed, bool)):
            raise IAGFError(f"seed must be an integer, got {self.seed!r}")
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise IAGFError(f"timeout_s must be > 0 [s], got {self.timeout_s!r}")
        if isinstance(self.dims, bool) or not isinstance(self.dims, int) or self.dims not in (2, 3):
            raise IAGFError(f"dims must be 2 (planar, the paper) or 3 (the 3-D mode), got {self.dims!r}")
        supported = tuple(getattr(LAYOUTS[self.layout], "dims", (2,)))
        if self.dims not in supported:
            fit = sorted(n for n, lay in LAYOUTS.items() if self.dims in getattr(lay, "dims", (2,)))
            raise IAGFError(f"layout {self.layout!r} supports dims {supported}, not {self.dims}; "
                            f"layouts with dims {self.dims}: {fit}")
        if self.dims == 3 and self.policy is PolicyKind.ACT:
            from iagf.policies.store import weights_available

            if not weights_available(self.dims):
                raise IAGFError(f"policy 'act' in {self.dims}-D needs the {self.dims}-D weights (act3, encoder3), "
                                "which are not installed: run `iagf-sa collect --dims 3` and "
                                "`iagf-sa train --dims 3`, or use policy='analytic'")

    @property
    def scenario(self) -> Scenario:
        return self.task.scenario
