"""Compiled inference (``InferenceConfig(compile=True)``): the same chunks as the eager network, on
every change of weights, for every policy instance; eager fallback when the compiler fails."""

import pytest
import torch
import torch._dynamo

from aloha_gpa.models import InferenceConfig, Normalizer, PolicyConfig, build_policy
from aloha_gpa.models.compiled_inference import CompiledInference

from .test_act import tiny_config
from .test_policy import make, observation

torch.set_num_threads(1)


def eager_chunk(policy, obs):
    """The chunk of the same policy with compilation switched off."""
    compiled, policy._compiled = policy._compiled, None
    try:
        return policy.predict_action_chunk(obs)
    finally:
        policy._compiled = compiled


def close(actual, expected, tolerance):
    return (actual - expected).abs().max() <= tolerance * expected.abs().max()


@pytest.mark.parametrize("name", ["act", "ram"])
def test_compiled_chunks_equal_the_eager_networks(name):
    policy, obs = make(name, compile=True), observation()
    keys = set(policy.state_dict())
    assert close(policy.predict_action_chunk(obs), eager_chunk(policy, obs), 1e-4)
    assert set(policy.state_dict()) == keys  # nothing of the compiled module is saved


def test_a_compiled_mamba2_ram_equals_the_eager_network():
    """The Mamba-2 mixer's C kernel runs eagerly inside the compiled graph (where it is built)."""
    inference = InferenceConfig(n_action_steps=4, compile=True)
    ram = {"ram_layers": 1, "ram_d_state": 8, "ram_mixer": "mamba2"}
    config = PolicyConfig(act=tiny_config(), inference=inference, **ram)
    policy, obs = build_policy("ram", config, Normalizer.identity(14, 14)).eval(), observation()
    assert close(policy.predict_action_chunk(obs), eager_chunk(policy, obs), 1e-4)
    assert policy._compiled.failed is None


def test_compiled_bf16_runs_under_autocast_and_stays_near_fp32():
    policy, obs = make("act", bf16=True, compile=True), observation()
    qpos = policy.normalizer.normalize_qpos(obs["qpos"])
    with torch.no_grad(), torch.autocast("cpu", torch.bfloat16):
        chunk, _ = policy._compiled(obs["images"], qpos)
    assert chunk.dtype == torch.bfloat16  # autocast reached the compiled graph
    policy.inference.bf16 = False
    assert close(policy.predict_action_chunk(obs), eager_chunk(policy, obs), 1e-4)
    policy.inference.bf16 = True
    assert close(policy.predict_action_chunk(obs), eager_chunk(policy, obs), 3e-2)


def test_a_weight_change_compiles_again_and_each_policy_keeps_its_own_weights():
    torch.manual_seed(1)
    first = make("act", compile=True)
    torch.manual_seed(2)
    second = make("act", compile=True)
    obs = observation()
    before = first.predict_action_chunk(obs)
    assert close(second.predict_action_chunk(obs), eager_chunk(second, obs), 1e-4)
    with torch.no_grad():
        first.network.action_head.bias.add_(0.5)  # in place, as an optimizer step would
    after = first.predict_action_chunk(obs)
    assert not torch.allclose(before, after)
    assert close(after, eager_chunk(first, obs), 1e-4)
    assert close(second.predict_action_chunk(obs), eager_chunk(second, obs), 1e-4)


def test_training_never_runs_the_compiled_network():
    policy = make("act", compile=True)
    with pytest.raises(RuntimeError, match="inference only"):
        policy._compiled(*observation().values())
    from .test_act import batch

    loss, _ = policy.train()(batch())
    loss.backward()  # the eager network, with gradients
    assert policy._compiled._compiled is None


def test_a_failing_compiler_warns_once_and_runs_eagerly(monkeypatch):
    def broken_compile(module, **_):
        def call(*args):
            error = RuntimeError("no C++ compiler")
            raise torch._dynamo.exc.BackendCompilerFailed("inductor", error, first_useful_frame=None)

        return call

    monkeypatch.setattr(torch, "compile", broken_compile)
    network = torch.nn.Linear(3, 2)
    compiled = CompiledInference(network)
    x = torch.randn(1, 3)
    with torch.no_grad():
        with pytest.warns(UserWarning, match="running eagerly"):
            assert torch.equal(compiled(x), network(x))
        assert torch.equal(compiled(x), network(x))  # no second warning, no second try
    assert "no C++ compiler" in compiled.failed
