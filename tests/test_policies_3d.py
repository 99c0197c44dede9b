"""The policies in 3-D: the ACT runtime against its torch twin, the 3-D weights'
files and checks, the 3-D demonstrations in the simulator, a tiny training run, and the shipped
3-D weights re-checked on held-out simulated runs (fresh seeds, real MuJoCo)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from iagf.config import IAGFConfig
from iagf.decision import make_decision
from iagf.demos import EPISODE_KEYS, collect, iter_episodes, read_manifest
from iagf.errors import IAGFError, ModelFormatError
from iagf.policies.act import ACTHyper, ACTPolicies, _NumpyACT, inference_shapes, make_act_net, observation_features
from iagf.policies.analytic import AnalyticPolicies
from iagf.policies.encoder import CommandEncoder, EncoderHyper, make_encoder_net
from iagf.policies.observation import PolicyObservation
from iagf.policies.store import save_weights, weights_available
from iagf.policies.train import TrainOptions, train_all

ITEMS = np.array([[0.60, 0.25, 0.145], [0.70, -0.05, 0.075], [0.34, -0.22, 0.17]])
X = np.array([0.52, 0.0, 0.2])


def obs3(x=X) -> PolicyObservation:
    return PolicyObservation.make(x, 0.0, 0.0, ITEMS)


def test_observation_in_3d():
    o = obs3()
    assert o.dims == 3 and o.z == X[2]  # z is the position's third component
    f = observation_features(o)
    assert f.shape == (3, 10)
    np.testing.assert_array_equal(f[:, :3], np.broadcast_to(X, (3, 3)))
    np.testing.assert_array_equal(f[:, 4:7], ITEMS)
    np.testing.assert_array_equal(f[:, 7:10], ITEMS - X)
    with pytest.raises(IAGFError, match=r"items must have shape \(G, 3\)"):
        PolicyObservation.make(X, 0.2, 0.0, ITEMS[:, :2])
    with pytest.raises(IAGFError, match="dimension 2 .* or 3"):
        PolicyObservation.make(np.zeros(4), 0.2, 0.0, np.zeros((3, 4)))


def test_analytic_policies_in_3d_point_at_each_goal():
    pol = AnalyticPolicies(horizon=0.1, v_peak=0.2, v_min=0.04, dims=3)
    a = pol.act(obs3())
    d, true = a - X, ITEMS - X
    cos = (d * true).sum(1) / np.linalg.norm(d, axis=1) / np.linalg.norm(true, axis=1)
    np.testing.assert_allclose(cos, 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 0.1 * 0.04, rtol=1e-6)
    with pytest.raises(IAGFError, match="dims=3"):
        pol.act(PolicyObservation.make(X[:2], 0.2, 0.0, ITEMS[:, :2]))
    with pytest.raises(IAGFError, match="dims"):
        AnalyticPolicies(dims=1)


@pytest.mark.parametrize("h", [ACTHyper(dims=3), ACTHyper(dims=3, enc_layers=2, dec_layers=2, heads=2)])
def test_numpy_act_matches_torch_forward_in_3d(h):
    net = make_act_net(3, h, seed=4)
    f = torch.randn(3, 1, 10)
    with torch.no_grad():
        u = net(f, torch.zeros(3, 1, h.latent))[:, 0].numpy()
    assert u.shape == (3, h.chunk, 3)
    state = {k: v.numpy() for k, v in net.inference_state().items()}
    assert {k: tuple(v.shape) for k, v in state.items()} == inference_shapes(3, h)
    np.testing.assert_allclose(_NumpyACT(state, h)(f[:, 0].numpy().astype(np.float64)), u, atol=1e-5)
    with pytest.raises(IAGFError, match=r"features must have shape \(3, 10\)"):
        _NumpyACT(state, h)(np.zeros((3, 8)))
    # the CVAE posterior takes 3-D action chunks
    mu, logvar = net.posterior(f, torch.zeros(3, 1, h.chunk, 3))
    assert mu.shape == (3, 1, h.latent)


def _save_act3(d, seed=0):
    h = ACTHyper(dims=3)
    net = make_act_net(3, h, seed=seed)
    meta = {"kind": "act", "goals": ["A", "B", "C"], "hyper": h.__dict__,
            "normalisation": {"obs_mean": [0.0] * 10, "obs_std": [1.0] * 10, "action_scale": 0.025}}
    save_weights(d, "act3", net.inference_state(), meta)


def _save_enc3(d, seed=1):
    h = EncoderHyper(dims=3)
    net = make_encoder_net(h, seed=seed)
    save_weights(d, "encoder3", net.state_dict(), {"kind": "encoder", "hyper": h.__dict__,
                                                    "normalisation": {"max_speed": 0.25}})
    return net


def test_3d_weights_files_load_by_dims_and_are_checked(tmp_path):
    assert not weights_available(3, tmp_path)
    _save_act3(tmp_path)
    assert not weights_available(3, tmp_path)  # the encoder is missing
    net = _save_enc3(tmp_path)
    assert weights_available(3, tmp_path) and not weights_available(2, tmp_path)
    pol = ACTPolicies.load(tmp_path, dims=3)
    assert pol.dims == 3 and pol.act(obs3()).shape == (3, 3)
    enc = CommandEncoder.load(tmp_path, dims=3)
    w = np.random.default_rng(0).normal(size=(4, 6, 3)) * 0.1
    with torch.no_grad():
        e_t = net(torch.tensor(w.reshape(4, -1) / 0.25, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(enc.embed(w), e_t, atol=1e-5)
    with pytest.raises(IAGFError, match=r"windows must have shape \(N, 6, 3\)"):
        enc.embed(np.zeros((2, 6, 2)))
    loop = make_decision("act", weights_dir=tmp_path, dims=3)
    assert loop.dims == 3 and loop.numpy_path
    out = loop.step(obs3(), np.array([0.02, 0.1, -0.03]))
    assert out.a_SA.shape == (3,) and out.a_g.shape == (3, 3)
    # the planar names are not there: the planar loaders say what to run
    with pytest.raises(ModelFormatError, match="not found.*iagf-sa train"):
        ACTPolicies.load(tmp_path)
    # a file named for 3-D holding a planar model is refused by name
    meta = json.loads((tmp_path / "encoder3.json").read_text())
    (tmp_path / "encoder3.json").write_text(json.dumps(dict(meta, hyper=dict(meta["hyper"], dims=2))))
    with pytest.raises(ModelFormatError):
        CommandEncoder.load(tmp_path, dims=3)
    assert not weights_available(3, tmp_path)
    with pytest.raises(IAGFError, match="dims"):
        ACTPolicies.load(tmp_path, dims=5)


def test_planar_weights_and_loaders_are_unchanged():
    assert weights_available(2)
    pol = ACTPolicies.load()
    assert pol.dims == 2 and "dims" not in pol.meta["hyper"]
    assert CommandEncoder.load().dims == 2


@pytest.fixture(scope="module")
def demos3(tmp_path_factory):
    d = tmp_path_factory.mktemp("demos3")
    m = collect(d, reps=2, seed=4, layouts=("shelf",), styles=("brisk",), progress=False, dims=3)
    return d, m


def test_3d_demonstrations_format(demos3):
    d, m = demos3
    assert m["dims"] == 3 and m["layouts"] == ["shelf"] and m["counts"]["total"] == 6
    assert m == read_manifest(d)
    for entry, ep in iter_episodes(d):
        assert set(ep) == set(EPISODE_KEYS)
        T = ep["t"].shape[0]
        assert T == entry["steps"]
        assert ep["x"].shape == ep["v"].shape == ep["a"].shape == ep["x_dot"].shape == (T, 3)
        assert ep["items"].shape == (T, 3, 3)
        np.testing.assert_allclose(ep["z"], ep["x"][:, 2])
        np.testing.assert_allclose(ep["a"], ep["x"] + 0.1 * ep["v"])
        assert np.all(np.linalg.norm(ep["v"], axis=1) <= 0.25 + 1e-9)
        g = int(ep["goal"])
        # the demonstrator reaches its goal point (in 3-D) before it presses grasp
        press = int(np.argmax(ep["gripper"] == 1.0))
        assert ep["gripper"][0] == 0.0 and ep["gripper"][-1] == 1.0 and press > 0
        assert np.linalg.norm(ep["x"][press] - ep["items"][press, g]) < 0.02


def test_tiny_3d_training_run_learns(demos3, tmp_path):
    d, _ = demos3
    s = train_all(d, tmp_path, options=TrainOptions(act_steps=60, enc_steps=40, batch=32, threads=1), progress=False, dims=3)
    assert s["dims"] == 3 and sorted(p.name for p in tmp_path.iterdir()) == [
        "act3.json", "act3.npz", "encoder3.json", "encoder3.npz"]
    l1 = [h[1] for h in s["act_history"]]
    assert l1[-1] < 0.6 * l1[0]  # the ACT loss falls
    pol = ACTPolicies.load(tmp_path, dims=3)
    assert pol.hyper.dims == 3 and pol.act(obs3()).shape == (3, 3)
    assert CommandEncoder.load(tmp_path, dims=3).hyper == EncoderHyper(dims=3)
    with pytest.raises(IAGFError, match="3-D.*dims=2"):
        train_all(d, tmp_path / "other", options=TrainOptions(act_steps=1, enc_steps=1, threads=1), progress=False, dims=2)


@pytest.fixture(scope="module")
def held_out_3d():
    """The shipped 3-D ACT weights on the shelf layout, seeds far from collection (0..) and the
    model card's (9_100_000..)."""
    from iagf.policies.validation import validate

    return validate(lambda: make_decision("act", dims=3), styles=("brisk", "hesitant"), layouts=("shelf",),
                    seed=7_400_000, config=IAGFConfig(), dims=3)


