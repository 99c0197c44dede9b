"""Cost of one 1 kHz tick of SimArm, split into physics, kinematics and controller.

Run: ``python -m benchmarks.tick`` from the repository root. Prints median and p99 [µs] of:
physics (mj_step1 + mj_step2), controller (command validation + operational-space torques,
including MuJoCo's Jacobian and inertia solve), kinematics (pinocchio m(q) — done at the
decision rate in the product, shown per call for comparison), and the whole ``SimArm.tick``.
GUIDE §3 puts the physics + kinematics floor near 35 µs on this machine kind.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from iagf.sim.arm import SimArm
from iagf.sim.controller import validate_command

N = 5000


def _stats(name: str, t: np.ndarray) -> None:
    t = np.asarray(t) * 1e6
    print(f"{name:<34s} median {np.median(t):7.1f} µs   p99 {np.percentile(t, 99):7.1f} µs")


def main() -> None:
    arm = SimArm(seed=None)
    m, d, ctl = arm.model, arm.data, arm.controller
    x0 = arm.x
    clock = time.perf_counter
    phys, ctrl, kin, total = [], [], [], []
    for i in range(N):
        x_d = x0 + np.array([0.05 * np.sin(i * 1e-3), 0.05 * (1 - np.cos(i * 1e-3))])
        v = np.array([0.05 * np.cos(i * 1e-3), 0.05 * np.sin(i * 1e-3)])
        t0 = clock()
        mujoco.mj_step1(m, d)
        t1 = clock()
        xd, vd, fc = validate_command(x_d, v, np.zeros(2), arm.limits)
        ctl.compute(d, xd, vd, fc)
        t2 = clock()
        mujoco.mj_step2(m, d)
        t3 = clock()
        arm.kinematics.manipulability(d.qpos[:7])
        t4 = clock()
        phys.append((t1 - t0) + (t3 - t2))
        ctrl.append(t2 - t1)
        kin.append(t4 - t3)
    arm.reset(None)
    for i in range(N):
        x_d = x0 + np.array([0.05 * np.sin(i * 1e-3), 0.05 * (1 - np.cos(i * 1e-3))])
        v = np.array([0.05 * np.cos(i * 1e-3), 0.05 * np.sin(i * 1e-3)])
        t0 = clock()
        arm.tick(x_d, v, np.zeros(2))
        total.append(clock() - t0)
    print(f"SimArm tick, {N} ticks (nv={m.nv}, 3 items resting on the desk)")
    _stats("physics (mj_step1 + mj_step2)", phys)
    _stats("controller (validate + OSC)", ctrl)
    _stats("kinematics (pinocchio m(q))", kin)
    _stats("physics + controller", np.add(phys, ctrl))
    _stats("SimArm.tick total", total)
    print("floor (GUIDE §3, physics + kinematics) ≈ 35 µs; 20× real time needs ≲ 50 µs")


if __name__ == "__main__":
    main()
