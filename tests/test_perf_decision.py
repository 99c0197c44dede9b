"""The compiled decision step gives what the paper's functions give on the same inputs.

:meth:`DecisionLoop.step` runs inference and blending in one compiled call
(:func:`iagf.decision_kernel.infer_and_blend`). ``ReferenceLoop`` below is the step written with
the validated public functions (encoder, update_posterior, confidence, robot_action, β, blend)
on 6-step deques (the paper's equations one call each); both loops run side by side on the same policies'
actions, through slow commands (no update), the windows' filling, a change of heading and a
reset, and must agree to 1e-12.
"""

import math
from collections import deque

import numpy as np
import pytest

from iagf.blending import beta_from_confidence, blend, robot_action
from iagf.config import IAGFConfig
from iagf.decision import DecisionLoop, DecisionOutput, make_decision
from iagf.errors import IAGFError
from iagf.inference import confidence, update_posterior
from iagf.policies.encoder import sim_dir
from iagf.policies.observation import PolicyObservation

ITEMS = np.array([[0.60, 0.25], [0.70, -0.05], [0.34, -0.22]])


class ReferenceLoop:
    """The decision step on the public, validated functions (module docstring)."""

    def __init__(self, encoder, config):
        self.encoder, self.config = encoder, config
        self.posterior = np.full(3, 1.0 / 3)
        self._human = deque(maxlen=config.window)
        self._robot = deque(maxlen=config.window)

    def _windows(self):
        n = self.config.window
        h, r = list(self._human), list(self._robot)
        h = [h[0]] * (n - len(h)) + h
        r = [r[0]] * (n - len(r)) + r
        return np.stack(h), np.stack(r, axis=1)

    def step(self, x, v, a_g):
        cfg = self.config
        tau = cfg.horizon
        u_g = (a_g - x) / tau
        a_h = x + tau * v
        s_enc, s_dir = np.zeros(3), np.zeros(3)
        updated = bool(math.sqrt(float(v @ v)) >= cfg.min_speed)
        if updated:
            self._human.append(v)
            self._robot.append(u_g)
            w_h, w_r = self._windows()
            s_enc = np.clip(self.encoder.sim_enc(w_h, w_r), -1.0, 1.0)
            s_dir = np.clip(sim_dir(v, u_g), -1.0, 1.0)
            self.posterior = update_posterior(self.posterior, s_enc, s_dir, gamma=cfg.gamma,
                                              switch_prob=cfg.switch_prob, eta=cfg.eta)
        g_star, C = confidence(self.posterior)
        a_r = robot_action(self.posterior, a_g)
        beta = beta_from_confidence(C, beta_max=cfg.beta_max, C0=cfg.beta_C0)
        a_SA = blend(a_h, a_r, beta=beta)
        d = a_g[g_star] - x
        n = math.sqrt(float(d @ d))
        v_r_I = d / n if n > 1e-9 else np.zeros(2)
        return DecisionOutput(self.posterior.copy(), g_star, C, beta, a_h, a_r, a_SA, a_g, v_r_I,
                              s_enc, s_dir, updated)


def _commands(n):
    """Slow starts (no update), a heading toward item A, a turn toward C, a pause."""
    for k in range(n):
        if k < 3 or 40 <= k < 44:
            yield np.array([0.004, -0.003])  # below min_speed
        elif k < 25:
            yield np.array([0.05, 0.14]) * (1 + 0.1 * math.sin(k))
        else:
            yield np.array([-0.12, -0.10])


@pytest.mark.parametrize("kind,config", [("act", IAGFConfig()), ("analytic", IAGFConfig()),
                                         ("act", IAGFConfig(switch_prob=0.0, eta=1.0, beta_C0=0.2))])
