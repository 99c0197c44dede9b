"""Cost of one 1 kHz tick, split into physics, controller, kinematics, field and decision.

Run: ``python -m benchmarks.tick [--ticks 5000] [--decisions 300] [--json FILE]`` from the
repository root (figures and the machines they came from: ``benchmarks/README.md``).
Prints median and p99 [µs], per call and amortized per 1 ms tick, of:

* physics: ``mj_step1 + mj_step2`` (every tick);
* controller: the command's checks + operational-space torques in one compiled call, including
  MuJoCo's Jacobian and inertia solve, as ``SimArm._tick_xy`` runs them (every tick);
* kinematics: m(q) as the decision step gets it, ``SimArm.manipulability`` (MuJoCo's TCP
  Jacobian and one compiled determinant, once per decision step, 1/policy_rate s);
* field: ẋ_d, the reference, IntGF + SinGF + fusion along v_h and the gains of one decision
  step, the compiled part of the decision step's call that follows the decision loop
  (:func:`iagf.trial.guide_kernel.guide`, called alone; once per decision step);
* decision: the decision step (the arm's read, 3 ACT policies + encoder + posterior + blending,
  the field's part above, one thread; ``Trial._read_and_decide``, one compiled call);
* ``SimArm._tick_xy`` as a whole (what ``Trial.tick`` calls);
* the whole IAGF-SA tick of a moving IAGF-SA trial (ACT policies), the decision step amortised
  over its period, as a ratio to the physics floor: stepped by ``Trial.run`` as the headless
  driver steps it (the target: ≤ 1.6×), and by one ``Trial.tick`` call per tick as a served
  session's loop does.

Each figure is printed next to its ratio to the physics floor, the bare ``mj_step1 + mj_step2``
of the same scene measured in the same run (for the whole tick: on a copy of the trial's own
MuJoCo data, in blocks interleaved with the trial's), and the CPU model is printed with them:
machines of this kind differ by 2× and more, the ratios much less.

Clock: ``time.perf_counter`` around each part (the machine may be shared; medians are robust).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import mujoco
import numpy as np

from iagf.config import IAGFConfig
from iagf.policies.kind import PolicyKind
from iagf.sim.arm import SimArm


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; ``platform.processor()`` where there is none)."""
    import platform

    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _med_p99(t) -> dict:
    t = np.asarray(t) * 1e6
    return {"median_us": float(np.median(t)), "p99_us": float(np.percentile(t, 99))}


def _arm_parts(n: int) -> dict:
    arm = SimArm(seed=None)
    m, d, ctl = arm.model, arm.data, arm.controller
    x0 = arm.x
    clock = time.perf_counter
    phys, ctrl, kin, total = [], [], [], []
    for i in range(n):
        x_d = x0 + np.array([0.05 * np.sin(i * 1e-3), 0.05 * (1 - np.cos(i * 1e-3))])
        v = np.array([0.05 * np.cos(i * 1e-3), 0.05 * np.sin(i * 1e-3)])
        xd0, xd1, vd0, vd1 = *x_d.tolist(), *v.tolist()
        t0 = clock()
        mujoco.mj_step1(m, d)
        t1 = clock()
        ctl._compute_xy(d, xd0, xd1, vd0, vd1, 0.0, 0.0, True)  # checked, as SimArm._tick_xy does
        t2 = clock()
        mujoco.mj_step2(m, d)
        arm._synced = False
        arm._sync()  # the kinematics the decision step has computed for x before it asks m(q)
        t3 = clock()
        arm.manipulability()
        t4 = clock()
        phys.append((t1 - t0) + (t3 - t2))
        ctrl.append(t2 - t1)
        kin.append(t4 - t3)
    arm.reset(None)
    for i in range(n):
        x_d = x0 + np.array([0.05 * np.sin(i * 1e-3), 0.05 * (1 - np.cos(i * 1e-3))])
        v = np.array([0.05 * np.cos(i * 1e-3), 0.05 * np.sin(i * 1e-3)])
        xd0, xd1, vd0, vd1 = *x_d.tolist(), *v.tolist()
        t0 = clock()
        arm._tick_xy(xd0, xd1, vd0, vd1, 0.0, 0.0)
        total.append(clock() - t0)
    return {"physics": _med_p99(phys), "controller": _med_p99(ctrl), "kinematics": _med_p99(kin),
            "physics+controller": _med_p99(np.add(phys, ctrl)), "simarm_tick": _med_p99(total)}


