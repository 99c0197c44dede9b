"""Model-level checks of the policies: analytic closed forms, ACT torch/numpy parity,
temporal ensembling, the command encoder, and the weights format checks."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from iagf.errors import IAGFError, ModelFormatError
from iagf.policies.act import (
    ACTHyper,
    ACTPolicies,
    TemporalEnsembler,
    _NumpyACT,
    inference_shapes,
    make_act_net,
)
from iagf.policies.analytic import AnalyticPolicies, min_jerk_speed_shape
from iagf.policies.encoder import CommandEncoder, EncoderHyper, encoder_shapes, make_encoder_net
from iagf.policies.observation import PolicyObservation
from iagf.policies.store import save_weights

ITEMS = np.array([[0.60, 0.25], [0.70, -0.05], [0.34, -0.22]])


def obs(x=(0.52, 0.0)) -> PolicyObservation:
    return PolicyObservation.make(x, 0.2, 0.0, ITEMS)


def test_min_jerk_shape_closed_form():
    phi = np.linspace(0, 1, 11)
    s = 10 * phi**3 - 15 * phi**4 + 6 * phi**5
    expect = 30 * phi**2 * (1 - phi) ** 2 / 1.875
    np.testing.assert_allclose(min_jerk_speed_shape(s), expect, atol=2e-3)
    assert min_jerk_speed_shape(np.array([0.5]))[0] == pytest.approx(1.0, abs=1e-3)


def test_analytic_points_at_each_goal_and_stops_there():
    pol = AnalyticPolicies(horizon=0.1, v_peak=0.2, v_min=0.04)
    o = obs()
    a = pol.act(o)
    d = a - o.x
    true = ITEMS - o.x
    cos = (d * true).sum(1) / np.linalg.norm(d, axis=1) / np.linalg.norm(true, axis=1)
    np.testing.assert_allclose(cos, 1.0, atol=1e-12)
    # At the start the speed is the floor v_min; half way it is v_peak.
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 0.1 * 0.04, rtol=1e-6)
    half = (np.array([0.52, 0.0]) + ITEMS[1]) / 2
    a_half = pol.act(obs(half))
    assert np.linalg.norm(a_half[1] - half) == pytest.approx(0.1 * 0.2, rel=2e-2)
    # Next to the goal the target is the goal itself, never beyond.
    near = ITEMS[0] + [0.001, 0.0]
    np.testing.assert_allclose(pol.act(obs(near))[0], ITEMS[0], atol=1e-12)
    with pytest.raises(IAGFError, match="items"):
        pol.act(PolicyObservation.make((0.5, 0), 0.2, 0.0, ITEMS[:2]))


def test_observation_validation():
    with pytest.raises(IAGFError, match="gripper"):
        PolicyObservation.make((0.5, 0.0), 0.2, 1.5, ITEMS)
    with pytest.raises(IAGFError, match="items"):
        PolicyObservation.make((0.5, 0.0), 0.2, 0.0, np.zeros((3, 3)))
    with pytest.raises(IAGFError, match="x"):
        PolicyObservation.make((0.5, np.nan), 0.2, 0.0, ITEMS)


@pytest.mark.parametrize("h", [ACTHyper(), ACTHyper(enc_layers=2, dec_layers=2, heads=2)])
def test_numpy_act_matches_torch_forward(h):
    net = make_act_net(3, h, seed=3)
    f = torch.randn(3, 1, 8)
    with torch.no_grad():
        u = net(f, torch.zeros(3, 1, h.latent))[:, 0].numpy()
    state = {k: v.numpy() for k, v in net.inference_state().items()}
    assert {k: tuple(v.shape) for k, v in state.items()} == inference_shapes(3, h)
    un = _NumpyACT(state, h)(f[:, 0].numpy().astype(np.float64))
    np.testing.assert_allclose(un, u, atol=1e-5)
    with pytest.raises(IAGFError, match="features must have shape"):  # never out of bounds
        _NumpyACT(state, h)(np.zeros((2, 8)))


def test_temporal_ensembling_weights_oldest_first():
    ens = TemporalEnsembler(3, m=0.5)
    c1 = np.zeros((1, 3, 1)) + np.array([1.0, 2.0, 3.0])[None, :, None]
    c2 = np.zeros((1, 3, 1)) + 10.0
    assert ens.push(c1)[0, 0] == pytest.approx(1.0)
    # Step 2: chunk 1 predicts 2.0 (oldest, weight 1), chunk 2 predicts 10 (weight e^-0.5).
    w = np.exp(-0.5)
    assert ens.push(c2)[0, 0] == pytest.approx((2.0 + w * 10.0) / (1 + w))
    ens.reset()
    assert ens.push(c2)[0, 0] == pytest.approx(10.0)
    with pytest.raises(IAGFError, match="chunk"):
        ens.push(np.zeros((1, 2, 1)))


def _saved_act(tmp_path, h=ACTHyper()):
    net = make_act_net(3, h, seed=0)
    meta = {
        "kind": "act",
        "goals": ["A", "B", "C"],
        "hyper": h.__dict__,
        "normalisation": {"obs_mean": [0.0] * 8, "obs_std": [1.0] * 8, "action_scale": 0.025},
    }
    save_weights(tmp_path, "act", net.inference_state(), meta)
    return net


def test_act_weights_roundtrip_and_format_errors(tmp_path):
    _saved_act(tmp_path)
    pol = ACTPolicies.load(tmp_path)
    assert pol.act(obs()).shape == (3, 2)
    meta_path = tmp_path / "act.json"
    meta = json.loads(meta_path.read_text())

    bad = dict(meta, format_version=99)
    meta_path.write_text(json.dumps(bad))
    with pytest.raises(ModelFormatError, match="format_version.*iagf-sa train"):
        ACTPolicies.load(tmp_path)

    bad = dict(meta, hyper=dict(meta["hyper"], d=64, heads=4))
    meta_path.write_text(json.dumps(bad))
    with pytest.raises(ModelFormatError, match="shape.*iagf-sa train"):
        ACTPolicies.load(tmp_path)

    meta_path.write_text(json.dumps(meta))
    state = dict(np.load(tmp_path / "act.npz"))
    state["head.weight"] = np.zeros((3, 32, 3), dtype=np.float32)
    np.savez(tmp_path / "act.npz", **state)
    with pytest.raises(ModelFormatError, match="head.weight.*iagf-sa train"):
        ACTPolicies.load(tmp_path)
    del state["head.weight"]
    np.savez(tmp_path / "act.npz", **state)
    with pytest.raises(ModelFormatError, match="missing.*head.weight"):
        ACTPolicies.load(tmp_path)
    with pytest.raises(ModelFormatError, match="not found.*iagf-sa train"):
        ACTPolicies.load(tmp_path / "nowhere")


def test_encoder_numpy_matches_torch_and_format_errors(tmp_path):
    h = EncoderHyper()
    net = make_encoder_net(h, seed=1)
    save_weights(tmp_path, "encoder", net.state_dict(), {"kind": "encoder", "hyper": h.__dict__,
                                                          "normalisation": {"max_speed": 0.25}})
    enc = CommandEncoder.load(tmp_path)
    w = np.random.default_rng(0).normal(size=(4, 6, 2)) * 0.1
    with torch.no_grad():
        e_t = net(torch.tensor(w.reshape(4, -1) / 0.25, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(enc.embed(w), e_t, atol=1e-5)
    s = enc.sim_enc(w[0], w[1:])
    assert s.shape == (3,) and np.all(np.abs(s) <= 1 + 1e-12)
    assert enc.sim_enc(w[0], w[:1])[0] == pytest.approx(1.0)
    with pytest.raises(IAGFError, match="windows"):
        enc.embed(np.zeros((2, 5, 2)))
    # A torch state dict from another architecture is refused.
    other = make_encoder_net(EncoderHyper(hidden=32), seed=1)
    np.savez(tmp_path / "encoder.npz", **{k: v.numpy() for k, v in other.state_dict().items()})
    with pytest.raises(ModelFormatError, match="shape"):
        CommandEncoder.load(tmp_path)
    assert set(encoder_shapes(h)) == set(net.state_dict())


def test_running_the_policies_never_imports_torch():
    """The shipped weights are numpy arrays: a session or a headless trial runs without torch."""
    import subprocess
    import sys

    code = ("import sys; from iagf.trial import Trial, TrialSpec; "
            "t = Trial(TrialSpec(method='IAGF-SA', task='A')); [t.tick() for _ in range(120)]; "
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_a_corrupt_weights_file_is_refused(tmp_path):
    _saved_act(tmp_path)
    (tmp_path / "act.npz").write_bytes(b"not a zip file")
    with pytest.raises(ModelFormatError, match="cannot be read.*iagf-sa train"):
        ACTPolicies.load(tmp_path)


def test_loaded_act_networks_are_shared_read_only_and_follow_the_files(tmp_path):
    a, b = ACTPolicies.load(), ACTPolicies.load()
    assert a.net is b.net and a.ensembler is not b.ensembler  # one network, own ensembling
    with pytest.raises(ValueError, match="read-only"):
        a.net.w["head.bias"][...] = 0.0
    np.testing.assert_array_equal(a.act(obs()), b.act(obs()))
    # rewritten weights (same shapes and size, new values) are loaded anew, not served stale
    _saved_act(tmp_path)
    first = ACTPolicies.load(tmp_path)
    assert ACTPolicies.load(tmp_path).net is first.net
    state = dict(np.load(tmp_path / "act.npz"))
    state["head.bias"] = state["head.bias"] + np.float32(0.5)
    np.savez(tmp_path / "act.npz", **state)
    again = ACTPolicies.load(tmp_path)
    assert again.net is not first.net
    np.testing.assert_allclose(again.net.w["head.bias"], first.net.w["head.bias"] + 0.5, atol=1e-6)


@pytest.mark.parametrize("dims", [2, 3])
def test_act_in_one_compiled_call_equals_the_chunk_then_its_ensembling(dims):
    """ACTPolicies.act (features, forward, the ring and its gather in one compiled call) gives
    the bits of chunk() → ensembler.push() → + x, step for step, across the ring's wrap and a
    reset; nothing is shared between the two instances but the read-only network."""
    a, b = ACTPolicies.load(dims=dims), ACTPolicies.load(dims=dims)
    rng = np.random.default_rng(dims)
    for step in range(2 * a.hyper.chunk + 3):
        if step == a.hyper.chunk + 1:
            a.reset()
            b.reset()
        x = rng.uniform(0.3, 0.6, dims)
        o = PolicyObservation.make(x, 0.15, float(step % 2), x + rng.uniform(-0.3, 0.3, (3, dims)))
        got = a.act(o)
        want = o.x[None, :] + b.ensembler.push(b.chunk(o))
        assert got.shape == (3, dims)
        assert np.array_equal(got, want), (step, got - want)


def test_act_normalisation_must_be_finite_with_positive_std(tmp_path):
    _saved_act(tmp_path)
    meta_path = tmp_path / "act.json"
    meta = json.loads(meta_path.read_text())
    for key, value in (("obs_std", [1.0] * 7 + [0.0]), ("obs_mean", [0.0] * 7 + [float("nan")]),
                       ("obs_std", [1.0] * 7 + [-1.0])):
        bad = dict(meta, normalisation=dict(meta["normalisation"], **{key: value}))
        meta_path.write_text(json.dumps(bad))
        with pytest.raises(ModelFormatError, match="obs_std > 0.*iagf-sa train"):
            ACTPolicies.load(tmp_path)
    meta_path.write_text(json.dumps(meta))
    assert ACTPolicies.load(tmp_path).act(obs()).shape == (3, 2)
