"""The shared policy interface, temporal ensembling and build_policy."""

import pytest
import torch

from aloha_gpa.models import Normalizer
from aloha_gpa.models.chunk.ensembling import TemporalEnsembler
from aloha_gpa.models.chunk.factory import POLICY_NAMES, PolicyConfig, build_policy
from aloha_gpa.models.chunk.gpa import GraspPoseDetector
from aloha_gpa.models.chunk.policy import InferenceConfig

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
    policy = make(temporal_ensemble=0.01)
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
    with pytest.raises(TypeError, match="act"):
        PolicyConfig()  # the ACT config (its state and action sizes) is required
    with pytest.raises(ValueError, match=r"policy: unknown name 'diffusion'; allowed: \['act', 'ram'"):
        build_policy("diffusion", PolicyConfig(act=tiny_config()), normalizer())
    with pytest.raises(ValueError, match="needs a pretrained grasp detector"):
        build_policy("gpa_ram", PolicyConfig(act=tiny_config()), normalizer())
    with pytest.raises(ValueError, match=r"n_action_steps: expected 1..8"):
        make(n_action_steps=9)


def test_ensembler_equals_an_offline_weighted_mean():
    torch.manual_seed(0)
    k, steps, m = 4, 9, 0.3
    chunks = torch.randn(steps, 2, k, 3)
    ensembler = TemporalEnsembler(m, k)
    online = torch.stack([ensembler(chunks[t]) for t in range(steps)])
    for t in range(steps):
        starts = [s for s in range(max(0, t - k + 1), t + 1)]  # oldest first
        entries = torch.stack([chunks[s][:, t - s] for s in starts])
        weights = torch.exp(-m * torch.arange(len(starts), dtype=torch.float32))
        offline = (weights[:, None, None] * entries).sum(0) / weights.sum()
        torch.testing.assert_close(online[t], offline)


@pytest.mark.slow  # ~3 CPU-minutes for the four; ACT's own overfit test runs by default
@pytest.mark.parametrize("name", POLICY_NAMES)
def test_each_policy_overfits_one_tiny_batch(name):
    torch.manual_seed(0)
    config = PolicyConfig(act=tiny_config(dropout=0.0), ram_layers=1, ram_d_state=8)
    detector = GraspPoseDetector() if name.startswith("gpa_") else None
    policy = build_policy(name, config, Normalizer.identity(14, 14), detector).train()
    data = batch(image=(32, 32))
    optimizer = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-3)
    losses = []
    for _ in range(300):
        loss, _ = policy(data)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0] / 10, (losses[0], losses[-1])


@pytest.mark.parametrize("name", POLICY_NAMES)
def test_each_policy_trains_a_step_and_acts_in_the_environment(name):
    from aloha_gpa import envs

    policy = make(name)
    optimizer = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-4)
    loss, _ = policy.train()(batch(image=(64, 64)))
    loss.backward()
    optimizer.step()
    policy.eval().reset()
    env = envs.load("transfer_cube", cameras=("top",), image_size=(64, 64), seed=0)
    time_step = env.reset()
    for _ in range(3):
        image = torch.from_numpy(time_step.observation["images"]["top"]).permute(2, 0, 1)
        obs = {
            "images": image[None, None],
            "qpos": torch.from_numpy(time_step.observation["qpos"]).float()[None],
        }
        action = policy.select_action(obs)[0].double().numpy()
        time_step = env.step(action)
    assert env.physics.data.time > 0 and torch.isfinite(torch.from_numpy(time_step.observation["qpos"])).all()