def _field_and_decision(n: int) -> dict:
    """Field evaluation and decision step of a moving IAGF-SA trial, per decision step (the
    decision step as the trial runs it: the arm's read, the decision loop and what the step makes
    of its output, ``Trial._read_and_decide``, one compiled call).

    The field is :func:`iagf.trial.guide_kernel.guide` (ẋ_d, the reference, IntGF, SinGF and
    their fusion along v_h, the gains: the part of that call after the decision loop), called
    alone on each decision step's own inputs right after the step."""
    from threadpoolctl import threadpool_limits

    from iagf.command import HumanCommand
    from iagf.decision_kernel import O_A_SA, O_C, O_SIM_ENC, O_V_R_I
    from iagf.trial import Trial, TrialSpec
    from iagf.trial.guide_kernel import R_SIZE, guide

    threadpool_limits(1)  # one BLAS thread: the runtime needs no torch
    fields, decisions = [], []
    clock = time.perf_counter
    R = np.empty(R_SIZE)

    def new_trial() -> Trial:
        trial = Trial(TrialSpec(method="IAGF-SA", task="A->C", seed=1, policy=PolicyKind.ACT))
        orig_step = trial._read_and_decide

        def timed_step(v_h, grasping):
            m_prev, xp = trial._m_prev, trial._x_prev_decision
            t0 = clock()
            r = orig_step(v_h, grasping)
            decisions.append(clock() - t0)
            x, m, _, _, out, _ = r
            dec = np.zeros(O_SIM_ENC + 2 * len(out.posterior))
            dec[O_A_SA:O_A_SA + 2], dec[O_C], dec[O_V_R_I:O_V_R_I + 2] = out.a_SA, out.C, out.v_r_I
            args = (trial._guide_params, float(x[0]), float(x[1]), m, float(v_h[0]), float(v_h[1]), grasping,
                    dec, m_prev, xp[0], xp[1], R)
            t0 = clock()
            guide(*args)
            fields.append(clock() - t0)
            return r

        trial._read_and_decide = timed_step
        return trial

    trial = new_trial()
    k = 0
    while len(decisions) < n and not trial.done:
        ph = 2 * np.pi * k * trial.dt / 8.0
        trial.set_command(HumanCommand(v=np.array([0.12 * np.cos(ph), 0.12 * np.sin(ph)]), grasp=False))
        trial.tick()
        k += 1
        if trial.t > 30:
            trial = new_trial()
    return {"field": _med_p99(fields), "decision": _med_p99(decisions), "decisions": len(decisions)}


