"""Peer: robosuite's Panda "Lift" with its operational-space controller, against our arm.

    python -m benchmarks.peer_robosuite [--seconds 10] [--json FILE]

robosuite pins its own MuJoCo, so it lives in its own virtual environment,
``.bench-venv-robosuite/`` (gitignored), created here on first use with ``python3.11 -m venv``
and ``pip install robosuite``. If that fails the output says exactly why and the benchmark
still exits 0.

What is compared, per simulated second, headless (no renderer, no offscreen renderer, no
camera observations), one thread each:

* robosuite Lift, Panda, its default composite controller (arm: OSC_POSE), zero actions
  (hold), as configured by default: 500 Hz physics (timestep 2 ms), OSC torques recomputed
  every physics step, 20 Hz control (policy) rate;
* the same with robosuite's timestep set to 1 ms (``macros.SIMULATION_TIMESTEP``), i.e. 1 kHz
  physics + OSC like ours;
* ours, like for like: ``SimArm.hold`` (1 kHz physics + our operational-space controller);
* ours, the whole product: an IAGF-SA trial with the learned policies, the fields and the
  simulated operator (:func:`iagf.simulate.run_trial`).

Like for like with robosuite's clock, which starts after ``make``, ``reset`` and five warm-up
steps: ours starts just before the trial's first tick (building the scene, the IK and loading
the policies are left out; ``run_trial``'s ``on_start``), after a short warm-up trial (the first trial of a process also loads
the compiled kernels and the policies' weights).

Ratios are robosuite's wall (and CPU) time over ours; > 1 means robosuite is slower.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

#: robosuite 1.5.x asserts on MuJoCo 4 joint types (binding_utils.get_joint_qpos_addr); it was released
#: against MuJoCo 3.3, so the venv pins that.
PIP_SPEC = ["robosuite", "mujoco>=3.3,<3.4"]
VENV = Path(__file__).resolve().parent.parent / ".bench-venv-robosuite"

CHILD = r"""
import json, sys, time, os
os.environ.setdefault("MUJOCO_GL", "disable")
import numpy as np
import robosuite
from robosuite import macros
seconds, timestep = float(sys.argv[1]), float(sys.argv[2])
if timestep > 0:
    macros.SIMULATION_TIMESTEP = timestep
try:
    from robosuite.controllers import load_composite_controller_config
    cfg = load_composite_controller_config(controller="BASIC", robot="Panda")
    ctl = "BASIC composite (arm: OSC_POSE)"
except ImportError:
    from robosuite.controllers import load_controller_config
    cfg = load_controller_config(default_controller="OSC_POSE")
    ctl = "OSC_POSE"
env = robosuite.make("Lift", robots="Panda", controller_configs=cfg, has_renderer=False,
                     has_offscreen_renderer=False, use_camera_obs=False, control_freq=20,
                     horizon=10**9, ignore_done=True)
env.reset()
a = np.zeros(env.action_dim)
for _ in range(5):
    env.step(a)
steps = int(round(seconds * env.control_freq))
t0, c0 = time.perf_counter(), time.process_time()
for _ in range(steps):
    env.step(a)
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
sim_s = steps / env.control_freq
print(json.dumps({"robosuite": robosuite.__version__, "mujoco": __import__("mujoco").__version__,
                  "controller": ctl, "timestep": env.model_timestep, "control_freq": env.control_freq,
                  "sim_s": sim_s, "wall_s": wall, "cpu_s": cpu,
                  "wall_per_sim_s": wall / sim_s, "cpu_per_sim_s": cpu / sim_s}))
"""


def ensure_venv(timeout: float = 420.0) -> tuple[Path | None, str | None]:
    """The venv's python, installing robosuite on first use; (None, reason) if impossible."""
    py = VENV / "bin" / "python"
    check = "import robosuite, mujoco; assert int(mujoco.__version__.split('.')[0]) < 4"
    ok = py.exists() and subprocess.run([str(py), "-c", check], capture_output=True,
                                        env=dict(os.environ, MUJOCO_GL="disable")).returncode == 0
    if ok:
        return py, None
    try:
        if not py.exists():
            subprocess.run(["python3.11", "-m", "venv", str(VENV)], check=True, capture_output=True, timeout=120)
        p = subprocess.run([str(py), "-m", "pip", "install", "--quiet", *PIP_SPEC], capture_output=True,
                           text=True, timeout=timeout)
    except FileNotFoundError as exc:
        return None, f"cannot create the venv: {exc}"
    except subprocess.CalledProcessError as exc:
        return None, f"python3.11 -m venv failed: {exc.stderr!r}"
    except subprocess.TimeoutExpired:
        return None, f"pip install robosuite did not finish within {timeout:.0f} s"
    if p.returncode != 0:
        lines = [ln for ln in p.stderr.splitlines() if "ignored: it is neither" not in ln]
        return None, "pip install robosuite failed: " + " | ".join(lines[-6:])
    return py, None


