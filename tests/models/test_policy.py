"""The shared policy interface, temporal ensembling and build_policy."""

import pytest
import torch

from aloha_gpa.data.stats import Normalizer
from aloha_gpa.models.ensembling import TemporalEnsembler
from aloha_gpa.models.factory import POLICY_NAMES, PolicyConfig, build_policy
from aloha_gpa.models.gpa import GraspPoseDetector
from aloha_gpa.models.policy import InferenceConfig

from .test_act import batch, tiny_config

torch.set_num_threads(1)


def normalizer():
    qpos_mean, qpos_std = torch.full((14,), 0.5), torch.full((14,), 2.0)
    return Normalizer(qpos_mean, qpos_std, torch.full((14,), -1.0), torch.full((14,), 3.0))


def make(name="act", **inference):
    inference_config = InferenceConfig(**{"n_action_steps": 4, **inference})
    config = PolicyConfig(act=tiny_config(), inference=inference_config, ram_layers=1, ram_d_state=8)
    detector = GraspPoseDetector() if name.startswith("gpa_") else None
    return build_policy(name, config, normalizer(), detector).eval()


def observation():
    data = batch(size=1)
    return {"images": data["images"], "qpos": data["qpos"]}


def test_ensembler_weights_the_oldest_prediction_most_and_keeps_exact_zeros():
    ensembler = TemporalEnsembler(coefficient=0.5, chunk_size=3)
    zeros = torch.zeros(1, 3, 1)  # an exact-zero prediction still counts
    ones = torch.ones(1, 3, 1)
    assert ensembler(zeros).item() == 0.0
    weights = torch.exp(-0.5 * torch.arange(2.0))
    assert ensembler(ones).item() == pytest.approx(float(weights[1] / weights.sum()))
    ensembler(ones)
    fourth = ensembler(torch.full((1, 3, 1), 2.0))  # the zero chunk no longer covers step 3
    weights3 = torch.exp(-0.5 * torch.arange(3.0))
    expected = (weights3 * torch.tensor([1.0, 1.0, 2.0])).sum() / weights3.sum()
    assert fourth.item() == pytest.approx(float(expected))


@pytest.mark.parametrize("name", POLICY_NAMES)
def test_every_policy_has_the_interface(name):
    policy = make(name)
    obs = observation()
    chunk = policy.predict_action_chunk(obs)
    assert chunk.shape == (1, 8, 14)
    assert policy.select_action(obs).shape == (1, 14)
    loss, metrics = policy.train()(batch())
    loss.backward()
    assert set(metrics) == {"l1", "kl", "loss"} and torch.isfinite(loss)
    assert {"normalizer.qpos_mean", "normalizer.action_std"} <= set(policy.state_dict())


def test_queue_predicts_once_every_n_action_steps():
    policy = make(n_action_steps=4)
    calls = []
    original = policy.predict_action_chunk
    policy.predict_action_chunk = lambda obs: calls.append(1) or original(obs)
    obs = observation()
    chunk = original(obs)
    actions = [policy.select_action(obs) for _ in range(9)]
    assert len(calls) == 3
    torch.testing.assert_close(torch.stack(actions[:4], 1), chunk[:, :4])
    policy.reset()
    policy.select_action(obs)
    assert len(calls) == 4


def test_outputs_are_unnormalised_and_survive_a_state_dict_round_trip():
    policy = make()
    obs = observation()
    raw = policy.predict_action_chunk(obs)
    with torch.no_grad():
        normalised, _ = policy.network(obs["images"], (obs["qpos"] - 0.5) / 2.0)
    torch.testing.assert_close(raw, normalised * 3.0 - 1.0)
    copy = make()
    copy.load_state_dict(policy.state_dict())
    torch.testing.assert_close(copy.predict_action_chunk(obs), raw)


def test_temporal_ensembling_predicts_every_step():
    policy = make(temporal_ensemble_coeff=0.01)
    obs = observation()
    first = policy.select_action(obs)
    torch.testing.assert_close(first, policy.predict_action_chunk(obs)[:, 0])


def test_bf16_stays_close_to_fp32():
    torch.manual_seed(0)
    policy = make()
    fast = make(bf16=True)
    fast.load_state_dict(policy.state_dict())
    obs = observation()
    full, half = policy.predict_action_chunk(obs), fast.predict_action_chunk(obs)
    assert half.dtype == torch.float32
    assert ((half - full).norm() / full.norm()) < 3e-2


def test_bad_requests_are_reported():
    with pytest.raises(ValueError, match=r"policy: unknown name 'diffusion'; allowed: \['act', 'ram'"):
        build_policy("diffusion", PolicyConfig(act=tiny_config()), normalizer())
    with pytest.raises(ValueError, match="needs a pretrained grasp detector"):
        build_policy("gpa_ram", PolicyConfig(act=tiny_config()), normalizer())
    with pytest.raises(ValueError, match=r"n_action_steps: expected 1..8"):
        make(n_action_steps=9)
