"""Peer: robosuite's Panda "Lift" with its operational-space controller, against our arm.

    python -m benchmarks.peer_robosuite [--seconds 10] [--peer-seconds 10] [--rounds 5] [--json FILE]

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
the policies are left out; ``run_trial``'s ``on_start``), after a short warm-up trial (the first
trial of a process also loads the compiled kernels and the policies' weights).

The two are measured in alternation, in ``--rounds`` rounds, each round one segment of each run
(ours: ``--seconds`` simulated seconds of the hold, then a trial of ``--seconds``; robosuite:
``--peer-seconds`` of each of its two configurations, each the same episode (robosuite seeded,
its generator rewound) from its ``reset`` and five warm-up steps, in processes set up once and
kept between rounds), so that every ratio compares
times taken within a few seconds of each other: on a shared host whose speed drifts over
seconds to minutes, one run of each in turn read the main ratio 4.4× and 6.0× an hour apart.
Each ratio is the median of its rounds' ratios (its range printed beside it).

Ratios are robosuite's wall (and CPU) time over ours; > 1 means robosuite is slower.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import queue
import statistics
import subprocess
import sys
import tempfile
import threading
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
timestep = float(sys.argv[1])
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
                     horizon=10**9, ignore_done=True, seed=0)
episode = env.rng.bit_generator.state  # every segment the same episode: cube placement, arm noise
a = np.zeros(env.action_dim)
print(json.dumps({"robosuite": robosuite.__version__, "mujoco": __import__("mujoco").__version__,
                  "controller": ctl, "timestep": env.model_timestep, "control_freq": env.control_freq}),
      flush=True)
for line in sys.stdin:  # one timed segment of this many simulated seconds per line, until EOF,
    env.rng.bit_generator.state = episode  # each the same episode from its reset and five warm-up
    env.reset()                            # steps (the cost per simulated second drifts over a
    for _ in range(5):                     # long hold, and differs from one random episode to
        env.step(a)                        # the next: 101-163 ms at 2 ms physics)
    steps = int(round(float(line) * env.control_freq))
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        env.step(a)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    sim_s = steps / env.control_freq
    print(json.dumps({"sim_s": sim_s, "wall_s": wall, "cpu_s": cpu, "wall_per_sim_s": wall / sim_s,
                      "cpu_per_sim_s": cpu / sim_s}), flush=True)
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


class RobosuiteRun:
    """One robosuite Lift configuration (``timestep`` [s], 0: its default) in a process of its
    own venv, set up once; :meth:`segment` times a stretch of it. Its stdout is read line by line
    on a thread (lines that are not JSON, robosuite's own messages, are skipped), its stderr
    kept in a file for the error message."""

    def __init__(self, py: Path, timestep: float, timeout: float = 300.0) -> None:
        env = dict(os.environ, MUJOCO_GL="disable", OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
        env.pop("PYTHONPATH", None)
        self.timeout = timeout
        self._err = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen([str(py), "-c", CHILD, str(timestep)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self._err, text=True,
                                     env=env, cwd="/tmp")
        self._lines: queue.Queue[str] = queue.Queue()
        self._failed: dict | None = None  # the error once the process has ended or gone silent
        threading.Thread(target=self._read, daemon=True).start()
        self.info = self._reply()  # robosuite's and MuJoCo's versions, the controller, the rates

    def _read(self) -> None:
        for line in self.proc.stdout:
            self._lines.put(line)
        self._lines.put("")  # EOF: the process has ended

    def _reply(self) -> dict:
        """The child's next JSON line as a dict, or {"error": why} (it ended, or said nothing in
        time; then the same error for every later call, at once)."""
        if self._failed is not None:
            return self._failed
        deadline = time.monotonic() + self.timeout
        while True:
            try:
                line = self._lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                line, why = "", f"no answer within {self.timeout:.0f} s"
            else:
                why = "its process ended"
            if line.startswith("{"):
                return json.loads(line)
            if not line:
                self.proc.kill()
                self.proc.wait(timeout=30)
                self._err.seek(0)
                err = self._err.read().strip().splitlines()
                self._failed = {"error": "robosuite run failed: " + (" | ".join(err[-5:]) if err else why)}
                return self._failed

    def segment(self, seconds: float) -> dict:
        """Wall and CPU time of ``seconds`` simulated seconds (zero actions: hold)."""
        if self._failed is None:
            try:
                self.proc.stdin.write(f"{seconds}\n")
                self.proc.stdin.flush()
            except OSError:  # its process has ended: _reply says how
                pass
        return self._reply()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.close()
            self.proc.wait(timeout=30)
        self._err.close()


class Ours:
    """Our side, set up and warmed once (the arm, the compiled kernels, the policies' weights);
    :meth:`segment` times ``seconds`` simulated seconds of each of our two runs."""

    def __init__(self) -> None:
        import torch

        torch.set_num_threads(1)
        from iagf.policies.kind import PolicyKind
        from iagf.sim.arm import SimArm
        from iagf.simulate import run_trial
        from iagf.trial import TrialSpec

        self._run_trial, self._spec, self._act = run_trial, TrialSpec, PolicyKind.ACT
        self.arm = SimArm(seed=0)
        self.arm.hold(100)
        run_trial(TrialSpec(method="IAGF-SA", task="B", seed=0, timeout_s=0.5, policy=PolicyKind.ACT))  # warm-up

    def segment(self, seconds: float) -> dict:
        """``arm_hold``: ``SimArm.hold`` over ``seconds``; ``iagf_sa_trial``: an IAGF-SA trial (A→C,
        seed 100: the same trial every round) of up to ``seconds``, from just before its first
        tick."""
        n = int(round(seconds / self.arm.model.opt.timestep))
        t0, c0 = time.perf_counter(), time.process_time()
        self.arm.hold(n)
        hold = {"sim_s": seconds, "wall_per_sim_s": (time.perf_counter() - t0) / seconds,
                "cpu_per_sim_s": (time.process_time() - c0) / seconds}
        spec = self._spec(method="IAGF-SA", task="A->C", seed=100, timeout_s=seconds, policy=self._act)
        start: list[tuple[float, float, float]] = []  # clocks and sim time before the first tick

        def first_tick(trial) -> None:
            start.append((time.perf_counter(), time.process_time(), trial.t))

        tr = self._run_trial(spec, on_start=first_tick).trial  # stepped as the headless driver steps it
        t1, c1 = time.perf_counter(), time.process_time()
        t0, c0, sim0 = start[0]
        sim = tr.t - sim0
        trial = {"sim_s": sim, "wall_per_sim_s": (t1 - t0) / sim, "cpu_per_sim_s": (c1 - c0) / sim,
                 "outcome": str(tr.outcome)}
        return {"arm_hold": hold, "iagf_sa_trial": trial}


#: robosuite's two configurations: (name, timestep [s]; 0: its default, 2 ms).
CONFIGURATIONS = (("default_500Hz", 0.0), ("physics_1kHz", 0.001))

#: Each ratio: (name, robosuite's configuration, our run, the time both are read on).
RATIOS = (("ratio_wall", "default_500Hz", "iagf_sa_trial", "wall_per_sim_s"),
          ("ratio_cpu", "default_500Hz", "iagf_sa_trial", "cpu_per_sim_s"),
          ("ratio_wall_vs_arm", "default_500Hz", "arm_hold", "wall_per_sim_s"),
          ("ratio_wall_1kHz_vs_arm", "physics_1kHz", "arm_hold", "wall_per_sim_s"),
          ("ratio_wall_1kHz_vs_trial", "physics_1kHz", "iagf_sa_trial", "wall_per_sim_s"))


def _median_of(segments: list[dict]) -> dict:
    """The median of each time over the rounds' segments (sim seconds summed)."""
    return {"sim_s": sum(g["sim_s"] for g in segments),
            **{k: statistics.median(g[k] for g in segments) for k in ("wall_per_sim_s", "cpu_per_sim_s")}}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="our simulated seconds per round and run")
    ap.add_argument("--peer-seconds", type=float, default=10.0,
                    help="robosuite's simulated seconds per round and configuration")
    ap.add_argument("--rounds", type=int, default=5, help="rounds, each a segment of every run in turn")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if not (0 < a.seconds < math.inf and 0 < a.peer_seconds < math.inf and a.rounds >= 1):
        ap.error(f"need finite --seconds > 0 and --peer-seconds > 0, and --rounds >= 1; got "
                 f"{a.seconds}, {a.peer_seconds}, {a.rounds}")
    res: dict = {"seconds": a.seconds, "peer_seconds": a.peer_seconds, "rounds": a.rounds}
    py, why = ensure_venv()
    ours = Ours()
    peers: dict[str, RobosuiteRun] = {}
    if py is None:
        res["unavailable"] = why
    else:
        for key, ts in CONFIGURATIONS:
            run = RobosuiteRun(py, ts)
            res[key] = run.info  # its versions, controller and rates, or the error
            if "error" in run.info:
                print(f"robosuite ({key}): {run.info['error']}")
            else:
                peers[key] = run
    rounds: list[dict] = []
    for _ in range(a.rounds):  # every run once per round, the rounds one after the other
        r = {"ours": ours.segment(a.seconds)}
        for key, run in list(peers.items()):
            g = run.segment(a.peer_seconds)
            if "error" in g:  # that configuration's figures are dropped, the error kept
                res[key] = g
                print(f"robosuite ({key}): {g['error']}")
                run.close()
                del peers[key]
            else:
                r[key] = g
        for name, key, mine, t in RATIOS:
            if key in r:
                r[name] = r[key][t] / r["ours"][mine][t]
        rounds.append(r)
    for run in peers.values():
        run.close()
    res["by_round"] = rounds
    res["ours"] = {k: _median_of([r["ours"][k] for r in rounds]) for k in ("arm_hold", "iagf_sa_trial")}
    o = res["ours"]
    print(f"ours, median of {a.rounds} rounds: SimArm.hold (1 kHz physics + OSC) "
          f"{o['arm_hold']['wall_per_sim_s'] * 1e3:.0f} ms wall per sim s; IAGF-SA trial (ACT, fields, "
          f"operator) {o['iagf_sa_trial']['wall_per_sim_s'] * 1e3:.0f} ms")
    if py is None:
        print(f"robosuite peer unavailable: {why}")
    for key in peers:  # the configurations that ran every round
        c = res[key] = {**res[key], **_median_of([g[key] for g in rounds])}
        print(f"robosuite {c['robosuite']} (MuJoCo {c['mujoco']}) Lift, {c['controller']}, timestep "
              f"{c['timestep'] * 1e3:.0f} ms, control {c['control_freq']:.0f} Hz: "
              f"{c['wall_per_sim_s'] * 1e3:.0f} ms wall per sim s (median of {a.rounds} rounds)")
    for name, key, *_ in RATIOS:
        values = [g[name] for g in rounds if name in g]
        if key in peers and len(values) == a.rounds:
            res[name] = statistics.median(values)
            res[name + "_range"] = [min(values), max(values)]
    for name in ("ratio_wall", "ratio_wall_vs_arm", "ratio_wall_1kHz_vs_arm", "ratio_wall_1kHz_vs_trial"):
        if name in res:
            lo, hi = res[name + "_range"]
            print(f"  {name}: robosuite / ours = {res[name]:.2f} (median of the rounds' ratios, "
                  f"{lo:.2f}–{hi:.2f})")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    main(sys.argv[1:])