def robosuite_run(py: Path, seconds: float, timestep: float) -> dict:
    env = dict(os.environ, MUJOCO_GL="disable", OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    env.pop("PYTHONPATH", None)
    try:
        p = subprocess.run([str(py), "-c", CHILD, str(seconds), str(timestep)], capture_output=True, text=True,
                           timeout=300, env=env, cwd="/tmp")
    except (OSError, subprocess.TimeoutExpired) as exc:
        return {"error": f"robosuite run failed: {exc}"}
    if p.returncode != 0:
        return {"error": "robosuite run failed: " + " | ".join(p.stderr.strip().splitlines()[-5:])}
    return json.loads(p.stdout.strip().splitlines()[-1])


def ours(seconds: float) -> dict:
    import torch

    torch.set_num_threads(1)
    from iagf.policies.kind import PolicyKind
    from iagf.sim.arm import SimArm
    from iagf.simulate import run_trial
    from iagf.trial import TrialSpec

    arm = SimArm(seed=0)
    n = int(round(seconds / arm.model.opt.timestep))
    arm.hold(100)
    t0, c0 = time.perf_counter(), time.process_time()
    arm.hold(n)
    hold = {"sim_s": seconds, "wall_per_sim_s": (time.perf_counter() - t0) / seconds,
            "cpu_per_sim_s": (time.process_time() - c0) / seconds}
    run_trial(TrialSpec(method="IAGF-SA", task="B", seed=0, timeout_s=0.5, policy=PolicyKind.ACT))  # warm-up
    spec = TrialSpec(method="IAGF-SA", task="A->C", seed=100, timeout_s=seconds, policy=PolicyKind.ACT)
    start: list[tuple[float, float, float]] = []  # clocks and sim time before the first tick

    def first_tick(trial) -> None:
        start.append((time.perf_counter(), time.process_time(), trial.t))

    tr = run_trial(spec, on_start=first_tick).trial  # stepped as the headless driver steps it
    t1, c1 = time.perf_counter(), time.process_time()
    t0, c0, sim0 = start[0]
    sim = tr.t - sim0
    trial = {"sim_s": sim, "wall_per_sim_s": (t1 - t0) / sim, "cpu_per_sim_s": (c1 - c0) / sim,
             "outcome": tr.outcome}
    return {"arm_hold": hold, "iagf_sa_trial": trial}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    res: dict = {"seconds": a.seconds}
    py, why = ensure_venv()
    res["ours"] = ours(a.seconds)
    o = res["ours"]
    print(f"ours: SimArm.hold (1 kHz physics + OSC) {o['arm_hold']['wall_per_sim_s'] * 1e3:.0f} ms wall per sim s; "
          f"IAGF-SA trial (ACT, fields, operator) {o['iagf_sa_trial']['wall_per_sim_s'] * 1e3:.0f} ms")
    if py is None:
        res["unavailable"] = why
        print(f"robosuite peer unavailable: {why}")
    else:
        for key, ts in (("default_500Hz", 0.0), ("physics_1kHz", 0.001)):
            r = robosuite_run(py, a.seconds, ts)
            res[key] = r
            if "error" in r:
                print(f"robosuite ({key}): {r['error']}")
                continue
            print(f"robosuite {r['robosuite']} (MuJoCo {r['mujoco']}) Lift, {r['controller']}, timestep "
                  f"{r['timestep'] * 1e3:.0f} ms, control {r['control_freq']:.0f} Hz: "
                  f"{r['wall_per_sim_s'] * 1e3:.0f} ms wall per sim s")
        d, k = res.get("default_500Hz", {}), res.get("physics_1kHz", {})
        if "wall_per_sim_s" in d:
            res["ratio_wall"] = d["wall_per_sim_s"] / o["iagf_sa_trial"]["wall_per_sim_s"]
            res["ratio_cpu"] = d["cpu_per_sim_s"] / o["iagf_sa_trial"]["cpu_per_sim_s"]
            res["ratio_wall_vs_arm"] = d["wall_per_sim_s"] / o["arm_hold"]["wall_per_sim_s"]
        if "wall_per_sim_s" in k:
            res["ratio_wall_1kHz_vs_arm"] = k["wall_per_sim_s"] / o["arm_hold"]["wall_per_sim_s"]
            res["ratio_wall_1kHz_vs_trial"] = k["wall_per_sim_s"] / o["iagf_sa_trial"]["wall_per_sim_s"]
        for name in ("ratio_wall", "ratio_wall_vs_arm", "ratio_wall_1kHz_vs_arm", "ratio_wall_1kHz_vs_trial"):
            if name in res:
                print(f"  {name}: robosuite / ours = {res[name]:.2f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