def whole_tick(ticks: int = 20000, block: int = 50, *, interleave: bool = False) -> dict:
    """A moving IAGF-SA trial (ACT) per tick, decision step amortised, two ways, against the
    bare physics step of the same scene: per tick [µs] and the ratios.

    * ``tick``: one ``Trial.tick`` call per tick (the served session's 1 kHz loop);
    * ``run``: ``Trial.run`` up to the operator's next act (the headless driver,
      ``iagf.simulate.run_trial``), which steps the stretches between decision steps in one call.

    Both trials run under the same command (a slow circle at 0.12 m/s, set at the operator's
    ~60 Hz; the commands are made before the clocks start, so the operator's own arithmetic is
    not counted as the tick's, while ``Trial.set_command`` is) in blocks of ``block`` ticks
    (one decision period); after each block a copy of that
    trial's MuJoCo data is stepped ``block`` times bare (``mj_step1 + mj_step2``), so both
    clocks see the same scene, contacts and machine state. Each way's decision steps are timed
    on a trial of their own (a quarter as many blocks after the ratio's): timing them inside the
    trial whose ratio is taken would add the timer's own cost, ~0.05× of the floor, to the ratio.
    The two ways run one after the other,
    one trial in the process at a time, as the headless driver and a session's loop process
    run them; ``interleave`` alternates the two trials block by block instead (each block then
    starts on caches the other trial has just used, which neither driver does: its decision
    steps cost ~1.5× more). Medians over blocks; ``ratio`` is the
    median of the per-block ratios, ``ratio_cpu`` the same on this thread's CPU time
    (``time.thread_time``: a block that lost the core to another job counts only its own work).
    """
    from threadpoolctl import threadpool_limits

    from iagf.command import HumanCommand
    from iagf.trial import Trial, TrialSpec

    threadpool_limits(1)
    spec = TrialSpec(method="IAGF-SA", task="A->C", seed=1, policy=PolicyKind.ACT, timeout_s=1e6)
    clock, cpu = time.perf_counter, time.thread_time
    every = 17  # the operator's ~60 Hz

    def command(k: int) -> HumanCommand:
        ph = 2 * np.pi * k * 1e-3 / 8.0
        return HumanCommand(v=np.array([0.12 * np.cos(ph), 0.12 * np.sin(ph)]), grasp=False)

    blocks = max(1, ticks // block)
    timed_blocks = max(1, blocks // 4)
    # the operator's commands at ticks 0, every, 2·every, … of the longest run (a way's blocks)
    commands = [command(k) for k in range(0, (blocks + timed_blocks) * block + every, every)]

    def by_tick(trial, k):
        for _ in range(block):
            if k % every == 0:
                trial.set_command(commands[k // every])
            trial.tick()
            k += 1
        return k

    def by_run(trial, k):
        end = k + block
        while k < end:
            if k % every == 0:
                trial.set_command(commands[k // every])
            k += trial.run(min(every - k % every, end - k))
        return k

    def new_run(timed: bool) -> dict:
        r = {"trial": Trial(spec), "k": 0, "tick": [], "floor": [], "cpu": [], "decide": [],
             "decide_share": []}
        if timed:  # the decision steps' own time (the wrapper costs the tick ~0.05× itself)
            def timed_decide(inner=r["trial"]._decide, sink=r["decide"]):
                t0 = clock()
                inner()
                sink.append(clock() - t0)
            r["trial"]._decide = timed_decide
        return r

    out = {}
    names = ("run", "tick")
    drive = {"tick": by_tick, "run": by_run}
    runs = {}
    # each block's (way, timed): a way's untimed blocks (its ratio) then its timed ones (its
    # decision steps), alternated way by way or one way after the other
    phases = ((False, blocks), (True, timed_blocks))
    order = ([(n, t) for t, nb in phases for _ in range(nb) for n in names] if interleave else
             [(n, t) for n in names for t, nb in phases for _ in range(nb)])
    for key in order:
        if key not in runs:
            if not interleave:  # one trial in the process at a time: the other's is let go
                for done in runs.values():
                    done.pop("trial", None)
                    done.pop("bare", None)
            runs[key] = new_run(key[1])
        r = runs[key]
        trial = r["trial"]
        m = trial.arm.model
        bare = r.get("bare")
        if bare is None:  # one MjData per trial: making one per block would flush the caches
            bare = r["bare"] = mujoco.MjData(m)
        decided = len(r["decide"])
        c0, t0 = cpu(), clock()
        r["k"] = drive[key[0]](trial, r["k"])
        t1, c1 = clock(), cpu()
        in_block = sum(r["decide"][decided:])
        mujoco.mj_copyData(bare, m, trial.arm.data)
        c2, t2 = cpu(), clock()
        for _ in range(block):
            mujoco.mj_step1(m, bare)
            mujoco.mj_step2(m, bare)
        t3, c3 = clock(), cpu()
        r["tick"].append((t1 - t0) / block * 1e6)
        r["floor"].append((t3 - t2) / block * 1e6)
        r["decide_share"].append(in_block / (t3 - t2))
        if c3 > c2:
            r["cpu"].append((c1 - c0) / (c3 - c2))
    for name in names:
        r, rt = runs[(name, False)], runs[(name, True)]
        tick_us, floor_us = np.array(r["tick"]), np.array(r["floor"])
        out[name] = {"tick_us": float(np.median(tick_us)), "floor_us": float(np.median(floor_us)),
                     "ratio": float(np.median(tick_us / floor_us)),
                     "ratio_cpu": float(np.median(r["cpu"])) if r["cpu"] else float("nan"),
                     "decision_us": float(np.median(rt["decide"])) * 1e6,
                     "decision_ratio": float(np.median(rt["decide_share"])),
                     "blocks": len(tick_us), "block": block, "timed_blocks": len(rt["tick"])}
    return out


def measure(ticks: int = 5000, decisions: int = 300, *, interleave: bool = False) -> dict:
    """All parts, per call and amortized per 1 ms tick (decision-rate parts ÷ ticks/decision)."""
    cfg = IAGFConfig()
    per_decision = int(round(cfg.policy_period / 1e-3))
    arm = _arm_parts(ticks)
    fd = _field_and_decision(decisions)
    amort = {
        "physics_us": arm["physics"]["median_us"],
        "controller_us": arm["controller"]["median_us"],
        "kinematics_us": arm["kinematics"]["median_us"] / per_decision,
        "field_us": fd["field"]["median_us"] / per_decision,
        "decision_us": fd["decision"]["median_us"] / per_decision,
    }
    amort["sum_us"] = sum(amort.values())
    floor = amort["physics_us"]
    ratios = {k.replace("_us", ""): v / floor for k, v in amort.items()}
    ratios["simarm_tick"] = arm["simarm_tick"]["median_us"] / floor
    whole = whole_tick(4 * ticks, per_decision, interleave=interleave)
    return {"cpu": cpu_model(), "per_call": {**arm, "field": fd["field"], "decision": fd["decision"]},
            "ticks_per_decision": per_decision, "amortized_per_tick": amort,
            "ratio_to_physics": ratios, "whole_tick": whole}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ticks", type=int, default=5000)
    ap.add_argument("--decisions", type=int, default=300)
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    ap.add_argument("--interleave", action="store_true",
                    help="the whole tick's two ways alternated block by block in one process (whole_tick)")
    a = ap.parse_args(argv)
    r = measure(a.ticks, a.decisions, interleave=a.interleave)
    print(f"CPU: {r['cpu']}")
    print(f"1 kHz tick, {a.ticks} ticks; decision-rate parts every {r['ticks_per_decision']} ticks; "
          f"× = per tick / the physics floor (mj_step1+2) of this run")
    print(f"{'part':<24s} {'per call median':>16s} {'p99':>10s} {'per tick':>10s} {'× floor':>8s}")
    pc, am, rt = r["per_call"], r["amortized_per_tick"], r["ratio_to_physics"]
    for name, key in (("physics", "physics"), ("controller", "controller"), ("kinematics m(q)", "kinematics"),
                      ("field", "field"), ("decision step", "decision")):
        print(f"{name:<24s} {pc[key]['median_us']:13.1f} µs {pc[key]['p99_us']:7.1f} µs {am[key + '_us']:7.1f} µs "
              f"{rt[key]:7.2f}×")
    print(f"{'sum per tick':<24s} {'':>16s} {'':>10s} {am['sum_us']:7.1f} µs {rt['sum']:7.2f}×")
    print(f"{'SimArm._tick_xy (whole)':<24s} {pc['simarm_tick']['median_us']:13.1f} µs {pc['simarm_tick']['p99_us']:7.1f} µs "
          f"{pc['simarm_tick']['median_us']:7.1f} µs {rt['simarm_tick']:7.2f}×")
    for key, label, note in (("run", "IAGF-SA Trial.run", "the headless driver; target ≤ 1.6×"),
                             ("tick", "IAGF-SA Trial.tick", "one call per tick, the served loop")):
        w = r["whole_tick"][key]
        print(f"{label:<24s} {'':>16s} {'':>10s} {w['tick_us']:7.1f} µs {w['ratio']:7.2f}×  "
              f"({note}; decision amortised; floor {w['floor_us']:.1f} µs on the trial's own scene, "
              f"{w['blocks']} blocks{', interleaved' if a.interleave else ''})")
        print(f"{'  on thread CPU time':<24s} {'':>16s} {'':>10s} {'':>10s} {w['ratio_cpu']:7.2f}×")
        print(f"{'  its decision steps':<24s} {w['decision_us']:13.1f} µs {'':>10s} {'':>10s} "
              f"{w['decision_ratio']:7.2f}×  (Trial._decide, timed in a trial of its own: {w['timed_blocks']} blocks)")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(r, f, indent=2)
    return r


if __name__ == "__main__":
    main(sys.argv[1:])