def test_shipped_3d_weights_are_there():
    assert weights_available(3)
    pol = ACTPolicies.load(dims=3)
    assert pol.dims == 3 and pol.meta["hyper"]["dims"] == 3
    assert CommandEncoder.load(dims=3).dims == 3


def test_shipped_3d_goal_accuracy_at_half_path(held_out_3d):
    assert held_out_3d.n_single == 6
    assert held_out_3d.accuracy_at_half >= 0.9


def test_shipped_3d_switch_latency(held_out_3d):
    lat = np.asarray(held_out_3d.switch_latencies)
    assert lat.shape == (8,) and np.median(lat) <= 1.0


def test_shipped_3d_policies_point_at_their_goals(held_out_3d):
    assert held_out_3d.direction_cosine_median >= 0.9


def test_shipped_3d_policies_tell_the_shelf_goals_apart_by_height():
    """A (desk) and B (tray) lie on nearly one horizontal heading from the start: at half the
    path the posterior prefers the true one of the two."""
    from iagf.policies.card import heading_angle_deg, pair_accuracy
    from iagf.policies.validation import validate

    assert heading_angle_deg("shelf") < 20.0
    figs = validate(lambda: make_decision("act", dims=3), styles=("steady", "curved", "noisy"), layouts=("shelf",),
                    seed=7_450_000, config=IAGFConfig(), dims=3, goals=(0, 1), switches=())
    acc, pair, n = pair_accuracy(figs.single)
    assert n == 6 and pair == 1.0 and acc >= 5 / 6


def test_cli_collect_and_train_take_dims(tmp_path, capsys):
    from app.cli.main import main

    out = tmp_path / "d3"
    assert main(["collect", "--dims", "3", "--layouts", "shelf", "--reps", "1", "--out", str(out)]) == 0
    m = read_manifest(out)
    assert m["dims"] == 3 and m["layouts"] == ["shelf"] and m["counts"]["total"] == 15
    assert "15 3-D demonstrations" in capsys.readouterr().out
    # a planar collection on a 3-D-only layout, and training of the wrong dims, are refused by name
    assert main(["collect", "--layouts", "shelf", "--reps", "1", "--out", str(tmp_path / "d2")]) == 2
    assert "layout 'shelf' supports dims (3,), not 2" in capsys.readouterr().err
    assert main(["train", "--dims", "2", "--demos", str(out), "--out", str(tmp_path / "w")]) == 2
    assert "are 3-D, training asked for dims=2" in capsys.readouterr().err
    assert not (tmp_path / "w").exists()
