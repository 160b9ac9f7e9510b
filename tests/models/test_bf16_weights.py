"""Cached bf16 weights: bit-identical to autocast's per-call casts, refreshed when weights change."""

import pytest
import torch

from aloha_gpa.models.bf16_weights import Bf16Weights

from .test_policy import make, observation

torch.set_num_threads(1)


def autocast_chunk(policy, obs):
    """The chunk plain autocast gives (every weight cast on the call), in normalised units."""
    qpos = policy.normalizer.normalize_qpos(obs["qpos"].float())
    with torch.no_grad(), torch.autocast("cpu", torch.bfloat16):
        chunk, _ = policy.network(obs["images"], qpos)
    return policy.normalizer.unnormalize_action(chunk.float())


@pytest.mark.parametrize("name", ["act", "ram", "gpa_ram"])
def test_cached_weights_give_the_bits_autocast_gives(name):
    policy, obs = make(name, bf16=True), observation()
    assert torch.equal(policy.predict_action_chunk(obs), autocast_chunk(policy, obs))
    assert all(p.dtype == torch.float32 for p in policy.parameters())  # swapped back afterwards


def test_the_cache_follows_changed_weights():
    policy, obs = make("act", bf16=True), observation()
    before = policy.predict_action_chunk(obs)
    with torch.no_grad():
        policy.network.action_head.weight.add_(0.5)  # as an optimizer step would, in place
    after = policy.predict_action_chunk(obs)
    assert not torch.equal(before, after)
    assert torch.equal(after, autocast_chunk(policy, obs))
    policy.load_state_dict(make("act", bf16=True).state_dict())
    assert torch.equal(policy.predict_action_chunk(obs), autocast_chunk(policy, obs))


def test_training_under_bf16_sees_the_fp32_weights_and_their_gradients():
    layer = torch.nn.Linear(4, 3)
    weights = Bf16Weights(layer)
    with weights.autocast("cpu", enabled=True):
        loss = layer(torch.randn(2, 4)).float().sum()
    loss.backward()
    assert layer.weight.dtype == torch.float32 and layer.weight.grad is not None
    with torch.no_grad(), weights.autocast("cpu", enabled=True):
        assert layer.weight.dtype == torch.bfloat16
    assert layer.weight.dtype == torch.float32