def test_compiled_step_equals_reference(kind, config):
    loop = make_decision(kind, config=config)
    ref = ReferenceLoop(loop.encoder, config)
    x = np.array([0.52, 0.0])
    seen_update = seen_hold = False
    for k, v in enumerate(_commands(60)):
        if k == 50:  # a new trial: both start again from the uniform prior and empty windows
            loop.reset()
            ref = ReferenceLoop(loop.encoder, config)
        obs = PolicyObservation.make(x, 0.2, 0.0, ITEMS)
        out = loop.step(obs, v)
        exp = ref.step(obs.x, v, out.a_g)  # the same policies' actions (they keep state)
        assert out.updated == exp.updated and out.g_star == exp.g_star
        seen_update |= out.updated
        seen_hold |= not out.updated
        for name in ("posterior", "a_h", "a_r", "a_SA", "v_r_I", "sim_enc", "sim_dir"):
            np.testing.assert_allclose(getattr(out, name), getattr(exp, name), rtol=0, atol=1e-12, err_msg=name)
        assert abs(out.C - exp.C) <= 1e-12 and abs(out.beta - exp.beta) <= 1e-12
        x = x + 0.05 * out.a_SA - 0.05 * x  # drift toward the blended action
    assert seen_update and seen_hold
    assert abs(loop.posterior.sum() - 1.0) < 1e-12


def test_outputs_are_the_callers_own():
    """Each output's arrays are fresh: a later step does not change an earlier output."""
    loop = make_decision("analytic")
    obs = PolicyObservation.make(np.array([0.52, 0.0]), 0.2, 0.0, ITEMS)
    first = loop.step(obs, np.array([0.05, 0.14]))
    kept = {k: np.array(getattr(first, k)) for k in ("posterior", "a_SA", "sim_enc", "sim_dir")}
    loop.step(obs, np.array([-0.12, -0.10]))
    for k, v in kept.items():
        np.testing.assert_array_equal(getattr(first, k), v)


def test_bad_command_changes_nothing():
    loop = make_decision("analytic")
    obs = PolicyObservation.make(np.array([0.52, 0.0]), 0.2, 0.0, ITEMS)
    loop.step(obs, np.array([0.05, 0.14]))
    post, win, count = loop.posterior.copy(), loop._win.copy(), loop._count
    for bad in ([np.nan, 0.1], [0.1], "fast"):
        with pytest.raises(IAGFError):
            loop.step(obs, bad)
    np.testing.assert_array_equal(loop.posterior, post)
    np.testing.assert_array_equal(loop._win, win)
    assert loop._count == count
    assert isinstance(loop, DecisionLoop)


def test_non_finite_policy_actions_are_refused_and_change_nothing():
    loop = make_decision("analytic")
    obs = PolicyObservation.make(np.array([0.52, 0.0]), 0.2, 0.0, ITEMS)
    loop.step(obs, np.array([0.05, 0.14]))
    post, win = loop.posterior.copy(), loop._win.copy()
    act = loop.policies.act
    loop.policies.act = lambda o: np.array([[np.nan, 0.0], [0.5, 0.1], [0.4, -0.1]])
    with pytest.raises(IAGFError, match="finite"):
        loop.step(obs, np.array([0.05, 0.14]))
    loop.policies.act = act
    np.testing.assert_array_equal(loop.posterior, post)
    np.testing.assert_array_equal(loop._win, win)


def _same_blas_bits() -> bool:
    """Whether numba's ``np.dot`` (scipy's BLAS, what act_decide's weighted sum calls) gives numpy's
    ``np.dot`` bits (numpy's BLAS, what TemporalEnsembler.combine calls) for the ensembling's
    (1, n)·(n, 6) products on this machine: the two libraries pick their kernels per CPU."""
    import numba

    dot = numba.njit(lambda w, p: np.dot(w, p))
    rng = np.random.default_rng(5)
    for n in range(1, 9):
        w = rng.uniform(0.1, 1.0, n)
        for _ in range(50):
            p = rng.normal(size=(n, 6))
            if dot(w, p).tobytes() != np.dot(w.reshape(1, n), p).ravel().tobytes():
                return False
    return True


def _act_pair():
    """Two planar ACT loops on the same weights: one compiled whole (act_decide), one on the
    two calls it replaces (ACTPolicies.act, then infer_and_blend)."""
    fused, split = make_decision("act"), make_decision("act")
    assert fused._act is not None
    split._act = None
    return fused, split


def test_act_decision_in_one_call_equals_policies_then_inference_bit_for_bit():
    """act_decide = ACTPolicies.act (features, forward, ensembling ring, weighted sum) then
    infer_and_blend, the same floats: through slow commands, more steps than the chunk (the
    ring wraps), a moving arm and items, a gripper change and a reset. Bit for bit where numpy's
    and scipy's BLAS give the same bits for the weighted sum (this machine: _same_blas_bits);
    elsewhere to rounding."""
    fused, split = _act_pair()
    exact = _same_blas_bits()
    k = fused.policies.hyper.chunk
    x = np.array([0.52, 0.0])
    items = ITEMS.copy()
    steps = 2 * k + 20
    for i, v in enumerate(_commands(steps)):
        if i == k + 5:
            fused.reset()
            split.reset()
        items[1] += (0.001, -0.0005)
        obs = PolicyObservation.make(x, 0.2, 1.0 if 30 <= i < 34 else 0.0, items)
        a, b = fused.step(obs, v), split.step(obs, v)
        for name in ("posterior", "a_h", "a_r", "a_SA", "a_g", "v_r_I", "sim_enc", "sim_dir"):
            if exact:
                assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), (i, name)
            else:
                np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-12, atol=1e-14)
        assert (a.g_star, a.updated) == (b.g_star, b.updated), i
        if exact:
            assert (a.C, a.beta) == (b.C, b.beta), i
        else:
            assert abs(a.C - b.C) + abs(a.beta - b.beta) < 1e-12, i
        assert fused.policies.ensembler.state.tolist() == split.policies.ensembler.state.tolist()
        assert fused._count == split._count
        x = x + 0.05 * a.a_SA - 0.05 * x
    assert fused.policies.ensembler.state[1] == k  # the ring filled and wrapped


def test_the_trials_read_and_decision_in_one_call_equal_the_read_then_the_step_bit_for_bit():
    """read_and_decide (the planar ACT trial's decision step) = SimArm.decision_read, then
    DecisionLoop.step on that observation, the same floats: two loops on the same weights, one
    arm moving between the steps (the kinematics brought up to date inside the compiled call on
    one step, already current on the next), through slow commands, a gripper change and more
    steps than the chunk. The read's floats equal the arm's own properties."""
    from iagf.scenarios import GOALS
    from iagf.sim.arm import SimArm
    from iagf.trial.decide_kernel import read_and_decide

    one_call, two_calls = make_decision("act"), make_decision("act")
    arm = SimArm(seed=3)
    x0 = arm.x
    k = one_call.policies.hyper.chunk
    for i, v in enumerate(_commands(k + 12)):
        for j in range(7):
            arm._tick_xy(float(x0[0]) + 0.0004 * (7 * i + j), float(x0[1]) - 0.0002 * (7 * i + j), 0.04, -0.02,
                         0.0, 0.0)
        gripper = 1.0 if 20 <= i < 23 else 0.0
        synced_before = arm._synced
        out, a_g = one_call._buffers()
        count, (x, m, x_dot, z, items) = arm.decision_read(
            GOALS, read_and_decide, gripper, *one_call._act_arguments(v, a_g, out))
        a = one_call._act_output(count, a_g, out)
        assert not synced_before and arm._synced
        x2, m2, x_dot2, z2, items2 = arm.decision_read(GOALS)  # now current: no sync inside
        assert (x.tobytes(), m, x_dot.tobytes(), z, items.tobytes()) == \
            (x2.tobytes(), m2, x_dot2.tobytes(), z2, items2.tobytes())
        assert x.tobytes() == arm.x.tobytes() and z == arm.z and m == arm.manipulability()
        b = two_calls.step(PolicyObservation.make(x2, z2, gripper, items2), v)
        for name in ("posterior", "a_h", "a_r", "a_SA", "a_g", "v_r_I", "sim_enc", "sim_dir"):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), (i, name)
        assert (a.g_star, a.C, a.beta, a.updated) == (b.g_star, b.C, b.beta, b.updated), i
        assert one_call._count == two_calls._count
        assert one_call.policies.ensembler.state.tolist() == two_calls.policies.ensembler.state.tolist()


def test_a_planar_act_trial_reads_and_decides_in_one_call_and_others_in_two():
    """The planar ACT trial takes the one-call path; the analytic policies, a loop whose goals are
    in another order than the items the arm reads, and the 3-D trial take read-then-step."""
    from iagf.trial import Trial, TrialSpec

    assert Trial(TrialSpec(method="IAGF-SA", task="A->C", seed=1, policy="act"))._fused_decision
    assert not Trial(TrialSpec(method="IAGF-SA", task="A->C", seed=1, policy="analytic"))._fused_decision
    assert not Trial(TrialSpec(method="IAGF-SA", task="A->C", seed=1, policy="act", dims=3))._fused_decision
    loop = make_decision("act")
    loop.goals = ("B", "A", "C")
    assert not Trial(TrialSpec(method="IAGF-SA", task="A->C", seed=1, policy="act"), decision=loop)._fused_decision


def test_act_decision_refuses_non_finite_actions_and_changes_only_the_ring():
    """A non-finite observation (past the observation's checks) gives non-finite actions: the
    compiled step refuses them as the two-call path does, with the same message, the posterior,
    windows and count unchanged and the ring advanced as ACTPolicies.act leaves it."""
    fused, split = _act_pair()
    good = PolicyObservation.make(np.array([0.52, 0.0]), 0.2, 0.0, ITEMS)
    for loop in (fused, split):
        loop.step(good, np.array([0.05, 0.14]))
    bad = PolicyObservation(x=np.array([np.nan, 0.0]), z=0.2, gripper=0.0, items=ITEMS)
    kept = []
    for loop in (fused, split):
        post, win, count = loop.posterior.copy(), loop._win.copy(), loop._count
        with pytest.raises(IAGFError, match="policies' actions must be finite") as err:
            loop.step(bad, np.array([0.05, 0.14]))
        kept.append(str(err.value).split(", got")[0])
        np.testing.assert_array_equal(loop.posterior, post)
        np.testing.assert_array_equal(loop._win, win)
        assert loop._count == count
    assert kept[0] == kept[1]
    assert fused.policies.ensembler.state.tolist() == split.policies.ensembler.state.tolist() == [1, 2]
    for loop in (fused, split):  # the ring's non-finite chunk is ensembled until it ages out: alike
        with pytest.raises(IAGFError, match="policies' actions must be finite"):
            loop.step(good, np.array([0.05, 0.14]))


def test_act_weights_staged_as_float32_where_exact_give_the_float64_forward_bit_for_bit():
    """The ACT forward's staged weight matrices are float32 where every value is one (the shipped
    weights are torch's float32): half the bytes of the float64 staging, and the kernel's output
    equals the same kernel on the float64 copies bit for bit (float32 → float64 is exact)."""
    from iagf.policies.act import ACTPolicies
    from iagf.policies.act_kernel import act_forward

    net = ACTPolicies.load().net
    args = net._args
    wide = tuple(np.ascontiguousarray(a, dtype=np.float64) for a in args)
    assert sum(a.nbytes for a in args) < 0.6 * sum(a.nbytes for a in wide)
    assert all(a.dtype == np.float64 for a in args[1:5])  # b_in, latent_tok, q0, qc0: sums, not float32
    for a, b in zip(args, wide):
        assert np.array_equal(a.astype(np.float64), b)
    rng = np.random.default_rng(4)
    for _ in range(5):
        f = rng.normal(size=(net.G, net.F))
        narrow_out = np.empty((net.G, net.h.chunk, net.h.dims))
        wide_out = np.empty_like(narrow_out)
        act_forward(f, *args, net.h.heads, narrow_out)
        act_forward(f, *wide, net.h.heads, wide_out)
        assert narrow_out.tobytes() == wide_out.tobytes()


def test_act_linear_adds_each_product_in_turn_in_the_order_of_the_rows():
    """The ACT forward's product (:func:`iagf.policies.act_kernel._linear`, four rows of W and
    two of x per pass) gives, bit for bit, b_j then + x_ti·W_ij for i = 0, 1, … one at a time:
    the plain sequential sum, on float64 and float32 weights, with row counts m that are and
    are not multiples of four and one to eight rows of x, odd counts and even."""
    from iagf.policies.act_kernel import _linear

    rng = np.random.default_rng(9)
    for T, m, n in ((1, 8, 64), (3, 32, 96), (8, 64, 32), (8, 7, 5), (2, 6, 3), (3, 1, 4), (1, 3, 2)):
        x = rng.normal(size=(T, m))
        for dtype in (np.float64, np.float32):
            W = rng.normal(size=(m, n)).astype(dtype)
            b = rng.normal(size=(1, n))
            out = np.empty((T, n))
            _linear(x, W, b, out)
            want = np.empty((T, n))
            for t in range(T):
                for j in range(n):
                    acc = float(b[0, j])
                    for i in range(m):
                        acc = acc + float(x[t, i]) * float(W[i, j])
                    want[t, j] = acc
            assert out.tobytes() == want.tobytes(), (T, m, n, dtype)
